"""MOC's losses: every option learns from every transition (Klissarov & Precup, 2021).

Option-critic updates only the option that acted; MOC updates each option o with the
probability that o could have produced the step. Writing o_{t-1} for the previous option,
beta_t(o) = beta(s_t, o) and pi_t(o) = pi_Omega(o|s_t), the weight of option o at step t is
(the paper's multi-updates weight, Sec. 3; the authors' ``prob_curr_opt``)

    w_t(o) = eta [beta_t(o_{t-1}) pi_t(o) + (1 - beta_t(o_{t-1})) 1[o = o_{t-1}]]
             + (1 - eta) 1[o = o_t]                                                  (W)

At an episode's first step there is no o_{t-1}: the option was drawn from pi_Omega, so
beta_t(o_{t-1}) is taken as 1 there (the authors set o_{t-1} = o_t at a reset instead).
Following the authors' code, eta itself is drawn once per PPO batch from Bernoulli(eta)
(:func:`sample_eta`); the paper writes the deterministic mixture, the same weights in
expectation.

The learners (the authors' ``pposgd_simple.py``, ``multi=True``):

- intra-option policies and critics: PPO's clipped surrogate on each option o in turn,
  weighted by w_t(o), with the ratio corrected for o not being o_t (:class:`MOCPPOLoss`);
- terminations: each option o's termination at s_t, weighted by the probability w_{t-1}(o)
  that o was the previous option (:class:`MOCTerminationLoss`; the paper's multi-update of
  the terminations, which the authors' continuous code leaves at the executed o_{t-1});
- policy over options: the authors' switch-weighted option advantage
  (:class:`OptionPolicyLoss`).

The advantages are GAE over the option values (:func:`moc_advantages`, the authors'
``add_vtarg_and_adv``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, LossModule
from torchrl.objectives.value.functional import generalized_advantage_estimate

from torchrl_has import _keys
from torchrl_has._torchrl import ppo_clip_bounds
from torchrl_has.modules.moc import all_option_probs, all_terminations


# --- the weights and ratios of the multi-option update -------------------------------------
def sample_eta(eta: float, generator: torch.Generator | None = None) -> float:
    """The eta of one PPO batch: a Bernoulli(eta) draw (the authors' ``sampled_eta``; the
    paper's mixture with eta itself has the same weights in expectation)."""
    return float(torch.rand((), generator=generator).item() < eta)


def option_update_weights(beta_prev: torch.Tensor, option_probs: torch.Tensor, prev_option: torch.Tensor,
                          option: torch.Tensor, is_init: torch.Tensor, eta: float) -> torch.Tensor:
    """w_t(o) = eta [beta_t(o_{t-1}) pi_t(o) + (1 - beta_t(o_{t-1})) 1[o = o_{t-1}]] + (1 - eta) 1[o = o_t]
    (Eq. W of the module docstring; paper Sec. 3), for every o: [..., N].

    Args:
        beta_prev: beta(s_t, o_{t-1}), [..., 1] (ignored where ``is_init``: taken as 1).
        option_probs: pi_Omega(.|s_t), [..., N].
        prev_option, option: one-hot o_{t-1} (zeros at a reset) and o_t, [..., N].
        is_init: an episode's first step, [..., 1].
        eta: the weight of the other options' share, in [0, 1].
    """
    beta = torch.where(is_init.bool(), torch.ones_like(beta_prev), beta_prev)
    prev = prev_option.to(option_probs.dtype)
    could = beta * option_probs + (1.0 - beta) * prev
    return eta * could + (1.0 - eta) * option.to(option_probs.dtype)


def option_transition_probs(betas: torch.Tensor, option_probs: torch.Tensor, option: torch.Tensor) -> torch.Tensor:
    """P(o_t | s_t, o_{t-1} = o) = beta(s_t, o) pi_Omega(o_t|s_t) + (1 - beta(s_t, o)) 1[o_t = o],
    for every previous option o: [..., N] (the authors' ``term_ratios`` before the log)."""
    option = option.to(betas.dtype)
    chosen = (option_probs * option).sum(-1, keepdim=True)
    return betas * chosen + (1.0 - betas) * option


def importance_log_ratios(action_log_probs: torch.Tensor, option: torch.Tensor, next_transition: torch.Tensor,
                          next_known: torch.Tensor) -> torch.Tensor:
    """rho_t(o) = log pi(a_t|s_t,o) - log pi(a_t|s_t,o_t) + log P(o_{t+1}|s_{t+1},o) - log P(o_{t+1}|s_{t+1},o_t)
    for every o: [..., N] (the authors' ``action_ratios + term_ratios``).

    The log-likelihood ratio of the step's action and of the next option choice, had o
    been active instead of o_t. The second term is left out (0) where o_{t+1} does not
    depend on o_t or is not known: after the episode's end, at the end of the rollout.

    Args:
        action_log_probs: log pi(a_t|s_t, o) for every o, [..., N].
        option: one-hot o_t, [..., N].
        next_transition: P(o_{t+1}|s_{t+1}, o) for every o (:func:`option_transition_probs`
            at t+1), [..., N].
        next_known: whether o_{t+1} follows from o_t in the data, [..., 1].
    """
    option = option.to(action_log_probs.dtype)
    action = action_log_probs - (action_log_probs * option).sum(-1, keepdim=True)
    log_p = next_transition.clamp_min(1e-12).log()
    switch = log_p - (log_p * option).sum(-1, keepdim=True)
    return action + torch.where(next_known.bool(), switch, torch.zeros_like(switch))


def option_state_values(q: torch.Tensor, option_probs: torch.Tensor) -> torch.Tensor:
    """V(s) = sum_o pi_Omega(o|s) Q(s, o), [..., 1] (the authors' ``op_vpred``)."""
    return (option_probs * q).sum(-1, keepdim=True)


def arrival_values(q: torch.Tensor, betas: torch.Tensor, option_probs: torch.Tensor) -> torch.Tensor:
    """U(s, o) = (1 - beta(s, o)) Q(s, o) + beta(s, o) V(s): the value of arriving in s with
    o active, for every o: [..., N] (option-critic's U; the authors' ``all_u_sw``)."""
    return (1.0 - betas) * q + betas * option_state_values(q, option_probs)


def moc_advantages(
    *, gamma: float, lmbda: float, q: torch.Tensor, betas: torch.Tensor, option_probs: torch.Tensor,
    next_q: torch.Tensor, next_betas: torch.Tensor, next_option_probs: torch.Tensor,
    option: torch.Tensor, prev_option: torch.Tensor, next_option: torch.Tensor, is_init: torch.Tensor,
    reward: torch.Tensor, cut: torch.Tensor, terminated: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """GAE over the option values (the authors' ``add_vtarg_and_adv``); time is dim -2.

    Intra-option: delta_t = r_t + gamma Q(s_{t+1}, o_{t+1}) - Q(s_t, o_t); where o_{t+1}
    is not in the data (``cut``: the episode or the rollout ends) its expectation
    U(s_{t+1}, o_t) is bootstrapped. A_t = GAE(delta), the return target A_t + Q(s_t, o_t).

    Option level: delta^Omega_t = r_t + gamma U(s_{t+1}, o_t) - U(s_t, o_{t-1}), with
    U(s_t, o_{t-1}) = V(s_t) at an episode's first step.

    Terminations: A^beta_t(o) = Q(s_t, o) - V(s_t) for every o.

    Args:
        q, betas, option_probs: Q(s_t, .), beta(s_t, .), pi_Omega(.|s_t), [..., T, N].
        next_q, next_betas, next_option_probs: the same at s_{t+1} (the step's
            ``("next", observation)``).
        option, prev_option, next_option: one-hot o_t, o_{t-1}, o_{t+1} ([..., T, N];
            ``next_option`` is read where ``cut`` is false only).
        is_init: [..., T, 1]; reward: [..., T, 1]; cut: the trajectory does not go on to
            the next row (done, or the rollout's end), [..., T, 1]; terminated: no bootstrap.

    Returns:
        ``advantage``, ``value_target`` ([..., T, 1]), ``option_advantage`` ([..., T, 1]) and
        ``termination_advantage`` ([..., T, N]).
    """
    cut = cut.bool()
    value = (q * option).sum(-1, keepdim=True)
    next_u = arrival_values(next_q, next_betas, next_option_probs)
    next_u_kept = (next_u * option).sum(-1, keepdim=True)
    next_value = torch.where(cut, next_u_kept, (next_q * next_option).sum(-1, keepdim=True))
    advantage, value_target = generalized_advantage_estimate(
        gamma, lmbda, value, next_value, reward, done=cut, terminated=terminated.bool())
    v = option_state_values(q, option_probs)
    u_prev = (arrival_values(q, betas, option_probs) * prev_option).sum(-1, keepdim=True)
    u_prev = torch.where(is_init.bool(), v, u_prev)
    option_advantage, _ = generalized_advantage_estimate(
        gamma, lmbda, u_prev, next_u_kept, reward, done=cut, terminated=terminated.bool())
    return {
        "advantage": advantage,
        "value_target": value_target,
        "option_advantage": option_advantage,
        "termination_advantage": q - v,
    }


# --- the losses ---------------------------------------------------------------------------
class MOCPPOLoss(LossModule):
    """PPO's clipped surrogate and value loss of one option o, on every transition, weighted by w_t(o).

    For option o, with r_t(o) = pi_theta(a_t|s_t,o) / pi_old(a_t|s_t,o) * exp(rho_t(o))
    (rho: :func:`importance_log_ratios`) and the batch-standardised advantage A_t:

        loss_objective = -mean_t w_t(o) min(r_t(o) A_t, clip(r_t(o), 1-eps, 1+eps) A_t)
        loss_critic    =  c mean_t w_t(o) exp(rho_t(o)) (Q(s_t, o) - G_t)^2

    (the authors' ``pol_surr`` and ``vf_loss``). TorchRL's ``ClipPPOLoss`` computes the
    per-step clipped surrogate and squared error (``reduction="none"``); the correction
    enters as its sample log-probability, log pi_old(a|s,o) - rho(o), so the clip acts on the
    whole ratio as in the authors' code. The weights multiply outside.

    Args:
        actor: pi(a|s, o) reading the one-hot ``option`` key (:func:`make_moc_actor`).
        critic: Q(s, o) of that option, writing ``"state_value"`` (:func:`make_option_value`).
        num_options: N.
        clip_epsilon: eps; critic_coeff: c; entropy_coeff: the intra-option entropy bonus
            (the authors' 0: off).
    """

    @dataclass
    class _AcceptedKeys:
        option: NestedKey = _keys.OPTION
        advantage: NestedKey = _keys.ADVANTAGE
        value_target: NestedKey = _keys.VALUE_TARGET
        weight: NestedKey = _keys.OPTION_WEIGHT
        log_ratio: NestedKey = _keys.OPTION_LOG_RATIO
        old_log_prob: NestedKey = _keys.OPTION_ACTION_LOG_PROB

    default_keys = _AcceptedKeys

    def __init__(self, actor: ProbabilisticActor, critic, *, num_options: int, clip_epsilon: float = 0.2,
                 critic_coeff: float = 1.0, entropy_coeff: float = 0.0) -> None:
        super().__init__()
        self.num_options = int(num_options)
        self.ppo = ClipPPOLoss(
            actor, critic, clip_epsilon=clip_epsilon, entropy_bonus=entropy_coeff > 0,
            entropy_coeff=entropy_coeff if entropy_coeff > 0 else None, critic_coeff=critic_coeff,
            loss_critic_type="l2", normalize_advantage=False, reduction="none",
        )
        self.ppo.set_keys(advantage=self.tensor_keys.advantage, value_target=self.tensor_keys.value_target,
                          sample_log_prob="moc_sample_log_prob")

    @property
    def in_keys(self):
        k = self.tensor_keys
        return [*self.ppo.actor_network.in_keys, k.advantage, k.value_target, k.weight, k.log_ratio, k.old_log_prob]

    def forward(self, tensordict: TensorDictBase, option: int) -> TensorDictBase:
        """The losses of option ``option`` (an index in [0, N)) on a flat batch."""
        k = self.tensor_keys
        weight = tensordict.get(k.weight)[..., option]
        rho = tensordict.get(k.log_ratio)[..., option]
        td = tensordict.copy()
        one_hot = torch.zeros(*td.batch_size, self.num_options, device=weight.device, dtype=weight.dtype)
        one_hot[..., option] = 1.0
        td.set(k.option, one_hot)
        old = tensordict.get(k.old_log_prob)[..., option]
        td.set(self.ppo.tensor_keys.sample_log_prob, (old - rho).detach())
        out = self.ppo(td)
        weight = weight.detach()
        objective = out.get("loss_objective").reshape(weight.shape)
        critic = out.get("loss_critic").reshape(weight.shape)
        result = TensorDict({
            "loss_objective": (weight * objective).mean(),
            "loss_critic": (weight * rho.exp().detach() * critic).mean(),
            "clip_fraction": out.get("clip_fraction").detach(),
            "weight": weight.mean(),
        }, batch_size=[])
        if "loss_entropy" in out.keys():
            result.set("loss_entropy", out.get("loss_entropy").mean())
        return result

    @torch.no_grad()
    def ratio_diagnostics(self, tensordict: TensorDictBase, option: int) -> dict[str, float]:
        """How far option ``option``'s PPO ratios are from 1 on a flat batch, split into the
        correction's part and the policy's change, so that a high clip fraction can be read.

        Returns:
            ``clip_fraction``: the share of steps with |r_t(o) - 1| > eps (PPO's own figure,
            every step counted alike); ``clip_fraction_weighted``: the same with each step
            counted by its update weight w_t(o) (the steps that move the loss);
            ``policy_clip_fraction_weighted``: the weighted share with the policy's own ratio
            pi_theta / pi_old outside the clip range (the correction left out);
            ``log_ratio_abs``: mean |log r_t(o)|, weighted; ``correction_abs``: mean |rho_t(o)|,
            weighted; ``weight``: mean w_t(o).
        """
        k = self.tensor_keys
        weight = tensordict.get(k.weight)[..., option]
        rho = tensordict.get(k.log_ratio)[..., option]
        old = tensordict.get(k.old_log_prob)[..., option]
        td = tensordict.copy()
        one_hot = torch.zeros(*td.batch_size, self.num_options, device=weight.device, dtype=weight.dtype)
        one_hot[..., option] = 1.0
        td.set(k.option, one_hot)
        dist = self.ppo.actor_network.get_dist(td)
        log_prob = dist.log_prob(td.get(self.ppo.tensor_keys.action)).reshape(weight.shape)
        policy = log_prob - old
        log_ratio = policy + rho
        low, high = ppo_clip_bounds(self.ppo)
        outside = ((log_ratio < low) | (log_ratio > high)).to(weight.dtype)
        policy_outside = ((policy < low) | (policy > high)).to(weight.dtype)
        total = weight.sum().clamp_min(1e-12)
        return {
            "clip_fraction": outside.mean().item(),
            "clip_fraction_weighted": ((weight * outside).sum() / total).item(),
            "policy_clip_fraction_weighted": ((weight * policy_outside).sum() / total).item(),
            "log_ratio_abs": ((weight * log_ratio.abs()).sum() / total).item(),
            "correction_abs": ((weight * rho.abs()).sum() / total).item(),
            "weight": weight.mean().item(),
        }


class MOCTerminationLoss(LossModule):
    """Every option's termination, weighted by the probability that it was the previous option:

        loss_termination = mean_t sum_o w_{t-1}(o) beta(s_t, o) stopgrad(Q(s_t, o) - V(s_t))

    (option-critic's termination gradient, multi-updated as MOC does; w_{t-1}: Eq. W at the
    previous step, 0 at an episode's first step). With eta = 0, w_{t-1} is 1[o = o_{t-1}]:
    the authors' ``term_loss``, which has no margin (no deliberation cost).
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = _keys.OBSERVATION_NORM
        prev_weight: NestedKey = _keys.PREV_OPTION_WEIGHT
        advantage: NestedKey = _keys.TERMINATION_ADVANTAGE

    default_keys = _AcceptedKeys

    def __init__(self, termination_network: nn.Module, num_options: int) -> None:
        super().__init__()
        self.termination_network = termination_network
        self.num_options = int(num_options)

    @property
    def in_keys(self):
        k = self.tensor_keys
        return [k.observation, k.prev_weight, k.advantage]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        betas = all_terminations(self.termination_network, tensordict.get(k.observation), self.num_options)
        weight = tensordict.get(k.prev_weight).detach()
        advantage = tensordict.get(k.advantage).detach()
        loss = (weight * betas * advantage).sum(-1).mean()
        return TensorDict({"loss_termination": loss, "beta": betas.detach().mean()}, batch_size=[])


class OptionPolicyLoss(LossModule):
    """The policy over options, from the switch-weighted option advantage (the authors' ``op_loss``):

        loss_option_policy = -mean_t beta_t pi_Omega(o_t|s_t) A^Omega_t - c mean_t H(pi_Omega(.|s_t)) / N

    with beta_t = beta(s_t, o_{t-1}) (1 at an episode's first step): the probability that
    o_t was chosen by pi_Omega at all. The authors weight pi_Omega's probability (not its
    log) and use the entropy averaged over the options; both are kept.
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = _keys.OBSERVATION_NORM
        option: NestedKey = _keys.OPTION
        beta: NestedKey = _keys.BETA
        advantage: NestedKey = _keys.OPTION_ADVANTAGE

    default_keys = _AcceptedKeys

    def __init__(self, option_policy: ProbabilisticActor, *, entropy_coeff: float = 0.01) -> None:
        super().__init__()
        self.option_policy = option_policy
        self.entropy_coeff = float(entropy_coeff)

    @property
    def in_keys(self):
        k = self.tensor_keys
        return [k.observation, k.option, k.beta, k.advantage]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        probs = all_option_probs(self.option_policy, tensordict.get(k.observation), k.observation)
        chosen = (probs * tensordict.get(k.option).to(probs.dtype)).sum(-1)
        beta = tensordict.get(k.beta).detach().reshape(chosen.shape)
        advantage = tensordict.get(k.advantage).detach().reshape(chosen.shape)
        entropy = -(probs * probs.clamp_min(1e-20).log()).mean(-1)
        gain = (beta * chosen * advantage).mean()
        loss = -gain - self.entropy_coeff * entropy.mean()
        return TensorDict({"loss_option_policy": loss, "option_entropy": entropy.detach().mean() * probs.shape[-1]},
                          batch_size=[])
