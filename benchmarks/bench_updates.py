"""Update speed: each HAS learner, one full HAS update step, TorchRL's stock SACLoss update
and a plain-PyTorch SAC update of the same shapes, against the arithmetic bound. The HAS
levels run two ways: TorchRL's SACLoss (reference) and FastSACLoss (the default).

    python benchmarks/bench_updates.py [--batch 256] [--n 10] [--rounds 9]

Shapes: obs 28, action 4, option 6, two hidden layers of 256 (FetchPush). FLOPs per update
are counted from the layer shapes (see ``sac_like_flops``); the bound is FLOPs / (256x256 matmul
GFLOP/s, measured interleaved with the cases), and "of bound" is the share of the measured time it
accounts for. The cases run interleaved, round after round, and each row is its median round.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import interleaved_rates, machine, table  # noqa: E402

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torch import nn  # noqa: E402

OBS, STATE, ACT, OPT, HID = 28, 25, 4, 6, 256


MATMULS = 25  # per call of the matmul case


def matmul_case(size: int = 256):
    a, b = torch.randn(size, size), torch.randn(size, size)

    def run():
        for _ in range(MATMULS):
            a @ b

    return run


def mlp_flops(inputs: int, outputs: int, batch: int) -> float:
    """Forward matmul FLOPs of a two-hidden-layer MLP on a batch."""
    return 2 * batch * (inputs * HID + HID * HID + HID * outputs)


def sac_like_flops(obs: int, act: int, extra: int, batch: int, extra_target_passes: int = 0) -> float:
    """Matmul FLOPs of one SAC update, counted from the layer shapes.

    Forward: the actor on s' (no grad) and on s; the twin critics on (s', a') (no grad),
    on (s, a) and on (s, a~) (+ ``extra_target_passes`` no-grad passes). Backward, at
    2x a forward where weights and inputs need gradients and 1x where only inputs do:
    the actor on s (2x), the critics on (s, a) (2x) and on (s, a~) (1x: their
    parameters are detached there). The same count for every path.
    """
    actor = mlp_flops(obs + extra, 2 * act, batch)
    twin = 2 * mlp_flops(obs + extra + act, 1, batch)
    forward = 2 * actor + (3 + extra_target_passes) * twin
    backward = 2 * actor + 2 * twin + twin
    return forward + backward


FLOPS = {
    "TorchRL SACLoss (stock, via FlatSACAgent)": lambda b: sac_like_flops(OBS, ACT, 0, b),
    "TorchRL SACLoss + fused Adam (the flat baseline)": lambda b: sac_like_flops(OBS, ACT, 0, b),
    "plain-PyTorch SAC (fused Adam)": lambda b: sac_like_flops(OBS, ACT, 0, b),
    "flat SAC, FastSACLoss (optim.fast_sac=true)": lambda b: sac_like_flops(OBS, ACT, 0, b),
    "HAS low level (SAC on r_in)": lambda b: sac_like_flops(OBS, ACT, OPT, b)
    + mlp_flops(STATE, OPT, b),  # the intrinsic reward's discriminator pass
    # Eq. 6 evaluates the target critics at o_t as well as at o+
    "HAS high level (SAC, Eq. 6)": lambda b: sac_like_flops(OBS, OPT, 0, b, extra_target_passes=1),
    "HAS discriminator": lambda b: 3 * mlp_flops(STATE, OPT, b),
}
FLOPS["HAS low level, reference path (TorchRL SACLoss)"] = FLOPS["HAS low level (SAC on r_in)"]
FLOPS["HAS high level, reference path"] = FLOPS["HAS high level (SAC, Eq. 6)"]
FLOPS["HAS full step (one of each)"] = lambda b: sum(
    FLOPS[k](b) for k in ("HAS low level (SAC on r_in)", "HAS high level (SAC, Eq. 6)", "HAS discriminator"))


def low_batch(b: int) -> TensorDict:
    # the option bookkeeping that anchored skills read (the state at the option's start)
    option = {"option_origin": torch.randn(b, STATE), "prev_option": torch.rand(b, OPT) * 2 - 1,
              "is_init": torch.zeros(b, 1, dtype=torch.bool)}
    return TensorDict({
        "observation": torch.randn(b, OBS), "state": torch.randn(b, STATE),
        "option": torch.rand(b, OPT) * 2 - 1, "action": torch.rand(b, ACT) * 2 - 1, **option,
        "next": {"observation": torch.randn(b, OBS), "state": torch.randn(b, STATE),
                 "option": torch.rand(b, OPT) * 2 - 1, **{k: v.clone() for k, v in option.items()},
                 "option_end": torch.zeros(b, 1, dtype=torch.bool),
                 "done": torch.zeros(b, 1, dtype=torch.bool),
                 "terminated": torch.zeros(b, 1, dtype=torch.bool),
                 "reward": -0.1 * torch.ones(b, 1)},
    }, [b])


def high_batch(b: int) -> TensorDict:
    return low_batch(b)


def stock_sac(b: int, fused_adam: bool = False, fast_loss: bool = False):
    """TorchRL's SACLoss update as FlatSACAgent runs it; ``fused_adam=False``: with torch's
    default (foreach) Adam, i.e. what a TorchRL user gets without choosing; ``fast_loss``:
    the same agent through FastSACLoss (``optim.fast_sac=true``)."""
    from torchrl.data import Bounded

    from torchrl_has.agents.sac import FlatSACAgent, SACConfig

    agent = FlatSACAgent(SACConfig(hidden=(HID, HID), fast_loss=fast_loss), OBS, Bounded(-1.0, 1.0, shape=(ACT,)))
    if not fused_adam:
        agent.optimizers["sac"] = torch.optim.Adam(agent.loss.parameters(), lr=3e-4)
    batch = low_batch(b)
    return lambda: agent.update("sac", batch.clone())


class _PlainSAC:
    """SAC in plain PyTorch (twin critics, tanh-Gaussian actor, auto alpha), same shapes."""

    def __init__(self, b: int):
        def net(i, o):
            return nn.Sequential(nn.Linear(i, HID), nn.ReLU(), nn.Linear(HID, HID), nn.ReLU(), nn.Linear(HID, o))

        self.actor = net(OBS, 2 * ACT)
        self.q = nn.ModuleList([net(OBS + ACT, 1) for _ in range(2)])
        self.q_target = nn.ModuleList([net(OBS + ACT, 1) for _ in range(2)])
        self.q_target.load_state_dict(self.q.state_dict())
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.opt = torch.optim.Adam([*self.actor.parameters(), *self.q.parameters(), self.log_alpha], lr=3e-4,
                                    fused=True)
        self.s, self.a = torch.randn(b, OBS), torch.rand(b, ACT) * 2 - 1
        self.r, self.s2 = -0.1 * torch.ones(b, 1), torch.randn(b, OBS)

    def sample(self, s):
        mu, log_std = self.actor(s).chunk(2, -1)
        std = log_std.clamp(-5, 2).exp()
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mu) / std) ** 2 - std.log() - 0.9189).sum(-1, keepdim=True)
        return a, logp - torch.log(1 - a.pow(2) + 1e-6).sum(-1, keepdim=True)

    def __call__(self):
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            a2, logp2 = self.sample(self.s2)
            x2 = torch.cat([self.s2, a2], -1)
            y = self.r + 0.99 * (torch.min(*[q(x2) for q in self.q_target]) - alpha * logp2)
        x = torch.cat([self.s, self.a], -1)
        q_loss = sum(((q(x) - y) ** 2).mean() for q in self.q)
        a, logp = self.sample(self.s)
        xa = torch.cat([self.s, a], -1)
        for p in self.q.parameters():
            p.requires_grad_(False)
        pi_loss = (alpha * logp - torch.min(*[q(xa) for q in self.q])).mean()
        for p in self.q.parameters():
            p.requires_grad_(True)
        alpha_loss = -(self.log_alpha * (logp.detach() - ACT)).mean()
        self.opt.zero_grad()
        (q_loss + pi_loss + alpha_loss).backward()
        self.opt.step()
        with torch.no_grad():
            for p, pt in zip(self.q.parameters(), self.q_target.parameters()):
                pt.lerp_(p, 0.005)


def has_learners(b: int):
    from torchrl.data import Bounded

    from torchrl_has.agents.has import HASAgent, HASConfig
    from torchrl_has.config import NetworkConfig

    from torchrl_has.settings import replace_settings

    # today's defaults otherwise (anchored 3-D skills would shrink the option inputs)
    config = replace_settings(HASConfig(network=NetworkConfig(hidden=(HID, HID))), {"scheduler.option_dim": OPT})
    agent = HASAgent(config, OBS, STATE, Bounded(-1.0, 1.0, shape=(ACT,)))
    reference = HASAgent(config, OBS, STATE, Bounded(-1.0, 1.0, shape=(ACT,)),
                         fast_losses=False)
    low, high = low_batch(b), high_batch(b)
    fns = {
        "HAS low level, reference path (TorchRL SACLoss)": lambda: reference.update_low(low.clone()),
        "HAS high level, reference path": lambda: reference.update_high(high.clone()),
        "HAS low level (SAC on r_in)": lambda: agent.update_low(low.clone()),
        "HAS high level (SAC, Eq. 6)": lambda: agent.update_high(high.clone()),
        "HAS discriminator": lambda: agent.update_discriminator(low.clone()),
    }

    learners = [fns[k] for k in ("HAS low level (SAC on r_in)", "HAS high level (SAC, Eq. 6)",
                                 "HAS discriminator")]

    def full():
        for fn in learners:
            fn()

    fns["HAS full step (one of each)"] = full
    return fns


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--n", type=int, default=10, help="updates per case and round")
    parser.add_argument("--rounds", type=int, default=9, help="interleaved rounds (the median is shown)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cases = {"256x256 matmul": matmul_case(),
             "TorchRL SACLoss (stock, via FlatSACAgent)": stock_sac(args.batch),
             "TorchRL SACLoss + fused Adam (the flat baseline)": stock_sac(args.batch, fused_adam=True),
             "plain-PyTorch SAC (fused Adam)": _PlainSAC(args.batch),
             "flat SAC, FastSACLoss (optim.fast_sac=true)": stock_sac(args.batch, fused_adam=True, fast_loss=True)}
    cases.update(has_learners(args.batch))
    rates = interleaved_rates(cases, args.n, args.rounds)
    gflops = 2 * 256**3 * MATMULS * rates.pop("256x256 matmul") / 1e9
    stock = None  # the first case
    rows = []
    for name, ups in rates.items():
        f = FLOPS[name](args.batch)
        bound_s = f / (gflops * 1e9)
        stock = stock or ups
        rows.append([name, ups, 1000 / ups, f / 1e9, f"{100 * bound_s * ups:.0f}%", ups / stock])
    print(f"batch {args.batch}, hidden {HID}x2, {machine()}; 256x256 matmul: {gflops:.0f} GFLOP/s\n")
    print(table(["update", "updates/s", "ms/update", "GFLOP/update", "of bound", "vs stock"], rows))


if __name__ == "__main__":
    main()
