"""HASAgent's wiring: which inputs each level reads, and the settings that choose them."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_has import _keys
from torchrl_has.agents.has import DEFAULT_ACTION_SCALE, HASAgent, HASConfig, LowLevelConfig, skill_action_scale
from torchrl_has.settings import replace_settings
from torchrl_has.train import TrainConfig

OBS, STATE, ACT, OPT = 7, 4, 3, 2  # observation = state (4) ++ goal (3)
# The hand-made steps below carry no option origin, which the default anchored skills
# (discriminator_input="displacement") read; tests/test_displacement.py covers those.
MOTION = {"discriminator.input": "state_difference"}


def _agent(**config) -> HASAgent:
    torch.manual_seed(0)
    config = replace_settings(HASConfig(), {"scheduler.option_dim": OPT, "network.hidden": (16, 16), **MOTION, **config})
    agent = HASAgent(config, obs_dim=OBS, state_dim=STATE, action_spec=Bounded(-1.0, 1.0, shape=(ACT,)))
    g = torch.Generator().manual_seed(5)
    data = TensorDict({_keys.OBSERVATION: torch.randn(64, OBS, generator=g) * 3 + 1,
                       _keys.STATE: torch.randn(64, STATE, generator=g) * 2 - 1,
                       _keys.ACTION: torch.rand(64, ACT, generator=g) * 2 - 1}, [64])
    data["next"] = data.select(_keys.OBSERVATION, _keys.STATE).apply(lambda x: x + 0.5)
    agent.observe(data)  # non-trivial statistics, so each norm's own stats matter
    return agent


def _steps(goal: torch.Tensor) -> TensorDict:
    """Four mid-option env steps (no decision) with a fixed state and option, ``goal`` varied."""
    state = torch.linspace(-1, 1, 4 * STATE).reshape(4, STATE)
    return TensorDict({
        _keys.STATE: state,
        _keys.OBSERVATION: torch.cat([state, goal.expand(4, 3)], -1),
        _keys.PREV_OPTION: torch.tensor([[0.3, -0.5]]).expand(4, OPT).clone(),
        _keys.OPTION_ESTIMATE: torch.zeros(4, OPT),
        _keys.IS_DECISION: torch.zeros(4, 1, dtype=torch.bool),
        _keys.IS_INIT: torch.zeros(4, 1, dtype=torch.bool),
    }, [4])


def _actions(agent, goal):
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        return agent.policy(_steps(goal))[_keys.ACTION]


def test_goal_free_skills_ignore_the_goal():
    agent = _agent()  # the default
    assert agent.config.low_level.input == "state"
    assert agent.intra_policy.in_keys == [_keys.STATE_NORM, _keys.OPTION]
    assert _keys.STATE_NORM in agent.low_loss.qvalue_network.in_keys
    assert _keys.OBSERVATION_NORM not in agent.low_loss.qvalue_network.in_keys
    a = _actions(agent, torch.tensor([0.1, 0.2, 0.3]))
    torch.testing.assert_close(_actions(agent, torch.tensor([-2.0, 5.0, 0.0])), a, rtol=0, atol=0)
    # the low level reads the state standardised with its own statistics
    td = agent.state_norm(_steps(torch.zeros(3)))
    torch.testing.assert_close(td[_keys.STATE_NORM], agent.state_norm.norm(td[_keys.STATE]))
    # its replay batches keep the raw state (and next state) the norm is computed from
    keys = agent.sample_keys()["low"]
    assert _keys.STATE in keys and ("next", _keys.STATE) in keys


def test_skills_that_read_the_observation_see_the_goal():
    agent = _agent(**{"low_level.input": "observation"})
    assert agent.state_norm is None
    assert agent.intra_policy.in_keys == [_keys.OBSERVATION_NORM, _keys.OPTION]
    a = _actions(agent, torch.tensor([0.1, 0.2, 0.3]))
    assert (_actions(agent, torch.tensor([-2.0, 5.0, 0.0])) - a).abs().max() > 1e-4


def test_a_goal_free_low_level_update_runs_on_state_only_batches():
    agent = _agent(**{"low_level.input": "state"})
    g = torch.Generator().manual_seed(2)
    batch = TensorDict({
        _keys.STATE: torch.randn(8, STATE, generator=g), _keys.ACTION: torch.rand(8, ACT, generator=g) * 2 - 1,
        _keys.OPTION: torch.rand(8, OPT, generator=g) * 2 - 1,
        "next": {_keys.STATE: torch.randn(8, STATE, generator=g), _keys.OPTION: torch.rand(8, OPT, generator=g),
                 _keys.OPTION_END: torch.zeros(8, 1, dtype=torch.bool),
                 _keys.TERMINATED: torch.zeros(8, 1, dtype=torch.bool),
                 _keys.DONE: torch.zeros(8, 1, dtype=torch.bool)},
    }, [8])
    before = [p.clone() for p in agent.intra_policy.parameters()]
    out = agent.update_low(batch)  # no observation (goal) key in the batch at all
    assert all(k in out for k in ("loss_actor", "loss_qvalue", "intrinsic_reward"))
    assert any((p - b).abs().max() > 0 for p, b in zip(agent.intra_policy.parameters(), before))


def test_the_scale_free_switch_is_shared_by_acting_and_the_target():
    agent = _agent()  # the default
    assert agent.termination.gap_scale is agent.high_loss.gap_scale
    assert _agent(**{"scheduler.beta_scale": "none"}).termination.gap_scale is None
    # static scheduling has no beta to scale: the setting is inert there
    assert _agent(**{"scheduler.termination": "always"}).high_loss.gap_scale is None
    # it is state: checkpoints carry it, and a fresh agent loads it
    agent.high_loss.gap_scale.update(torch.tensor([0.25]))
    fresh = _agent()
    fresh.load_state_dict(agent.state_dict())
    assert fresh.termination.gap_scale.value().item() == pytest.approx(0.25)


@pytest.mark.parametrize("setting, value", [("scheduler.beta_scale", "gap"), ("eval_switch", "max"),
                                            ("low_level.input", "goal")])
def test_unknown_setting_values_are_refused_by_name(setting, value):
    with pytest.raises(ValueError, match=f"{setting} must be one of"):
        replace_settings(HASConfig(), {setting: value}).validate()


def _saturated_action(agent) -> torch.Tensor:
    """The skills' deterministic action with their mean driven far out: tanh saturates, the
    action sits at the skills' bound."""
    td = _steps(torch.zeros(3))
    td[_keys.OPTION] = td[_keys.PREV_OPTION]
    with torch.no_grad():
        for p in agent.intra_policy.parameters():
            p.fill_(5.0)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return agent.policy(td)[_keys.ACTION]


def test_the_action_scale_shrinks_the_skills_action_box():
    action = _saturated_action(_agent(**{"low_level.action_scale": 0.25}))
    torch.testing.assert_close(action, torch.full_like(action, 0.25), atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="low_level.action_scale"):
        replace_settings(HASConfig(), {"low_level.action_scale": 0.0}).validate()


@pytest.mark.parametrize("task, scale", [("FetchReach", 0.5), ("FetchPush-v4", 0.5), ("PointMass", 1.0),
                                         ("PointMassFar", 1.0), ("PointMaze_UMaze", 1.0), ("AntMaze_UMaze", 1.0)])
def test_an_unset_action_scale_is_the_tasks(task, scale):
    assert LowLevelConfig().action_scale is None and skill_action_scale(task) == scale
    cfg = replace_settings(TrainConfig(), {"env.task": task})
    assert cfg.low_level.action_scale is None  # resolved when the run starts, not before
    resolved = cfg.resolved()
    assert resolved.low_level.action_scale == scale and HASConfig.of(cfg).low_level.action_scale == scale
    # a value the run sets is kept on every task
    assert replace_settings(cfg, {"low_level.action_scale": 0.25}).resolved().low_level.action_scale == 0.25
    # the task's value follows a later change of task (resolution is not done at construction)
    other = "PointMassFar" if scale == 0.5 else "FetchReach"
    assert replace_settings(cfg, {"env.task": other}).resolved().low_level.action_scale == 1.5 - scale


def test_an_agent_built_without_a_task_takes_the_fetch_box():
    # HASConfig() outside a run names no task: half the box, the Fetch value
    agent = _agent()
    assert agent.config.low_level.action_scale is None and agent.config.low_level.scale == DEFAULT_ACTION_SCALE == 0.5
    action = _saturated_action(agent)
    torch.testing.assert_close(action, torch.full_like(action, 0.5), atol=1e-4, rtol=0)
    assert TrainConfig(algorithm="sac").resolved().low_level is None


def _widths(module: torch.nn.Module) -> list[int]:
    return [m.out_features for m in module.modules() if isinstance(m, torch.nn.Linear)]


def test_the_skills_and_the_discriminator_may_take_their_own_width():
    agent = _agent()  # network.hidden (16, 16) for every network
    assert _widths(agent.intra_policy)[:2] == [16, 16] and _widths(agent.discriminator)[:2] == [16, 16]
    agent = _agent(**{"low_level.hidden": (8,), "discriminator.hidden": (4, 6)})
    assert _widths(agent.intra_policy)[0] == 8 and len(_widths(agent.intra_policy)) == 2  # one layer and the head
    assert _widths(agent.low_loss.qvalue_network)[0] == 8  # the skills' critic too
    assert _widths(agent.discriminator)[:2] == [4, 6]
    assert _widths(agent.option_policy)[:2] == [16, 16]  # the high level keeps network.hidden
    for setting, value in (("low_level.hidden", ()), ("discriminator.hidden", (8, 0))):
        with pytest.raises(ValueError, match=setting.replace(".", r"\.")):
            replace_settings(HASConfig(), {setting: value}).validate()


def test_a_fixed_low_level_alpha_stays_put_and_the_high_level_keeps_tuning():
    agent = _agent(**{"low_level.alpha": 0.01})
    assert agent.low_loss._alpha.item() == pytest.approx(0.01)
    assert not any(p is agent.low_loss.log_alpha for p in agent.low_loss.parameters())
    assert any(p is agent.high_loss.log_alpha for p in agent.high_loss.parameters())
    assert _agent().low_loss._alpha.item() == pytest.approx(0.1)  # alpha_init, tuned
    with pytest.raises(ValueError, match="low_level.alpha"):
        replace_settings(HASConfig(), {"low_level.alpha": 0.0}).validate()


def test_a_batched_envs_action_spec_gives_one_envs_box_and_target_entropy():
    # a 3-env batch's spec is [3, ACT]; SAC's target entropy is -ACT, not -3 * ACT
    torch.manual_seed(0)
    config = replace_settings(HASConfig(), {"scheduler.option_dim": OPT, "network.hidden": (8,),
                                            "low_level.action_scale": 0.5, **MOTION})
    agent = HASAgent(config, obs_dim=OBS, state_dim=STATE, action_spec=Bounded(-2.0, 2.0, shape=(3, ACT)))
    assert agent.low_loss.target_entropy.item() == -ACT
    td = _steps(torch.zeros(3))
    with torch.no_grad():
        for p in agent.intra_policy.parameters():
            p.fill_(5.0)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            action = agent.policy(td)[_keys.ACTION]
    torch.testing.assert_close(action, torch.full_like(action, 1.0), atol=1e-4, rtol=0)  # 0.5 x 2


def test_only_adaptive_scheduling_keeps_options_in_the_high_level_target():
    assert _agent().high_loss.keeps_options
    assert not _agent(**{"scheduler.termination": "always", "scheduler.beta_scale": "none"}).high_loss.keeps_options


def test_the_incentive_in_the_target_follows_the_acting_termination_step():
    assert _agent(**{"scheduler.incentive_in_target": False}).high_loss.target_incentive is None  # the first reading
    assert _agent().high_loss.target_incentive is not None  # the default
    agent = _agent(**{"scheduler.incentive_in_target": True, "scheduler.incentive_sign": 1, "scheduler.eta": 0.5,
                      "scheduler.ell": 0.5, "total_steps": 1000})
    assert agent.high_loss.target_incentive() == pytest.approx(0.5)
    agent.termination.set_training_step(250)  # halfway through the horizon T l = 500
    assert agent.high_loss.target_incentive() == pytest.approx(0.25)
    agent.termination.set_training_step(600)
    assert agent.high_loss.target_incentive() == 0.0
    # static scheduling's target is beta = 1 already: the setting is inert there
    assert _agent(**{"scheduler.termination": "always", "scheduler.incentive_in_target": True}).high_loss.target_incentive is None


def test_fixed_skills_leave_the_high_level_the_only_learner():
    agent = _agent(**{"low_level.skills": "fixed", "low_level.action_scale": 0.5})
    assert agent.learners() == {"high": "high"} and set(agent.optimizers) == {"high"}
    assert agent.low_loss is None and agent.discriminator is None
    assert set(agent.sample_keys()) == {"high"}
    td = _steps(torch.zeros(3))
    td[_keys.OPTION] = td[_keys.PREV_OPTION]  # the kept option acts
    with torch.no_grad():
        action = agent.policy(td)[_keys.ACTION]
    # a = 0.5 * o on the option's dims of the halved box [-0.5, 0.5]^3, 0 on the third
    torch.testing.assert_close(action, torch.tensor([[0.15, -0.25, 0.0]]).expand(4, ACT), rtol=0, atol=1e-6)
    # the built-in observe keeps the norms (no discriminator statistics to update)
    agent.observe(_steps(torch.zeros(3)).update({"next": _steps(torch.zeros(3)).select(_keys.OBSERVATION, _keys.STATE)}))


def test_fixed_skills_are_refused_with_discrete_options_or_an_option_beyond_the_action():
    with pytest.raises(ValueError, match="low_level.skills must be 'learned' with scheduler.discrete=True"):
        replace_settings(HASConfig(), {"low_level.skills": "fixed", "scheduler.discrete": True,
                                       "scheduler.termination": "learned"}).validate()
    with pytest.raises(ValueError, match="option_dim must be at most the action's size \\(3\\)"):
        config = replace_settings(HASConfig(), {"scheduler.option_dim": 4, "low_level.skills": "fixed",
                                                "network.hidden": (8,), **MOTION})
        HASAgent(config, obs_dim=OBS, state_dim=STATE, action_spec=Bounded(-1.0, 1.0, shape=(ACT,)))
    with pytest.raises(ValueError, match="low_level.skills must be one of"):
        replace_settings(HASConfig(), {"low_level.skills": "none"}).validate()

