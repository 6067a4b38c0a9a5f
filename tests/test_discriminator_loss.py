"""Tests of torchrl_has.objectives.discriminator: maximum likelihood of q_psi(o|s') (Eq. 3).

The discriminator is built without hidden layers (one Linear), so log q is a closed form:
a diagonal Gaussian with mean tanh(W x + b) over the standardised input x (or a softmax
over N options for HAS-CO).
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_has.modules import OptionDiscriminator
from torchrl_has.objectives import DiscriminatorLoss

STATE, N, ACT, B = 3, 2, 2, 8


def make_batch(discrete: bool = False) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    if discrete:
        option = torch.nn.functional.one_hot(torch.randint(0, N, (B,), generator=g), N).float()
    else:
        option = torch.rand(B, N, generator=g) * 2 - 1
    return TensorDict(
        {
            "option": option,
            "action": torch.rand(B, ACT, generator=g) * 2 - 1,
            "state": torch.randn(B, STATE, generator=g),
            "next": {
                "state": torch.randn(B, STATE, generator=g) * 2 + 1,
                "option": option.clone(),
            },
        },
        [B],
    )


def make_disc(input_form: str = "state", discrete: bool = False, **kwargs) -> OptionDiscriminator:
    torch.manual_seed(1)
    disc = OptionDiscriminator(
        STATE, N, input_form=input_form, action_dim=ACT, discrete=discrete, hidden=(), **kwargs
    )
    with torch.no_grad():
        disc.log_std.copy_(torch.tensor([math.log(0.3), math.log(0.8)]))
    return disc


def features(td: TensorDict, input_form: str) -> torch.Tensor:
    s1 = td["next", "state"]
    if input_form == "state":
        return s1
    if input_form == "state_action":
        return torch.cat([s1, td["action"]], -1)
    return s1 - td["state"]


def hand_log_q(disc: OptionDiscriminator, td: TensorDict, input_form: str, stats) -> torch.Tensor:
    mean, var = stats
    x = features(td, input_form)
    x = ((x - mean) / var.sqrt().clamp_min(1e-2)).clamp(-5, 5)
    lin = disc.net[0]
    out = x @ lin.weight.detach().T + lin.bias.detach()
    if disc.discrete:
        return (torch.log_softmax(out, -1) * td["option"]).sum(-1)
    std = torch.tensor([0.3, 0.8])
    z = (td["option"] - torch.tanh(out)) / std
    return (-0.5 * z.pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)


@pytest.mark.parametrize("input_form", ["state", "state_action", "state_difference"])
def test_loss_and_diagnostics_match_hand_computation(input_form):
    disc = make_disc(input_form)
    td = make_batch()
    # running statistics from a known batch: population mean and variance
    data = TensorDict(
        {
            "state": torch.randn(50, STATE) * 0.5,
            "action": torch.rand(50, ACT),
            "next": {"state": torch.randn(50, STATE) * 3 - 1},
        },
        [50],
    )
    disc.update_norm(data)
    x = features(data, input_form)
    stats = (x.mean(0), x.var(0, unbiased=False))

    out = DiscriminatorLoss(disc)(td)
    log_q = hand_log_q(disc, td, input_form, stats).mean()
    torch.testing.assert_close(out["loss_discriminator"], -log_q, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["discriminator_log_prob"], log_q, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(
        out["intrinsic_reward"], log_q + N * math.log(2.0), atol=1e-5, rtol=1e-5
    )
    assert out["loss_discriminator"].requires_grad
    assert not out["discriminator_log_prob"].requires_grad
    assert not out["intrinsic_reward"].requires_grad
    # teeth: the unstandardised input gives another likelihood
    raw = hand_log_q(disc, td, input_form, (torch.zeros(x.shape[-1]), torch.ones(x.shape[-1])))
    assert (raw.mean() - log_q).abs() > 1e-2


def test_discrete_loss_matches_hand_computation():
    disc = make_disc(discrete=True)
    td = make_batch(discrete=True)
    out = DiscriminatorLoss(disc)(td)
    log_q = hand_log_q(disc, td, "state", (torch.zeros(STATE), torch.ones(STATE))).mean()
    torch.testing.assert_close(out["loss_discriminator"], -log_q, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["intrinsic_reward"], log_q + math.log(N), atol=1e-5, rtol=1e-5)


def test_learned_std_is_floored():
    disc = make_disc(min_std=0.5)  # log_std of dim 0 is log 0.3 < log 0.5
    td = make_batch()
    out = DiscriminatorLoss(disc)(td)
    x = td["next", "state"].clamp(-5, 5)
    lin = disc.net[0]
    loc = torch.tanh(x @ lin.weight.detach().T + lin.bias.detach())
    std = torch.tensor([0.5, 0.8])
    z = (td["option"] - loc) / std
    log_q = (-0.5 * z.pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1).mean()
    torch.testing.assert_close(out["loss_discriminator"], -log_q, atol=1e-5, rtol=1e-5)


def test_input_tensordict_and_statistics_unchanged():
    disc = make_disc()
    disc.update_norm(make_batch())
    norm_before = {k: v.clone() for k, v in disc.input_norm.state_dict().items()}
    td = make_batch()
    before = td.clone()
    DiscriminatorLoss(disc)(td)
    assert set(td.keys(True, True)) == set(before.keys(True, True))
    for key in before.keys(True, True):
        assert torch.equal(before.get(key), td.get(key)), key
    for k, v in disc.input_norm.state_dict().items():
        assert torch.equal(v, norm_before[k]), f"the loss updated the running statistics ({k})"


def test_gradient_only_to_the_discriminator():
    disc = make_disc()
    loss = DiscriminatorLoss(disc)
    assert {id(p) for p in loss.parameters()} == {id(p) for p in disc.parameters()}
    td = make_batch()
    loss(td)["loss_discriminator"].backward()
    for name, p in disc.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert all(b.grad is None for b in disc.input_norm.buffers())
    # the gradient is that of the closed form
    hand_disc = make_disc()
    x = td["next", "state"].clamp(-5, 5)
    w = hand_disc.net[0].weight.detach().clone().requires_grad_()
    ls = hand_disc.log_std.detach().clone().requires_grad_()
    z = (td["option"] - torch.tanh(x @ w.T + hand_disc.net[0].bias.detach())) / ls.exp()
    (-(-0.5 * z.pow(2) - ls - 0.5 * math.log(2 * math.pi)).sum(-1).mean()).backward()
    torch.testing.assert_close(disc.net[0].weight.grad, w.grad, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(disc.log_std.grad, ls.grad, atol=1e-5, rtol=1e-5)


def test_gradient_step_raises_likelihood():
    disc = make_disc()
    loss = DiscriminatorLoss(disc)
    td = make_batch()
    opt = torch.optim.SGD(disc.parameters(), lr=0.05)
    first = loss(td)["loss_discriminator"]
    opt.zero_grad()
    first.backward()
    opt.step()
    assert loss(td)["loss_discriminator"] < first.detach()


def test_fixed_std_gets_no_gradient():
    disc = make_disc(learn_std=False, std=0.5)
    assert "log_std" not in dict(disc.named_parameters())
    DiscriminatorLoss(disc)(make_batch())["loss_discriminator"].backward()
    assert disc.net[0].weight.grad.abs().sum() > 0


def test_renamed_keys_give_the_same_values():
    td = make_batch()
    ref = DiscriminatorLoss(make_disc("state_difference"))(td)
    loss = DiscriminatorLoss(make_disc("state_difference"))
    loss.set_keys(next_state=("next", "s1"), state="s0", option="opt")
    assert set(loss.in_keys) == {("next", "s1"), "s0", "opt"}
    td2 = td.clone().rename_key_("option", "opt").rename_key_("state", "s0")
    td2["next"].rename_key_("state", "s1")
    out = loss(td2)
    for key in ("loss_discriminator", "discriminator_log_prob", "intrinsic_reward"):
        torch.testing.assert_close(out[key], ref[key])
    with pytest.raises(ValueError, match="not_a_key"):
        loss.set_keys(not_a_key="x")
