"""The learning pieces of HIRO and HRAC beside TorchRL's ``TD3Loss``.

- :func:`correct_subgoals`: HIRO's off-policy correction (Nachum et al. 2018, Sec. 3.3):
  each stored high-level transition's subgoal is relabelled with the candidate under which
  the *current* low level most likely produced the stored actions;
- :class:`AdjacencyLoss`: HRAC's contrastive loss for the adjacency network psi
  (Zhang et al. 2020, Eq. 9);
- :class:`AdjacencyPenalty`: HRAC's adjacency constraint on the high level's subgoals
  (Eq. 10), added to its actor loss.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.modules import TanhModule

from torchrl_has import _keys
from torchrl_has.modules._nets import is_relu_mlp


def candidate_subgoals(
    original: torch.Tensor,
    start: torch.Tensor,
    end: torch.Tensor,
    scale: torch.Tensor,
    n: int = 10,
    *,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """HIRO's candidates ``[B, n, G]``: the original subgoal, the achieved displacement
    s_{t+c} - s_t, and n - 2 draws around the latter with std scale / 2 (the authors'
    code), every one clipped to the subgoal box [-scale, scale]."""
    if n < 2:
        raise ValueError(f"n must be >= 2 (the original and s_(t+c) - s_t), got {n}")
    diff = end - start
    noise = torch.randn(*diff.shape[:-1], n - 2, diff.shape[-1], generator=generator, dtype=diff.dtype)
    draws = diff.unsqueeze(-2) + noise * (0.5 * scale)
    cands = torch.cat([original.unsqueeze(-2), diff.unsqueeze(-2), draws], -2)
    return torch.maximum(torch.minimum(cands, scale), -scale)


def subgoal_log_likelihood(
    actions: torch.Tensor, predicted: torch.Tensor, length: torch.Tensor
) -> torch.Tensor:
    """log mu(a | s, g~) up to a constant, for a deterministic low level with Gaussian
    exploration: -1/2 sum_i ||a_i - mu(s_i, g~_i)||^2 over a segment's first ``length`` steps.

    ``actions`` ``[B, c, A]``; ``predicted`` ``[B, K, c, A]``; ``length`` ``[B, 1]``;
    returns ``[B, K]``.
    """
    c = actions.shape[-2]
    mask = (torch.arange(c) < length).to(actions.dtype)  # [B, c]
    sq = (predicted - actions.unsqueeze(1)).pow(2).sum(-1)  # [B, K, c]
    return -0.5 * (sq * mask.unsqueeze(1)).sum(-1)


#: rows of the low actor's pass at once in the correction: one block's activations
#: (2048 x 256 floats, 2 MiB) stay in cache, where one pass over all B x n x c rows (25,600
#: on the defaults, 26 MiB per layer) spent most of its time allocating and faulting in
#: fresh memory on this CPU
CORRECTION_ROWS = 2048
# a product of fewer than 4 rows rounds differently from the one-pass product here (MKL
# takes another kernel; measured), so no block has fewer, unless the whole batch has
_MIN_ROWS = 4


@torch.no_grad()
def correct_subgoals(
    batch: TensorDictBase,
    low_actor: TensorDictModuleBase,
    normalize_state: TensorDictModuleBase,
    indices: torch.Tensor,
    scale: torch.Tensor,
    n: int = 10,
    *,
    generator: torch.Generator | None = None,
    rows: int | None = CORRECTION_ROWS,
) -> tuple[torch.Tensor, torch.Tensor]:
    """HIRO's off-policy correction of a batch of high-level transitions.

    For each candidate g~ (:func:`candidate_subgoals`) the subgoal of segment step i
    follows the goal transition, g~_i = g~ + s_t - s_{t+i}, and the low level's actions
    mu(s_{t+i}, g~_i) are compared with the stored ones (:func:`subgoal_log_likelihood`).

    Args:
        batch: high-level transitions with ``"segment_states"`` ``[B, c, S]``,
            ``"segment_actions"`` ``[B, c, A]``, ``"segment_length"``,
            ``"subgoal_proposal"`` (the stored subgoal / scale) and ``("next", "state")``.
        low_actor: the deterministic low-level actor, reading ``"state_norm"`` and
            ``"subgoal_norm"`` and writing ``"action"``.
        normalize_state: writes ``"state_norm"`` from ``"state"``.
        indices, scale: the subgoal coordinates and the subgoal box's half-width.
        n: number of candidates (HIRO: 10).
        rows: the actor runs on blocks of this many of the B x n x c (state, candidate
            subgoal) rows (at least 4; on plain tensors where it is
            ``make_deterministic_actor``'s MLP and ``TanhModule``); ``None``: on all of them
            in one tensordict. Each row's action is the same either way, bit for bit
            (tested).

    Returns:
        The corrected proposals ``[B, G]`` (in [-1, 1]) and the chosen candidate's index
        ``[B]`` (0: the original was kept).
    """
    states = batch.get(_keys.SEGMENT_STATES)
    actions = batch.get(_keys.SEGMENT_ACTIONS)
    length = batch.get(_keys.SEGMENT_LENGTH)
    pos = states.index_select(-1, indices)  # [B, c, G]
    end = batch.get(("next", _keys.STATE)).index_select(-1, indices)
    original = batch.get(_keys.SUBGOAL_PROPOSAL) * scale
    cands = candidate_subgoals(original, pos[:, 0], end, scale, n, generator=generator)  # [B, K, G]
    b, k = cands.shape[:2]
    c = states.shape[1]
    per_step = cands.unsqueeze(2) + (pos[:, :1] - pos).unsqueeze(1)  # [B, K, c, G]
    if rows is None:
        td = TensorDict({_keys.STATE: states.unsqueeze(1).expand(b, k, *states.shape[1:]),
                         _keys.SUBGOAL_NORM: per_step / scale}, [b, k, c])
        predicted = low_actor(normalize_state(td)).get(_keys.ACTION)
    else:
        predicted = _blocked_actions(low_actor, normalize_state, states, per_step / scale, rows)
    best = subgoal_log_likelihood(actions, predicted, length).argmax(-1)
    chosen = cands[torch.arange(b), best]
    return chosen / scale, best


def _blocked_actions(low_actor: TensorDictModuleBase, normalize_state: TensorDictModuleBase, states: torch.Tensor,
                     subgoals: torch.Tensor, rows: int) -> torch.Tensor:
    """mu(s_i, g~_i) ``[B, K, c, A]`` for states ``[B, c, S]`` and subgoals ``[B, K, c, G]``,
    ``rows`` rows at a time."""
    if rows < _MIN_ROWS:
        raise ValueError(f"rows must be >= {_MIN_ROWS} or None, got {rows}")
    b, k, c = subgoals.shape[:3]
    blocks = _blocks(b * k * c, rows)
    # the norm is elementwise: the segment's states once, not once per candidate
    norm = normalize_state(TensorDict({_keys.STATE: states}, [b, c])).get(_keys.STATE_NORM)
    parts = {_keys.STATE_NORM: norm.unsqueeze(1).expand(b, k, c, norm.shape[-1]), _keys.SUBGOAL_NORM: subgoals}
    mlp, squash = _mlp_and_squash(low_actor)
    if mlp is None:  # another actor: itself on each block's tensordict
        flat = TensorDict({key: value.reshape(b * k * c, value.shape[-1]) for key, value in parts.items()}, [b * k * c])
        out = torch.cat([low_actor(flat[i:j]).get(_keys.ACTION) for i, j in blocks])
        return out.reshape(b, k, c, -1)
    head = low_actor.module[0]
    x = torch.cat([parts[key] for key in head.in_keys], -1).reshape(b * k * c, -1)
    param = None
    for i, j in blocks:
        h = x[i:j]
        for layer in mlp:  # the MLP's own layers, in order; ReLU in place (no gradient here)
            h = torch.relu_(h) if isinstance(layer, nn.ReLU) else layer(h)
        if param is None:
            param = h.new_empty(x.shape[0], h.shape[-1])
        param[i:j] = h
    param = param.reshape(b, k, c, -1)
    return squash(TensorDict({squash.in_keys[0]: param}, [b, k, c])).get(squash.out_keys[0])


def _blocks(total: int, rows: int) -> list[tuple[int, int]]:
    """[start, end) of blocks of ``rows`` rows, a remainder under 4 rows joined to the last."""
    starts = list(range(0, total, rows))
    if len(starts) > 1 and total - starts[-1] < _MIN_ROWS:
        starts.pop()
    return list(zip(starts, starts[1:] + [total]))


def _mlp_and_squash(actor) -> tuple[nn.Module | None, TensorDictModuleBase | None]:
    """The ReLU MLP and the TanhModule of a ``make_deterministic_actor`` actor, else Nones."""
    modules = list(getattr(actor, "module", ())) if isinstance(actor, TensorDictSequential) else []
    if len(modules) != 2 or not isinstance(modules[1], TanhModule):
        return None, None
    mlp = getattr(modules[0], "module", None)
    if not is_relu_mlp(mlp) or modules[0].out_keys != modules[1].in_keys or modules[1].out_keys != [_keys.ACTION]:
        return None, None
    return mlp, modules[1]


class AdjacencyLoss(nn.Module):
    """HRAC's contrastive loss on pairs of visited cells (Eq. 9):

        L = mean( y max(||psi(a) - psi(b)|| - m_pos, 0) + (1 - y) max(m_neg - ||psi(a) - psi(b)||, 0) )

    with y = 1 for k-step adjacent pairs (the authors' margins: 1.0 and 1.2).
    """

    def __init__(self, network: nn.Module, margin_pos: float = 1.0, margin_neg: float = 1.2) -> None:
        super().__init__()
        if not 0 <= margin_pos <= margin_neg:
            raise ValueError(f"need 0 <= margin_pos <= margin_neg, got {margin_pos}, {margin_neg}")
        self.network = network
        self.margin_pos = float(margin_pos)
        self.margin_neg = float(margin_neg)

    def forward(self, a: torch.Tensor, b: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
        # the sqrt's epsilon, as in the authors' code: a zero distance has a finite gradient
        dist = (self.network(a) - self.network(b)).pow(2).sum(-1).add(1e-12).sqrt()
        pos = label * (dist - self.margin_pos).clamp(min=0)
        neg = (1 - label) * (self.margin_neg - dist).clamp(min=0)
        return pos.mean() + neg.mean()


class AdjacencyPenalty(nn.Module):
    """HRAC's adjacency constraint on a subgoal (Eq. 10):

        penalty = mean( max(||psi(s) - psi(s + g)|| - eps_k, 0) )

    on the subgoal coordinates in grid units (divided by ``resolution``), with psi held
    fixed: its gradient reaches the subgoal g only. The authors' eps_k is the mean of the
    two margins, (1.0 + 1.2) / 2.

    Args:
        network: psi.
        indices: the subgoal coordinates of the state.
        resolution: the grid's cell size (what one unit of psi's input is).
        epsilon: eps_k.
    """

    def __init__(self, network: nn.Module, indices: Sequence[int] | torch.Tensor, resolution: float,
                 epsilon: float = 1.1) -> None:
        super().__init__()
        self.network = network
        self.register_buffer("indices", torch.as_tensor(indices, dtype=torch.long))
        self.resolution = float(resolution)
        self.epsilon = float(epsilon)

    def forward(self, state: torch.Tensor, subgoal: torch.Tensor) -> torch.Tensor:
        pos = state.index_select(-1, self.indices)
        params = list(self.network.parameters())
        flags = [p.requires_grad for p in params]
        for p in params:
            p.requires_grad_(False)
        try:
            a = self.network(pos / self.resolution)
            b = self.network((pos + subgoal) / self.resolution)
        finally:
            for p, flag in zip(params, flags):
                p.requires_grad_(flag)
        dist = (a - b).pow(2).sum(-1).add(1e-12).sqrt()
        return (dist - self.epsilon).clamp(min=0).mean()
