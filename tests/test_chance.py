"""The chance-level recipe: the zero action replayed on a run's evaluation episodes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
import chance as chance_recipe  # noqa: E402

from torchrl_has import _keys  # noqa: E402
from torchrl_has.checkpoint import load_checkpoint  # noqa: E402
from torchrl_has.train import Trainer, config_from_dict  # noqa: E402


def test_one_chance_value_per_evaluation_of_the_run(pm_run):
    state, _ = load_checkpoint(pm_run)
    twice = [chance_recipe.chance_curve(pm_run, progress=False) for _ in range(2)]
    assert twice[0] == twice[1]  # seeded env: the same figures again
    curve = twice[0]
    assert curve["frames"] == [e["frames"] for e in state["evals"]]
    assert curve["run"] == [e["eval/success_rate"] for e in state["evals"]]
    assert len(curve["chance"]) == len(state["evals"])
    n = curve["episodes"]
    assert all(abs(c * n - round(c * n)) < 1e-9 and 0 <= c <= 1 for c in curve["chance"])
    assert len(chance_recipe.chance_curve(pm_run, 1, progress=False)["chance"]) == 1
    with pytest.raises(ValueError, match="evals must be >= 1"):
        chance_recipe.chance_curve(pm_run, 0, progress=False)


def test_the_replay_meets_the_trainers_evaluation_resets(pm_run):
    state, _ = load_checkpoint(pm_run)
    cfg = config_from_dict(state["config"])
    trainer = Trainer(cfg)
    replay = chance_recipe.evaluation_env(cfg)
    try:
        for _ in range(3):  # starts and goals of successive resets, the trainer's against the replay's
            want, got = trainer.eval_env.reset(), replay.reset()
            for key in (_keys.STATE, _keys.DESIRED_GOAL):
                torch.testing.assert_close(got[key], want[key], rtol=0, atol=0)
    finally:
        replay.close()
        trainer.close()


def test_summary_counts_by_hand():
    s = chance_recipe.summarize({"run": [0.1, 0.0, 0.2, 0.05], "chance": [0.1, 0.05, 0.1, 0.05]})
    assert (s["evaluations"], s["equal"], s["above"], s["below"]) == (4, 2, 1, 1)
    assert s["chance_mean"] == pytest.approx(0.075) and s["run_mean"] == pytest.approx(0.0875)


def test_recipe_writes_json_and_plot_and_refuses_bad_input(pm_run, tmp_path, capsys):
    out, png = tmp_path / "c.json", tmp_path / "c.png"
    assert chance_recipe.main([str(pm_run), "--evals", "2", "--out", str(out), "--plot", str(png)]) == 0
    assert "2 evaluations of" in capsys.readouterr().out
    written = json.loads(out.read_text())
    assert len(written["chance"]) == 2 and written["summary"]["evaluations"] == 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        chance_recipe.main([str(pm_run), "--evals", "0"])
    assert "--evals must be >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        chance_recipe.main([str(tmp_path)])
    assert "no checkpoint" in capsys.readouterr().err
