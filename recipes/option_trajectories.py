"""Fig. 7: the paths of many options held from one start state, coloured by the option.

Loads RUN_DIR's checkpoint, resets the task with ``--seed``, holds each of ``--options``
options (uniform on [-1, 1]^n by default; ``--source policy`` samples the option policy at the
start state) for ``--steps`` env steps with the intra-option policy's mean action, and draws
the gripper's x-y path per option (the toy: the point's path) with a scatter of the option
space on top giving the colours. Writes the PNG and an ``.npz`` of the options and paths.

``--goal-shift G`` also holds the first 500 options (``--shift-steps`` steps) from the same
start under G goals of the task's goal distribution and prints how far each end point moves
when only the goal changes (0 for goal-free skills, ``low_level.input=state``).

Example:
    MUJOCO_GL=egl python recipes/option_trajectories.py runs/sweeps/push/has_s0 --options 10000 --steps 6
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
os.environ.setdefault("RL_WARNINGS", "0")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")  # headless: files only

import numpy as np  # noqa: E402
import torch  # noqa: E402

from torchrl_has.analysis.options import (  # noqa: E402
    goal_shift,
    option_trajectories,
    plot_option_trajectories,
)
from torchrl_has.train import load_trained  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="a run directory with checkpoint.pt")
    parser.add_argument("--options", type=int, default=10_000, help="number of options")
    parser.add_argument("--steps", type=int, default=6, help="env steps each option is held")
    parser.add_argument("--source", choices=("uniform", "policy"), default="uniform",
                        help="uniform on the option space, or samples of pi_O at the start state")
    parser.add_argument("--seed", type=int, default=0, help="reset seed of the start state")
    parser.add_argument("--plane", choices=("xy", "xz", "yz"), default="xy",
                        help="projection of the gripper positions (Fetch)")
    parser.add_argument("--color", choices=("wheel", "rgb"), default="wheel",
                        help="colour of an option: wheel of o1, o2 or RGB of o1..o3")
    parser.add_argument("--chunk", type=int, default=500, help="options stepped together")
    parser.add_argument("--goal-shift", type=int, default=0, metavar="G",
                        help="also measure the end points' shift under G goals (0: off)")
    parser.add_argument("--shift-steps", type=int, default=3, help="steps of the goal-shift test")
    parser.add_argument("--out", type=Path, default=None,
                        help="PNG path (default RUN_DIR/figures/option_trajectories.png)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    cfg, agent = load_trained(args.run_dir)
    traj = option_trajectories(cfg, agent, n_options=args.options, steps=args.steps,
                               source=args.source, seed=args.seed, plane=args.plane,
                               chunk=args.chunk)
    out = args.out or args.run_dir / "figures" / "option_trajectories.png"
    if args.out is not None and (args.out.is_dir() or not args.out.suffix):
        out = args.out / "option_trajectories.png"  # --out names a folder
    plot_option_trajectories(traj, out, color_mode=args.color)
    np.savez_compressed(out.with_suffix(".npz"), options=traj.options, positions=traj.positions,
                        paths=traj.paths, goal=traj.goal)
    spread = np.linalg.norm(traj.paths[:, -1] - traj.paths[:, 0], axis=-1)
    steps_per_s = traj.options.shape[0] * traj.steps / traj.seconds
    print(f"{cfg.env.task}: {traj.options.shape[0]} options x {traj.steps} steps ({args.source}) in "
          f"{traj.seconds:.1f} s ({steps_per_s:.0f} env steps/s)")
    print(f"  end-point distance from the start: mean {spread.mean():.4f}, max {spread.max():.4f}")
    print(f"written: {out}, {out.with_suffix('.npz')}")
    if args.goal_shift:
        shift = goal_shift(cfg, agent, n_options=min(500, args.options), steps=args.shift_steps,
                           n_goals=args.goal_shift, seed=args.seed, chunk=args.chunk)
        print(f"  goal shift ({args.goal_shift} goals, {args.shift_steps} steps): end point moves "
              f"{shift.shift.mean():.4f} on average (max {shift.shift.max():.4f}); the end points "
              f"lie {shift.reach.mean():.4f} from the start")
    return 0


if __name__ == "__main__":
    sys.exit(main())
