"""Behaviour over training of an `sb3_reference.py` run, from its replay buffer: the columns
of `behaviour_columns.py`, per 10k collected env steps. Runs in the reference's own
environment (it unpickles Stable-Baselines3's buffer):

    VENV/bin/python sb3_behaviour.py RUN_DIR --out sb3_sac_2x256_s0_behaviour.json
"""

from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path

from behaviour_columns import table, windows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    with open(args.run / "replay.pkl", "rb") as f:
        buffer = pickle.load(f)
    if buffer.full:
        raise SystemExit("the buffer wrapped: its rows are no longer in collection order")
    n = buffer.pos  # one env: rows are env steps in collection order
    obs, nxt = buffer.observations, buffer.next_observations
    figures = windows(obs["observation"][:n, 0], obs["achieved_goal"][:n, 0], nxt["achieved_goal"][:n, 0],
                      buffer.actions[:n, 0])
    args.out.write_text(json.dumps({"run": args.run.name, "steps": int(n), "windows": figures}, indent=1))
    print(table(figures))


if __name__ == "__main__":
    main()
