"""Behaviour over training of one of this library's runs, from its checkpoint's replay buffer
of env steps (flat SAC's, or HAS's low level's): the columns of `behaviour_columns.py`, per
10k collected env steps (the same figures `sb3_behaviour.py` reads from the outside
reference).

    python behaviour.py RUN_DIR --out NAME_behaviour.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from behaviour_columns import table, windows  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    state = torch.load(args.run / "checkpoint.pt", map_location="cpu", weights_only=False)
    # every env step, in collection order: flat SAC's buffer, or HAS's low level's
    buffer = "sac" if "sac" in state["buffers"] else "low"
    rows = state["buffers"][buffer]["_storage"]["_storage"]
    n = int(state["frames"])
    if n > rows["action"].shape[0]:
        raise SystemExit("the buffer wrapped: its rows are no longer in collection order")
    # HER writes whole episodes, the low level each step: collection order, one env
    get = lambda key: rows[key][:n].numpy()  # noqa: E731
    figures = windows(get("state"), get("achieved_goal"), get("next.achieved_goal"), get("action"))
    args.out.write_text(json.dumps({"run": f"{args.run.parent.name}/{args.run.name}", "steps": n,
                                    "windows": figures}, indent=1))
    print(table(figures))


if __name__ == "__main__":
    main()
