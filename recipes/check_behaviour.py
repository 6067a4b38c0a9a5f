"""Short seeded runs of every variant, recorded and compared: a refactor that should not
change what the code computes is checked with it.

    python recipes/check_behaviour.py record /tmp/before.json --commit main   # the code before the change
    python recipes/check_behaviour.py record /tmp/after.json                  # the working tree
    python recipes/check_behaviour.py compare /tmp/before.json /tmp/after.json

``--commit REV`` runs that commit's code (exported to a temporary directory, put first on
``PYTHONPATH``), so the working tree can change while a record runs.

Each run is ``recipes/train.py`` in its own process (the path ``make train`` takes): every
variant of ``recipes/variant/`` on PointMass for a few thousand env steps with small
networks, and ``has_her`` on FetchReach. What is kept of a run: every logged scalar of every
batch (the CSV files) and the figures of ``summary.json``, except wall-clock ones (``time/``
keys, ``fps``, ``wall_clock_s``) and the provenance (commit, host). On one machine with
``OMP_NUM_THREADS=1`` two runs of the same code give identical records; ``compare`` lists
each difference (run, key, first differing env step, the two values) and exits with 1 if
there is any. All the runs take about 10-15 minutes on a loaded 2-core CPU.

``--only has,sac`` records (or compares) some of the runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RECIPES = Path(__file__).resolve().parent
# small enough that every variant's learners run many updates within a few minutes together
COMMON = [
    "collector.total_frames=3000", "collector.warmup_frames=500", "network.hidden=[64,64]",
    "replay_buffer.batch_size=64", "eval.interval=10", "eval.episodes=5", "checkpoint.interval=0",
    "logger.backends=[csv]",
]
# settings that bring each baseline's own learner into these short runs
EXTRA = {
    "moc": ["moc.horizon=500", "moc.epochs=2"],
    "ppo": ["moc.horizon=500", "moc.epochs=2"],
    "hrac": ["hiro.adjacency_interval=1000", "hiro.adjacency_updates=20"],
    "has_fixed": ["scheduler.option_dim=2"],  # a fixed skill's option is the toy's 2-D action
}
# wall-clock figures: they differ between any two runs
CLOCK_KEYS = ("wall_clock_s", "fps", "eval_wall_clock_s")


def runs(tree: Path = RECIPES.parent) -> dict[str, list[str]]:
    """Run name -> its overrides of recipes/config.yaml."""
    out = {}
    for path in sorted((tree / "recipes" / "variant").glob("*.yaml")):
        name = path.stem
        out[f"{name}/PointMass"] = [f"variant={name}", "env.task=PointMass", *COMMON, *EXTRA.get(name, [])]
    out["has_her/FetchReach"] = ["variant=has_her", "env.task=FetchReach", *COMMON,
                                 "collector.total_frames=1500"]
    return out


def _finite(value):
    return value if not isinstance(value, float) or math.isfinite(value) else repr(value)


def _scalars(csv_root: Path) -> dict[str, list]:
    """Every logged scalar but the time/ ones: key -> [[env step, value], ...]."""
    out = {}
    for path in sorted(csv_root.rglob("*.csv")):
        key = path.relative_to(csv_root).with_suffix("").as_posix()
        if key.startswith("time/"):
            continue
        with open(path) as f:
            out[key] = [[float(row[0]), _finite(float(row[1]))] for row in csv.reader(f) if row]
    return out


def _summary(path: Path) -> dict:
    summary = json.loads(path.read_text())
    summary.pop("provenance", None)
    for key in CLOCK_KEYS:
        summary.pop(key, None)
    summary.pop("since_resume", None)
    summary["evals"] = [{k: _finite(v) for k, v in e.items() if not k.startswith("time/")}
                        for e in summary["evals"]]
    return summary


def export(commit: str, into: Path) -> Path:
    """The tree of ``commit`` written under ``into``."""
    repo = RECIPES.parent
    archive = subprocess.run(["git", "-C", str(repo), "archive", commit], check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into


def record_one(overrides: list[str], work: Path, tree: Path) -> dict:
    run_dir = work / "run"
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
               WANDB_MODE="offline")
    # the package of that tree, ahead of the editable install's
    env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [env.get("PYTHONPATH")])])
    cmd = [sys.executable, str(tree / "recipes" / "train.py"), *overrides, f"hydra.run.dir={run_dir}"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode:
        return {"error": f"exit {done.returncode}: {done.stderr.strip().splitlines()[-3:]}"}
    scalars_root = next((run_dir / "csv").glob("*/scalars"))
    return {"summary": _summary(run_dir / "summary.json"), "scalars": _scalars(scalars_root)}


def record(out: Path, only: set[str] | None, commit: str | None) -> None:
    result = {}
    with tempfile.TemporaryDirectory() as snapshot:
        tree = RECIPES.parent if commit is None else export(commit, Path(snapshot))
        for name, overrides in runs(tree).items():
            if only and name.split("/")[0] not in only:
                continue
            start = time.perf_counter()
            with tempfile.TemporaryDirectory() as work:
                result[name] = record_one(overrides, Path(work), tree)
            state = result[name].get("error", "ok")
            print(f"{name}: {state} ({time.perf_counter() - start:.0f} s)", flush=True)
            out.write_text(json.dumps(result, indent=1))  # written as it grows: a stopped record is usable


def _diff(path: str, a, b, found: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                found.append(f"{path}/{key}: only in {'the first' if key in a else 'the second'}")
            else:
                _diff(f"{path}/{key}", a[key], b[key], found)
    elif isinstance(a, list) and isinstance(b, list) and a and isinstance(a[0], list):
        # a scalar's series: the first env step where it differs
        for row_a, row_b in zip(a, b):
            if row_a != row_b:
                found.append(f"{path}: at env step {row_a[0]:g}: {row_a[1]!r} != {row_b[1]!r}")
                return
        if len(a) != len(b):
            found.append(f"{path}: {len(a)} rows != {len(b)}")
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            found.append(f"{path}: {len(a)} entries != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(f"{path}[{i}]", x, y, found)
    elif a != b:
        found.append(f"{path}: {a!r} != {b!r}")


def compare(first: Path, second: Path, only: set[str] | None) -> int:
    a, b = json.loads(first.read_text()), json.loads(second.read_text())
    names = sorted(set(a) | set(b))
    if only:
        names = [n for n in names if n.split("/")[0] in only]
    differing = 0
    for name in names:
        found: list[str] = []
        if name not in a or name not in b:
            found.append(f"recorded only in {first if name in a else second}")
        else:
            _diff("", a[name], b[name], found)
        print(f"{name}: {'identical' if not found else f'{len(found)} differences'}")
        for line in found:
            print(f"    {line}")
        differing += bool(found)
    print(f"{len(names) - differing} of {len(names)} runs identical")
    return 1 if differing else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="run every variant and write their metrics")
    rec.add_argument("out", type=Path)
    rec.add_argument("--commit", default=None, help="run this commit's code (default: the working tree)")
    cmp = sub.add_parser("compare", help="list each difference between two records")
    cmp.add_argument("first", type=Path)
    cmp.add_argument("second", type=Path)
    for p in (rec, cmp):
        p.add_argument("--only", default=None, help="comma-separated variants (default: all)")
    args = parser.parse_args(argv)
    only = set(args.only.split(",")) if args.only else None
    if args.command == "record":
        record(args.out, only, args.commit)
        return 0
    return compare(args.first, args.second, only)


if __name__ == "__main__":
    sys.exit(main())
