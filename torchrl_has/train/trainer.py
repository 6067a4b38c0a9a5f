"""The training loop: :class:`Trainer` (a run, its checkpoints and exact resume), and the
functions that run or read one."""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDictBase

from torchrl_has import _keys
from torchrl_has._torchrl import collector_carrier
from torchrl_has.agents import Agent, NonFiniteError
from torchrl_has.checkpoint import CHECKPOINT, load_checkpoint, read_checkpoint, save_checkpoint, to_plain
from torchrl_has.collectors import as_rows, make_collector
from torchrl_has.data import GoalRelabelBuffer, option_run_lengths, switch_rate
from torchrl_has.envs import PointMassEnv, has_object
from torchrl_has.evaluation import evaluate
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.settings import ConfigError
from torchrl_has.train.config import EVAL_SEED_OFFSET, TrainConfig, config_from_dict, is_legacy, legacy_horizon
from torchrl_has.train.factories import episode_limit, make_agent, make_buffer, make_train_env
from torchrl_has.train.state import env_state, load_env_state, rng_state, seed_everything, set_rng_state
from torchrl_has.transforms import OBJECT_MOVE_THRESHOLD

log = logging.getLogger(__name__)

# the acting agent alone, written at the end of a run (Trainer.export_policy)
POLICY_FILE = "policy.pt"
# 2: the config nested as the recipe's, and T of Eq. 8 beside it ("horizon"); version 1
# (flat config, T as agent.total_steps) still reads: only its config's form differs
CHECKPOINT_VERSION = 2
READABLE_VERSIONS = (1, 2)


class _Credit:
    """Turns a fractional number of updates per env step into whole updates per batch."""

    def __init__(self, per_frame: float) -> None:
        self.per_frame = per_frame
        self.credit = 0.0

    def __call__(self, frames: int) -> int:
        self.credit += self.per_frame * frames
        n = int(self.credit)
        self.credit -= n
        return n


class TrainingDiverged(RuntimeError):
    """A learner's loss or gradient turned non-finite; the run stops, its last checkpoint kept.

    Attributes: ``learner``, ``frames`` (the env step), ``checkpoint`` (the path holding the
    last good state, or ``None`` when none had been written yet).
    """

    #: recipes/train.py's exit code for this stop (docs/BAD_INPUTS.md)
    exit_code = 3

    def __init__(self, learner: str, what: str, frames: int, iteration: int, checkpoint: Path | None):
        self.learner, self.frames, self.checkpoint = learner, frames, checkpoint
        kept = (f"the last good state is in {checkpoint}" if checkpoint is not None
                else "no checkpoint had been written yet")
        super().__init__(f"non-finite {what} in learner {learner!r} at env step {frames} "
                         f"(iteration {iteration}); the run stopped, {kept}")


class TrainingStopped(KeyboardInterrupt):
    """The run was stopped by SIGINT/SIGTERM after writing a checkpoint.

    ``exit_code`` is the shell's convention for that signal (128 + its number: 130 for
    SIGINT, 143 for SIGTERM), so that a sweep tells a stopped run from a finished one.
    """

    def __init__(self, checkpoint: Path | None, signum: int = signal.SIGINT) -> None:
        super().__init__(f"training stopped; checkpoint written to {checkpoint}")
        self.checkpoint = checkpoint
        self.signum = int(signum)
        self.exit_code = 128 + self.signum


class Trainer:
    """One training run; ``run()`` trains, ``save``/``resume`` checkpoint it.

    Args:
        cfg: the run's settings (validated before anything is built).
        run_dir: where checkpoints go (``None``: no checkpoints).
        log_metrics: called as ``log_metrics(metrics, step)`` with ``train/…``, ``eval/…``,
            ``has/…`` and ``time/…`` scalars.
        on_batch: called after every batch with (env steps, latest metrics), for progress bars.
    """

    def __init__(
        self,
        cfg: TrainConfig,
        run_dir: str | Path | None = None,
        *,
        log_metrics: Callable[[dict[str, float], int], None] | None = None,
        on_batch: Callable[[int, dict[str, float]], None] | None = None,
    ) -> None:
        cfg = cfg.resolved()
        cfg.validate()
        self.cfg = cfg
        # T of Eq. 8: the budget the run starts with (a resume keeps it when it extends the run)
        self.horizon = cfg.collector.total_frames
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.log_metrics = log_metrics or (lambda metrics, step: None)
        self.on_batch = on_batch
        seed_everything(cfg.seed)
        self.env = make_train_env(cfg, seed=cfg.seed, num_envs=cfg.env.num_envs)
        self.eval_env = make_train_env(cfg, seed=cfg.seed + EVAL_SEED_OFFSET, num_envs=cfg.eval.envs)
        self.max_eval_steps = episode_limit(self.env, cfg.action_repeat, cfg.env.max_episode_steps)
        self.object_task = has_object(cfg.env.task)
        self.agent = make_agent(self.env, cfg)
        # one env per worker for the multi-process kinds (self.env then only gives the specs)
        self.collector = make_collector(
            cfg.collector.kind,
            functools.partial(make_train_env, cfg, num_envs=cfg.env.num_envs),
            self.agent.policy,
            frames_per_batch=cfg.collector_frames_per_batch,
            seed=cfg.seed,
            workers=cfg.collector.workers,
            env=self.env if cfg.collector.kind == "single" else None,
            ray_address=cfg.collector.ray_address,
        )
        read_keys = self.agent.sample_keys()
        self.buffers = {
            name: make_buffer(cfg, self.agent, name, read_keys.get(name))
            for name in sorted(set(self.agent.learners().values()))
        }
        optim = cfg.optim
        per_frame = {"low": optim.low_updates_per_frame, "sac": optim.low_updates_per_frame,
                     "high": optim.high_updates_per_frame,
                     "discriminator": optim.discriminator_updates_per_frame}
        self.credits = {name: _Credit(per_frame[name]) for name in self.agent.learners()}
        self.frames = 0
        self.iteration = 0
        self.evals: list[dict[str, float]] = []
        self.n_updates = dict.fromkeys(self.agent.learners(), 0)
        self._stop_signal: int | None = None
        # wall clock of the run before its last resume, and the start of the part since
        self.wall_clock_before = 0.0
        self._part_start: float | None = None

    # --- the loop --------------------------------------------------------------------------------
    def run(self) -> dict:
        """Trains until ``total_frames`` env steps; returns evaluations and final figures."""
        cfg = self.cfg
        handlers = self._install_signal_handlers()
        start = self._part_start = time.perf_counter()
        frames_at_start = self.frames
        try:
            collector_iter = iter(self.collector)
            while self.frames < cfg.collector.total_frames:
                t0 = time.perf_counter()
                batch = as_rows(next(collector_iter))
                t1 = time.perf_counter()
                steps = self._env_steps(batch)
                metrics = self._process(batch, steps)
                t2 = time.perf_counter()
                try:
                    metrics.update(self._updates(steps, batch))
                except NonFiniteError as err:
                    kept = self.checkpoint_path if self.checkpoint_path and self.checkpoint_path.exists() else None
                    raise TrainingDiverged(err.learner, err.what, self.frames, self.iteration, kept) from err
                if self.multi_process:
                    # workers act with the updated networks and norms, and the new step count
                    self.collector.update_policy_weights_()
                t3 = time.perf_counter()
                self.iteration += 1
                metrics["time/collect"] = t1 - t0
                metrics["time/process"] = t2 - t1
                metrics["time/update"] = t3 - t2
                metrics["time/fps"] = (self.frames - frames_at_start) / (t3 - start)
                last = self.frames >= cfg.collector.total_frames
                if self.iteration % cfg.eval.interval == 0 or last:
                    metrics.update(self._evaluate())
                self.log_metrics(metrics, self.frames)
                if self.on_batch is not None:
                    self.on_batch(self.frames, metrics)
                if self.run_dir is not None and (
                    last
                    or self._stop_signal is not None
                    or (cfg.checkpoint.interval and self.iteration % cfg.checkpoint.interval == 0)
                ):
                    self.save()
                    if last:
                        self.export_policy()
                if self._stop_signal is not None:
                    raise TrainingStopped(self.checkpoint_path, self._stop_signal)
        finally:
            self._restore_signal_handlers(handlers)
        wall = time.perf_counter() - start
        self._part_start = None
        return {"evals": self.evals,
                "final": self.final_figures(wall, self.frames - frames_at_start, frames_at_start)}

    def close(self) -> None:
        self.collector.shutdown()
        if self.multi_process:
            self.env.close()
        self.eval_env.close()

    @property
    def multi_process(self) -> bool:
        """Whether the envs step in worker processes (``multi_sync``, ``multi_async``, ``ray``)."""
        return self.cfg.collector.kind != "single"

    @property
    def wall_clock_s(self) -> float:
        """Training wall clock of the whole run so far, over every resume."""
        running = 0.0 if self._part_start is None else time.perf_counter() - self._part_start
        return self.wall_clock_before + running

    def final_figures(self, wall: float, frames_since_resume: int, frames_at_start: int = 0) -> dict:
        """The run's figures. ``wall_clock_s`` and ``fps`` cover the whole run (over every
        resume; NaN for a run resumed from a checkpoint that predates the count);
        ``since_resume`` holds those of the part since the last resume alone (the whole run
        if it never resumed)."""
        tail = max(1, math.ceil(0.1 * len(self.evals)))
        success = [e["eval/success_rate"] for e in self.evals]
        total_wall = self.wall_clock_before + wall
        return {
            "frames": self.frames,
            "wall_clock_s": total_wall,
            "fps": self.frames / total_wall if total_wall > 0 else float("nan"),
            "since_resume": {
                "from_frame": frames_at_start,
                "frames": frames_since_resume,
                "wall_clock_s": wall,
                "fps": frames_since_resume / wall if wall > 0 else float("nan"),
            },
            "updates": dict(self.n_updates),
            # the evaluations' share of the wall clock (NaN where one predates the count)
            "eval_wall_clock_s": sum(e.get("time/eval", float("nan")) for e in self.evals),
            "final_success_rate": success[-1],
            "terminal_success_rate": sum(success[-tail:]) / tail,
            "mean_success_rate": sum(success) / len(success),
        }

    def _env_steps(self, batch: TensorDictBase) -> int:
        """Env steps a batch took: action_repeat per agent step (TorchRL's frame skip runs
        every repeat, past an episode's end too)."""
        return batch.numel() * self.cfg.action_repeat

    def _process(self, batch: TensorDictBase, steps: int) -> dict[str, float]:
        self.frames += steps
        self.agent.set_training_step(self.frames)
        self.agent.observe(batch)
        for name, transitions in self.agent.transitions(batch).items():
            if transitions.batch_size.numel():  # TensorDict.numel() is 1 when empty
                self.buffers[name].extend(transitions)
        metrics = batch_metrics(batch, object_task=self.object_task)
        metrics.update(self.agent.step_metrics())
        return metrics

    def _updates(self, frames: int, batch: TensorDictBase | None = None) -> dict[str, float]:
        metrics: dict[str, float] = {}
        warm = self.frames >= self.cfg.collector.warmup_frames
        # on-policy learners (MOC's PPO) learn from the collected batch itself: the agent
        # keeps its rollout and returns {learner: (updates run, their metrics)}
        if batch is not None and warm:
            for name, (n, out) in self.agent.learn_on_policy(batch).items():
                self.n_updates[name] = self.n_updates.get(name, 0) + n
                if n:
                    metrics.update({f"train/{name}/{k}": v for k, v in out.items()})
        for name, buffer_name in self.agent.learners().items():
            n = self.credits[name](frames)
            rb = self.buffers[buffer_name]
            if not warm or len(rb) < self.cfg.replay_buffer.batch_size:
                continue
            for _ in range(n):
                out = self.agent.update(name, rb.sample())
                self.n_updates[name] += 1
            if n:
                metrics.update({f"train/{name}/{k}": v for k, v in out.items()})
        # the scheduling-side figures under has/ (log beta's spread: docs/DESIGN.md, "The switch probability (Eq. 4)")
        for src, dst in (("train/low/intrinsic_reward", "has/intrinsic_reward"),
                         ("train/discriminator/log_prob", "has/discriminator_log_prob"),
                         ("train/high/alpha", "has/alpha_high"),
                         ("train/high/gap_scale", "has/gap_scale"),
                         ("train/low/alpha", "has/alpha_low")):
            if src in metrics:
                metrics[dst] = metrics[src]
        return metrics

    def _evaluate(self) -> dict[str, float]:
        start = time.perf_counter()
        result = evaluate(self.agent.policy, self.eval_env, self.cfg.eval.episodes, self.max_eval_steps)
        result = {f"eval/{k}": v for k, v in result.items()}
        # this evaluation's wall clock, and the run's so far (over every resume): the time to
        # a success level (time/ keys: left out where seeded runs are compared)
        result["time/eval"] = time.perf_counter() - start
        result["time/wall_clock_s"] = self.wall_clock_s
        result["frames"] = self.frames
        self.evals.append(result)
        return result

    # --- stopping by signal -------------------------------------------------------------------
    def _install_signal_handlers(self):
        import threading

        if threading.current_thread() is not threading.main_thread():
            return {}

        def request_stop(signum, frame):
            if self._stop_signal is not None:  # a second Ctrl-C stops at once
                raise KeyboardInterrupt
            self._stop_signal = signum
            log.warning("signal %s: stopping after this batch and writing a checkpoint", signum)

        return {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}

    @staticmethod
    def _restore_signal_handlers(handlers) -> None:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)

    # --- checkpoints --------------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path | None:
        return None if self.run_dir is None else self.run_dir / CHECKPOINT

    def state_dict(self) -> dict:
        return {
            "version": CHECKPOINT_VERSION,
            "config": dataclasses.asdict(self.cfg),
            "horizon": self.horizon,
            "agent": self.agent.state_dict(),
            "optimizers": self.agent.optimizer_state_dict(),
            "builder": self.agent.builder_state(),
            "buffers": {name: rb.state_dict() for name, rb in self.buffers.items()},
            # the workers' envs are not saved: their episodes restart on a resume
            "collector": {} if self.multi_process else self.collector.state_dict(),
            "carrier": None if self.multi_process else collector_carrier(self.collector).clone(),
            "env": None if self.multi_process else env_state(self.env),
            "eval_env": env_state(self.eval_env),
            "frames": self.frames,
            "iteration": self.iteration,
            "evals": self.evals,
            "credits": {name: c.credit for name, c in self.credits.items()},
            "n_updates": self.n_updates,
            "wall_clock_s": self.wall_clock_s,
            "rng": rng_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        if state.get("version") not in READABLE_VERSIONS:
            raise ValueError(f"checkpoint version {state.get('version')} is none of {READABLE_VERSIONS}")
        self.agent.load_state_dict(state["agent"])
        self.agent.load_optimizer_state_dict(state["optimizers"])
        for name, rb in self.buffers.items():
            rb.load_state_dict(state["buffers"][name])
        if not self.multi_process:
            self.agent.load_builder_state(state["builder"])
            self.collector.load_state_dict(state["collector"], strict=False)
        # else: new worker processes number their trajectories from 0 again, so a kept step
        # could look continued by an unrelated episode; the builder starts empty instead
        if state["env"] is not None and isinstance(self.env.base_env, PointMassEnv):
            # The env's internal state is restorable (the toy): continue the saved
            # trajectories instead of the fresh ones the collector starts on load.
            load_env_state(self.env, state["env"])
            collector_carrier(self.collector).update(state["carrier"])
        else:
            # Fetch: the goals and object positions continue the saved sequence from the
            # next reset on (the episode the collector started on load is a fresh seed's).
            load_env_state(self.env, state["env"])
            # MuJoCo's state is not saved, so the episodes in flight restart; the
            # new trajectory ids make the TransitionBuilder drop the steps it kept, and
            # hindsight buffers drop the rows they held for those episodes' ends.
            for rb in self.buffers.values():
                if isinstance(rb, GoalRelabelBuffer):
                    dropped = rb.discard_unfinished()
                    if dropped:
                        log.info("resume: dropped %d rows of the restarted episodes", dropped)
        load_env_state(self.eval_env, state["eval_env"])
        self.frames = state["frames"]
        self.iteration = state["iteration"]
        self.evals = list(state["evals"])
        for name, credit in state["credits"].items():
            self.credits[name].credit = credit
        self.n_updates = dict(state["n_updates"])
        # checkpoints from before the count: the time before the resume is unknown
        self.wall_clock_before = float(state.get("wall_clock_s", float("nan")))
        self.agent.set_training_step(self.frames)
        set_rng_state(state["rng"])

    def export_policy(self, path: str | Path | None = None) -> Path:
        """Writes the acting agent alone to ``path`` (default ``<run_dir>/policy.pt``): the
        run's config and the agent's networks and normaliser statistics, without replay
        buffers, optimisers or RNG state (a few MB). :func:`load_trained` and
        ``recipes/evaluate.py`` read it like a run directory."""
        if path is None:
            if self.run_dir is None:
                raise ValueError("this Trainer has no run_dir: give the policy file's path")
            path = self.run_dir / POLICY_FILE
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(to_plain({"kind": "policy", "version": CHECKPOINT_VERSION,
                             "config": dataclasses.asdict(self.cfg), "frames": self.frames,
                             "agent": self.agent.state_dict()}), tmp)
        os.replace(tmp, path)
        return path

    def save(self) -> Path:
        """Writes the checkpoint (flushed to disk; the one it replaces kept as
        ``checkpoint.prev.pt``, so a crash mid-write leaves a complete one)."""
        if self.run_dir is None:
            raise ValueError("this Trainer has no run_dir to save to")
        for name, p in self.agent.named_parameters():
            if not torch.isfinite(p).all():
                raise RuntimeError(
                    f"non-finite parameter {name} at env step {self.frames}; not overwriting "
                    f"the last good checkpoint {self.checkpoint_path}"
                )
        return save_checkpoint(self.state_dict(), self.run_dir)

    @classmethod
    def resume(cls, run_dir: str | Path, *, total_frames: int | None = None, **kwargs) -> Trainer:
        """A Trainer continuing the run whose checkpoint is in ``run_dir``, with its own config.

        Reads ``checkpoint.pt``, or ``checkpoint.prev.pt`` when the latest is damaged
        (:func:`~torchrl_has.checkpoint.load_checkpoint`); nothing in ``run_dir`` is
        written here.

        Args:
            total_frames: extend (or keep) the run's budget. The interruption incentive
                keeps the horizon T the run was started with, so its schedule does not jump.
        """
        state, _ = load_checkpoint(run_dir)
        cfg = config_from_dict(state["config"])
        horizon = state.get("horizon") or (
            legacy_horizon(state["config"]) if is_legacy(state["config"]) else cfg.collector.total_frames)
        if total_frames is not None:
            check_positive_int("collector.total_frames", total_frames)
            if total_frames < state["frames"]:
                raise ConfigError("collector.total_frames", total_frames, f">= the {state['frames']} env "
                                  "steps this run has already trained")
            with_budget(cfg, total_frames).validate()
        # built with the horizon it started with (the checkpoint keeps it beside the budget)
        trainer = cls(with_budget(cfg, horizon), run_dir, **kwargs)
        trainer.cfg = with_budget(trainer.cfg, total_frames or cfg.collector.total_frames)
        trainer.load_state_dict(state)
        return trainer


def with_budget(cfg: TrainConfig, total_frames: int) -> TrainConfig:
    """``cfg`` with ``collector.total_frames`` set to ``total_frames``."""
    return dataclasses.replace(cfg, collector=dataclasses.replace(cfg.collector, total_frames=total_frames))


def train(cfg: TrainConfig, run_dir: str | Path | None = None, **kwargs) -> dict:
    """Builds a :class:`Trainer`, runs it and returns ``{"evals", "final", "agent"}``."""
    trainer = Trainer(cfg, run_dir, **kwargs)
    try:
        result = trainer.run()
    finally:
        trainer.close()
    result["agent"] = trainer.agent
    return result


def batch_metrics(batch: TensorDictBase, *, object_task: bool = False) -> dict[str, float]:
    """Training-episode and scheduling metrics of one collector batch.

    ``object_task``: the achieved goal is an object's position (Push, PickAndPlace, Slide),
    so ``train/object_move_rate`` is the share of env steps in which the object moved more
    than :data:`OBJECT_MOVE_THRESHOLD`: whether exploration touches the object at all.
    """
    metrics: dict[str, float] = {}
    # share of env steps that end with the goal condition holding: whether exploration
    # finds the reward at all (a high level that never sees it cannot learn: docs/DESIGN.md, "The env and its metrics")
    metrics["train/goal_visit_rate"] = batch.get(("next", _keys.IS_SUCCESS)).float().mean().item()
    if object_task:
        step = batch.get(("next", _keys.ACHIEVED_GOAL)) - batch.get(_keys.ACHIEVED_GOAL)
        metrics["train/object_move_rate"] = (step.norm(dim=-1) > OBJECT_MOVE_THRESHOLD).float().mean().item()
    done = batch.get(("next", _keys.DONE))
    if done.any():
        success = batch.get(("next", _keys.IS_SUCCESS))[done.squeeze(-1)]
        metrics["train/success_rate"] = success.float().mean().item()
    if _keys.OPTION not in batch.keys():
        return metrics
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


def load_trained(run_dir: str | Path) -> tuple[TrainConfig, Agent]:
    """The config and the trained agent of a run directory (from its ``checkpoint.pt``) or of
    a policy file (:meth:`Trainer.export_policy`).

    For analyses: the agent's ``policy`` acts as in training (use
    ``set_exploration_type(ExplorationType.DETERMINISTIC)`` for evaluation behaviour).
    """
    path = Path(run_dir)
    state = read_checkpoint(path) if path.is_file() else load_checkpoint(path)[0]
    cfg = config_from_dict(state["config"])
    env = make_train_env(cfg, seed=cfg.seed, num_envs=1)
    try:
        agent = make_agent(env, cfg)
    finally:
        env.close()
    agent.load_state_dict(state["agent"])
    return cfg, agent
