"""Settings checks: types from the annotations, ranges, and errors under a front end's names."""

from __future__ import annotations

import dataclasses
from typing import Literal

import pytest

from torchrl_has.agents.has import HASConfig
from torchrl_has.config import OptimConfig
from torchrl_has.settings import ConfigError, check_range, check_types, describe, from_dict, matches
from torchrl_has.train import TrainConfig
from torchrl_has.settings import replace_settings


@pytest.mark.parametrize("value, hint, ok", [
    (3, int, True), (3.0, int, False), (True, int, False), ("3", int, False),
    (3, float, True), (0.5, float, True), (False, float, False), ("abc", float, False),
    (None, float | None, True), (0.1, float | None, True), ("x", float | None, False),
    ((256, 256), tuple[int, ...], True), ([8], tuple[int, ...], True), ((8, "a"), tuple[int, ...], False),
    (256, tuple[int, ...], False), (["csv"], list[str], True), ("csv", list[str], False),
    (True, bool, True), (1, bool, False), ("s", str, True), (None, str, False),
    ("a", Literal["a", "b"], True), ("c", Literal["a", "b"], False), (1, Literal[-1, 1], True),
    (True, Literal[-1, 1], False), (1.0, Literal[-1, 1], False),
])
def test_values_match_their_annotations(value, hint, ok):
    assert matches(value, hint) is ok


def test_annotations_read_as_phrases():
    assert describe(float | None) == "a number (float) or null"
    assert describe(tuple[int, ...]) == "a list of integers"
    assert describe(bool) == "true or false (bool)"
    assert describe(Literal["none", "q_gap"]) == "one of ('none', 'q_gap')"


def test_settings_read_from_nested_mappings_and_change_by_path():
    cfg = from_dict(TrainConfig, {"env": {"task": "PointMass"}, "network": {"hidden": [8, 8]},
                                  "algorithm": "hiro", "hiro": {"c": 5}})
    assert (cfg.env.task, cfg.network.hidden, cfg.hiro.c, cfg.scheduler) == ("PointMass", (8, 8), 5, None)
    with pytest.raises(ConfigError, match=r"^env\.tsak must be absent: it is not a setting, got 1$"):
        from_dict(TrainConfig, {"env": {"tsak": 1}})
    changed = replace_settings(cfg, {"hiro.c": 7, "env.num_envs": 2})
    assert (changed.hiro.c, changed.env.num_envs, changed.env.task, cfg.hiro.c) == (7, 2, "PointMass", 5)
    with pytest.raises(ConfigError, match="tsak"):
        replace_settings(cfg, {"tsak": 1})
    # another algorithm's section, from its defaults; the one left behind at its defaults goes
    hrac = replace_settings(TrainConfig(), {"algorithm": "hiro", "hiro.adjacency": True})
    assert (hrac.hiro.adjacency, hrac.hiro.c, hrac.scheduler) == (True, 10, None)


def test_the_first_mistyped_field_is_named_with_its_value_and_type():
    with pytest.raises(ConfigError) as err:
        check_types(dataclasses.replace(OptimConfig(), lr="abc"))
    assert (err.value.field, err.value.value, err.value.expected) == ("lr", "abc", "a number (float)")
    assert str(err.value) == "lr must be a number (float), got 'abc'"
    # nested settings are named by their path, the recipe's key
    with pytest.raises(ConfigError, match=r"^scheduler\.k must be an integer, got 'abc'$"):
        replace_settings(TrainConfig(), {"scheduler.k": "abc"}).validate()
    with pytest.raises(ConfigError, match=r"^optim\.lr must be a number \(float\), got 'abc'$"):
        replace_settings(HASConfig(), {"optim.lr": "abc"}).validate()
    with pytest.raises(ConfigError, match=r"^her\.enabled must be true or false \(bool\), got 'yes'$"):
        replace_settings(TrainConfig(), {"her.enabled": "yes"}).validate()
    with pytest.raises(ConfigError, match=r"^seed must be an integer, got 'abc'$"):
        replace_settings(TrainConfig(), {"seed": "abc"}).validate()


@pytest.mark.parametrize("value, kwargs, phrase", [
    (-5, dict(low=0, high=1), r"in \[0, 1\]"),
    (0, dict(low=0, high=1, low_open=True), r"in \(0, 1\]"),
    (-5, dict(low=0), ">= 0"),
    (0, dict(low=0, low_open=True), "> 0"),
    (2, dict(high=2, high_open=True), "< 2"),
])
def test_ranges_are_phrased_with_their_bounds(value, kwargs, phrase):
    with pytest.raises(ConfigError, match=f"^x must be {phrase}, got {value}$"):
        check_range("x", value, **kwargs)


def test_in_range_values_pass_and_nan_does_not():
    check_range("x", 0.5, 0, 1)
    check_range("x", 1, 0, 1, low_open=True)
    with pytest.raises(ConfigError):
        check_range("x", float("nan"), 0, 1)


def test_an_error_is_renamed_with_the_settings_it_names():
    err = ConfigError("warmup_frames", 900, "< total_frames (500)", related=("total_frames",))
    renamed = err.renamed({"warmup_frames": "collector.warmup_frames", "total_frames": "collector.total_frames"})
    assert str(renamed) == "collector.warmup_frames must be < collector.total_frames (500), got 900"
    # whole names only: k is not the k of k_max
    nested = ConfigError("k", 0, "<= k_max and k > 0", related=("k",)).within("agent")
    assert str(nested) == "agent.k must be <= k_max and agent.k > 0, got 0"
    assert isinstance(renamed, ValueError)
