"""Tests of torchrl_has.transforms.contact: the contact reading of the Fetch reward."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_has.envs import PointMassEnv, goal_reward, make_env
from torchrl_has.settings import ConfigError
from torchrl_has.train import TrainConfig, make_train_env
from torchrl_has.transforms import OBJECT_MOVE_THRESHOLD, ObjectContactReward
from torchrl_has.settings import replace_settings


def _toy(threshold: float, batch=()) -> TransformedEnv:
    # The point mass's achieved goal is its position, which moves by 0.1 * action a step:
    # a stand-in object whose motion the test sets by hand.
    env = make_env("PointMass", seed=0, num_envs=1 if batch == () else batch[0])
    env.append_transform(ObjectContactReward(threshold))
    return env


def test_moved_steps_are_waived_and_others_keep_their_reward() -> None:
    env = _toy(0.05)
    td = env.reset()
    # displacements 0.1 * |a| * sqrt(2): 0, 0.042 (< 0.05, kept), 0.141 (> 0.05, waived)
    for scale, moved in ((0.0, False), (0.3, False), (1.0, True)):
        td["action"] = torch.full((2,), scale)
        out = env.step(td)
        step = (out["next", "achieved_goal"] - out["achieved_goal"]).norm()
        assert bool(out["next", "object_moved"]) is moved, (scale, float(step))
        expected = 0.0 if moved else float(goal_reward(out["next", "achieved_goal"],
                                                       out["next", "desired_goal"], "PointMass"))
        assert float(out["next", "reward"]) == expected
        td = out["next"]


def test_the_flag_is_false_at_reset_and_a_partial_reset_keeps_the_others() -> None:
    env = _toy(0.05, batch=(2,))
    td = env.reset()
    assert not td["object_moved"].any() and td["object_moved"].shape == (2, 1)
    td["action"] = torch.ones(2, 2)
    td = env.step(td)["next"]
    assert td["object_moved"].all()
    td["_reset"] = torch.tensor([[True], [False]])
    td = env.reset(td)
    assert td["object_moved"].squeeze(-1).tolist() == [False, True]


def test_specs_hold_on_a_toy_and_on_push() -> None:
    check_env_specs(_toy(0.05))
    env = make_env("FetchPush", seed=0, reward="contact")
    check_env_specs(env)
    assert env.observation_spec["object_moved"].dtype == torch.bool


def test_pushing_the_object_on_fetchpush_waives_exactly_the_moving_steps() -> None:
    env = make_env("FetchPush", seed=0, reward="contact")
    td = env.reset()
    moved, waived_right, kept_right = [], [], []
    for _ in range(40):
        # drive the gripper into the object: the state's slots 6:9 are object - gripper
        action = torch.zeros(4)
        action[:3] = (10 * td["state"][6:9]).clamp(-1, 1)
        td["action"] = action
        out = env.step(td)
        nxt = out["next"]
        step = (nxt["achieved_goal"] - out["achieved_goal"]).norm()
        flag = bool(nxt["object_moved"])
        assert flag == bool(step > OBJECT_MOVE_THRESHOLD)
        goal = float(goal_reward(nxt["achieved_goal"], nxt["desired_goal"], "FetchPush"))
        (waived_right if flag else kept_right).append(float(nxt["reward"]) == (0.0 if flag else goal))
        moved.append(flag)
        td = nxt
    assert any(moved) and not all(moved)  # the script reaches the object, and not at once
    assert all(waived_right) and all(kept_right)


def test_bad_settings_are_named() -> None:
    with pytest.raises(ValueError, match="threshold"):
        ObjectContactReward(0.0)
    with pytest.raises(ConfigError, match="reward"):
        make_env("FetchPush", reward="dense")
    with pytest.raises(ConfigError, match="has no object"):
        make_env("FetchReach", reward="contact")
    with pytest.raises(ConfigError, match="has no object"):
        replace_settings(TrainConfig(), {"env.task": "FetchReach", "env.reward": "contact"}).validate()
    cfg = replace_settings(TrainConfig(), {"env.task": "FetchPush", "env.reward": "contact"})
    cfg.her.enabled = True
    with pytest.raises(ConfigError, match="her.enabled"):
        cfg.validate()
    env = make_env("PointMass", seed=0)
    env.append_transform(ObjectContactReward(achieved_goal_key="no_such_key"))
    with pytest.raises(KeyError, match="no_such_key"):
        env.observation_spec


@pytest.mark.parametrize("algorithm", ["has", "sac", "hiro"])
def test_the_training_env_carries_the_contact_reading(algorithm: str) -> None:
    cfg = replace_settings(TrainConfig(), {"env.task": "FetchPush", "env.reward": "contact", "algorithm": algorithm})
    cfg.validate()
    env = make_train_env(cfg, seed=0, num_envs=1)
    assert any(isinstance(t, ObjectContactReward) for t in env.transform)
    plain = make_train_env(replace_settings(TrainConfig(), {"env.task": "FetchPush", "algorithm": algorithm}), seed=0, num_envs=1)
    assert not any(isinstance(t, ObjectContactReward) for t in plain.transform)
