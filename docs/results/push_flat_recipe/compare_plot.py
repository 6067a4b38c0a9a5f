"""FetchPush runs side by side: evaluation success and the share of steps that moved the object,
against env steps, for this library's runs (the JSON files of `extract.py` and `behaviour.py`)
and the outside reference (its `evals.csv` and `sb3_behaviour.py` JSON).

    python compare_plot.py --run LABEL EXTRACT_JSON BEHAVIOUR_JSON [--run ...] \
        --reference LABEL EVALS_CSV BEHAVIOUR_JSON --chance 0.067 --out FIGURE.png

A behaviour file may be given as `-` when a run has none.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _moving(path: str) -> tuple[list[int], list[float]]:
    if path == "-":
        return [], []
    windows = json.loads(Path(path).read_text())["windows"]
    steps = [int(name.split("-")[1].rstrip("k")) * 1000 - 5000 for name in windows]  # window centres
    return steps, [row["object_moving_pct"] for row in windows.values()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--run", nargs=3, action="append", default=[], metavar=("LABEL", "EXTRACT", "BEHAVIOUR"))
    parser.add_argument("--reference", nargs=3, action="append", default=[], metavar=("LABEL", "EVALS", "BEHAVIOUR"))
    parser.add_argument("--chance", type=float, help="the zero action's success, drawn as a line")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for label, extract, behaviour in args.run:
        evals = json.loads(Path(extract).read_text())["evaluations"]
        line, = top.plot([s for s, _ in evals], [v for _, v in evals], label=label, lw=1.2)
        bottom.plot(*_moving(behaviour), color=line.get_color(), label=label, lw=1.2)
    for label, evals_csv, behaviour in args.reference:
        rows = list(csv.DictReader(open(evals_csv)))
        line, = top.plot([int(r["step"]) for r in rows], [float(r["success"]) for r in rows], label=label,
                         lw=1.6, ls="--", color="black")
        bottom.plot(*_moving(behaviour), color="black", ls="--", label=label, lw=1.6)
    if args.chance is not None:
        top.axhline(args.chance, color="grey", lw=0.8, ls=":", label="zero action (chance)")
    top.set_ylabel("evaluation success (20 episodes)")
    top.set_ylim(-0.02, 1.02)
    top.legend(fontsize=8, loc="upper left")
    bottom.set_ylabel("steps moving the object, % per 10k")
    bottom.set_xlabel("env steps")
    bottom.legend(fontsize=8, loc="upper left")
    fig.suptitle("FetchPush, flat SAC + HER at the scaled-down published recipe")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
