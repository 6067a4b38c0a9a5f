"""The training loop: frames/s of the `has` and `sac` recipes at the same updates per frame.

    python benchmarks/bench_loop.py [--task FetchReach] [--frames 3000] [--upf 1.0] [--envs 1]

Both runs use the Trainer as the recipes do (HAS: its low level at ``--upf`` updates per
env step plus its high level and discriminator; SAC: ``--upf``), no evaluation until the
end, and are timed over the loop only (collect + process + update).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, table  # noqa: E402

import torch  # noqa: E402

from torchrl_has.agent import HASConfig  # noqa: E402
from torchrl_has.train import Trainer, TrainConfig  # noqa: E402


def loop_fps(algorithm: str, args) -> tuple[float, dict]:
    cfg = TrainConfig(
        task=args.task, algorithm=algorithm, total_frames=args.frames, warmup_frames=256,
        num_envs=args.envs, frames_per_batch=50 // args.envs * args.envs,
        low_updates_per_frame=args.upf, high_updates_per_frame=args.upf / 3,
        discriminator_updates_per_frame=args.upf / 4, eval_interval=10**9, eval_episodes=1,
        checkpoint_interval=0, agent=HASConfig(),
    )
    timing = {"collect": 0.0, "process": 0.0, "update": 0.0}

    def log(metrics, step):
        if step > cfg.warmup_frames + cfg.frames_per_batch:  # updates running
            for key in timing:
                timing[key] += metrics[f"time/{key}"]

    trainer = Trainer(cfg, log_metrics=log)
    try:
        result = trainer.run()
    finally:
        trainer.close()
    frames = cfg.total_frames - cfg.warmup_frames - cfg.frames_per_batch
    return frames / sum(timing.values()), {k: v / frames * 1000 for k, v in timing.items()} | {
        "updates": result["final"]["updates"]}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="FetchReach")
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--upf", type=float, default=1.0, help="low-level / SAC updates per env step")
    parser.add_argument("--envs", type=int, default=1, help="envs stepped together (SerialEnv)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for algorithm in ("sac", "has"):
        fps, t = loop_fps(algorithm, args)
        rows.append([algorithm, fps, t["collect"], t["process"], t["update"], str(t["updates"])])
    rows.append(["has / sac", rows[1][1] / rows[0][1], "", "", "", ""])
    print(f"{args.task}, {args.frames} env steps, {args.envs} env(s), {args.upf} low-level/SAC updates "
          f"per step, {machine()}\n")
    print(table(["loop", "frames/s", "collect ms/frame", "process ms/frame", "update ms/frame", "updates"], rows))


if __name__ == "__main__":
    main()
