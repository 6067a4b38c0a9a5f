"""Runs recorded by older code still read, and retired settings: a run recorded at the value
the code now has reads, any other value is refused by name with the commit that still has
the setting.

``tests/data/a82926a/``: the configs that the code of commit a82926a (the last with the flat
checkpoint config and every algorithm's sections in every run) wrote for three runs: the
checkpoint's ``config`` (``*.checkpoint_config.json``) and the run's
``.hydra/config.yaml`` (``*.hydra_config.yaml``).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_has.settings import ConfigError
from torchrl_has.train import TrainConfig, config_from_dict
from torchrl_has.train.config import RETIRED, is_legacy, legacy_horizon

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "a82926a"
sys.path.insert(0, str(ROOT / "recipes"))
from utils import load_config  # noqa: E402

# the runs of DATA: variant -> the overrides they were composed with
RECORDED = {"has_her": [], "hrac": ["env.task=PointMass", "hiro.c=5"], "sacr": ["seed=3"]}


def _compose(*overrides: str):
    with initialize_config_dir(str(ROOT / "recipes"), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def _other(value):
    """A value the retired setting never behaved like today."""
    if isinstance(value, bool):
        return not value
    return 6 if value is None else f"not_{value}"


def _yaml(value) -> str:
    return "null" if value is None else str(value).lower() if isinstance(value, bool) else str(value)


def _with(d: dict, path: str, value) -> dict:
    d = copy.deepcopy(d)
    *parents, leaf = path.split(".")
    node = d
    for part in parents:
        node = node.setdefault(part, {})
    node[leaf] = value
    return d


@pytest.mark.parametrize("variant", sorted(RECORDED))
def test_an_old_checkpoint_config_reads_as_the_run_it_was(variant):
    saved = json.loads((DATA / f"{variant}.checkpoint_config.json").read_text())
    assert is_legacy(saved)
    now = load_config(_compose(f"variant={variant}", *RECORDED[variant])).train_config()
    # the old code wrote the skills' action box as a number; it is the task's value now
    assert config_from_dict(saved) == now.resolved()
    assert legacy_horizon(saved) == now.collector.total_frames


@pytest.mark.parametrize("variant", sorted(RECORDED))
def test_an_old_run_directory_config_reads_as_the_run_it_was(variant):
    recorded = OmegaConf.create(yaml.safe_load((DATA / f"{variant}.hydra_config.yaml").read_text()))
    assert "moc" in recorded and "scheduler" in recorded  # every section, whatever the algorithm
    now = load_config(_compose(f"variant={variant}", *RECORDED[variant])).resolved()
    assert load_config(recorded, recorded=True).resolved() == now
    # a setting of another algorithm's section, which the old code ignored: dropped from a
    # recorded config, refused in a live one
    other = "hiro.c" if variant != "hrac" else "scheduler.k"
    OmegaConf.update(recorded, other, 7)
    assert load_config(recorded, recorded=True).resolved() == now
    # sacr's old file also holds low_level.action_scale=0.5, no longer the default (the
    # task's, unset), and the first foreign setting is named
    named = "low_level.action_scale" if variant == "sacr" else other
    with pytest.raises(ConfigError, match=f"^{named} must be absent with algorithm="):
        load_config(recorded)


@pytest.mark.parametrize("key", sorted(RETIRED))
def test_an_old_checkpoint_with_a_retired_setting_reads_at_its_kept_value_only(key):
    retired = RETIRED[key]
    saved = json.loads((DATA / "has_her.checkpoint_config.json").read_text())
    assert config_from_dict(_with(saved, retired.field, retired.value)) == config_from_dict(saved)
    with pytest.raises(ConfigError) as err:
        config_from_dict(_with(saved, retired.field, _other(retired.value)))
    assert err.value.field == key and f"retired after commit {retired.last_commit}" in str(err.value)


@pytest.mark.parametrize("key", sorted(RETIRED))
def test_a_config_of_now_with_a_retired_setting_reads_at_its_kept_value_only(key):
    retired = RETIRED[key]
    saved = dataclasses.asdict(TrainConfig(algorithm=key.split(".")[0] if key.startswith("moc.") else "has"))
    assert config_from_dict(_with(saved, key, retired.value)) == config_from_dict(saved)
    with pytest.raises(ConfigError, match=f"^{key} must be absent or "):
        config_from_dict(_with(saved, key, _other(retired.value)))


@pytest.mark.parametrize("key", sorted(RETIRED))
def test_the_recipe_drops_a_retired_setting_at_its_kept_value_and_refuses_others(key):
    retired = RETIRED[key]
    variant = ["variant=moc"] if key.startswith("moc.") else []
    kept = _compose(*variant, f"+{key}={_yaml(retired.value)}")
    other = _compose(*variant, f"+{key}={_yaml(_other(retired.value))}")
    assert load_config(kept) == load_config(_compose(*variant))
    with pytest.raises(ConfigError, match=f"^{key} must be absent or .*retired after commit {retired.last_commit}"):
        load_config(other)
