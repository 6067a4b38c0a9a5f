"""Retired settings: a run recorded at the value the code now has still reads, any other
value is refused by name with the commit that still has the setting."""

from __future__ import annotations

import copy
import dataclasses
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from torchrl_has.settings import ConfigError
from torchrl_has.train import TrainConfig, config_from_dict
from torchrl_has.train.config import RETIRED

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
from utils import make_train_config  # noqa: E402


def _other(value):
    """A value the retired setting never behaved like today."""
    if isinstance(value, bool):
        return not value
    return 6 if value is None else f"not_{value}"


def _with(d: dict, path: str, value) -> dict:
    d = copy.deepcopy(d)
    *parents, leaf = path.split(".")
    node = d
    for part in parents:
        node = node[part]
    node[leaf] = value
    return d


@pytest.mark.parametrize("key", sorted(RETIRED))
def test_a_checkpoint_config_with_a_retired_setting_at_its_kept_value_reads(key):
    retired = RETIRED[key]
    saved = _with(dataclasses.asdict(TrainConfig()), retired.field, retired.value)
    assert config_from_dict(saved) == TrainConfig()
    with pytest.raises(ConfigError) as err:
        config_from_dict(_with(saved, retired.field, _other(retired.value)))
    assert err.value.field == key and f"retired after commit {retired.last_commit}" in str(err.value)


@pytest.mark.parametrize("key", sorted(RETIRED))
def test_the_recipe_drops_a_retired_setting_at_its_kept_value_and_refuses_others(key):
    retired = RETIRED[key]
    with initialize_config_dir(str(ROOT / "recipes"), version_base="1.3"):
        kept = compose("config", overrides=[f"+{key}={_yaml(retired.value)}"])
        other = compose("config", overrides=[f"+{key}={_yaml(_other(retired.value))}"])
        plain = compose("config")
    assert make_train_config(kept) == make_train_config(plain)
    with pytest.raises(ConfigError, match=f"^{key} must be absent or .*retired after commit {retired.last_commit}"):
        make_train_config(other)


def _yaml(value) -> str:
    return "null" if value is None else str(value).lower() if isinstance(value, bool) else str(value)
