"""Tests of torchrl_has.modules.termination: Eq. 4 (beta), Eq. 8 (beta_eta) and the switch.

The critics here are linear, Q(s, o) = a . s + w . o + b, with hand-set weights, so every
beta below is computed by hand from the closed form exp Q+ / (exp Q- + exp Q+).
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_has.modules import (
    MODES,
    GapScale,
    HASTermination,
    TerminationNetwork,
    interruption_incentive,
    make_critic,
    make_option_policy,
    switch_probability,
)
from torchrl_has.modules.termination import call_heads
from torchrl_has.objectives import HighLevelSACLoss

OBS_DIM = 3
OPT_DIM = 2


def linear_critic(w_option, w_obs=(0.0, 0.0, 0.0), bias=0.0):
    """Q(s, o) = w_obs . s + w_option . o + bias, built with the library's own ``make_critic``.

    ``hidden=()`` makes the critic one Linear layer over the concatenation (s, o).
    """
    critic = make_critic(OBS_DIM, OPT_DIM, hidden=(), input_key="option")
    (linear,) = [m for m in critic.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        linear.weight.copy_(torch.tensor([[*w_obs, *w_option]], dtype=torch.float32))
        linear.bias.fill_(bias)
    return critic


def q_closed_form(w_option, o, w_obs=(0.0, 0.0, 0.0), s=(0.0, 0.0, 0.0), bias=0.0):
    return sum(a * x for a, x in zip(w_obs, s)) + sum(a * x for a, x in zip(w_option, o)) + bias


def beta_closed_form(q_plus, q_minus, tau=1.0):
    """Eq. 4 as printed, exp Q+ / (exp Q- + exp Q+), with the temperature."""
    return math.exp(q_plus / tau) / (math.exp(q_minus / tau) + math.exp(q_plus / tau))


def step_td(batch, *, estimate, prev, decision=True, init=False, obs=None):
    """A tensordict of ``batch`` identical env steps for the termination."""
    if obs is None:
        obs = torch.zeros(OBS_DIM)
    return TensorDict(
        {
            "observation_norm": torch.as_tensor(obs, dtype=torch.float32).expand(batch, OBS_DIM).clone(),
            "option_estimate": torch.as_tensor(estimate, dtype=torch.float32).expand(batch, OPT_DIM).clone(),
            "prev_option": torch.as_tensor(prev, dtype=torch.float32).expand(batch, OPT_DIM).clone(),
            "is_decision": torch.full((batch, 1), decision, dtype=torch.bool),
            "is_init": torch.full((batch, 1), init, dtype=torch.bool),
        },
        [batch],
    )


# A critic with Q(s, o) = o_0 (w = (1, 0)): the gap Q+ - Q- is estimate_0 - prev_0.
GAP_CRITIC_W = (1.0, 0.0)


def gap_td(gap, batch=1, **kwargs):
    """Estimate / previous options whose Q gap under GAP_CRITIC_W is ``gap``."""
    return step_td(batch, estimate=(gap / 2, 0.3), prev=(-gap / 2, -0.7), **kwargs)


# --------------------------------------------------------------------------------------------
# the pure functions
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "q_plus, q_minus, tau",
    [(0.0, 0.0, 1.0), (math.log(3.0), 0.0, 1.0), (1.0, 2.5, 1.0), (2.0, -1.0, 0.5), (0.7, 0.2, 3.0)],
)
def test_switch_probability_is_eq4(q_plus, q_minus, tau):
    beta = switch_probability(torch.tensor([q_plus]), torch.tensor([q_minus]), tau)
    assert beta.item() == pytest.approx(beta_closed_form(q_plus, q_minus, tau), abs=1e-6)


def test_switch_probability_hand_values():
    # log 3 gap -> 3/4; the same gap at temperature 2 -> sqrt(3)/(1+sqrt(3)); equal Q -> 1/2
    assert switch_probability(torch.tensor(math.log(3.0)), torch.tensor(0.0)).item() == pytest.approx(0.75)
    assert switch_probability(torch.tensor(math.log(3.0)), torch.tensor(0.0), 2.0).item() == pytest.approx(
        math.sqrt(3) / (1 + math.sqrt(3))
    )
    assert switch_probability(torch.tensor(5.0), torch.tensor(5.0)).item() == 0.5
    # swapping o+ and o- gives 1 - beta
    b = switch_probability(torch.tensor(1.3), torch.tensor(-0.4), 0.7)
    b_swapped = switch_probability(torch.tensor(-0.4), torch.tensor(1.3), 0.7)
    assert (b + b_swapped).item() == pytest.approx(1.0)


@pytest.mark.parametrize(
    "step, expected",
    [(0, 0.1), (20, 0.05), (10, 0.075), (39, 0.1 / 40), (40, 0.0), (41, 0.0), (100, 0.0), (10_000, 0.0)],
)
def test_interruption_incentive_schedule(step, expected):
    # T = 100, ell = 0.4: the incentive falls linearly from eta at t=0 to 0 at t = T ell = 40
    assert interruption_incentive(step, 100, eta=0.1, ell=0.4) == pytest.approx(expected, abs=1e-12)


def test_interruption_incentive_zero_eta_and_zero_ell():
    assert interruption_incentive(0, 100, eta=0.0, ell=0.4) == 0.0
    assert interruption_incentive(0, 100, eta=0.1, ell=0.0) == 0.0


# --------------------------------------------------------------------------------------------
# q_value and beta
# --------------------------------------------------------------------------------------------


def test_q_value_is_the_critics_closed_form():
    w_obs, w_opt, b = (0.5, -1.0, 2.0), (1.5, -2.0), 0.25
    term = HASTermination(critic=linear_critic(w_opt, w_obs, b), total_steps=100)
    s = torch.tensor([[0.1, 0.2, 0.3], [1.0, -1.0, 0.0]])
    o = torch.tensor([[0.5, 0.5], [-1.0, 0.25]])
    q = term.q_value(s, o)
    assert q.shape == (2, 1)
    for i in range(2):
        expected = q_closed_form(w_opt, o[i].tolist(), w_obs, s[i].tolist(), b)
        assert q[i, 0].item() == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("tau", [1.0, 0.5, 2.0])
@pytest.mark.parametrize(
    "estimate, prev",
    [((0.5, 0.5), (0.5, 0.5)), ((1.0, -1.0), (-0.5, 0.25)), ((-0.8, 0.9), (0.6, -0.2)), ((0.1, 0.0), (0.0, 0.7))],
)
def test_beta_is_sigmoid_of_q_gap(estimate, prev, tau):
    w_obs, w_opt = (0.3, -0.6, 1.0), (1.5, -2.0)
    s = (0.4, -0.2, 0.9)
    # eta = 0: beta is Eq. 4's, with the observation term cancelling in the gap
    term = HASTermination(critic=linear_critic(w_opt, w_obs, 0.7), eta=0.0, temperature=tau, total_steps=100)
    td = term(step_td(1, estimate=estimate, prev=prev, obs=s))
    q_plus = q_closed_form(w_opt, estimate, w_obs, s, 0.7)
    q_minus = q_closed_form(w_opt, prev, w_obs, s, 0.7)
    assert td["beta"].shape == (1, 1)
    assert td["beta"].item() == pytest.approx(beta_closed_form(q_plus, q_minus, tau), abs=1e-6)
    assert td["beta"].item() == pytest.approx(1 / (1 + math.exp(-(q_plus - q_minus) / tau)), abs=1e-6)


def _twin_params(m1, m2):
    return TensorDict.from_modules(m1, m2, as_module=True)


def test_q_value_min_over_twin_heads():
    # head 0: Q = o_0 + 2 o_1 ; head 1: Q = 2 o_0 + o_1 + 0.5
    m1 = linear_critic((1.0, 2.0))
    m2 = linear_critic((2.0, 1.0), bias=0.5)
    params = _twin_params(m1, m2)
    assert params.shape == (2,)
    term = HASTermination(critic=m1, critic_params=params, total_steps=100)
    s = torch.zeros(4, OBS_DIM)
    o = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [-1.0, 0.5]])
    heads = torch.tensor([[1.0 * a + 2.0 * b, 2.0 * a + 1.0 * b + 0.5] for a, b in o.tolist()])
    q = term.q_value(s, o)
    assert q.shape == (4, 1)
    torch.testing.assert_close(q.squeeze(-1), heads.min(-1).values)
    # per-head values through call_heads, in head order
    td = TensorDict({"observation_norm": s, "option": o}, [4])
    out = call_heads(m1, params, td)["state_action_value"]
    assert out.shape == (2, 4, 1)
    torch.testing.assert_close(out.squeeze(-1).T, heads)
    # no params: one head, the module's own
    single = call_heads(m2, None, td.clone())["state_action_value"]
    assert single.shape == (1, 4, 1)
    torch.testing.assert_close(single[0, :, 0], heads[:, 1])


def test_beta_uses_min_over_heads():
    # beta = sigmoid(min_h Q_h(o+) - min_h Q_h(o-)), not a min of per-head betas
    m1 = linear_critic((1.0, 0.0))
    m2 = linear_critic((0.0, 1.0))
    term = HASTermination(critic=m1, critic_params=_twin_params(m1, m2), eta=0.0, total_steps=100)
    td = term(step_td(1, estimate=(0.4, 1.0), prev=(0.0, -1.0)))
    q_plus, q_minus = min(0.4, 1.0), min(0.0, -1.0)
    assert td["beta"].item() == pytest.approx(beta_closed_form(q_plus, q_minus), abs=1e-6)


def test_twin_critic_module_is_not_a_parameter_of_the_termination():
    m1 = linear_critic((1.0, 0.0))
    m2 = linear_critic((0.0, 1.0))
    params = _twin_params(m1, m2)
    term = HASTermination(critic=m1, critic_params=params, total_steps=100)
    ptrs = {p.data_ptr() for p in term.parameters()}
    assert ptrs == {p.data_ptr() for p in params.values(True, True)}
    assert not any(p.data_ptr() in ptrs for p in m1.parameters())


# --------------------------------------------------------------------------------------------
# beta_eta (Eq. 8)
# --------------------------------------------------------------------------------------------

T, ELL, ETA = 1000, 0.4, 0.1
BETA_LOG3 = 0.75  # sigmoid(log 3)


@pytest.mark.parametrize("sign", [-1, 1])
@pytest.mark.parametrize(
    "step, incentive", [(0, ETA), (int(T * ELL / 2), ETA / 2), (int(T * ELL), 0.0), (T, 0.0), (3 * T, 0.0)]
)
def test_beta_eta_schedule(sign, step, incentive):
    term = HASTermination(
        critic=linear_critic(GAP_CRITIC_W), eta=ETA, ell=ELL, incentive_sign=sign, total_steps=T
    )
    term.set_training_step(step)
    assert int(term.training_step) == step
    assert term.incentive() == pytest.approx(sign * incentive, abs=1e-9)
    td = term(gap_td(math.log(3.0)))
    assert td["beta"].item() == pytest.approx(BETA_LOG3 + sign * incentive, abs=1e-6)


def test_beta_eta_at_quarter_horizon_by_hand():
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.2, ell=0.5, total_steps=400)
    term.set_training_step(50)  # T ell = 200, 1 - 50/200 = 0.75, incentive 0.15
    assert term(gap_td(0.0))["beta"].item() == pytest.approx(0.5 - 0.15, abs=1e-6)


@pytest.mark.parametrize("step", [0, 200, 400, 5000])
def test_zero_eta_leaves_beta_unchanged(step):
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.0, total_steps=T)
    term.set_training_step(step)
    assert term.incentive() == 0.0
    assert term(gap_td(math.log(3.0)))["beta"].item() == pytest.approx(BETA_LOG3, abs=1e-6)


def test_beta_eta_clamped_to_unit_interval():
    critic = linear_critic(GAP_CRITIC_W)
    down = HASTermination(critic=critic, eta=0.3, incentive_sign=-1, total_steps=T)
    up = HASTermination(critic=critic, eta=0.3, incentive_sign=1, total_steps=T)
    # beta = 0.1 - 0.3 < 0 -> 0 ; beta ~ 0 (huge negative gap) -> 0
    assert down(gap_td(math.log(0.1 / 0.9)))["beta"].item() == 0.0
    assert down(gap_td(-50.0))["beta"].item() == 0.0
    # beta = 0.9 + 0.3 > 1 -> 1 ; beta ~ 1 (huge gap) -> 1
    assert up(gap_td(math.log(9.0)))["beta"].item() == 1.0
    assert up(gap_td(50.0))["beta"].item() == 1.0
    # inside the interval: no clamp
    assert down(gap_td(math.log(9.0)))["beta"].item() == pytest.approx(0.6, abs=1e-6)
    assert up(gap_td(math.log(0.1 / 0.9)))["beta"].item() == pytest.approx(0.4, abs=1e-6)


def test_deterministic_exploration_turns_incentive_off_but_still_samples():
    torch.manual_seed(0)
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.1, total_steps=T)
    term.set_training_step(0)
    n = 4000
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = term(gap_td(0.0, batch=n))
    assert torch.allclose(td["beta"], torch.full((n, 1), 0.5))
    freq = td["switch"].float().mean().item()
    se = math.sqrt(0.25 / n)
    assert abs(freq - 0.5) < 5 * se  # sampled from beta, not thresholded
    # with RANDOM exploration (training) the incentive is on
    with set_exploration_type(ExplorationType.RANDOM):
        td = term(gap_td(0.0, batch=n))
    assert torch.allclose(td["beta"], torch.full((n, 1), 0.4))


# --------------------------------------------------------------------------------------------
# the switch
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("decision", [True, False])
@pytest.mark.parametrize("gap", [-50.0, 0.0, 50.0])
def test_first_step_of_episode_always_switches(decision, gap):
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), total_steps=T)
    td = term(gap_td(gap, batch=64, decision=decision, init=True))
    assert td["switch"].all()
    torch.testing.assert_close(td["option"], td["option_estimate"])


@pytest.mark.parametrize("mode", ["adaptive", "always"])
def test_non_decision_step_keeps_previous_option(mode):
    term = HASTermination(mode, critic=linear_critic(GAP_CRITIC_W), total_steps=T)
    td = term(gap_td(50.0, batch=64, decision=False))  # beta = 1, but no decision
    assert not td["switch"].any()
    torch.testing.assert_close(td["option"], td["prev_option"])


@pytest.mark.parametrize("mode", ["adaptive", "always"])
def test_a_step_without_decisions_draws_nothing_and_writes_what_a_decision_step_does(mode):
    term = HASTermination(mode, critic=linear_critic(GAP_CRITIC_W), total_steps=T)
    decided = term(gap_td(0.3, batch=5))
    state = torch.get_rng_state()
    td = term(gap_td(0.3, batch=5, decision=False))
    assert torch.equal(torch.get_rng_state(), state)
    assert torch.all(td["beta"] == 0.0) and not td["switch"].any()
    assert td["option"].data_ptr() != td["prev_option"].data_ptr()  # a new tensor, as torch.where gives
    for key in ("option", "switch", "beta"):
        assert (td[key].shape, td[key].dtype) == (decided[key].shape, decided[key].dtype), key


def test_decision_with_beta_one_switches_and_beta_zero_keeps():
    torch.manual_seed(3)
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.0, total_steps=T)
    td = term(gap_td(200.0, batch=256))
    assert torch.all(td["beta"] == 1.0)
    assert td["switch"].all()
    torch.testing.assert_close(td["option"], td["option_estimate"])
    td = term(gap_td(-200.0, batch=256))
    assert torch.all(td["beta"] == 0.0)
    assert not td["switch"].any()
    torch.testing.assert_close(td["option"], td["prev_option"])


def test_switch_and_option_dtypes_and_shapes():
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), total_steps=T)
    td = term(gap_td(0.3, batch=5))
    assert td["switch"].dtype == torch.bool and td["switch"].shape == (5, 1)
    assert td["option"].shape == (5, OPT_DIM) and td["option"].dtype == torch.float32
    assert td["beta"].shape == (5, 1)
    # the option is, row by row, o+ where switched and o- where not
    sw = td["switch"].squeeze(-1)
    torch.testing.assert_close(td["option"][sw], td["option_estimate"][sw])
    torch.testing.assert_close(td["option"][~sw], td["prev_option"][~sw])


def test_mixed_batch_rows_are_independent():
    torch.manual_seed(4)
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.0, total_steps=T)
    # rows: (init, decision, gap) -> expected switch
    rows = [(True, False, -200.0, True), (False, True, 200.0, True), (False, True, -200.0, False), (False, False, 200.0, False)]
    tds = [gap_td(g, decision=d, init=i) for i, d, g, _ in rows]
    td = term(torch.cat(tds, 0))
    assert td["switch"].squeeze(-1).tolist() == [r[3] for r in rows]


@pytest.mark.parametrize("sign, step, beta", [(-1, 10**6, 0.75), (-1, 0, 0.65), (1, 0, 0.85)])
def test_switch_frequency_matches_beta(sign, step, beta):
    torch.manual_seed(1234)
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.1, incentive_sign=sign, total_steps=T)
    term.set_training_step(step)
    n = 20_000
    td = term(gap_td(math.log(3.0), batch=n))
    assert td["beta"][0].item() == pytest.approx(beta, abs=1e-6)
    freq = td["switch"].float().mean().item()
    se = math.sqrt(beta * (1 - beta) / n)
    assert abs(freq - beta) < 5 * se, (freq, beta, se)


def test_always_mode_switches_at_every_decision_only():
    term = HASTermination("always", total_steps=T)  # no critic needed
    td = term(gap_td(-200.0, batch=128))
    assert td["switch"].all() and torch.all(td["beta"] == 1.0)
    torch.testing.assert_close(td["option"], td["option_estimate"])
    td = term(gap_td(-200.0, batch=128, decision=False))
    assert not td["switch"].any()
    torch.testing.assert_close(td["option"], td["prev_option"])


def _constant_termination_network(p):
    net = TerminationNetwork(OBS_DIM, OPT_DIM, hidden=(8,))
    last = [m for m in net.modules() if isinstance(m, nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(math.log(p / (1 - p)))
    return net


def test_termination_network_is_sigmoid_of_mlp_over_obs_and_prev_option():
    torch.manual_seed(0)
    net = TerminationNetwork(OBS_DIM, OPT_DIM, hidden=(8,))
    s, o = torch.randn(6, OBS_DIM), torch.rand(6, OPT_DIM)
    out = net(s, o)
    assert out.shape == (6, 1)
    torch.testing.assert_close(out, torch.sigmoid(net.net(torch.cat([s, o], -1))))
    assert torch.all((out > 0) & (out < 1))
    assert _constant_termination_network(0.3)(s, o).allclose(torch.full((6, 1), 0.3))


def test_learned_mode_uses_termination_network_output():
    torch.manual_seed(7)
    net = _constant_termination_network(0.3)
    term = HASTermination("learned", termination_network=net, total_steps=T)
    n = 20_000
    td = term(gap_td(0.0, batch=n))
    torch.testing.assert_close(td["beta"], torch.full((n, 1), 0.3))
    freq = td["switch"].float().mean().item()
    assert abs(freq - 0.3) < 5 * math.sqrt(0.21 / n)
    # beta depends on (s, o-) through the network
    torch.manual_seed(0)
    net2 = TerminationNetwork(OBS_DIM, OPT_DIM, hidden=(8,))
    term2 = HASTermination("learned", termination_network=net2, total_steps=T)
    td = step_td(3, estimate=(0.1, 0.1), prev=(0.5, -0.5))
    td["observation_norm"] = torch.randn(3, OBS_DIM)
    td = term2(td)
    torch.testing.assert_close(td["beta"], net2(td["observation_norm"], td["prev_option"]))
    # beta 1 / 0 extremes
    assert term2.mode == "learned"
    always = HASTermination("learned", termination_network=_constant_termination_network(1 - 1e-7), total_steps=T)
    assert always(gap_td(0.0, batch=64))["switch"].all()


# --------------------------------------------------------------------------------------------
# bad input and keys
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(mode="sometimes"), r"mode must be one of .*adaptive.*always.*learned"),
        (dict(eta=-0.01), r"eta.*\[0, 1\]"),
        (dict(eta=1.5), r"eta.*\[0, 1\]"),
        (dict(eta=float("nan")), r"eta.*\[0, 1\]"),
        (dict(ell=-0.1), r"ell.*\[0, 1\]"),
        (dict(ell=1.1), r"ell.*\[0, 1\]"),
        (dict(incentive_sign=0), r"incentive_sign.*-1 or \+1"),
        (dict(incentive_sign=2), r"incentive_sign.*-1 or \+1"),
        (dict(total_steps=0), r"total_steps.*>= 1"),
        (dict(total_steps=-5), r"total_steps.*>= 1"),
        (dict(total_steps=2.5), r"total_steps.*>= 1"),
        (dict(temperature=0.0), r"temperature.*> 0"),
        (dict(temperature=-1.0), r"temperature.*> 0"),
        (dict(temperature=float("nan")), r"temperature.*> 0"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs, match):
    kwargs = {"mode": "adaptive", **kwargs}
    mode = kwargs.pop("mode")
    with pytest.raises(ValueError, match=match):
        HASTermination(mode, critic=linear_critic(GAP_CRITIC_W), **kwargs)


def test_mode_needs_its_component():
    with pytest.raises(ValueError, match=r"adaptive.*critic"):
        HASTermination("adaptive")
    with pytest.raises(ValueError, match=r"learned.*termination_network"):
        HASTermination("learned", critic=linear_critic(GAP_CRITIC_W))
    assert set(MODES) == {"adaptive", "always", "learned"}


def test_missing_is_init_mentions_init_tracker():
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), total_steps=T)
    td = gap_td(0.0, batch=2)
    del td["is_init"]
    with pytest.raises(KeyError, match="InitTracker"):
        term(td)
    td = gap_td(0.0, batch=2)
    del td["prev_option"]
    with pytest.raises(KeyError, match="prev_option"):
        term(td)


def test_set_keys_renames_inputs_and_outputs():
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.0, total_steps=T)
    term.set_keys(option="my_option", prev_option="o_minus", switch=("sched", "switched"), beta="my_beta")
    assert "o_minus" in term.in_keys and "prev_option" not in term.in_keys
    assert term.out_keys == ["my_option", ("sched", "switched"), "my_beta"]
    td = gap_td(-200.0, batch=4)
    td.rename_key_("prev_option", "o_minus")
    td = term(td)
    assert "option" not in td.keys() and "switch" not in td.keys() and "beta" not in td.keys()
    assert not td["sched", "switched"].any()
    torch.testing.assert_close(td["my_option"], td["o_minus"])
    assert torch.all(td["my_beta"] == 0.0)
    # the critic still reads its own option key (critic_option), fed with o+ / o-
    td = gap_td(math.log(3.0))
    td.rename_key_("prev_option", "o_minus")
    assert term(td)["my_beta"].item() == pytest.approx(0.75, abs=1e-6)
    with pytest.raises(ValueError, match="not a key"):
        term.set_keys(nonsense="x")


def test_set_keys_observation_with_matching_critic():
    critic = make_critic(OBS_DIM, OPT_DIM, hidden=(), obs_key="obs_n", input_key="option")
    (linear,) = [m for m in critic.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        linear.weight.copy_(torch.tensor([[1.0, 0.0, 0.0, 2.0, 0.0]]))
        linear.bias.zero_()
    term = HASTermination(critic=critic, eta=0.0, total_steps=T).set_keys(observation="obs_n")
    td = gap_td(0.0)
    td.rename_key_("observation_norm", "obs_n")
    td["option_estimate"] = torch.tensor([[0.5, 0.0]])
    td["prev_option"] = torch.tensor([[0.0, 0.0]])
    td["obs_n"] = torch.tensor([[3.0, 0.0, 0.0]])
    assert term(td)["beta"].item() == pytest.approx(beta_closed_form(3.0 + 1.0, 3.0), abs=1e-6)


# --------------------------------------------------------------------------------------------
# from_loss
# --------------------------------------------------------------------------------------------


def _loss():
    torch.manual_seed(0)
    actor = make_option_policy(OBS_DIM, OPT_DIM, hidden=(8,))
    critic = make_critic(OBS_DIM, OPT_DIM, hidden=(8,), input_key="option")
    return HighLevelSACLoss(actor, critic)


def test_from_loss_uses_online_twin_critics():
    loss = _loss()
    term = HASTermination.from_loss(loss, eta=0.0, total_steps=T)
    s, o = torch.randn(5, OBS_DIM), torch.rand(5, OPT_DIM) * 2 - 1
    # q_value is the min over the loss's two online heads
    td = TensorDict({"observation_norm": s, "option": o}, [5])
    heads = call_heads(loss.qvalue_network, loss.qvalue_network_params, td)["state_action_value"]
    assert heads.shape[0] == 2
    # a ReLU-MLP critic takes the one-pass path (stacked_mlp), checked here against vmap
    assert term._stacked_layers() is not None
    torch.testing.assert_close(term.q_value(s, o), heads.min(0).values)
    # o+ and o- stacked in front, as forward() calls it
    both = term.q_value(torch.stack([s, s]), torch.stack([o, -o]))
    torch.testing.assert_close(both[1], call_heads(loss.qvalue_network, loss.qvalue_network_params,
                               TensorDict({"observation_norm": s, "option": -o}, [5]))["state_action_value"].min(0).values)
    # in-place change of the loss's parameters (what an optimizer step does) is seen
    with torch.no_grad():
        for key, p in loss.qvalue_network_params.items(True, True):
            p.zero_()
        last_bias = [k for k in loss.qvalue_network_params.keys(True, True) if k[-1] == "bias"][-1]
        loss.qvalue_network_params.get(last_bias).copy_(torch.tensor([[3.0], [1.5]]))
    torch.testing.assert_close(term.q_value(s, o), torch.full((5, 1), 1.5))
    # not the target critics: changing those does not change q_value
    with torch.no_grad():
        for p in loss.target_qvalue_network_params.values(True, True):
            p.add_(10.0)
    torch.testing.assert_close(term.q_value(s, o), torch.full((5, 1), 1.5))


def test_from_loss_parameters_are_the_loss_tensors():
    loss = _loss()
    term = HASTermination.from_loss(loss, total_steps=T)
    term_ptrs = sorted(p.data_ptr() for p in term.parameters())
    loss_ptrs = sorted(p.data_ptr() for p in loss.qvalue_network_params.values(True, True))
    assert term_ptrs == loss_ptrs and len(term_ptrs) > 0
    # an acting policy holding the termination holds no stale copy of the critic
    policy = nn.ModuleList([loss.actor_network, term])
    policy_ptrs = {p.data_ptr() for p in policy.parameters()}
    assert set(loss_ptrs) <= policy_ptrs
    # an optimizer step on the loss's critic changes the termination's beta
    opt = torch.optim.SGD(loss.qvalue_network_params.values(True, True), lr=1.0)
    s, o = torch.randn(5, OBS_DIM), torch.rand(5, OPT_DIM)
    before = term.q_value(s, o).detach().clone()
    td = TensorDict({"observation_norm": s, "option": o}, [5])
    with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
        loss.qvalue_network(td)["state_action_value"].sum().backward()
    with loss.qvalue_network_params[1].to_module(loss.qvalue_network):
        loss.qvalue_network(td.clone())["state_action_value"].sum().backward()
    opt.step()
    assert not torch.allclose(term.q_value(s, o), before)


def test_from_loss_forward_matches_closed_form_of_its_q():
    loss = _loss()
    term = HASTermination.from_loss(loss, eta=0.0, temperature=0.5, total_steps=T)
    td = step_td(4, estimate=(0.2, -0.4), prev=(-0.9, 0.8))
    td["observation_norm"] = torch.randn(4, OBS_DIM)
    q_plus = term.q_value(td["observation_norm"], td["option_estimate"])
    q_minus = term.q_value(td["observation_norm"], td["prev_option"])
    out = term(td)
    torch.testing.assert_close(out["beta"], torch.sigmoid((q_plus - q_minus) / 0.5).detach())


# --- the scale-free reading of Eq. 4 and the evaluation switch ---------------------------


def test_gap_scale_is_a_running_mean_then_an_exponential_average():
    scale = GapScale(rate=0.25)
    # the first 1/rate = 4 batches: the plain mean of their mean absolute gaps
    for gaps, expected in (([0.2, -0.6], 0.4), ([1.0], 0.7), ([-0.1, 0.1], 0.5), ([0.9], 0.6)):
        scale.update(torch.tensor(gaps))
        assert scale.value().item() == pytest.approx(expected, abs=1e-6)
    # afterwards weight 1/4 on each new batch: 0.6 + (2.2 - 0.6) / 4
    scale.update(torch.tensor([2.2]))
    assert scale.value().item() == pytest.approx(1.0, abs=1e-6)
    assert int(scale.count) == 5


def test_gap_scale_floor_and_bad_settings():
    scale = GapScale(floor=1e-3)
    scale.update(torch.zeros(3))
    assert scale.value().item() == pytest.approx(1e-3)
    for kwargs, match in ((dict(rate=0.0), "rate"), (dict(rate=1.5), "rate"), (dict(floor=0.0), "floor")):
        with pytest.raises(ValueError, match=match):
            GapScale(**kwargs)


@pytest.mark.parametrize("tau", [1.0, 0.5])
def test_scale_free_beta_divides_the_gap_by_tau_times_the_running_scale(tau):
    # Q = o_0: gaps of 0.3 at the -0.1 reward's scale; the running scale c = 0.15
    scale = GapScale()
    scale.update(torch.tensor([0.1, -0.2]))
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.0, temperature=tau,
                          gap_scale=scale, total_steps=100)
    td = term(step_td(1, estimate=(0.4, 0.0), prev=(0.1, 0.0)))
    assert td["beta"].item() == pytest.approx(1 / (1 + math.exp(-0.3 / (tau * 0.15))), abs=1e-6)
    # the same gap ten times larger with a ten times larger scale: the same beta
    scaled = GapScale()
    scaled.update(torch.tensor([1.0, -2.0]))
    term10 = HASTermination(critic=linear_critic((10.0, 0.0)), eta=0.0, temperature=tau,
                            gap_scale=scaled, total_steps=100)
    td10 = term10(step_td(1, estimate=(0.4, 0.0), prev=(0.1, 0.0)))
    assert td10["beta"].item() == pytest.approx(td["beta"].item(), abs=1e-6)
    # without the scale (the paper's reading) the two differ: beta depends on the reward scale
    plain = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.0, temperature=tau, total_steps=100)
    assert plain(step_td(1, estimate=(0.4, 0.0), prev=(0.1, 0.0)))["beta"].item() == pytest.approx(
        1 / (1 + math.exp(-0.3 / tau)), abs=1e-6)


def test_from_loss_shares_the_losses_gap_scale():
    loss = HighLevelSACLoss(make_option_policy(OBS_DIM, OPT_DIM),
                            make_critic(OBS_DIM, OPT_DIM, input_key="option"), gap_scale=GapScale())
    term = HASTermination.from_loss(loss, total_steps=100)
    assert term.gap_scale is loss.gap_scale
    assert HASTermination.from_loss(
        HighLevelSACLoss(make_option_policy(OBS_DIM, OPT_DIM), make_critic(OBS_DIM, OPT_DIM, input_key="option")),
        total_steps=100).gap_scale is None


def test_greedy_evaluation_switch_is_beta_above_one_half():
    # beta = sigmoid(0.2) = 0.55 for rows whose o+_0 - o-_0 = 0.2; 0.45 for -0.2
    term = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.0, eval_switch="greedy", total_steps=100)
    up = step_td(64, estimate=(0.2, 0.0), prev=(0.0, 0.0))
    down = step_td(64, estimate=(-0.2, 0.0), prev=(0.0, 0.0))
    init = step_td(64, estimate=(-0.2, 0.0), prev=(0.0, 0.0), init=True)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert term(up)["switch"].all() and not term(down)["switch"].any()
        assert term(init)["switch"].all()  # an episode's first step still always switches
        between = term(step_td(64, estimate=(0.2, 0.0), prev=(0.0, 0.0), decision=False))
        assert not between["switch"].any()
    # training keeps sampling from beta: both outcomes appear over 64 draws of 0.55
    torch.manual_seed(0)
    sampled = term(step_td(64, estimate=(0.2, 0.0), prev=(0.0, 0.0)))["switch"]
    assert 0 < int(sampled.sum()) < 64
    # "sample" (the default) samples in evaluation too
    default = HASTermination(critic=linear_critic(GAP_CRITIC_W), eta=0.0, total_steps=100)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert 0 < int(default(step_td(64, estimate=(0.2, 0.0), prev=(0.0, 0.0)))["switch"].sum()) < 64
    with pytest.raises(ValueError, match="eval_switch"):
        HASTermination(critic=linear_critic(GAP_CRITIC_W), eval_switch="max", total_steps=100)


def test_beta_eta_is_eq4_clamped_with_the_incentive():
    from torchrl_has.modules import beta_eta

    q_plus, q_prev = torch.tensor([1.0, 0.0, -2.0]), torch.tensor([0.0, 0.0, 0.0])
    beta = switch_probability(q_plus, q_prev, 2.0)
    assert torch.equal(beta_eta(q_plus, q_prev, 2.0), beta)
    assert torch.equal(beta_eta(q_plus, q_prev, 2.0, incentive=0.6), (beta + 0.6).clamp(0, 1))
    assert torch.equal(beta_eta(q_plus, q_prev, 2.0, incentive=-0.6), (beta - 0.6).clamp(0, 1))


def test_each_equation_has_one_implementation():
    """Eq. 8's clamp, the gap-scaled temperature and Eq. 6's V(s') are written once."""
    import inspect

    from torchrl_has.modules import termination
    from torchrl_has.objectives import fast, high_level

    sources = {m.__name__: inspect.getsource(m) for m in (termination, high_level, fast)}
    everything = "".join(sources.values())
    assert everything.count(".clamp(0.0, 1.0)") == 1
    assert everything.count("temperature * gap_scale.value()") == 1
    assert everything.count("(1 - beta) * q_prev + beta * (q_plus") == 1
