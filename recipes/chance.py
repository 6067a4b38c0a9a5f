"""Chance level of a run's evaluations: the success of a policy that never moves, on its episodes.

On Push, PickAndPlace and Slide some goals lie within the success radius of the object's start,
so an agent that learnt nothing still succeeds on them. This recipe rebuilds RUN_DIR's
evaluation env as training built it (the run's task, seed + 10000 and evaluation envs) and
evaluates the zero action on as many evaluations of ``eval.episodes`` episodes as the run made.
The Fetch tasks end every episode at 50 steps whatever the agent does, so the zero action meets
the very goals and object positions that the run's evaluations met, one evaluation after
another. Prints the mean chance success, how many of the run's evaluations equal it point by
point and how many exceed it, and writes ``RUN_DIR/chance.json`` and, with ``--plot``, the
run's evaluation curve over its chance curve.

With ``--task`` instead of a run directory, it measures a task's chance level itself: the zero
action's and uniformly random actions' success over ``--episodes`` new episodes.

Example:
    MUJOCO_GL=egl python recipes/chance.py /work/runs/push200k/has_s0 --plot chance.png
    python recipes/chance.py --task PointMassFar --episodes 1000
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
os.environ.setdefault("RL_WARNINGS", "0")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from torchrl_has import _keys  # noqa: E402
from torchrl_has.checkpoint import load_checkpoint  # noqa: E402
from torchrl_has.envs import make_env  # noqa: E402
from torchrl_has.evaluation import evaluate  # noqa: E402
from torchrl_has.train import EVAL_SEED_OFFSET, config_from_dict, episode_limit  # noqa: E402


def zero_action(env):
    """The policy that never moves on ``env``: a zero action (the middle of every Fetch action box)."""
    shape = env.action_spec.shape[len(env.batch_size):]
    return lambda td: td.set(_keys.ACTION, torch.zeros(*td.batch_size, *shape))


def random_action(env, generator: torch.Generator):
    """Uniformly random actions in ``env``'s action box."""
    space = env.action_spec.space
    low, high = space.low, space.high
    shape = env.action_spec.shape[len(env.batch_size):]

    def act(td):
        u = torch.rand(*td.batch_size, *shape, generator=generator)
        return td.set(_keys.ACTION, low + (high - low) * u)

    return act


def task_chance(task: str, episodes: int, seed: int = 0) -> dict:
    """The zero action's and uniform random actions' success and reach rates on ``episodes``
    new episodes of ``task`` (each policy on the same reset seed)."""
    out = {"task": task, "episodes": episodes, "seed": seed}
    for name in ("zero", "random"):
        env = make_env(task, seed=seed)
        policy = zero_action(env) if name == "zero" else random_action(
            env, torch.Generator().manual_seed(seed))
        m = evaluate(policy, env, episodes, episode_limit(env))
        env.close()
        out[name] = {"success_rate": m["success_rate"], "reach_rate": m["reach_rate"]}
    return out


def evaluation_env(cfg):
    """The run's evaluation env without its agent's transforms: the same seed and envs as
    training's (``Trainer.eval_env``), so the same resets."""
    return make_env(cfg.env.task, seed=cfg.seed + EVAL_SEED_OFFSET, num_envs=cfg.eval.envs,
                    max_episode_steps=cfg.env.max_episode_steps)


def chance_curve(run_dir: Path, evals: int | None = None, *, progress: bool = True) -> dict:
    """The zero action's success on the evaluation episodes of ``run_dir``, one value per evaluation.

    Returns ``{"task", "seed", "episodes", "frames", "chance", "run"}``: the frames and success
    rates of the run's evaluations (``run``) and the zero action's success on each of them
    (``chance``). ``evals`` caps how many evaluations are replayed (default: all the run made).
    """
    state, _ = load_checkpoint(run_dir)
    cfg = config_from_dict(state["config"])
    made = list(state["evals"])
    if evals is not None:
        if evals < 1:
            raise ValueError(f"evals must be >= 1, got {evals}")
        made = made[:evals]
    if not made:
        raise ValueError(f"{run_dir} holds no evaluation yet")
    env = evaluation_env(cfg)
    try:
        still, limit = zero_action(env), episode_limit(env, max_episode_steps=cfg.env.max_episode_steps)
        chance = [evaluate(still, env, cfg.eval.episodes, limit)["success_rate"]
                  for _ in tqdm(made, desc="chance", unit="eval", disable=not progress)]
    finally:
        env.close()
    return {"task": cfg.env.task, "seed": cfg.seed, "episodes": cfg.eval.episodes,
            "frames": [e["frames"] for e in made], "chance": chance,
            "run": [e["eval/success_rate"] for e in made]}


def summarize(curve: dict) -> dict[str, float]:
    """Mean chance and run success, and how many evaluations equal / exceed / fall below chance."""
    pairs = list(zip(curve["run"], curve["chance"]))
    n = len(pairs)
    return {"evaluations": n,
            "chance_mean": sum(curve["chance"]) / n,
            "run_mean": sum(curve["run"]) / n,
            "equal": sum(abs(r - c) < 1e-9 for r, c in pairs),
            "above": sum(r > c + 1e-9 for r, c in pairs),
            "below": sum(r < c - 1e-9 for r, c in pairs)}


def plot(curve: dict, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")  # headless: files only
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.step(curve["frames"], curve["chance"], where="mid", color="0.6", label="zero action (chance)")
    ax.plot(curve["frames"], curve["run"], color="C0", lw=1, label="the run's evaluations")
    ax.set(xlabel="env steps", ylabel="success rate", ylim=(-0.02, 1.02), title=title)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, nargs="?", help="a run directory with checkpoint.pt")
    parser.add_argument("--task", default=None,
                        help="instead of a run: the chance level of this task on new episodes")
    parser.add_argument("--episodes", type=int, default=1000, help="with --task: episodes per policy")
    parser.add_argument("--seed", type=int, default=0, help="with --task: the env's seed")
    parser.add_argument("--evals", type=int, default=None,
                        help="replay the first this many evaluations (default: all)")
    parser.add_argument("--out", type=Path, default=None,
                        help="where to write the figures (default RUN_DIR/chance.json)")
    parser.add_argument("--plot", type=Path, default=None, help="also draw the two curves to this PNG")
    args = parser.parse_args(argv)
    if (args.task is None) == (args.run_dir is None):
        parser.error("give a run directory or --task, not both")
    if args.task is not None:
        if args.episodes < 1:
            parser.error(f"--episodes must be >= 1, got {args.episodes}")
        try:
            result = task_chance(args.task, args.episodes, args.seed)
        except ValueError as e:
            parser.error(str(e))
        for name in ("zero", "random"):
            m = result[name]
            print(f"{args.task}, {args.episodes} episodes (seed {args.seed}), {name} action: "
                  f"success {m['success_rate']:.3f}, goal reached at some step {m['reach_rate']:.3f}")
        if args.out:
            args.out.write_text(json.dumps(result, indent=1))
            print(f"wrote {args.out}")
        return 0
    if args.evals is not None and args.evals < 1:
        parser.error(f"--evals must be >= 1, got {args.evals}")
    try:
        curve = chance_curve(args.run_dir, args.evals)
    except (FileNotFoundError, ValueError) as e:
        parser.error(str(e))
    s = summarize(curve)
    print(f"{curve['task']} seed {curve['seed']}, {s['evaluations']} evaluations of {curve['episodes']} "
          f"episodes: chance {s['chance_mean']:.3f}, the run {s['run_mean']:.3f}; the run equals chance "
          f"at {s['equal']}, is above it at {s['above']} and below it at {s['below']}")
    out = args.out or args.run_dir / "chance.json"
    out.write_text(json.dumps({**curve, "summary": s}, indent=1))
    print(f"wrote {out}")
    if args.plot:
        print(f"wrote {plot(curve, args.plot, f'{args.run_dir.name}: evaluations against chance')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
