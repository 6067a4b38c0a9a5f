"""Collection across worker processes: the collectors' env steps/s, and the training loop's
frames/s with the env stepping in a worker while the learners update.

    python benchmarks/bench_collectors.py [--task FetchReach] [--frames 1500] [--rounds 2]
    python benchmarks/bench_collectors.py --part loop --upf 1.0 --loop-frames 2500
    python benchmarks/bench_collectors.py --ray   # and RayCollector on a loopback Ray

``--part collect``: each collector (``single``, ``multi_sync`` with 1 and 2 workers,
``multi_async`` with 2) steps the HAS acting policy of an untrained agent, with no
learning, for ``--frames`` env steps after one warm-up batch. ``--part loop``: the
Trainer as the recipes run it, ``single`` against ``multi_async`` (1 and 2 workers), at
``--upf`` low-level updates per env step (high level upf/3, discriminator upf/4, as
``bench_loop.py``), timed from the first update on. Cases run one after another in
rounds, the order rotated each round, and each figure is the median over rounds: this
machine's speed drifts over minutes, and worker processes cannot be interleaved batch by
batch as ``bench_loop.py`` does. ``--ray`` adds ``ray`` cases (1 and 2 actors for
collection, 2 for the loop) on a local Ray started once on 127.0.0.1, whose start-up is
not timed (nor are the actors': the first batch is not timed).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, table  # noqa: E402

import torch  # noqa: E402

from torchrl_has.settings import replace_settings  # noqa: E402
from torchrl_has.collectors import make_collector, ray_workers_at_full_priority  # noqa: E402
from torchrl_has.train import Trainer, TrainConfig, make_agent, make_train_env  # noqa: E402

COLLECT_CASES = (("single", 1), ("multi_sync", 1), ("multi_sync", 2), ("multi_async", 2))
LOOP_CASES = (("single", 1), ("multi_async", 1), ("multi_async", 2))


def collector_rate(cfg: TrainConfig, kind: str, workers: int, frames: int) -> float:
    env = make_train_env(cfg, seed=0, num_envs=1)
    agent = make_agent(env, cfg)
    collector = make_collector(
        kind, functools.partial(make_train_env, cfg, num_envs=1), agent.policy,
        frames_per_batch=50, seed=0, workers=workers, env=env if kind == "single" else None,
    )
    try:
        batches = iter(collector)
        next(batches)  # worker start-up and first resets are not collection
        t0, n = time.perf_counter(), 0
        while n < frames:
            n += next(batches).numel()
        return n / (time.perf_counter() - t0)
    finally:
        collector.shutdown()
        if kind != "single":
            env.close()


def loop_rate(cfg: TrainConfig, kind: str, workers: int) -> float:
    cfg = dataclasses.replace(cfg, collector_kind=kind, collector_workers=workers)
    timed = {"frames": 0, "seconds": 0.0}

    def log(metrics, step):
        if step > cfg.collector.warmup_frames + cfg.collector.frames_per_batch:  # updates running
            timed["frames"] += cfg.collector.frames_per_batch
            timed["seconds"] += metrics["time/collect"] + metrics["time/process"] + metrics["time/update"]

    trainer = Trainer(cfg, log_metrics=log)
    try:
        trainer.run()
    finally:
        trainer.close()
    print(f"    {kind} x{workers}: updates {trainer.n_updates}, {timed['frames']} timed env steps", flush=True)
    return timed["frames"] / timed["seconds"]


def rounds_of(cases, rounds: int, measure) -> dict:
    """The median over rounds of ``measure(case)``, the case order rotated each round."""
    out = {case: [] for case in cases}
    for r in range(rounds):
        order = list(cases[r % len(cases):]) + list(cases[: r % len(cases)])
        for case in order:
            out[case].append(measure(case))
            print(f"  round {r}: {case[0]} x{case[1]}: {out[case][-1]:.1f}", flush=True)
    return {case: (statistics.median(v), v) for case, v in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="FetchReach")
    parser.add_argument("--part", choices=("collect", "loop", "both"), default="both")
    parser.add_argument("--frames", type=int, default=1500, help="env steps timed per collector case")
    parser.add_argument("--loop-frames", type=int, default=2500, help="env steps of each loop run")
    parser.add_argument("--upf", type=float, default=1.0, help="low-level updates per env step (loop)")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--ray", action="store_true", help="add RayCollector cases (a loopback Ray)")
    args = parser.parse_args()
    collect_cases, loop_cases = COLLECT_CASES, LOOP_CASES
    if args.ray:
        import ray

        ray_workers_at_full_priority()
        ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False)
        collect_cases += (("ray", 1), ("ray", 2))
        loop_cases += (("ray", 2),)
    torch.set_num_threads(1)
    cfg = replace_settings(TrainConfig(), {
        "env.task": args.task, "collector.total_frames": args.loop_frames,
        "collector.warmup_frames": 300, "optim.low_updates_per_frame": args.upf,
        "optim.high_updates_per_frame": args.upf / 3,
        "optim.discriminator_updates_per_frame": args.upf / 4, "eval.interval": 10**9,
        "eval.episodes": 1, "checkpoint.interval": 0,
    })
    print(f"{args.task}, {machine()}\n", flush=True)
    if args.part in ("collect", "both"):
        rates = rounds_of(collect_cases, args.rounds,
                          lambda case: collector_rate(cfg, case[0], case[1], args.frames))
        base = rates[("single", 1)][0]
        rows = [[kind, workers, rate, rate / base, " / ".join(f"{x:.0f}" for x in each)]
                for (kind, workers), (rate, each) in rates.items()]
        print(f"\ncollection only, HAS acting policy, {args.frames} env steps per case\n")
        print(table(["collector", "workers", "env steps/s", "vs single", "per round"], rows))
    if args.part in ("loop", "both"):
        rates = rounds_of(loop_cases, args.rounds, lambda case: loop_rate(cfg, case[0], case[1]))
        base = rates[("single", 1)][0]
        rows = [[kind, workers, rate, rate / base, " / ".join(f"{x:.1f}" for x in each)]
                for (kind, workers), (rate, each) in rates.items()]
        print(f"\ntraining loop, {args.loop_frames} env steps, {args.upf} low-level updates per step\n")
        print(table(["collector", "workers", "frames/s", "vs single", "per round"], rows))


if __name__ == "__main__":
    main()
