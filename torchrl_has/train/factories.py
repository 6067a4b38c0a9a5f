"""What a run is built from: its envs, its agent and its replay buffers, each made for
``TrainConfig.algorithm`` by that algorithm's registered entry."""

from __future__ import annotations

import math

from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_has.agents import ALGORITHMS, Agent, HASConfig
from torchrl_has.agents.has import build_has_agent
from torchrl_has.data import GoalRelabelBuffer, KeySelectingStorage
from torchrl_has.envs import GoalReward
from torchrl_has.train.config import TrainConfig

FETCH_EPISODE_STEPS = 50


def episode_limit(env, action_repeat: int = 1, max_episode_steps: int | None = None) -> int:
    """The env's time limit in agent steps: ``max_episode_steps`` (the one the env was made
    with) when given, else the one :func:`~torchrl_has.envs.make_env` recorded (the task's
    own: 50 on Fetch, 300 on the maze, the toy's ``max_steps``), else Fetch's 50."""
    steps = int(max_episode_steps or getattr(env, "time_limit", None) or FETCH_EPISODE_STEPS)
    return math.ceil(steps / action_repeat)


def make_train_env(cfg: TrainConfig, *, seed: int, num_envs: int):
    """The task's env with what ``cfg.algorithm``'s agent needs appended (HAS: the scheduler
    transform; HIRO: the goal transition; SACR: TorchRL's FrameSkipTransform)."""
    return ALGORITHMS[cfg.algorithm].make_env(cfg, seed=seed, num_envs=num_envs)


def make_agent(env, config: HASConfig | TrainConfig) -> Agent:
    """The agent for ``config`` (a :class:`HASConfig` builds HAS), sized from the env's specs."""
    if isinstance(config, HASConfig):
        return build_has_agent(config, env)
    return ALGORITHMS[config.algorithm].make_agent(config, env)


def make_buffer(cfg: TrainConfig, agent: Agent, name: str, read_keys=None) -> TensorDictReplayBuffer:
    """The replay buffer of ``agent``'s stream ``name`` (``"sac"``, ``"low"`` or ``"high"``),
    of the size the agent asks for (``Agent.buffer_capacity``).

    ``read_keys``: the keys its learners read (``Agent.sample_keys``); sampling then
    gathers only those (:class:`~torchrl_has.data.KeySelectingStorage`). Relabelling
    buffers read everything (the relabelling needs the goals).
    """
    batch_size = cfg.replay_buffer.batch_size
    capacity = agent.buffer_capacity(name, cfg.replay_buffer.size, batch_size)
    her = cfg.her
    # the level that sees the env reward (the low level's reward is intrinsic)
    relabel = her.enabled and name in ("sac", "high")
    storage = LazyTensorStorage(capacity) if relabel or read_keys is None else KeySelectingStorage(
        capacity, read_keys=read_keys)
    if relabel:
        return GoalRelabelBuffer(
            GoalReward(cfg.env.task, cfg.env.reward_scale), her_ratio=her.share, strategy=her.strategy,
            segment=name == "high", drop_cut=agent.relabel_drops_cut(name), storage=storage,
            batch_size=batch_size,
        )
    return TensorDictReplayBuffer(storage=storage, batch_size=batch_size)
