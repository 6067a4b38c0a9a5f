"""Anchored skills: the option's origin carried by the env, the displacement since it, and
the discriminator, low level and agent that read them."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_has import _keys
from torchrl_has.agents.has import HASConfig
from torchrl_has.envs import make_env
from torchrl_has.modules import OptionDiscriminator, OptionDisplacement, active_origin, option_starts
from torchrl_has.train import make_agent, make_has_env
from torchrl_has.transforms import OptionScheduler
from torchrl_has.agents.has import DiscriminatorConfig
from torchrl_has.config import NetworkConfig
from torchrl_has.agents.has import SchedulerConfig
from torchrl_has.settings import replace_settings


def _anchored_rollout(steps=60, num_envs=3, seed=0, task="PointMass", **scheduler):
    config = HASConfig(scheduler=SchedulerConfig(option_dim=2, k=3, **scheduler),
                       discriminator=DiscriminatorConfig(input="displacement"), network=NetworkConfig(hidden=(16,)))
    env = make_has_env(task, config, seed=seed, num_envs=num_envs)
    agent = make_agent(env, config)
    torch.manual_seed(seed)
    return agent, env.rollout(steps, agent.policy, break_when_any_done=False)


def _origins_by_hand(td):
    """The state at the first step of each step's active option, walked step by step."""
    state, option, init = td[_keys.STATE], td[_keys.OPTION], td[_keys.IS_INIT].squeeze(-1)
    origin = torch.empty_like(state)
    for b in range(td.shape[0]):
        for t in range(td.shape[1]):
            starts = init[b, t] or t == 0 or not torch.equal(option[b, t], option[b, t - 1])
            origin[b, t] = state[b, t] if starts else origin[b, t - 1]
    return origin


# --- the math ------------------------------------------------------------------------------
def test_option_starts_where_the_option_changes_or_the_episode_begins():
    option = torch.tensor([[0.1, 0.2], [0.1, 0.2], [0.3, 0.2]])
    prev = torch.tensor([[0.1, 0.2], [0.1, 0.2], [0.1, 0.2]])
    init = torch.tensor([[False], [True], [False]])
    assert option_starts(option, prev, init).squeeze(-1).tolist() == [False, True, True]


def test_displacement_hand_values_at_the_root_and_in_next():
    td = TensorDict({
        _keys.STATE: torch.tensor([[1.0, 2.0], [1.0, 2.0], [4.0, 0.0]]),
        _keys.OPTION_ORIGIN: torch.tensor([[0.5, 0.5], [0.5, 0.5], [1.0, 1.0]]),
        _keys.OPTION: torch.tensor([[0.1], [0.2], [0.1]]),
        _keys.PREV_OPTION: torch.tensor([[0.1], [0.3], [0.1]]),
        _keys.IS_INIT: torch.tensor([[False], [False], [True]]),
        "next": {_keys.STATE: torch.tensor([[2.0, 2.0], [1.5, 2.5], [4.0, -1.0]])},
    }, [3])
    OptionDisplacement()(td)
    # row 0 keeps its option (origin carried), row 1 switches, row 2 begins an episode
    torch.testing.assert_close(td[_keys.OPTION_DISPLACEMENT], torch.tensor([[0.5, 1.5], [0.0, 0.0], [0.0, 0.0]]))
    torch.testing.assert_close(td["next", _keys.OPTION_DISPLACEMENT],
                               torch.tensor([[1.5, 1.5], [0.5, 0.5], [0.0, -1.0]]))


def test_displacement_names_the_missing_origin_and_renames_keys():
    td = TensorDict({_keys.STATE: torch.zeros(1, 2), _keys.OPTION: torch.zeros(1, 1),
                     _keys.PREV_OPTION: torch.zeros(1, 1), _keys.IS_INIT: torch.ones(1, 1, dtype=torch.bool)}, [1])
    with pytest.raises(KeyError, match="origin_key"):
        OptionDisplacement()(td)
    td["o0"] = torch.zeros(1, 2)
    out = OptionDisplacement().set_keys(origin="o0", displacement="d")(td)
    assert "d" in out.keys()
    with pytest.raises(ValueError, match="not a key"):
        OptionDisplacement().set_keys(bogus="x")


def test_displacement_discriminator_reads_next_state_minus_the_options_origin():
    disc = OptionDiscriminator(2, 1, input_form="displacement", hidden=(8,))
    assert set(disc.in_keys) == {("next", "state"), "state", "option", "option_origin", "prev_option", "is_init"}
    td = TensorDict({
        _keys.STATE: torch.tensor([[1.0, 2.0], [1.0, 2.0]]),
        _keys.OPTION_ORIGIN: torch.tensor([[0.5, 0.5], [0.5, 0.5]]),
        _keys.OPTION: torch.tensor([[0.1], [0.2]]), _keys.PREV_OPTION: torch.tensor([[0.1], [0.3]]),
        _keys.IS_INIT: torch.zeros(2, 1, dtype=torch.bool),
        "next": {_keys.STATE: torch.tensor([[2.0, 2.0], [1.5, 2.5]])},
    }, [2])
    torch.testing.assert_close(disc.features(td), torch.tensor([[1.5, 1.5], [0.5, 0.5]]))
    # the kept option's reward depends on where it started, not only on the last step
    moved = td.clone()
    moved[_keys.OPTION_ORIGIN] = moved[_keys.OPTION_ORIGIN] + 1.0
    assert not torch.allclose(disc.log_prob(moved)[0], disc.log_prob(td)[0])
    torch.testing.assert_close(disc.log_prob(moved)[1], disc.log_prob(td)[1])  # row 1 switched


# --- the env carries the origin ------------------------------------------------------------
def test_scheduler_with_origin_passes_the_spec_checks():
    env = make_env("PointMass", seed=0, num_envs=2)
    env.append_transform(OptionScheduler(2, 3, origin_key="state"))
    check_env_specs(env)
    assert env.observation_spec[_keys.OPTION_ORIGIN].shape == env.observation_spec[_keys.STATE].shape
    fetch = make_env("FetchReach", seed=0)
    fetch.append_transform(OptionScheduler(3, 3, origin_key="state"))
    check_env_specs(fetch)
    plain = make_env("PointMass", seed=0)
    plain.append_transform(OptionScheduler(2, 3))
    assert _keys.OPTION_ORIGIN not in plain.observation_spec.keys()


def test_scheduler_refuses_an_origin_key_the_env_does_not_have():
    env = make_env("PointMass", seed=0)
    with pytest.raises(KeyError, match="not an observation"):
        env.append_transform(OptionScheduler(2, 3, origin_key="bogus"))
        env.observation_spec  # noqa: B018 (the specs are built lazily)


def test_the_rollout_carries_each_options_origin_and_displacement():
    agent, td = _anchored_rollout(steps=60, num_envs=3)
    origin = _origins_by_hand(td)
    init = td[_keys.IS_INIT].squeeze(-1)
    # the carried origin is the previous option's; at a start the active one begins here
    carried = td[_keys.OPTION_ORIGIN]
    keep = ~option_starts(td[_keys.OPTION], td[_keys.PREV_OPTION], td[_keys.IS_INIT]).squeeze(-1)
    assert keep.any() and (~keep).any()
    torch.testing.assert_close(carried[keep], origin[keep], rtol=0, atol=0)
    torch.testing.assert_close(td["next", _keys.OPTION_ORIGIN], origin, rtol=0, atol=0)
    torch.testing.assert_close(td[_keys.OPTION_DISPLACEMENT], td[_keys.STATE] - origin, rtol=0, atol=0)
    assert (td[_keys.OPTION_DISPLACEMENT][~keep] == 0).all()
    assert init.sum() > 3  # several episodes (PointMass episodes are short), resets included
    # the low level reads the standardised displacement
    assert _keys.OPTION_DISPLACEMENT_NORM in agent.intra_policy.in_keys
    assert _keys.OPTION_DISPLACEMENT_NORM in agent.low_loss.qvalue_network.in_keys


def test_partial_reset_restarts_that_envs_origin_alone():
    env = make_env("PointMass", seed=0, num_envs=3)
    env.append_transform(OptionScheduler(2, 3, origin_key="state"))
    td = env.reset()
    torch.testing.assert_close(td[_keys.OPTION_ORIGIN], td[_keys.STATE])
    for _ in range(4):
        td = env.step(env.rand_action(td))["next"].clone()
    before = td.clone()
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    after = env.reset(td)
    torch.testing.assert_close(after[_keys.OPTION_ORIGIN][[0, 2]], before[_keys.OPTION_ORIGIN][[0, 2]])
    torch.testing.assert_close(after[_keys.OPTION_ORIGIN][1], after[_keys.STATE][1])


# --- learning from the collected transitions -----------------------------------------------
def test_low_level_transitions_give_the_displacement_of_the_same_option_at_the_next_state():
    agent, td = _anchored_rollout(steps=30, num_envs=2)
    low = agent.transitions(td)["low"]
    sampled = low.select(*[k for k in agent.sample_keys()["low"] if k in low.keys(True)])
    agent.displacement(sampled)
    origin = active_origin(low[_keys.STATE], low[_keys.OPTION_ORIGIN], low[_keys.OPTION],
                           low[_keys.PREV_OPTION], low[_keys.IS_INIT])
    torch.testing.assert_close(sampled["next", _keys.OPTION_DISPLACEMENT], low["next", _keys.STATE] - origin)
    # where the low level bootstraps (same option next step) that is the next step's displacement
    torch.testing.assert_close(low["next", _keys.OPTION_ORIGIN], origin, rtol=0, atol=0)
    before = [p.clone() for p in agent.intra_policy.parameters()]
    out = agent.update_low(sampled)
    assert torch.isfinite(torch.tensor(out["loss_qvalue"]))
    assert any((p - b).abs().max() > 0 for p, b in zip(agent.intra_policy.parameters(), before))


def test_displacement_statistics_come_from_the_collected_steps():
    agent, td = _anchored_rollout(steps=30, num_envs=2)
    agent.observe(td)
    disp = (td[_keys.STATE] - _origins_by_hand(td)).reshape(-1, td[_keys.STATE].shape[-1])
    torch.testing.assert_close(agent.displacement_norm.norm.mean, disp.mean(0))


# --- the high level: the value of keeping an anchored option depends on how far it went ----
def test_the_high_level_critic_reads_the_displacement_and_the_switch_scores_o_minus_kept():
    agent, td = _anchored_rollout(steps=45, num_envs=2, eta=0.0)
    critic = agent.high_loss.qvalue_network
    assert _keys.OPTION_DISPLACEMENT_NORM in critic.in_keys
    assert agent.high_loss.context_key == _keys.OPTION_DISPLACEMENT_NORM
    assert agent.termination.context_key == _keys.OPTION_DISPLACEMENT_NORM
    # what o- has gone, were it kept: the state minus the origin the env carried
    torch.testing.assert_close(td[_keys.PREV_OPTION_DISPLACEMENT], td[_keys.STATE] - td[_keys.OPTION_ORIGIN])
    decided = (td[_keys.IS_DECISION] & ~td[_keys.IS_INIT]).squeeze(-1)
    rows = td[decided]
    assert rows.numel() > 5
    kept = agent.displacement_norm.norm(rows[_keys.PREV_OPTION_DISPLACEMENT])
    obs = rows[_keys.OBSERVATION_NORM]
    with torch.no_grad():
        q_plus = agent.termination.q_value(obs, rows[_keys.OPTION_ESTIMATE], torch.zeros_like(kept))
        q_prev = agent.termination.q_value(obs, rows[_keys.PREV_OPTION], kept)
    beta = torch.sigmoid((q_plus - q_prev) / agent.termination.beta_temperature())
    torch.testing.assert_close(rows[_keys.BETA], beta, atol=1e-5, rtol=1e-5)
    # the kept option's displacement matters: scored as new, Q(s, o-) differs
    with torch.no_grad():
        as_new = agent.termination.q_value(obs, rows[_keys.PREV_OPTION], torch.zeros_like(kept))
    assert (as_new - q_prev).abs().max() > 1e-4
    # one set of statistics for both displacements, uncentred (a new option's 0 stays 0)
    assert agent.prev_displacement_norm.norm is agent.displacement_norm.norm
    assert (agent.displacement_norm.norm(torch.zeros(1, kept.shape[-1])) == 0).all()


def test_high_level_transitions_carry_the_kept_displacement_at_the_next_decision():
    agent, td = _anchored_rollout(steps=45, num_envs=2)
    high = agent.transitions(td)["high"]
    sampled = high.select(*[k for k in agent.sample_keys()["high"] if k in high.keys(True)])
    out = agent.update_high(sampled.clone())
    assert all(k in out for k in ("loss_actor", "loss_qvalue"))
    agent.displacement(sampled)
    origin = active_origin(high[_keys.STATE], high[_keys.OPTION_ORIGIN], high[_keys.OPTION],
                           high[_keys.PREV_OPTION], high[_keys.IS_INIT])
    # at s' (the segment's end) o_t, kept, has gone s' - its origin: what the env carries there
    torch.testing.assert_close(sampled["next", _keys.OPTION_DISPLACEMENT], high["next", _keys.STATE] - origin)
    torch.testing.assert_close(high["next", _keys.OPTION_ORIGIN], origin, rtol=0, atol=0)


def test_anchored_skills_need_continuous_options():
    from torchrl_has.settings import ConfigError

    with pytest.raises(ConfigError, match="discriminator.input"):
        replace_settings(HASConfig(), {"scheduler.option_dim": 3, "scheduler.discrete": True, "scheduler.termination": "learned", "discriminator.input": "displacement"}).validate()
