"""Env stepping: raw gymnasium vs our env stack (wrapper, transforms, scheduler).

    python benchmarks/bench_env.py [--task FetchPush] [--steps 2000]

Each row steps the same task with random actions; the scheduler's overhead is the ratio
of the stack with and without the OptionScheduler, measured in the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, table  # noqa: E402

import torch  # noqa: E402


def raw_gym(task: str, steps: int) -> float:
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(f"{task}-v4")
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def stack(task: str, steps: int, num_envs: int, scheduler: bool) -> float:
    from torchrl_has.envs import make_env
    from torchrl_has.transforms import OptionScheduler

    env = make_env(task, seed=0, num_envs=num_envs)
    if scheduler:
        env.append_transform(OptionScheduler(6, 3))
    env.rollout(20, break_when_any_done=False)  # warm-up
    n = max(steps // num_envs, 1)
    t0 = time.perf_counter()
    env.rollout(n, break_when_any_done=False)
    elapsed = time.perf_counter() - t0
    env.close()
    return n * num_envs / elapsed


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--batched", type=int, default=4)
    args = parser.parse_args()
    torch.set_num_threads(1)
    raw = raw_gym(args.task, args.steps)
    rows = [["raw gymnasium", 1, raw, 1.0, ""]]
    for n in (1, args.batched):
        plain = stack(args.task, args.steps, n, scheduler=False)
        sched = stack(args.task, args.steps, n, scheduler=True)
        kind = "GymEnv" if n == 1 else "SerialEnv"
        rows.append([f"{kind} + transforms", n, plain, plain / raw, ""])
        rows.append([f"{kind} + transforms + OptionScheduler", n, sched, sched / raw,
                     f"{100 * (plain / sched - 1):+.1f}% time per step"])
    print(f"{args.task}, random actions, {machine()}\n")
    print(table(["env", "envs", "steps/s", "vs raw", "scheduler overhead"], rows))


if __name__ == "__main__":
    main()
