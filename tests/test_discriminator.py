"""Tests of torchrl_has.modules.discriminator: q_psi(o|s') and the intrinsic reward (Eq. 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_has.modules import INPUT_FORMS, IntrinsicReward, OptionDiscriminator

STATE_DIM, OPT_DIM, ACT_DIM = 3, 2, 4
LOG_2PI = math.log(2 * math.pi)


def last_linear(disc: OptionDiscriminator) -> nn.Linear:
    return [m for m in disc.net.modules() if isinstance(m, nn.Linear)][-1]


def constant_output(disc: OptionDiscriminator, bias) -> OptionDiscriminator:
    """Zeroes the last layer's weights: the network outputs ``bias`` for every input."""
    lin = last_linear(disc)
    with torch.no_grad():
        lin.weight.zero_()
        lin.bias.copy_(torch.as_tensor(bias, dtype=torch.float32))
    return disc


def transitions(n=5, seed=0, option_dim=OPT_DIM):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "state": torch.randn(n, STATE_DIM, generator=g),
            "action": torch.rand(n, ACT_DIM, generator=g) * 2 - 1,
            "option": torch.rand(n, option_dim, generator=g) * 2 - 1,
            "next": {"state": torch.randn(n, STATE_DIM, generator=g)},
        },
        [n],
    )


def gaussian_log_prob_by_hand(option, mu, std):
    """sum_i [-(o_i - mu_i)^2 / (2 s_i^2) - log s_i - 0.5 log 2 pi] for one row."""
    return sum(
        -((o - m) ** 2) / (2 * s**2) - math.log(s) - 0.5 * LOG_2PI for o, m, s in zip(option, mu, std)
    )


# --------------------------------------------------------------------------------------------
# log q_psi
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("std", [0.5, 0.2, 1.3])
def test_log_prob_is_closed_form_gaussian_fixed_std(std):
    torch.manual_seed(0)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(8,), learn_std=False, std=std, min_std=0.05)
    bias = [0.4, -1.2]
    constant_output(disc, bias)
    mu = [math.tanh(b) for b in bias]
    td = transitions(6)
    td["option"][0] = torch.tensor(mu)  # at the mean
    td["option"][1] = torch.tensor([1.0, -1.0])  # at a corner
    lp = disc.log_prob(td)
    assert lp.shape == (6, 1)
    for i in range(6):
        expected = gaussian_log_prob_by_hand(td["option"][i].tolist(), mu, [std] * OPT_DIM)
        assert lp[i, 0].item() == pytest.approx(expected, abs=1e-5)
    # at the mean: -n (log s + 0.5 log 2 pi)
    assert lp[0, 0].item() == pytest.approx(-OPT_DIM * (math.log(std) + 0.5 * LOG_2PI), abs=1e-5)
    normal = torch.distributions.Normal(torch.tensor(mu), torch.tensor(std))
    torch.testing.assert_close(lp.squeeze(-1), normal.log_prob(td["option"]).sum(-1))
    # forward writes the same under "discriminator_log_prob"
    torch.testing.assert_close(disc(td.clone())["discriminator_log_prob"], lp)
    # fixed std: a buffer, not a parameter
    assert "log_std" not in dict(disc.named_parameters())
    assert "log_std" in dict(disc.named_buffers())


def test_log_prob_follows_the_network_mean_for_any_input():
    torch.manual_seed(1)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(16, 16), learn_std=False, std=0.3)
    td = transitions(7)
    raw = disc.net(disc.input_norm(td["next", "state"]))
    mu = torch.tanh(raw)
    assert torch.all(mu.abs() < 1)
    expected = torch.distributions.Normal(mu, 0.3).log_prob(td["option"]).sum(-1, keepdim=True)
    torch.testing.assert_close(disc.log_prob(td), expected)
    # the log-likelihood is largest at the mean
    at_mean = td.clone()
    at_mean["option"] = mu.detach()
    assert torch.all(disc.log_prob(at_mean) >= disc.log_prob(td))


def test_learned_std_is_a_parameter_floored_at_min_std():
    torch.manual_seed(0)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(8,), learn_std=True, std=0.5, min_std=0.1)
    assert isinstance(disc.log_std, nn.Parameter)
    torch.testing.assert_close(disc.log_std.detach(), torch.full((OPT_DIM,), math.log(0.5)))
    constant_output(disc, [0.0, 0.0])
    with torch.no_grad():
        disc.log_std.copy_(torch.tensor([math.log(0.01), math.log(0.3)]))  # first below the floor
    td = transitions(4)
    lp = disc.log_prob(td)
    for i in range(4):
        expected = gaussian_log_prob_by_hand(td["option"][i].tolist(), [0.0, 0.0], [0.1, 0.3])
        assert lp[i, 0].item() == pytest.approx(expected, abs=1e-4)
    # the std above the floor gets a gradient, the floored one does not
    lp.sum().backward()
    assert disc.log_std.grad[0].item() == 0.0
    assert disc.log_std.grad[1].item() != 0.0


def test_intrinsic_reward_is_log_q_minus_log_uniform_prior():
    torch.manual_seed(0)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(8,), learn_std=False, std=0.5)
    constant_output(disc, [0.2, 0.7])
    mu = [math.tanh(0.2), math.tanh(0.7)]
    reward = IntrinsicReward(disc)
    assert reward.out_keys == [("next", "intrinsic_reward")]
    assert disc.log_prior() == pytest.approx(-OPT_DIM * math.log(2.0))
    td = reward(transitions(5))
    r = td["next", "intrinsic_reward"]
    assert r.shape == (5, 1)
    assert not r.requires_grad
    for i in range(5):
        expected = gaussian_log_prob_by_hand(td["option"][i].tolist(), mu, [0.5, 0.5]) + OPT_DIM * math.log(2)
        assert r[i, 0].item() == pytest.approx(expected, abs=1e-5)
    # the reward uses the current discriminator (relabelling)
    constant_output(disc, [0.0, 0.0])
    r2 = reward(td.clone())["next", "intrinsic_reward"]
    assert not torch.allclose(r, r2)


def test_intrinsic_reward_custom_out_key():
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(8,))
    td = IntrinsicReward(disc, out_key="r_in")(transitions(3))
    torch.testing.assert_close(td["r_in"], (disc.log_prob(td) + OPT_DIM * math.log(2)).detach())
    assert ("next", "intrinsic_reward") not in td.keys(True)


# --------------------------------------------------------------------------------------------
# discrete options
# --------------------------------------------------------------------------------------------


def test_discrete_log_prob_is_log_softmax_at_the_one_hot_option():
    n = 3
    disc = OptionDiscriminator(STATE_DIM, n, discrete=True, hidden=(8,))
    logits = [1.0, 2.0, 3.0]
    constant_output(disc, logits)
    log_z = math.log(sum(math.exp(v) for v in logits))
    td = transitions(3, option_dim=n)
    td["option"] = torch.eye(n)
    lp = disc.log_prob(td)
    assert lp.shape == (3, 1)
    for i in range(n):
        assert lp[i, 0].item() == pytest.approx(logits[i] - log_z, abs=1e-6)
    # the intrinsic reward's prior is uniform over the N options
    assert disc.log_prior() == pytest.approx(-math.log(n))
    r = IntrinsicReward(disc)(td)["next", "intrinsic_reward"]
    for i in range(n):
        assert r[i, 0].item() == pytest.approx(logits[i] - log_z + math.log(n), abs=1e-6)
    assert not r.requires_grad


def test_discrete_log_prob_random_network_matches_categorical():
    torch.manual_seed(2)
    n = 4
    disc = OptionDiscriminator(STATE_DIM, n, discrete=True, hidden=(8,))
    td = transitions(6, option_dim=n)
    idx = torch.tensor([0, 3, 1, 2, 2, 0])
    td["option"] = torch.nn.functional.one_hot(idx, n).float()
    logits = disc.net(disc.input_norm(td["next", "state"]))
    expected = torch.distributions.Categorical(logits=logits).log_prob(idx).unsqueeze(-1)
    torch.testing.assert_close(disc.log_prob(td), expected)


# --------------------------------------------------------------------------------------------
# input forms
# --------------------------------------------------------------------------------------------


def test_input_forms_constant():
    assert INPUT_FORMS == ("state", "state_action", "state_difference", "displacement")


def test_state_form_reads_next_state_only():
    torch.manual_seed(0)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(8,))
    assert disc.in_keys == [("next", "state"), "option"]
    td = transitions(4)
    torch.testing.assert_close(disc.features(td), td["next", "state"])
    other = td.clone()
    other["state"] = other["state"] + 5.0
    other["action"] = -other["action"]
    torch.testing.assert_close(disc.log_prob(other), disc.log_prob(td))
    other["next", "state"] = other["next", "state"] + 1.0
    assert not torch.allclose(disc.log_prob(other), disc.log_prob(td))


def test_state_action_form_concatenates_next_state_and_action():
    torch.manual_seed(0)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, input_form="state_action", action_dim=ACT_DIM, hidden=(8,))
    assert set(disc.in_keys) == {("next", "state"), "option", "action"}
    assert disc.input_norm.mean.shape == (STATE_DIM + ACT_DIM,)
    td = transitions(4)
    feats = disc.features(td)
    assert feats.shape == (4, STATE_DIM + ACT_DIM)
    torch.testing.assert_close(feats[:, :STATE_DIM], td["next", "state"])
    torch.testing.assert_close(feats[:, STATE_DIM:], td["action"])
    other = td.clone()
    other["action"] = other["action"] * 0.5
    assert not torch.allclose(disc.log_prob(other), disc.log_prob(td))
    other = td.clone()
    other["state"] = other["state"] + 5.0  # the current state is not read
    torch.testing.assert_close(disc.log_prob(other), disc.log_prob(td))


def test_state_difference_form_uses_next_minus_current_state():
    torch.manual_seed(0)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, input_form="state_difference", hidden=(8,))
    assert set(disc.in_keys) == {("next", "state"), "option", "state"}
    td = transitions(4)
    torch.testing.assert_close(disc.features(td), td["next", "state"] - td["state"])
    # shifting both states by the same amount leaves the input, and log q, unchanged
    shifted = td.clone()
    shifted["state"] = shifted["state"] + 3.0
    shifted["next", "state"] = shifted["next", "state"] + 3.0
    torch.testing.assert_close(disc.log_prob(shifted), disc.log_prob(td))
    moved = td.clone()
    moved["state"] = moved["state"] + 1.0
    assert not torch.allclose(disc.log_prob(moved), disc.log_prob(td))
    # hand-written values
    td2 = TensorDict(
        {"state": torch.tensor([[1.0, 2.0, 3.0]]), "option": torch.zeros(1, OPT_DIM),
         "next": {"state": torch.tensor([[1.5, 1.0, 3.25]])}},
        [1],
    )
    torch.testing.assert_close(disc.features(td2), torch.tensor([[0.5, -1.0, 0.25]]))


def test_intrinsic_reward_in_keys_follow_the_input_form():
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, input_form="state_action", action_dim=ACT_DIM, hidden=(8,))
    assert set(IntrinsicReward(disc).in_keys) == {("next", "state"), "option", "action"}


# --------------------------------------------------------------------------------------------
# standardisation of the input
# --------------------------------------------------------------------------------------------


def test_update_norm_standardises_the_network_input():
    torch.manual_seed(0)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(8,), learn_std=False)
    n = 256
    g = torch.Generator().manual_seed(5)
    offset = torch.tensor([100.0, -50.0, 0.3])
    scale = torch.tensor([10.0, 0.05, 3.0])  # all above the std floor (eps = 0.01)
    td = TensorDict(
        {"option": torch.rand(n, OPT_DIM, generator=g) * 2 - 1,
         "next": {"state": torch.randn(n, STATE_DIM, generator=g) * scale + offset}},
        [n],
    )
    disc.update_norm(td)
    x = td["next", "state"].double().numpy()
    mean, std = x.mean(0), x.std(0)  # population statistics
    np.testing.assert_allclose(disc.input_norm.mean.numpy(), mean, rtol=1e-5)
    np.testing.assert_allclose(disc.input_norm.var.sqrt().numpy(), std, rtol=1e-4)
    z = disc.input_norm(disc.features(td))
    np.testing.assert_allclose(z.numpy(), np.clip((x - mean) / std, -5, 5), atol=1e-3)
    np.testing.assert_allclose(z.mean(0).numpy(), 0.0, atol=1e-4)
    np.testing.assert_allclose(z.std(0, unbiased=False).numpy(), 1.0, atol=1e-3)
    # log q reads the standardised input: a twin network with identity normalisation fed
    # the standardised state gives the same log-likelihood
    twin = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(8,), learn_std=False)
    twin.net.load_state_dict(disc.net.state_dict())
    td_z = td.clone()
    td_z["next", "state"] = z
    torch.testing.assert_close(disc.log_prob(td), twin.log_prob(td_z))
    # and differs from reading the raw input
    assert not torch.allclose(disc.log_prob(td), twin.log_prob(td))


def test_discriminator_input_is_clipped_at_five():
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, hidden=(8,))
    disc.update_norm(transitions(64))
    far = transitions(2)
    far["next", "state"] = torch.tensor([[1e4, -1e4, 0.0], [1e3, -1e3, 0.0]])
    far["option"] = torch.tensor([[0.3, -0.2], [0.3, -0.2]])
    z = disc.input_norm(disc.features(far))
    torch.testing.assert_close(z[:, :2], torch.tensor([[5.0, -5.0], [5.0, -5.0]]))
    torch.testing.assert_close(disc.log_prob(far)[0], disc.log_prob(far)[1])


# --------------------------------------------------------------------------------------------
# bad input and keys
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(input_form="pixels"), r"input_form must be one of"),
        (dict(input_form="state_action"), r"action_dim"),
        (dict(input_form="state_action", action_dim=0), r"action_dim.*>= 1"),
        (dict(option_dim=0), r"option_dim.*>= 1"),
        (dict(option_dim=-2), r"option_dim.*>= 1"),
        (dict(state_dim=0), r"state_dim.*>= 1"),
        (dict(std=0.01, min_std=0.05), r"min_std.*std"),
        (dict(std=0.5, min_std=0.0), r"min_std"),
        (dict(std=-0.5, min_std=-1.0), r"min_std"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs, match):
    kwargs = {"state_dim": STATE_DIM, "option_dim": OPT_DIM, "hidden": (8,), **kwargs}
    with pytest.raises(ValueError, match=match):
        OptionDiscriminator(kwargs.pop("state_dim"), kwargs.pop("option_dim"), **kwargs)


def test_set_keys_renames():
    torch.manual_seed(0)
    disc = OptionDiscriminator(STATE_DIM, OPT_DIM, input_form="state_difference", hidden=(8,))
    td = transitions(3)
    expected = disc.log_prob(td)
    disc.set_keys(next_state=("next", "obs"), state="obs", option="opt", log_prob="lq")
    assert set(disc.in_keys) == {("next", "obs"), "obs", "opt"}
    assert disc.out_keys == ["lq"]
    renamed = TensorDict(
        {"obs": td["state"], "opt": td["option"], "next": {"obs": td["next", "state"]}}, [3]
    )
    out = disc(renamed)
    torch.testing.assert_close(out["lq"], expected)
    assert "discriminator_log_prob" not in out.keys()
    # the old names are no longer read: a tensordict with both reads only the new ones
    both = renamed.clone()
    both["state"] = td["state"] + 7.0
    both["option"] = -td["option"]
    both["next", "state"] = td["next", "state"] - 7.0
    torch.testing.assert_close(disc.log_prob(both), expected)
    with pytest.raises(ValueError, match="not a key"):
        disc.set_keys(nonsense="x")

