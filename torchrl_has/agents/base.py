"""What every agent offers the training loop, the registry of algorithms, and the parts
the agents share.

:class:`Agent` is the contract :class:`~torchrl_has.train.Trainer` calls; an algorithm is
an :class:`Algorithm` entry of :data:`ALGORITHMS` (its name, env maker, agent maker and
cross-setting checks), which the trainer looks up by ``TrainConfig.algorithm``. What
differs per algorithm lives in its entry and its agent, none of it in the trainer.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Bounded

from torchrl_has import _keys
from torchrl_has.settings import ConfigError

if TYPE_CHECKING:
    from torchrl.envs import EnvBase

    from torchrl_has.train import TrainConfig


@runtime_checkable
class Agent(Protocol):
    """The agent interface of the training loop.

    Per collected batch the loop calls ``set_training_step``, ``observe``, ``transitions``
    (each stream into the replay buffer of that name), ``step_metrics``, then
    ``learn_on_policy`` on the batch and ``update`` of each learner on samples of its buffer.
    """

    #: the acting policy, run by the collector (its weights synced to worker processes)
    policy: nn.Module
    optimizers: dict[str, torch.optim.Optimizer]

    def observe(self, batch: TensorDictBase) -> None:
        """Adds a collected batch to the running input statistics."""

    def set_training_step(self, step: int) -> None:
        """The global env-step count (schedules read it)."""

    def transitions(self, batch: TensorDictBase) -> dict[str, TensorDictBase]:
        """A collected batch split into the stored transitions, by replay buffer name."""

    def learners(self) -> dict[str, str]:
        """Learner name -> the replay buffer it samples from."""

    def sample_keys(self) -> dict[str, list]:
        """Replay buffer -> the stored keys its learners read (absent: all of them)."""

    def buffer_capacity(self, name: str, size: int, batch_size: int) -> int:
        """Capacity of replay buffer ``name`` given the run's ``size`` in env steps."""

    def relabel_drops_cut(self, name: str) -> bool:
        """Whether buffer ``name``'s relabelling drops the segments the time limit cut."""

    def update(self, name: str, batch: TensorDictBase) -> dict[str, float]:
        """One update of learner ``name`` on a sampled batch."""

    def learn_on_policy(self, batch: TensorDictBase) -> dict[str, tuple[int, dict[str, float]]]:
        """On-policy learners: {learner: (updates run, their metrics)} on a collected batch."""

    def step_metrics(self) -> dict[str, float]:
        """The agent's own figures after a batch (logged with the batch's)."""

    def builder_state(self) -> dict:
        """What the agent keeps between batches besides its modules (for checkpoints)."""

    def load_builder_state(self, state: dict) -> None: ...

    def optimizer_state_dict(self) -> dict: ...

    def load_optimizer_state_dict(self, state: dict) -> None: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict): ...

    def named_parameters(self) -> Iterator[tuple[str, nn.Parameter]]: ...


@dataclass(frozen=True)
class Algorithm:
    """One algorithm of the training loop.

    Attributes:
        name: the value of ``TrainConfig.algorithm``.
        make_env: ``(cfg, seed=, num_envs=)`` -> the task's env with what the agent needs
            appended (the scheduler transform, the goal transition, the frame skip).
        make_agent: ``(cfg, env)`` -> the :class:`Agent`, sized from the env's specs.
        validate: ``(cfg)`` -> raises a :class:`~torchrl_has.settings.ConfigError` for a
            setting of its own sections, or one it cannot take together with the others.
        sections: its own settings, by their key in the recipe's config (a field of
            ``TrainConfig`` each, ``None`` in the runs of other algorithms) -> the
            dataclass that holds them; only its variants load them.
    """

    name: str
    make_env: Callable[..., EnvBase]
    make_agent: Callable[[TrainConfig, EnvBase], Agent]
    validate: Callable[[TrainConfig], None]
    sections: Mapping[str, type] = field(default_factory=dict)


#: algorithm name -> its entry; each agent module registers its own
ALGORITHMS: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    ALGORITHMS[algorithm.name] = algorithm
    return algorithm


def algorithm(name: str) -> Algorithm:
    """The registered entry of ``name`` (the agent modules register on import)."""
    import torchrl_has.agents  # noqa: F401  (registers every algorithm)

    return ALGORITHMS[name]


def check_only_sac_settings(cfg: TrainConfig, *, conventions: bool = False) -> None:
    """The settings only flat SAC takes are at their defaults (every other algorithm's check).

    ``conventions``: the algorithm also takes the reward's scale, the critic loss and raw
    observations (HAS does; :func:`check_conventions_settings`)."""
    if cfg.optim.target_entropy is not None:
        raise ConfigError("optim.target_entropy", cfg.optim.target_entropy,
                          "null unless algorithm='sac' (the entropy target is flat SAC's "
                          "setting; HAS's learners keep TorchRL's)", related=("algorithm",))
    if cfg.optim.fast_sac:
        raise ConfigError("optim.fast_sac", cfg.optim.fast_sac,
                          "false unless algorithm='sac' (flat SAC's switch; HAS's learners "
                          "always take the fast path)", related=("algorithm",))
    if not conventions:
        check_conventions_settings(cfg)
    if cfg.action_repeat > 1:
        raise ConfigError("action_repeat", cfg.action_repeat,
                          "1 with algorithm='has' (SACR's repeat needs algorithm='sac'; HAS "
                          "repeats options via k)", related=("algorithm",))


def check_conventions_settings(cfg: TrainConfig) -> None:
    """The reward's scale, the critic loss and the observation's standardisation are at
    their defaults: the algorithms other than flat SAC and HAS keep them there."""
    if cfg.optim.critic_loss != "smooth_l1":
        raise ConfigError("optim.critic_loss", cfg.optim.critic_loss,
                          "'smooth_l1' unless algorithm is 'sac' or 'has'", related=("algorithm",))
    if cfg.env.reward_scale != 0.1:
        raise ConfigError("env.reward_scale", cfg.env.reward_scale,
                          "0.1 unless algorithm is 'sac' or 'has' (the other algorithms' settings "
                          "were chosen at the paper's scale)", related=("algorithm",))
    if not cfg.network.observation_norm:
        raise ConfigError("network.observation_norm", cfg.network.observation_norm,
                          "true unless algorithm is 'sac' or 'has' (the other algorithms always "
                          "standardise)", related=("algorithm",))


# --- shared by the agents ----------------------------------------------------------------------
class OptimizersMixin:
    """Checkpointing of an agent's ``optimizers`` dict, one optimiser per learner."""

    optimizers: dict[str, torch.optim.Optimizer]

    def optimizer_state_dict(self) -> dict:
        return {name: opt.state_dict() for name, opt in self.optimizers.items()}

    def load_optimizer_state_dict(self, state: dict) -> None:
        for name, opt in self.optimizers.items():
            opt.load_state_dict(state[name])


class AgentDefaultsMixin:
    """The parts of :class:`Agent` most agents leave as they are: every buffer of the run's
    size, no relabelling rule of their own, no on-policy learner, no figures of their own
    and no state between batches."""

    def buffer_capacity(self, name: str, size: int, batch_size: int) -> int:
        return size

    def relabel_drops_cut(self, name: str) -> bool:
        return False

    def sample_keys(self) -> dict[str, list]:
        """No key selection: the transitions hold only what the learners read."""
        return {}

    def learn_on_policy(self, batch: TensorDictBase) -> dict[str, tuple[int, dict[str, float]]]:
        return {}

    def step_metrics(self) -> dict[str, float]:
        return {}

    def builder_state(self) -> dict:
        return {}

    def load_builder_state(self, state: dict) -> None:
        pass


class LowHighLearnersMixin(AgentDefaultsMixin):
    """The training loop's learner interface for an agent of two learners, ``"low"`` and
    ``"high"``, each sampling its own replay buffer of the transitions it reads in full
    (``update_low`` / ``update_high`` are the agent's)."""

    def learners(self) -> dict[str, str]:
        """Learner name -> the replay buffer it samples from."""
        return {"low": "low", "high": "high"}

    def update(self, name: str, batch) -> dict[str, float]:
        return getattr(self, f"update_{name}")(batch)


class OnPolicyStorageMixin(AgentDefaultsMixin):
    """An on-policy learner's storage: no replay buffer; the collected steps are kept (the
    builder state, so a resumed run continues the same batch) until ``config.horizon`` are
    stored, then the agent's ``learn(rollout)`` ([envs, T], time last) runs on all of them.

    The agent sets ``LEARNER`` (its learner's name) and ``ROLLOUT_KEYS`` (what it keeps of a
    step; the collector's trajectory ids are kept too where present) and sets ``_rollout``
    to ``None`` in its constructor.
    """

    LEARNER: str
    ROLLOUT_KEYS: list

    def transitions(self, batch: TensorDictBase) -> dict[str, TensorDictBase]:
        """None: the learner learns from its own rollout storage (:meth:`learn_on_policy`)."""
        return {}

    def learners(self) -> dict[str, str]:
        """No replay buffer: the learner runs through :meth:`learn_on_policy`."""
        return {}

    def update(self, name: str, batch: TensorDictBase) -> dict[str, float]:
        raise NotImplementedError(f"{self.LEARNER} learns on-policy: the training loop calls learn_on_policy(batch)")

    def builder_state(self) -> dict:
        """The steps stored towards the next batch."""
        return {} if self._rollout is None else {"rollout": self._rollout.clone()}

    def load_builder_state(self, state: dict) -> None:
        rollout = state.get("rollout")
        self._rollout = None if rollout is None else rollout.clone()

    @property
    def stored_steps(self) -> int:
        """Env steps stored towards the next batch."""
        return 0 if self._rollout is None else self._rollout.numel()

    def learn_on_policy(self, batch: TensorDictBase) -> dict[str, tuple[int, dict[str, float]]]:
        """Stores a collected batch ([T] or [envs, T]); once ``horizon`` steps are stored,
        learns from all of them and empties the storage.

        Returns:
            ``{LEARNER: (optimiser steps run, their mean metrics)}``: ``(0, {})`` while the
            horizon is not full.
        """
        steps = self._select(batch)
        if self._rollout is None:
            self._rollout = steps
        else:
            if steps.shape[0] != self._rollout.shape[0]:
                raise ValueError(f"a batch of {steps.shape[0]} env rows after batches of "
                                 f"{self._rollout.shape[0]}: {self.LEARNER.upper()}'s storage needs the "
                                 "same envs each batch")
            self._rollout = torch.cat([self._rollout, steps], dim=1)
        if self._rollout.numel() < self.config.horizon:
            return {self.LEARNER: (0, {})}
        rollout, self._rollout = self._rollout, None
        return {self.LEARNER: self.learn(rollout)}

    def _select(self, batch: TensorDictBase) -> TensorDictBase:
        if batch.ndim == 1:
            batch = batch.unsqueeze(0)
        if batch.ndim != 2:
            raise ValueError(f"expected a batch of shape [T] or [envs, T], got {tuple(batch.batch_size)}")
        keys = self.ROLLOUT_KEYS + ([_keys.TRAJ_IDS] if _keys.TRAJ_IDS in batch.keys(True) else [])
        return batch.select(*keys).detach().clone()


class Joint:
    """Several optimisers stepped as one (one backward for an actor and its critic)."""

    def __init__(self, *optimizers: torch.optim.Optimizer) -> None:
        self.optimizers = optimizers
        self.param_groups = [g for opt in optimizers for g in opt.param_groups]

    def zero_grad(self, set_to_none: bool = True) -> None:
        for opt in self.optimizers:
            opt.zero_grad(set_to_none=set_to_none)

    def step(self) -> None:
        for opt in self.optimizers:
            opt.step()


def scaled_box(spec: Bounded, scale: float) -> Bounded:
    """One env's action box of ``spec``, shrunk by ``scale`` around its centre.

    A batched env's spec carries its env dims (``[num_envs, A]``); the policy's bounds and
    SAC's target entropy (-A) are those of one env's action, so the box is unbatched here.
    """
    dim = spec.shape[-1]
    low, high = spec.space.low.reshape(-1, dim), spec.space.high.reshape(-1, dim)
    if not (torch.equal(low, low[:1].expand_as(low)) and torch.equal(high, high[:1].expand_as(high))):
        raise ValueError("the envs of a batch have different action boxes")
    low, high = low[0], high[0]
    centre, half = (high + low) / 2, (high - low) / 2 * scale
    return Bounded(centre - half, centre + half, shape=(dim,), dtype=spec.dtype, device=spec.device)


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel where torch has one for the device (CPU: since 2.4).

    Profiled on this CPU, the per-tensor (foreach) Adam step took about an eighth of a
    stock SAC update, and the fused step about a third of the foreach one's time.
    """
    return torch.optim.Adam(params, lr=lr, fused=True)


class NonFiniteError(FloatingPointError):
    """A learner produced a non-finite loss or gradient."""

    def __init__(self, learner: str, what: str) -> None:
        super().__init__(f"non-finite {what} in learner {learner!r}")
        self.learner = learner
        self.what = what


def optimizer_step(name: str, optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    """Backward and step, refusing a non-finite loss or gradient (the parameters stay as they were)."""
    if not torch.isfinite(loss):
        raise NonFiniteError(name, f"loss ({loss.item()})")
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    params = [p for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
    grad_norm = torch.nn.utils.get_total_norm([p.grad for p in params]) if params else None
    if grad_norm is not None and not torch.isfinite(grad_norm):
        raise NonFiniteError(name, "gradient")
    optimizer.step()
