"""The training loop: frames/s of the `has` and `sac` recipes at the same updates per frame.

    python benchmarks/bench_loop.py [--task FetchReach] [--frames 3000] [--upf 1.0] [--envs 1]
    # the recipe's update rates:
    python benchmarks/bench_loop.py --upf 0.5 --high-upf 0.25 --disc-upf 0.25

Both runs use the Trainer as the recipes do (HAS: its low level at ``--upf`` updates per
env step plus its high level and discriminator; SAC: ``--upf``), no evaluation until the
end, and are timed over the loop only (collect + process + update). The two trainers run
batch by batch in turn, so both see the same machine (the shared global RNG makes their
data differ from a lone run's; the speed does not depend on it).
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, table  # noqa: E402

import torch  # noqa: E402

from torchrl_has.settings import replace_settings  # noqa: E402
from torchrl_has.train import Trainer, TrainConfig  # noqa: E402


CASES = ("sac", "has")


def make_trainer(case: str, args, on_batch) -> tuple[Trainer, dict, int]:
    high = args.upf / 3 if args.high_upf is None else args.high_upf
    disc = args.upf / 4 if args.disc_upf is None else args.disc_upf
    cfg = replace_settings(TrainConfig(), {
        "env.task": args.task, "algorithm": "sac" if case == "sac" else "has",
        "collector.total_frames": args.frames, "collector.warmup_frames": 256,
        "env.num_envs": args.envs, "collector.frames_per_batch": 50 // args.envs * args.envs,
        "optim.low_updates_per_frame": args.upf, "optim.high_updates_per_frame": high,
        "optim.discriminator_updates_per_frame": disc, "eval.interval": 10**9, "eval.episodes": 1,
        "checkpoint.interval": 0,
    })
    timing = {"collect": 0.0, "process": 0.0, "update": 0.0}

    def log(metrics, step):
        if step > cfg.collector.warmup_frames + cfg.collector.frames_per_batch:  # updates running
            for key in timing:
                timing[key] += metrics[f"time/{key}"]

    frames = cfg.collector.total_frames - cfg.collector.warmup_frames - cfg.collector.frames_per_batch
    return Trainer(cfg, log_metrics=log, on_batch=on_batch), timing, frames


def interleaved_loops(algorithms: list[str], args, make=make_trainer) -> dict[str, tuple[float, dict]]:
    """Runs the trainers batch by batch in turn (one thread each, one running at a time),
    so that both see the same machine: this VM's speed drifts by up to 2x over seconds.
    Each trainer times its own batches only. ``make(case, args, on_batch)`` builds a case's
    (trainer, timing, timed frames), as :func:`make_trainer`."""
    turn, done = [0], [False] * len(algorithms)
    cond = threading.Condition()

    def handover(me):
        def on_batch(frames, metrics):
            with cond:
                turn[0] = (me + 1) % len(algorithms)
                cond.notify_all()
                cond.wait_for(lambda: turn[0] == me or all(done[i] for i in range(len(done)) if i != me))
        return on_batch

    trainers = [make(a, args, handover(i)) for i, a in enumerate(algorithms)]
    results: dict[int, dict] = {}
    threads_per_op = torch.get_num_threads()

    def work(i):
        torch.set_num_threads(threads_per_op)  # OpenMP's setting is per thread
        with cond:
            cond.wait_for(lambda: turn[0] == i)
        trainer = trainers[i][0]
        try:
            results[i] = trainer.run()
        finally:
            trainer.close()
            with cond:
                done[i] = True
                turn[0] = (i + 1) % len(algorithms)
                cond.notify_all()

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(algorithms))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    out = {}
    for i, algorithm in enumerate(algorithms):
        _, timing, frames = trainers[i]
        out[algorithm] = (frames / sum(timing.values()),
                          {k: v / frames * 1000 for k, v in timing.items()} | {"updates": results[i]["final"]["updates"]})
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="FetchReach")
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--upf", type=float, default=1.0, help="low-level / SAC updates per env step")
    parser.add_argument("--envs", type=int, default=1, help="envs stepped together (SerialEnv)")
    parser.add_argument("--high-upf", type=float, default=None, help="HAS high level (default upf/3)")
    parser.add_argument("--disc-upf", type=float, default=None, help="discriminator (default upf/4)")
    parser.add_argument("--cases", default="sac,has", help=f"two or more of {CASES}, interleaved")
    args = parser.parse_args()
    cases = args.cases.split(",")
    if len(cases) < 2 or set(cases) - set(CASES):
        parser.error(f"--cases: two or more of {CASES}, got {args.cases!r}")
    torch.set_num_threads(1)
    rows = []
    for case, (fps, t) in interleaved_loops(cases, args).items():
        rows.append([case, fps, t["collect"], t["process"], t["update"], str(t["updates"])])
    rows.append([f"{cases[1]} / {cases[0]}", rows[1][1] / rows[0][1], "", "", "", ""])
    print(f"{args.task}, {args.frames} env steps, {args.envs} env(s), {args.upf} low-level/SAC updates "
          f"per step (high {args.high_upf}, discriminator {args.disc_upf}; None: upf/3, upf/4), "
          f"{machine()}\n")
    print(table(["loop", "frames/s", "collect ms/frame", "process ms/frame", "update ms/frame", "updates"], rows))


if __name__ == "__main__":
    main()
