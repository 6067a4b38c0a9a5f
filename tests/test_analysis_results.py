"""Results tables from run summaries: per variant, mean and std over seeds, by hand."""

from __future__ import annotations

import json

import pytest

from torchrl_has.analysis.results import (
    load_summaries,
    results_table,
    steps_to_threshold,
    wall_clock_to_threshold,
    write_results,
)


def _summary(variant, seed, mean, terminal, final, fps, wall):
    return {"variant": variant, "task": "FetchReach", "seed": seed, "frames": 3000,
            "mean_success_rate": mean, "terminal_success_rate": terminal, "final_success_rate": final,
            "fps": fps, "wall_clock_s": wall,
            "evals": [{"frames": 3000, "eval/success_rate": final, "eval/return": -1.0}]}


def test_rows_are_means_and_sample_stds_over_seeds(tmp_path):
    for seed, (m, t, f, fps, wall) in enumerate([(0.2, 0.5, 0.4, 50.0, 60.0), (0.4, 0.9, 1.0, 70.0, 40.0)]):
        d = tmp_path / f"has_s{seed}"
        d.mkdir()
        (d / "summary.json").write_text(json.dumps(_summary("has", seed, m, t, f, fps, wall)))
    (tmp_path / "sac_s0").mkdir()
    (tmp_path / "sac_s0" / "summary.json").write_text(json.dumps(_summary("sac", 0, 1.0, 1.0, 1.0, 80.0, 30.0)))
    runs = load_summaries(tmp_path)
    assert [(r["variant"], r["seed"]) for r in runs] == [("has", 0), ("has", 1), ("sac", 0)]
    has, sac = results_table(runs)
    assert has["seeds"] == 2 and has["terminal_success_rate"] == pytest.approx(0.7)
    assert has["terminal_success_rate_std"] == pytest.approx(0.2828427, abs=1e-6)  # |0.9 - 0.5| / sqrt 2
    assert has["wall_clock_s"] == pytest.approx(50.0) and sac["fps_std"] == 0.0
    md = write_results(runs, tmp_path / "out")["md"].read_text().splitlines()
    assert md[0].endswith("| final success rate | env steps to 0.9 per seed | wall clock to 0.9 per seed "
                          "| frames/s | wall clock s |")
    # seed 1's one evaluation (1.0) is past 0.9, in a summary without the wall clock record
    assert md[2] == ("| FetchReach | has | 2 | 3000 | 0.30 ± 0.14 | 0.70 ± 0.28 | 0.70 ± 0.42 "
                     "| never / 3k | never / nan s | 60.0 ± 14.1 | 50 ± 14 |")


def test_steps_and_wall_clock_to_a_success_level_read_the_first_evaluation_at_it():
    run = {"evals": [{"frames": 1000, "eval/success_rate": 0.85, "time/wall_clock_s": 10.0},
                     {"frames": 2000, "eval/success_rate": 0.9, "time/wall_clock_s": 21.5},
                     {"frames": 3000, "eval/success_rate": 0.2, "time/wall_clock_s": 33.0}]}
    assert steps_to_threshold(run) == 2000 and wall_clock_to_threshold(run) == 21.5
    assert steps_to_threshold(run, 0.8) == 1000 and wall_clock_to_threshold(run, 0.8) == 10.0
    assert steps_to_threshold(run, 0.95) is None and wall_clock_to_threshold(run, 0.95) is None


def test_runs_of_one_variant_with_different_settings_are_different_rows(tmp_path):
    def run(seed, settings):
        s = _summary("has", seed, 0.5, 0.5, 0.5, 50.0, 60.0)
        s["provenance"] = {"settings_differing_from_defaults": settings}
        return s

    shared = {"env.task": "PointMassFar", "seed": 1, "collector.total_frames": 30000, "logger.backends": ["csv"]}
    runs = [run(0, {**shared, "seed": 0}), run(1, shared),
            run(0, {**shared, "seed": 0, "low_level.action_scale": 1.0}),
            run(1, {**shared, "low_level.input": "observation", "scheduler.option_dim": 6})]
    rows = results_table(runs)
    # the settings every run of the variant shares, and the seed, the task and the logger, are
    # not conditions; the others are, one row each
    assert [(r["settings"], r["seeds"]) for r in rows] == [
        ("", 2), ("low_level.action_scale=1.0", 1), ("low_level.input=observation scheduler.option_dim=6", 1)]
    md = write_results(runs, tmp_path)["md"].read_text().splitlines()
    assert md[3].startswith("| FetchReach | has low_level.action_scale=1.0 | 1 |")
    # summaries without a provenance record group by variant, as before
    assert [r["seeds"] for r in results_table([_summary("has", 0, 0, 0, 0, 1, 1), _summary("has", 1, 0, 0, 0, 1, 1)])] == [2]


def test_a_run_at_its_tasks_default_groups_with_an_older_run_that_set_the_same_value():
    # a setting whose default depends on the task is recorded at the value the run used
    # ("task_settings"); an older summary has only the settings that differed then
    older = _summary("has", 0, 0.5, 0.5, 0.5, 50.0, 60.0)
    older["provenance"] = {"settings_differing_from_defaults": {"low_level.action_scale": 1.0}}
    newer = _summary("has", 1, 0.5, 0.5, 0.5, 50.0, 60.0)
    newer["provenance"] = {"settings_differing_from_defaults": {}, "task_settings": {"low_level.action_scale": 1.0}}
    before = _summary("has", 2, 0.1, 0.1, 0.1, 50.0, 60.0)
    before["provenance"] = {"settings_differing_from_defaults": {}}
    rows = results_table([older, newer, before])
    assert [(r["settings"], r["seeds"]) for r in rows] == [("", 1), ("low_level.action_scale=1.0", 2)]


def test_copies_of_summaries_under_other_names_are_read_and_other_json_skipped(tmp_path):
    # the docs/results/ folders hold summaries as <variant>_s<seed>.json beside other JSON
    (tmp_path / "has_s0.json").write_text(json.dumps(_summary("has", 0, 0.2, 0.5, 0.4, 50.0, 60.0)))
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "option_dim6_has_s1.json").write_text(json.dumps(_summary("has", 1, 0.4, 0.9, 1.0, 70.0, 40.0)))
    (tmp_path / "chance.json").write_text(json.dumps({"task": "FetchReach", "zero": 0.0}))
    (tmp_path / "notes.json").write_text("not json")
    assert [(r["variant"], r["seed"]) for r in load_summaries(tmp_path)] == [("has", 0), ("has", 1)]
    # a broken summary.json is an error, not a run left out
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "summary.json").write_text("{")
    with pytest.raises(json.JSONDecodeError):
        load_summaries(tmp_path)
