"""Shared helpers of the benchmark scripts: timing and table printing."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RL_WARNINGS", "0")


def machine() -> str:
    import torch

    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"torch {torch.__version__}, {torch.get_num_threads()} thread(s)")


def interleaved_rates(cases: dict[str, Callable[[], object]], n: int, rounds: int = 5,
                      warmup: int = 3) -> dict[str, float]:
    """Calls per second of each case: the median over ``rounds`` rounds, each timing ``n``
    calls of every case in turn.

    This machine's speed drifts by up to 2x over seconds (a shared VM); interleaving gives
    every case the same conditions, so the ratios between cases hold even when the
    absolute figures move.
    """
    for fn in cases.values():
        for _ in range(warmup):
            fn()
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            times[name].append(time.perf_counter() - t0)
    return {name: n / sorted(ts)[len(ts) // 2] for name, ts in times.items()}


def table(headers: list[str], rows: list[list[object]]) -> str:
    """A Markdown table."""
    def fmt(x):
        return f"{x:.3g}" if isinstance(x, float) else str(x)

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(fmt(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)
