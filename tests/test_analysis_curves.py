"""Learning curves, Table 2 and option length from run logs: the numbers, the files, the recipe."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from torchrl_has.analysis.curves import (
    EVAL_OPTION_LENGTH,
    SUCCESS,
    RunLog,
    aggregate_curves,
    aggregate_scalars,
    config_label,
    load_runs,
    metric_curves,
    plot_option_length,
    plot_success_curves,
    read_scalar_csv,
    terminal_success,
    terminal_success_table,
    write_terminal_table,
)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
import plot_curves  # noqa: E402

VARIANTS = ("has", "has_incentive", "sac")
TASKS = ("FetchReach", "FetchPush")
SEEDS = (0, 1, 2)
N_EVALS = 20
EVERY = 1000


def _evals(rng: np.random.Generator, variant: str, frames: np.ndarray) -> list[dict]:
    success = np.clip(np.linspace(0, 1, len(frames)) + rng.normal(0, 0.1, len(frames)), 0, 1)
    evals = []
    for f, s in zip(frames, success):
        e = {"frames": int(f), SUCCESS: float(s), "eval/return": -float(1 - s),
             "eval/episode_length": 50.0}
        if variant != "sac":
            e[EVAL_OPTION_LENGTH] = float(3 + rng.uniform(0, 4))
            e["eval/switch_rate"] = 0.5
        evals.append(e)
    return evals


def _write_run(run_dir: Path, variant: str, task: str, seed: int, evals: list[dict], *,
               summary: bool = True, k: int = 3, train_option_length: np.ndarray | None = None,
               option_dim: int = 6) -> None:
    run_dir.mkdir(parents=True)
    (run_dir / ".hydra").mkdir()
    (run_dir / ".hydra" / "config.yaml").write_text(
        f"variant_name: {variant}\nseed: {seed}\nenv:\n  task: {task}\n"
        f"scheduler:\n  k: {k}\n  option_dim: {option_dim}\n")
    scalars = run_dir / "csv" / f"{variant}_{task}_s{seed}" / "scalars"
    if summary:
        (run_dir / "summary.json").write_text(json.dumps({
            "variant": variant, "task": task, "seed": seed, "frames": evals[-1]["frames"],
            "evals": evals}))
    else:  # a run still going: only the CSV logs
        (scalars / "eval").mkdir(parents=True)
        for key in (SUCCESS, EVAL_OPTION_LENGTH):
            with open(scalars / f"{key}.csv", "w") as f:
                for e in evals:
                    if key in e:
                        f.write(f"{e['frames']},{e[key]}\n")
    if train_option_length is not None:
        (scalars / "has").mkdir(parents=True, exist_ok=True)
        with open(scalars / "has" / "option_length.csv", "w") as f:
            for step, value in train_option_length:
                f.write(f"{int(step)},{value}\n")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> dict:
    """A synthetic sweep: 3 variants x 2 tasks x 3 seeds, 20 evaluations each."""
    root = tmp_path_factory.mktemp("sweep")
    rng = np.random.default_rng(0)
    frames = np.arange(1, N_EVALS + 1) * EVERY
    truth = {}
    for variant in VARIANTS:
        for task in TASKS:
            for seed in SEEDS:
                evals = _evals(rng, variant, frames)
                train_ol = None
                if variant != "sac":
                    steps = np.arange(50, N_EVALS * EVERY + 1, 50)
                    train_ol = np.stack([steps, 3 + rng.uniform(0, 5, len(steps))], 1)
                _write_run(root / task / f"{variant}_s{seed}", variant, task, seed, evals,
                           train_option_length=train_ol)
                truth[(task, variant, seed)] = evals
    return {"root": root, "truth": truth, "frames": frames}


def test_load_runs_reads_every_summary(sweep):
    runs = load_runs(sweep["root"])
    assert len(runs) == len(VARIANTS) * len(TASKS) * len(SEEDS)
    assert all(r.complete for r in runs)
    for r in runs:
        assert r.evals == sweep["truth"][(r.task, r.variant, r.seed)]
        assert r.k == 3


def test_curve_mean_and_std_over_seeds_are_numpys(sweep):
    curves = metric_curves(load_runs(sweep["root"]), SUCCESS)
    assert set(curves) == {(t, v) for t in TASKS for v in VARIANTS}
    for (task, variant), c in curves.items():
        values = np.array([[e[SUCCESS] for e in sweep["truth"][(task, variant, s)]] for s in SEEDS])
        np.testing.assert_array_equal(c.frames, sweep["frames"])  # same frames: no interpolation
        np.testing.assert_allclose(c.mean, values.mean(0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(c.std, values.std(0, ddof=1), rtol=0, atol=1e-12)
        assert c.n_seeds == len(SEEDS)


def test_seeds_with_different_eval_frames_are_interpolated_on_the_overlap():
    a = (np.array([0, 100, 200, 300]), np.array([0.0, 0.2, 0.4, 0.6]))
    b = (np.array([50, 250, 450]), np.array([1.0, 0.0, 1.0]))
    c = aggregate_curves([a, b])
    # union of both seeds' frames inside [max first, min last] = [50, 300]
    np.testing.assert_array_equal(c.frames, [50, 100, 200, 250, 300])
    expect = np.stack([np.interp(c.frames, *a), np.interp(c.frames, *b)])
    np.testing.assert_allclose(c.values, expect)
    np.testing.assert_allclose(c.mean, expect.mean(0))
    np.testing.assert_allclose(c.std, expect.std(0, ddof=1))

    by_index = aggregate_curves([a, b], align="index")
    np.testing.assert_allclose(by_index.frames, [25, 175, 325])
    np.testing.assert_allclose(by_index.mean, [0.5, 0.1, 0.7])
    assert len(aggregate_curves([(np.array([0, 1]), np.ones(2)), (np.array([5, 6]), np.ones(2))]).frames) == 0
    with pytest.raises(ValueError, match="align"):
        aggregate_curves([a], align="nearest")


def test_one_seed_has_zero_std():
    c = aggregate_curves([(np.array([1, 2]), np.array([0.5, 1.0]))])
    np.testing.assert_array_equal(c.std, [0.0, 0.0])


def test_terminal_table_is_the_mean_over_seeds_of_the_last_tenth(sweep, tmp_path):
    table = terminal_success_table(load_runs(sweep["root"]))
    assert table["tasks"] == list(TASKS)
    assert [r["variant"] for r in table["rows"]] == list(VARIANTS)  # the paper's order
    tail = math.ceil(0.1 * N_EVALS)  # 2 of 20
    for row in table["rows"]:
        means = []
        for task in TASKS:
            per_seed = [np.mean([e[SUCCESS] for e in sweep["truth"][(task, row["variant"], s)]][-tail:])
                        for s in SEEDS]
            cell = row["cells"][task]
            assert cell["mean"] == pytest.approx(np.mean(per_seed), abs=1e-12)
            assert cell["std"] == pytest.approx(np.std(per_seed, ddof=1), abs=1e-12)
            assert cell["seeds"] == len(SEEDS)
            means.append(np.mean(per_seed))
        assert row["average"] == pytest.approx(np.mean(means), abs=1e-12)

    paths = write_terminal_table(table, tmp_path)
    rows = list(csv.DictReader(open(paths["csv"])))
    assert [r["variant"] for r in rows] == list(VARIANTS)
    first = table["rows"][0]
    assert float(rows[0]["FetchPush"]) == pytest.approx(first["cells"]["FetchPush"]["mean"], abs=1e-4)
    assert float(rows[0]["average"]) == pytest.approx(first["average"], abs=1e-4)
    md = paths["md"].read_text()
    assert md.splitlines()[0] == "| variant | FetchReach | FetchPush | average |"
    assert "| HAS-incentive |" in md and "**" in md  # paper names, best in bold


def test_terminal_success_matches_the_trainers_figure():
    # Trainer.final_figures: tail = max(1, ceil(0.1 * n))
    assert terminal_success([0.2]) == 0.2
    assert terminal_success([0.0] * 10 + [1.0]) == pytest.approx(0.5)  # 11 evals: last 2
    assert math.isnan(terminal_success([]))


def test_variant_missing_a_task_is_averaged_over_what_it_ran(tmp_path):
    ev = [{"frames": 1, SUCCESS: 1.0}]
    runs = [RunLog(tmp_path, "has", "FetchReach", 0, ev),
            RunLog(tmp_path, "has", "FetchPush", 0, [{"frames": 1, SUCCESS: 0.5}]),
            RunLog(tmp_path, "sac", "FetchReach", 0, ev)]
    rows = {r["variant"]: r for r in terminal_success_table(runs)["rows"]}
    assert rows["has"]["average"] == 0.75 and rows["has"]["tasks_run"] == 2
    assert rows["sac"]["average"] == 1.0 and rows["sac"]["tasks_run"] == 1
    md = write_terminal_table(terminal_success_table(runs), tmp_path)["md"].read_text()
    assert "(1 of 2 tasks)" in md and "–" in md


def test_runs_in_progress_are_read_from_csv_logs(tmp_path):
    rng = np.random.default_rng(1)
    frames = np.arange(1, 6) * 500
    evals = _evals(rng, "has", frames)
    _write_run(tmp_path / "going", "has", "FetchSlide", 4, evals, summary=False)
    (run,) = load_runs(tmp_path)
    assert not run.complete and (run.variant, run.task, run.seed) == ("has", "FetchSlide", 4)
    f, v = run.eval_curve(SUCCESS)
    np.testing.assert_array_equal(f, frames)
    np.testing.assert_allclose(v, [e[SUCCESS] for e in evals])
    np.testing.assert_allclose(run.eval_curve(EVAL_OPTION_LENGTH)[1], [e[EVAL_OPTION_LENGTH] for e in evals])
    assert load_runs(tmp_path, include_incomplete=False) == []


def test_scalar_csv_keeps_the_last_value_of_a_repeated_step(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("100,1.0\n200,2.0\n150,9.0\n200,4.0\n300,")  # resumed, then a torn line
    np.testing.assert_array_equal(read_scalar_csv(path), [[100, 1.0], [150, 9.0], [200, 4.0]])


def test_training_scalars_are_binned_then_averaged_over_seeds():
    steps = np.arange(1, 101, dtype=float)
    a = np.stack([steps, np.ones(100)], 1)
    b = np.stack([steps, steps], 1)
    c = aggregate_scalars([a, b], bins=4)
    edges = np.linspace(1, 100, 5)
    idx = np.clip(np.searchsorted(edges, steps, side="right") - 1, 0, 3)
    b_means = np.array([steps[idx == i].mean() for i in range(4)])
    np.testing.assert_allclose(c.mean, (1 + b_means) / 2)
    np.testing.assert_allclose(c.std, np.std(np.stack([np.ones(4), b_means]), 0, ddof=1))
    np.testing.assert_allclose(c.frames, (edges[:-1] + edges[1:]) / 2)


def test_config_label_splits_the_parametric_ablation(tmp_path):
    ev = _evals(np.random.default_rng(2), "has", np.array([1000]))
    for dim in (2, 6):
        _write_run(tmp_path / f"dim{dim}", "has", "FetchPush", 0, ev, option_dim=dim)
    runs = load_runs(tmp_path, label=config_label(["scheduler.option_dim"]))
    assert [r.label for r in runs] == ["has+dim=2", "has+dim=6"]
    md = write_terminal_table(terminal_success_table(runs), tmp_path)["md"].read_text()
    assert "| HAS+dim=2 |" in md
    # flat SAC has no option dimension to label it with
    sac = RunLog(Path("."), "sac", "FetchPush", 0, [], {"algorithm": "sac", "scheduler": {"option_dim": 6}})
    assert config_label(["scheduler.option_dim", "seed"])(sac) == "sac+seed=None"
    # a run of another algorithm holds no scheduler section at all
    hiro = RunLog(Path("."), "hrac", "FetchPush", 0, [], {"algorithm": "hiro", "hiro": {"c": 5}})
    assert config_label(["scheduler.option_dim", "hiro.c"])(hiro) == "hrac+c=5"


def test_summary_copies_are_runs_labelled_by_the_settings_they_recorded(tmp_path):
    # docs/results/ keeps <override>_<variant>_s<seed>.json copies, without configs or logs
    ev = _evals(np.random.default_rng(3), "has", np.array([1000, 2000]))

    def copy(name, variant, seed, differing, task_settings):
        summary = {"variant": variant, "task": "PointMassFar", "seed": seed, "evals": ev,
                   "provenance": {"settings_differing_from_defaults": differing,
                                  "task_settings": task_settings}}
        (tmp_path / name).write_text(json.dumps(summary))

    copy("has_s0.json", "has", 0, {}, {"low_level.action_scale": 1.0})
    copy("option_dim6_has_s0.json", "has", 0, {"scheduler.option_dim": 6}, {"low_level.action_scale": 1.0})
    copy("sac_s0.json", "sac", 0, {"algorithm": "sac"}, {})
    (tmp_path / "chance.json").write_text(json.dumps({"zero": 0.0}))
    runs = load_runs(tmp_path, label=config_label(["scheduler.option_dim", "low_level.action_scale"]))
    assert [r.label for r in runs] == ["has+dim=6+action_scale=1.0", "has+dim=default+action_scale=1.0", "sac"]
    assert all(r.settings_only and r.complete and len(r.evals) == 2 for r in runs)


def _check_png(path: Path, min_size: tuple[int, int] = (300, 200)) -> None:
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size[0] >= min_size[0] and im.size[1] >= min_size[1]
        assert len(set(im.convert("L").getdata())) > 10  # something was drawn


def test_figures_are_valid_pngs(sweep, tmp_path):
    runs = load_runs(sweep["root"])
    _check_png(plot_success_curves(runs, tmp_path / "s.png"))
    png = plot_option_length(runs, tmp_path / "o.png")
    _check_png(png)
    with Image.open(png) as im:  # two rows (evaluation, training) of two task panels
        assert im.size[1] > im.size[0] * 0.6
    flat = [r for r in runs if r.variant == "sac"]
    for r in flat:  # flat SAC logs no option length at all
        assert not r.scalar("has/option_length").size
    with pytest.raises(ValueError, match="option length"):
        plot_option_length(flat, tmp_path / "none.png")


def test_recipe_writes_figures_and_tables(sweep, tmp_path, capsys):
    out = tmp_path / "figs"
    assert plot_curves.main([str(sweep["root"]), "--out", str(out)]) == 0
    for name in ("success_curves.png", "option_length.png"):
        _check_png(out / name)
    assert (out / "terminal_success.md").read_text().startswith("| variant |")
    rows = list(csv.DictReader(open(out / "curves_aggregated.csv")))
    has_reach = [r for r in rows if r["metric"] == SUCCESS and r["task"] == "FetchReach"
                 and r["variant"] == "has"]
    values = np.array([[e[SUCCESS] for e in sweep["truth"][("FetchReach", "has", s)]] for s in SEEDS])
    np.testing.assert_allclose([float(r["mean"]) for r in has_reach], values.mean(0), atol=1e-5)
    assert {r["metric"] for r in rows} == {SUCCESS, EVAL_OPTION_LENGTH, "has/option_length"}
    assert "18 run(s)" in capsys.readouterr().out
    assert plot_curves.main([str(tmp_path / "empty")]) == 1


def test_every_variant_has_a_legend_name():
    from torchrl_has.analysis.curves import PAPER_NAMES
    variants = {p.stem for p in (Path(__file__).parents[1] / "recipes" / "variant").glob("*.yaml")}
    assert variants - set(PAPER_NAMES) == set()


def test_success_band_stays_within_zero_and_one(tmp_path, monkeypatch):
    import matplotlib.axes
    # seeds at 1, 1 and 0: mean 0.67, std 0.58 over seeds, so an unclipped band reaches 1.24
    for seed, value in enumerate((1.0, 1.0, 0.0)):
        evals = [{"frames": f, SUCCESS: value} for f in (1000, 2000)]
        _write_run(tmp_path / "runs" / f"sac_s{seed}", "sac", "FetchReach", seed, evals)
    bands = []
    draw = matplotlib.axes.Axes.fill_between
    monkeypatch.setattr(matplotlib.axes.Axes, "fill_between",
                        lambda self, x, low, high, **kw: bands.append((low, high)) or draw(self, x, low, high, **kw))
    plot_success_curves(load_runs(tmp_path / "runs"), tmp_path / "s.png")
    (low, high), = bands
    np.testing.assert_allclose(high, [1.0, 1.0])
    np.testing.assert_allclose(low, [2 / 3 - np.std([1, 1, 0], ddof=1)] * 2)
