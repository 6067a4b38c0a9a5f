"""The OptionScheduler transform: state in the tensordict, decisions, partial resets, specs."""

from __future__ import annotations

import functools

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from torchrl_has.agents.has import HASConfig
from torchrl_has.envs import make_env
from torchrl_has.train import make_agent, make_has_env
from torchrl_has.transforms import OptionScheduler
from torchrl_has.config import NetworkConfig
from torchrl_has.agents.has import SchedulerConfig


def _pointmass(option_dim=3, k=3, **kw):
    env = make_env("PointMass", **kw)
    env.append_transform(OptionScheduler(option_dim, k))
    return env


def _pointmass_for_parallel(option_dim, k):
    return _pointmass(option_dim, k)


def test_check_env_specs_single_serial_parallel():
    check_env_specs(_pointmass(seed=0))
    check_env_specs(_pointmass(num_envs=3, seed=0))
    serial = SerialEnv(2, functools.partial(_pointmass_for_parallel, 3, 3))
    try:
        check_env_specs(serial)
    finally:
        serial.close()
    parallel = ParallelEnv(2, functools.partial(_pointmass_for_parallel, 3, 3))
    try:
        check_env_specs(parallel)
    finally:
        parallel.close()


def test_check_env_specs_fetch():
    env = make_env("FetchReach", seed=0)
    env.append_transform(OptionScheduler(6, 3))
    check_env_specs(env)


def test_option_is_an_action_entry():
    env = _pointmass(option_dim=4)
    assert env.full_action_spec["option"].shape[-1] == 4
    td = env.rand_action(env.reset())
    assert td["option"].abs().max() <= 1


def _has_rollout(termination="adaptive", k=3, steps=40, num_envs=4, seed=0, **scheduler):
    scheduler = SchedulerConfig(option_dim=3, k=k, termination=termination, **scheduler)
    config = HASConfig(scheduler=scheduler, network=NetworkConfig(hidden=(16,)))
    env = make_has_env("PointMass", config, seed=seed, num_envs=num_envs)
    agent = make_agent(env, config)
    torch.manual_seed(seed)
    return env.rollout(steps, agent.policy, break_when_any_done=False)


def test_decisions_every_k_steps_from_episode_start():
    td = _has_rollout(k=3)
    step = td["step_count"].squeeze(-1)
    assert torch.equal(td["is_decision"].squeeze(-1), step % 3 == 0)
    assert torch.equal(td["steps_since_decision"].squeeze(-1), step % 3)


def test_option_held_between_decisions_and_switch_only_at_decisions():
    # no incentive: at the first training step the default one (+1 x eta = 1) makes beta_eta 1
    td = _has_rollout(k=3, eta=0.0)
    decision = td["is_decision"].squeeze(-1)
    switch = td["switch"].squeeze(-1)
    assert not switch[~decision].any()
    # between decisions the activated option is the previous one, bit for bit
    assert torch.equal(td["option"][~decision], td["prev_option"][~decision])
    # the env carries this step's option as the next step's previous option
    assert torch.equal(td["next", "prev_option"], td["option"])
    # adaptive scheduling keeps at some decisions and switches at others
    inner = decision & ~td["is_init"].squeeze(-1)
    assert switch[inner].any() and not switch[inner].all()


def test_first_step_of_every_episode_switches():
    td = _has_rollout(k=3, steps=80)
    init = td["is_init"].squeeze(-1)
    assert init[:, 0].all() and init[:, 1:].any()  # PointMass episodes end at various steps
    assert td["switch"].squeeze(-1)[init].all()
    assert torch.equal(td["option"][init], td["option_estimate"][init])
    assert (td["prev_option"][init] == 0).all()
    assert (td["option_length"].squeeze(-1)[init] == 0).all()


def test_static_mode_always_switches_at_decisions():
    td = _has_rollout(termination="always", k=3)
    decision = td["is_decision"].squeeze(-1)
    assert td["switch"].squeeze(-1)[decision].all()
    assert not td["switch"].squeeze(-1)[~decision].any()
    # option runs are exactly k long, except where an episode cut one short
    length = td["next", "option_length"].squeeze(-1)
    assert length.max() == 3


def test_k1_decides_every_step():
    td = _has_rollout(k=1)
    assert td["is_decision"].all()
    assert (td["steps_since_decision"] == 0).all()


def test_segment_reward_sums_env_rewards_since_last_decision():
    td = _has_rollout(k=3, steps=60)
    reward = td["next", "reward"].squeeze(-1)
    segment = td["next", "segment_reward"].squeeze(-1)
    decision = td["is_decision"].squeeze(-1)
    for b in range(td.shape[0]):
        running = 0.0
        for t in range(td.shape[1]):
            running = (0.0 if decision[b, t] else running) + float(reward[b, t])
            assert segment[b, t].item() == pytest.approx(running, abs=1e-6)


def test_option_length_counts_the_current_run():
    td = _has_rollout(k=3, steps=60)
    option = td["option"]
    length = td["next", "option_length"].squeeze(-1)
    init = td["is_init"].squeeze(-1)
    for b in range(td.shape[0]):
        run = 0
        for t in range(td.shape[1]):
            if init[b, t] or t == 0 or not torch.equal(option[b, t], option[b, t - 1]):
                run = 1
            else:
                run += 1
            if t == 0 and not init[b, t]:
                continue
            assert length[b, t].item() == run


def test_partial_reset_resets_that_env_alone():
    env = _pointmass(num_envs=3, seed=0)
    td = env.reset()
    for _ in range(4):
        td = env.rand_action(td)
        td = env.step(td)["next"].clone()
    before = td.clone()
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    after = env.reset(td)
    for key in ("prev_option", "steps_since_decision", "is_decision", "segment_reward", "option_length"):
        assert torch.equal(after[key][0], before[key][0]), key
        assert torch.equal(after[key][2], before[key][2]), key
    assert (after["prev_option"][1] == 0).all()
    assert after["steps_since_decision"][1].item() == 0
    assert after["is_decision"][1].item() is True
    assert after["segment_reward"][1].item() == 0
    assert after["option_length"][1].item() == 0
    # before the reset env 1 was mid-segment (4 steps, k=3)
    assert before["steps_since_decision"][1].item() == 1


def test_missing_option_names_the_fix():
    env = _pointmass()
    td = env.reset()
    td["action"] = torch.zeros(2)
    with pytest.raises(KeyError, match="termination"):
        env.step(td)


@pytest.mark.parametrize("kwargs, name", [({"option_dim": 0}, "option_dim"), ({"option_dim": 3, "k": 0}, "k")])
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        OptionScheduler(**kwargs)


def test_set_keys_renames_state():
    env = make_env("PointMass")
    env.append_transform(OptionScheduler(2, 2).set_keys(prev_option="o_minus"))
    td = env.rand_step(env.reset())
    assert "o_minus" in td["next"].keys() and "prev_option" not in td["next"].keys()
    with pytest.raises(ValueError, match="not a key"):
        OptionScheduler(2, 2).set_keys(bogus="x")

