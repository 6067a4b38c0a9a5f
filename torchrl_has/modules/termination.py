"""Termination: the scheduling decision of HAS (paper Sec. 3.2-3.4, Eqs. 4 and 8).

At a decision step the module turns the estimated option o+ and the previous option o-
into the activated option o:

- ``"adaptive"`` (HAS): switch with beta_eta(o+), where
  beta(o+) = sigmoid((Q(s,o+) - Q(s,o-)) / tau)                                   (Eq. 4)
  beta_eta = clamp(beta + sigma * 1[t < T l] (1 - t/(T l)) eta, 0, 1)             (Eq. 8)
  with Q the online high-level critic (min over its twin heads) and t the global training
  step (``docs/DESIGN.md``, "The interruption incentive (Eq. 8)", for the reading of the sign sigma and the clamp);
- ``"always"``: switch at every decision (static scheduling SS(k); HIDIO's);
- ``"learned"``: switch with beta'(s, o-) from a termination network (HAS-CO), trained by
  :class:`~torchrl_has.objectives.TerminationLoss`.

The first step of an episode always switches (there is no o-); between decision steps the
option is kept and nothing is sampled. When the exploration type is deterministic
(evaluation), the incentive is off and the switch is still sampled from beta: the
softmax's randomness is the scheduling method itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_has import _keys
from torchrl_has.modules._nets import check_positive_int, is_relu_mlp, mlp, stacked_linear_layers, stacked_mlp

MODES = ("adaptive", "always", "learned")
EVAL_SWITCHES = ("sample", "greedy")
_EVAL_TYPES = (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN)


def interruption_incentive(step: float, total_steps: float, eta: float, ell: float) -> float:
    """The annealed incentive size 1[t < T l] (1 - t/(T l)) eta of Eq. 8 (unsigned).

    Example:
        >>> interruption_incentive(0, 100, eta=0.1, ell=0.4)
        0.1
        >>> interruption_incentive(20, 100, eta=0.1, ell=0.4)
        0.05
        >>> interruption_incentive(40, 100, eta=0.1, ell=0.4)
        0.0
    """
    horizon = total_steps * ell
    if step >= horizon:
        return 0.0
    return (1.0 - step / horizon) * eta


def switch_probability(
    q_estimate: torch.Tensor,
    q_previous: torch.Tensor,
    temperature: float = 1.0,
) -> torch.Tensor:
    """beta(o+) = exp Q(s,o+) / (exp Q(s,o-) + exp Q(s,o+)), i.e. a sigmoid of the gap (Eq. 4)."""
    return torch.sigmoid((q_estimate - q_previous) / temperature)


def gap_scaled_temperature(temperature: float, gap_scale: GapScale | None = None) -> torch.Tensor | float:
    """tau of Eq. 4, times the running mean |Q+ - Q-| of ``gap_scale`` when there is one
    (the scale-free reading: beta = sigmoid(gap / (tau c)))."""
    if gap_scale is None:
        return temperature
    return temperature * gap_scale.value()


def beta_eta(
    q_estimate: torch.Tensor,
    q_previous: torch.Tensor,
    temperature: torch.Tensor | float = 1.0,
    incentive: float | None = None,
) -> torch.Tensor:
    """The switch probability of Eq. 4 with the incentive of Eq. 8:
    beta_eta = clamp(beta + sigma * incentive, 0, 1).

    Args:
        temperature: tau (times the gap scale: :func:`gap_scaled_temperature`).
        incentive: the signed incentive sigma 1[t < T l] (1 - t/(T l)) eta now (``None``:
            beta of Eq. 4 alone).

    Example:
        >>> beta_eta(torch.tensor([0.0]), torch.tensor([0.0]), incentive=0.7).item()
        1.0
    """
    beta = switch_probability(q_estimate, q_previous, temperature)
    if incentive is not None:
        beta = (beta + incentive).clamp(0.0, 1.0)
    return beta


class GapScale(nn.Module):
    """A running scale c of the high-level Q gap, for the scale-free reading of Eq. 4.

    beta = sigmoid((Q(s,o+) - Q(s,o-)) / (tau c)), with c the running mean of
    |Q(s',o+) - Q(s',o_t)| over the decisions the high-level target evaluates (o+ drawn from
    pi_O). A typical gap then moves beta to sigmoid(1/tau) whatever the reward's scale: with
    the -0.1 Fetch reward a gap worth one decision is about 0.3, which at a fixed tau = 1
    cannot move beta past 0.57 (``docs/DESIGN.md``, "The switch probability (Eq. 4)"). c is a mean over all batches seen until
    ``1/rate`` of them, then an exponential average with weight ``rate``.

    Args:
        rate: weight of a new batch's mean gap once ``1/rate`` batches were seen, in (0, 1].
        floor: lower bound of c (c is 0 before any Q differs).

    Example:
        >>> scale = GapScale(rate=0.5)
        >>> scale.update(torch.tensor([0.1, -0.3]))  # first batch: c = mean |gap| = 0.2
        >>> round(scale.value().item(), 4)
        0.2
        >>> scale.update(torch.tensor([0.6]))  # then c += 0.5 (0.6 - 0.2)
        >>> round(scale.value().item(), 4)
        0.4
    """

    def __init__(self, rate: float = 0.01, floor: float = 1e-6) -> None:
        super().__init__()
        if not 0.0 < rate <= 1.0:
            raise ValueError(f"rate must be in (0, 1], got {rate}")
        if not floor > 0:
            raise ValueError(f"floor must be > 0, got {floor}")
        self.rate = float(rate)
        self.floor = float(floor)
        self.register_buffer("scale", torch.ones(()))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    @torch.no_grad()
    def update(self, gap: torch.Tensor) -> None:
        """Merges the mean absolute gap of one batch of decisions."""
        self.count += 1
        weight = max(self.rate, 1.0 / float(self.count))
        self.scale += weight * (gap.abs().mean().to(self.scale.dtype) - self.scale)

    def value(self) -> torch.Tensor:
        """c, floored."""
        return self.scale.clamp_min(self.floor)


class TerminationNetwork(nn.Module):
    """beta'(s, o-): the probability of terminating the previous option (HAS-CO)."""

    def __init__(self, obs_dim: int, option_dim: int, hidden: Sequence[int] = (256, 256)):
        super().__init__()
        self.net = mlp(obs_dim + option_dim, 1, hidden)

    def forward(self, observation: torch.Tensor, prev_option: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(observation, prev_option))


def call_heads(
    module: TensorDictModuleBase, params: TensorDictParams | None, td: TensorDictBase
) -> TensorDictBase:
    """Runs ``module`` once per stacked parameter set (twin critics), as TorchRL losses do."""
    if params is None:
        return module(td).unsqueeze(0)

    def one(p, x):
        with p.to_module(module, preserve_module_state=False):
            return module(x)

    return torch.vmap(one, (0, None))(params, td)


class HASTermination(TensorDictModuleBase):
    """Writes the switch flag and the activated option at each env step.

    Args:
        mode: ``"adaptive"`` (HAS), ``"always"`` (static scheduling) or ``"learned"`` (HAS-CO).
        critic: the high-level critic Q(s, o), a module writing ``state_action_value``
            (required for ``"adaptive"``).
        critic_params: its stacked twin-head parameters, e.g. ``loss.qvalue_network_params``
            of the high-level SAC loss (``None``: the critic's own parameters, one head).
            Use :meth:`from_loss` to take both from a loss.
        termination_network: beta'(s, o-) (required for ``"learned"``).
        eta: interruption incentive size, in [0, 1]; 0 disables it (HAS-incentive).
        ell: incentive duration as a fraction of training, in [0, 1].
        incentive_sign: sigma, -1 (the printed sign, default) or +1.
        total_steps: T, the training budget in env steps (the annealing horizon); >= 1.
        temperature: tau of beta, > 0.
        gap_scale: a :class:`GapScale`: beta = sigmoid(gap / (tau c)), the scale-free
            reading (``None``: beta = sigmoid(gap / tau), the paper's at tau = 1).
            :meth:`from_loss` takes the loss's own, so acting and the Eq. 6 target agree.
        eval_switch: how evaluation (a deterministic exploration type) switches:
            ``"sample"`` from beta (default), or ``"greedy"``: iff beta > 0.5.
        context_key: a critic input that says how far the scored option has gone
            (anchored skills; see :class:`~torchrl_has.objectives.HighLevelSACLoss`):
            Q(s, o+) is scored with it at 0, Q(s, o-) with ``prev_context_key``'s value,
            how far o- has gone were it kept. :meth:`from_loss` takes the loss's.
        prev_context_key: where the acting tensordict holds that value for o-.

    The global env-step count t is a buffer (``training_step``), set by the training loop
    with :meth:`set_training_step`; being a buffer, collectors' weight syncing carries it.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_has.modules.intra_option import make_critic
        >>> critic = make_critic(4, 3, input_key="option")
        >>> term = HASTermination("adaptive", critic=critic, total_steps=1000)
        >>> td = TensorDict({
        ...     "observation_norm": torch.randn(2, 4), "option_estimate": torch.rand(2, 3),
        ...     "prev_option": torch.rand(2, 3), "is_decision": torch.ones(2, 1, dtype=torch.bool),
        ...     "is_init": torch.tensor([[True], [False]])}, [2])
        >>> bool(term(td)["switch"][0])  # an episode's first step always switches
        True
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = _keys.OBSERVATION_NORM
        option_estimate: NestedKey = _keys.OPTION_ESTIMATE
        prev_option: NestedKey = _keys.PREV_OPTION
        is_decision: NestedKey = _keys.IS_DECISION
        is_init: NestedKey = _keys.IS_INIT
        option: NestedKey = _keys.OPTION
        switch: NestedKey = _keys.SWITCH
        beta: NestedKey = _keys.BETA
        critic_option: NestedKey = _keys.OPTION  # the option key the critic reads
        state_action_value: NestedKey = "state_action_value"
        prev_context: NestedKey = _keys.PREV_OPTION_DISPLACEMENT_NORM

    def __init__(
        self,
        mode: str = "adaptive",
        *,
        critic: TensorDictModuleBase | None = None,
        critic_params: TensorDictParams | None = None,
        termination_network: nn.Module | None = None,
        eta: float = 0.1,
        ell: float = 0.4,
        incentive_sign: int = -1,
        total_steps: int = 1_000_000,
        temperature: float = 1.0,
        gap_scale: GapScale | None = None,
        eval_switch: str = "sample",
        context_key: NestedKey | None = None,
        prev_context_key: NestedKey = _keys.PREV_OPTION_DISPLACEMENT_NORM,
    ) -> None:
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"eta (interruption incentive) must be in [0, 1], got {eta}")
        if not 0.0 <= ell <= 1.0:
            raise ValueError(f"ell (incentive duration) must be in [0, 1], got {ell}")
        if incentive_sign not in (-1, 1):
            raise ValueError(f"incentive_sign must be -1 or +1, got {incentive_sign}")
        check_positive_int("total_steps", total_steps)
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        if eval_switch not in EVAL_SWITCHES:
            raise ValueError(f"eval_switch must be one of {EVAL_SWITCHES}, got {eval_switch!r}")
        if mode == "adaptive" and critic is None:
            raise ValueError("mode='adaptive' needs the high-level critic (critic=...)")
        if mode == "learned" and termination_network is None:
            raise ValueError("mode='learned' needs termination_network=...")
        self.mode = mode
        self.eta = float(eta)
        self.ell = float(ell)
        self.incentive_sign = int(incentive_sign)
        self.temperature = float(temperature)
        self.gap_scale = gap_scale
        self.eval_switch = eval_switch
        self.register_buffer("training_step", torch.zeros((), dtype=torch.long))
        self.register_buffer("total_steps", torch.tensor(int(total_steps), dtype=torch.long))
        if critic_params is not None:
            # The loss owns the twin-head parameters; the critic module is only the
            # skeleton they are loaded into, so it is kept out of this module's parameters.
            self.__dict__["critic"] = critic
            self.critic_params = critic_params
        else:
            self.critic = critic
            self.critic_params = None
        self.termination_network = termination_network
        self.context_key = context_key
        if context_key is not None and (critic is None or context_key not in critic.in_keys):
            raise ValueError(f"context_key {context_key!r} must be an input of the critic")
        self.tensor_keys = self._AcceptedKeys()
        self.tensor_keys.prev_context = prev_context_key
        self._set_io_keys()

    @classmethod
    def from_loss(cls, loss, mode: str = "adaptive", *, in_target: bool = False, **kwargs) -> HASTermination:
        """Builds the termination on the online twin critics of a high-level SAC loss.

        ``in_target``: the loss's Eq. 6 target takes this termination's incentive
        (``loss.target_incentive``), so its beta is the acting beta_eta (adaptive mode only:
        the others' target never keeps an option).
        """
        kwargs.setdefault("gap_scale", getattr(loss, "gap_scale", None))
        kwargs.setdefault("context_key", getattr(loss, "context_key", None))
        termination = cls(
            mode,
            critic=loss.qvalue_network,
            critic_params=loss.qvalue_network_params,
            **kwargs,
        )
        if in_target and mode == "adaptive":
            loss.target_incentive = termination.incentive
        return termination

    def beta_temperature(self) -> torch.Tensor | float:
        """tau, times the running gap scale c when there is one."""
        return gap_scaled_temperature(self.temperature, self.gap_scale)

    def _set_io_keys(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.observation, k.option_estimate, k.prev_option, k.is_decision, k.is_init]
        if self.context_key is not None:
            self.in_keys.append(k.prev_context)
        self.out_keys = [k.option, k.switch, k.beta]

    def set_keys(self, **kwargs: NestedKey) -> HASTermination:
        """Renames tensordict keys, e.g. ``set_keys(option="my_option")``."""
        _keys.rename(self.tensor_keys, "HASTermination", **kwargs)
        self._set_io_keys()
        return self

    # --- the interruption incentive's schedule -------------------------------------------
    def set_training_step(self, step: int) -> None:
        """Sets t of Eq. 8, the global env-step count of training."""
        self.training_step.fill_(int(step))

    def incentive(self) -> float:
        """Signed incentive sigma * 1[t < T l] (1 - t/(T l)) eta added to beta now."""
        size = interruption_incentive(
            float(self.training_step), float(self.total_steps), self.eta, self.ell
        )
        return self.incentive_sign * size

    # --- acting ------------------------------------------------------------------------------------
    def _stacked_layers(self):
        """The twin critics' stacked (weight, bias) layers where the critic is a ReLU MLP
        over ``cat(observation, option)``, for one batched pass; else ``None`` (vmap)."""
        k = self.tensor_keys
        critic = self.critic
        inputs = [k.observation, k.critic_option] + ([self.context_key] if self.context_key is not None else [])
        if self.critic_params is None or list(critic.in_keys) != inputs:
            return None
        if not is_relu_mlp(getattr(critic, "module", None)):
            return None
        if getattr(self, "_layers_of", None) is not self.critic_params:
            # cached: the leaves are the loss's parameters, changed in place by the optimiser
            self.__dict__["_layers_cache"] = stacked_linear_layers(self.critic_params)
            self.__dict__["_layers_of"] = self.critic_params  # not a submodule: no state_dict entry
        return self._layers_cache

    def q_value(self, observation: torch.Tensor, option: torch.Tensor,
                context: torch.Tensor | None = None) -> torch.Tensor:
        """min over heads of Q(s, o) (Q(s, o, context) with a ``context_key``), shape [..., 1]."""
        k = self.tensor_keys
        if (context is None) != (self.context_key is None):
            raise ValueError("q_value takes a context exactly when the termination has a context_key")
        layers = self._stacked_layers()
        if layers is not None:
            parts = [observation, option] + ([context] if context is not None else [])
            return stacked_mlp(layers, torch.cat(parts, -1)).min(0)[0]
        values = {k.observation: observation, k.critic_option: option}
        if context is not None:
            values[self.context_key] = context
        td = TensorDict(values, batch_size=observation.shape[:-1])
        return call_heads(self.critic, self.critic_params, td).get(k.state_action_value).min(0)[0]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        values = [tensordict.get(key, None) for key in self.in_keys]
        missing = [key for key, value in zip(self.in_keys, values) if value is None]
        if missing:
            hint = " (add torchrl.envs.InitTracker() to the env)" if k.is_init in missing else ""
            raise KeyError(f"HASTermination needs keys {missing} in the tensordict{hint}")
        _, estimate, prev, is_decision, is_init = values[:5]
        if not (is_decision.any() or is_init.any()):
            # no row decides: every row keeps o- with beta 0 (2 steps in 3 with k = 3);
            # what the general path below gives, without its ops or its random draw
            beta = torch.zeros(is_decision.shape, dtype=prev.dtype, device=prev.device)
            tensordict.set(k.option, prev.clone())
            tensordict.set(k.switch, torch.zeros(is_decision.shape, dtype=torch.bool, device=prev.device))
            tensordict.set(k.beta, beta)
            return tensordict
        estimate = estimate.to(prev.dtype)
        evaluating = exploration_type() in _EVAL_TYPES
        with torch.no_grad():
            if self.mode == "always":
                beta = torch.ones_like(is_decision, dtype=prev.dtype)
            elif self.mode == "adaptive":
                if not (is_decision & ~is_init).any():
                    # no row decides by beta: skip the twin-critic passes (2 steps in 3 with k = 3)
                    beta = torch.zeros_like(is_decision, dtype=prev.dtype)
                else:
                    obs = tensordict.get(k.observation)
                    context = None
                    if self.context_key is not None:
                        # o+ starts here (0); o- has gone as far as it has
                        kept = tensordict.get(k.prev_context).to(obs.dtype)
                        context = torch.stack([torch.zeros_like(kept), kept])
                    # Q(s, o+) and Q(s, o-) in one pass over both heads
                    q = self.q_value(torch.stack([obs, obs]), torch.stack([estimate, prev]), context)
                    beta = beta_eta(q[0], q[1], self.beta_temperature(),
                                    incentive=self.incentive() if not evaluating and self.eta > 0 else None)
            else:
                beta = self.termination_network(tensordict.get(k.observation), prev)
            # the probability this step switched with: 1 at an episode's start, beta at
            # a decision, 0 in between
            beta = torch.where(is_init, 1.0, torch.where(is_decision, beta, 0.0))
            if evaluating and self.eval_switch == "greedy":
                switch = is_init | (beta > 0.5)
            else:
                switch = torch.rand_like(beta) < beta
        tensordict.set(k.option, torch.where(switch, estimate, prev))
        tensordict.set(k.switch, switch)
        tensordict.set(k.beta, beta)
        return tensordict
