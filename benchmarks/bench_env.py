"""Env stepping: raw gymnasium vs our env stack (wrapper, transforms, scheduler).

    python benchmarks/bench_env.py [--task FetchPush] [--steps 2000]

Each row steps the same task with random actions (and random options, which only the
scheduler reads); the scheduler's overhead is the ratio of the stack with and without the
OptionScheduler. The cases are stepped in lockstep, one step of each in turn, and only the
env step is timed (this machine's speed drifts within seconds).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, table  # noqa: E402

import torch  # noqa: E402


def raw_gym(task: str):
    """One raw gymnasium step (random action, reset at the episode's end)."""
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(f"{task}-v4")
    env.reset(seed=0)

    def step():
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()

    return step, lambda: None


def stack(task: str, num_envs: int, scheduler: bool):
    """One step of our env stack, and the policy call that prepares it (not timed)."""
    from torchrl_has.envs import make_env
    from torchrl_has.transforms import OptionScheduler

    env = make_env(task, seed=0, num_envs=num_envs)
    if scheduler:
        env.append_transform(OptionScheduler(6, 3))
    action_spec = env.full_action_spec["action"]
    state = {"td": env.reset()}

    def act():
        # the same random action and option with and without the scheduler, so the rows
        # differ by the transform alone (a spec's rand() would also sample the option)
        td = state["td"]
        td.set("action", action_spec.rand())
        td.set("option", torch.rand(*td.batch_size, 6) * 2 - 1)

    def step():
        _, state["td"] = env.step_and_maybe_reset(state["td"])

    return step, act


def lockstep_rates(cases: dict, steps: int) -> dict:
    """Steps/s of each case, the cases stepped in turn one step at a time (each step timed
    alone, its policy call not), so a drift of the machine's speed reaches all alike."""
    for step, act in cases.values():  # warm-up
        for _ in range(20):
            act()
            step()
    elapsed = dict.fromkeys(cases, 0.0)
    for _ in range(steps):
        for name, (step, act) in cases.items():
            act()
            t0 = time.perf_counter()
            step()
            elapsed[name] += time.perf_counter() - t0
    return {name: steps / t for name, t in elapsed.items()}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--steps", type=int, default=2000, help="steps of each case")
    parser.add_argument("--batched", type=int, default=4)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cases = {("raw gymnasium", 1): raw_gym(args.task)}
    for n in (1, args.batched):
        kind = "GymEnv" if n == 1 else "SerialEnv"
        cases[(f"{kind} + transforms", n)] = stack(args.task, n, scheduler=False)
        cases[(f"{kind} + transforms + OptionScheduler", n)] = stack(args.task, n, scheduler=True)
    # a batched case's step moves n envs
    rates = {key: r * key[1] for key, r in lockstep_rates(cases, args.steps).items()}
    raw = rates[("raw gymnasium", 1)]
    rows, plain = [], None
    for (name, n), r in rates.items():
        overhead = ""
        if name.endswith("OptionScheduler"):
            overhead = f"{100 * (plain / r - 1):+.1f}% time per step"
        else:
            plain = r
        rows.append([name, n, r, r / raw, overhead])
    print(f"{args.task}, random actions, {args.steps} steps of each case in lockstep, {machine()}\n")
    print(table(["env", "envs", "env steps/s", "vs raw", "scheduler overhead"], rows))


if __name__ == "__main__":
    main()
