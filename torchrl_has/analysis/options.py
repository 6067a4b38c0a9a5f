"""What the options of a trained HAS agent do: option trajectories (Fig. 7) and task paths (Fig. 8).

**Option trajectories** (paper Sec. 4.5.2, Fig. 7). From one start state (the task's reset
with a fixed seed) many options are each held for ``steps`` env steps by the intra-option
policy acting with its mean action; the gripper's (the toy: the point's) path is drawn per
option, coloured by the option. Options come from ``source="uniform"`` (the default, the
paper's "randomly sampled": uniform on [-1, 1]^n, one-hot uniform for HAS-CO) or
``source="policy"`` (sampled from the option policy pi_O at the start state).

Batching: a Fetch ``SerialEnv`` of thousands of envs is slow to build and to step, so one
MuJoCo model steps all options: per env step, each option's ``MjData`` (a copy of the start
state's, ``chunk`` of them alive at a time) is copied into the env, stepped by the env's own
``step`` (the task's action handling, substeps and observation), and copied back. This is
bit-identical to a fresh env reset with the same seed and rolled with the same actions
(tests check it) and runs at the env's own speed (~650 env steps/s here, so the default
10,000 options x 6 steps take ~1.5 min); copying the full ``MjData``, not only the
integration state, matters: the derived positions the next action is computed from would
otherwise differ (by ~1 mm on FetchPickAndPlace). The toy env is natively batched: all
options step at once.

**Task path** (Sec. 4.5.3, Fig. 8). One evaluation episode, both policies deterministic and
the switch sampled from beta (as in evaluation): the visited states coloured by the active
option, the steps one option guides joined by a line, a marker where the option changes,
the start, the goal and (Push, PickAndPlace, Slide) the object.

Colours: :func:`option_colors` maps an option to a colour, by default on a 2-D colour wheel of
its first two dimensions (hue = angle, saturation = radius), so the scatter of the option
space (the inset) is its own colour key.

Example:
    >>> from torchrl_has.train import load_trained                          # doctest: +SKIP
    >>> cfg, agent = load_trained("runs/has_FetchPush_s0")                   # doctest: +SKIP
    >>> traj = option_trajectories(cfg, agent, n_options=10_000, steps=6)    # doctest: +SKIP
    >>> plot_option_trajectories(traj, "fig7.png")                           # doctest: +SKIP
    >>> plot_task_path(task_path(cfg, agent, seed=0), "fig8.png")            # doctest: +SKIP
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from torchrl_has import _keys
from torchrl_has.analysis._plot import save_figure
from torchrl_has.envs import FETCH_TASKS, PointMassEnv, _canonical_task, goal_threshold, is_point_mass, make_env

__all__ = [
    "OBJECT_TASKS",
    "OptionTrajectories",
    "TaskPath",
    "make_eval_env",
    "option_colors",
    "option_trajectories",
    "plot_option_trajectories",
    "plot_task_path",
    "run_episode",
    "sample_options",
    "task_path",
]

OBJECT_TASKS = ("FetchPush", "FetchPickAndPlace", "FetchSlide")
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
COLOR_MODES = ("wheel", "rgb")


# --- colours -----------------------------------------------------------------------------------
def option_colors(
    options: np.ndarray | torch.Tensor, mode: str = "wheel", discrete: bool = False
) -> np.ndarray:
    """RGB colours in [0, 1] of options ``[..., n]``, returned as ``[..., 3]``.

    Args:
        options: continuous options in [-1, 1]^n (or one-hot ones with ``discrete``).
        mode: ``"wheel"``: the first two dimensions on a colour wheel, hue from their angle,
            saturation from their radius (grey at the centre); ``"rgb"``: the first three
            dimensions mapped from [-1, 1] to the red, green and blue channels (missing
            ones at 0.5). A 1-D option uses a diverging colour map either way.
        discrete: one-hot options: one ``tab10`` colour per option index.

    Example:
        >>> option_colors(np.array([[1.0, 0.0], [0.0, 0.0]])).round(2).tolist()
        [[0.95, 0.0, 0.0], [0.6, 0.6, 0.6]]
    """
    import matplotlib
    from matplotlib.colors import hsv_to_rgb

    o = np.asarray(options.detach().cpu() if isinstance(options, torch.Tensor) else options, dtype=float)
    if mode not in COLOR_MODES:
        raise ValueError(f"mode must be one of {COLOR_MODES}, got {mode!r}")
    if discrete:
        return np.asarray(matplotlib.colormaps["tab10"](o.argmax(-1) % 10))[..., :3]
    if o.shape[-1] == 1:
        return np.asarray(matplotlib.colormaps["coolwarm"]((o[..., 0] + 1) / 2))[..., :3]
    if mode == "rgb":
        rgb = np.full((*o.shape[:-1], 3), 0.5)
        m = min(3, o.shape[-1])
        rgb[..., :m] = (np.clip(o[..., :m], -1, 1) + 1) / 2
        return rgb
    hue = (np.arctan2(o[..., 1], o[..., 0]) / (2 * np.pi)) % 1.0
    sat = np.clip(np.hypot(o[..., 0], o[..., 1]), 0.0, 1.0)
    # darker towards the centre, so that weak colours stay visible on white
    val = 0.6 + 0.35 * sat
    return hsv_to_rgb(np.stack([hue, sat, val], axis=-1))


def _require_options(agent) -> None:
    if not hasattr(agent, "intra_policy") or not hasattr(agent, "option_policy"):
        raise TypeError(
            f"{type(agent).__name__} has no options (a flat SAC/SACR run): option trajectories "
            "and task paths need a HAS run"
        )


def _project(points: np.ndarray, task: str, plane: str) -> np.ndarray:
    if is_point_mass(task):
        if plane != "xy":
            raise ValueError("the PointMass toy is 2-D: plane must be 'xy'")
        return points[..., :2]
    if plane not in PLANES:
        raise ValueError(f"plane must be one of {sorted(PLANES)}, got {plane!r}")
    return points[..., list(PLANES[plane])]


def _positions(state: np.ndarray, task: str) -> np.ndarray:
    """The agent's position in a ``"state"``: Fetch's grip_pos (state[..., 0:3]), the toy's point."""
    return state[..., 0:3] if task in FETCH_TASKS else state[..., 0:2]


# --- acting ------------------------------------------------------------------------------------
@torch.no_grad()
def _intra_actions(agent, observation: torch.Tensor, option: torch.Tensor,
                   state: torch.Tensor, origin: torch.Tensor) -> torch.Tensor:
    """The intra-option policy's mean action for each row (goal-free skills read ``state``;
    anchored skills the displacement from ``origin``, the state the option started at)."""
    td = TensorDict({_keys.OBSERVATION: observation, _keys.STATE: state, _keys.OPTION: option},
                    batch_size=observation.shape[:1])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        agent.normalize(td)
        if getattr(agent, "displacement", None) is not None:
            td.set(_keys.OPTION_DISPLACEMENT, state - origin)
            agent.displacement_norm(td)
        agent.intra_policy(td)
    return td.get(_keys.ACTION)


@torch.no_grad()
def sample_options(
    agent,
    n_options: int,
    *,
    source: str = "uniform",
    observation: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """``[n_options, n]`` options: uniform on the option space, or from pi_O at ``observation``.

    Args:
        agent: a :class:`~torchrl_has.agents.has.HASAgent`.
        n_options: how many.
        source: ``"uniform"`` (uniform on [-1, 1]^n; one-hot uniform for discrete options)
            or ``"policy"`` (samples of the option policy at ``observation``).
        observation: the ``"observation"`` the option policy reads (``source="policy"``).
        generator: for ``"uniform"``; ``"policy"`` samples from torch's global generator.

    Example:
        >>> from torchrl.data import Bounded
        >>> from torchrl_has.agents.has import HASAgent, HASConfig, SchedulerConfig
        >>> from torchrl_has.config import NetworkConfig
        >>> agent = HASAgent(HASConfig(SchedulerConfig(option_dim=3), network=NetworkConfig(hidden=(8,))),
        ...                  obs_dim=4, state_dim=2,
        ...                  action_spec=Bounded(-1.0, 1.0, shape=(2,)))
        >>> sample_options(agent, 5).shape
        torch.Size([5, 3])
    """
    _require_options(agent)
    n, discrete = agent.config.scheduler.option_dim, agent.config.scheduler.discrete
    if source == "uniform":
        if discrete:
            index = torch.randint(n, (n_options,), generator=generator)
            return torch.nn.functional.one_hot(index, n).float()
        return torch.rand(n_options, n, generator=generator) * 2 - 1
    if source == "policy":
        if observation is None:
            raise ValueError("source='policy' needs the observation to sample pi_O at")
        td = TensorDict({_keys.OBSERVATION: observation.reshape(1, -1).expand(n_options, -1)},
                        batch_size=[n_options])
        with set_exploration_type(ExplorationType.RANDOM):
            agent.obs_norm(td)
            agent.option_policy(td)
        return td.get(_keys.OPTION_ESTIMATE).float()
    raise ValueError(f"source must be 'uniform' or 'policy', got {source!r}")


# --- batched stepping from one start state ---------------------------------------------------
class _FetchBatch:
    """Steps copies of one Fetch start state with the env's own ``step`` (see the module doc)."""

    def __init__(self, task: str, seed: int, goal: np.ndarray | None) -> None:
        import mujoco

        self._mujoco = mujoco
        self.env = make_env(task, seed=seed)
        td = self.env.reset()
        self.unwrapped = self.env.base_env.unwrapped
        if goal is not None:
            self.unwrapped.goal = np.asarray(goal, dtype=np.float64).copy()
        obs = self.unwrapped._get_obs()
        self.start_observation, self.start_state = self._to_tensors(obs)
        if goal is None and not torch.equal(self.start_state, td.get(_keys.STATE)):
            raise RuntimeError("the Fetch observation rebuilt from the env differs from make_env's")
        self.goal = np.asarray(obs["desired_goal"], dtype=float)
        self.model = self.unwrapped.model
        # the env's own MjData is the working copy each option is stepped in
        self.work = self.unwrapped.data
        self.start = self._mujoco.MjData(self.model)
        self._mujoco.mj_copyData(self.start, self.model, self.work)

    @staticmethod
    def _to_tensors(obs: dict) -> tuple[torch.Tensor, torch.Tensor]:
        # what make_env's transforms build: float32 "state" and cat(state, desired_goal)
        state = torch.as_tensor(obs["observation"], dtype=torch.float32)
        goal = torch.as_tensor(obs["desired_goal"], dtype=torch.float32)
        return torch.cat([state, goal]), state

    def batch(self, size: int) -> list:
        # allocated once and reused by every chunk (an MjData takes ~1 ms to allocate)
        self._datas = getattr(self, "_datas", [])
        self._datas += [self._mujoco.MjData(self.model) for _ in range(size - len(self._datas))]
        datas = self._datas[:size]
        for d in datas:
            self._mujoco.mj_copyData(d, self.model, self.start)
        return datas

    def step(self, datas: list, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        u, m = self.unwrapped, self.model
        acts = actions.double().numpy()
        observations, states = [], []
        for d, a in zip(datas, acts):
            self._mujoco.mj_copyData(self.work, m, d)
            # the unwrapped env: TimeLimit would count every option's steps as one episode
            obs, *_ = u.step(a)
            self._mujoco.mj_copyData(d, m, self.work)
            o, s = self._to_tensors(obs)
            observations.append(o)
            states.append(s)
        return torch.stack(observations), torch.stack(states)

    def close(self) -> None:
        self._datas = []
        self.env.close()


class _PointMassBatch:
    """The toy is natively batched: a ``PointMassEnv`` of the batch size, set to one start."""

    def __init__(self, seed: int, goal: np.ndarray | None) -> None:
        env = make_env("PointMass", seed=seed)
        td = env.reset()
        self.start_state = td.get(_keys.STATE).clone()
        if goal is None:
            goal_t = td.get("desired_goal").clone()
        else:
            goal_t = torch.as_tensor(goal, dtype=torch.float32)
        self.goal = goal_t.numpy().astype(float)
        self.start_observation = torch.cat([self.start_state, goal_t])
        self._goal_t = goal_t

    def batch(self, size: int) -> dict:
        # the bare toy (make_env's toy transforms only scale the reward and count steps)
        env = PointMassEnv(batch_size=(size,), seed=0)
        td = env.reset()
        env._pos = self.start_state.expand(size, 2).clone()
        env._goal = self._goal_t.expand(size, 2).clone()
        return {"env": env, "td": td}

    def step(self, batch: dict, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        td = batch["td"]
        td.set(_keys.ACTION, actions)
        nxt = batch["env"].step(td).get("next")
        batch["td"] = nxt
        return nxt.get(_keys.OBSERVATION), nxt.get(_keys.STATE)

    def close(self) -> None:
        pass


@dataclass
class OptionTrajectories:
    """Paths of many options from one start state (Fig. 7).

    Attributes:
        task: the task.
        options: ``[N, n]`` the options.
        positions: ``[N, steps + 1, D]`` the agent's positions (Fetch: gripper x, y, z; the
            toy: x, y), index 0 the start.
        paths: ``[N, steps + 1, 2]`` the positions projected onto ``plane``.
        plane: the projection (``"xy"``, ``"xz"`` or ``"yz"``).
        source: where the options came from (``"uniform"`` or ``"policy"``).
        discrete: one-hot options (HAS-CO).
        goal: the start state's desired goal.
        seed: the reset seed of the start state.
        seconds: wall-clock time of the rollouts.
    """

    task: str
    options: np.ndarray
    positions: np.ndarray
    paths: np.ndarray
    plane: str
    source: str
    discrete: bool
    goal: np.ndarray
    seed: int
    seconds: float

    @property
    def steps(self) -> int:
        return self.paths.shape[1] - 1


def _make_batcher(task: str, seed: int, goal):
    return _PointMassBatch(seed, goal) if is_point_mass(task) else _FetchBatch(task, seed, goal)


@torch.no_grad()
def option_trajectories(
    cfg,
    agent,
    *,
    n_options: int = 10_000,
    steps: int = 6,
    source: str = "uniform",
    seed: int = 0,
    plane: str = "xy",
    goal: Sequence[float] | None = None,
    chunk: int = 500,
    options: torch.Tensor | None = None,
) -> OptionTrajectories:
    """Holds each of ``n_options`` options for ``steps`` env steps from one start state.

    Args:
        cfg: the run's :class:`~torchrl_has.train.TrainConfig` (its ``env.task``).
        agent: the trained :class:`~torchrl_has.agents.has.HASAgent`.
        n_options: number of options (the paper: 10,000).
        steps: env steps each option is held (the paper: k = 6).
        source: ``"uniform"`` (default) or ``"policy"``: see :func:`sample_options`.
        seed: reset seed of the start state (and of the option sampling).
        plane: the 2-D projection of Fetch's gripper positions (``"xy"``: the table seen
            from above).
        goal: overrides the start state's desired goal (the policies read it).
        chunk: options stepped together (Fetch: ``MjData`` copies alive at a time, ~0.6 MB
            each).
        options: ``[N, n]`` options to use instead of sampling.

    Returns:
        :class:`OptionTrajectories` with ``paths`` of shape ``[n_options, steps + 1, 2]``,
        every path starting at the same point.

    Example:
        >>> from torchrl_has.agents.has import SchedulerConfig
        >>> from torchrl_has.train import EnvConfig, NetworkConfig, TrainConfig, make_agent, make_train_env
        >>> cfg = TrainConfig(env=EnvConfig(task="PointMass"), scheduler=SchedulerConfig(option_dim=2),
        ...                   network=NetworkConfig(hidden=(8,)))
        >>> agent = make_agent(make_train_env(cfg, seed=0, num_envs=1), cfg)
        >>> option_trajectories(cfg, agent, n_options=50, steps=3).paths.shape
        (50, 4, 2)
    """
    _require_options(agent)
    task = _canonical_task(cfg.env.task)
    if steps < 1 or n_options < 1 or chunk < 1:
        raise ValueError(f"steps, n_options and chunk must be >= 1, got {steps}, {n_options}, {chunk}")
    start_time = time.perf_counter()
    batcher = _make_batcher(task, seed, goal)
    try:
        if options is None:
            with torch.random.fork_rng():
                torch.manual_seed(seed)
                options = sample_options(
                    agent, n_options, source=source, observation=batcher.start_observation,
                    generator=torch.Generator().manual_seed(seed),
                )
        options = options.float()
        n_options = options.shape[0]
        start = _positions(batcher.start_state.numpy().astype(float), task)
        positions = np.empty((n_options, steps + 1, start.shape[-1]))
        positions[:, 0] = start
        for lo in range(0, n_options, chunk):
            hi = min(lo + chunk, n_options)
            batch = batcher.batch(hi - lo)
            observation = batcher.start_observation.expand(hi - lo, -1)
            state = origin = batcher.start_state.expand(hi - lo, -1)
            for t in range(steps):
                actions = _intra_actions(agent, observation, options[lo:hi], state, origin)
                observation, state = batcher.step(batch, actions)
                positions[lo:hi, t + 1] = _positions(state.numpy().astype(float), task)
            del batch
    finally:
        batcher.close()
    return OptionTrajectories(
        task=task,
        options=options.numpy(),
        positions=positions,
        paths=_project(positions, task, plane),
        plane=plane,
        source=source,
        discrete=agent.config.scheduler.discrete,
        goal=batcher.goal,
        seed=seed,
        seconds=time.perf_counter() - start_time,
    )


@dataclass
class GoalShift:
    """How far a skill's end point moves when only the goal the agent sees changes.

    Attributes:
        task: the task.
        goals: ``[G, goal_dim]`` the goals tried (from the task's own goal distribution).
        end_points: ``[G, N, D]`` each option's end position under each goal.
        shift: ``[N]`` per option, the mean distance between its end points under two
            different goals (over all goal pairs); 0 for goal-free skills.
        reach: ``[N]`` per option, the distance from the start to its mean end point (the
            scale the shift compares with).
        steps: env steps each option was held.
    """

    task: str
    goals: np.ndarray
    end_points: np.ndarray
    shift: np.ndarray
    reach: np.ndarray
    steps: int


@torch.no_grad()
def goal_shift(
    cfg,
    agent,
    *,
    n_options: int = 500,
    steps: int = 3,
    n_goals: int = 4,
    seed: int = 0,
    chunk: int = 500,
) -> GoalShift:
    """Holds the same options from the same start state under ``n_goals`` goals.

    The start state is the task's reset with ``seed``; the goals are the desired goals of the
    resets with seeds ``seed + 1 ... seed + n_goals`` (the toy: uniform in its goal range).
    Skills whose reward ignores the goal should not depend on it; a skill that sees the goal
    moves its end point by :attr:`GoalShift.shift`.

    Example:
        >>> from torchrl_has.agents.has import LowLevelConfig, SchedulerConfig
        >>> from torchrl_has.train import EnvConfig, NetworkConfig, TrainConfig, make_agent, make_train_env
        >>> cfg = TrainConfig(env=EnvConfig(task="PointMass"), scheduler=SchedulerConfig(option_dim=2),
        ...                   low_level=LowLevelConfig(input="state"), network=NetworkConfig(hidden=(8,)))
        >>> agent = make_agent(make_train_env(cfg, seed=0, num_envs=1), cfg)
        >>> float(goal_shift(cfg, agent, n_options=20, steps=2).shift.max())
        0.0
    """
    _require_options(agent)
    task = _canonical_task(cfg.env.task)
    if n_goals < 2:
        raise ValueError(f"n_goals must be >= 2 (a shift needs two goals), got {n_goals}")
    goals = []
    for i in range(1, n_goals + 1):
        if is_point_mass(task):
            g = np.random.default_rng(seed + i).uniform(-0.8, 0.8, size=2)
        else:
            env = make_env(task, seed=seed + i)
            g = env.reset().get(_keys.DESIRED_GOAL).numpy().astype(float)
            env.close()
        goals.append(g)
    options = sample_options(agent, n_options, generator=torch.Generator().manual_seed(seed))
    positions = [option_trajectories(cfg, agent, steps=steps, seed=seed, goal=g, chunk=chunk,
                                     options=options).positions for g in goals]
    ends = np.stack([p[:, -1] for p in positions])
    pairs = [(a, b) for a in range(n_goals) for b in range(a + 1, n_goals)]
    shift = np.mean([np.linalg.norm(ends[a] - ends[b], axis=-1) for a, b in pairs], axis=0)
    start = positions[0][0, 0]  # every path starts at the reset's position, whatever the goal
    reach = np.linalg.norm(ends.mean(0) - start, axis=-1)
    return GoalShift(task=task, goals=np.stack(goals), end_points=ends, shift=shift, reach=reach,
                     steps=steps)


# --- one evaluation episode ----------------------------------------------------------------------
def make_eval_env(cfg, *, seed: int = 0):
    """The run's env (with the HAS scheduler transform) as one env, seeded with ``seed``."""
    from torchrl_has.train import make_train_env

    return make_train_env(cfg, seed=seed, num_envs=1)


def _set_goal(env, td: TensorDictBase, goal: Sequence[float]) -> None:
    """Moves the desired goal of an env just reset, in the env and in its output ``td``."""
    base = env.base_env
    goal_t = torch.as_tensor(goal, dtype=torch.float32)
    if hasattr(base, "_goal"):  # the toy
        base._goal = goal_t.expand_as(base._goal).clone()
    else:
        unwrapped = base.unwrapped
        if goal_t.shape != unwrapped.goal.shape:
            raise ValueError(f"goal must have {unwrapped.goal.shape[0]} coordinates, got {list(goal)}")
        unwrapped.goal = goal_t.double().numpy().copy()
    td.set("desired_goal", goal_t.clone())
    td.set(_keys.OBSERVATION, torch.cat([td.get(_keys.STATE), goal_t]))


@torch.no_grad()
def run_episode(
    env,
    policy,
    max_steps: int,
    *,
    goal: Sequence[float] | None = None,
    callback: Callable[[TensorDictBase, int], None] | None = None,
) -> TensorDictBase:
    """One deterministic evaluation episode of ``policy`` (as :func:`~torchrl_has.evaluation.evaluate`).

    Args:
        env: a single (unbatched) env, e.g. from :func:`make_eval_env`; it is reset here.
        policy: the acting policy (e.g. ``agent.policy``; the switch is still sampled from beta).
        max_steps: the episode limit.
        goal: overrides the desired goal after the reset (Fig. 8 places it by hand).
        callback: called as ``callback(td, t)`` with the reset tensordict (``t = 0``) and after
            every step with the stepped one (``t`` = steps done): a place to render frames.

    Returns:
        The ``[T]`` stack of stepped tensordicts (``"next"`` holds each step's outcome).
    """
    td = env.reset()
    if goal is not None:
        _set_goal(env, td, goal)
    if callback is not None:
        callback(td, 0)
    steps = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for t in range(max_steps):
            td = env.step(policy(td))
            steps.append(td.copy())
            if callback is not None:
                callback(td, t + 1)
            if td.get(("next", _keys.DONE)).any():
                break
            td = step_mdp(td)
    return torch.stack(steps)


def option_changes(option: np.ndarray) -> np.ndarray:
    """Steps ``t >= 1`` whose option differs from step ``t - 1``'s (an episode's first excluded).

    Example:
        >>> option_changes(np.array([[0.1], [0.1], [0.5], [0.5], [0.2]])).tolist()
        [2, 4]
    """
    option = np.asarray(option)
    if len(option) < 2:
        return np.zeros(0, dtype=int)
    return np.flatnonzero((option[1:] != option[:-1]).any(-1)) + 1


@dataclass
class TaskPath:
    """One evaluation episode's path (Fig. 8).

    Attributes:
        task: the task.
        positions: ``[T + 1, D]`` the agent's positions s_0..s_T (Fetch: the gripper).
        path: ``[T + 1, 2]`` projected onto ``plane``.
        options: ``[T, n]`` the option active at each step (acting from ``positions[t]``).
        switches: steps ``t >= 1`` where the option changed (the marker sits at
            ``path[t]``, where the new option starts).
        segments: ``(start, end)`` step ranges guided by one option: it moves the agent
            along ``path[start:end + 1]``.
        decisions: steps with a scheduling decision (every k-th).
        beta: ``[T]`` the switch probability each step used (1 at the first, 0 between
            decisions).
        goal: ``[D_goal]`` the desired goal; ``goal_2d`` projected.
        objects: ``[T + 1, 3]`` the object's positions (Push, PickAndPlace, Slide), else None.
        success: whether the episode ended on the goal.
        plane: the projection.
        discrete: one-hot options.
        seed: the env seed.
    """

    task: str
    positions: np.ndarray
    path: np.ndarray
    options: np.ndarray
    switches: np.ndarray
    segments: list[tuple[int, int]]
    decisions: np.ndarray
    beta: np.ndarray
    goal: np.ndarray
    goal_2d: np.ndarray
    objects: np.ndarray | None
    success: bool
    plane: str
    discrete: bool
    seed: int
    object_2d: np.ndarray | None = field(default=None)

    @property
    def option_lengths(self) -> list[int]:
        return [end - start for start, end in self.segments]


def task_path_from_rollout(rollout: TensorDictBase, task: str, *, plane: str = "xy",
                           discrete: bool = False, seed: int = 0) -> TaskPath:
    """A :class:`TaskPath` from a ``[T]`` episode rollout of a HAS policy."""
    task = _canonical_task(task)
    state = torch.cat([rollout.get(_keys.STATE)[:1], rollout.get(("next", _keys.STATE))]).numpy()
    state = state.astype(float)
    positions = _positions(state, task)
    options = rollout.get(_keys.OPTION).numpy().astype(float)
    switches = option_changes(options)
    bounds = [0, *switches.tolist(), len(options)]
    segments = [(bounds[i], bounds[i + 1]) for i in range(len(bounds) - 1)]
    goal = rollout.get("desired_goal")[0].numpy().astype(float)
    objects = state[:, 3:6] if task in OBJECT_TASKS else None
    return TaskPath(
        task=task,
        positions=positions,
        path=_project(positions, task, plane),
        options=options,
        switches=switches,
        segments=segments,
        decisions=np.flatnonzero(rollout.get(_keys.IS_DECISION).reshape(-1).numpy()),
        beta=rollout.get(_keys.BETA).reshape(-1).numpy().astype(float),
        goal=goal,
        goal_2d=_project(goal, task, plane),
        objects=objects,
        object_2d=None if objects is None else _project(objects, task, plane),
        success=bool(rollout.get(("next", _keys.IS_SUCCESS))[-1]),
        plane=plane,
        discrete=discrete,
        seed=seed,
    )


def task_path(
    cfg,
    agent,
    *,
    seed: int = 0,
    plane: str = "xy",
    goal: Sequence[float] | None = None,
) -> TaskPath:
    """Runs one deterministic evaluation episode and returns its path (Fig. 8).

    Args:
        cfg: the run's :class:`~torchrl_has.train.TrainConfig`.
        agent: the trained :class:`~torchrl_has.agents.has.HASAgent`.
        seed: the env's seed (start state and goal) and the seed of the switch sampling.
        plane: 2-D projection of Fetch positions.
        goal: places the goal by hand (the paper puts it away from the arm's start).

    Example:
        >>> from torchrl_has.agents.has import SchedulerConfig
        >>> from torchrl_has.train import EnvConfig, NetworkConfig, TrainConfig, make_agent, make_train_env
        >>> cfg = TrainConfig(env=EnvConfig(task="PointMass"), scheduler=SchedulerConfig(option_dim=2),
        ...                   network=NetworkConfig(hidden=(8,)))
        >>> agent = make_agent(make_train_env(cfg, seed=0, num_envs=1), cfg)
        >>> p = task_path(cfg, agent, seed=0)
        >>> p.path.shape[0] == len(p.options) + 1
        True
    """
    from torchrl_has.train import episode_limit

    _require_options(agent)
    env = make_eval_env(cfg, seed=seed)
    try:
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            rollout = run_episode(env, agent.policy, episode_limit(env), goal=goal)
    finally:
        env.close()
    return task_path_from_rollout(rollout, cfg.env.task, plane=plane,
                                  discrete=agent.config.scheduler.discrete, seed=seed)


# --- figures -----------------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only
    import matplotlib.pyplot as plt

    return plt


def _axis_labels(ax, task: str, plane: str) -> None:
    if is_point_mass(task):
        ax.set_xlabel("x")
        ax.set_ylabel("y")
    else:
        ax.set_xlabel(f"gripper {plane[0]} (m)")
        ax.set_ylabel(f"gripper {plane[1]} (m)")


def _colour_key(ax, options: np.ndarray, mode: str, discrete: bool, *, size: float = 4.0,
                max_points: int = 3000) -> None:
    """The option space as a scatter in its own colours (the key of every path colour)."""
    o = options[:max_points]
    colors = option_colors(o, mode, discrete)
    if discrete:
        idx = o.argmax(-1)
        ax.scatter(idx, np.zeros_like(idx), c=colors, s=60)
        ax.set_yticks([])
        ax.set_xlabel("option index")
    elif o.shape[-1] == 1:
        ax.scatter(o[:, 0], np.random.default_rng(0).uniform(-1, 1, len(o)), c=colors, s=size)
        ax.set_yticks([])
        ax.set_xlabel("$o_1$")
    else:
        ax.scatter(o[:, 0], o[:, 1], c=colors, s=size, lw=0)
        ax.set_xlabel("$o_1$", labelpad=0)
        ax.set_ylabel("$o_2$", labelpad=0)
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_aspect("equal")
    ax.tick_params(labelsize=7)


def plot_option_trajectories(
    traj: OptionTrajectories,
    path: str | Path,
    *,
    color_mode: str = "wheel",
    title: str | None = None,
    linewidth: float = 0.5,
    alpha: float = 0.35,
) -> Path:
    """Fig. 7: every option's path from the common start, coloured by the option.

    The top panel scatters the options (their first two dimensions) in the same colours.
    """
    from matplotlib.collections import LineCollection

    plt = _pyplot()
    colors = option_colors(traj.options, color_mode, traj.discrete)
    fig, (key_ax, ax) = plt.subplots(2, 1, figsize=(6, 8.2), height_ratios=(1, 2.4),
                                     constrained_layout=True)
    _colour_key(key_ax, traj.options, color_mode, traj.discrete)
    shown = min(len(traj.options), 3000)
    key_ax.set_title(f"{len(traj.options)} options ({traj.source}"
                     + (f"; {shown} shown" if shown < len(traj.options) else "")
                     + (", colours from $o_1, o_2$" if traj.options.shape[-1] > 1 and not traj.discrete
                        and color_mode == "wheel" else "") + ")", fontsize=9)
    ax.add_collection(LineCollection(traj.paths, colors=colors, linewidths=linewidth, alpha=alpha))
    ax.scatter(traj.paths[:, -1, 0], traj.paths[:, -1, 1], c=colors, s=1.5, lw=0)
    start = traj.paths[0, 0]
    ax.plot(*start, marker="*", color="blue", ms=16, mec="white", mew=1, ls="", label="start")
    ax.autoscale()
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    _axis_labels(ax, traj.task, traj.plane)
    ax.set_title(title or f"{traj.task}: {traj.steps} steps per option, intra-option policy mean action")
    return save_figure(fig, plt, path, dpi=130)


def plot_task_path(
    p: TaskPath,
    path: str | Path,
    *,
    color_mode: str = "wheel",
    title: str | None = None,
) -> Path:
    """Fig. 8: the episode's visited states coloured by the active option.

    The light blue line is the whole route; each line segment in an option's colour is the
    part of the route that option guided; a ringed dot marks where the option changed; the
    blue star is the start, the red star the goal (its disc the success radius), the black
    square the object at the start (its route dashed, hollow square where it ended). A small
    panel beside it shows the options used in the option space (the colour key).
    """
    from matplotlib.patches import Circle

    plt = _pyplot()
    colors = option_colors(p.options, color_mode, p.discrete)
    # the colour key beside the route, not over it (an inset hid a path's end)
    fig, axes = plt.subplot_mosaic([["main", "key"], ["main", "."]], figsize=(8.6, 6),
                                   width_ratios=(4, 1.1), height_ratios=(1, 2.2),
                                   constrained_layout=True)
    ax = axes["main"]
    ax.plot(p.path[:, 0], p.path[:, 1], color="lightskyblue", lw=5, alpha=0.6, zorder=1,
            solid_capstyle="round", label="route")
    for start, end in p.segments:
        ax.plot(p.path[start:end + 1, 0], p.path[start:end + 1, 1], color=colors[start], lw=1.8,
                zorder=2)
    state_colors = np.concatenate([colors, colors[-1:]])
    ax.scatter(p.path[:, 0], p.path[:, 1], c=state_colors, s=22, zorder=3, edgecolors="none")
    if len(p.switches):
        ax.scatter(p.path[p.switches, 0], p.path[p.switches, 1], s=110, facecolors="none",
                   edgecolors="black", linewidths=1.2, zorder=4, label=f"option switch ({len(p.switches)})")
    if p.object_2d is not None:
        ax.plot(p.object_2d[:, 0], p.object_2d[:, 1], color="black", lw=0.8, ls="--", zorder=2)
        ax.plot(*p.object_2d[0], marker="s", color="black", ms=11, ls="", zorder=5, label="object")
        ax.plot(*p.object_2d[-1], marker="s", mfc="none", mec="black", ms=11, ls="", zorder=5)
    ax.plot(*p.path[0], marker="*", color="blue", ms=20, mec="white", mew=1, ls="", zorder=6,
            label="start")
    ax.plot(*p.goal_2d, marker="*", color="red", ms=20, mec="white", mew=1, ls="", zorder=6,
            label="goal")
    # the success radius around the goal (Fetch: 5 cm in 3-D, drawn in the projection)
    ax.add_patch(Circle(p.goal_2d, goal_threshold(p.task), color="red", alpha=0.12, zorder=0))
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.15)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, framealpha=0.8)
    _axis_labels(ax, p.task, p.plane)
    lengths = p.option_lengths
    ax.set_title(title or (
        f"{p.task}, seed {p.seed}: {'success' if p.success else 'no success'}, {len(p.options)} steps, "
        f"{len(lengths)} options (mean length {np.mean(lengths):.1f})"), fontsize=10)
    _colour_key(axes["key"], p.options, color_mode, p.discrete, size=25)
    axes["key"].set_title("options used", fontsize=9)
    return save_figure(fig, plt, path, dpi=130)
