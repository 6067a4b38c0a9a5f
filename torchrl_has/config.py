"""The settings every algorithm shares, one dataclass per section of ``recipes/config.yaml``.

:class:`~torchrl_has.train.TrainConfig` nests them as the recipe's config does (``env``,
``collector``, ``replay_buffer``, ``optim``, ``network``, ``her``, ``checkpoint``, ``eval``),
beside the sections of its algorithm (HAS's ``scheduler``, ``low_level`` and
``discriminator``; ``hiro``, ``moc``, ``adinfo``), which each agent file defines. A field's
default is the recipe's default, its annotation the type the settings checks read
(:func:`~torchrl_has.settings.check_types`; a ``Literal`` lists the choices), and a
section's ``validate`` its ranges, so that a :class:`~torchrl_has.settings.ConfigError`
names the field within the section and the recipe reports it under the section's key
(``optim.lr``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from torchrl.data.replay_buffers.her import HindsightStrategy

from torchrl_has.collectors import COLLECTOR_KINDS
from torchrl_has.data import her_ratio
from torchrl_has.envs import REWARDS, _canonical_task
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.modules.termination import EVAL_SWITCHES
from torchrl_has.settings import ConfigError, check_range

HER_STRATEGIES = tuple(s.value for s in HindsightStrategy)


@dataclass
class EnvConfig:
    """The task and its envs.

    Attributes:
        task: a task of :data:`torchrl_has.envs.TASKS` (a Fetch task may carry its
            gymnasium-robotics suffix).
        num_envs: envs stepped together by the collector (per worker).
        reward: ``"goal"`` (the sparse goal reward, the first reading of the paper's
            Sec. 4.1) or ``"contact"`` (also no penalty on steps that move the object: the
            sentence read literally; object tasks, without hindsight relabelling); see
            :class:`~torchrl_has.transforms.ObjectContactReward`.
        reward_scale: the penalty per step while the goal does not hold (the paper's 0.1;
            1.0 is the env's own -1 / 0). Flat SAC and HAS (its high level's reward; the
            skills' intrinsic reward is the discriminator's) take it; the other algorithms'
            settings were chosen at 0.1 and refuse another. ``optim.alpha_init`` is on the
            reward's scale; HAS's switch (``scheduler.beta_scale=q_gap``) and incentive
            (added to the switch probability) do not read it.
        max_episode_steps: the time limit in env steps (``None``: the task's, 50 on Fetch).
            With the option step ``k`` not dividing it, an episode's last segment is shorter
            than ``k``; 51 with ``k = 3`` gives every segment ``k`` steps, as SACR's repeat
            of its last action does at the 50-step limit.
    """

    task: str = "FetchReach"
    num_envs: int = 1
    reward: Literal[REWARDS] = "goal"
    reward_scale: float = 0.1
    max_episode_steps: int | None = None

    def validate(self) -> None:
        _canonical_task(self.task)
        check_positive_int("num_envs", self.num_envs)
        check_range("reward_scale", self.reward_scale, 0, low_open=True)
        if self.max_episode_steps is not None:
            check_positive_int("max_episode_steps", self.max_episode_steps)


@dataclass
class CollectorConfig:
    """How env steps are collected.

    Attributes:
        total_frames: env steps of training (the same budget for every algorithm); also T,
            the horizon of the interruption incentive (Eq. 8).
        frames_per_batch: env steps per collector batch (all envs together).
        warmup_frames: env steps collected before the first update.
        kind: ``"single"`` (TorchRL's ``Collector``, in this process), ``"multi_sync"`` or
            ``"multi_async"`` (``MultiSyncCollector`` / ``MultiAsyncCollector``, ``workers``
            processes), or ``"ray"`` (``RayCollector``, ``workers`` Ray actors); see
            :mod:`torchrl_has.collectors`.
        workers: worker processes (actors) of the other kinds (1 for ``single``), each with
            ``env.num_envs`` envs.
        ray_address: the Ray cluster of ``kind="ray"`` (``"auto"``: this machine's;
            ``None``: a local one for the run).
    """

    total_frames: int = 10_000
    frames_per_batch: int = 50
    warmup_frames: int = 1_000
    kind: Literal[COLLECTOR_KINDS] = "single"
    workers: int = 1
    ray_address: str | None = None

    def validate(self) -> None:
        for name in ("total_frames", "frames_per_batch", "workers"):
            check_positive_int(name, getattr(self, name))
        if self.kind == "single" and self.workers != 1:
            raise ConfigError("workers", self.workers, "1 with kind='single' (multi_sync, multi_async "
                              "and ray run workers)", related=("kind",))
        if self.ray_address is not None and self.kind != "ray":
            raise ConfigError("ray_address", self.ray_address, "null unless kind='ray'", related=("kind",))
        check_positive_int("warmup_frames", self.warmup_frames, minimum=0)
        if self.warmup_frames >= self.total_frames:
            raise ConfigError("warmup_frames", self.warmup_frames,
                              f"< total_frames ({self.total_frames}) for any update to run",
                              related=("total_frames",))


@dataclass
class ReplayBufferConfig:
    """Attributes:
        size: the low-level (and flat) buffer's capacity in transitions; the high level
            keeps ``size // k`` (a 2-core CPU collects about 50k env steps an hour).
        batch_size: replay sample size of every learner.
    """

    size: int = 200_000
    batch_size: int = 256

    def validate(self) -> None:
        check_positive_int("size", self.size)
        check_positive_int("batch_size", self.batch_size)
        if self.batch_size > self.size:
            raise ConfigError("batch_size", self.batch_size, f"<= size ({self.size})", related=("size",))


@dataclass
class OptimConfig:
    """The learners' rates and discounts.

    Attributes:
        lr: Adam's learning rate of every HAS (and flat SAC) learner.
        low_updates_per_frame: updates of the low level (flat SAC: of SAC) per env step.
        high_updates_per_frame, discriminator_updates_per_frame: the other learners'.
        alpha_init: initial entropy coefficient of every SAC learner (0.1: the Fetch reward
            is -0.1 per step, and SAC's usual 1.0 would swamp it for thousands of updates).
        target_entropy: flat SAC's entropy target (``None``: TorchRL's ``-dim(A)``); a
            higher one keeps its tuned coefficient, and its exploration, up for longer.
            HAS's learners keep TorchRL's default.
        gamma_high: HAS's discount per decision; gamma_low: per env step (flat SAC's).
        tau: soft target update rate.
        critic_loss: the SAC critics' loss (flat SAC's and every HAS learner's), TorchRL's
            ``loss_function``: ``"smooth_l1"`` (TorchRL's default) or ``"l2"`` (the
            squared error, as most SAC implementations use).
        fast_sac: flat SAC's losses through
            :class:`~torchrl_has.objectives.fast.FastSACLoss` (the same math on plain
            tensors, about 1.5x faster per update here; ``docs/PERFORMANCE.md``), as HAS's
            learners always take them; ``False``: TorchRL's ``SACLoss`` as it is.
    """

    lr: float = 3e-4
    low_updates_per_frame: float = 0.5
    high_updates_per_frame: float = 0.25
    discriminator_updates_per_frame: float = 0.25
    alpha_init: float = 0.1
    target_entropy: float | None = None
    gamma_high: float = 0.99
    gamma_low: float = 0.99
    tau: float = 0.005
    critic_loss: Literal["smooth_l1", "l2"] = "smooth_l1"
    fast_sac: bool = False

    def validate(self) -> None:
        for name in ("low_updates_per_frame", "high_updates_per_frame", "discriminator_updates_per_frame"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ConfigError(name, value, "a finite number >= 0")
            check_range(name, value, 0)
        for name in ("gamma_high", "gamma_low", "tau"):
            check_range(name, getattr(self, name), 0, 1, low_open=True)
        for name in ("lr", "alpha_init"):
            check_range(name, getattr(self, name), 0, low_open=True)


@dataclass
class NetworkConfig:
    """Attributes:
        hidden: hidden layer sizes of every network (HAS's skills and discriminator may
            take their own: ``low_level.hidden``, ``discriminator.hidden``).
        observation_norm: the networks read the observation standardised by running
            statistics and clipped (the HER recipe's); ``False``: the raw observation (flat
            SAC and HAS, whose skills then read the raw state; the anchored skills'
            displacement keeps its scaling). The other algorithms always standardise.
    """

    hidden: tuple[int, ...] = (256, 256)
    observation_norm: bool = True

    def validate(self) -> None:
        check_hidden("hidden", self.hidden)


def check_hidden(name: str, hidden: tuple[int, ...] | None) -> None:
    """``hidden`` a non-empty list of positive layer sizes, or ``None`` (another's sizes)."""
    if hidden is None:
        return
    if not hidden:
        raise ConfigError(name, hidden, "a non-empty list of layer sizes")
    for size in hidden:
        check_positive_int(name, size)


@dataclass
class HERConfig:
    """Hindsight goal relabelling (:class:`~torchrl_has.data.GoalRelabelBuffer`), of the level
    that sees the env reward. Off by default: the paper's variants do not relabel.

    Attributes:
        enabled: relabel the flat SAC buffer, or HAS's high-level buffer.
        ratio: share of each sampled batch that is relabelled (``None``: 0.8; the HER
            paper's k relabels per transition are a share k / (k + 1)).
        strategy: where goals come from: ``"future"`` (a later step of the same episode),
            ``"final"``, ``"episode"`` or ``"random"`` (TorchRL's strategies).
    """

    enabled: bool = False
    ratio: float | None = None
    strategy: Literal[HER_STRATEGIES] = "future"

    @property
    def share(self) -> float:
        return her_ratio(self.ratio)

    def validate(self) -> None:
        if self.ratio is not None:
            check_range("ratio", self.ratio, 0, 1)


@dataclass
class CheckpointConfig:
    """Attributes:
        interval: checkpoint every this many collector iterations (0: only at the end and
            when stopped).
    """

    interval: int = 50

    def validate(self) -> None:
        check_positive_int("interval", self.interval, minimum=0)


@dataclass
class EvalConfig:
    """Attributes:
        interval: evaluate every this many collector iterations (and at the end).
        episodes: deterministic episodes per evaluation (the paper: 20).
        envs: envs of the evaluation env.
        switch: how HAS switches in evaluation: ``"sample"`` with probability beta, or
            ``"greedy"``: iff beta > 0.5.
    """

    interval: int = 20
    episodes: int = 20
    envs: int = 1
    switch: Literal[EVAL_SWITCHES] = "sample"

    def validate(self) -> None:
        for name in ("interval", "episodes", "envs"):
            check_positive_int(name, getattr(self, name))


#: the shared sections, by their key in the recipe's config
SECTIONS = {"env": EnvConfig, "collector": CollectorConfig, "replay_buffer": ReplayBufferConfig,
            "optim": OptimConfig, "network": NetworkConfig, "her": HERConfig,
            "checkpoint": CheckpointConfig, "eval": EvalConfig}

__all__ = ["CheckpointConfig", "CollectorConfig", "EnvConfig", "EvalConfig", "HERConfig", "HER_STRATEGIES",
           "NetworkConfig", "OptimConfig", "ReplayBufferConfig", "SECTIONS"]
