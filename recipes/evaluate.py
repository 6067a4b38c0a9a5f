"""Evaluate a trained agent on new episodes: a run's checkpoint, or a policy file alone.

SOURCE is a run directory (its ``checkpoint.pt``) or a policy file (``policy.pt``, which every
run writes at its end: the agent's networks and normaliser statistics, a few MB; the headline
runs' files are under ``docs/results/``). A flat SAC agent is evaluated once; a HAS agent runs
``--episodes`` deterministic episodes (both policies act with their means) once per rule of
``--switch``: ``sample`` switches with probability beta,
``greedy`` iff beta > 0.5 (``eval.switch``; docs/DESIGN.md "Evaluation"). Every rule meets the same
episodes: the evaluation env is rebuilt with ``--seed`` and the torch generator reseeded before
each. Prints, and writes to ``evaluate.json`` beside SOURCE (or ``--out``), the success rate,
the reach and hold rates (the goal reached at some step; the share of the steps after it spent
there), return, and for HAS the option length and switch rate of each rule.

Example:
    MUJOCO_GL=egl python recipes/evaluate.py runs/sweeps/reach/has_s0 --episodes 100
    MUJOCO_GL=egl python recipes/evaluate.py docs/results/reach30k_defaults/policy_has_s0.pt --episodes 50 --seed 1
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

from torchrl_has.checkpoint import CheckpointError  # noqa: E402
from torchrl_has.evaluation import evaluate  # noqa: E402
from torchrl_has.modules.termination import EVAL_SWITCHES  # noqa: E402
from torchrl_has.train import episode_limit, load_trained, make_train_env  # noqa: E402


def evaluate_switch_rules(source: Path, rules: list[str], episodes: int, seed: int) -> dict[str, dict]:
    """{rule: evaluation metrics} of the trained agent in ``source`` (a run directory or a
    policy file), each rule on the same episodes; ``{"policy": metrics}`` for an agent
    without a scheduler (flat SAC and the other baselines)."""
    cfg, agent = load_trained(source)
    scheduled = cfg.algorithm == "has"
    results = {}
    for rule in (rules if scheduled else ["policy"]):
        if scheduled:
            agent.termination.eval_switch = rule
        env = make_train_env(cfg, seed=seed, num_envs=1)
        try:
            torch.manual_seed(seed)
            limit = episode_limit(env, cfg.action_repeat, cfg.env.max_episode_steps)
            results[rule] = evaluate(agent.policy, env, episodes, limit)
        finally:
            env.close()
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path, help="a run directory with checkpoint.pt, or a policy file")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per rule")
    parser.add_argument("--switch", default=",".join(EVAL_SWITCHES),
                        help=f"comma-separated rules among {', '.join(EVAL_SWITCHES)}")
    parser.add_argument("--seed", type=int, default=10_000, help="evaluation env seed")
    parser.add_argument("--out", type=Path, default=None,
                        help="where to write the figures (default RUN_DIR/evaluate.json)")
    args = parser.parse_args(argv)
    rules = [r for r in args.switch.split(",") if r]
    bad = [r for r in rules if r not in EVAL_SWITCHES]
    if bad or not rules:
        parser.error(f"--switch takes {', '.join(EVAL_SWITCHES)}; got {args.switch!r}")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if not args.source.exists():
        parser.error(f"{args.source} does not exist (give a run directory or a policy file)")
    torch.set_num_threads(1)
    try:
        results = evaluate_switch_rules(args.source, rules, args.episodes, args.seed)
    except (CheckpointError, FileNotFoundError) as err:
        parser.error(str(err))
    for rule, m in results.items():
        hold = f", held {m['hold_rate']:.2f} of the steps after" if "hold_rate" in m else ""
        options = (f", option length {m['option_length']:.2f}, switch rate {m['switch_rate']:.2f}"
                   if "option_length" in m else "")
        print(f"{rule:>7}: success {m['success_rate']:.2f} (goal reached in {m['reach_rate']:.2f}"
              f"{hold}), return {m['return']:.2f}{options} ({args.episodes} episodes, seed {args.seed})")
    folder = args.source if args.source.is_dir() else args.source.parent
    out = args.out or folder / "evaluate.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"episodes": args.episodes, "seed": args.seed, "results": results}, indent=2))
    print(f"written: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
