"""The settings of a training run: :class:`TrainConfig`, nested as the recipe's config is
(``recipes/config.yaml``; each key of it is a field path here), and the settings retired
from it.

The shared sections are in :mod:`torchrl_has.config`; each algorithm's own sections are in
its agent file (HAS's ``scheduler``, ``low_level`` and ``discriminator``, HIRO's ``hiro``,
...) and named in its registry entry (:attr:`~torchrl_has.agents.Algorithm.sections`): a
run holds those of its algorithm and ``None`` for the others.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

from torchrl_has.agents import ALGORITHMS, AdInfoConfig, HIROConfig, MOCConfig
from torchrl_has.agents.has import DiscriminatorConfig, LowLevelConfig, SchedulerConfig
from torchrl_has.config import (
    HER_STRATEGIES,
    SECTIONS,
    CheckpointConfig,
    CollectorConfig,
    EnvConfig,
    EvalConfig,
    HERConfig,
    NetworkConfig,
    OptimConfig,
    ReplayBufferConfig,
)
from torchrl_has.envs import check_reward
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.settings import ConfigError, check_choice, check_range, check_types, from_dict

# the evaluation env's seed is the run's plus this
EVAL_SEED_OFFSET = 10_000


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
class TrainConfig:
    """A training run, in the sections of the recipe's config.

    Attributes:
        seed: seeds torch, numpy, python and the envs.
        algorithm: a registered algorithm (:data:`~torchrl_has.agents.ALGORITHMS`):
            ``"has"``, ``"sac"`` (flat SAC; SACR with ``action_repeat > 1``), ``"hiro"``
            (HIRO; HRAC with ``hiro.adjacency``), ``"moc"`` (MOC) or ``"adinfo"`` (adInfoHRL).
        action_repeat: each flat-SAC action is repeated this many env steps (SACR), with
            TorchRL's ``FrameSkipTransform`` (which runs the repeat past an episode's end:
            Fetch's 50-step episode takes 51 env steps at 3).
        env, collector, replay_buffer, optim, network, her, checkpoint, eval: the shared
            sections (:mod:`torchrl_has.config`).
        scheduler, low_level, discriminator: HAS's own sections
            (:mod:`torchrl_has.agents.has`); hiro: HIRO's and HRAC's; moc: MOC's; adinfo:
            adInfoHRL's. ``None`` unless they are the run's algorithm's, whose missing ones
            take their defaults.

    Example:
        >>> cfg = TrainConfig(env=EnvConfig(task="PointMass"), scheduler=SchedulerConfig(k=5))
        >>> cfg.scheduler.k, cfg.low_level.input, cfg.hiro
        (5, 'state', None)
    """

    seed: int = 0
    algorithm: str = "has"
    action_repeat: int = 1
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay_buffer: ReplayBufferConfig = field(default_factory=ReplayBufferConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    her: HERConfig = field(default_factory=HERConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    scheduler: SchedulerConfig | None = None
    low_level: LowLevelConfig | None = None
    discriminator: DiscriminatorConfig | None = None
    hiro: HIROConfig | None = None
    moc: MOCConfig | None = None
    adinfo: AdInfoConfig | None = None

    def __post_init__(self) -> None:
        # the run's algorithm's own sections, at their defaults where not given; another
        # algorithm's at its defaults says nothing (dataclasses.replace of the algorithm)
        if not (isinstance(self.algorithm, str) and self.algorithm in ALGORITHMS):
            return
        for name, owners in algorithm_sections().items():
            value, cls = getattr(self, name), ALGORITHMS[owners[0]].sections[name]
            if self.algorithm in owners and value is None:
                setattr(self, name, cls())
            elif self.algorithm not in owners and value == cls():
                setattr(self, name, None)

    def resolved(self) -> TrainConfig:
        """This config with the settings whose default depends on the task filled in for
        ``env.task`` (HAS's ``low_level.action_scale``: :func:`~torchrl_has.agents.has.skill_action_scale`).
        The trainer runs, stores and checkpoints the resolved config, so a run's files say the
        value it ran with; an unknown task is left for :meth:`validate` to name."""
        if self.low_level is None or self.low_level.action_scale is not None:
            return self
        try:
            return dataclasses.replace(self, low_level=self.low_level.for_task(self.env.task))
        except (ConfigError, KeyError, TypeError):
            return self

    def task_settings(self) -> dict:
        """The values of the settings whose default depends on the task, as this run takes
        them (:meth:`resolved`), by recipe key: ``{"low_level.action_scale": 1.0}`` for HAS on
        a point task, ``{}`` for an algorithm without such a setting. A summary records them
        even at their defaults, because a default that depends on the task is not one value
        that a reader of the run can assume."""
        low = self.resolved().low_level
        if low is None or low.action_scale is None:
            return {}
        return {"low_level.action_scale": low.action_scale}

    def validate(self) -> None:
        """Raises a :class:`~torchrl_has.settings.ConfigError` (a ValueError) naming the
        setting to change by its key in the recipe's config (``optim.lr``), before any work
        starts: first every field's type (its annotation), then its range, then the
        settings that cannot go together."""
        check_types(self)
        check_choice("algorithm", self.algorithm, tuple(ALGORITHMS))
        # numpy seeds are 32-bit, and the evaluation env takes seed + 10000
        check_range("seed", self.seed, 0, 2**32 - 1 - EVAL_SEED_OFFSET)
        check_positive_int("action_repeat", self.action_repeat)
        entry = ALGORITHMS[self.algorithm]
        for name, owners in algorithm_sections().items():
            value = getattr(self, name)
            if self.algorithm in owners and value is None:
                raise ConfigError(name, None, f"algorithm={self.algorithm!r}'s settings")
            if self.algorithm not in owners and value is not None:
                raise _foreign(name, value, owners, self.algorithm)
        for name in (*SECTIONS, *entry.sections):
            try:
                getattr(self, name).validate()
            except ConfigError as err:
                raise err.within(name) from None
        try:
            check_reward(self.env.reward, self.env.task)
        except ConfigError as err:
            raise err.within("env") from None
        # what this algorithm cannot take together with the other settings
        entry.validate(self)
        per_batch = self.collector_frames_per_batch
        if per_batch % self.env.num_envs:
            raise ConfigError("env.num_envs", self.env.num_envs,
                              f"a divisor of collector.frames_per_batch / action_repeat ({per_batch}): a "
                              "multiple of num_envs is collected per batch",
                              related=("collector.frames_per_batch", "action_repeat"))
        if self.collector.kind == "multi_sync" and per_batch % (self.collector.workers * self.env.num_envs):
            raise ConfigError("collector.workers", self.collector.workers,
                              f"a number that, times env.num_envs, divides collector.frames_per_batch / "
                              f"action_repeat ({per_batch}): multi_sync collects an equal share from every "
                              "worker's envs",
                              related=("env.num_envs", "collector.frames_per_batch", "collector.kind"))
        if self.her.enabled and self.env.reward == "contact":
            raise ConfigError(
                "her.enabled", True, "false with env.reward='contact': a relabelled reward is "
                "recomputed from goals and would lose the contact waiver", related=("env.reward",))
        if self.her.enabled and self.action_repeat > 1:
            raise ConfigError(
                "her.enabled", True, "false with action_repeat > 1: FrameSkipTransform keeps "
                "only the last of the repeated steps, so a relabelled reward could not be "
                "recomputed exactly", related=("action_repeat",))

    @property
    def collector_frames_per_batch(self) -> int:
        """The collector's agent steps per batch (env steps over the action repeat)."""
        return max(self.collector.frames_per_batch // self.action_repeat, 1)


def algorithm_sections() -> dict[str, tuple[str, ...]]:
    """Each algorithm's own section (a :class:`TrainConfig` field) -> the algorithms that
    read it, in registration order (``moc``: MOC and its control, flat PPO)."""
    owners: dict[str, tuple[str, ...]] = {}
    for entry in ALGORITHMS.values():
        for name in entry.sections:
            owners[name] = (*owners.get(name, ()), entry.name)
    return owners


def _foreign(name: str, value, owners: tuple[str, ...], algorithm: str) -> ConfigError:
    """The error for another algorithm's section in a run: named by its first setting that
    differs from the default (``hiro.c``), else by the section."""
    default = type(value)()
    changed = [f for f in value.__dataclass_fields__ if getattr(value, f) != getattr(default, f)]
    key, shown = (f"{name}.{changed[0]}", getattr(value, changed[0])) if changed else (name, value)
    readers = " or ".join(f"algorithm={owner!r}" for owner in owners)
    return ConfigError(key, shown, f"absent with algorithm={algorithm!r} (only {readers} reads "
                       f"the {name} settings)")


# The fields of the configs that checkpoints held before the settings were nested
# (checkpoint version 1, up to commit a82926a): old field -> its key now. The other old
# fields (her.*, hiro.*, moc.*, adinfo.*) kept their paths; agent.total_steps is the
# horizon T the checkpoint records apart.
LEGACY_FIELDS = {
    "task": "env.task", "num_envs": "env.num_envs", "reward": "env.reward",
    "max_episode_steps": "env.max_episode_steps",
    "total_frames": "collector.total_frames", "frames_per_batch": "collector.frames_per_batch",
    "warmup_frames": "collector.warmup_frames", "collector_kind": "collector.kind",
    "collector_workers": "collector.workers", "collector_ray_address": "collector.ray_address",
    "low_updates_per_frame": "optim.low_updates_per_frame",
    "high_updates_per_frame": "optim.high_updates_per_frame",
    "discriminator_updates_per_frame": "optim.discriminator_updates_per_frame",
    "batch_size": "replay_buffer.batch_size", "buffer_size": "replay_buffer.size",
    "eval_interval": "eval.interval", "eval_episodes": "eval.episodes", "eval_envs": "eval.envs",
    "checkpoint_interval": "checkpoint.interval",
    "agent.option_dim": "scheduler.option_dim", "agent.k": "scheduler.k",
    "agent.discrete": "scheduler.discrete", "agent.termination": "scheduler.termination",
    "agent.eta": "scheduler.eta", "agent.ell": "scheduler.ell",
    "agent.incentive_sign": "scheduler.incentive_sign",
    "agent.incentive_in_target": "scheduler.incentive_in_target",
    "agent.beta_temperature": "scheduler.beta_temperature", "agent.beta_scale": "scheduler.beta_scale",
    "agent.xi": "scheduler.xi", "agent.cut_segments": "scheduler.cut_segments",
    "agent.eval_switch": "eval.switch",
    "agent.discriminator_input": "discriminator.input",
    "agent.discriminator_learn_std": "discriminator.learn_std",
    "agent.low_level_input": "low_level.input", "agent.low_level_action_scale": "low_level.action_scale",
    "agent.low_level_alpha": "low_level.alpha", "agent.low_level_skills": "low_level.skills",
    "agent.hidden": "network.hidden", "agent.gamma_high": "optim.gamma_high",
    "agent.gamma_low": "optim.gamma_low", "agent.tau": "optim.tau", "agent.lr": "optim.lr",
    "agent.alpha_init": "optim.alpha_init", "agent.target_entropy": "optim.target_entropy",
}


def is_legacy(d: dict) -> bool:
    """Whether ``d`` is a config of the checkpoints written before the settings were nested."""
    return "agent" in d and "env" not in d


def legacy_horizon(d: dict) -> int:
    """T of Eq. 8 in a checkpoint config written before the settings were nested."""
    return int(d["agent"].get("total_steps", d["total_frames"]))


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _nest(flat: dict) -> dict:
    out: dict = {}
    for key, value in flat.items():
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def from_legacy(d: dict) -> dict:
    """A config of the checkpoints written before the settings were nested, in the sections
    of now (a nested dict, retired settings dropped where they hold the value that behaves
    as the code does now; the other algorithms' sections, which such a run never read,
    dropped).

    Raises:
        ConfigError: a retired setting at any other value.
    """
    d = drop_retired(copy.deepcopy(d), {key: r.field for key, r in RETIRED.items()})
    flat = _flatten(d)
    flat.pop("agent.total_steps", None)
    return drop_foreign(_nest({LEGACY_FIELDS.get(key, key): value for key, value in flat.items()}))


def drop_foreign(d: dict) -> dict:
    """``d`` (a nested config dict) without the sections of algorithms other than its own:
    runs recorded before each algorithm's sections were its own held every one of them."""
    algorithm = d.get("algorithm", TrainConfig.algorithm)
    return {key: value for key, value in d.items()
            if algorithm in algorithm_sections().get(key, (algorithm,))}


def config_from_dict(d: dict) -> TrainConfig:
    """The :class:`TrainConfig` of a checkpoint's ``config`` (``dataclasses.asdict`` of one,
    or of the flat config of checkpoints written before the settings were nested).

    Raises:
        ConfigError: a key that is no setting, or a retired setting (:data:`RETIRED`) at
            anything but the value that behaves as the code does now.
    """
    d = from_legacy(d) if is_legacy(d) else drop_retired(copy.deepcopy(d))
    return from_dict(TrainConfig, d, unknown="absent: it is not a setting of TrainConfig")


__all__ = ["EVAL_SEED_OFFSET", "HER_STRATEGIES", "LEGACY_FIELDS", "RETIRED", "Retired", "TrainConfig",
           "algorithm_sections", "config_from_dict", "drop_foreign", "drop_retired", "from_legacy"]
