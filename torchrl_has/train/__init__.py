"""The training loop for HAS and the flat baselines, with checkpoints and exact resume.

:class:`Trainer` reads straight through (``run``):

1. envs: the task, with what the algorithm's agent needs appended (its entry in
   :data:`~torchrl_has.agents.ALGORITHMS`: :class:`OptionScheduler` for HAS,
   ``FrameSkipTransform`` for SACR), and a separate evaluation env;
2. the agent (an :class:`~torchrl_has.agents.Agent`) and a TorchRL ``Collector``;
3. per batch: update the input statistics, split into each learner's transitions, extend
   the replay buffers, set the interruption incentive's global step, run each learner its
   configured number of updates per collected env step (soft target updates inside);
4. every ``eval_interval`` iterations: deterministic evaluation episodes; every
   ``checkpoint_interval`` iterations, and when stopped by SIGINT/SIGTERM: a checkpoint.

A checkpoint holds everything the run depends on: modules, optimisers and entropy
coefficients, both replay buffers, the transition builder's kept steps, the collector's
counters and current env step, the toy env's internal state, the global step and every RNG,
so that on the CPU a resumed run produces the same metrics as an uninterrupted one.

The parts: :mod:`~torchrl_has.train.config` (the settings, in the sections of
:mod:`torchrl_has.config` and of each agent file), :mod:`~torchrl_has.train.factories`
(envs, agent and buffers of a run), :mod:`~torchrl_has.train.state` (RNG and env state) and
:mod:`~torchrl_has.train.trainer` (the loop).
"""

from torchrl_has.agents import make_has_env, make_hiro_env
from torchrl_has.checkpoint import CHECKPOINT
from torchrl_has.config import (
    CheckpointConfig,
    CollectorConfig,
    EnvConfig,
    EvalConfig,
    HER_STRATEGIES,
    HERConfig,
    NetworkConfig,
    OptimConfig,
    ReplayBufferConfig,
)
from torchrl_has.train.config import EVAL_SEED_OFFSET, RETIRED, TrainConfig, config_from_dict
from torchrl_has.train.factories import FETCH_EPISODE_STEPS, episode_limit, make_agent, make_buffer, make_train_env
from torchrl_has.train.state import rng_state, seed_everything, set_rng_state
from torchrl_has.train.trainer import (
    CHECKPOINT_VERSION,
    POLICY_FILE,
    Trainer,
    TrainingDiverged,
    TrainingStopped,
    batch_metrics,
    load_trained,
    train,
)

__all__ = [
    "CHECKPOINT", "CHECKPOINT_VERSION", "EVAL_SEED_OFFSET", "FETCH_EPISODE_STEPS", "HER_STRATEGIES",
    "CheckpointConfig", "CollectorConfig", "EnvConfig", "EvalConfig", "HERConfig", "NetworkConfig",
    "OptimConfig", "POLICY_FILE", "RETIRED", "ReplayBufferConfig", "TrainConfig", "Trainer", "TrainingDiverged",
    "TrainingStopped",
    "batch_metrics", "config_from_dict", "episode_limit", "load_trained", "make_agent", "make_buffer",
    "make_has_env", "make_hiro_env", "make_train_env", "rng_state", "seed_everything", "set_rng_state",
    "train",
]
