"""Fig. 8: one deterministic evaluation episode's path, coloured by the active option.

Loads RUN_DIR's checkpoint and runs one evaluation episode (both policies' means, the switch
sampled from beta, as in training's evaluations) from the reset with ``--seed``; ``--goal``
places the goal by hand (the paper puts it away from the arm's start). Draws the visited
states coloured by the active option, the steps one option guided joined by a line, a ring
where the option changes, the start (blue star), the goal (red star) and, on Push,
PickAndPlace and Slide, the object (black square). Writes the PNG and a CSV of the steps.

Example:
    MUJOCO_GL=egl python recipes/task_path.py runs/sweeps/push/has_s0 --seed 3
    python recipes/task_path.py runs/pm/has_s0 --goal 0.6,-0.5
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
os.environ.setdefault("RL_WARNINGS", "0")

import argparse  # noqa: E402
import csv  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")  # headless: files only

import torch  # noqa: E402

from torchrl_has.analysis.options import plot_task_path, task_path  # noqa: E402
from torchrl_has.train import load_trained  # noqa: E402


def write_steps(p, path: Path) -> Path:
    """One row per visited state: step, position, the option acting from it, switch/decision."""
    switches, decisions = set(p.switches.tolist()), set(p.decisions.tolist())
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        dims = "xyz"[: p.positions.shape[1]]
        writer.writerow(["step", *dims, *[f"o{i + 1}" for i in range(p.options.shape[1])],
                         "switch", "decision", "beta"])
        for t, pos in enumerate(p.positions):
            acting = t < len(p.options)
            option = [f"{v:.4f}" for v in p.options[t]] if acting else [""] * p.options.shape[1]
            writer.writerow([t, *[f"{v:.5f}" for v in pos], *option, int(t in switches),
                             int(t in decisions), f"{p.beta[t]:.4f}" if acting else ""])
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="a run directory with checkpoint.pt")
    parser.add_argument("--seed", type=int, default=0, help="env seed (start and goal)")
    parser.add_argument("--goal", default=None, help="comma-separated goal, e.g. 1.45,0.95,0.42")
    parser.add_argument("--plane", choices=("xy", "xz", "yz"), default="xy",
                        help="projection of the positions (Fetch)")
    parser.add_argument("--color", choices=("wheel", "rgb"), default="wheel")
    parser.add_argument("--out", type=Path, default=None,
                        help="PNG path (default RUN_DIR/figures/task_path_s<seed>.png)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    cfg, agent = load_trained(args.run_dir)
    goal = [float(v) for v in args.goal.split(",")] if args.goal else None
    p = task_path(cfg, agent, seed=args.seed, plane=args.plane, goal=goal)
    out = args.out or args.run_dir / "figures" / f"task_path_s{args.seed}.png"
    if args.out is not None and (args.out.is_dir() or not args.out.suffix):
        out = args.out / f"task_path_s{args.seed}.png"  # --out names a folder
    plot_task_path(p, out, color_mode=args.color)
    table = write_steps(p, out.with_suffix(".csv"))
    print(f"{cfg.env.task}, seed {args.seed}: {len(p.options)} steps, "
          f"{'success' if p.success else 'no success'}; option changes at steps "
          f"{p.switches.tolist()}; option lengths {p.option_lengths}")
    print(f"written: {out}, {table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
