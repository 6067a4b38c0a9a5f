"""MOCAgent on the PointMass toy: its acting policy, the on-policy storage and updates,
the exact resume of a half-filled PPO batch, and the settings it refuses by name."""

from __future__ import annotations

import copy

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_has.envs import make_env
from torchrl_has.agents.moc import MOCAgent, MOCConfig
from torchrl_has.settings import ConfigError
from torchrl_has.transforms import OptionScheduler

TINY = dict(num_options=2, horizon=40, epochs=2, minibatch_size=8)


def _env(num_envs: int = 1):
    env = make_env("PointMass", seed=0, num_envs=num_envs)
    env.append_transform(OptionScheduler(2, k=1, discrete=True))
    return env


def _agent(env, **overrides):
    cfg = MOCConfig(**{**TINY, **overrides})
    return MOCAgent(cfg, obs_dim=4, state_dim=2, action_spec=env.full_action_spec["action"], hidden=(16,))


def _rollout(env, agent, steps=20):
    with set_exploration_type(ExplorationType.RANDOM):
        return env.rollout(steps, agent.policy, break_when_any_done=False)


def test_policy_acts_with_one_hot_options_carried_by_the_scheduler():
    env = _env()
    agent = _agent(env)
    td = _rollout(env, agent, 40)
    option = td["option"]
    assert option.shape == (40, 2) and (option.sum(-1) == 1).all()
    assert ((td["action"] >= -1) & (td["action"] <= 1)).all()
    # the option of a step is the next step's o-, and an episode's first step always draws
    torch.testing.assert_close(td["next", "prev_option"], option)
    first = td["is_init"].squeeze(-1)
    assert first[0] and (td["beta"][first] == 1).all()
    # a kept option (no switch) is o-
    kept = ~td["switch"].squeeze(-1)
    torch.testing.assert_close(option[kept], td["prev_option"][kept])


def test_learns_once_a_horizon_is_stored_and_updates_every_network():
    env = _env()
    agent = _agent(env)
    before = copy.deepcopy(agent.state_dict())
    batch = _rollout(env, agent)
    agent.observe(batch)
    assert agent.learn_on_policy(batch) == {"moc": (0, {})}
    assert agent.stored_steps == 20
    batch = _rollout(env, agent)
    agent.observe(batch)
    (n, metrics), = agent.learn_on_policy(batch).values()
    # 2 options x 2 epochs x (40 // 8) minibatches, then the termination and pi_Omega steps
    assert n == 2 * 2 * 5 + 2
    assert agent.stored_steps == 0
    assert {"loss_objective", "loss_critic", "loss_termination", "loss_option_policy", "eta"} <= set(metrics)
    # each option's ratios, before its steps and after them
    for o in range(2):
        assert {f"option{o}/clip_fraction_at_start", f"option{o}/policy_clip_fraction_weighted_at_end",
                f"option{o}/correction_abs", f"option{o}/weight"} <= set(metrics)
    # option 0 steps first: before them its policy is the one that collected the data
    assert metrics["option0/policy_clip_fraction_weighted_at_start"] == 0.0
    after = agent.state_dict()
    for prefix in ("gaussians.", "q_critic.", "termination_network.", "option_policy."):
        changed = [k for k in before if k.startswith(prefix) and not torch.equal(before[k], after[k])]
        assert changed, f"no parameter of {prefix} changed"


def test_batched_envs_are_stored_as_rows():
    env = _env(num_envs=2)
    agent = _agent(env)
    batch = _rollout(env, agent, 10)  # [2, 10]: 20 steps
    assert agent.learn_on_policy(batch) == {"moc": (0, {})}
    (n, _), = agent.learn_on_policy(_rollout(env, agent, 10)).values()
    assert n == 2 * 2 * 5 + 2


def test_every_option_is_weighted_by_hand_on_a_rollout():
    # eta = 1 (a Bernoulli(1) draw is 1): w_t(o) = beta(s_t, o-) pi_Omega(o|s_t) + (1 - beta) 1[o = o-],
    # beta = 1 at a start
    env = _env()
    agent = _agent(env, eta=1.0)
    batch = _rollout(env, agent, 40)
    agent.observe(batch)
    prepared, eta = agent.prepare(batch.unsqueeze(0))
    assert eta == 1.0
    obs = prepared["observation_norm"]
    from torchrl_has.modules.moc import all_option_probs, all_terminations
    with torch.no_grad():
        probs = all_option_probs(agent.option_policy, obs)
        betas = all_terminations(agent.termination_network, obs, 2)
    prev, init = batch["prev_option"], batch["is_init"]
    beta = torch.where(init, 1.0, (betas * prev).sum(-1, keepdim=True))
    torch.testing.assert_close(prepared["option_weight"], beta * probs + (1 - beta) * prev)
    # the terminations' weights: w_{t-1}, zero at an episode's start
    w = prepared["option_weight"]
    expected_prev = torch.cat([prev[:1], w[:-1]])
    expected_prev = torch.where(init, 0.0, expected_prev)
    torch.testing.assert_close(prepared["prev_option_weight"], expected_prev)


def test_resume_from_builder_state_equals_the_uninterrupted_update():
    env = _env()
    agent = _agent(env)
    first, second = _rollout(env, agent), _rollout(env, agent)
    agent.observe(first)
    agent.learn_on_policy(first)
    # a copy made from the saved state (networks, norms, optimisers, the half-filled batch)
    state, opt, builder = agent.state_dict(), agent.optimizer_state_dict(), agent.builder_state()
    resumed = _agent(env)
    resumed.load_state_dict(state)
    resumed.load_optimizer_state_dict(opt)
    resumed.load_builder_state(builder)
    results = []
    for a in (agent, resumed):
        torch.manual_seed(1)
        a.observe(second)
        results.append(a.learn_on_policy(second))
    assert results[0] == results[1] and results[0]["moc"][0] > 0
    for k, v in agent.state_dict().items():
        torch.testing.assert_close(resumed.state_dict()[k], v, msg=k)


@pytest.mark.parametrize("field, value", [
    ("num_options", 0), ("num_options", 1), ("horizon", 0), ("epochs", 1.5), ("minibatch_size", 100), ("eta", 1.5),
    ("clip_epsilon", 0.0), ("lr", 0.0), ("gamma", 1.5), ("gae_lambda", -0.1),
    ("option_entropy_coeff", -1.0), ("normalize_advantage", "yes"),
])
def test_bad_settings_raise_a_config_error_naming_the_field(field, value):
    with pytest.raises(ConfigError) as err:
        MOCConfig(**{**TINY, field: value}).validate()
    assert err.value.field == field


def test_a_new_collector_trajectory_cuts_the_trace():
    # multi_async collectors hand batches of different workers in turn: a change of the
    # collector's trajectory id is a cut (bootstrap with U, no w_{t-1} from the other row)
    env = _env()
    agent = _agent(env, eta=1.0)
    batch = _rollout(env, agent, 12)
    batch["next", "done"].zero_()
    batch["next", "terminated"].zero_()
    batch["is_init"][1:] = False
    batch["collector", "traj_ids"] = torch.tensor([0] * 6 + [1] * 6)
    prepared, _ = agent.prepare(batch.unsqueeze(0))
    torch.testing.assert_close(prepared["prev_option_weight"][6], batch["prev_option"][6])
    torch.testing.assert_close(prepared["prev_option_weight"][5], prepared["option_weight"][4])
