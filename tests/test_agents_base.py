"""The agent contract: every registered algorithm builds an agent the training loop can drive."""

from __future__ import annotations

import inspect

import pytest

import torchrl_has.train as train_module
from torchrl_has.agents import ALGORITHMS, Agent
from torchrl_has.train import TrainConfig, make_agent, make_train_env
from torchrl_has.settings import replace_settings


def test_every_algorithm_is_registered_under_its_name():
    assert list(ALGORITHMS) == ["has", "sac", "hiro", "moc", "ppo", "adinfo"]
    assert all(entry.name == name for name, entry in ALGORITHMS.items())


@pytest.mark.parametrize("name", ["has", "sac", "hiro", "moc", "ppo", "adinfo"])
def test_each_agent_keeps_the_contract(name):
    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": name, "network.hidden": (8,)})
    env = make_train_env(cfg, seed=0, num_envs=1)
    try:
        agent = make_agent(env, cfg)
    finally:
        env.close()
    assert isinstance(agent, Agent)
    for buffer in set(agent.learners().values()):
        assert agent.buffer_capacity(buffer, cfg.replay_buffer.size, cfg.replay_buffer.batch_size) >= cfg.replay_buffer.batch_size
    assert isinstance(agent.step_metrics(), dict)


def test_the_trainer_names_no_algorithm():
    from torchrl_has.train import config, factories, state, trainer

    source = "".join(inspect.getsource(m) for m in (train_module, config, factories, state, trainer))
    assert "algorithm ==" not in source and "algorithm !=" not in source
    assert "getattr(self.agent" not in source


def test_every_registered_section_has_its_slot_in_the_run_settings():
    import dataclasses
    import typing

    from torchrl_has.agents import ALGORITHMS

    hints = typing.get_type_hints(TrainConfig)
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    for entry in ALGORITHMS.values():
        for name, cls in entry.sections.items():
            assert name in fields and hints[name] == cls | None, (entry.name, name)
            assert getattr(TrainConfig(algorithm=entry.name), name) == cls()


@pytest.mark.parametrize("observation_norm", [True, False])
def test_flat_sac_reads_the_raw_observation_when_its_norm_is_off(observation_norm):
    import torch
    from tensordict import TensorDict

    from torchrl_has import _keys

    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": "sac", "network.hidden": (8,),
                                           "network.observation_norm": observation_norm})
    env = make_train_env(cfg, seed=0, num_envs=1)
    try:
        agent = make_agent(env, cfg)
        obs = env.reset().get(_keys.OBSERVATION)
    finally:
        env.close()
    batch = TensorDict({_keys.OBSERVATION: 4.0 * obs + 3.0}, obs.shape[:-1])
    agent.observe(TensorDict({_keys.OBSERVATION: torch.randn(64, obs.shape[-1])}, [64]))
    net_input = agent.policy(batch).get(_keys.OBSERVATION_NORM)
    if observation_norm:
        assert not torch.allclose(net_input, batch.get(_keys.OBSERVATION))
    else:
        torch.testing.assert_close(net_input, batch.get(_keys.OBSERVATION))


def test_flat_sacs_reward_scale_reaches_its_env_and_its_relabelling():
    import torch

    from torchrl_has import _keys
    from torchrl_has.train.factories import make_buffer

    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": "sac", "network.hidden": (8,),
                                           "env.reward_scale": 1.0, "her.enabled": True})
    env = make_train_env(cfg, seed=0, num_envs=1)
    try:
        rewards = env.rollout(20, break_when_any_done=False).get(("next", _keys.REWARD))
        agent = make_agent(env, cfg)
    finally:
        env.close()
    assert set(rewards.unique().tolist()) <= {-1.0, 0.0} and (rewards == -1.0).any()
    assert make_buffer(cfg, agent, "sac").goal_reward.reward_scale == 1.0
    assert torch.equal(make_buffer(TrainConfig(algorithm="sac", her=cfg.her), agent, "sac").goal_reward(
        torch.zeros(1, 2), torch.ones(2)), torch.tensor([[-0.1]]))


@pytest.mark.parametrize("observation_norm", [True, False])
def test_has_networks_read_the_raw_observation_and_state_when_the_norm_is_off(observation_norm):
    import torch
    from tensordict import TensorDict

    from torchrl_has import _keys

    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": "has", "network.hidden": (8,),
                                           "network.observation_norm": observation_norm})
    env = make_train_env(cfg, seed=0, num_envs=1)
    try:
        agent = make_agent(env, cfg)
        td = env.reset()
    finally:
        env.close()
    raw = {key: 4.0 * td.get(key) + 3.0 for key in (_keys.OBSERVATION, _keys.STATE)}
    stats = TensorDict({key: torch.randn(64, v.shape[-1]) for key, v in raw.items()}, [64])
    for norm in agent._norms():  # observe()'s statistics, without its displacement's inputs
        norm.update(stats)
    assert len(agent._norms()) == 2  # the goal-free skills' state norm too
    normed = agent.normalize(TensorDict(raw, td.batch_size))
    for key, out in ((_keys.OBSERVATION, _keys.OBSERVATION_NORM), (_keys.STATE, _keys.STATE_NORM)):
        if observation_norm:
            assert not torch.allclose(normed.get(out), raw[key]), key
        else:
            torch.testing.assert_close(normed.get(out), raw[key], msg=key)


def test_has_takes_the_reward_scale_in_its_env_and_relabelling_and_the_critic_loss_in_both_levels():
    import torch

    from torchrl_has import _keys
    from torchrl_has.train.factories import make_buffer

    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": "has", "network.hidden": (8,),
                                           "env.reward_scale": 1.0, "her.enabled": True,
                                           "optim.critic_loss": "l2"})
    env = make_train_env(cfg, seed=0, num_envs=1)
    try:
        rewards = env.rollout(20, break_when_any_done=False).get(("next", _keys.REWARD))
        agent = make_agent(env, cfg)
    finally:
        env.close()
    assert set(rewards.unique().tolist()) <= {-1.0, 0.0} and (rewards == -1.0).any()
    assert make_buffer(cfg, agent, "high").goal_reward.reward_scale == 1.0
    assert agent.high_loss.loss_function == agent.low_loss.loss_function == "l2"


@pytest.mark.parametrize("name", ["hiro", "moc", "ppo", "adinfo"])
@pytest.mark.parametrize("override", [{"env.reward_scale": 1.0}, {"optim.critic_loss": "l2"},
                                      {"network.observation_norm": False}])
def test_the_other_algorithms_refuse_the_conventions_settings(name, override):
    from torchrl_has.agents import algorithm
    from torchrl_has.settings import ConfigError

    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": name, **override})
    with pytest.raises(ConfigError, match=next(iter(override))):
        algorithm(name).validate(cfg)
