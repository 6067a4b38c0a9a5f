"""End-to-end frames/s of a short seeded HIRO run on FetchReach, the code of a commit
(``--before``) against the working tree, the two taking turns run by run (their order
swapped each round).

    OMP_NUM_THREADS=1 MUJOCO_GL=egl python frames_per_s.py --before a82926a [--rounds 2] [--out frames_per_s.json]

Each run is ``recipes/train.py variant=hiro env.task=FetchReach collector.total_frames=3000
logger.backends=[csv]`` (seed 0) in its own process, its tree's package first on
``PYTHONPATH`` (as ``recipes/check_behaviour.py --commit``). Kept per run: the summary's
frames/s (the whole run, evaluations included), the same without the evaluations' wall
clock, and whether its evaluations equal those of the other tree's run.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
OVERRIDES = ["variant=hiro", "env.task=FetchReach", "collector.total_frames=3000", "logger.backends=[csv]"]


def run(tree: Path, work: Path) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), WANDB_MODE="offline")
    env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [env.get("PYTHONPATH")])])
    subprocess.run([sys.executable, str(tree / "recipes" / "train.py"), *OVERRIDES, f"hydra.run.dir={work}"],
                   env=env, check=True, capture_output=True)
    summary = json.loads((work / "summary.json").read_text())
    frames = summary["fps"] * summary["wall_clock_s"]
    evals = [{k: v for k, v in e.items() if not k.startswith("time/")} for e in summary["evals"]]
    return {"fps": round(summary["fps"], 2), "wall_clock_s": round(summary["wall_clock_s"], 1),
            "fps_without_eval": round(frames / (summary["wall_clock_s"] - summary["eval_wall_clock_s"]), 2),
            "evals": evals}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--before", required=True, help="the commit to compare the working tree with")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    result = {"before": args.before, "after": head.stdout.strip(), "command": OVERRIDES, "runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "before"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.before], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
        trees = [("before", old), ("after", ROOT)]
        for i in range(args.rounds):
            pair = {}
            for name, tree in trees if i % 2 == 0 else trees[::-1]:
                pair[name] = run(tree, Path(tmp) / f"{name}_{i}")
                print(f"round {i} {name}: {pair[name]['fps']} frames/s "
                      f"({pair[name]['fps_without_eval']} without evaluations)", flush=True)
            same = pair["before"].pop("evals") == pair["after"].pop("evals")
            result["runs"].append({"round": i, **pair, "same_evaluations": same})
            print(f"round {i}: evaluations {'identical' if same else 'DIFFER'}", flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
