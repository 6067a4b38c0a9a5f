"""An outside reference for the flat recipe: Stable-Baselines3's SAC (or TQC) with its own
hindsight relabelling on FetchPush, at settings chosen on the command line.

It answers one question about the `sac_her` runs that stay at chance: is it the recipe (width,
batch, update ratio) or this library's implementation? Run at `sac_her`'s scaled-down
settings, a learner written elsewhere either leaves chance where ours does not (then ours has a
defect) or stays with it (then the recipe does).

Not a project dependency: it runs in its own environment,

    python3.11 -m venv VENV && VENV/bin/pip install torch==2.13.0 && \
    VENV/bin/pip install -c constraints.txt stable-baselines3 sb3-contrib gymnasium-robotics mujoco

(the project's constraints without its torch pin; measured with stable-baselines3 2.9.2 and
sb3-contrib 2.9.2). Evaluation: ``--eval-episodes`` deterministic episodes every
``--eval-every`` env steps on a second env seeded ``seed + 10000``; the success of an episode
is the env's ``is_success`` at its last step. Writes ``OUT/evals.csv`` (step, success, wall
clock) and, every ``--save-every`` steps, ``OUT/model.zip`` and ``OUT/replay.pkl``;
``--resume`` continues from them; ``--chance`` replays the zero action on each evaluation's
episodes (``OUT/chance.csv``).

    OMP_NUM_THREADS=1 VENV/bin/python sb3_reference.py --out DIR --steps 200000 --seed 0
"""

from __future__ import annotations

import argparse
import csv
import os
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import torch
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback


def evaluate(model, env, episodes: int, rng_seed: int) -> float:
    wins = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=rng_seed + i)
        done = False
        info = {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        wins += float(info.get("is_success", 0.0))
    return wins / episodes


class Evaluations(BaseCallback):
    def __init__(self, args, eval_env, start_time: float, clock0: float):
        super().__init__()
        self.args, self.eval_env = args, eval_env
        self.start, self.clock0 = start_time, clock0
        self.n_evals = 0

    def _on_step(self) -> bool:
        step = self.num_timesteps
        if step % self.args.eval_every == 0:
            t0 = time.time()
            success = evaluate(self.model, self.eval_env, self.args.eval_episodes,
                               self.args.seed + 10000 + step)
            wall = self.clock0 + time.time() - self.start
            path = os.path.join(self.args.out, "evals.csv")
            new = not os.path.exists(path)
            with open(path, "a", newline="") as f:
                w = csv.writer(f)
                if new:
                    w.writerow(["step", "success", "wall_s", "eval_s", "ent_coef"])
                ent = float(torch.exp(self.model.log_ent_coef.detach()).item()) \
                    if getattr(self.model, "log_ent_coef", None) is not None else float("nan")
                w.writerow([step, success, round(wall, 1), round(time.time() - t0, 1), ent])
            print(f"step {step} success {success:.2f} wall {wall:.0f}s ent_coef {ent:.2e}", flush=True)
        if step % self.args.save_every == 0:
            self.model.save(os.path.join(self.args.out, "model.zip"))
            self.model.save_replay_buffer(os.path.join(self.args.out, "replay.pkl"))
            with open(os.path.join(self.args.out, "clock.txt"), "w") as f:
                f.write(f"{step} {self.clock0 + time.time() - self.start}\n")
        return True


class _Zero:
    def __init__(self, env):
        self.shape = env.action_space.shape

    def predict(self, obs, deterministic=True):
        return np.zeros(self.shape, dtype=np.float32), None


def chance(args) -> None:
    """The zero action on each evaluation's episodes (the same reset seeds): the chance level
    that an evaluation of OUT/evals.csv is to be read against."""
    env = gym.make("FetchPush-v4")
    with open(os.path.join(args.out, "evals.csv")) as f:
        steps = [int(r["step"]) for r in csv.DictReader(f)]
    with open(os.path.join(args.out, "chance.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "zero_action_success"])
        for step in steps:
            w.writerow([step, evaluate(_Zero(env), env, args.eval_episodes, args.seed + 10000 + step)])
    print(f"chance for {len(steps)} evaluations: {os.path.join(args.out, 'chance.csv')}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--steps", type=int, default=200_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--algo", choices=["sac", "tqc"], default="sac")
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--gamma", type=float, default=0.98)
    p.add_argument("--tau", type=float, default=0.005)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--gradient-steps", type=int, default=1)
    p.add_argument("--buffer", type=int, default=1_000_000)
    p.add_argument("--eval-every", type=int, default=5000)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--save-every", type=int, default=25_000)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--chance", action="store_true",
                   help="only replay the zero action on the episodes of OUT/evals.csv (chance.csv)")
    args = p.parse_args()
    torch.set_num_threads(1)
    os.makedirs(args.out, exist_ok=True)
    gym.register_envs(gymnasium_robotics)
    if args.chance:
        chance(args)
        return
    env = gym.make("FetchPush-v4")
    eval_env = gym.make("FetchPush-v4")
    cls = SAC
    if args.algo == "tqc":
        from sb3_contrib import TQC
        cls = TQC
    model_path = os.path.join(args.out, "model.zip")
    clock0 = 0.0
    if args.resume and os.path.exists(model_path):
        model = cls.load(model_path, env=env)
        model.load_replay_buffer(os.path.join(args.out, "replay.pkl"))
        with open(os.path.join(args.out, "clock.txt")) as f:
            clock0 = float(f.read().split()[1])
        remaining = args.steps - model.num_timesteps
        reset = False
    else:
        model = cls(
            "MultiInputPolicy", env, seed=args.seed, batch_size=args.batch, gamma=args.gamma,
            tau=args.tau, learning_rate=args.lr, buffer_size=args.buffer, learning_starts=1000,
            train_freq=1, gradient_steps=args.gradient_steps,
            replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
            policy_kwargs=dict(net_arch=list(args.hidden)), verbose=0,
        )
        remaining = args.steps
        reset = True
    print(f"{args.algo} hidden {args.hidden} batch {args.batch} gamma {args.gamma} tau {args.tau} "
          f"lr {args.lr} seed {args.seed}: {remaining} steps to go", flush=True)
    model.learn(remaining, callback=Evaluations(args, eval_env, time.time(), clock0),
                reset_num_timesteps=reset)
    np.savetxt(os.path.join(args.out, "done.txt"), [model.num_timesteps])


if __name__ == "__main__":
    main()
