"""Run variants x seeds of recipes/train.py and write one results table.

    python recipes/sweep.py --variants has,sac --seeds 0,1 --jobs 2 --out runs/sweeps/reach \
        env.task=FetchReach collector.total_frames=30000

Each run gets ``<out>/<variant>_s<seed>/`` (its own log in ``stdout.log``); at most
``--jobs`` run at once (one thread each: on a 2-core machine, 2). A run that already has a
``summary.json`` is skipped and one with only a checkpoint is resumed, so re-running the
same command after an interruption finishes the sweep. At the end ``results.csv``,
``results.md`` (per variant: success rate and terminal success rate, mean ± std over
seeds) and ``curves.csv`` (per-seed evaluation curves) are written to ``--out``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from torchrl_has.analysis.results import load_summaries, write_results

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", default="has,sac", help="comma-separated variant names")
    parser.add_argument("--seeds", default="0,1", help="comma-separated seeds")
    parser.add_argument("--jobs", type=int, default=2, help="runs at once")
    parser.add_argument("--out", default="runs/sweep", help="sweep directory")
    parser.add_argument("overrides", nargs="*", help="hydra overrides for every run")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    variants = [v for v in args.variants.split(",") if v]
    known = sorted(p.stem for p in (HERE / "variant").glob("*.yaml"))
    unknown = [v for v in variants if v not in known]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; known: {known}")
    seeds = [int(s) for s in args.seeds.split(",") if s]
    out = Path(args.out).resolve()

    pending = []
    for variant in variants:
        for seed in seeds:
            run_dir = out / f"{variant}_s{seed}"
            if (run_dir / "summary.json").exists():
                print(f"done already: {run_dir}")
                continue
            cmd = [sys.executable, str(HERE / "train.py"), f"variant={variant}", f"seed={seed}",
                   f"hydra.run.dir={run_dir}", *args.overrides]
            if (run_dir / "checkpoint.pt").exists():
                cmd.append(f"resume={run_dir}")
            pending.append((run_dir, cmd))

    running: list[tuple[Path, subprocess.Popen]] = []
    failed = []
    while pending or running:
        while pending and len(running) < args.jobs:
            run_dir, cmd = pending.pop(0)
            run_dir.mkdir(parents=True, exist_ok=True)
            log = open(run_dir / "stdout.log", "a")
            print(f"start: {' '.join(cmd[1:])}")
            running.append((run_dir, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)))
        time.sleep(1.0)
        for item in list(running):
            run_dir, proc = item
            if proc.poll() is not None:
                running.remove(item)
                status = "finished" if proc.returncode == 0 else f"FAILED ({proc.returncode})"
                print(f"{status}: {run_dir}")
                if proc.returncode:
                    failed.append(run_dir)

    runs = load_summaries(out)
    if runs:
        paths = write_results(runs, out)
        print(paths["md"].read_text())
        print(f"written: {', '.join(str(p) for p in paths.values())}")
    if failed:
        print(f"{len(failed)} run(s) failed; see stdout.log in: {[str(f) for f in failed]}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
