"""Learning curves (Figs. 4/5), the terminal-success table (Table 2) and option length (Fig. 6).

Reads every run below RUNS_DIR (a sweep directory, several, or one run; finished runs from
``summary.json``, runs still going from their CSV logs, and copies of summaries such as
``docs/results/``'s ``<variant>_s<seed>.json``) and writes to ``--out`` (default
RUNS_DIR/figures):

* ``success_curves.png``: evaluation success rate vs env steps, a panel per task, per variant
  the mean over seeds with a ± std band;
* ``terminal_success.csv`` / ``.md``: rows variants, columns tasks and their average; a cell is
  the mean over the last 10% of a run's evaluations, averaged over seeds;
* ``option_length.png``: evaluation (and, where logged, training) option length vs env steps
  (HAS variants only);
* ``curves_aggregated.csv``: the plotted means and stds.

Seeds whose evaluations sit at different env steps are interpolated onto a common grid
(``--align index`` pairs them by evaluation index instead).

Example:
    python recipes/plot_curves.py runs/sweeps/fetchreach_30k
    python recipes/plot_curves.py runs/sweeps/dims --label-by scheduler.option_dim --out figs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: files only

from torchrl_has.analysis.curves import (  # noqa: E402
    EVAL_OPTION_LENGTH,
    SUCCESS,
    TRAIN_OPTION_LENGTH,
    config_label,
    load_runs,
    metric_curves,
    plot_option_length,
    plot_success_curves,
    terminal_success_table,
    training_curves,
    write_curves_csv,
    write_terminal_table,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs_dir", nargs="+", type=Path, help="sweep or run directories")
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument("--align", choices=("interpolate", "index"), default="interpolate",
                        help="how seeds with different evaluation steps are put together")
    parser.add_argument("--label-by", default="",
                        help="comma-separated config keys appended to the variant name, e.g. "
                             "scheduler.option_dim,scheduler.k (Table 2's HAS+dim=n rows)")
    parser.add_argument("--finished-only", action="store_true",
                        help="skip runs without summary.json")
    parser.add_argument("--bins", type=int, default=50, help="bins of the training option length")
    args = parser.parse_args(argv)

    label = config_label([k for k in args.label_by.split(",") if k]) if args.label_by else None
    runs = []
    for root in args.runs_dir:
        runs += load_runs(root, label=label, include_incomplete=not args.finished_only)
    if not runs:
        print(f"no runs with evaluations below {[str(r) for r in args.runs_dir]}", file=sys.stderr)
        return 1
    out = args.out or args.runs_dir[0] / "figures"
    out.mkdir(parents=True, exist_ok=True)
    going = [r for r in runs if not r.complete]
    print(f"{len(runs)} run(s)" + (f", {len(going)} without summary.json (read from CSV logs)"
                                   if going else ""))
    for r in runs:
        print(f"  {r.label:<20} {r.task:<18} seed {r.seed:<3} {len(r.evals):>3} evaluations, "
              f"last at {r.evals[-1]['frames']} env steps  {r.path}")

    written = [plot_success_curves(runs, out / "success_curves.png", align=args.align)]
    written += write_terminal_table(terminal_success_table(runs), out).values()
    curves = {SUCCESS: metric_curves(runs, SUCCESS, align=args.align),
              EVAL_OPTION_LENGTH: metric_curves(runs, EVAL_OPTION_LENGTH, align=args.align),
              TRAIN_OPTION_LENGTH: training_curves(runs, TRAIN_OPTION_LENGTH, bins=args.bins)}
    if curves[EVAL_OPTION_LENGTH] or curves[TRAIN_OPTION_LENGTH]:
        written.append(plot_option_length(runs, out / "option_length.png", align=args.align,
                                          bins=args.bins))
    else:
        print("no option length logged (flat baselines only): option_length.png not drawn")
    written.append(write_curves_csv(curves, out / "curves_aggregated.csv"))

    print((out / "terminal_success.md").read_text())
    print("written:\n  " + "\n  ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
