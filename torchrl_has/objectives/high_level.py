"""High-level SAC over options with the extended-state target of Eq. 6.

TorchRL's ``SACLoss`` (and ``DiscreteSACLoss`` for HAS-CO) does the actor, entropy and
critic regression; only the bootstrap value at the next decision state changes. The critic
learns Q(s_t, o_t) of the *activated* option o_t, whose transition reward is the segment
reward R_t (Eq. 2), and bootstraps with

    V(s') = E_{o+ ~ pi_O(.|s')} [ (1 - beta(o+)) Q'(s', o_t) + beta(o+) (Q'(s', o+) - alpha log pi_O(o+|s')) ]

with Q' the target critics (min over twin heads) and beta of Eq. 4 without the
interruption incentive (an exploration device, not part of the value). o_t is the option
that is the previous option at s'. The entropy bonus applies where a new option is taken.
With ``target_incentive`` the target's beta is the acting one, clamp(beta + incentive, 0, 1):
V(s') is then the value of the scheduler that collects the data, whose kept options the
batch holds (``docs/DESIGN.md``, "The incentive in the target").

With anchored skills the critic also reads how far the option has gone, Q(s, o, d)
(``context_key``): d_t for the activated option at s_t (0 where it starts), d' for o_t
kept at s', and 0 for a fresh option: o+ in the target and the actor's sampled option.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import DiscreteSACLoss, SACLoss
from torchrl.objectives.sac import compute_rsample_log_prob

from torchrl_has import _keys
from torchrl_has.modules.termination import GapScale, beta_eta, call_heads, gap_scaled_temperature


def extended_state_value(
    q_plus: torch.Tensor, q_prev: torch.Tensor, beta: torch.Tensor, log_prob: torch.Tensor, alpha
) -> torch.Tensor:
    """V(s') of Eq. 6 at one draw o+ ~ pi_O(.|s'):
    (1 - beta) Q'(s', o_t) + beta (Q'(s', o+) - alpha log pi_O(o+|s')).

    Example:
        >>> t = torch.tensor
        >>> extended_state_value(t([2.0]), t([1.0]), t([0.5]), t([-1.0]), 0.5).item()
        1.75
    """
    return (1 - beta) * q_prev + beta * (q_plus - alpha * log_prob)


def bootstrap_target(loss, tensordict: TensorDictBase) -> torch.Tensor:
    """TD(0) target of ``loss`` with its own ``next_state_value`` as V(s'), without gradient."""
    tensordict = tensordict.clone(False)
    with torch.no_grad():
        tensordict.set(
            ("next", loss.value_estimator.tensor_keys.value), loss.next_state_value(tensordict)
        )
        return loss.value_estimator.value_estimate(tensordict).squeeze(-1)


class HighLevelSACLoss(SACLoss):
    """SAC for the option policy pi_O and the high-level critic Q(s, o), Eq. 6 target.

    Args:
        actor_network: the option policy (:func:`~torchrl_has.modules.make_option_policy`).
        qvalue_network: Q(s, o) reading the option under the ``action`` key (``"option"``).
        temperature: tau of beta in the target, > 0 (the acting termination's tau).
        gap_scale: a :class:`~torchrl_has.modules.GapScale` for the scale-free beta =
            sigmoid(gap / (tau c)); each target computation first merges its batch's gaps
            |Q'(s',o+) - Q'(s',o_t)| into it. ``None``: beta = sigmoid(gap / tau).
        keeps_options: ``False`` where the acting termination switches at every decision
            (static scheduling, ``termination="always"``): beta is then 1 at s', and
            V(s') = E[Q'(s', o+) - alpha log pi_O(o+|s')], the value of the policy that acts.
        target_incentive: ``None`` (the first reading, ``docs/DESIGN.md``): the target's beta has no
            incentive. A callable returning the signed incentive now (e.g.
            :meth:`~torchrl_has.modules.HASTermination.incentive`): the target's beta is
            clamp(beta + incentive(), 0, 1), as the acting switch's.
        context_key: a critic input that says how far the activated option has gone
            (anchored skills: its standardised displacement), 0 for a fresh option. The
            batch carries it for o_t at s_t and, under ``"next"``, for o_t kept at s';
            the loss sets it to 0 wherever the critic scores a new option.
        **kwargs: passed to ``SACLoss`` (``num_qvalue_nets``, ``target_entropy``,
            ``alpha_init``, ``action_spec``, ...).

    Keys are TorchRL's (``set_keys``); the defaults differ in ``action="option"``: the
    critic is trained on the activated option. A high-level transition carries the
    segment reward R_t under ``("next", "reward")`` (see
    :class:`~torchrl_has.data.TransitionBuilder`).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_has.modules import make_option_policy, make_critic
        >>> actor = make_option_policy(4, 3)
        >>> critic = make_critic(4, 3, input_key="option")
        >>> loss = HighLevelSACLoss(actor, critic)
        >>> td = TensorDict({
        ...     "observation_norm": torch.randn(8, 4), "option": torch.rand(8, 3) * 2 - 1,
        ...     "next": {"observation_norm": torch.randn(8, 4), "reward": torch.zeros(8, 1),
        ...              "done": torch.zeros(8, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(8, 1, dtype=torch.bool)}}, [8])
        >>> sorted(k for k in loss(td).keys() if k.startswith("loss"))
        ['loss_actor', 'loss_alpha', 'loss_qvalue']
    """

    @dataclass
    class _AcceptedKeys(SACLoss._AcceptedKeys):
        action: NestedKey = _keys.OPTION

    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor_network,
        qvalue_network,
        *,
        temperature: float = 1.0,
        gap_scale: GapScale | None = None,
        context_key: NestedKey | None = None,
        keeps_options: bool = True,
        target_incentive: Callable[[], float] | None = None,
        **kwargs,
    ):
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        if context_key is not None and context_key not in qvalue_network.in_keys:
            raise ValueError(f"context_key {context_key!r} is not an input of the critic "
                             f"({list(qvalue_network.in_keys)})")
        kwargs.setdefault("delay_qvalue", True)
        if kwargs.get("target_entropy", "auto") == "auto" and "action_spec" not in kwargs:
            # SAC's "auto" (-dim) from the actor's own spec: the loss's action key is the
            # activated option, which the actor's spec does not name.
            (sample_key,) = actor_network.dist_sample_keys
            kwargs["target_entropy"] = -float(actor_network.spec[sample_key].shape[-1])
        super().__init__(actor_network, qvalue_network, **kwargs)
        self.temperature = float(temperature)
        self.gap_scale = gap_scale
        self.context_key = context_key
        self.keeps_options = bool(keeps_options)
        self.target_incentive = target_incentive
        # SACLoss takes the action key from the actor's sample key (o+); the critic is
        # trained on, and the actor loss evaluates it under, the activated option's key.
        self.set_keys(action=self.default_keys.action)

    def next_state_value(self, tensordict: TensorDictBase) -> torch.Tensor:
        """V(s') of Eq. 6 for each transition, shape [..., 1], without gradient."""
        keys = self.tensor_keys
        next_td = tensordict.get("next").copy()
        with torch.no_grad():
            with set_exploration_type(ExplorationType.RANDOM), self.actor_network_params.to_module(
                self.actor_network, preserve_module_state=False
            ):
                dist = self.actor_network.get_dist(next_td)
                o_plus, log_prob = compute_rsample_log_prob(dist)
            q_in = next_td.select(*self.qvalue_network.in_keys, strict=False)
            kept = q_in.copy()
            q_in.set(keys.action, o_plus)
            self._fresh(q_in)
            q_plus = call_heads(self.qvalue_network, self.target_qvalue_network_params, q_in)
            q_plus = q_plus.get(keys.state_action_value).min(0)[0]
            q_in = kept
            q_in.set(keys.action, tensordict.get(keys.action))
            q_prev = call_heads(self.qvalue_network, self.target_qvalue_network_params, q_in)
            q_prev = q_prev.get(keys.state_action_value).min(0)[0]
            beta = self.target_switch_probability(q_plus, q_prev)
            return extended_state_value(q_plus, q_prev, beta, log_prob.reshape(q_plus.shape), self._alpha)

    def _fresh(self, td: TensorDictBase) -> TensorDictBase:
        """Sets the context to that of a new option (0), in place."""
        if self.context_key is not None:
            td.set(self.context_key, torch.zeros_like(td.get(self.context_key)))
        return td

    def actor_loss(self, tensordict: TensorDictBase):
        """SAC's actor loss; the critic scores the sampled option as a new one."""
        if self.context_key is not None:
            tensordict = self._fresh(tensordict.copy())
        return super().actor_loss(tensordict)

    def target_switch_probability(self, q_plus: torch.Tensor, q_prev: torch.Tensor) -> torch.Tensor:
        """beta of Eq. 4 in the target (no incentive unless ``target_incentive``); a gap
        scale first takes these gaps. 1 where the acting policy never keeps an option
        (``keeps_options=False``)."""
        if not self.keeps_options:
            return torch.ones_like(q_plus)
        if self.gap_scale is not None:
            self.gap_scale.update(q_plus - q_prev)
        incentive = None if self.target_incentive is None else self.target_incentive()
        return beta_eta(q_plus, q_prev, gap_scaled_temperature(self.temperature, self.gap_scale),
                        incentive=incentive)

    def _compute_target_v2(self, tensordict: TensorDictBase) -> torch.Tensor:
        """y = R_t + gamma_H (1 - terminated) V(s_{t+k})  (Eqs. 2 and 6)."""
        return bootstrap_target(self, tensordict)


class DiscreteHighLevelSACLoss(DiscreteSACLoss):
    """Discrete-option SAC for HAS-CO, with the termination network in the target.

    With discrete options the expectation over o+ is exact, and the switch probability is
    the learned termination beta'(s', o_t):

        V(s') = (1 - beta'(s', o_t)) Q'(s', o_t)
                + beta'(s', o_t) sum_o pi_O(o|s') (Q'(s', o) - alpha log pi_O(o|s'))

    Args:
        actor_network: the categorical option policy (``make_option_policy(discrete=True)``).
        qvalue_network: Q(s, .) over the N options (:func:`make_discrete_critic`).
        termination_network: beta'(s, o-) (:class:`~torchrl_has.modules.TerminationNetwork`).
        num_options: N.
        **kwargs: passed to ``DiscreteSACLoss``.
    """

    @dataclass
    class _AcceptedKeys(DiscreteSACLoss._AcceptedKeys):
        action: NestedKey = _keys.OPTION
        observation: NestedKey = _keys.OBSERVATION_NORM

    default_keys = _AcceptedKeys

    def __init__(self, actor_network, qvalue_network, termination_network, *, num_options: int, **kwargs):
        kwargs.setdefault("action_space", "one-hot")
        super().__init__(actor_network, qvalue_network, num_actions=num_options, **kwargs)
        # Kept out of this loss's parameters: the termination network has its own loss.
        self.__dict__["termination_network"] = termination_network

    def next_state_value(self, tensordict: TensorDictBase) -> torch.Tensor:
        """V(s') of the HAS-CO target, shape [..., 1], without gradient."""
        keys = self.tensor_keys
        next_td = tensordict.get("next").copy()
        with torch.no_grad():
            with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
                probs = self.actor_network.get_dist(next_td).probs
            log_probs = torch.log(probs.clamp_min(1e-8))
            q = call_heads(self.qvalue_network, self.target_qvalue_network_params, next_td)
            q = q.get(keys.action_value).min(0)[0]
            option = tensordict.get(keys.action).to(q.dtype)
            q_prev = (q * option).sum(-1, keepdim=True)
            v_new = (probs * (q - self._alpha * log_probs)).sum(-1, keepdim=True)
            beta = self.termination_network(next_td.get(keys.observation), option)
            return (1 - beta) * q_prev + beta * v_new

    def _compute_target(self, tensordict: TensorDictBase) -> torch.Tensor:
        """y = R_t + gamma_H (1 - terminated) V(s')  with the HAS-CO V(s') above."""
        return bootstrap_target(self, tensordict)
