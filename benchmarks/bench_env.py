"""Env stepping: raw gymnasium vs our env stack (wrapper, transforms, scheduler).

    python benchmarks/bench_env.py [--task FetchPush] [--steps 200] [--rounds 9]

Each row steps the same task with random actions (and random options, which only the
scheduler reads); the scheduler's overhead is the ratio
of the stack with and without the OptionScheduler. The cases run interleaved, round after
round (this machine's speed drifts), and each row is its median round.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import interleaved_rates, machine, table  # noqa: E402

import torch  # noqa: E402


def raw_gym(task: str, steps: int):
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(f"{task}-v4")
    env.reset(seed=0)

    def run():
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()

    return run


def stack(task: str, steps: int, num_envs: int, scheduler: bool):
    from torchrl_has.envs import make_env
    from torchrl_has.transforms import OptionScheduler

    env = make_env(task, seed=0, num_envs=num_envs)
    if scheduler:
        env.append_transform(OptionScheduler(6, 3))
    n = max(steps // num_envs, 1)
    action_spec = env.full_action_spec["action"]

    def policy(td):
        # the same random action and option with and without the scheduler, so the rows
        # differ by the transform alone (a spec's rand() would also sample the option)
        td.set("action", action_spec.rand())
        return td.set("option", torch.rand(*td.batch_size, 6) * 2 - 1)

    return lambda: env.rollout(n, policy, break_when_any_done=False)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--steps", type=int, default=200, help="env steps per case and round")
    parser.add_argument("--rounds", type=int, default=9, help="interleaved rounds (the median is shown)")
    parser.add_argument("--batched", type=int, default=4)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cases = {("raw gymnasium", 1): raw_gym(args.task, args.steps)}
    for n in (1, args.batched):
        kind = "GymEnv" if n == 1 else "SerialEnv"
        cases[(f"{kind} + transforms", n)] = stack(args.task, args.steps, n, scheduler=False)
        cases[(f"{kind} + transforms + OptionScheduler", n)] = stack(args.task, args.steps, n, scheduler=True)
    # each case steps args.steps env steps per call (a rollout of steps / n batched steps)
    rates = {key: r * (args.steps // key[1]) * key[1]
             for key, r in interleaved_rates(cases, 1, args.rounds).items()}
    raw = rates[("raw gymnasium", 1)]
    rows, plain = [], None
    for (name, n), r in rates.items():
        overhead = ""
        if name.endswith("OptionScheduler"):
            overhead = f"{100 * (plain / r - 1):+.1f}% time per step"
        else:
            plain = r
        rows.append([name, n, r, r / raw, overhead])
    print(f"{args.task}, random actions, {args.steps} steps per case in each of {args.rounds} interleaved "
          f"rounds (medians), {machine()}\n")
    print(table(["env", "envs", "steps/s", "vs raw", "scheduler overhead"], rows))


if __name__ == "__main__":
    main()
