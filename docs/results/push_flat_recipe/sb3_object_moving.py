"""The share of env steps in which the object moved, from an `sb3_reference.py` run's replay
buffer: the same figure as this library's `train/object_move_rate` (the achieved goal, the
object's position, moved more than 1 mm in the step), per 10k env steps of collection.

It asks whether the outside learner touched the object more than ours before it left chance.
Runs in the reference's own environment (it unpickles Stable-Baselines3's buffer):

    VENV/bin/python sb3_object_moving.py RUN_DIR --out sb3_sac_2x256_s0_object_moving.json
"""

from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path

import numpy as np

THRESHOLD = 1e-3  # torchrl_has.transforms.contact.OBJECT_MOVE_THRESHOLD


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run", type=Path)
    parser.add_argument("--width", type=int, default=10_000)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    with open(args.run / "replay.pkl", "rb") as f:
        buffer = pickle.load(f)
    # one env: rows are env steps in collection order, until the buffer wraps
    n = buffer.buffer_size if buffer.full else buffer.pos
    if buffer.full:
        raise SystemExit("the buffer wrapped: its rows are no longer in collection order")
    achieved = buffer.observations["achieved_goal"][:n, 0]
    next_achieved = buffer.next_observations["achieved_goal"][:n, 0]
    moved = np.linalg.norm(next_achieved - achieved, axis=-1) > THRESHOLD
    windows = {f"{lo // 1000}-{(lo + args.width) // 1000}k": round(100 * float(moved[lo:lo + args.width].mean()), 2)
               for lo in range(0, n, args.width)}
    out = {"run": args.run.name, "steps": int(n), "threshold_m": THRESHOLD,
           "object_moving_percent_per_10k": windows}
    args.out.write_text(json.dumps(out, indent=1))
    print(json.dumps(windows))


if __name__ == "__main__":
    main()
