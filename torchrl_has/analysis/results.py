"""Results tables from training runs: per variant, mean ± std over seeds.

Reads the ``summary.json`` files that ``recipes/train.py`` writes (or copies of them under
other names, as ``docs/results/`` keeps them). The success rate of a run
is the mean over its evaluations (the paper's "success rate"); the terminal success rate
the mean over its last 10% of evaluations. The time to a success level is the first
evaluation at or above it, in env steps (:func:`steps_to_threshold`) and in training wall
clock (:func:`wall_clock_to_threshold`, recorded with each evaluation since the summaries
carry it).
"""

from __future__ import annotations

import csv
import json
import statistics
from collections import defaultdict
from pathlib import Path


_SUMMARY_KEYS = ("variant", "task", "seed", "evals")


def summary_files(root: str | Path) -> list[tuple[Path, dict]]:
    """``(path, summary)`` of every run summary below ``root``: the ``summary.json`` of each
    run directory, and copies of them under other names (the ``<variant>_s<seed>.json``
    files of ``docs/results/``); other JSON files are skipped, a broken ``summary.json`` is
    an error."""
    found = []
    for path in sorted(Path(root).rglob("*.json")):
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            if path.name == "summary.json":
                raise
            continue
        if isinstance(data, dict) and all(k in data for k in _SUMMARY_KEYS):
            found.append((path, data))
    return found


def load_summaries(root: str | Path) -> list[dict]:
    """Every run summary below ``root`` (:func:`summary_files`), sorted by (variant, task, seed)."""
    runs = [data for _, data in summary_files(root)]
    return sorted(runs, key=lambda r: (r["variant"], r["task"], r["seed"]))


def recorded_settings(run: dict) -> dict:
    """The settings a summary records by recipe key: those that differed from the defaults,
    and those whose default depends on the task at the value the run used (none for
    summaries that predate the record)."""
    info = run.get("provenance", {})
    return {**info.get("settings_differing_from_defaults", {}), **info.get("task_settings", {})}


THRESHOLD = 0.9


def _first_hit(run: dict, threshold: float) -> dict | None:
    return next((e for e in run["evals"] if e["eval/success_rate"] >= threshold), None)


def steps_to_threshold(run: dict, threshold: float = THRESHOLD) -> int | None:
    """Env steps at the run's first evaluation with success >= ``threshold`` (None: never).

    Example:
        >>> run = {"evals": [{"frames": 1000, "eval/success_rate": 0.5},
        ...                  {"frames": 2000, "eval/success_rate": 0.95}]}
        >>> steps_to_threshold(run), steps_to_threshold(run, 1.0)
        (2000, None)
    """
    hit = _first_hit(run, threshold)
    return None if hit is None else int(hit["frames"])


def wall_clock_to_threshold(run: dict, threshold: float = THRESHOLD) -> float | None:
    """Training wall clock (s) at the run's first evaluation with success >= ``threshold``:
    None if never reached, NaN if reached in a summary that predates the record."""
    hit = _first_hit(run, threshold)
    if hit is None:
        return None
    return float(hit.get("time/wall_clock_s", float("nan")))


def _per_seed(values: list, fmt) -> str:
    return " / ".join("never" if v is None else fmt(v) for v in values)


def _mean_std(values: list[float]) -> tuple[float, float]:
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


# Settings that say where a run is or what it logs, not what it learns; the task and the
# seed have their own columns.
_NOT_A_CONDITION = ("seed", "env.task", "logger.", "checkpoint.", "resume")


def _settings(run: dict) -> dict:
    """The run's settings that differ from the defaults, and those whose default depends on
    the task at the value it used (from its provenance record; none for summaries that
    predate it), less those that do not change what it learns. With the task's values a run
    at today's per-task default groups with an older run that set the same value."""
    return {k: v for k, v in recorded_settings(run).items() if not k.startswith(_NOT_A_CONDITION)}


def _conditions(runs: list[dict]) -> list[str]:
    """Per run, the settings that tell it apart from the other runs of its variant (those
    all of them share, such as a variant's own, are left out): ``"k=v k=v"``, or ``""``."""
    common: dict[str, dict] = {}
    for run in runs:
        items = {k: json.dumps(v) for k, v in _settings(run).items()}
        prev = common.get(run["variant"])
        common[run["variant"]] = items if prev is None else {k: v for k, v in prev.items() if items.get(k) == v}
    labels = []
    for run in runs:
        shared = common[run["variant"]]
        labels.append(" ".join(f"{k}={json.dumps(v) if not isinstance(v, (int, float, str)) else v}"
                               for k, v in sorted(_settings(run).items()) if k not in shared))
    return labels


def results_table(runs: list[dict]) -> list[dict]:
    """One row per (task, variant, settings): seeds, frames, success rates and speed, mean
    and std. Runs of one variant with different settings (a sweep's ``--out`` holding an
    override's runs in a subfolder, say) are different rows, never averaged together."""
    groups: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for run, condition in zip(runs, _conditions(runs)):
        groups[(run["task"], run["variant"], condition)].append(run)
    rows = []
    for (task, variant, condition), group in sorted(groups.items()):
        row = {"task": task, "variant": variant, "settings": condition, "seeds": len(group),
               "frames": min(r["frames"] for r in group)}
        for key in ("mean_success_rate", "terminal_success_rate", "final_success_rate", "fps",
                    "wall_clock_s"):
            row[key], row[key + "_std"] = _mean_std([float(r[key]) for r in group])
        # per seed, in seed order: env steps and wall clock to the first evaluation >= 0.9
        row["steps_to_0.9"] = _per_seed([steps_to_threshold(r) for r in group], lambda v: f"{v / 1000:g}k")
        row["wall_clock_to_0.9"] = _per_seed([wall_clock_to_threshold(r) for r in group], lambda v: f"{v:.0f} s")
        rows.append(row)
    return rows


def write_results(runs: list[dict], out_dir: str | Path) -> dict[str, Path]:
    """Writes ``results.csv``, ``results.md`` and ``curves.csv`` (per-seed eval curves)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = results_table(runs)
    paths = {"csv": out / "results.csv", "md": out / "results.md", "curves": out / "curves.csv"}
    with open(paths["csv"], "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "| task | variant | seeds | env steps | success rate | terminal success rate | final success rate "
        "| env steps to 0.9 per seed | wall clock to 0.9 per seed | frames/s | wall clock s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['variant']}{' ' + r['settings'] if r['settings'] else ''} | {r['seeds']} | {r['frames']} | "
            f"{r['mean_success_rate']:.2f} ± {r['mean_success_rate_std']:.2f} | "
            f"{r['terminal_success_rate']:.2f} ± {r['terminal_success_rate_std']:.2f} | "
            f"{r['final_success_rate']:.2f} ± {r['final_success_rate_std']:.2f} | "
            f"{r['steps_to_0.9']} | {r['wall_clock_to_0.9']} | "
            f"{r['fps']:.1f} ± {r['fps_std']:.1f} | "
            f"{r['wall_clock_s']:.0f} ± {r['wall_clock_s_std']:.0f} |"
        )
    paths["md"].write_text("\n".join(lines) + "\n")
    with open(paths["curves"], "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "variant", "seed", "frames", "success_rate", "return",
                         "option_length"])
        for run in runs:
            for e in run["evals"]:
                writer.writerow([run["task"], run["variant"], run["seed"], e["frames"],
                                 e["eval/success_rate"], e["eval/return"],
                                 e.get("eval/option_length", "")])
    return paths


def main(argv: list[str] | None = None) -> int:
    """``python -m torchrl_has.analysis.results ROOT [OUT]``: the table of every run below ROOT
    (a run directory or a sweep's ``--out``), printed and written to OUT (default ROOT)."""
    import argparse

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("root", type=Path, help="a run directory or a folder of them")
    parser.add_argument("out", type=Path, nargs="?", default=None, help="where to write the tables")
    args = parser.parse_args(argv)
    runs = load_summaries(args.root)
    if not runs:
        parser.error(f"no run summary below {args.root} (summary.json, or a copy of one)")
    paths = write_results(runs, args.out or args.root)
    print(paths["md"].read_text(), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
