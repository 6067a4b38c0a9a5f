"""HIRO and HRAC, the paper's subgoal baselines, as an agent for the training loop.

HIRO (Nachum et al., "Data-Efficient Hierarchical Reinforcement Learning", 2018): a high
level proposes a relative subgoal g in a subgoal space every c steps; the low level is
rewarded -||s + g - s'|| and sees (s, g); between proposals g follows the goal transition
(:class:`~torchrl_has.transforms.SubgoalTransition`); the high level learns from the env
reward summed over the c steps, with each stored subgoal relabelled by the off-policy
correction (:func:`~torchrl_has.objectives.hiro.correct_subgoals`). TD3 at both levels
(TorchRL's ``TD3Loss``).

HRAC (Zhang et al., "Generating Adjacency-Constrained Subgoals in Hierarchical
Reinforcement Learning", 2020) adds a k-step adjacency network psi, trained on an
adjacency matrix of visited states built up online, and penalises the high level's actor
by lambda * max(||psi(s) - psi(s + g)|| - eps_k, 0).

The settings follow the HRAC authors' code (trzhang0116/HRAC, which also holds their
HIRO), where the HAS comparison does not fix them (networks 2 x 256, batch
256, the budget); ``docs/DESIGN.md`` ("HIRO and HRAC") lists each choice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from torchrl_has import _keys
from torchrl_has.agents.base import (
    Algorithm,
    Joint,
    LowHighLearnersMixin,
    OptimizersMixin,
    check_only_sac_settings,
    optimizer_step,
    register,
    scaled_box,
)
from torchrl_has.envs import make_env
from torchrl_has.modules import ObservationNorm, make_critic
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.modules.subgoal import (
    AdjacencyMemory,
    AdjacencyNetwork,
    SubgoalGate,
    SubgoalNorm,
    SubgoalReward,
    make_deterministic_actor,
)
from torchrl_has.objectives.fast import FastTD3Loss, ForeachSoftUpdate
from torchrl_has.objectives.hiro import CORRECTION_ROWS, AdjacencyLoss, AdjacencyPenalty, correct_subgoals
from torchrl_has.settings import ConfigError, check_choice, check_range, check_types
from torchrl_has.transforms import SubgoalTransition

SUBGOAL_SPACES = ("auto", "gripper", "gripper_object")
# Fetch's observation: gripper position at 0:3, object position at 3:6 (Push, PickAndPlace,
# Slide); the toy's state is its 2-D position
_GRIPPER, _OBJECT = [0, 1, 2], [3, 4, 5]
OBJECT_TASKS = ("FetchPush", "FetchPickAndPlace", "FetchSlide")


def subgoal_indices(task: str, space: str = "auto") -> list[int]:
    """The state coordinates of the subgoal space of a task.

    ``"auto"``: the gripper position on FetchReach, gripper and object positions on the
    tasks with an object (the toy: its position); ``"gripper"``, ``"gripper_object"``:
    as named.
    """
    from torchrl_has.envs import FETCH_TASKS, _canonical_task

    task = _canonical_task(task)
    check_choice("subgoal_space", space, SUBGOAL_SPACES)
    if task not in FETCH_TASKS:  # the toy and the maze: the point's 2-D position
        if space == "gripper_object":
            raise ConfigError("subgoal_space", space, f"'auto' or 'gripper' on {task} (it has no object)")
        return [0, 1]
    if space == "gripper_object" and task not in OBJECT_TASKS:
        raise ConfigError("subgoal_space", space, f"'auto' or 'gripper' on {task} (it has no object)")
    if space == "gripper_object" or (space == "auto" and task in OBJECT_TASKS):
        return _GRIPPER + _OBJECT
    return list(_GRIPPER)


@dataclass
class HIROConfig:
    """HIRO's and HRAC's own settings (the networks' sizes and tau come from ``HASConfig``).

    Attributes:
        c: the high level proposes a subgoal every c env steps (the original: 10).
        subgoal_space: ``"auto"``, ``"gripper"`` or ``"gripper_object"``
            (:func:`subgoal_indices`).
        subgoal_scale: half-width of the subgoal box per coordinate, in the state's units
            (Fetch: metres). A relative subgoal within it is reachable in c steps.
        correction: relabel stored subgoals with the off-policy correction.
        candidates: candidates of the correction (the original, s_{t+c} - s_t, and
            ``candidates - 2`` draws around the latter; HIRO: 10).
        actor_lr, critic_lr, critic_weight_decay: the authors' Adam settings.
        gamma_low: the low level's discount per env step (the authors' 0.95);
            gamma_high: the high level's per proposal (0.99).
        policy_noise, noise_clip: TD3's target smoothing (in units of each level's box).
        exploration_low: std of the Gaussian noise on the low level's actions, as a
            fraction of the action box's half-width; exploration_high: on the high
            level's proposals, as a fraction of the subgoal box (the original's 1.0 on
            its 10-wide box).
        adjacency: HRAC: learn the adjacency network and penalise non-adjacent subgoals.
        adjacency_lambda: the penalty's weight (the authors' 20).
        margin_pos, margin_neg: the contrastive loss's margins (1.0, 1.2); the penalty's
            eps_k is their mean.
        adjacency_resolution: the grid cell that a visited state is rounded to, in the
            state's units (the authors round maze coordinates to integers).
        adjacency_interval: env steps between trainings of psi (the authors: every 50k;
            smaller here so that psi trains within a 30k budget).
        adjacency_updates: minibatch steps of each training; adjacency_batch: its pairs.
        adjacency_lr, adjacency_hidden, adjacency_embedding: psi's Adam rate and sizes
            (2e-4, 128, 32).
    """

    c: int = 10
    subgoal_space: Literal[SUBGOAL_SPACES] = "auto"
    subgoal_scale: float = 0.15
    correction: bool = True
    candidates: int = 10
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    critic_weight_decay: float = 1e-4
    gamma_low: float = 0.95
    gamma_high: float = 0.99
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    exploration_low: float = 0.1
    exploration_high: float = 0.1
    adjacency: bool = False
    adjacency_lambda: float = 20.0
    margin_pos: float = 1.0
    margin_neg: float = 1.2
    adjacency_resolution: float = 0.02
    adjacency_interval: int = 5000
    adjacency_updates: int = 500
    adjacency_batch: int = 64
    adjacency_lr: float = 2e-4
    adjacency_hidden: int = 128
    adjacency_embedding: int = 32

    def validate(self) -> None:
        check_types(self)
        check_positive_int("c", self.c)
        check_positive_int("candidates", self.candidates, minimum=2)
        for name in ("subgoal_scale", "actor_lr", "critic_lr", "adjacency_resolution", "adjacency_lr"):
            check_range(name, getattr(self, name), 0, low_open=True)
        for name in ("critic_weight_decay", "policy_noise", "noise_clip", "exploration_low",
                     "exploration_high", "adjacency_lambda", "margin_pos"):
            check_range(name, getattr(self, name), 0)
        for name in ("gamma_low", "gamma_high"):
            check_range(name, getattr(self, name), 0, 1, low_open=True)
        if self.margin_neg < self.margin_pos:
            raise ConfigError("margin_neg", self.margin_neg, f">= margin_pos ({self.margin_pos})",
                              related=("margin_pos",))
        for name in ("adjacency_interval", "adjacency_updates", "adjacency_batch",
                     "adjacency_hidden", "adjacency_embedding"):
            check_positive_int(name, getattr(self, name))


# what each level's transitions keep (everything else a collected step carries is dropped)
LOW_KEYS = [_keys.STATE, _keys.SUBGOAL, _keys.ACTION, ("next", _keys.STATE), ("next", _keys.SUBGOAL),
            ("next", _keys.SUBGOAL_REWARD), ("next", _keys.DONE), ("next", _keys.TERMINATED)]
HIGH_KEYS = [_keys.OBSERVATION, _keys.SUBGOAL_PROPOSAL, _keys.SEGMENT_STATES, _keys.SEGMENT_ACTIONS,
             _keys.SEGMENT_LENGTH, ("next", _keys.OBSERVATION), ("next", _keys.STATE),
             ("next", _keys.REWARD), ("next", _keys.DONE), ("next", _keys.TERMINATED)]


class HIROAgent(LowHighLearnersMixin, OptimizersMixin, nn.Module):
    """HIRO (and HRAC with ``config.adjacency``) for one env.

    The acting policy is one ``TensorDictSequential``:

        observation and state norms -> high-level actor (+ Gaussian noise) -> SubgoalGate
        -> subgoal norm -> low-level actor (+ Gaussian noise)

    Args:
        config: the method's settings.
        obs_dim, state_dim: sizes of ``"observation"`` and ``"state"``.
        action_spec: the env's action box.
        indices: the subgoal coordinates of the state.
        hidden, tau: network sizes and the soft target rate (shared with HAS).
        fast_losses: both levels' TD3 losses through
            :class:`~torchrl_has.objectives.fast.FastTD3Loss`, their targets through
            :class:`~torchrl_has.objectives.fast.ForeachSoftUpdate`, and the off-policy
            correction's candidates through the low actor in blocks of rows (the same
            losses, gradients, targets and choices, bit for bit; tested); ``False``:
            TorchRL's ``TD3Loss`` and ``SoftUpdate`` and one pass over all candidates
            (the reference path).

    Example:
        >>> from torchrl.data import Bounded
        >>> agent = HIROAgent(HIROConfig(c=3), obs_dim=4, state_dim=2,
        ...                   action_spec=Bounded(-1.0, 1.0, shape=(2,)), indices=[0, 1], hidden=(16,))
        >>> list(agent.learners())
        ['low', 'high']
    """

    def __init__(self, config: HIROConfig, *, obs_dim: int, state_dim: int, action_spec: Bounded,
                 indices, hidden=(256, 256), tau: float = 0.005, fast_losses: bool = True) -> None:
        super().__init__()
        config.validate()
        self.config = config
        hidden = tuple(hidden)
        box = scaled_box(action_spec, 1.0)
        act_dim = box.shape[-1]
        self.register_buffer("indices", torch.as_tensor(list(indices), dtype=torch.long))
        g = self.indices.numel()
        self.register_buffer("scale", torch.full((g,), float(config.subgoal_scale)))
        proposal_box = Bounded(-1.0, 1.0, shape=(g,))

        self.obs_norm = ObservationNorm(obs_dim)
        self.state_norm = ObservationNorm(state_dim, in_key=_keys.STATE, out_key=_keys.STATE_NORM)
        self.subgoal_norm = SubgoalNorm(self.scale)
        self.subgoal_reward = SubgoalReward(self.indices.tolist())
        self.high_actor = make_deterministic_actor(
            obs_dim, proposal_box, in_keys=[_keys.OBSERVATION_NORM], out_key=_keys.SUBGOAL_PROPOSAL, hidden=hidden)
        self.low_actor = make_deterministic_actor(
            state_dim + g, box, in_keys=[_keys.STATE_NORM, _keys.SUBGOAL_NORM], out_key=_keys.ACTION, hidden=hidden)
        half = (box.space.high - box.space.low) / 2
        self.high_noise = AdditiveGaussianModule(
            Composite({_keys.SUBGOAL_PROPOSAL: proposal_box}), sigma_init=config.exploration_high,
            sigma_end=config.exploration_high, action_key=_keys.SUBGOAL_PROPOSAL)
        self.low_noise = AdditiveGaussianModule(
            Composite({_keys.ACTION: box}), sigma_init=config.exploration_low, sigma_end=config.exploration_low,
            std=half.tolist(), action_key=_keys.ACTION)
        self.policy = TensorDictSequential(
            self.obs_norm, self.state_norm, self.high_actor, self.high_noise, SubgoalGate(self.scale),
            self.subgoal_norm, self.low_actor, self.low_noise,
        )

        def td3(actor, critic, spec):
            loss = TD3Loss(actor, critic, action_spec=spec, policy_noise=config.policy_noise,
                           noise_clip=config.noise_clip, loss_function="smooth_l1")
            return loss

        self.low_loss = td3(self.low_actor, make_critic(state_dim, act_dim, hidden=hidden, obs_key=_keys.STATE_NORM,
                                                        extra_keys=[_keys.SUBGOAL_NORM], extra_dim=g), box)
        self.low_loss.set_keys(reward=_keys.SUBGOAL_REWARD)
        self.low_loss.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma_low)
        self.high_loss = td3(self.high_actor, make_critic(obs_dim, g, hidden=hidden, input_key=_keys.SUBGOAL_PROPOSAL),
                             proposal_box)
        self.high_loss.set_keys(action=_keys.SUBGOAL_PROPOSAL)
        self.high_loss.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma_high)
        updater = ForeachSoftUpdate if fast_losses else SoftUpdate
        self.target_updaters = {name: updater(loss, tau=tau)
                                for name, loss in (("low", self.low_loss), ("high", self.high_loss))}
        # the loss modules stay the reference (and what checkpoints and optimisers hold)
        self._loss_paths = {name: FastTD3Loss(loss) if fast_losses else loss
                            for name, loss in (("low", self.low_loss), ("high", self.high_loss))}
        self._correction_rows = CORRECTION_ROWS if fast_losses else None

        def adam(params, lr, decay=0.0):
            return torch.optim.Adam(list(params), lr=lr, weight_decay=decay)

        self.optimizers = {}
        for name, loss in (("low", self.low_loss), ("high", self.high_loss)):
            self.optimizers[f"{name}_actor"] = adam(loss.actor_network_params.values(True, True), config.actor_lr)
            self.optimizers[f"{name}_critic"] = adam(loss.qvalue_network_params.values(True, True),
                                                     config.critic_lr, config.critic_weight_decay)
        self.adjacency_net = self.adjacency_memory = None
        if config.adjacency:
            self.adjacency_net = AdjacencyNetwork(g, config.adjacency_hidden, config.adjacency_embedding)
            self.adjacency_memory = AdjacencyMemory(self.indices.tolist(), k=config.c,
                                                    resolution=config.adjacency_resolution)
            self.adjacency_loss = AdjacencyLoss(self.adjacency_net, config.margin_pos, config.margin_neg)
            self.adjacency_penalty = AdjacencyPenalty(self.adjacency_net, self.indices, config.adjacency_resolution,
                                                      epsilon=(config.margin_pos + config.margin_neg) / 2)
            self.optimizers["adjacency"] = adam(self.adjacency_net.parameters(), config.adjacency_lr)
        self.register_buffer("_step", torch.zeros((), dtype=torch.long))
        self.register_buffer("_adjacency_trained_at", torch.zeros((), dtype=torch.long))

    # --- the training loop's agent interface ------------------------------------------------
    def observe(self, batch: TensorDictBase) -> None:
        """Input statistics; HRAC: the adjacency memory, and psi's training when due."""
        self.obs_norm.update(batch)
        self.state_norm.update(batch)
        if self.adjacency_memory is not None:
            self.adjacency_memory.add(batch)
            if int(self._step) - int(self._adjacency_trained_at) >= self.config.adjacency_interval:
                self.train_adjacency()
                self._adjacency_trained_at.fill_(int(self._step))

    def set_training_step(self, step: int) -> None:
        self._step.fill_(int(step))

    def transitions(self, batch: TensorDictBase) -> dict[str, TensorDictBase]:
        """Low level: every env step, with ("next", "subgoal") = h(s, g, s') and its
        reward; high level: one transition per segment, from the row that ends it."""
        batch = batch.reshape(-1)
        low = batch.select(*[k for k in LOW_KEYS if k != ("next", _keys.SUBGOAL) and k != ("next", _keys.SUBGOAL_REWARD)])
        low.set(("next", _keys.SUBGOAL), batch.get(("next", _keys.CARRIED_SUBGOAL)))
        self.subgoal_reward(low)
        nxt = batch.get("next")
        ends = (nxt.get(_keys.IS_DECISION) | nxt.get(_keys.DONE)).reshape(-1)
        rows = nxt[ends]
        high = rows.select(_keys.SEGMENT_STATES, _keys.SEGMENT_ACTIONS, _keys.SEGMENT_LENGTH).clone()
        high.set(_keys.OBSERVATION, rows.get(_keys.SEGMENT_OBSERVATION))
        high.set(_keys.SUBGOAL_PROPOSAL, rows.get(_keys.SEGMENT_SUBGOAL) / self.scale)
        high.set("next", rows.select(_keys.OBSERVATION, _keys.STATE, _keys.DONE, _keys.TERMINATED).clone())
        high.set(("next", _keys.REWARD), rows.get(_keys.SEGMENT_REWARD))
        return {"low": low, "high": high}

    # --- the learners ---------------------------------------------------------------------
    def _td3_step(self, name: str, batch: TensorDictBase, extra: torch.Tensor | None = None) -> dict:
        out = self._loss_paths[name](batch)
        actor_loss = out["loss_actor"] if extra is None else out["loss_actor"] + extra
        # one backward for both: the actor's loss reads detached views of the critic's
        # parameters, which the critic's step would change in place before it ran
        optimizer_step(name, Joint(self.optimizers[f"{name}_actor"], self.optimizers[f"{name}_critic"]),
                       actor_loss + out["loss_qvalue"])
        self.target_updaters[name].step()
        return {"loss_actor": out["loss_actor"].item(), "loss_qvalue": out["loss_qvalue"].item()}

    def update_low(self, batch: TensorDictBase) -> dict[str, float]:
        """One TD3 step of the low level on -||s + g - s'||."""
        self.state_norm(batch)
        self.subgoal_norm(batch)
        metrics = self._td3_step("low", batch)
        metrics["subgoal_reward"] = batch.get(("next", _keys.SUBGOAL_REWARD)).mean().item()
        return metrics

    def update_high(self, batch: TensorDictBase) -> dict[str, float]:
        """One TD3 step of the high level, on subgoals relabelled by the off-policy
        correction; HRAC adds the adjacency penalty to the actor's loss."""
        metrics: dict[str, float] = {}
        if self.config.correction:
            proposal, chosen = correct_subgoals(batch, self.low_actor, self.state_norm, self.indices, self.scale,
                                                self.config.candidates, rows=self._correction_rows)
            batch.set(_keys.SUBGOAL_PROPOSAL, proposal)
            metrics["relabelled"] = (chosen != 0).float().mean().item()
        self.obs_norm(batch)
        penalty = None
        if self.adjacency_net is not None:
            subgoal = self.high_actor(batch.select(_keys.OBSERVATION_NORM).clone()).get(_keys.SUBGOAL_PROPOSAL)
            penalty = self.adjacency_penalty(batch.get(_keys.SEGMENT_STATES)[:, 0], subgoal * self.scale)
            metrics["adjacency_penalty"] = penalty.item()
            penalty = self.config.adjacency_lambda * penalty
        metrics.update(self._td3_step("high", batch, penalty))
        return metrics

    def train_adjacency(self) -> dict[str, float]:
        """HRAC: trains psi on pairs of visited cells drawn from the adjacency memory."""
        cfg = self.config
        if len(self.adjacency_memory) < 2:
            return {}
        total = 0.0
        for _ in range(cfg.adjacency_updates):
            a, b, label = self.adjacency_memory.sample_pairs(cfg.adjacency_batch)
            loss = self.adjacency_loss(a, b, label)
            optimizer_step("adjacency", self.optimizers["adjacency"], loss)
            total += loss.item()
        return {"loss": total / cfg.adjacency_updates}

    def buffer_capacity(self, name: str, size: int, batch_size: int) -> int:
        """The high level stores one transition per subgoal (every ``c`` env steps)."""
        return max(size // self.config.c, batch_size) if name == "high" else size


def make_hiro_env(task: str, hiro: HIROConfig, *, seed: int, num_envs: int, reward: str = "goal",
                  max_episode_steps: int | None = None):
    """The task's env with HIRO's goal-transition transform appended."""
    env = make_env(task, seed=seed, num_envs=num_envs, reward=reward, max_episode_steps=max_episode_steps)
    env.append_transform(SubgoalTransition(subgoal_indices(task, hiro.subgoal_space), hiro.c, hiro.subgoal_scale))
    return env


def _make_env(cfg, *, seed: int, num_envs: int):
    return make_hiro_env(cfg.env.task, cfg.hiro, seed=seed, num_envs=num_envs, reward=cfg.env.reward,
                         max_episode_steps=cfg.env.max_episode_steps)


def _make_agent(cfg, env) -> HIROAgent:
    spec = env.observation_spec
    return HIROAgent(cfg.hiro, obs_dim=spec[_keys.OBSERVATION].shape[-1], state_dim=spec[_keys.STATE].shape[-1],
                     action_spec=env.full_action_spec[_keys.ACTION],
                     indices=subgoal_indices(cfg.env.task, cfg.hiro.subgoal_space),
                     hidden=cfg.network.hidden, tau=cfg.optim.tau)


def _validate(cfg) -> None:
    check_only_sac_settings(cfg)
    if cfg.her.enabled:
        raise ConfigError("her.enabled", True, "false with algorithm='hiro' (HIRO and HRAC "
                          "learn without hindsight relabelling)", related=("algorithm",))
    try:
        cfg.hiro.validate()
        subgoal_indices(cfg.env.task, cfg.hiro.subgoal_space)
    except ConfigError as err:
        raise err.within("hiro") from None


register(Algorithm("hiro", make_env=_make_env, make_agent=_make_agent, validate=_validate, sections={"hiro": HIROConfig}))
