"""The settings of a training run: :class:`TrainConfig` and the hindsight relabelling's
:class:`HERConfig` (each algorithm's own settings are in its agent file)."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

from torchrl.data.replay_buffers.her import HindsightStrategy

from torchrl_has.agents import ALGORITHMS, AdInfoConfig, HASConfig, HIROConfig, MOCConfig
from torchrl_has.collectors import COLLECTOR_KINDS
from torchrl_has.data import her_ratio
from torchrl_has.envs import check_reward
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.settings import ConfigError, check_choice, check_range, check_types

# the evaluation env's seed is the run's plus this
EVAL_SEED_OFFSET = 10_000
HER_STRATEGIES = tuple(s.value for s in HindsightStrategy)


@dataclass(frozen=True)
class Retired:
    """A setting removed because it only recorded an experiment (``docs/USAGE.md``,
    "Retired settings").

    Attributes:
        field: its field in the configs of checkpoints written before (``agent.lr`` form).
        value: the value that behaves as the code does without it (a run recorded with
            it still resumes).
        last_commit: the last commit that has the setting (its code runs the others).
        reason: why it went, in a few words.
    """

    field: str
    value: Any
    last_commit: str
    reason: str

    def error(self, key: str, value) -> ConfigError:
        return ConfigError(key, value, f"absent or {yaml_value(self.value)}: it was retired after commit "
                           f"{self.last_commit} ({self.reason}); the code of that commit runs it")


def yaml_value(value) -> str:
    """``value`` as the recipe's config writes it (null, true, a string in quotes)."""
    if value is None:
        return "null"
    return str(value).lower() if isinstance(value, bool) else repr(value)


#: recipe key -> the setting retired under it
RETIRED: dict[str, Retired] = {
    "scheduler.max_option_length": Retired(
        "agent.max_option_length", None, "a82926a",
        "the option-length cap did not change FetchReach"),
    "discriminator.homogeneous": Retired(
        "agent.discriminator_homogeneous", False, "a82926a",
        "a still skill by construction did not separate from the default on FetchReach"),
    "optim.alpha_min_high": Retired(
        "agent.alpha_min_high", None, "a82926a",
        "a floor on the high level's entropy coefficient was level with none on FetchReach"),
    "action_repeat_past_end": Retired(
        "action_repeat_past_end", True, "a82926a",
        "stopping SACR's last repeat at the time limit learned FetchReach slower"),
    "action_repeat_cut": Retired(
        "action_repeat_cut", "keep", "a82926a",
        "dropping SACR's cut step stayed below the repeat past the episode's end"),
    "her.low_level": Retired(
        "her.low_level", False, "a82926a",
        "relabelling the goal the low level sees is refused with the default goal-free skills "
        "and no run used it"),
    "her.relabels_per_transition": Retired(
        "her.relabels_per_transition", None, "a82926a",
        "a second spelling of her.ratio (n relabels per transition are the ratio n / (n + 1)) "
        "that no run used"),
    "moc.eta_sampling": Retired(
        "moc.eta_sampling", "bernoulli", "a82926a",
        "the MOC paper's mixture, the same weights in expectation as the authors' draw, was "
        "never run"),
}


def drop_retired(values: dict, names: dict[str, str] | None = None) -> dict:
    """``values`` (a nested dict of settings) without the retired ones, which must hold
    the value that behaves as the code does now.

    Args:
        names: read the retired settings under these paths instead of their recipe keys
            (``{recipe key: path}``).

    Raises:
        ConfigError: a retired setting set to anything else, named by its recipe key.
    """
    for key, retired in RETIRED.items():
        *parents, leaf = (names or {}).get(key, key).split(".")
        node = values
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and leaf in node:
            if node[leaf] != retired.value:
                raise retired.error(key, node[leaf])
            del node[leaf]
    return values


@dataclass
class HERConfig:
    """Hindsight goal relabelling (:class:`~torchrl_has.data.GoalRelabelBuffer`).

    Off by default: the paper's variants do not relabel.

    Attributes:
        enabled: relabel the flat SAC buffer, or HAS's high-level buffer (the level that
            sees the env reward).
        ratio: share of each sampled batch that is relabelled (``None``: 0.8; the HER
            paper's k relabels per transition are a share k / (k + 1)).
        strategy: where goals come from: ``"future"`` (a later step of the same episode),
            ``"final"``, ``"episode"`` or ``"random"`` (TorchRL's strategies).
    """

    enabled: bool = False
    ratio: float | None = None
    strategy: str = "future"

    @property
    def share(self) -> float:
        return her_ratio(self.ratio)

    def validate(self) -> None:
        check_types(self)
        if self.ratio is not None:
            check_range("ratio", self.ratio, 0, 1)
        check_choice("strategy", self.strategy, HER_STRATEGIES)


@dataclass
class TrainConfig:
    """A training run. ``agent.total_steps`` (T of Eq. 8) is set to ``total_frames``.

    Attributes:
        task: a task of :data:`torchrl_has.envs.TASKS`.
        reward: ``"goal"`` (the sparse goal reward, the first reading of the paper's
            Sec. 4.1) or ``"contact"`` (also no penalty on steps that move the object: the
            sentence read literally; object tasks, without hindsight relabelling); see
            :class:`~torchrl_has.transforms.ObjectContactReward`.
        max_episode_steps: the episode's time limit in env steps (``None``: the task's, 50 on
            Fetch). With the option step ``k`` not dividing it, an episode's last segment is
            shorter than ``k``; 51 with ``k = 3`` gives every segment ``k`` steps, as SACR's
            repeat of its last action does at the 50-step limit.
        seed: seeds torch, numpy, python and the envs.
        algorithm: ``"has"``, ``"sac"`` (flat SAC; SACR with ``action_repeat > 1``) or
            ``"hiro"`` (HIRO; HRAC with ``hiro.adjacency``), ``"moc"`` (MOC) or
            ``"adinfo"`` (adInfoHRL).
        action_repeat: each flat-SAC action is repeated this many env steps (SACR).
        total_frames: env steps of training (the same budget for every algorithm).
        frames_per_batch: env steps per collector batch (all envs together).
        num_envs: envs stepped together by the collector (per worker).
        collector_kind: ``"single"`` (TorchRL's ``Collector``, in this process),
            ``"multi_sync"`` or ``"multi_async"`` (``MultiSyncCollector`` /
            ``MultiAsyncCollector``, ``collector_workers`` processes), or ``"ray"``
            (``RayCollector``, ``collector_workers`` Ray actors); see
            :mod:`torchrl_has.collectors`.
        collector_workers: worker processes (actors) of the other kinds (1 for ``single``).
        collector_ray_address: the Ray cluster of ``collector_kind="ray"`` (``"auto"``:
            this machine's; ``None``: a local one for the run).
        warmup_frames: env steps collected before the first update.
        low_updates_per_frame: updates of the low level (flat SAC: of SAC) per env step.
        high_updates_per_frame, discriminator_updates_per_frame: the other HAS learners'.
        batch_size: replay sample size of every learner.
        buffer_size: low-level (and flat) buffer capacity in transitions; the high level
            keeps ``buffer_size // k``.
        eval_interval: evaluate every this many collector iterations (and at the end).
        eval_episodes: deterministic episodes per evaluation (the paper: 20).
        eval_envs: envs of the evaluation env.
        checkpoint_interval: checkpoint every this many iterations (0: only at the end
            and when stopped).
        agent: the :class:`HASConfig` (flat SAC takes ``hidden``, ``lr``, ``gamma_low``,
            ``tau`` and ``alpha_init`` from it).
        her: hindsight goal relabelling (:class:`HERConfig`; off by default).
        hiro: HIRO's and HRAC's settings (:class:`~torchrl_has.agents.hiro.HIROConfig`).
        moc: MOC's settings (:class:`~torchrl_has.agents.moc.MOCConfig`).
        adinfo: adInfoHRL's settings (:class:`~torchrl_has.agents.adinfo.AdInfoConfig`).
    """

    task: str = "FetchReach"
    reward: str = "goal"
    max_episode_steps: int | None = None
    seed: int = 0
    algorithm: str = "has"
    action_repeat: int = 1
    total_frames: int = 10_000
    frames_per_batch: int = 50
    num_envs: int = 1
    collector_kind: str = "single"
    collector_workers: int = 1
    collector_ray_address: str | None = None
    warmup_frames: int = 1_000
    low_updates_per_frame: float = 0.5
    high_updates_per_frame: float = 0.25
    discriminator_updates_per_frame: float = 0.25
    batch_size: int = 256
    buffer_size: int = 200_000
    eval_interval: int = 20
    eval_episodes: int = 20
    eval_envs: int = 1
    checkpoint_interval: int = 50
    agent: HASConfig = field(default_factory=HASConfig)
    her: HERConfig = field(default_factory=HERConfig)
    hiro: HIROConfig = field(default_factory=HIROConfig)
    moc: MOCConfig = field(default_factory=MOCConfig)
    adinfo: AdInfoConfig = field(default_factory=AdInfoConfig)

    def validate(self) -> None:
        """Raises a :class:`~torchrl_has.settings.ConfigError` (a ValueError) naming the
        setting to change (``agent.lr``, ``her.ratio`` for nested ones), before any work
        starts: first every field's type (its annotation), then its range."""
        check_types(self)
        from torchrl_has.envs import _canonical_task

        _canonical_task(self.task)
        check_reward(self.reward, self.task)
        if self.max_episode_steps is not None:
            check_positive_int("max_episode_steps", self.max_episode_steps)
        check_choice("algorithm", self.algorithm, tuple(ALGORITHMS))
        # numpy seeds are 32-bit, and the evaluation env takes seed + 10000
        check_range("seed", self.seed, 0, 2**32 - 1 - EVAL_SEED_OFFSET)
        for name in ("total_frames", "frames_per_batch", "num_envs", "batch_size",
                     "buffer_size", "eval_interval", "eval_episodes", "eval_envs",
                     "action_repeat", "collector_workers"):
            check_positive_int(name, getattr(self, name))
        check_choice("collector_kind", self.collector_kind, COLLECTOR_KINDS)
        if self.collector_kind == "single" and self.collector_workers != 1:
            raise ConfigError("collector_workers", self.collector_workers,
                              "1 with collector_kind='single' (multi_sync, multi_async and ray "
                              "run workers)", related=("collector_kind",))
        if self.collector_ray_address is not None and self.collector_kind != "ray":
            raise ConfigError("collector_ray_address", self.collector_ray_address,
                              "null unless collector_kind='ray'", related=("collector_kind",))
        check_positive_int("warmup_frames", self.warmup_frames, minimum=0)
        check_positive_int("checkpoint_interval", self.checkpoint_interval, minimum=0)
        # what this algorithm cannot take together with the other settings
        ALGORITHMS[self.algorithm].validate(self)
        if self.collector_frames_per_batch % self.num_envs:
            raise ConfigError("num_envs", self.num_envs,
                              f"a divisor of frames_per_batch / action_repeat "
                              f"({self.collector_frames_per_batch}): a multiple of num_envs is "
                              "collected per batch", related=("frames_per_batch", "action_repeat"))
        if (self.collector_kind == "multi_sync"
                and self.collector_frames_per_batch % (self.collector_workers * self.num_envs)):
            raise ConfigError("collector_workers", self.collector_workers,
                              f"a number that, times num_envs, divides frames_per_batch / "
                              f"action_repeat ({self.collector_frames_per_batch}): multi_sync "
                              "collects an equal share from every worker's envs",
                              related=("num_envs", "frames_per_batch", "collector_kind"))
        if self.warmup_frames >= self.total_frames:
            raise ConfigError("warmup_frames", self.warmup_frames,
                              f"< total_frames ({self.total_frames}) for any update to run",
                              related=("total_frames",))
        if self.batch_size > self.buffer_size:
            raise ConfigError("batch_size", self.batch_size,
                              f"<= buffer_size ({self.buffer_size})", related=("buffer_size",))
        for name in ("low_updates_per_frame", "high_updates_per_frame",
                     "discriminator_updates_per_frame"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ConfigError(name, value, "a finite number >= 0")
            check_range(name, value, 0)
        for name, nested in (("agent", self.agent), ("her", self.her), ("hiro", self.hiro), ("moc", self.moc),
                             ("adinfo", self.adinfo)):
            try:
                nested.validate()
            except ConfigError as err:
                raise err.within(name) from None
        if self.her.enabled and self.reward == "contact":
            raise ConfigError(
                "her.enabled", True, "false with reward='contact': a relabelled reward is "
                "recomputed from goals and would lose the contact waiver", related=("reward",))
        if self.her.enabled and self.action_repeat > 1:
            raise ConfigError(
                "her.enabled", True, "false with action_repeat > 1: FrameSkipTransform keeps "
                "only the last of the repeated steps, so a relabelled reward could not be "
                "recomputed exactly", related=("action_repeat",))

    @property
    def collector_frames_per_batch(self) -> int:
        return max(self.frames_per_batch // self.action_repeat, 1)


def config_from_dict(d: dict) -> TrainConfig:
    """The :class:`TrainConfig` of a checkpoint's ``config`` (``dataclasses.asdict`` of one).

    Raises:
        ConfigError: it sets a retired setting (:data:`RETIRED`) to anything but the value
            that behaves as the code does now.
    """
    d = drop_retired(copy.deepcopy(d), {key: r.field for key, r in RETIRED.items()})
    agent = dict(d.pop("agent"))
    agent["hidden"] = tuple(agent["hidden"])
    her = HERConfig(**d.pop("her", {}))
    hiro = HIROConfig(**d.pop("hiro", {}))
    moc = MOCConfig(**d.pop("moc", {}))
    adinfo = AdInfoConfig(**d.pop("adinfo", {}))
    return TrainConfig(**d, agent=HASConfig(**agent), her=her, hiro=hiro, moc=moc, adinfo=adinfo)
