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


def _agent_and_rollout(algorithm: str, steps: int = 0, **overrides):
    """An agent on the toy with ``overrides``, and a reset (``steps`` 0) or a rollout of its env."""
    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": algorithm, "network.hidden": (8,),
                                           **overrides})
    env = make_train_env(cfg, seed=0, num_envs=1)
    try:
        td = env.reset() if steps == 0 else env.rollout(steps, break_when_any_done=False)
        return cfg, make_agent(env, cfg), td
    finally:
        env.close()


@pytest.mark.parametrize("algorithm", ["sac", "has"])
@pytest.mark.parametrize("observation_norm", [True, False])
def test_the_networks_read_the_raw_observation_when_the_norm_is_off(algorithm, observation_norm):
    import torch
    from tensordict import TensorDict

    from torchrl_has import _keys

    _, agent, td = _agent_and_rollout(algorithm, **{"network.observation_norm": observation_norm})
    # HAS's goal-free skills read the state through a norm of their own
    pairs, norms = [(_keys.OBSERVATION, _keys.OBSERVATION_NORM)], [agent.obs_norm]
    if algorithm == "has":
        pairs.append((_keys.STATE, _keys.STATE_NORM))
        norms = agent._norms()
        assert len(norms) == 2
    raw = {key: 4.0 * td.get(key) + 3.0 for key, _ in pairs}
    stats = TensorDict({key: torch.randn(64, v.shape[-1]) for key, v in raw.items()}, [64])
    for norm in norms:  # observe()'s statistics, without HAS's displacement inputs
        norm.update(stats)
    normed = agent.normalize(TensorDict(raw, td.batch_size)) if algorithm == "has" else agent.policy(
        TensorDict(raw, td.batch_size))
    for key, out in pairs:
        if observation_norm:
            assert not torch.allclose(normed.get(out), raw[key]), key
        else:
            torch.testing.assert_close(normed.get(out), raw[key], msg=key)


@pytest.mark.parametrize(("algorithm", "buffer"), [("sac", "sac"), ("has", "high")])
def test_the_reward_scale_reaches_the_env_and_the_relabelling(algorithm, buffer):
    import torch

    from torchrl_has import _keys
    from torchrl_has.train.factories import make_buffer

    cfg, agent, rollout = _agent_and_rollout(algorithm, 20, **{"env.reward_scale": 1.0, "her.enabled": True})
    rewards = rollout.get(("next", _keys.REWARD))
    assert set(rewards.unique().tolist()) <= {-1.0, 0.0} and (rewards == -1.0).any()
    assert make_buffer(cfg, agent, buffer).goal_reward.reward_scale == 1.0
    assert torch.equal(make_buffer(TrainConfig(algorithm=algorithm, her=cfg.her), agent, buffer).goal_reward(
        torch.zeros(1, 2), torch.ones(2)), torch.tensor([[-0.1]]))


def test_has_takes_the_critic_loss_in_both_levels():
    _, agent, _ = _agent_and_rollout("has", **{"optim.critic_loss": "l2"})
    assert agent.high_loss.loss_function == agent.low_loss.loss_function == "l2"
    _, agent, _ = _agent_and_rollout("has")
    assert agent.high_loss.loss_function == agent.low_loss.loss_function == "smooth_l1"


@pytest.mark.parametrize("name", ["hiro", "moc", "ppo", "adinfo"])
@pytest.mark.parametrize("override", [{"env.reward_scale": 1.0}, {"optim.critic_loss": "l2"},
                                      {"network.observation_norm": False}])
def test_the_other_algorithms_refuse_the_conventions_settings(name, override):
    from torchrl_has.agents import algorithm
    from torchrl_has.settings import ConfigError

    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": name, **override})
    with pytest.raises(ConfigError, match=next(iter(override))):
        algorithm(name).validate(cfg)
