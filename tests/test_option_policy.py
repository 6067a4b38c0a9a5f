"""Tests of torchrl_has.modules.option_policy: the option policy pi_O(o+|s)."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, OneHot
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_has.modules import make_option_policy, option_spec

OBS_DIM, OPT_DIM = 4, 3


def obs_td(n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"observation_norm": torch.randn(n, OBS_DIM, generator=g)}, [n])


def test_option_spec():
    spec = option_spec(OPT_DIM)
    assert isinstance(spec, Bounded)
    assert spec.shape == (OPT_DIM,)
    torch.testing.assert_close(spec.space.low, -torch.ones(OPT_DIM))
    torch.testing.assert_close(spec.space.high, torch.ones(OPT_DIM))
    d = option_spec(5, discrete=True)
    assert isinstance(d, OneHot) and d.shape == (5,)
    sample = d.rand()
    assert sample.sum().item() == 1 and set(sample.tolist()) <= {0, 1}
    with pytest.raises(ValueError, match="option_dim"):
        option_spec(0)


def test_continuous_options_in_box_with_log_prob():
    torch.manual_seed(0)
    pi = make_option_policy(OBS_DIM, OPT_DIM, hidden=(8,))
    td = obs_td(256)
    td["observation_norm"] = td["observation_norm"] * 20  # push towards the box's faces
    with set_exploration_type(ExplorationType.RANDOM):
        out = pi(td)
    o = out["option_estimate"]
    assert o.shape == (256, OPT_DIM)
    assert torch.all(o >= -1) and torch.all(o <= 1)
    assert pi.spec["option_estimate"].is_in(o.detach())
    lp = out["option_estimate_log_prob"]
    assert lp.shape == (256,)
    assert torch.isfinite(lp).all()
    # the written log-prob is the policy distribution's at the written option
    torch.manual_seed(1)
    td = obs_td(32)
    with set_exploration_type(ExplorationType.RANDOM):
        out = pi(td)
        dist = pi.get_dist(out)
    inside = (out["option_estimate"].abs() < 0.999).all(-1)
    assert inside.any()
    torch.testing.assert_close(
        out["option_estimate_log_prob"][inside], dist.log_prob(out["option_estimate"])[inside], rtol=1e-4, atol=1e-4
    )


def test_continuous_deterministic_vs_random():
    torch.manual_seed(0)
    pi = make_option_policy(OBS_DIM, OPT_DIM, hidden=(8,))
    td = obs_td(16)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = pi(td.clone())["option_estimate"]
        b = pi(td.clone())["option_estimate"]
    torch.testing.assert_close(a, b)
    # the deterministic option is tanh of the Gaussian's location
    loc = pi.module[0](td.clone())["loc"]
    torch.testing.assert_close(a, torch.tanh(loc), rtol=1e-4, atol=1e-5)
    with set_exploration_type(ExplorationType.RANDOM):
        c = pi(td.clone())["option_estimate"]
        d = pi(td.clone())["option_estimate"]
    assert not torch.allclose(c, d)
    assert not torch.allclose(c, a)


def test_custom_keys():
    pi = make_option_policy(OBS_DIM, OPT_DIM, hidden=(8,), in_key="obs", out_key=("hl", "o_plus"))
    td = pi(TensorDict({"obs": torch.randn(3, OBS_DIM)}, [3]))
    assert td["hl", "o_plus"].shape == (3, OPT_DIM)
    assert ("hl", "o_plus_log_prob") in td.keys(True)


def test_discrete_options_are_one_hot_and_cover_several():
    torch.manual_seed(0)
    n = 4
    pi = make_option_policy(OBS_DIM, n, discrete=True, hidden=(8,))
    td = obs_td(400)
    with set_exploration_type(ExplorationType.RANDOM):
        out = pi(td)
    o = out["option_estimate"]
    assert o.shape == (400, n)
    assert torch.all((o == 0) | (o == 1))
    assert torch.all(o.sum(-1) == 1)
    # the option spec's dtype (float32, as every option downstream), and inside that spec
    assert o.dtype == torch.float32
    assert pi.spec["option_estimate"].is_in(o)
    counts = o.sum(0)
    assert int((counts > 0).sum()) >= 3
    # the log-prob is log softmax of the logits at the chosen option
    expected = (torch.log_softmax(out["logits"], -1) * o).sum(-1)
    torch.testing.assert_close(out["option_estimate_log_prob"].reshape(-1), expected)


def test_discrete_deterministic_is_argmax_of_logits():
    torch.manual_seed(0)
    n = 5
    pi = make_option_policy(OBS_DIM, n, discrete=True, hidden=(8,))
    last = [m for m in pi.modules() if isinstance(m, nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor([0.0, 0.5, 3.0, -1.0, 0.2]))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = pi(obs_td(10))
    assert out["option_estimate"].dtype == torch.float32
    assert pi.spec["option_estimate"].is_in(out["option_estimate"])
    torch.testing.assert_close(out["option_estimate"], torch.eye(n)[[2] * 10])
    log_p2 = 3.0 - math.log(sum(math.exp(v) for v in [0.0, 0.5, 3.0, -1.0, 0.2]))
    assert out["option_estimate_log_prob"].reshape(-1)[0].item() == pytest.approx(log_p2, abs=1e-5)
    # with random exploration the frequency of option 2 follows its softmax probability
    torch.manual_seed(1)
    with set_exploration_type(ExplorationType.RANDOM):
        out = pi(obs_td(4000))
    p2 = math.exp(log_p2)
    freq = out["option_estimate"][:, 2].mean().item()
    assert abs(freq - p2) < 5 * math.sqrt(p2 * (1 - p2) / 4000)


@pytest.mark.parametrize("discrete", [False, True])
def test_bad_dims_raise(discrete):
    with pytest.raises(ValueError, match="option_dim"):
        make_option_policy(OBS_DIM, 0, discrete=discrete, hidden=(8,))
    with pytest.raises(ValueError, match="obs_dim"):
        make_option_policy(0, OPT_DIM, discrete=discrete, hidden=(8,))
    with pytest.raises(ValueError, match="option_dim"):
        make_option_policy(OBS_DIM, -1, discrete=discrete, hidden=(8,))


# --- DecisionGate: pi_O only where a decision is made -----------------------------------
def _gate_input(batch: int, decision: list[bool], init: list[bool] | None = None) -> TensorDict:
    g = torch.Generator().manual_seed(3)
    return TensorDict({
        "observation": torch.randn(batch, 4, generator=g),
        "prev_option": torch.rand(batch, 3, generator=g) * 2 - 1,
        "is_decision": torch.tensor(decision).reshape(batch, 1),
        "is_init": torch.tensor(init or [False] * batch).reshape(batch, 1),
    }, [batch])


def test_decision_gate_skips_the_policy_between_decisions():
    from torchrl_has.modules import DecisionGate

    gate = DecisionGate(make_option_policy(4, 3, in_key="observation"))
    gate(_gate_input(2, [True, True]))  # a real call first (it learns the output shapes)
    td = _gate_input(2, [False, False])
    state = torch.get_rng_state()
    with set_exploration_type(ExplorationType.RANDOM):  # pi_O samples when it runs
        out = gate(td.clone())
    assert torch.equal(torch.get_rng_state(), state)  # pi_O drew nothing: it did not run
    assert torch.equal(out["option_estimate"], td["prev_option"])
    assert out["option_estimate"].data_ptr() != td["prev_option"].data_ptr()  # a copy
    assert out["option_estimate_log_prob"].shape == (2,) and not out["option_estimate_log_prob"].any()
    assert out["loc"].shape == out["scale"].shape == (2, 3)


@pytest.mark.parametrize("decision,init", [([True, False], [False, False]), ([False, False], [False, True])])
def test_decision_gate_runs_the_whole_batch_when_any_row_decides(decision, init):
    from torchrl_has.modules import DecisionGate

    policy = make_option_policy(4, 3, in_key="observation")
    gate = DecisionGate(policy)
    gate(_gate_input(2, [True, True]))
    with set_exploration_type(ExplorationType.RANDOM):
        torch.manual_seed(0)
        gated = gate(_gate_input(2, decision, init))
        torch.manual_seed(0)
        plain = policy(_gate_input(2, decision, init))
    for key in gate.out_keys:
        assert torch.equal(gated[key], plain[key]), key


def test_decision_gate_runs_its_first_call_and_refuses_a_module_without_the_estimate():
    from torchrl_has.modules import DecisionGate

    gate = DecisionGate(make_option_policy(4, 3, in_key="observation"))
    state = torch.get_rng_state()
    with set_exploration_type(ExplorationType.RANDOM):
        gate(_gate_input(2, [False, False]))  # nothing to copy the output shapes from yet
    assert not torch.equal(torch.get_rng_state(), state)
    with pytest.raises(ValueError, match="does not write"):
        DecisionGate(make_option_policy(4, 3, in_key="observation", out_key="o"))
