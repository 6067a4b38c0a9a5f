"""Option trajectories (Fig. 7) and task paths (Fig. 8): shapes, exactness against plain env
rollouts, switch markers, colours, the figures and the recipes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from torchrl_has import _keys
from torchrl_has.analysis.options import (
    goal_shift,
    option_changes,
    option_colors,
    option_trajectories,
    plot_option_trajectories,
    plot_task_path,
    sample_options,
    task_path,
)
from torchrl_has.envs import make_env
from torchrl_has.train import TrainConfig, load_trained, make_agent, make_train_env, train
from torchrl_has.transforms import OptionScheduler

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
import option_trajectories as option_trajectories_recipe  # noqa: E402
import task_path as task_path_recipe  # noqa: E402
from torchrl_has.settings import replace_settings


def _untrained(task: str, option_dim: int = 3, **settings):
    cfg = replace_settings(TrainConfig(), {"env.task": task, "scheduler.option_dim": option_dim,
                                           "network.hidden": (16,), **settings})
    env = make_train_env(cfg, seed=0, num_envs=1)
    try:
        agent = make_agent(env, cfg)
    finally:
        env.close()
    return cfg, agent


@torch.no_grad()
def _plain_rollout(task: str, agent, option: torch.Tensor, steps: int, seed: int) -> np.ndarray:
    """One option held through an ordinary TorchRL env: the reference the batched rollout must match.

    Anchored skills read the displacement since the option's start: the env's scheduler
    carries its origin, as in training."""
    env = make_env(task, seed=seed)
    if agent.anchored:
        env.append_transform(OptionScheduler(option.shape[-1], agent.config.scheduler.k, origin_key=_keys.STATE))
    td = env.reset()
    states = [td.get(_keys.STATE)]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(steps):
            td.set(_keys.OPTION, option)
            agent.normalize(td)
            if agent.anchored:
                agent.displacement_norm(agent.displacement(td))
            agent.intra_policy(td)
            td = env.step(td)
            states.append(td.get(("next", _keys.STATE)))
            td = step_mdp(td)
    env.close()
    return torch.stack(states).numpy()


def test_toy_paths_start_together_and_match_plain_rollouts(pm_run):
    cfg, agent = load_trained(pm_run)
    traj = option_trajectories(cfg, agent, n_options=300, steps=4, seed=3, chunk=128)
    assert traj.paths.shape == (300, 5, 2) and traj.options.shape == (300, 2)
    start = make_env("PointMass", seed=3).reset().get(_keys.STATE).numpy()
    np.testing.assert_allclose(traj.paths[:, 0], np.broadcast_to(start, (300, 2)), atol=0)
    assert np.abs(traj.options).max() <= 1 and traj.options.min() < -0.9 < 0.9 < traj.options.max()
    assert np.unique(traj.paths[:, -1].round(6), axis=0).shape[0] > 250  # options lead apart
    for i in (0, 127, 128, 299):  # both sides of a chunk boundary
        ref = _plain_rollout("PointMass", agent, torch.as_tensor(traj.options[i]), 4, seed=3)
        np.testing.assert_allclose(traj.positions[i], ref, atol=1e-6)


def test_fetch_paths_are_bit_identical_to_fresh_envs():
    cfg, agent = _untrained("FetchPush")
    traj = option_trajectories(cfg, agent, n_options=5, steps=3, seed=7, chunk=2)
    assert traj.paths.shape == (5, 4, 2) and traj.positions.shape == (5, 4, 3)
    for i in (0, 3):
        ref = _plain_rollout("FetchPush", agent, torch.as_tensor(traj.options[i]), 3, seed=7)
        np.testing.assert_allclose(traj.positions[i], ref[:, 0:3], atol=1e-6)  # grip_pos
    assert np.ptp(traj.paths[:, -1], axis=0).max() > 1e-3
    xz = option_trajectories(cfg, agent, steps=1, seed=7, plane="xz", options=torch.as_tensor(traj.options))
    np.testing.assert_allclose(xz.paths, xz.positions[..., [0, 2]])


@torch.no_grad()
def test_anchored_skill_paths_match_the_env_that_carries_the_origin():
    cfg, agent = _untrained("PointMass", option_dim=2, **{"discriminator.input": "displacement"})
    traj = option_trajectories(cfg, agent, n_options=4, steps=5, seed=3)
    for i in range(4):  # the reference env's scheduler carries option_origin
        ref = _plain_rollout("PointMass", agent, torch.as_tensor(traj.options[i]), 5, seed=3)
        np.testing.assert_allclose(traj.positions[i], ref, atol=1e-6)


def test_options_from_the_policy_or_uniform():
    cfg, agent = _untrained("PointMass")
    obs = make_env("PointMass", seed=0).reset().get(_keys.OBSERVATION)
    from_policy = sample_options(agent, 64, source="policy", observation=obs)
    assert from_policy.shape == (64, 3) and from_policy.abs().max() <= 1
    assert from_policy.std(0).min() > 0  # samples, not the mean
    uniform = sample_options(agent, 4000, generator=torch.Generator().manual_seed(0))
    assert abs(float(uniform.mean())) < 0.05 and uniform.abs().max() <= 1
    with pytest.raises(ValueError, match="observation"):
        sample_options(agent, 3, source="policy")
    traj = option_trajectories(cfg, agent, n_options=20, steps=2, source="policy")
    assert traj.source == "policy"

    _, co = _untrained("PointMass", option_dim=4, **{"scheduler.discrete": True, "scheduler.termination": "learned",
                                                     "discriminator.input": "state_difference"})
    one_hot = sample_options(co, 50)
    assert torch.equal(one_hot.sum(-1), torch.ones(50)) and set(one_hot.unique().tolist()) == {0.0, 1.0}


def test_flat_agents_have_no_options():
    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": "sac", "network.hidden": (8,)})
    agent = make_agent(make_train_env(cfg, seed=0, num_envs=1), cfg)
    with pytest.raises(TypeError, match="no options"):
        option_trajectories(cfg, agent, n_options=2, steps=1)
    with pytest.raises(TypeError, match="no options"):
        task_path(cfg, agent)


def test_option_colors():
    wheel = option_colors(np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, 0.0], [1.0, 1.0]]))
    np.testing.assert_allclose(wheel[0], [0.95, 0, 0])  # angle 0: red
    np.testing.assert_allclose(wheel[1], [0.475, 0.95, 0.0])  # a quarter turn: hue 0.25
    np.testing.assert_allclose(wheel[2], [0.0, 0.95, 0.95])  # half a turn: cyan
    np.testing.assert_allclose(wheel[3], [0.6, 0.6, 0.6])  # the centre: grey
    rgb = option_colors(np.array([[-1.0, 1.0, 0.0, 0.7]]), mode="rgb")
    np.testing.assert_allclose(rgb, [[0.0, 1.0, 0.5]])
    assert option_colors(torch.zeros(7, 1)).shape == (7, 3)
    discrete = option_colors(np.eye(3), discrete=True)
    assert len({tuple(c) for c in discrete}) == 3
    with pytest.raises(ValueError, match="mode"):
        option_colors(np.zeros((1, 2)), mode="hsv")


def test_option_changes():
    options = np.array([[0.1, 0.2], [0.1, 0.2], [0.1, 0.3], [0.1, 0.3], [0.0, 0.0]])
    assert option_changes(options).tolist() == [2, 4]
    assert option_changes(options[:1]).tolist() == []


def test_task_path_switch_markers_sit_where_the_option_changes(pm_run):
    cfg, agent = load_trained(pm_run)
    p = task_path(cfg, agent, seed=5)
    T = len(p.options)
    assert p.path.shape == (T + 1, 2) and p.options.shape == (T, 2)
    changed = [t for t in range(1, T) if not np.array_equal(p.options[t], p.options[t - 1])]
    assert p.switches.tolist() == changed and len(changed) > 0
    # segments tile the episode, one option each
    assert p.segments[0][0] == 0 and p.segments[-1][1] == T
    assert all(a[1] == b[0] for a, b in zip(p.segments, p.segments[1:]))
    for start, end in p.segments:
        assert (p.options[start:end] == p.options[start]).all()
    assert sum(p.option_lengths) == T
    # changes only at decision steps (every k = 3)
    assert set(p.switches.tolist()) <= set(p.decisions.tolist())
    assert (p.decisions % cfg.scheduler.k == 0).all()
    start = make_env("PointMass", seed=5).reset().get(_keys.STATE).numpy()
    np.testing.assert_allclose(p.path[0], start)
    assert p.objects is None
    # the same seed gives the same episode (the switch is sampled, from a seeded generator)
    again = task_path(cfg, agent, seed=5)
    np.testing.assert_array_equal(again.options, p.options)


def test_task_path_with_a_goal_placed_by_hand(pm_run):
    cfg, agent = load_trained(pm_run)
    p = task_path(cfg, agent, seed=0, goal=(-0.6, 0.7))
    np.testing.assert_allclose(p.goal, [-0.6, 0.7], atol=1e-6)


def test_fetch_task_path_has_the_object():
    cfg, agent = _untrained("FetchPush")
    goal = (1.45, 0.95, 0.42)
    p = task_path(cfg, agent, seed=1, goal=goal)
    assert len(p.options) == 50 and p.objects.shape == (51, 3)
    np.testing.assert_allclose(p.goal, goal, atol=1e-6)
    np.testing.assert_allclose(p.goal_2d, goal[:2], atol=1e-6)
    np.testing.assert_allclose(p.object_2d, p.objects[:, :2])


def _check_png(path: Path, min_size=(400, 400)) -> tuple[int, int]:
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] >= min_size[0] and im.size[1] >= min_size[1]
        assert len(set(im.convert("L").getdata())) > 20
        return im.size


def test_figures(pm_run, tmp_path):
    cfg, agent = load_trained(pm_run)
    traj = option_trajectories(cfg, agent, n_options=200, steps=3)
    _check_png(plot_option_trajectories(traj, tmp_path / "fig7.png", color_mode="rgb"))
    _check_png(plot_task_path(task_path(cfg, agent, seed=2), tmp_path / "fig8.png"))


def test_recipes(pm_run, tmp_path, capsys):
    out = tmp_path / "traj.png"
    assert option_trajectories_recipe.main(
        [str(pm_run), "--options", "150", "--steps", "3", "--out", str(out)]) == 0
    _check_png(out)
    data = np.load(out.with_suffix(".npz"))
    assert data["paths"].shape == (150, 4, 2)
    assert "150 options x 3 steps" in capsys.readouterr().out
    assert option_trajectories_recipe.main(
        [str(pm_run), "--options", "20", "--steps", "2", "--out", str(tmp_path / "t2.png"),
         "--goal-shift", "3", "--shift-steps", "2"]) == 0
    assert "goal shift (3 goals, 2 steps): end point moves" in capsys.readouterr().out

    out = tmp_path / "path.png"
    assert task_path_recipe.main([str(pm_run), "--seed", "4", "--goal", "0.5,-0.5", "--out", str(out)]) == 0
    _check_png(out)
    rows = (out.with_suffix(".csv")).read_text().splitlines()
    header = rows[0].split(",")
    assert header[:3] == ["step", "x", "y"]
    p = task_path(*load_trained(pm_run), seed=4, goal=(0.5, -0.5))
    switch_col = header.index("switch")
    marked = [int(r.split(",")[0]) for r in rows[1:] if r.split(",")[switch_col] == "1"]
    assert marked == p.switches.tolist()
    assert len(rows) == len(p.options) + 2


def test_recipe_default_output_lands_in_the_run_dir(pm_run):
    assert option_trajectories_recipe.main([str(pm_run), "--options", "20", "--steps", "2"]) == 0
    assert (pm_run / "figures" / "option_trajectories.png").exists()


@pytest.mark.parametrize("task", ["PointMass", "FetchReach"])
def test_goal_shift_is_zero_for_goal_free_skills_only(task):
    def agent_for(low_level_input):
        torch.manual_seed(0)
        # motion skills: the resets observed below carry no option for anchored ones
        cfg = replace_settings(TrainConfig(), {"env.task": task, "scheduler.option_dim": 2, "network.hidden": (8,),
                                               "low_level.input": low_level_input,
                                               "discriminator.input": "state_difference"})
        env = make_train_env(cfg, seed=0, num_envs=1)
        agent = make_agent(env, cfg)
        # statistics of real resets, so standardised goals differ (not all clipped alike)
        agent.observe(torch.stack([env.reset(seed=s) for s in range(8)]).update(
            {"next": torch.stack([env.reset(seed=s) for s in range(8, 16)])}))
        env.close()
        return cfg, agent

    cfg, free = agent_for("state")
    result = goal_shift(cfg, free, n_options=16, steps=2, n_goals=3)
    assert result.end_points.shape[:2] == (3, 16) and result.shift.shape == (16,)
    assert float(np.abs(result.shift).max()) == 0.0
    assert result.goals.shape[0] == 3 and np.ptp(result.goals, axis=0).max() > 0  # goals differ
    cfg, seeing = agent_for("observation")
    assert goal_shift(cfg, seeing, n_options=16, steps=2, n_goals=3).shift.mean() > 1e-4
    with pytest.raises(ValueError, match="n_goals"):
        goal_shift(cfg, seeing, n_goals=1)
