"""Tests of torchrl_has.modules.intra_option: pi_o(a|s,o) and the critics of both levels."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_has.modules import make_critic, make_discrete_critic, make_intra_option_policy

OBS_DIM, OPT_DIM, ACT_DIM = 4, 3, 2
LOW = torch.tensor([-2.0, -1.0])
HIGH = torch.tensor([2.0, 0.5])


def spec():
    return Bounded(low=LOW, high=HIGH)


def td_in(n=64, seed=0, obs_scale=1.0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "observation_norm": torch.randn(n, OBS_DIM, generator=g) * obs_scale,
            "option": torch.rand(n, OPT_DIM, generator=g) * 2 - 1,
            "action": torch.rand(n, ACT_DIM, generator=g) * 2 - 1,
        },
        [n],
    )


@pytest.mark.parametrize("mode", [ExplorationType.RANDOM, ExplorationType.DETERMINISTIC])
def test_actions_within_spec_bounds(mode):
    torch.manual_seed(0)
    pi = make_intra_option_policy(OBS_DIM, OPT_DIM, spec(), hidden=(8,))
    td = td_in(512, obs_scale=10.0)
    del td["action"]
    with set_exploration_type(mode):
        out = pi(td)
    a = out["action"]
    assert a.shape == (512, ACT_DIM)
    assert torch.all(a >= LOW) and torch.all(a <= HIGH)
    assert torch.isfinite(out["action_log_prob"]).all()
    # the actions use the whole box, not [-1, 1]
    assert a[:, 0].max() > 1.0 and a[:, 0].min() < -1.0


def test_deterministic_action_is_scaled_tanh_of_loc():
    torch.manual_seed(0)
    pi = make_intra_option_policy(OBS_DIM, OPT_DIM, spec(), hidden=(8,))
    td = td_in(8)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = pi(td.clone())
    loc = out["loc"]
    expected = LOW + (HIGH - LOW) * (torch.tanh(loc) + 1) / 2
    torch.testing.assert_close(out["action"], expected, rtol=1e-4, atol=1e-5)


def test_action_depends_on_option():
    torch.manual_seed(0)
    pi = make_intra_option_policy(OBS_DIM, OPT_DIM, spec(), hidden=(16, 16))
    td = td_in(16)
    other = td.clone()
    other["option"] = -other["option"]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = pi(td.clone())["action"]
        a_same = pi(td.clone())["action"]
        b = pi(other)["action"]
    torch.testing.assert_close(a, a_same)
    assert (a - b).abs().max(-1).values.min() > 1e-6  # every row changes
    # the policy reads the concatenation (obs, option) in that order
    net = pi.module[0].module.net
    torch.testing.assert_close(
        pi.module[0](td.clone())["loc"], net(torch.cat([td["observation_norm"], td["option"]], -1)).chunk(2, -1)[0]
    )


def test_custom_keys_of_intra_option_policy():
    pi = make_intra_option_policy(
        OBS_DIM, OPT_DIM, spec(), hidden=(8,), obs_key="obs", option_key="o", action_key="act"
    )
    td = TensorDict({"obs": torch.randn(3, OBS_DIM), "o": torch.rand(3, OPT_DIM)}, [3])
    assert pi(td)["act"].shape == (3, ACT_DIM)


def _linear(module):
    (lin,) = [m for m in module.modules() if isinstance(m, nn.Linear)]
    return lin


def test_low_level_critic_closed_form_and_key():
    critic = make_critic(OBS_DIM, ACT_DIM, hidden=(), extra_keys=("option",), extra_dim=OPT_DIM)
    assert critic.in_keys == ["observation_norm", "action", "option"]
    assert critic.out_keys == ["state_action_value"]
    w = torch.arange(1.0, OBS_DIM + ACT_DIM + OPT_DIM + 1) / 10  # 0.1 ... 0.9
    lin = _linear(critic)
    with torch.no_grad():
        lin.weight.copy_(w.unsqueeze(0))
        lin.bias.fill_(-0.5)
    td = TensorDict(
        {"observation_norm": torch.tensor([[1.0, 0.0, -1.0, 2.0]]), "action": torch.tensor([[0.5, -0.5]]),
         "option": torch.tensor([[1.0, 1.0, -1.0]])},
        [1],
    )
    # 0.1 - 0.3 + 0.8 + 0.25 - 0.3 + 0.7 + 0.8 - 0.9 - 0.5
    assert critic(td)["state_action_value"].item() == pytest.approx(0.65, abs=1e-6)


def test_critic_shapes_with_hidden_layers():
    torch.manual_seed(0)
    critic = make_critic(OBS_DIM, ACT_DIM, hidden=(16, 16), extra_keys=("option",), extra_dim=OPT_DIM)
    out = critic(td_in(7))
    assert out["state_action_value"].shape == (7, 1)
    # batch of batches
    td = td_in(6).reshape(2, 3)
    assert critic(td)["state_action_value"].shape == (2, 3, 1)


def test_option_input_critic_reads_option():
    torch.manual_seed(0)
    critic = make_critic(OBS_DIM, OPT_DIM, hidden=(16, 16), input_key="option")
    assert critic.in_keys == ["observation_norm", "option"]
    assert critic.out_keys == ["state_action_value"]
    td = td_in(10)
    q = critic(td.clone())["state_action_value"]
    assert q.shape == (10, 1)
    # the action is not read; the option is
    other = td.clone()
    other["action"] = other["action"] + 3.0
    torch.testing.assert_close(critic(other)["state_action_value"], q)
    other["option"] = -other["option"]
    assert not torch.allclose(critic(other)["state_action_value"], q)


def test_discrete_critic():
    torch.manual_seed(0)
    n = 5
    critic = make_discrete_critic(OBS_DIM, n, hidden=(8,))
    assert critic.in_keys == ["observation_norm"]
    assert critic.out_keys == ["action_value"]
    out = critic(td_in(6))
    assert out["action_value"].shape == (6, n)
    lin = make_discrete_critic(OBS_DIM, 2, hidden=())
    with torch.no_grad():
        _linear(lin).weight.copy_(torch.tensor([[1.0, 0, 0, 0], [0, 0, 0, -2.0]]))
        _linear(lin).bias.copy_(torch.tensor([0.5, 0.0]))
    td = TensorDict({"observation_norm": torch.tensor([[2.0, 9.0, 9.0, 1.0]])}, [1])
    torch.testing.assert_close(lin(td)["action_value"], torch.tensor([[2.5, -2.0]]))


def test_bad_dims_raise():
    with pytest.raises(ValueError, match="obs_dim"):
        make_intra_option_policy(0, OPT_DIM, spec(), hidden=(8,))
    with pytest.raises(ValueError, match="option_dim"):
        make_intra_option_policy(OBS_DIM, 0, spec(), hidden=(8,))
    with pytest.raises(ValueError, match="obs_dim"):
        make_critic(0, ACT_DIM, hidden=(8,))
    with pytest.raises(ValueError, match="input_dim"):
        make_critic(OBS_DIM, 0, hidden=(8,))
    with pytest.raises(ValueError, match="num_options"):
        make_discrete_critic(OBS_DIM, 0, hidden=(8,))


def test_a_fixed_skill_scales_the_option_into_the_box_and_centres_the_rest():
    from torchrl_has.modules import FixedSkill

    box = Bounded(low=torch.tensor([-2.0, 0.0, -1.0]), high=torch.tensor([2.0, 1.0, 3.0]))
    skill = FixedSkill(2, box)
    option = torch.tensor([[1.0, -1.0], [0.5, 0.0], [-3.0, 2.0]])  # the last outside [-1, 1]
    action = skill(TensorDict({"option": option}, [3]))["action"]
    # centres (0, 0.5, 1), half-widths (2, 0.5); dims past n stay at the centre
    expected = torch.tensor([[2.0, 0.0, 1.0], [1.0, 0.5, 1.0], [-2.0, 1.0, 1.0]])
    torch.testing.assert_close(action, expected, rtol=0, atol=1e-6)
    assert skill.in_keys == ["option"] and skill.out_keys == ["action"]
    assert not list(skill.parameters())  # nothing to learn


def test_a_fixed_skill_refuses_an_option_larger_than_the_action():
    from torchrl_has.modules import FixedSkill

    with pytest.raises(ValueError, match="option_dim \\(3\\) must be at most the action's size \\(2\\)"):
        FixedSkill(3, spec())
