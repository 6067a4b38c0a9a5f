"""Evaluation: the switching rules on a trained checkpoint, and the recipe comparing them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from torchrl_has.agent import HASConfig
from torchrl_has.train import TrainConfig, train

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
import evaluate as evaluate_recipe  # noqa: E402

TINY = dict(total_frames=96, frames_per_batch=12, num_envs=2, warmup_frames=24, batch_size=8,
            buffer_size=1000, eval_interval=4, eval_episodes=2, eval_envs=2)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("eval_run")
    train(TrainConfig(task="PointMass", agent=HASConfig(option_dim=2, hidden=(8,)), **TINY), run)
    return run


def test_each_rule_meets_the_same_episodes(run_dir):
    twice = [evaluate_recipe.evaluate_switch_rules(run_dir, ["sample", "greedy"], 6, seed=3) for _ in range(2)]
    assert twice[0] == twice[1]  # seeded: the same figures again
    sample, greedy = twice[0]["sample"], twice[0]["greedy"]
    assert set(sample) >= {"success_rate", "return", "option_length", "switch_rate"}
    # the rules differ in the switch only: a greedy rule switches at beta > 0.5, never by chance
    assert sample != greedy


def test_recipe_writes_its_figures_and_refuses_bad_rules(run_dir, capsys):
    assert evaluate_recipe.main([str(run_dir), "--episodes", "4", "--switch", "greedy"]) == 0
    out = capsys.readouterr().out
    assert "greedy: success" in out and "sample" not in out
    written = json.loads((run_dir / "evaluate.json").read_text())
    assert written["episodes"] == 4 and set(written["results"]) == {"greedy"}
    with pytest.raises(SystemExit):
        evaluate_recipe.main([str(run_dir), "--switch", "argmax"])
    assert "--switch takes sample, greedy" in capsys.readouterr().err
