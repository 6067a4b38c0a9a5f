"""The HIRO training loop's frames/s once both levels update: the reference path
(``HIROAgent(fast_losses=False)``) against the code's, two trainers taking turns batch by
batch (``benchmarks/bench_loop.py``'s interleaving).

    OMP_NUM_THREADS=1 MUJOCO_GL=egl python loop_cost.py [--frames 1000] [--out loop_cost.json]

FetchReach, the recipe's settings (``variant=hiro``: the low level 1 update per env step,
the high level 0.1; 2 x 256 networks, batch 256), no evaluation. The first 2,600 env steps
only collect: the high level's buffer (one transition per 10 steps) then holds a batch, so
that both levels update throughout the ``--frames`` timed steps (collect + process +
update), unlike in a 3,000-step run, where the high level updates only in its last ~450.
"""
import argparse
import json
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_loop import interleaved_loops  # noqa: E402

from torchrl_has.agents.hiro import HIROAgent  # noqa: E402
from torchrl_has.train import Trainer, TrainConfig  # noqa: E402

WARMUP = 2600


def make_trainer(case: str, args, on_batch):
    cfg = TrainConfig(task="FetchReach", algorithm="hiro", total_frames=WARMUP + 50 + args.frames,
                      warmup_frames=WARMUP, low_updates_per_frame=1.0, high_updates_per_frame=0.1,
                      eval_interval=10**9, eval_episodes=1, checkpoint_interval=0)
    timing = {"collect": 0.0, "process": 0.0, "update": 0.0}

    def log(metrics, step):
        if step > cfg.warmup_frames + cfg.frames_per_batch:  # updates running
            for key in timing:
                timing[key] += metrics[f"time/{key}"]

    init = HIROAgent.__init__

    def reference_init(self, *a, **kw):
        init(self, *a, **kw, fast_losses=False)

    if case == "reference":  # the agent the trainer builds takes the reference path
        HIROAgent.__init__ = reference_init
    try:
        trainer = Trainer(cfg, log_metrics=log, on_batch=on_batch)
    finally:
        HIROAgent.__init__ = init
    assert type(trainer.agent._loss_paths["low"]).__name__ == ("TD3Loss" if case == "reference" else "FastTD3Loss")
    return trainer, timing, args.frames


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = {}
    for case, (fps, t) in interleaved_loops(["reference", "fast"], args, make=make_trainer).items():
        out[case] = {"frames_per_s": round(fps, 2), **{f"{k}_ms_per_frame": round(v, 1) for k, v in t.items()
                                                       if k != "updates"}, "updates": t["updates"]}
        print(case, out[case], flush=True)
    out["fast / reference"] = round(out["fast"]["frames_per_s"] / out["reference"]["frames_per_s"], 3)
    print("fast / reference:", out["fast / reference"])
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
