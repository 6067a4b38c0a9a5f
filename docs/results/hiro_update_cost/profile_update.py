"""Where a HIRO update's time goes, on the reference path and the code's (torch.profiler,
update_cost.py's agents and batches).

    OMP_NUM_THREADS=1 python profile_update.py [--n 6]

Prints, per path and level, the update's time under the profiler and that of its parts
(the correction, the TD3 loss's forward, the backward with the Adam steps, the target
update), and for the high level the ops that dominate the correction.
"""
import argparse
import sys
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile, record_function

sys.path.insert(0, str(Path(__file__).resolve().parent))
import torchrl_has.agents.hiro as hiro_agent  # noqa: E402
from update_cost import agent, batches  # noqa: E402

PARTS = ("correction", "TD3 loss forward", "backward + Adam", "target update")
OPS = ("aten::addmm", "aten::bmm", "aten::clamp_min", "aten::clamp_min_", "aten::copy_")


def labelled(name, fn):
    def run(*args, **kwargs):
        with record_function(name):
            return fn(*args, **kwargs)
    return run


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=6)
    args = parser.parse_args()
    torch.set_num_threads(1)
    # the agent module's own names, so that every update's calls are labelled
    hiro_agent.correct_subgoals = labelled("correction", hiro_agent.correct_subgoals)
    hiro_agent.optimizer_step = labelled("backward + Adam", hiro_agent.optimizer_step)
    low, high = batches()
    for fast in (False, True):
        a = agent(fast)
        for name in ("low", "high"):
            a._loss_paths[name] = labelled("TD3 loss forward", a._loss_paths[name])
            a.target_updaters[name].step = labelled("target update", a.target_updaters[name].step)
        for _ in range(2):  # warm-up
            a.update_high(high.clone())
            a.update_low(low.clone())
        for level, batch, n in (("high", high, args.n), ("low", low, 3 * args.n)):
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                for _ in range(n):
                    with record_function("update"):
                        getattr(a, f"update_{level}")(batch.clone())
            events = {e.key: e for e in prof.key_averages()}
            ms = lambda key, attr="cpu_time_total": getattr(events[key], attr) / n / 1e3  # noqa: E731
            print(f"{'fast' if fast else 'reference'} path, {level} level: update {ms('update'):.1f} ms")
            for part in PARTS:
                if part in events:
                    print(f"    {part}: {ms(part):.1f} ms")
            if level == "high":
                for op in OPS:
                    if op in events:
                        print(f"    self {op}: {ms(op, 'self_cpu_time_total'):.1f} ms")


if __name__ == "__main__":
    main()
