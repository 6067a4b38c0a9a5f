"""MOC's update weights, likelihood ratios, advantages and losses, on hand-made batches
whose values are worked out by hand in the comments."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded

from torchrl_has.modules import make_discrete_critic, make_option_policy
from torchrl_has.modules.moc import IntraOptionGaussians, all_action_log_probs, make_moc_actor, make_option_value
from torchrl_has.objectives.moc import (
    MOCPPOLoss,
    MOCTerminationLoss,
    OptionPolicyLoss,
    arrival_values,
    importance_log_ratios,
    moc_advantages,
    option_state_values,
    option_transition_probs,
    option_update_weights,
    sample_eta,
)

E = torch.eye(3)


def test_update_weights_by_hand():
    # step 0: o_{t-1} = 1, beta(s, o_{t-1}) = 0.25, pi_Omega = (0.5, 0.3, 0.2), o_t = 2
    #   could = 0.25 pi + 0.75 e1 = (0.125, 0.825, 0.05); w = 0.9 could + 0.1 e2
    # step 1: an episode's first step (o_{t-1} = zeros): beta is 1, w = 0.9 pi + 0.1 e0
    beta_prev = torch.tensor([[0.25], [0.4]])
    probs = torch.tensor([[0.5, 0.3, 0.2], [0.5, 0.3, 0.2]])
    prev = torch.stack([E[1], torch.zeros(3)])
    option = torch.stack([E[2], E[0]])
    is_init = torch.tensor([[False], [True]])
    w = option_update_weights(beta_prev, probs, prev, option, is_init, eta=0.9)
    torch.testing.assert_close(w, torch.tensor([[0.1125, 0.7425, 0.145], [0.55, 0.27, 0.18]]))
    torch.testing.assert_close(w.sum(-1), torch.ones(2))  # a distribution over options
    # eta = 0: option-critic's single update of the option that acted
    torch.testing.assert_close(option_update_weights(beta_prev, probs, prev, option, is_init, 0.0), option)


def test_sample_eta():
    assert sample_eta(1.0) == 1.0 and sample_eta(0.0) == 0.0
    torch.manual_seed(0)
    draws = [sample_eta(0.9) for _ in range(400)]
    assert set(draws) == {0.0, 1.0} and 0.85 < sum(draws) / 400 < 0.95


def test_transition_probs_and_importance_ratios_by_hand():
    # beta(s', .) = (0.2, 0.6), pi_Omega(.|s') = (0.3, 0.7), o_{t+1} = 1:
    # P(o_{t+1} | o_t = 0) = 0.2 * 0.7 = 0.14; P(o_{t+1} | o_t = 1) = 0.6 * 0.7 + 0.4 = 0.82
    betas, probs, nxt = torch.tensor([[0.2, 0.6]]), torch.tensor([[0.3, 0.7]]), torch.tensor([[0.0, 1.0]])
    trans = option_transition_probs(betas, probs, nxt)
    torch.testing.assert_close(trans, torch.tensor([[0.14, 0.82]]))
    # o_t = 1, pi(a|s, .) = (0.2, 0.5): rho(0) = log(0.2/0.5) + log(0.14/0.82), rho(1) = 0
    log_probs = torch.log(torch.tensor([[0.2, 0.5]]))
    rho = importance_log_ratios(log_probs, torch.tensor([[0.0, 1.0]]), trans, torch.tensor([[True]]))
    torch.testing.assert_close(rho, torch.tensor([[math.log(0.4) + math.log(0.14 / 0.82), 0.0]]))
    # o_{t+1} unknown (the rollout ends) or free of o_t (the episode ends): the action's ratio only
    rho = importance_log_ratios(log_probs, torch.tensor([[0.0, 1.0]]), trans, torch.tensor([[False]]))
    torch.testing.assert_close(rho, torch.tensor([[math.log(0.4), 0.0]]))


def test_option_values_by_hand():
    q, probs, betas = torch.tensor([[1.0, 3.0]]), torch.tensor([[0.25, 0.75]]), torch.tensor([[0.5, 0.1]])
    v = option_state_values(q, probs)  # 0.25 + 2.25
    torch.testing.assert_close(v, torch.tensor([[2.5]]))
    # U(s, 0) = 0.5 * 1 + 0.5 * 2.5; U(s, 1) = 0.9 * 3 + 0.1 * 2.5
    torch.testing.assert_close(arrival_values(q, betas, probs), torch.tensor([[1.75, 2.95]]))


def _two_steps(terminated_last: bool = False):
    """One row, two steps: o_0 = 0 at an episode's start, o_1 = 1; the rollout ends after t=1.
    Q(s_0) = (1, 2), Q(s_1) = (3, 4), Q(s_2) = (5, 6); every beta and pi_Omega is 0.5."""
    half = torch.full((1, 2, 2), 0.5)
    return dict(
        gamma=0.5, lmbda=0.5, q=torch.tensor([[[1.0, 2.0], [3.0, 4.0]]]), betas=half, option_probs=half,
        next_q=torch.tensor([[[3.0, 4.0], [5.0, 6.0]]]), next_betas=half, next_option_probs=half,
        option=torch.tensor([[[1.0, 0.0], [0.0, 1.0]]]), prev_option=torch.tensor([[[0.0, 0.0], [1.0, 0.0]]]),
        next_option=torch.tensor([[[0.0, 1.0], [0.0, 1.0]]]), is_init=torch.tensor([[[True], [False]]]),
        reward=torch.tensor([[[1.0], [2.0]]]), cut=torch.tensor([[[False], [True]]]),
        terminated=torch.tensor([[[False], [terminated_last]]]),
    )


def test_advantages_by_hand():
    out = moc_advantages(**_two_steps())
    # intra-option: the rollout ends at t=1, so its o_2 is unknown and U(s_2, o_1) is bootstrapped:
    #   V(s_2) = 5.5, U(s_2, 1) = 0.5 * 6 + 0.5 * 5.5 = 5.75
    #   delta_1 = 2 + 0.5 * 5.75 - Q(s_1, 1) = 0.875; A_1 = 0.875
    #   delta_0 = 1 + 0.5 * Q(s_1, o_1 = 1) - Q(s_0, 0) = 2; A_0 = 2 + 0.25 * 0.875 = 2.21875
    torch.testing.assert_close(out["advantage"], torch.tensor([[[2.21875], [0.875]]]))
    torch.testing.assert_close(out["value_target"], torch.tensor([[[3.21875], [4.875]]]))
    # option level: U(s_0, .) = V(s_0) = 1.5 at the episode's start; U(s_1, o_0 = 0) = 0.5 * 3 + 0.5 * 3.5
    #   delta_1 = 2 + 0.5 * 5.75 - 3.25 = 1.625; delta_0 = 1 + 0.5 * 3.25 - 1.5 = 1.125
    #   A_0 = 1.125 + 0.25 * 1.625 = 1.53125
    torch.testing.assert_close(out["option_advantage"], torch.tensor([[[1.53125], [1.625]]]))
    # terminations: Q(s, o) - V(s)
    torch.testing.assert_close(out["termination_advantage"], torch.tensor([[[-0.5, 0.5], [-0.5, 0.5]]]))


def test_advantages_do_not_bootstrap_a_terminal_step():
    out = moc_advantages(**_two_steps(terminated_last=True))
    # delta_1 = 2 - 4 = -2; delta_0 = 2 as before: A_0 = 2 + 0.25 * (-2) = 1.5
    torch.testing.assert_close(out["advantage"], torch.tensor([[[1.5], [-2.0]]]))


def _ppo_batch(actor, rho):
    obs, action = torch.randn(4, 3), torch.tensor([[0.1, -0.2], [0.3, 0.0], [-0.5, 0.4], [0.2, 0.2]])
    with torch.no_grad():
        old = all_action_log_probs(actor, obs, action, 2)
    return TensorDict({
        "observation_norm": obs, "action": action, "option": torch.eye(2)[[0, 1, 0, 1]],
        "advantage": torch.tensor([[1.0], [-1.0], [2.0], [-0.5]]),
        "value_target": torch.tensor([[0.5], [1.0], [-1.0], [0.0]]),
        "option_weight": torch.tensor([[1.0, 0.0], [0.25, 0.75], [0.5, 0.5], [0.1, 0.9]]),
        "option_log_ratio": rho, "option_action_log_prob": old,
    }, [4])


def test_ppo_loss_by_hand():
    torch.manual_seed(0)
    actor = make_moc_actor(IntraOptionGaussians(3, 2, 2, hidden=(8,)), Bounded(-1.0, 1.0, shape=(2,)))
    q = make_discrete_critic(3, 2, hidden=(8,))
    loss = MOCPPOLoss(actor, make_option_value(q.module), num_options=2, clip_epsilon=0.2)
    # option 0's ratios: 1, 1, 2 (rho = log 2) and 0.5 (rho = log 0.5), the policy unchanged
    rho = torch.tensor([[0.0, 0.0], [0.0, 0.0], [math.log(2.0), 0.0], [math.log(0.5), 0.0]])
    batch = _ppo_batch(actor, rho)
    out = loss(batch, 0)
    # min(r A, clip(r) A): 1 * 1; 1 * -1; min(4, 1.2 * 2) = 2.4; min(-0.25, -0.8 * 0.5) = -0.4
    # weighted by w(0) = (1, 0.25, 0.5, 0.1): 1 - 0.25 + 1.2 - 0.04 = 1.91
    torch.testing.assert_close(out["loss_objective"], torch.tensor(-1.91 / 4))
    q0 = q.module(batch["observation_norm"])[:, 0]
    expected = (torch.tensor([1.0, 0.25, 0.5 * 2.0, 0.1 * 0.5]) * (q0 - batch["value_target"][:, 0]) ** 2).mean()
    torch.testing.assert_close(out["loss_critic"], expected)
    # the critic term sends gradient to Q only, the surrogate to the policy only
    out["loss_critic"].backward()
    assert actor.module[0].module.net.log_std.grad is None
    assert q.module[0].weight.grad.abs().sum() > 0


def test_ppo_loss_of_the_other_option_uses_its_head():
    torch.manual_seed(0)
    net = IntraOptionGaussians(3, 2, 2, hidden=(8,))
    actor = make_moc_actor(net, Bounded(-1.0, 1.0, shape=(2,)))
    loss = MOCPPOLoss(actor, make_option_value(make_discrete_critic(3, 2, hidden=(8,)).module), num_options=2)
    out = loss(_ppo_batch(actor, torch.zeros(4, 2)), 1)
    # ratio 1 everywhere: -mean(w(1) A) = -(0 * 1 + 0.75 * -1 + 0.5 * 2 + 0.9 * -0.5) / 4
    torch.testing.assert_close(out["loss_objective"], torch.tensor(0.2 / 4))
    out["loss_objective"].backward()
    grad = net.log_std.grad
    assert grad[0].abs().sum() == 0 and grad[1].abs().sum() > 0


def test_ratio_diagnostics_split_the_correction_from_the_policy_change():
    torch.manual_seed(0)
    actor = make_moc_actor(IntraOptionGaussians(3, 2, 2, hidden=(8,)), Bounded(-1.0, 1.0, shape=(2,)))
    loss = MOCPPOLoss(actor, make_option_value(make_discrete_critic(3, 2, hidden=(8,)).module), num_options=2,
                      clip_epsilon=0.2)
    # the policy unchanged; option 0's ratios 1, 1, 2 and 0.5: two of four outside [0.8, 1.2]
    rho = torch.tensor([[0.0, 0.0], [0.0, 0.0], [math.log(2.0), 0.0], [math.log(0.5), 0.0]])
    batch = _ppo_batch(actor, rho)
    out = loss.ratio_diagnostics(batch, 0)
    # PPO's own clip fraction agrees with TorchRL's on the same batch
    assert out["clip_fraction"] == pytest.approx(0.5)
    assert out["clip_fraction"] == pytest.approx(loss(batch, 0)["clip_fraction"].item())
    # weights w(0) = (1, 0.25, 0.5, 0.1): (0.5 + 0.1) / 1.85 of the weight is clipped, none by the policy
    assert out["clip_fraction_weighted"] == pytest.approx(0.6 / 1.85)
    assert out["policy_clip_fraction_weighted"] == 0.0
    assert out["correction_abs"] == pytest.approx((0.5 + 0.1) * math.log(2.0) / 1.85)
    assert out["log_ratio_abs"] == pytest.approx(out["correction_abs"], abs=1e-6)
    assert out["weight"] == pytest.approx(1.85 / 4)
    # a policy moved away from the data's log-probabilities is counted as the policy's change
    moved = batch.clone()
    moved["option_action_log_prob"] = moved["option_action_log_prob"] - 1.0
    assert loss.ratio_diagnostics(moved, 0)["policy_clip_fraction_weighted"] == pytest.approx(1.0)


class _Beta(nn.Module):
    """beta(s, o) = sigmoid(logit_o), the same in every state."""

    def __init__(self, logits) -> None:
        super().__init__()
        self.logits = nn.Parameter(torch.tensor(logits))

    def forward(self, observation, option):
        return torch.sigmoid((option * self.logits).sum(-1, keepdim=True)).expand(*observation.shape[:-1], 1)


def test_termination_loss_by_hand():
    beta = _Beta([0.0, math.log(3.0)])  # beta = (0.5, 0.75)
    loss = MOCTerminationLoss(beta, num_options=2)
    td = TensorDict({"observation_norm": torch.randn(2, 3),
                     "prev_option_weight": torch.tensor([[1.0, 0.0], [0.2, 0.8]]),
                     "termination_advantage": torch.tensor([[1.0, -1.0], [2.0, 0.5]])}, [2])
    out = loss(td)
    # step 0: 1 * 0.5 * 1 = 0.5; step 1: 0.2 * 0.5 * 2 + 0.8 * 0.75 * 0.5 = 0.5; mean 0.5
    torch.testing.assert_close(out["loss_termination"], torch.tensor(0.5))
    out["loss_termination"].backward()
    # d/dlogit_1 = mean(w(1) A(1) beta(1)(1 - beta(1))) = (0 + 0.8 * 0.5 * 0.1875) / 2
    torch.testing.assert_close(beta.logits.grad[1], torch.tensor(0.0375))


def test_option_policy_loss_by_hand():
    pi = make_option_policy(3, 2, discrete=True, hidden=())
    with torch.no_grad():  # pi_Omega = (0.25, 0.75) everywhere
        layer = pi.module[0].module[0]
        layer.weight.zero_()
        layer.bias.copy_(torch.log(torch.tensor([0.25, 0.75])))
    loss = OptionPolicyLoss(pi, entropy_coeff=0.01)
    td = TensorDict({"observation_norm": torch.randn(2, 3), "option": torch.tensor([[0.0, 1.0], [1.0, 0.0]]),
                     "beta": torch.tensor([[1.0], [0.5]]), "option_advantage": torch.tensor([[2.0], [-1.0]])}, [2])
    out = loss(td)
    # gain: (1 * 0.75 * 2 + 0.5 * 0.25 * -1) / 2 = 0.6875; H / N = -(0.25 ln 0.25 + 0.75 ln 0.75) / 2
    entropy = -(0.25 * math.log(0.25) + 0.75 * math.log(0.75))
    torch.testing.assert_close(out["loss_option_policy"], torch.tensor(-0.6875 - 0.01 * entropy / 2))
    torch.testing.assert_close(out["option_entropy"], torch.tensor(entropy))
