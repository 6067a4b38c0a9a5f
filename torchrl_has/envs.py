"""Environments for HAS: the four gymnasium-robotics Fetch tasks, gymnasium-robotics'
``PointMaze_UMaze`` and ``AntMaze_UMaze``, and a 2-D point-mass toy (two settings of it: ``PointMass`` and the harder
``PointMassFar``).

Every environment built by :func:`make_env` exposes the same float32 keys, so that
the rest of the library (policies, discriminator, hindsight relabelling) never needs
to know which task it runs on:

* ``"observation"``: ``cat(state, desired_goal)``, what the agent sees;
* ``"state"``: the goal-free observation (Fetch's raw ``observation`` vector, the
  point maze's position and velocity, the ant's x-y position then its body's 27 joint
  coordinates and velocities, the toy's position), which the skill discriminator reads;
* ``"achieved_goal"`` / ``"desired_goal"``: the goal-space vectors;
* ``"is_success"``: a per-env scalar (shape = env batch shape);
* ``"reward"`` (``[*batch, 1]``), ``"done"`` / ``"terminated"`` / ``"truncated"``
  (``[*batch, 1]`` bool), ``"step_count"`` (:class:`~torchrl.envs.StepCounter`) and
  ``"is_init"`` (:class:`~torchrl.envs.InitTracker`).

The reward follows the paper's sparse convention: ``-reward_scale`` on every step
unless the goal condition holds, then ``0``. :func:`goal_reward` recomputes it from
goals, for hindsight relabelling.

Observation normalisation is deliberately left out: the networks normalise their
inputs themselves.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import (
    CatTensors,
    Compose,
    DoubleToFloat,
    EnvBase,
    ExcludeTransform,
    InitTracker,
    ParallelEnv,
    RenameTransform,
    RewardScaling,
    SerialEnv,
    StepCounter,
    Transform,
    TransformedEnv,
)

from torchrl_has.settings import ConfigError
from torchrl_has.transforms.contact import ObjectContactReward

__all__ = [
    "FETCH_TASKS",
    "MAZE_TASKS",
    "POINT_MASS_TASKS",
    "REWARDS",
    "TASKS",
    "GoalReward",
    "PointMassEnv",
    "goal_reward",
    "goal_threshold",
    "has_object",
    "is_point_mass",
    "make_env",
    "task_time_limit",
    "terminates_on_success",
]

FETCH_TASKS: tuple[str, ...] = ("FetchReach", "FetchPush", "FetchPickAndPlace", "FetchSlide")
# The toy's tasks: PointMassEnv keyword arguments. PointMassFar is the harder goal task of the
# defaults' suite: 100-step episodes, a goal drawn per episode at least 0.7 from the start (each
# coordinate in [0.5, 0.9]) and a goal disc of radius 0.1. Uniform random actions reach it in
# 5.2% of 2,000 episodes, the zero action never (recipes/chance.py --task PointMassFar).
POINT_MASS_TASKS: dict[str, dict[str, Any]] = {
    "PointMass": {},
    "PointMassFar": {"max_steps": 100, "random_goal": True, "goal_range": (0.5, 0.9), "goal_radius": 0.1},
}
# gymnasium-robotics' point in a U-shaped maze, sparse reward, episodic (continuing_task=False:
# the episode ends at the goal, as the toy's does); start and goal are drawn per episode among
# the maze's free cells. Its goal radius (0.45) is in PointMazeEnv.compute_reward.
MAZE_TASKS: dict[str, str] = {"PointMaze_UMaze": "PointMaze_UMaze-v3", "AntMaze_UMaze": "AntMaze_UMaze-v5"}
# The ant in the same U-shaped maze (the HIRO and HRAC papers' benchmark family; here start
# and goal are drawn per episode, as for the point, not HIRO's fixed start), 700-step
# episodes. Its observation leaves out the x-y position (that is the achieved goal), so the
# state puts the position first: state[:2] is the ant's position, as it is the point's.
# Contact forces are left out of the observation (v5's default puts 78 of them in; v4's 27
# coordinates are the ones HIRO's ant observed).
_MAZE_KWARGS: dict[str, dict[str, Any]] = {"AntMaze_UMaze": {"include_cfrc_ext_in_observation": False}}
_POSITION_FIRST_TASKS: tuple[str, ...] = ("AntMaze_UMaze",)
_MAZE_GOAL_RADIUS = 0.45
TASKS: tuple[str, ...] = FETCH_TASKS + tuple(POINT_MASS_TASKS) + tuple(MAZE_TASKS)
# goal: the sparse goal reward (the first reading of Sec. 4.1, docs/DESIGN.md "The reward (Sec. 4.1)"); contact: also no penalty on
# steps that move the object (the sentence read literally; object tasks only)
REWARDS: tuple[str, ...] = ("goal", "contact")

# The gymnasium-robotics version suffix of the MuJoCo (not mujoco-py) Fetch tasks.
_FETCH_VERSION = "v4"
# ``distance_threshold`` of all four Fetch tasks in gymnasium_robotics/envs/fetch/*.py.
_FETCH_DISTANCE_THRESHOLD = 0.05
# gymnasium-robotics' registered time limit of the Fetch tasks
_FETCH_EPISODE_STEPS = 50


def _canonical_task(task: str) -> str:
    """Maps ``"FetchPush"`` / ``"FetchPush-v4"`` / ``"PointMass"`` to its name in :data:`TASKS`."""
    if isinstance(task, str):
        if task in TASKS:
            return task
        name, sep, version = task.rpartition("-")
        if sep and version == _FETCH_VERSION and name in FETCH_TASKS:
            return name
    raise ConfigError("task", task, f"one of {TASKS} (a Fetch task may carry its "
                      f"gymnasium-robotics suffix, e.g. 'FetchPush-{_FETCH_VERSION}')")


def is_point_mass(task: str) -> bool:
    """Whether the task is a setting of the :class:`PointMassEnv` toy.

    Example:
        >>> is_point_mass("PointMassFar"), is_point_mass("FetchReach")
        (True, False)
    """
    return _canonical_task(task) in POINT_MASS_TASKS


def terminates_on_success(task: str) -> bool:
    """Whether reaching the goal ends the episode (the toy and the maze; Fetch episodes are
    only truncated), so that relabelled transitions recompute their termination too."""
    task = _canonical_task(task)
    return task in POINT_MASS_TASKS or task in MAZE_TASKS


def has_object(task: str) -> bool:
    """Whether the task's achieved goal is an object's position (Push, PickAndPlace, Slide)
    rather than the gripper's (Reach) or the point mass's.

    Example:
        >>> has_object("FetchPush-v4"), has_object("FetchReach")
        (True, False)
    """
    return _canonical_task(task) in ("FetchPush", "FetchPickAndPlace", "FetchSlide")


def check_reward(reward: str, task: str) -> None:
    """Raises a :class:`~torchrl_has.settings.ConfigError` unless ``reward`` is one of
    :data:`REWARDS` and applies to ``task`` (``"contact"`` needs an object)."""
    if reward not in REWARDS:
        raise ConfigError("reward", reward, f"one of {REWARDS}")
    if reward == "contact" and not has_object(task):
        raise ConfigError("reward", reward, "'goal' when task has no object (the contact reading "
                          "waives the penalty where the object moves; Push, PickAndPlace, Slide)",
                          related=("task",))


def goal_threshold(task: str) -> float:
    """Returns the distance under which a task counts its goal as reached.

    Args:
        task: a name from :data:`TASKS`, or a Fetch id such as ``"FetchPush-v4"``.

    Returns:
        Fetch's ``distance_threshold`` (0.05 for all four tasks), the maze's 0.45, or the
        goal radius of the toy's setting (:data:`POINT_MASS_TASKS`).

    Example:
        >>> goal_threshold("FetchPush-v4")
        0.05
    """
    task = _canonical_task(task)
    if task in POINT_MASS_TASKS:
        return float(POINT_MASS_TASKS[task].get("goal_radius", PointMassEnv.DEFAULT_GOAL_RADIUS))
    if task in MAZE_TASKS:
        return _MAZE_GOAL_RADIUS
    return _FETCH_DISTANCE_THRESHOLD


def goal_reward(
    achieved_goal: torch.Tensor,
    desired_goal: torch.Tensor,
    task: str,
    reward_scale: float = 0.1,
    *,
    threshold: float | None = None,
) -> torch.Tensor:
    """Recomputes the env's sparse reward from goals (for hindsight relabelling).

    The reward is ``-reward_scale * (||achieved_goal - desired_goal|| > threshold)``,
    exactly what the envs built by :func:`make_env` return. (PointMass matches bit for bit;
    Fetch computes its distance in float64 before the float32 cast, so a distance
    within ~1e-7 of the threshold could in principle round the other way.)

    Args:
        achieved_goal: ``[..., goal_dim]`` achieved goals.
        desired_goal: ``[..., goal_dim]`` desired goals (broadcastable to ``achieved_goal``).
        task: a name from :data:`TASKS` or a Fetch id such as ``"FetchPush-v4"``.
        reward_scale: the ``reward_scale`` the env was built with.
        threshold: overrides the task's goal threshold (needed when a
            :class:`PointMassEnv` was built with a non-default ``goal_radius``).

    Returns:
        A ``[..., 1]`` float32 tensor with values in ``{-reward_scale, 0}``.

    Example:
        >>> ag = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.01]])
        >>> goal_reward(ag, torch.zeros(3), "FetchReach").squeeze(-1)
        tensor([0., 0.])
        >>> goal_reward(torch.ones(2), torch.zeros(2), "PointMass")
        tensor([-0.1000])
    """
    if threshold is None:
        threshold = goal_threshold(task)
    else:
        _canonical_task(task)  # still validate the task name
    distance = torch.linalg.vector_norm(achieved_goal - desired_goal, dim=-1, keepdim=True)
    # -1 scaled in float32, as RewardScaling does in the env, so values match bit for bit.
    scale = torch.tensor(reward_scale, dtype=torch.float32, device=distance.device)
    return torch.where(distance > threshold, -scale, torch.zeros((), device=distance.device))


class GoalReward:
    """The env's own reward as a function of goals, for hindsight relabelling.

    For the Fetch tasks and the maze it calls the gymnasium-robotics env's ``compute_reward``
    (in float64, as the env does) and scales it as :func:`make_env`'s ``RewardScaling`` does;
    for the toy it is :func:`goal_reward` with the toy's radius. On stored data with the
    stored goal it reproduces the env's rewards bit for bit (``tests/test_her.py``).

    Args:
        task: a name from :data:`TASKS` (or a Fetch id such as ``"FetchPush-v4"``).
        reward_scale: the ``reward_scale`` the env was built with.
        threshold: the toy's goal radius when it is not the default.

    Attributes:
        terminates_on_success: whether reaching the goal ends the episode (the toy and
            the maze: yes; Fetch: no, its episodes are only truncated), so that relabelled
            transitions can recompute their termination too.

    Example:
        >>> reward = GoalReward("PointMass")
        >>> reward(torch.tensor([[0.4, 0.4], [0.0, 0.0]]), torch.tensor([0.4, 0.4])).squeeze(-1)
        tensor([ 0.0000, -0.1000])
    """

    def __init__(self, task: str, reward_scale: float = 0.1, *, threshold: float | None = None):
        self.task = _canonical_task(task)
        self.reward_scale = float(reward_scale)
        self.threshold = threshold
        self.terminates_on_success = terminates_on_success(self.task)
        self._fetch = None

    def _compute_reward(self):
        if self._fetch is None:
            import gymnasium
            import gymnasium_robotics

            gymnasium.register_envs(gymnasium_robotics)
            name = MAZE_TASKS.get(self.task, f"{self.task}-{_FETCH_VERSION}")
            self._fetch = gymnasium.make(name, **_MAZE_KWARGS.get(self.task, {})).unwrapped
        return self._fetch.compute_reward

    def __call__(self, achieved_goal: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
        """``[..., 1]`` float32 rewards of reaching ``achieved_goal`` when ``desired_goal`` is asked."""
        if self.task in POINT_MASS_TASKS:
            return goal_reward(achieved_goal, desired_goal, self.task, self.reward_scale,
                               threshold=self.threshold)
        achieved_goal, desired_goal = torch.broadcast_tensors(achieved_goal, desired_goal)
        raw = self._compute_reward()(
            achieved_goal.detach().cpu().double().numpy(),
            desired_goal.detach().cpu().double().numpy(),
            None,
        )
        raw = torch.as_tensor(raw, dtype=torch.float32).reshape(*achieved_goal.shape[:-1], 1)
        # RewardScaling(loc, scale) in float32, as in the env stack
        scale = torch.tensor(self.reward_scale, dtype=torch.float32)
        loc = -scale if self.task in MAZE_TASKS else 0.0
        return (raw * scale + loc).to(achieved_goal.device)


class PointMassEnv(EnvBase):
    """A batched 2-D point mass that must reach a goal disc: a fast toy for the HAS pipeline.

    The position lives in ``[-1, 1]^2`` (clipped), starts uniformly within
    ``±start_noise`` of the origin and moves by ``step_size * action`` with
    ``action in [-1, 1]^2``. An episode *terminates* when the point is within
    ``goal_radius`` of the goal (reward ``0``, ``is_success = 1``); every other step
    gives reward ``-1``. After ``max_steps`` steps without success the episode is
    *truncated*. Like Fetch, the raw reward is ``-1/0``; :func:`make_env` scales it by
    ``reward_scale``.

    With the defaults (goal ``(0.4, 0.4)``, ``goal_radius=0.15``, ``step_size=0.1``,
    ``max_steps=30``), a uniformly random policy succeeds in about 9% of episodes
    (measured: 8.7% over 30,000 episodes), so there is a reward signal to explore
    with, but the task is far from solved (a good policy needs 5 steps).

    All state (position, goal, step counter) is kept in tensors of shape
    ``batch_size``; steps and (partial) resets are vectorised. A reset with a
    ``"_reset"`` mask only resets the masked envs. Randomness comes from a
    ``torch.Generator`` seeded by :meth:`set_seed`.

    Output keys: ``"state"`` and ``"achieved_goal"`` (the position, 2),
    ``"desired_goal"`` (2), ``"observation"`` (``cat(position, goal)``, 4),
    ``"is_success"`` (shape ``batch_size``; 0 after a reset: success is a property of a
    transition), ``"reward"``, ``"done"``, ``"terminated"``, ``"truncated"``.

    Args:
        batch_size: the batch of independent point masses (default: a single one).
        goal: the fixed goal, used when ``random_goal`` is ``False``.
        goal_radius: distance to the goal under which the episode is a success.
        step_size: displacement per unit of action.
        max_steps: episode length after which the episode is truncated.
        start_noise: half-width of the uniform noise on the start position.
        random_goal: if ``True``, sample a goal per episode, each coordinate uniform in
            ``goal_range``.
        goal_range: ``(low, high)`` of the sampled goal coordinates.
        device: the torch device of the env.
        seed: seed of the env's generator; if ``None``, it is drawn from torch's global
            generator (so ``torch.manual_seed`` makes the env reproducible too).

    Example:
        >>> env = PointMassEnv(batch_size=[4], seed=0)
        >>> td = env.rollout(5)
        >>> td["next", "observation"].shape
        torch.Size([4, 5, 4])
    """

    DEFAULT_GOAL_RADIUS = 0.15
    DEFAULT_MAX_STEPS = 30

    def __init__(
        self,
        *,
        batch_size: int | Sequence[int] | torch.Size = (),
        goal: Sequence[float] = (0.4, 0.4),
        goal_radius: float = DEFAULT_GOAL_RADIUS,
        step_size: float = 0.1,
        max_steps: int = DEFAULT_MAX_STEPS,
        start_noise: float = 0.05,
        random_goal: bool = False,
        goal_range: tuple[float, float] = (-0.8, 0.8),
        device: str | torch.device = "cpu",
        seed: int | None = None,
    ) -> None:
        if isinstance(batch_size, int):
            batch_size = (batch_size,)
        batch_size = torch.Size(batch_size)
        super().__init__(device=device, batch_size=batch_size)
        if len(goal) != 2 or not all(-1.0 <= float(g) <= 1.0 for g in goal):
            raise ValueError(f"goal must be 2 coordinates in [-1, 1]; got {goal!r}.")
        if not goal_radius > 0:
            raise ValueError(f"goal_radius must be > 0; got {goal_radius!r}.")
        if not step_size > 0:
            raise ValueError(f"step_size must be > 0; got {step_size!r}.")
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"max_steps must be an int >= 1; got {max_steps!r}.")
        if not 0 <= start_noise <= 1:
            raise ValueError(f"start_noise must be in [0, 1]; got {start_noise!r}.")
        low, high = goal_range
        if not -1.0 <= low <= high <= 1.0:
            raise ValueError(f"goal_range must satisfy -1 <= low <= high <= 1; got {goal_range!r}.")
        self.goal_radius = float(goal_radius)
        self.step_size = float(step_size)
        self.max_steps = max_steps
        self.start_noise = float(start_noise)
        self.random_goal = bool(random_goal)
        self.goal_range = (float(low), float(high))
        self._fixed_goal = torch.tensor([float(g) for g in goal], device=self.device)

        self._make_specs()
        self._pos = torch.zeros(*batch_size, 2, device=self.device)
        self._goal = self._fixed_goal.expand(*batch_size, 2).clone()
        self._count = torch.zeros(batch_size, dtype=torch.int64, device=self.device)
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    def _make_specs(self) -> None:
        batch = self.batch_size
        device = self.device

        def box(dim: int) -> Bounded:
            return Bounded(-1.0, 1.0, shape=(*batch, dim), dtype=torch.float32, device=device)

        self.observation_spec = Composite(
            observation=box(4),
            state=box(2),
            achieved_goal=box(2),
            desired_goal=box(2),
            # Unbounded with shape () per env, like the Fetch info reader, so that code
            # handling either env sees the same spec.
            is_success=Unbounded(shape=batch, dtype=torch.float32, device=device),
            shape=batch,
            device=device,
        )
        self.action_spec = box(2)
        self.reward_spec = Unbounded(shape=(*batch, 1), dtype=torch.float32, device=device)
        self.full_done_spec = Composite(
            {
                key: Categorical(2, shape=(*batch, 1), dtype=torch.bool, device=device)
                for key in ("done", "terminated", "truncated")
            },
            shape=batch,
            device=device,
        )

    def _set_seed(self, seed: int | None) -> None:
        rng = torch.Generator(device=self.device)
        if seed is None:
            rng.seed()
        else:
            rng.manual_seed(seed)
        self.rng = rng

    def _uniform(self, low: float, high: float, shape: torch.Size) -> torch.Tensor:
        return torch.rand(shape, generator=self.rng, device=self.device) * (high - low) + low

    def _observation(self, is_success: torch.Tensor) -> dict[str, torch.Tensor]:
        # Clones: the env keeps its own copy of the state, so in-place edits of the
        # returned tensordict (collectors, buffers) cannot corrupt it.
        return {
            "observation": torch.cat([self._pos, self._goal], dim=-1),
            "state": self._pos.clone(),
            "achieved_goal": self._pos.clone(),
            "desired_goal": self._goal.clone(),
            "is_success": is_success,
        }

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        batch = self.batch_size
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            mask = torch.ones(batch, dtype=torch.bool, device=self.device)
        else:
            # "_reset" has the done shape [*batch, 1].
            mask = reset.reshape(batch).to(self.device)
        # Draw for every env and mask, so that the random stream does not depend on
        # which envs are being reset.
        start = self._uniform(-self.start_noise, self.start_noise, torch.Size((*batch, 2)))
        self._pos = torch.where(mask.unsqueeze(-1), start, self._pos)
        if self.random_goal:
            goal = self._uniform(*self.goal_range, torch.Size((*batch, 2)))
            self._goal = torch.where(mask.unsqueeze(-1), goal, self._goal)
        self._count = torch.where(mask, torch.zeros_like(self._count), self._count)

        false = torch.zeros((*batch, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                **self._observation(torch.zeros(batch, device=self.device)),
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=batch,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").to(self.device).clamp(-1.0, 1.0)
        self._pos = (self._pos + self.step_size * action).clamp(-1.0, 1.0)
        self._count = self._count + 1
        distance = torch.linalg.vector_norm(self._pos - self._goal, dim=-1)
        # Same comparison as goal_reward (reward -1 iff distance > radius).
        success = ~(distance > self.goal_radius)
        terminated = success.unsqueeze(-1)
        truncated = (self._count >= self.max_steps).unsqueeze(-1) & ~terminated
        return TensorDict(
            {
                **self._observation(success.to(torch.float32)),
                "reward": torch.where(terminated, 0.0, -1.0),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=self.batch_size,
            device=self.device,
        )


def _make_fetch_base(task: str, device: str | torch.device, max_episode_steps: int | None = None) -> EnvBase:
    """Builds one raw Fetch ``GymEnv`` that also reads ``is_success`` (gymnasium's time
    limit: ``max_episode_steps``, or the task's 50 when ``None``).

    Module-level (not a lambda) so that ``functools.partial`` of it pickles for
    :class:`~torchrl.envs.ParallelEnv` workers.
    """
    # Imported lazily: mujoco is only needed for Fetch, and workers need the
    # registration in their own process.
    import gymnasium
    import gymnasium_robotics
    from torchrl.envs import GymEnv
    from torchrl.envs.libs.gym import default_info_dict_reader

    gymnasium.register_envs(gymnasium_robotics)
    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    env = GymEnv(f"{task}-{_FETCH_VERSION}", device=device, **limit)
    # is_success is not read by default; its spec must be per-env scalar (shape ()).
    env.set_info_dict_reader(
        default_info_dict_reader(["is_success"], spec=[Unbounded((), dtype=torch.float32)])
    )
    return env


class _SuccessInfo(gymnasium.Wrapper):
    """Adds ``info["is_success"]``: the maze's ``info["success"]`` (absent at reset) as float32."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, {**info, "is_success": np.float32(info.get("success", False))}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "is_success": np.float32(info.get("success", False))}


def _make_maze_base(task: str, device: str | torch.device, max_episode_steps: int | None = None) -> EnvBase:
    """One raw gymnasium-robotics maze env, episodic and sparse, as a TorchRL ``GymWrapper``
    that reads the env's ``success`` as ``"is_success"`` (the maze gives a Python bool,
    which TorchRL's info reader does not take, so it is cast to float32 first)."""
    import gymnasium
    import gymnasium_robotics
    from torchrl.envs import GymWrapper
    from torchrl.envs.libs.gym import default_info_dict_reader

    gymnasium.register_envs(gymnasium_robotics)
    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    raw = gymnasium.make(MAZE_TASKS[task], continuing_task=False, reward_type="sparse", **limit,
                         **_MAZE_KWARGS.get(task, {}))
    env = GymWrapper(_SuccessInfo(raw), device=device)
    env.set_info_dict_reader(
        default_info_dict_reader(["is_success"], spec=[Unbounded((), dtype=torch.float32)])
    )
    return env


def make_env(
    task: str,
    *,
    seed: int | None = None,
    num_envs: int = 1,
    parallel: bool = False,
    reward_scale: float = 0.1,
    reward: str = "goal",
    max_episode_steps: int | None = None,
    device: str | torch.device = "cpu",
    **toy_kwargs: Any,
) -> TransformedEnv:
    """Builds a HAS environment with the library's common keys (see the module docstring).

    For Fetch tasks, ``num_envs == 1`` gives a single ``GymEnv``; ``num_envs > 1`` a
    :class:`~torchrl.envs.SerialEnv` (or :class:`~torchrl.envs.ParallelEnv` when
    ``parallel`` is ``True``) with the common transforms appended on the batched env.
    A ``ParallelEnv`` must be closed by the caller (``env.close()``, in a ``finally``);
    its workers are spawned processes (started here already when ``seed`` is given),
    so a calling script needs the ``if __name__ == "__main__":`` guard.

    For ``"PointMass"``, ``num_envs`` becomes the :class:`PointMassEnv`'s own batch
    size (natively vectorised), and ``parallel`` is ignored.

    The output batch shape is ``[]`` for ``num_envs == 1`` and ``[num_envs]`` otherwise.

    Args:
        task: a name from :data:`TASKS`, or a Fetch id such as ``"FetchPush-v4"``.
        seed: if given, passed to ``env.set_seed`` (same seed and actions give the same
            observations and rewards).
        num_envs: number of environments in the batch (>= 1).
        parallel: use worker processes (``ParallelEnv``) for batched Fetch tasks.
        reward_scale: the reward is ``-reward_scale`` per step unless the goal holds,
            then ``0`` (> 0).
        reward: ``"goal"`` (the default: the sparse goal reward above) or ``"contact"``:
            also ``0`` on steps that move the object
            (:class:`~torchrl_has.transforms.ObjectContactReward`, appended after the
            reward is scaled; Push, PickAndPlace and Slide only). :func:`goal_reward`
            recomputes the goal part only.
        max_episode_steps: the episode's time limit in env steps (``None``: the task's own,
            50 on Fetch and :class:`PointMassEnv`'s ``max_steps`` on the toy, which it sets).
        device: the device of the output tensordicts.
        **toy_kwargs: keyword arguments of :class:`PointMassEnv` (e.g. ``goal_radius``,
            ``random_goal``), over those of the toy's task (:data:`POINT_MASS_TASKS`); only
            valid for the toy's tasks.

    Returns:
        A :class:`~torchrl.envs.TransformedEnv`.

    Raises:
        ValueError: on an unknown task or reward, ``num_envs < 1``, ``reward_scale <= 0``,
            ``max_episode_steps < 1``, or ``reward="contact"`` on a task without an object.
        TypeError: when ``toy_kwargs`` are given for a Fetch task.

    Example:
        >>> env = make_env("PointMass", num_envs=8, seed=0)
        >>> td = env.rollout(10)
        >>> sorted(k for k in td["next"].keys() if k != "step_count")[:3]
        ['achieved_goal', 'desired_goal', 'done']
    """
    task = _canonical_task(task)
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be an int >= 1; got {num_envs!r}.")
    valid_scale = isinstance(reward_scale, (int, float)) and math.isfinite(reward_scale)
    if not (valid_scale and reward_scale > 0):
        raise ValueError(f"reward_scale must be a finite number > 0; got {reward_scale!r}.")
    check_reward(reward, task)
    if max_episode_steps is not None and (
        isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1
    ):
        raise ValueError(f"max_episode_steps must be an int >= 1 or None; got {max_episode_steps!r}.")

    if task in POINT_MASS_TASKS:
        if max_episode_steps is not None:
            if toy_kwargs.get("max_steps", max_episode_steps) != max_episode_steps:
                raise ValueError(f"max_episode_steps={max_episode_steps} and max_steps="
                                 f"{toy_kwargs['max_steps']} disagree; give one of them.")
            toy_kwargs["max_steps"] = max_episode_steps
        # the task's own settings, under any given here
        toy_kwargs = {**POINT_MASS_TASKS[task], **toy_kwargs}
        batch_size = () if num_envs == 1 else (num_envs,)
        # Seeded below through set_seed, as for Fetch; seed=0 here only avoids
        # consuming torch's global generator when a seed is given.
        base: EnvBase = PointMassEnv(
            batch_size=batch_size, device=device, seed=0 if seed is not None else None, **toy_kwargs
        )
        transforms: list[Transform] = []
    else:
        if toy_kwargs:
            raise TypeError(
                f"make_env got keyword arguments {sorted(toy_kwargs)} that only apply to "
                f"the PointMass tasks, not to {task!r}."
            )
        make_base = _make_maze_base if task in MAZE_TASKS else _make_fetch_base
        maker = functools.partial(make_base, task, device, max_episode_steps)
        if num_envs == 1:
            base = maker()
        else:
            batched_cls = ParallelEnv if parallel else SerialEnv
            base = batched_cls(num_envs, maker, device=device)
        if task in _POSITION_FIRST_TASKS:
            state = [
                RenameTransform(["observation"], ["body"]),
                CatTensors(["achieved_goal", "body"], out_key="state", del_keys=False, sort=False),
                ExcludeTransform("body"),
            ]
        else:
            state = [RenameTransform(["observation"], ["state"])]
        transforms = [
            DoubleToFloat(),
            *state,
            # sort=False: CatTensors sorts its in_keys by default, which would put the
            # goal first.
            CatTensors(
                ["state", "desired_goal"], out_key="observation", del_keys=False, sort=False
            ),
        ]
    transforms += [
        # Fetch and the toy give -1 / 0, the maze 0 / 1: both become -reward_scale / 0
        RewardScaling(loc=-float(reward_scale) if task in MAZE_TASKS else 0.0, scale=float(reward_scale)),
        StepCounter(),
        InitTracker(),
    ]
    if reward == "contact":
        transforms.append(ObjectContactReward())
    env = TransformedEnv(base, Compose(*transforms))
    # the episode's time limit in env steps, for evaluation rollouts (episode_limit)
    env.time_limit = task_time_limit(task, max_episode_steps, toy_kwargs.get("max_steps"))
    if seed is not None:
        env.set_seed(seed)
    return env


def task_time_limit(task: str, max_episode_steps: int | None = None, toy_max_steps: int | None = None) -> int:
    """The time limit in env steps of ``task`` built with ``max_episode_steps`` (``None``: the
    task's own: 50 on Fetch, the maze's registered 300, the toy's ``max_steps``)."""
    if max_episode_steps is not None:
        return int(max_episode_steps)
    task = _canonical_task(task)
    if task in POINT_MASS_TASKS:
        if toy_max_steps is None:
            toy_max_steps = POINT_MASS_TASKS[task].get("max_steps", PointMassEnv.DEFAULT_MAX_STEPS)
        return int(toy_max_steps)
    if task in MAZE_TASKS:
        import gymnasium_robotics

        gymnasium.register_envs(gymnasium_robotics)
        return int(gymnasium.spec(MAZE_TASKS[task]).max_episode_steps)
    return _FETCH_EPISODE_STEPS
