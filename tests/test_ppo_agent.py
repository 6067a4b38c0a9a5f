"""Flat PPO, MOC's control, on the PointMass toy: its storage and updates, behaviour
log-probabilities that match the acting policy, the exact resume of a half-filled batch,
and a run through the trainer."""

from __future__ import annotations

import copy

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives.value.functional import generalized_advantage_estimate

from torchrl_has.agents.moc import MOCConfig
from torchrl_has.agents.ppo import LOG_PROB, PPOAgent
from torchrl_has.envs import make_env

TINY = dict(horizon=40, epochs=2, minibatch_size=8)


def _agent(env, **overrides):
    return PPOAgent(MOCConfig(**{**TINY, **overrides}), obs_dim=4, action_spec=env.full_action_spec["action"],
                    hidden=(16,))


def _rollout(env, agent, steps=20):
    # as a collector does: without gradient
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        return env.rollout(steps, agent.policy, break_when_any_done=False)


def test_learns_once_a_horizon_is_stored_and_updates_both_networks():
    env = make_env("PointMass", seed=0)
    agent = _agent(env)
    before = copy.deepcopy(agent.state_dict())
    batch = _rollout(env, agent)
    agent.observe(batch)
    assert agent.learn_on_policy(batch) == {"ppo": (0, {})} and agent.stored_steps == 20
    batch = _rollout(env, agent)
    agent.observe(batch)
    (n, metrics), = agent.learn_on_policy(batch).values()
    assert n == 2 * (40 // 8) and agent.stored_steps == 0
    assert {"loss_objective", "loss_critic", "clip_fraction", "kl_approx"} <= set(metrics)
    after = agent.state_dict()
    for prefix in ("gaussian.", "value."):
        assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith(prefix)), prefix


def test_the_batch_holds_the_acting_policys_log_probs_and_gae_cut_at_the_rollouts_end():
    env = make_env("PointMass", seed=0)
    agent = _agent(env, normalize_advantage=False)
    rollout = _rollout(env, agent, steps=45)  # one 30-step episode, then 15 steps cut by the rollout's end
    batch = agent.prepare(rollout.unsqueeze(0))
    # the behaviour log-probabilities are the collecting policy's (networks and input
    # statistics unchanged; in training the statistics update first, and the ratio is taken
    # against the policy with the new ones, as MOC's)
    torch.testing.assert_close(batch[LOG_PROB], rollout[LOG_PROB])
    # and the first minibatch step is at ratio 1: nothing clipped
    assert agent.loss(batch[:8])["clip_fraction"].item() == 0.0
    # GAE by hand: V from the value network, no bootstrap past a termination, the last step cut
    td = agent.obs_norm(rollout.clone())
    with torch.no_grad():
        value = agent.value.module(td["observation_norm"])
        next_value = agent.value.module(td["next", "observation_norm"])
    done = td["next", "done"].clone()
    done[-1] = True
    adv, target = generalized_advantage_estimate(
        agent.config.gamma, agent.config.gae_lambda, value, next_value, td["next", "reward"],
        done=done, terminated=td["next", "terminated"])
    torch.testing.assert_close(batch["advantage"], adv)
    torch.testing.assert_close(batch["value_target"], target)


def test_resume_from_builder_state_equals_the_uninterrupted_update():
    env = make_env("PointMass", seed=0)
    torch.manual_seed(0)
    agent = _agent(env)
    first, second = _rollout(env, agent), _rollout(env, agent)
    agent.observe(first)
    agent.learn_on_policy(first)
    resumed = _agent(env)
    resumed.load_state_dict(agent.state_dict())
    resumed.load_builder_state(agent.builder_state())
    results = []
    for a in (agent, resumed):
        torch.manual_seed(1)
        a.observe(second)
        results.append(a.learn_on_policy(second))
    assert results[0] == results[1] and results[0]["ppo"][0] > 0
    for k, v in agent.state_dict().items():
        torch.testing.assert_close(resumed.state_dict()[k], v, msg=k)
