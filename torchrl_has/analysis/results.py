"""Results tables from training runs: per variant, mean ± std over seeds.

Reads the ``summary.json`` files that ``recipes/train.py`` writes. The success rate of a run
is the mean over its evaluations (the paper's "success rate"); the terminal success rate
the mean over its last 10% of evaluations.
"""

from __future__ import annotations

import csv
import json
import statistics
from collections import defaultdict
from pathlib import Path


def load_summaries(root: str | Path) -> list[dict]:
    """Every ``summary.json`` below ``root``, sorted by (variant, task, seed)."""
    runs = [json.loads(p.read_text()) for p in Path(root).rglob("summary.json")]
    return sorted(runs, key=lambda r: (r["variant"], r["task"], r["seed"]))


def _mean_std(values: list[float]) -> tuple[float, float]:
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


def results_table(runs: list[dict]) -> list[dict]:
    """One row per (task, variant): seeds, frames, success rates and speed, mean and std."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for run in runs:
        groups[(run["task"], run["variant"])].append(run)
    rows = []
    for (task, variant), group in sorted(groups.items()):
        row = {"task": task, "variant": variant, "seeds": len(group),
               "frames": min(r["frames"] for r in group)}
        for key in ("mean_success_rate", "terminal_success_rate", "final_success_rate", "fps",
                    "wall_clock_s"):
            row[key], row[key + "_std"] = _mean_std([float(r[key]) for r in group])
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
        "| frames/s | wall clock s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['variant']} | {r['seeds']} | {r['frames']} | "
            f"{r['mean_success_rate']:.2f} ± {r['mean_success_rate_std']:.2f} | "
            f"{r['terminal_success_rate']:.2f} ± {r['terminal_success_rate_std']:.2f} | "
            f"{r['final_success_rate']:.2f} ± {r['final_success_rate_std']:.2f} | "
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
