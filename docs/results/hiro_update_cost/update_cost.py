"""The cost of one HIRO / HRAC update at FetchReach's shapes (observation 13 with the goal,
state 10, action 4, the gripper's 3-D subgoal; c = 10, 10 candidates, 2 x 256 networks,
batch 256: the defaults), on the reference path (TorchRL's TD3Loss and SoftUpdate, the
correction's candidates in one tensordict pass) and the code's path (``fast_losses=True``).

    OMP_NUM_THREADS=1 python update_cost.py [--n 10] [--rounds 5] [--out update_cost.json]

Each case runs ``--n`` updates per round (the high level's ``--n // 2``), the cases
interleaved round after round; the median round is reported, in ms per update. The parts of
the high level's update are timed alone beside them: the correction (one pass / blocks of
rows), its three matmuls on all 25,600 rows alone (the floor of any exact correction), and
the high level's update without the correction (``hiro.correction=false``: the TD3 step).
"""
import argparse
import json
import statistics
import subprocess
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_has import _keys
from torchrl_has.agents.hiro import HIROAgent, HIROConfig, subgoal_indices
from torchrl_has.objectives.hiro import CORRECTION_ROWS, correct_subgoals

OBS, STATE, ACT, C, BATCH, HIDDEN = 13, 10, 4, 10, 256, (256, 256)
INDICES = subgoal_indices("FetchReach")


def agent(fast: bool, **config) -> HIROAgent:
    torch.manual_seed(0)
    a = HIROAgent(HIROConfig(c=C, **config), obs_dim=OBS, state_dim=STATE, action_spec=Bounded(-1.0, 1.0, shape=(ACT,)),
                  indices=INDICES, hidden=HIDDEN, fast_losses=fast)
    g = torch.Generator().manual_seed(0)
    a.obs_norm.norm.update(torch.randn(1000, OBS, generator=g))
    a.state_norm.norm.update(torch.randn(1000, STATE, generator=g))
    if a.adjacency_memory is not None:  # psi trained on a random walk's cells
        walk = (torch.randn(1, 400, STATE, generator=g) * 0.02).cumsum(1)
        a.adjacency_memory.add(TensorDict({_keys.STATE: walk, ("next", _keys.DONE): torch.zeros(1, 400, 1, dtype=torch.bool)},
                                          [1, 400]))
        a.train_adjacency()
    return a


def batches():
    g = torch.Generator().manual_seed(1)
    n = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    u = lambda *s: torch.rand(*s, generator=g) * 2 - 1  # noqa: E731
    flags = lambda p: torch.rand(BATCH, 1, generator=g) < p  # noqa: E731
    g3 = len(INDICES)
    low = TensorDict({
        _keys.STATE: n(BATCH, STATE), _keys.SUBGOAL: 0.1 * n(BATCH, g3), _keys.ACTION: u(BATCH, ACT),
        "next": {_keys.STATE: n(BATCH, STATE), _keys.SUBGOAL: 0.1 * n(BATCH, g3),
                 _keys.SUBGOAL_REWARD: -torch.rand(BATCH, 1, generator=g), _keys.DONE: flags(0.02),
                 _keys.TERMINATED: torch.zeros(BATCH, 1, dtype=torch.bool)},
    }, [BATCH])
    high = TensorDict({
        _keys.OBSERVATION: n(BATCH, OBS), _keys.SUBGOAL_PROPOSAL: u(BATCH, g3),
        _keys.SEGMENT_STATES: n(BATCH, C, STATE), _keys.SEGMENT_ACTIONS: u(BATCH, C, ACT),
        _keys.SEGMENT_LENGTH: torch.full((BATCH, 1), C),
        "next": {_keys.OBSERVATION: n(BATCH, OBS), _keys.STATE: n(BATCH, STATE),
                 _keys.REWARD: -torch.rand(BATCH, 1, generator=g), _keys.DONE: flags(0.2),
                 _keys.TERMINATED: torch.zeros(BATCH, 1, dtype=torch.bool)},
    }, [BATCH])
    return low, high


def cases():
    low, high = batches()
    out = {}
    for path, fast in (("reference", False), ("fast", True)):
        hiro, hrac, plain = agent(fast), agent(fast, adjacency=True), agent(fast, correction=False)
        rows = CORRECTION_ROWS if fast else None
        out[f"low level ({path})"] = (lambda a=hiro: a.update_low(low.clone()), 1)
        out[f"HIRO high level ({path})"] = (lambda a=hiro: a.update_high(high.clone()), 2)
        out[f"HRAC high level ({path})"] = (lambda a=hrac: a.update_high(high.clone()), 2)
        out[f"correction alone ({path})"] = (
            lambda a=hiro, r=rows: correct_subgoals(high.clone(), a.low_actor, a.state_norm, a.indices, a.scale,
                                                     a.config.candidates, rows=r), 2)
        out[f"high level without the correction ({path})"] = (lambda a=plain: a.update_high(high.clone()), 1)
    net = agent(True).low_actor.module[0].module
    x = torch.randn(BATCH * 10 * C, STATE + len(INDICES))

    @torch.no_grad()
    def matmuls():
        for i in range(0, x.shape[0], CORRECTION_ROWS):
            h = x[i:i + CORRECTION_ROWS]
            for layer in net:
                h = torch.relu_(h) if isinstance(layer, torch.nn.ReLU) else layer(h)
    out["the correction's matmuls alone, blocked"] = (matmuls, 2)
    return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    runs = cases()
    times = {name: [] for name in runs}
    for run, _ in runs.values():
        run()  # warm-up
        run()
    for _ in range(args.rounds):
        for name, (run, divisor) in runs.items():
            n = max(1, args.n // divisor)
            start = time.perf_counter()
            for _ in range(n):
                run()
            times[name].append(1000 * (time.perf_counter() - start) / n)
    here = Path(__file__).resolve().parent
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True).stdout.strip()
    result = {"threads": torch.get_num_threads(), "commit": commit, "rounds": args.rounds,
              "ms_per_update": {name: round(statistics.median(t), 1) for name, t in times.items()},
              "rounds_ms": {name: [round(v, 1) for v in t] for name, t in times.items()}}
    for name, ms in result["ms_per_update"].items():
        print(f"{name}: {ms} ms")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
