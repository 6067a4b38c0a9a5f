"""Per-run figures of FetchPush runs that were stopped before their end (no summary.json):
the evaluations, the tuned entropy coefficient (HAS: its high level's) and the share of steps that moved the object,
read from the run's CSV scalars. One JSON per run directory given.

    python extract.py RUN_DIR [RUN_DIR ...] --out DIR
"""
import argparse
import csv
import json
from pathlib import Path


def scalar(run: Path, name: str) -> list[tuple[int, float]]:
    path = next(run.glob(f"csv/*/scalars/{name}.csv"))
    return [(int(float(step)), float(value)) for step, value in csv.reader(open(path))]


def windows(rows, width=10_000):
    out, last = {}, rows[-1][0]
    for lo in range(0, last, width):
        values = [v for step, v in rows if lo < step <= lo + width]
        if values:
            out[f"{lo // 1000}-{(lo + width) // 1000}k"] = round(100 * sum(values) / len(values), 2)
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    for run in args.runs:
        evals = scalar(run, "eval/success_rate")
        success = [v for _, v in evals]
        # flat SAC's coefficient, or HAS's high level's
        alpha = dict(scalar(run, "train/sac/alpha" if any(run.glob("csv/*/scalars/train/sac")) else "train/high/alpha"))
        figures = {
            "run": f"{run.parent.name}/{run.name}",
            "last_evaluation_at": evals[-1][0],
            "evaluations": evals,
            "mean_success_rate": sum(success) / len(success),
            "best_evaluation": max(success),
            "alpha": {f"{s // 1000}k": alpha[s] for s in (1000, 10000, 20000, 50000, 100000) if s in alpha},
            "object_moving_percent_per_10k": windows(scalar(run, "train/object_move_rate")),
            "update_s_per_batch": sum(v for _, v in scalar(run, "time/update")) / len(scalar(run, "time/update")),
            "collect_s_per_batch": sum(v for _, v in scalar(run, "time/collect")) / len(scalar(run, "time/collect")),
        }
        chance = run / "chance.json"
        if chance.exists():
            figures["chance"] = json.loads(chance.read_text())["summary"]
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"{run.parent.name}_{run.name}.json").write_text(json.dumps(figures, indent=1))
        print(f"{figures['run']}: to {figures['last_evaluation_at']} steps, mean {figures['mean_success_rate']:.3f}, "
              f"best {figures['best_evaluation']:.2f}, last {success[-1]:.2f}")


if __name__ == "__main__":
    main()
