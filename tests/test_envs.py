"""Tests of torchrl_has.envs: the Fetch factory and the PointMass toy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import check_env_specs

from torchrl_has.agents.hiro import subgoal_indices
from torchrl_has.envs import (
    FETCH_TASKS,
    TASKS,
    GoalReward,
    PointMassEnv,
    goal_reward,
    goal_threshold,
    has_object,
    is_point_mass,
    make_env,
    terminates_on_success,
)

# Fetch's raw observation / goal sizes per task.
FETCH_DIMS = {"FetchReach": (10, 3), "FetchPush": (25, 3)}


class ReplayActions:
    """A policy that plays a fixed sequence of actions (for reproducibility tests)."""

    def __init__(self, actions: torch.Tensor) -> None:
        self.actions = actions
        self.t = 0

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", self.actions[self.t])
        self.t += 1
        return td


def _check_keys(td: TensorDictBase, batch: tuple[int, ...], state_dim: int, goal_dim: int) -> None:
    """Checks the library's common keys, dtypes and shapes on a rollout (root and next)."""
    for sub in (td, td["next"]):
        for key, dim in (
            ("state", state_dim),
            ("achieved_goal", goal_dim),
            ("desired_goal", goal_dim),
            ("observation", state_dim + goal_dim),
        ):
            assert sub[key].dtype == torch.float32, key
            assert sub[key].shape == (*batch, dim), key
        torch.testing.assert_close(
            sub["observation"], torch.cat([sub["state"], sub["desired_goal"]], -1), rtol=0, atol=0
        )
        assert sub["is_success"].dtype == torch.float32
        assert sub["is_success"].shape == batch
        for key in ("done", "terminated", "truncated", "is_init"):
            assert sub[key].dtype == torch.bool, key
            assert sub[key].shape == (*batch, 1), key
        assert sub["step_count"].shape == (*batch, 1)
    assert td["next", "reward"].dtype == torch.float32
    assert td["next", "reward"].shape == (*batch, 1)


def _check_rewards(td: TensorDictBase, task: str, reward_scale: float) -> None:
    """Rewards are -scale/0, 0 exactly on success, and equal goal_reward on the goals."""
    nxt = td["next"]
    reward = nxt["reward"]
    scale = torch.tensor(reward_scale, dtype=torch.float32)
    assert ((reward == -scale) | (reward == 0)).all()
    distance = torch.linalg.vector_norm(nxt["achieved_goal"] - nxt["desired_goal"], dim=-1)
    goal_holds = distance <= goal_threshold(task)
    assert torch.equal(reward.squeeze(-1) == 0, goal_holds)
    assert torch.equal(nxt["is_success"] == 1, goal_holds)
    recomputed = goal_reward(nxt["achieved_goal"], nxt["desired_goal"], task, reward_scale)
    assert torch.equal(recomputed, reward)


# --------------------------------------------------------------------------- specs


@pytest.mark.parametrize("num_envs", [1, 3])
def test_pointmass_specs_and_keys(num_envs: int) -> None:
    env = make_env("PointMass", num_envs=num_envs, seed=0)
    check_env_specs(env)
    batch = () if num_envs == 1 else (num_envs,)
    assert env.batch_size == batch
    td = env.rollout(5)
    _check_keys(td, (*batch, 5), state_dim=2, goal_dim=2)
    assert torch.equal(td["state"], td["achieved_goal"])


@pytest.mark.parametrize("task", ["FetchPush", "FetchReach-v4"])
def test_fetch_single_specs_and_keys(task: str) -> None:
    env = make_env(task, seed=0)
    check_env_specs(env)
    assert env.batch_size == ()
    td = env.rollout(5)
    name = task.split("-")[0]
    _check_keys(td, (5,), *FETCH_DIMS[name])


def test_fetch_serial_specs_and_keys() -> None:
    env = make_env("FetchReach", num_envs=2, seed=0)
    check_env_specs(env)
    assert env.batch_size == (2,)
    td = env.rollout(4)
    _check_keys(td, (2, 4), *FETCH_DIMS["FetchReach"])
    _check_rewards(td, "FetchReach", 0.1)
    # Sub-envs are seeded differently.
    assert not torch.equal(td["desired_goal"][0, 0], td["desired_goal"][1, 0])


def test_fetch_parallel_specs_and_keys() -> None:
    env = make_env("FetchReach", num_envs=2, parallel=True, seed=0)
    try:
        check_env_specs(env)
        assert env.batch_size == (2,)
        td = env.rollout(4)
        _check_keys(td, (2, 4), *FETCH_DIMS["FetchReach"])
        _check_rewards(td, "FetchReach", 0.1)
    finally:
        env.close()


# --------------------------------------------------------------------------- rewards


def test_pointmass_rewards_match_goal() -> None:
    torch.manual_seed(0)
    reward_scale = 0.25
    env = make_env("PointMass", num_envs=64, seed=1, reward_scale=reward_scale)
    td = env.rollout(90, break_when_any_done=False)  # auto-resets: ~3 episodes per env
    _check_rewards(td, "PointMass", reward_scale)
    nxt = td["next"]
    # Both outcomes happen, and success is exactly termination.
    assert (nxt["reward"] == 0).any() and (nxt["reward"] < 0).any()
    assert torch.equal(nxt["terminated"].squeeze(-1), nxt["is_success"] == 1)
    assert not (nxt["terminated"] & nxt["truncated"]).any()


def test_fetch_rewards_match_goal() -> None:
    torch.manual_seed(0)
    env = make_env("FetchPush", seed=0, reward_scale=0.5)
    td = env.rollout(52, break_when_any_done=False)
    _check_rewards(td, "FetchPush", 0.5)
    # Fetch never terminates; the time limit truncates at 50 and then it auto-resets.
    nxt = td["next"]
    assert not nxt["terminated"].any()
    assert nxt["truncated"].squeeze(-1).nonzero().flatten().tolist() == [49]
    assert nxt["step_count"][49].item() == 50 and td["step_count"][50].item() == 0


def test_fetch_time_limit_is_a_setting() -> None:
    # 51 steps: k = 3 then divides the episode, as SACR's repeated last action makes it
    env = make_env("FetchReach", seed=0, max_episode_steps=51)
    nxt = env.rollout(53, break_when_any_done=False)["next"]
    assert nxt["truncated"].squeeze(-1).nonzero().flatten().tolist() == [50]
    assert not nxt["terminated"].any()


def test_pointmass_time_limit_is_its_max_steps() -> None:
    assert make_env("PointMass", max_episode_steps=9).base_env.max_steps == 9
    assert make_env("PointMass", max_episode_steps=9, max_steps=9).base_env.max_steps == 9
    with pytest.raises(ValueError, match="disagree"):
        make_env("PointMass", max_episode_steps=9, max_steps=7)


@pytest.mark.parametrize("limit", [0, -1, 2.5, True])
def test_bad_time_limit(limit) -> None:
    with pytest.raises(ValueError, match=r"max_episode_steps must be an int >= 1 or None"):
        make_env("PointMass", max_episode_steps=limit)


def test_pointmass_goal_reached_and_truncation() -> None:
    env = make_env("PointMass", num_envs=2, seed=0)
    td = env.reset()
    goal = td["desired_goal"]
    # Env 0 heads for the goal, env 1 stands still.
    direction = torch.nn.functional.normalize(goal - td["state"], dim=-1)
    action = torch.stack([direction[0], torch.zeros(2)])
    steps = []
    for _ in range(env.base_env.max_steps):
        td["action"] = action
        td = env.step(td)
        steps.append(td["next"].clone())
        if td["next", "done"].all():
            break
        td = env.step_mdp(td)
    first_done = [next(i for i, s in enumerate(steps) if s["done"][k]) for k in range(2)]
    # Env 0 reaches the goal (0.4, 0.4) in 5 steps of 0.1 and terminates with reward 0.
    assert first_done[0] < 6
    hit = steps[first_done[0]]
    assert hit["terminated"][0] and not hit["truncated"][0]
    assert hit["reward"][0].item() == 0 and hit["is_success"][0].item() == 1
    # Env 1 is truncated at max_steps, with a negative reward throughout.
    assert first_done[1] == env.base_env.max_steps - 1
    last = steps[first_done[1]]
    assert last["truncated"][1] and not last["terminated"][1]
    assert last["step_count"][1].item() == env.base_env.max_steps
    assert all(s["reward"][1].item() == pytest.approx(-0.1) for s in steps)


# --------------------------------------------------------------------------- resets and seeding


def test_pointmass_partial_reset() -> None:
    env = make_env("PointMass", num_envs=3, seed=0)
    td = env.reset()
    # Move away from the goal so that no env terminates.
    action = torch.tensor([[-1.0, 0.0], [0.0, -1.0], [-1.0, -1.0]])
    for _ in range(4):
        td["action"] = action
        td = env.step_mdp(env.step(td))
    assert not td["done"].any()
    before = td.clone()
    assert (before["state"].abs().amax(-1) > 0.3).all()

    td["_reset"] = torch.tensor([[False], [True], [False]])
    td = env.reset(td)
    # Env 1 alone is back near the origin with a fresh counter.
    assert td["state"][1].abs().max() <= 0.05
    assert td["step_count"][1].item() == 0
    for key in ("state", "observation", "achieved_goal", "desired_goal", "step_count"):
        assert torch.equal(td[key][[0, 2]], before[key][[0, 2]]), key
    # The env's internal state of the other envs is untouched: a zero action keeps them put.
    td["action"] = torch.zeros(3, 2)
    nxt = env.step(td)["next"]
    assert torch.equal(nxt["state"][[0, 2]], before["state"][[0, 2]])
    assert nxt["step_count"].flatten().tolist() == [5, 1, 5]


def test_pointmass_random_goal_partial_reset() -> None:
    env = make_env("PointMass", num_envs=4, seed=0, random_goal=True, goal_range=(-0.7, 0.7))
    td = env.reset()
    goals = td["desired_goal"].clone()
    assert (goals.abs() <= 0.7).all()
    assert not torch.equal(goals[0], goals[1])
    td["_reset"] = torch.tensor([[True], [False], [False], [False]])
    td = env.reset(td)
    assert not torch.equal(td["desired_goal"][0], goals[0])
    assert torch.equal(td["desired_goal"][1:], goals[1:])
    assert torch.equal(td["observation"][..., 2:], td["desired_goal"])


def _replay(env: EnvBase, actions: torch.Tensor) -> TensorDictBase:
    return env.rollout(len(actions), ReplayActions(actions), break_when_any_done=False)


def test_pointmass_seeding() -> None:
    actions = torch.rand(40, 5, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1
    kwargs = dict(num_envs=5, random_goal=True)
    a = _replay(make_env("PointMass", seed=7, **kwargs), actions)
    b = _replay(make_env("PointMass", seed=7, **kwargs), actions)
    c = _replay(make_env("PointMass", seed=8, **kwargs), actions)
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert torch.equal(a["next", "reward"], b["next", "reward"])
    assert not torch.equal(a["next", "observation"], c["next", "observation"])
    # The seed fixes the env's own generator; torch's global one does not matter.
    torch.manual_seed(123)
    d = _replay(make_env("PointMass", seed=7, **kwargs), actions)
    assert torch.equal(a["next", "observation"], d["next", "observation"])


def test_fetch_seeding() -> None:
    actions = torch.rand(8, 4, generator=torch.Generator().manual_seed(0)) * 2 - 1
    a = _replay(make_env("FetchReach", seed=3), actions)
    b = _replay(make_env("FetchReach", seed=3), actions)
    c = _replay(make_env("FetchReach", seed=4), actions)
    assert torch.equal(a["observation"], b["observation"])
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert torch.equal(a["next", "reward"], b["next", "reward"])
    assert not torch.equal(a["desired_goal"], c["desired_goal"])


# --------------------------------------------------------------------------- goal_reward


def test_goal_reward() -> None:
    achieved = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.049], [0.0, 0.051, 0.0]])
    reward = goal_reward(achieved, torch.zeros(3), "FetchSlide-v4", reward_scale=0.2)
    assert reward.shape == (3, 1) and reward.dtype == torch.float32
    assert reward.flatten().tolist() == pytest.approx([0.0, 0.0, -0.2])
    # Leading batch dims are kept; the threshold can be overridden.
    point = torch.full((4, 5, 2), 0.1)
    assert goal_reward(point, torch.zeros(2), "PointMass").shape == (4, 5, 1)
    assert (goal_reward(point, torch.zeros(2), "PointMass", threshold=0.1) == -0.1).all()
    # Hindsight: the achieved goal as desired goal always gives 0.
    assert (goal_reward(achieved, achieved, "FetchPush") == 0).all()
    assert {goal_threshold(t) for t in FETCH_TASKS} == {0.05}
    assert goal_threshold("PointMass") == PointMassEnv.DEFAULT_GOAL_RADIUS


# --------------------------------------------------------------------------- argument checks


def test_unknown_task() -> None:
    for bad in ("FetchPush-v1", "Pendulum-v1", "pointmass", 3):
        with pytest.raises(ValueError, match="task must be one of") as info:
            make_env(bad)  # type: ignore[arg-type]
        for name in TASKS:
            assert name in str(info.value)
    with pytest.raises(ValueError, match="task must be one of"):
        goal_reward(torch.zeros(2), torch.zeros(2), "Ant")


@pytest.mark.parametrize("num_envs", [0, -2, 1.5])
def test_bad_num_envs(num_envs) -> None:
    with pytest.raises(ValueError, match=r"num_envs must be an int >= 1"):
        make_env("PointMass", num_envs=num_envs)


@pytest.mark.parametrize("reward_scale", [0.0, -0.1, float("nan")])
def test_bad_reward_scale(reward_scale: float) -> None:
    with pytest.raises(ValueError, match=r"reward_scale must be a finite number > 0"):
        make_env("PointMass", reward_scale=reward_scale)


def test_toy_kwargs() -> None:
    with pytest.raises(TypeError, match="goal_radius"):
        make_env("FetchReach", goal_radius=0.1)
    with pytest.raises(ValueError, match="goal_radius must be > 0"):
        make_env("PointMass", goal_radius=0.0)
    env = make_env("PointMass", goal=(-0.5, 0.2), max_steps=7)
    assert env.base_env.max_steps == 7
    assert env.reset()["desired_goal"].tolist() == pytest.approx([-0.5, 0.2])
    # PointMass batches natively: parallel is ignored.
    env = make_env("PointMass", num_envs=2, parallel=True)
    assert isinstance(env.base_env, PointMassEnv) and env.batch_size == (2,)


# --------------------------------------------------------------------------- defaults


def test_pointmass_random_policy_success_rate() -> None:
    """A random policy succeeds sometimes (~9%), but rarely: the defaults give a usable signal."""
    torch.manual_seed(0)
    env = make_env("PointMass", num_envs=1000, seed=0)
    max_steps = env.base_env.max_steps
    td = env.rollout(max_steps, break_when_any_done=False)
    done = td["next", "done"].squeeze(-1)
    assert done.any(-1).all()  # every env's first episode ends within max_steps
    first = done.to(torch.int64).argmax(-1, keepdim=True)
    success = td["next", "terminated"].squeeze(-1).gather(1, first).float().mean().item()
    assert 0.04 <= success <= 0.15


# --------------------------------------------------------------------------- the defaults' suite


def test_pointmass_far_is_the_toy_with_its_settings() -> None:
    env = make_env("PointMassFar", seed=0)
    check_env_specs(env)
    base = env.base_env
    assert isinstance(base, PointMassEnv)
    assert (base.max_steps, base.goal_radius, base.random_goal, base.goal_range) == (100, 0.1, True, (0.5, 0.9))
    assert env.time_limit == 100 and goal_threshold("PointMassFar") == 0.1
    goals = torch.stack([env.reset()["desired_goal"] for _ in range(50)])
    assert goals.min() >= 0.5 and goals.max() <= 0.9 and goals.std(0).min() > 0.05
    # an argument still overrides the task's setting, and max_episode_steps its time limit
    assert make_env("PointMassFar", goal_radius=0.2).base_env.goal_radius == 0.2
    assert make_env("PointMassFar", max_episode_steps=40).time_limit == 40
    assert terminates_on_success("PointMassFar") and not has_object("PointMassFar")


def test_pointmass_far_rewards_match_goal() -> None:
    env = make_env("PointMassFar", num_envs=64, seed=1)
    td = env.rollout(100, break_when_any_done=False)
    nxt = td["next"]
    assert torch.equal(nxt["reward"], GoalReward("PointMassFar")(nxt["achieved_goal"], nxt["desired_goal"]))
    assert torch.equal(nxt["reward"] == 0, nxt["terminated"])


def test_point_maze_keys_rewards_and_success() -> None:
    env = make_env("PointMaze_UMaze", seed=0)
    check_env_specs(env)
    assert env.time_limit == 300 and goal_threshold("PointMaze_UMaze") == 0.45
    assert terminates_on_success("PointMaze_UMaze") and not is_point_mass("PointMaze_UMaze")
    td = env.rollout(5)
    _check_keys(td, (5,), state_dim=4, goal_dim=2)
    # the goal reached: is_success 1, reward 0 and the episode terminated, as on the toy;
    # elsewhere -0.1 (the maze's own 0 / 1 put on the library's scale)
    gym_env = env.base_env._env.unwrapped
    td = env.reset()
    gym_env.point_env.set_state(
        np.array([*td["desired_goal"].tolist()]), np.zeros(2))
    td = env.step(td.set("action", torch.zeros(2)))["next"]
    assert td["is_success"].item() == 1.0 and td["reward"].item() == 0.0 and td["terminated"].item()
    assert torch.equal(GoalReward("PointMaze_UMaze")(td["achieved_goal"], td["desired_goal"]), td["reward"])
    far = GoalReward("PointMaze_UMaze")(td["desired_goal"] + 1.0, td["desired_goal"])
    assert far.item() == pytest.approx(-0.1)


def test_point_maze_seeding() -> None:
    actions = torch.rand(20, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1
    a, b = (make_env("PointMaze_UMaze", seed=3).rollout(20, ReplayActions(actions), break_when_any_done=False)
            for _ in range(2))
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    c = make_env("PointMaze_UMaze", seed=4).rollout(20, ReplayActions(actions), break_when_any_done=False)
    assert not torch.equal(a["next", "desired_goal"], c["next", "desired_goal"])


def test_ant_maze_state_puts_the_position_first_and_rewards_match_goal() -> None:
    env = make_env("AntMaze_UMaze", seed=0)
    check_env_specs(env)
    assert env.time_limit == 700 and goal_threshold("AntMaze_UMaze") == 0.45
    assert terminates_on_success("AntMaze_UMaze") and not is_point_mass("AntMaze_UMaze")
    td = env.rollout(5)
    # the body's 27 coordinates (contact forces left out) behind the x-y position
    _check_keys(td, (5,), state_dim=29, goal_dim=2)
    assert torch.equal(td["next", "state"][..., :2], td["next", "achieved_goal"])
    assert torch.equal(GoalReward("AntMaze_UMaze")(td["next", "achieved_goal"], td["next", "desired_goal"]),
                       td["next", "reward"])
    at_goal = GoalReward("AntMaze_UMaze")(td["next", "desired_goal"], td["next", "desired_goal"])
    assert torch.equal(at_goal, torch.zeros_like(at_goal))
    assert subgoal_indices("AntMaze_UMaze") == [0, 1]
