"""A HAS training loop built from TorchRL parts: collector, two replay buffers, three learners.

``train`` is what the recipes and the learning tests run. It reads straight through:

1. envs: the task with the :class:`OptionScheduler` transform, a separate eval env;
2. the agent (:class:`HASAgent`) and a TorchRL ``Collector`` running its policy;
3. per batch: update the input statistics, split into low- and high-level transitions
   (:class:`TransitionBuilder`), extend both replay buffers, set the incentive's global
   step, then run each learner its configured number of updates per collected frame;
4. every ``eval_interval`` iterations: deterministic evaluation episodes.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_has import _keys
from torchrl_has.agent import HASAgent, HASConfig
from torchrl_has.data import TransitionBuilder, option_run_lengths, switch_rate
from torchrl_has.envs import make_env
from torchrl_has.evaluation import evaluate, episode_metrics, first_episodes
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.transforms import OptionScheduler

log = logging.getLogger(__name__)

FETCH_EPISODE_STEPS = 50


@dataclass
class TrainConfig:
    """A training run. ``agent.total_steps`` (T of Eq. 8) is set to ``total_frames``.

    Attributes:
        task: a task of :data:`torchrl_has.envs.TASKS`.
        seed: seeds torch, numpy and the envs.
        total_frames: env steps of training.
        frames_per_batch: env steps per collector batch (all envs together).
        num_envs: envs stepped together by the collector.
        warmup_frames: env steps collected before the first update.
        low_updates_per_frame, high_updates_per_frame, discriminator_updates_per_frame:
            updates of each learner per collected env step (fractions accumulate).
        batch_size: replay sample size of every learner.
        buffer_size: low-level buffer capacity (env steps); the high level keeps
            ``buffer_size // k`` decision transitions.
        eval_interval: evaluate every this many collector iterations (and at the end).
        eval_episodes: deterministic episodes per evaluation (the paper: 20).
        eval_envs: envs of the evaluation env.
        agent: the :class:`HASConfig`.
    """

    task: str = "FetchReach"
    seed: int = 0
    total_frames: int = 6_000
    frames_per_batch: int = 50
    num_envs: int = 1
    warmup_frames: int = 1_000
    low_updates_per_frame: float = 0.5
    high_updates_per_frame: float = 0.25
    discriminator_updates_per_frame: float = 0.25
    batch_size: int = 256
    buffer_size: int = 1_000_000
    eval_interval: int = 20
    eval_episodes: int = 20
    eval_envs: int = 1
    agent: HASConfig = field(default_factory=HASConfig)

    def validate(self) -> None:
        """Raises a ValueError naming the first setting out of its range."""
        for name in ("total_frames", "frames_per_batch", "num_envs", "batch_size",
                     "buffer_size", "eval_interval", "eval_episodes", "eval_envs"):
            check_positive_int(name, getattr(self, name))
        check_positive_int("warmup_frames", self.warmup_frames, minimum=0)
        if self.frames_per_batch % self.num_envs:
            raise ValueError(
                f"frames_per_batch ({self.frames_per_batch}) must be a multiple of "
                f"num_envs ({self.num_envs})"
            )
        if self.warmup_frames >= self.total_frames:
            raise ValueError(
                f"warmup_frames ({self.warmup_frames}) must be < total_frames "
                f"({self.total_frames}): no update would run"
            )
        for name in ("low_updates_per_frame", "high_updates_per_frame",
                     "discriminator_updates_per_frame"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        self.agent.validate()


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)


def episode_limit(env) -> int:
    """The env's time limit in steps (Fetch: 50; the toy: its ``max_steps``)."""
    base = env.base_env
    return int(getattr(base, "max_steps", None) or FETCH_EPISODE_STEPS)


def make_has_env(task: str, agent: HASConfig, *, seed: int, num_envs: int):
    """The task's env with the HAS scheduler transform appended."""
    env = make_env(task, seed=seed, num_envs=num_envs)
    env.append_transform(OptionScheduler(agent.option_dim, agent.k, discrete=agent.discrete))
    return env


def make_agent(env, config: HASConfig) -> HASAgent:
    """A :class:`HASAgent` sized from the env's specs."""
    spec = env.observation_spec
    return HASAgent(
        config,
        obs_dim=spec[_keys.OBSERVATION].shape[-1],
        state_dim=spec[_keys.STATE].shape[-1],
        action_spec=env.full_action_spec[_keys.ACTION],
    )


class _Credit:
    """Turns a fractional number of updates per frame into whole updates per batch."""

    def __init__(self, per_frame: float) -> None:
        self.per_frame = per_frame
        self.credit = 0.0

    def __call__(self, frames: int) -> int:
        self.credit += self.per_frame * frames
        n = int(self.credit)
        self.credit -= n
        return n


def train(
    cfg: TrainConfig,
    *,
    log_metrics: Callable[[dict[str, float], int], None] | None = None,
    on_batch: Callable[[int, dict[str, float]], None] | None = None,
) -> dict:
    """Trains HAS and returns ``{"evals": [...], "final": {...}, "agent": agent}``.

    Args:
        cfg: the run's settings.
        log_metrics: called as ``log_metrics(metrics, step)`` with ``train/…``,
            ``eval/…``, ``has/…`` and ``time/…`` scalars (e.g. a TorchRL logger).
        on_batch: called after every collector batch with (frames, latest metrics), for a
            progress bar.
    """
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, total_steps=cfg.total_frames))
    cfg.validate()
    seed_everything(cfg.seed)
    env = make_has_env(cfg.task, cfg.agent, seed=cfg.seed, num_envs=cfg.num_envs)
    eval_env = make_has_env(cfg.task, cfg.agent, seed=cfg.seed + 10_000, num_envs=cfg.eval_envs)
    max_steps = episode_limit(env)
    agent = make_agent(env, cfg.agent)
    collector = Collector(
        env,
        agent.policy,
        frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_frames,
    )
    low_rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.buffer_size), batch_size=cfg.batch_size
    )
    high_rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(max(cfg.buffer_size // cfg.agent.k, 1)),
        batch_size=cfg.batch_size,
    )
    builder = TransitionBuilder(cfg.agent.k)
    credits = {
        "low": _Credit(cfg.low_updates_per_frame),
        "high": _Credit(cfg.high_updates_per_frame),
        "discriminator": _Credit(cfg.discriminator_updates_per_frame),
    }
    learners = {
        "low": (agent.update_low, low_rb),
        "high": (agent.update_high, high_rb),
        "discriminator": (agent.update_discriminator, low_rb),
    }
    log_metrics = log_metrics or (lambda metrics, step: None)
    evals: list[dict[str, float]] = []
    frames = 0
    latest: dict[str, float] = {}
    n_updates = dict.fromkeys(learners, 0)
    start = time.perf_counter()
    try:
        for it, batch in enumerate(collector):
            t0 = time.perf_counter()
            n = batch.numel()
            frames += n
            agent.set_training_step(frames)
            agent.observe(batch)
            low, high = builder(batch)
            low_rb.extend(low)
            if high.numel():
                high_rb.extend(high)
            metrics = _batch_metrics(batch)
            metrics["has/incentive"] = agent.termination.incentive()
            t1 = time.perf_counter()
            if frames >= cfg.warmup_frames:
                for name, (update, rb) in learners.items():
                    for _ in range(credits[name](n)):
                        if len(rb) < cfg.batch_size:
                            break
                        out = update(rb.sample())
                        n_updates[name] += 1
                        for key, value in out.items():
                            metrics[f"train/{name}/{key}"] = value
            t2 = time.perf_counter()
            metrics["time/collect_and_build"] = t1 - t0
            metrics["time/update"] = t2 - t1
            metrics["time/fps"] = frames / (t2 - start)
            last = frames >= cfg.total_frames
            if (it + 1) % cfg.eval_interval == 0 or last:
                result = evaluate(agent.policy, eval_env, cfg.eval_episodes, max_steps)
                result = {f"eval/{k}": v for k, v in result.items()}
                result["frames"] = frames
                evals.append(result)
                metrics.update(result)
                metrics["time/eval"] = time.perf_counter() - t2
            log_metrics(metrics, frames)
            latest = {**latest, **metrics}
            if on_batch is not None:
                on_batch(frames, latest)
    finally:
        collector.shutdown()
        eval_env.close()
    wall = time.perf_counter() - start
    tail = max(1, math.ceil(0.1 * len(evals)))
    final = {
        "frames": frames,
        "wall_clock_s": wall,
        "fps": frames / wall,
        "updates": n_updates,
        "final_success_rate": evals[-1]["eval/success_rate"],
        "terminal_success_rate": sum(e["eval/success_rate"] for e in evals[-tail:]) / tail,
    }
    return {"evals": evals, "final": final, "agent": agent}


def _batch_metrics(batch) -> dict[str, float]:
    """Training-episode and scheduling metrics of one collector batch."""
    metrics: dict[str, float] = {}
    done = batch.get(("next", _keys.DONE))
    if done.any():
        success = batch.get(("next", _keys.IS_SUCCESS))[done.squeeze(-1)]
        metrics["train/success_rate"] = success.float().mean().item()
    lengths = option_run_lengths(batch)
    if len(lengths):
        metrics["has/option_length"] = lengths.mean().item()
    rate = switch_rate(batch)
    if not math.isnan(rate):
        metrics["has/switch_rate"] = rate
    decision = batch.get(_keys.IS_DECISION).squeeze(-1) & ~batch.get(_keys.IS_INIT).squeeze(-1)
    if decision.any():
        beta = batch.get(_keys.BETA).squeeze(-1)[decision]
        metrics["has/beta_mean"] = beta.mean().item()
        metrics["has/beta_std"] = beta.std().item() if beta.numel() > 1 else 0.0
    return metrics


__all__ = ["TrainConfig", "train", "make_has_env", "make_agent", "episode_metrics", "first_episodes"]
