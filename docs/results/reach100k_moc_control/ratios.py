"""MOC's per-option PPO ratio figures of a run, read from its CSV scalars (``train/moc/...``,
one row per PPO batch): for each figure its range and median over the batches, and the
batches themselves. A run stopped before its end has no summary.json; this reads what it
logged.

    python ratios.py RUN_DIR --out moc_ratios_s0.json
"""
import argparse
import csv
import json
import statistics
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    root = next(args.run.glob("csv/*/scalars/train/moc"))
    figures = {}
    for path in sorted(root.rglob("*.csv")):
        rows = [(int(float(step)), float(value)) for step, value in csv.reader(open(path))]
        values = [v for _, v in rows]
        figures[str(path.relative_to(root).with_suffix(""))] = {
            "min": min(values), "median": statistics.median(values), "max": max(values),
            "batches": rows,
        }
    out = {"run": args.run.name, "ppo_batches": len(next(iter(figures.values()))["batches"]), "figures": figures}
    args.out.write_text(json.dumps(out, indent=1))
    for name, f in figures.items():
        print(f"{name}: median {f['median']:.3f} ({f['min']:.3f}-{f['max']:.3f})")


if __name__ == "__main__":
    main()
