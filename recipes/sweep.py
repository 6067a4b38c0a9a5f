"""Run variants x seeds of recipes/train.py and write one results table.

    python recipes/sweep.py --variants has,sac --seeds 0,1 --jobs 2 --out runs/sweeps/reach \
        env.task=FetchReach collector.total_frames=30000

Each run gets ``<out>/<variant>_s<seed>/`` (its own log in ``stdout.log``); at most
``--jobs`` run at once (one thread each: on a 2-core machine, 2). A run that already has a
``summary.json`` is skipped and one with only a checkpoint is resumed (with its own
settings), so re-running the same command after an interruption finishes the sweep. A run
stopped by SIGINT/SIGTERM is reported as stopped and resumable, not as finished; the sweep
then exits with 1, as it does when a run fails. At the end ``results.csv``,
``results.md`` (per variant: success rate and terminal success rate, mean ± std over
seeds) and ``curves.csv`` (per-seed evaluation curves) are written to ``--out``.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from pathlib import Path

from torchrl_has.analysis.results import load_summaries, write_results
from torchrl_has.checkpoint import CHECKPOINT, PREVIOUS_CHECKPOINT

HERE = Path(__file__).resolve().parent
# train.py's exit codes after SIGINT / SIGTERM (128 + the signal), and the signals that
# could kill it before its handler is installed
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
STOPPED_CODES = tuple(128 + s for s in STOP_SIGNALS)


def _run_all(pending, running, stopped, failed, jobs: int) -> None:
    """Starts the pending runs, at most ``jobs`` at once, and sorts them as they end."""
    while pending or running:
        while pending and len(running) < jobs:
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
                code = proc.returncode
                if code == 0:
                    print(f"finished: {run_dir}")
                elif code in STOPPED_CODES or -code in STOP_SIGNALS:
                    print(f"stopped ({code}), resumable: {run_dir}")
                    stopped.append(run_dir)
                else:
                    print(f"FAILED ({code}): {run_dir}")
                    failed.append(run_dir)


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
            if any((run_dir / name).exists() for name in (CHECKPOINT, PREVIOUS_CHECKPOINT)):
                # a resume continues the run with its own settings
                cmd = [sys.executable, str(HERE / "train.py"), f"resume={run_dir}"]
            else:
                cmd = [sys.executable, str(HERE / "train.py"), f"variant={variant}",
                       f"seed={seed}", f"hydra.run.dir={run_dir}", *args.overrides]
            pending.append((run_dir, cmd))

    running: list[tuple[Path, subprocess.Popen]] = []
    failed, stopped = [], []
    try:
        _run_all(pending, running, stopped, failed, args.jobs)
    except KeyboardInterrupt:
        # Ctrl-C reaches the runs too: each stops after its batch with a checkpoint
        print("interrupted: waiting for the running runs to write their checkpoints")
        for run_dir, proc in running:
            proc.wait()
            print(f"stopped ({proc.returncode}), resumable: {run_dir}")
            stopped.append(run_dir)
        return 130

    runs = load_summaries(out)
    if runs:
        paths = write_results(runs, out)
        print(paths["md"].read_text())
        print(f"written: {', '.join(str(p) for p in paths.values())}")
    if stopped:
        print(f"{len(stopped)} run(s) stopped by a signal with their checkpoint; the same "
              f"command resumes them: {[str(f) for f in stopped]}")
    if failed:
        print(f"{len(failed)} run(s) failed; see stdout.log in: {[str(f) for f in failed]}")
    if failed or stopped:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
