"""A video of deterministic evaluation episodes with the active option and switches drawn on.

Loads RUN_DIR's checkpoint, runs ``--episodes`` evaluation episodes (one env seeded with
``--seed``, reset between episodes) and renders each step: MuJoCo off-screen for Fetch
(MUJOCO_GL=egl, set here before mujoco is imported), matplotlib for the PointMass toy. Each
frame shows the step, the option's values and colour, the switch probability at decisions,
and a red border with SWITCH where a new option starts. Writes ``--out`` (mp4 when imageio has
an ffmpeg/PyAV backend, else a GIF beside it) and, unless ``--no-log``, logs the frames to the
run's TorchRL CSV logger (``csv/<exp_name>/videos/eval_video_<frames>.pt``).

Example:
    python recipes/eval_video.py runs/sweeps/push/has_s0 --episodes 2
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
os.environ.setdefault("RL_WARNINGS", "0")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

from torchrl_has.analysis.video import log_video, record_episodes, write_video  # noqa: E402
from torchrl_has.train import load_trained  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="a run directory with checkpoint.pt")
    parser.add_argument("--episodes", type=int, default=1, help="evaluation episodes")
    parser.add_argument("--seed", type=int, default=0, help="env seed")
    parser.add_argument("--goal", default=None, help="comma-separated goal placed by hand")
    parser.add_argument("--fps", type=int, default=10)
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=360)
    parser.add_argument("--no-overlay", action="store_true", help="plain frames")
    parser.add_argument("--no-log", action="store_true", help="do not log to the run's CSV logger")
    parser.add_argument("--out", type=Path, default=None,
                        help="video path, .mp4 or .gif (default RUN_DIR/figures/eval_video.mp4; "
                             "a GIF when no mp4 backend is installed)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    cfg, agent = load_trained(args.run_dir)
    goal = [float(v) for v in args.goal.split(",")] if args.goal else None
    start = time.perf_counter()
    frames, records = record_episodes(cfg, agent, episodes=args.episodes, seed=args.seed,
                                      width=args.width, height=args.height, goal=goal,
                                      overlay=not args.no_overlay)
    seconds = time.perf_counter() - start
    out = args.out or args.run_dir / "figures" / "eval_video.mp4"
    if args.out is not None and (args.out.is_dir() or not args.out.suffix):
        out = args.out / "eval_video.mp4"  # --out names a folder
    written = [write_video(frames, out, fps=args.fps)]
    if not args.no_log:
        summary = args.run_dir / "summary.json"
        step = json.loads(summary.read_text())["frames"] if summary.exists() else None
        written.append(log_video(args.run_dir, frames, step=step, fps=args.fps))
    for i, r in enumerate(records):
        print(f"episode {i + 1}: {r.steps} steps, {'success' if r.success else 'no success'}, "
              f"option changes at {r.switches}, option lengths {r.option_lengths}")
    print(f"{len(frames)} frames rendered in {seconds:.1f} s ({seconds / len(frames):.3f} s a frame)")
    print("written:\n  " + "\n  ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
