"""HIROAgent: its transitions, its acting policy, the settings it refuses by name, and its
fast path's updates against the reference path's."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_has import _keys
from torchrl_has.agents.hiro import HIROAgent, HIROConfig, subgoal_indices
from torchrl_has.train import make_agent, make_train_env

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
from utils import load_config  # noqa: E402


def recipe_config(*overrides: str):
    with initialize_config_dir(str(ROOT / "recipes"), version_base="1.3"):
        return load_config(compose("config", overrides=list(overrides))).train_config()


def _toy(*overrides):
    cfg = recipe_config("variant=hiro", "env.task=PointMass", "network.hidden=[8]", "hiro.c=3", *overrides)
    env = make_train_env(cfg, seed=0, num_envs=1)
    return cfg, env, make_agent(env, cfg)


def test_one_high_transition_per_segment_with_the_summed_reward():
    cfg, env, agent = _toy()
    batch = env.rollout(10, agent.policy, break_when_any_done=False)
    parts = agent.transitions(batch)
    low, high = parts["low"], parts["high"]
    assert low.numel() == 10
    # the next subgoal of a low-level transition is h(s, g, s')
    torch.testing.assert_close(low["next", "subgoal"], batch["next", "carried_subgoal"])
    # segments [0, 3), [3, 6), [6, 9) end at a decision, [9, 10) does not end in the rollout
    assert high.numel() == 3
    rewards = batch["next", "reward"].squeeze(-1)
    for i, start in enumerate((0, 3, 6)):
        assert high["next", "reward"][i].item() == pytest.approx(rewards[start:start + 3].sum().item())
        torch.testing.assert_close(high["observation"][i], batch["observation"][start])
        torch.testing.assert_close(high["next", "observation"][i], batch["next", "observation"][start + 2])
        torch.testing.assert_close(high["segment_actions"][i], batch["action"][start:start + 3])
        # the stored proposal is the subgoal acted on at the decision, over the scale
        torch.testing.assert_close(high["subgoal_proposal"][i] * agent.scale, batch["subgoal"][start])


def test_the_policy_acts_on_the_proposal_at_decisions_and_on_h_between():
    _, env, agent = _toy()
    td = env.rollout(7, agent.policy, break_when_any_done=False)
    decision = td["is_decision"].squeeze(-1)
    torch.testing.assert_close(td["subgoal"][decision], (td["subgoal_proposal"] * agent.scale)[decision])
    torch.testing.assert_close(td["subgoal"][~decision], td["carried_subgoal"][~decision])
    assert (td["subgoal_proposal"].abs() <= 1).all()


def test_the_subgoal_space_follows_the_task():
    assert subgoal_indices("FetchReach") == [0, 1, 2]
    assert subgoal_indices("FetchPush") == [0, 1, 2, 3, 4, 5]
    assert subgoal_indices("FetchPush", "gripper") == [0, 1, 2]
    assert subgoal_indices("PointMass") == [0, 1]


def test_the_variants_reach_the_config():
    hiro = recipe_config("variant=hiro")
    assert hiro.algorithm == "hiro" and not hiro.hiro.adjacency and hiro.optim.low_updates_per_frame == 1.0 and hiro.scheduler is None
    hrac = recipe_config("variant=hrac")
    assert hrac.algorithm == "hiro" and hrac.hiro.adjacency
    assert hrac.hiro == HIROConfig(adjacency=True)


@pytest.mark.parametrize("overrides, message", [
    (["hiro.c=0"], "hiro.c must be an integer >= 1, got 0"),
    (["hiro.subgoal_space=gripper_object"], "hiro.subgoal_space must be 'auto' or 'gripper' on FetchReach"),
    (["hiro.subgoal_space=joints"], "hiro.subgoal_space must be one of"),
    (["hiro.candidates=1"], "hiro.candidates must be an integer >= 2"),
    (["hiro.subgoal_scale=0"], "hiro.subgoal_scale must be > 0, got 0"),
    (["hiro.margin_neg=0.5"], r"hiro.margin_neg must be >= hiro.margin_pos \(1.0\), got 0.5"),
    (["hiro.gamma_low=1.5"], "hiro.gamma_low must be in"),
    (["hiro.adjacency=maybe"], "hiro.adjacency must be"),
    (["her.enabled=true"], "her.enabled must be false with algorithm='hiro'"),
])
def test_bad_hiro_settings_are_refused_by_name(overrides, message):
    with pytest.raises(ValueError, match=message):
        recipe_config("variant=hiro", *overrides)


B, OBS, STATE, ACT, G = 64, 13, 10, 4, 3


def _stored(level: str, c: int, seed: int) -> TensorDict:
    """A sampled batch of a level's replay buffer (raw inputs, as stored)."""
    g = torch.Generator().manual_seed(seed)
    n = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    flags = lambda: torch.rand(B, 1, generator=g) < 0.2  # noqa: E731
    if level == "low":
        return TensorDict({
            _keys.STATE: n(B, STATE), _keys.SUBGOAL: 0.1 * n(B, G), _keys.ACTION: torch.rand(B, ACT, generator=g) * 2 - 1,
            "next": {_keys.STATE: n(B, STATE), _keys.SUBGOAL: 0.1 * n(B, G),
                     _keys.SUBGOAL_REWARD: -torch.rand(B, 1, generator=g), _keys.DONE: flags(),
                     _keys.TERMINATED: flags()},
        }, [B])
    return TensorDict({
        _keys.OBSERVATION: n(B, OBS), _keys.SUBGOAL_PROPOSAL: torch.rand(B, G, generator=g) * 2 - 1,
        _keys.SEGMENT_STATES: n(B, c, STATE), _keys.SEGMENT_ACTIONS: torch.rand(B, c, ACT, generator=g) * 2 - 1,
        _keys.SEGMENT_LENGTH: torch.randint(1, c + 1, (B, 1), generator=g),
        "next": {_keys.OBSERVATION: n(B, OBS), _keys.STATE: n(B, STATE), _keys.REWARD: -torch.rand(B, 1, generator=g),
                 _keys.DONE: flags(), _keys.TERMINATED: flags()},
    }, [B])


@pytest.mark.parametrize("variant", ["hiro", "hrac"])
def test_the_fast_agent_learns_what_the_reference_agent_learns_bit_for_bit(variant):
    # updates of both levels (the correction's blocks of rows included, and HRAC's
    # penalty) from the same seed leave every parameter, target, statistic and metric the same
    config = dict(c=4, adjacency=variant == "hrac", adjacency_updates=3, adjacency_batch=8)
    agents = {}
    for fast in (False, True):
        torch.manual_seed(0)
        agent = HIROAgent(HIROConfig(**config), obs_dim=OBS, state_dim=STATE,
                          action_spec=Bounded(-1.0, 1.0, shape=(ACT,)), indices=[0, 1, 2], hidden=(32, 32),
                          fast_losses=fast)
        agent._correction_rows = 100 if fast else None  # several blocks on this small batch
        agents[fast] = agent
    metrics = {False: [], True: []}
    for fast, agent in agents.items():
        torch.manual_seed(1)
        g = torch.Generator().manual_seed(2)
        agent.obs_norm.norm.update(torch.randn(500, OBS, generator=g))
        agent.state_norm.norm.update(torch.randn(500, STATE, generator=g))
        if agent.adjacency_memory is not None:  # psi trained on a few visited cells
            states = torch.randn(1, 40, STATE, generator=g).cumsum(1) * 0.02
            agent.adjacency_memory.add(TensorDict({_keys.STATE: states,
                                                   ("next", _keys.DONE): torch.zeros(1, 40, 1, dtype=torch.bool)},
                                                  [1, 40]))
            agent.train_adjacency()
        for step in range(4):
            metrics[fast].append(agent.update_low(_stored("low", 4, 10 + step)))
            metrics[fast].append(agent.update_high(_stored("high", 4, 20 + step)))
    assert metrics[True] == metrics[False]
    assert 0 < metrics[True][1]["relabelled"] < 1  # the correction chose among candidates
    ref, fast = agents[False].state_dict(), agents[True].state_dict()
    assert ref.keys() == fast.keys()
    for key, value in ref.items():
        assert torch.equal(fast[key], value) if isinstance(value, torch.Tensor) else fast[key] == value, key
    for name, state in agents[False].optimizer_state_dict().items():
        other = agents[True].optimizer_state_dict()[name]["state"]
        for i, moments in state["state"].items():
            for key, value in moments.items():
                assert torch.equal(other[i][key], value), (name, i, key)
    moved = HIROAgent(HIROConfig(**config), obs_dim=OBS, state_dim=STATE, action_spec=Bounded(-1.0, 1.0, shape=(ACT,)),
                      indices=[0, 1, 2], hidden=(32, 32)).state_dict()
    assert not torch.equal(moved["low_loss.target_qvalue_network_params.module.0.weight"],
                           fast["low_loss.target_qvalue_network_params.module.0.weight"])
