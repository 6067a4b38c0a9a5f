"""Tests of torchrl_has.objectives.termination: HAS-CO's option-critic / A2OC termination loss.

loss = mean over rows with a previous option (is_init False) of
beta'(s, o-) * stopgrad(Q(s, o-) - V(s) + xi), V(s) = sum_o pi(o|s) Q(s, o), with the online
high-level critics' min over twin heads. The critic is a hand-built linear Q(s, .) whose
target heads differ from the online ones, and beta' has no hidden layer.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_has.modules import TerminationNetwork, make_option_policy
from torchrl_has.objectives import DiscreteHighLevelSACLoss, TerminationLoss

OBS, NO, B = 3, 4, 6
XI = 0.05
IS_INIT = torch.tensor([False, True, False, False, True, False]).unsqueeze(-1)


def heads(seed: int, scale: float):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(2, NO, OBS, generator=g) * scale, torch.randn(2, NO, generator=g) * scale


W_ON, B_ON = heads(1, 1.0)
W_TG, B_TG = heads(2, 1.5)
TERM_W = torch.tensor([[0.8, -0.5, 0.3, 1.0, -1.0, 0.5, -0.2]])


def set_heads(params, w, b) -> None:
    params.get(("module", "weight")).data.copy_(w)
    params.get(("module", "bias")).data.copy_(b)


def make_parts(obs_key: str = "observation_norm"):
    torch.manual_seed(0)
    actor = make_option_policy(OBS, NO, discrete=True, hidden=(8,), in_key=obs_key)
    critic = TensorDictModule(nn.Linear(OBS, NO), in_keys=[obs_key], out_keys=["action_value"])
    term = TerminationNetwork(OBS, NO, hidden=())
    with torch.no_grad():
        term.net[0].weight.copy_(TERM_W)
        term.net[0].bias.fill_(0.1)
    hl = DiscreteHighLevelSACLoss(actor, critic, term, num_options=NO)
    if obs_key != "observation_norm":
        hl.set_keys(observation=obs_key)
    set_heads(hl.qvalue_network_params, W_ON, B_ON)
    set_heads(hl.target_qvalue_network_params, W_TG, B_TG)
    return term, hl


def make_loss(xi: float = XI, obs_key: str = "observation_norm") -> TerminationLoss:
    term, hl = make_parts(obs_key)
    return TerminationLoss(term, hl, xi=xi)


def one_hot(idx):
    return torch.nn.functional.one_hot(torch.tensor(idx), NO).float()


def make_batch() -> TensorDict:
    g = torch.Generator().manual_seed(4)
    return TensorDict(
        {
            "observation_norm": torch.randn(B, OBS, generator=g),
            "prev_option": one_hot([0, 1, 2, 3, 1, 2]),
            "option": one_hot([3, 1, 0, 3, 2, 2]),
            "is_init": IS_INIT.clone(),
            "next": {
                "observation_norm": torch.randn(B, OBS, generator=g),
                "reward": torch.zeros(B, 1),
                "done": torch.zeros(B, 1, dtype=torch.bool),
                "terminated": torch.zeros(B, 1, dtype=torch.bool),
            },
        },
        [B],
    )


def hand_terms(loss: TerminationLoss, td: TensorDict, w=W_ON, b=B_ON):
    """(beta'(s, o-), Q(s, o-) - V(s)) per row, shape [B]."""
    s, prev = td["observation_norm"], td["prev_option"]
    with torch.no_grad():
        logits = loss.high_level_loss.actor_network.module[0](
            TensorDict({"observation_norm": s}, [s.shape[0]])
        )["logits"]
    probs = torch.softmax(logits, -1)
    q = (torch.einsum("bi,hoi->hbo", s, w) + b[:, None, :]).min(0).values
    adv = (q * prev).sum(-1) - (probs * q).sum(-1)
    beta = torch.sigmoid(torch.cat([s, prev], -1) @ TERM_W.T + 0.1).squeeze(-1)
    return beta, adv


def hand_loss(loss, td, xi=XI, w=W_ON, b=B_ON):
    beta, adv = hand_terms(loss, td, w, b)
    keep = ~td["is_init"].squeeze(-1)
    return (beta * (adv + xi))[keep].mean()


def test_loss_matches_hand_computation():
    loss = make_loss()
    td = make_batch()
    out = loss(td)
    beta, adv = hand_terms(loss, td)
    torch.testing.assert_close(loss.advantage(td), adv.unsqueeze(-1), atol=1e-5, rtol=1e-5)
    expected = hand_loss(loss, td)
    torch.testing.assert_close(out["loss_termination"], expected, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["termination_beta"], beta.mean(), atol=1e-5, rtol=1e-5)
    assert not out["termination_beta"].requires_grad
    # teeth: the target critics, all rows, or no margin give other values
    assert (hand_loss(loss, td, w=W_TG, b=B_TG) - expected).abs() > 1e-3
    assert ((beta * (adv + XI)).mean() - expected).abs() > 1e-3
    assert (hand_loss(loss, td, xi=0.0) - expected).abs() > 1e-3


def test_xi_adds_its_margin():
    td = make_batch()
    l0 = make_loss(xi=0.0)(td)["loss_termination"]
    l1 = make_loss(xi=0.3)(td)["loss_termination"]
    beta, _ = hand_terms(make_loss(), td)
    keep = ~IS_INIT.squeeze(-1)
    torch.testing.assert_close(l1 - l0, 0.3 * beta[keep].mean(), atol=1e-5, rtol=1e-5)


def test_init_rows_are_excluded():
    loss = make_loss()
    td = make_batch()
    ref = loss(td)["loss_termination"]
    # whatever the first-step rows hold, the loss is unchanged
    other = td.clone()
    init = IS_INIT.squeeze(-1)
    other["observation_norm"][init] = torch.randn(int(init.sum()), OBS) * 5
    other["prev_option"][init] = one_hot([3, 3])
    torch.testing.assert_close(loss(other)["loss_termination"], ref)
    # the same as the loss over the other rows alone
    torch.testing.assert_close(loss(td[~init])["loss_termination"], ref)
    # and first-step rows send no gradient
    loss(td[init])["loss_termination"].backward()
    assert all(p.grad is None or (p.grad == 0).all() for p in loss.termination_network.parameters())


def test_all_init_rows_give_zero_loss():
    loss = make_loss()
    td = make_batch()
    td["is_init"] = torch.ones(B, 1, dtype=torch.bool)
    out = loss(td)["loss_termination"]
    assert torch.isfinite(out) and out == 0


@pytest.mark.parametrize("sign", [-1.0, 1.0])
def test_gradient_step_moves_beta_against_the_advantage(sign):
    """Worse than average (Q - V + xi < 0): terminate more; better: terminate less."""
    loss = make_loss(xi=0.0)
    td = make_batch()[~IS_INIT.squeeze(-1)]
    _, adv = hand_terms(loss, td)
    row = int(adv.argmin()) if sign < 0 else int(adv.argmax())
    assert adv[row] * sign > 0
    one = td[row : row + 1]
    opt = torch.optim.SGD(loss.termination_network.parameters(), lr=0.5)
    before = loss(one)["termination_beta"]
    opt.zero_grad()
    loss(one)["loss_termination"].backward()
    opt.step()
    after = loss(one)["termination_beta"]
    assert (after - before) * sign < 0


def test_input_tensordict_unchanged():
    loss = make_loss()
    td = make_batch()
    before = td.clone()
    loss(td)
    loss.advantage(td)
    assert set(td.keys(True, True)) == set(before.keys(True, True))
    for key in before.keys(True, True):
        assert torch.equal(before.get(key), td.get(key)), key


def test_gradient_only_to_the_termination_network():
    loss = make_loss()
    hl = loss.high_level_loss
    term_params = list(loss.termination_network.parameters())
    assert {id(p) for p in loss.parameters()} == {id(p) for p in term_params}
    loss(make_batch())["loss_termination"].backward()
    for p in term_params:
        assert p.grad is not None and p.grad.abs().sum() > 0
    for name, p in hl.named_parameters():
        assert p.grad is None or (p.grad == 0).all(), f"gradient reached the high-level {name}"
    for name, b in hl.named_buffers():
        assert b.grad is None, name


def test_bad_xi_raises():
    term, hl = make_parts()
    with pytest.raises(ValueError, match="xi"):
        TerminationLoss(term, hl, xi=-0.01)
    assert TerminationLoss(term, hl, xi=0.0).xi == 0.0


def test_renamed_keys_give_the_same_loss():
    td = make_batch()
    ref = make_loss()(td)["loss_termination"]
    loss = make_loss(obs_key="obs2")
    loss.set_keys(observation="obs2", prev_option="o_prev", is_init="first")
    assert set(loss.in_keys) == {"obs2", "o_prev", "first"}
    td2 = td.clone().rename_key_("observation_norm", "obs2")
    td2.rename_key_("prev_option", "o_prev").rename_key_("is_init", "first")
    torch.testing.assert_close(loss(td2)["loss_termination"], ref)
