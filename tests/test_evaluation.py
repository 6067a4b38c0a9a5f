"""Evaluation: the switching rules on a trained checkpoint, and the recipe comparing them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
import evaluate as evaluate_recipe  # noqa: E402
from torchrl_has.settings import replace_settings

def test_each_rule_meets_the_same_episodes(pm_run):
    twice = [evaluate_recipe.evaluate_switch_rules(pm_run, ["sample", "greedy"], 6, seed=3) for _ in range(2)]
    assert twice[0] == twice[1]  # seeded: the same figures again
    sample, greedy = twice[0]["sample"], twice[0]["greedy"]
    assert set(sample) >= {"success_rate", "return", "option_length", "switch_rate"}
    # the rules differ in the switch only: a greedy rule switches at beta > 0.5, never by chance
    assert sample != greedy


def test_the_policy_file_alone_evaluates_as_the_checkpoint_does(pm_run, tmp_path):
    policy = pm_run / "policy.pt"  # written at the run's end
    assert policy.exists() and policy.stat().st_size < (pm_run / "checkpoint.pt").stat().st_size / 2
    from_file = evaluate_recipe.evaluate_switch_rules(policy, ["sample"], 6, seed=5)
    assert from_file == evaluate_recipe.evaluate_switch_rules(pm_run, ["sample"], 6, seed=5)
    # copied away from its run, the file still evaluates
    moved = tmp_path / "elsewhere" / "policy_has.pt"
    moved.parent.mkdir()
    moved.write_bytes(policy.read_bytes())
    assert evaluate_recipe.evaluate_switch_rules(moved, ["sample"], 6, seed=5) == from_file


def test_a_flat_policy_evaluates_once_without_switching_rules(tmp_path, capsys):
    from torchrl_has.train import TrainConfig, train

    train(replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": "sac", "collector.total_frames": 96, "collector.frames_per_batch": 12, "collector.warmup_frames": 24, "replay_buffer.batch_size": 8, "replay_buffer.size": 1000, "eval.interval": 4, "eval.episodes": 2, "checkpoint.interval": 0}), tmp_path)
    assert evaluate_recipe.main([str(tmp_path / "policy.pt"), "--episodes", "3", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert " policy: success" in out and "seed 1" in out and "option length" not in out
    assert set(json.loads((tmp_path / "evaluate.json").read_text())["results"]) == {"policy"}
    with pytest.raises(SystemExit):
        evaluate_recipe.main([str(tmp_path / "missing.pt")])
    assert "does not exist" in capsys.readouterr().err


def test_recipe_writes_its_figures_and_refuses_bad_rules(pm_run, capsys):
    assert evaluate_recipe.main([str(pm_run), "--episodes", "4", "--switch", "greedy"]) == 0
    out = capsys.readouterr().out
    assert "greedy: success" in out and "sample" not in out
    written = json.loads((pm_run / "evaluate.json").read_text())
    assert written["episodes"] == 4 and set(written["results"]) == {"greedy"}
    with pytest.raises(SystemExit):
        evaluate_recipe.main([str(pm_run), "--switch", "argmax"])
    assert "--switch takes sample, greedy" in capsys.readouterr().err


def test_reach_and_hold_rates_by_hand():
    from tensordict import TensorDict

    from torchrl_has import _keys
    from torchrl_has.evaluation import episode_metrics

    def episode(inside):
        t = torch.tensor(inside, dtype=torch.bool).unsqueeze(-1)
        return TensorDict({"next": {_keys.IS_SUCCESS: t, _keys.REWARD: (~t).float() * -0.1}}, [len(inside)])

    m = episode_metrics([
        episode([0, 0, 1, 1, 1]),     # reached at step 2, held to the end: 3/3
        episode([0, 1, 0, 0, 1, 0]),  # reached at step 1, then off: 2/5 held, fails
        episode([0, 0, 0]),           # never reached
    ])
    assert m["success_rate"] == pytest.approx(1 / 3)
    assert m["reach_rate"] == pytest.approx(2 / 3)
    assert m["hold_rate"] == pytest.approx((1.0 + 0.4) / 2)
    assert "hold_rate" not in episode_metrics([episode([0, 0])])


def test_a_time_limit_shorter_than_the_episode_is_refused_not_looped_on():
    from torchrl_has.envs import make_env
    from torchrl_has.evaluation import evaluate

    env = make_env("PointMass", goal_radius=1e-6)  # 30-step episodes, never reached
    still = lambda td: td.set("action", torch.zeros(*td.batch_size, 2))  # noqa: E731
    with pytest.raises(ValueError, match="no episode ended within max_episode_steps=5"):
        evaluate(still, env, episodes=2, max_episode_steps=5)


def test_the_literal_success_reads_the_last_reward_and_counts_a_waived_penalty():
    from tensordict import TensorDict

    from torchrl_has import _keys
    from torchrl_has.evaluation import episode_metrics

    def episode(inside, waived=()):
        t = torch.tensor(inside, dtype=torch.bool).unsqueeze(-1)
        reward = (~t).float() * -0.1
        reward[list(waived)] = 0.0  # the contact reading: the object moved on these steps
        return TensorDict({"next": {_keys.IS_SUCCESS: t, _keys.REWARD: reward}}, [len(inside)])

    goal = [episode([0, 1, 1]), episode([0, 1, 0]), episode([0, 0, 0])]
    m = episode_metrics(goal)
    # under the goal reward the two readings agree
    assert m["literal_success_rate"] == m["success_rate"] == pytest.approx(1 / 3)
    # the object moved on the last step of the failed episode: literally a success
    contact = [episode([0, 1, 1]), episode([0, 1, 0], waived=[2]), episode([0, 0, 0], waived=[1])]
    m = episode_metrics(contact)
    assert m["success_rate"] == pytest.approx(1 / 3)
    assert m["literal_success_rate"] == pytest.approx(2 / 3)
