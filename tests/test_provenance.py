"""What a run was measured on: commit, packages, machine and the settings that differ."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from torchrl_has.provenance import code_version, differing_settings, package_versions, provenance
from torchrl_has.agents.hiro import HIROConfig
from torchrl_has.train import TrainConfig
from torchrl_has.settings import replace_settings

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
from utils import write_summary  # noqa: E402


def test_the_checkout_names_its_commit_and_a_copy_without_history_its_commit_file(tmp_path):
    here = code_version(ROOT)
    if (ROOT / ".git").exists():
        assert re.fullmatch(r"[0-9a-f]{40}", here["commit"]) and isinstance(here["dirty"], bool)
    (tmp_path / "COMMIT").write_text("abc1234\n")
    assert code_version(tmp_path) == {"commit": "abc1234", "dirty": None}
    assert code_version(tmp_path / "nothing") == {"commit": None, "dirty": None}


def test_versions_and_differing_settings():
    versions = package_versions()
    assert versions["torch"].startswith("2.") and versions["torchrl"] and versions["mujoco"]
    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "seed": 3, "optim.lr": 1e-3})
    assert differing_settings(cfg, TrainConfig()) == {"env.task": "PointMass", "seed": 3, "optim.lr": 1e-3}
    assert differing_settings(TrainConfig(), TrainConfig()) == {}
    assert set(provenance()) == {"code", "packages", "machine"}


def test_the_summary_carries_its_provenance_by_recipe_key(tmp_path):
    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "seed": 2, "optim.lr": 1e-3, "collector.total_frames": 500})
    result = {"final": {"frames": 500}, "evals": [{"frames": 500, "eval/success_rate": 0.5, "eval/return": -1.0}]}
    summary = json.loads(json.dumps(write_summary(tmp_path, "has", cfg, result)))
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    info = summary["provenance"]
    assert info["machine"]["cpu_count"] >= 1 and "torch" in info["packages"]
    assert info["settings_differing_from_defaults"] == {
        "env.task": "PointMass", "seed": 2, "optim.lr": 1e-3, "collector.total_frames": 500}
    # another algorithm's run: its algorithm and its own sections against their defaults
    hrac = TrainConfig(algorithm="hiro", hiro=HIROConfig(adjacency=True))
    info = write_summary(tmp_path, "hrac", hrac, result)["provenance"]
    assert info["settings_differing_from_defaults"] == {"algorithm": "hiro", "hiro.adjacency": True}


def test_a_setting_at_its_tasks_default_does_not_differ_and_its_value_is_recorded(tmp_path):
    # low_level.action_scale's default is the task's (1.0 on the point tasks, 0.5 on Fetch)
    result = {"final": {"frames": 500}, "evals": []}
    point = replace_settings(TrainConfig(), {"env.task": "PointMass", "low_level.action_scale": 1.0})
    assert write_summary(tmp_path, "has", point, result)["provenance"]["settings_differing_from_defaults"] == {
        "env.task": "PointMass"}
    half = replace_settings(point, {"low_level.action_scale": 0.5})
    assert write_summary(tmp_path, "has", half, result)["provenance"]["settings_differing_from_defaults"] == {
        "env.task": "PointMass", "low_level.action_scale": 0.5}
    # ... and the value it took is recorded either way, beside the differing settings
    assert write_summary(tmp_path, "has", point, result)["provenance"]["task_settings"] == {
        "low_level.action_scale": 1.0}
    assert write_summary(tmp_path, "has", half, result)["provenance"]["task_settings"] == {
        "low_level.action_scale": 0.5}
    fetch = replace_settings(TrainConfig(), {"env.task": "FetchReach"})
    assert write_summary(tmp_path, "has", fetch, result)["provenance"]["task_settings"] == {
        "low_level.action_scale": 0.5}
    # flat SAC has no such setting
    sac = replace_settings(TrainConfig(algorithm="sac"), {"env.task": "PointMass"})
    assert write_summary(tmp_path, "sac", sac, result)["provenance"]["task_settings"] == {}
