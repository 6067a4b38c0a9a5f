"""HAS learns the PointMass toy: a short training run beats the random policy by far."""

from __future__ import annotations

import torch

from torchrl_has.envs import make_env
from torchrl_has.evaluation import episode_metrics, first_episodes
from torchrl_has.settings import replace_settings
from torchrl_has.train import TrainConfig, train

# The toy's state is a position without velocities: the discriminator reads the state
# difference (docs/DESIGN.md: "state" fails there), with a fixed std so the intrinsic reward's
# scale does not drift while the high level learns on top of the skills.
TOY = {
    "env.task": "PointMass", "env.num_envs": 4,
    "collector.total_frames": 4000, "collector.frames_per_batch": 32, "collector.warmup_frames": 500,
    "optim.low_updates_per_frame": 0.5, "optim.high_updates_per_frame": 0.5,
    "optim.discriminator_updates_per_frame": 0.25, "optim.lr": 1e-3, "optim.alpha_init": 0.1,
    "optim.gamma_high": 0.95, "replay_buffer.batch_size": 128,
    "eval.interval": 5, "eval.episodes": 40, "eval.envs": 40,
    "scheduler.option_dim": 2, "network.hidden": (64, 64),
    "discriminator.input": "state_difference", "discriminator.learn_std": False,
}


def toy_config(**overrides) -> TrainConfig:
    return replace_settings(TrainConfig(), {**TOY, **overrides})


def random_policy_success(episodes: int = 400, seed: int = 123) -> float:
    env = make_env("PointMass", num_envs=episodes, seed=seed)
    torch.manual_seed(seed)
    rollout = env.rollout(env.base_env.max_steps, break_when_any_done=False)
    return episode_metrics(first_episodes(rollout))["success_rate"]


def test_has_beats_the_random_policy_on_the_toy():
    random_success = random_policy_success()
    result = train(toy_config(seed=0))
    curve = [e["eval/success_rate"] for e in result["evals"]]
    assert result["final"]["updates"]["low"] > 0 and result["final"]["updates"]["high"] > 0
    # Deterministic evaluation on a fixed goal swings between near 0 and near 1 while the
    # two levels co-adapt, so the figure is the mean over the last quarter of evaluations.
    late = curve[-len(curve) // 4 :]
    success = sum(late) / len(late)
    # "well above": at least 0.5 absolute and three times the random policy's rate
    assert success >= max(0.5, 3 * random_success), (curve, random_success)
    # the first evaluations, before most updates, are not already that good
    assert curve[0] < success, curve
