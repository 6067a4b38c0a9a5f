"""Memory: bytes per stored transition and peak resident memory with full-size buffers.

    python benchmarks/bench_memory.py [--task FetchPush] [--buffer-size 200000]
"""

from __future__ import annotations

import argparse
import resource
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, table  # noqa: E402

import torch  # noqa: E402

from torchrl_has.settings import replace_settings  # noqa: E402
from torchrl_has.train import Trainer, TrainConfig  # noqa: E402


def storage_bytes(rb) -> int:
    storage = rb._storage._storage
    return sum(t.numel() * t.element_size() for t in storage.values(True, True))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--buffer-size", type=int, default=200_000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rss_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows = []
    for algorithm in ("has", "sac"):
        cfg = replace_settings(TrainConfig(), {
            "env.task": args.task, "algorithm": algorithm, "collector.total_frames": 100,
            "collector.warmup_frames": 99, "replay_buffer.size": args.buffer_size,
            "eval.interval": 10**9, "eval.episodes": 1, "checkpoint.interval": 0,
        })
        trainer = Trainer(cfg)
        batch = next(iter(trainer.collector))
        for name, td in trainer.agent.transitions(batch).items():
            # LazyTensorStorage allocates its full capacity on the first extend
            trainer.buffers[name].extend(td)
            rb = trainer.buffers[name]
            total = storage_bytes(rb)
            capacity = rb._storage.max_size
            rows.append([algorithm, name, capacity, total / capacity, total / 2**20])
        trainer.close()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{args.task}, {machine()}\n")
    print(table(["agent", "buffer", "capacity", "bytes/transition", "MiB allocated"], rows))
    print(f"\npeak resident memory: {rss:.0f} MiB (at start: {rss_start:.0f} MiB)")


if __name__ == "__main__":
    main()
