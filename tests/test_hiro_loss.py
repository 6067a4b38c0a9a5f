"""HIRO's off-policy correction and HRAC's adjacency loss and penalty, on hand-made values."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_has.modules import ObservationNorm
from torchrl_has.objectives.hiro import (
    AdjacencyLoss,
    AdjacencyPenalty,
    candidate_subgoals,
    correct_subgoals,
    subgoal_log_likelihood,
)

INDICES = torch.tensor([0, 1])
SCALE = torch.tensor([1.0, 1.0])


def _low_actor():
    """A low level whose action is its (normalised) subgoal: mu(s, g) = g / scale."""
    return TensorDictModule(lambda s, g: g.clone(), in_keys=["state_norm", "subgoal_norm"], out_keys=["action"])


def _identity_norm():
    norm = ObservationNorm(2, in_key="state", out_key="state_norm")
    norm.norm = nn.Identity()
    return norm


def _segment(true_subgoal, stored_proposal, states, end, length=None):
    """A one-transition batch whose actions the low level produced from ``true_subgoal``."""
    states = torch.tensor(states)
    goal = torch.tensor(true_subgoal)
    per_step = goal + states[:1] - states  # the goal transition along the segment
    return TensorDict({
        "segment_states": states.unsqueeze(0), "segment_actions": per_step.unsqueeze(0),
        "segment_length": torch.tensor([[length or len(states)]]),
        "subgoal_proposal": torch.tensor([stored_proposal]),
        "next": {"state": torch.tensor([end])},
    }, [1])


def test_the_candidates_are_the_original_the_achieved_displacement_and_clipped_draws():
    torch.manual_seed(0)
    cands = candidate_subgoals(torch.tensor([[0.2, -0.2]]), torch.tensor([[0.0, 0.0]]),
                               torch.tensor([[0.3, 0.1]]), torch.tensor([0.5, 0.5]), n=10)
    assert cands.shape == (1, 10, 2)
    torch.testing.assert_close(cands[0, 0], torch.tensor([0.2, -0.2]))
    torch.testing.assert_close(cands[0, 1], torch.tensor([0.3, 0.1]))
    assert (cands.abs() <= 0.5).all() and not torch.equal(cands[0, 2], cands[0, 3])
    with pytest.raises(ValueError, match="n must be >= 2"):
        candidate_subgoals(torch.zeros(1, 2), torch.zeros(1, 2), torch.zeros(1, 2), SCALE, n=1)


def test_the_log_likelihood_sums_the_squared_errors_of_the_segment_steps_only():
    actions = torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])
    predicted = torch.tensor([[[[1.0, 0.0], [0.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]]]])
    full = subgoal_log_likelihood(actions, predicted, torch.tensor([[2]]))
    assert full.tolist() == [[0.0, -1.0]]  # -1/2 (1 + 1)
    first = subgoal_log_likelihood(actions, predicted, torch.tensor([[1]]))
    assert first.tolist() == [[0.0, -0.5]]


def test_the_correction_picks_the_achieved_displacement_when_it_explains_the_actions():
    # the low level acted on the subgoal s_(t+c) - s_t = (0.3, 0); the stored one is wrong
    batch = _segment([0.3, 0.0], [-0.5, 0.5], [[0.0, 0.0], [0.1, 0.0]], [0.3, 0.0])
    torch.manual_seed(0)
    proposal, chosen = correct_subgoals(batch, _low_actor(), _identity_norm(), INDICES, SCALE)
    assert chosen.tolist() == [1]
    torch.testing.assert_close(proposal, torch.tensor([[0.3, 0.0]]))


def test_the_correction_keeps_the_original_when_it_explains_the_actions():
    batch = _segment([0.2, 0.1], [0.2, 0.1], [[0.0, 0.0], [0.1, 0.0]], [0.9, -0.9])
    torch.manual_seed(0)
    proposal, chosen = correct_subgoals(batch, _low_actor(), _identity_norm(), INDICES, SCALE)
    assert chosen.tolist() == [0]
    torch.testing.assert_close(proposal, torch.tensor([[0.2, 0.1]]))


def test_the_correction_picks_the_best_of_several_candidates_per_transition():
    torch.manual_seed(1)
    a = _segment([0.3, 0.0], [-0.5, 0.5], [[0.0, 0.0], [0.1, 0.0]], [0.3, 0.0])
    b = _segment([0.2, 0.1], [0.2, 0.1], [[0.0, 0.0], [0.1, 0.0]], [0.9, -0.9])
    batch = torch.cat([a, b])
    _, chosen = correct_subgoals(batch, _low_actor(), _identity_norm(), INDICES, SCALE)
    assert chosen.tolist() == [1, 0]


def test_the_adjacency_loss_by_hand():
    loss = AdjacencyLoss(nn.Identity(), margin_pos=1.0, margin_neg=1.2)
    a = torch.zeros(2, 2)
    b = torch.tensor([[3.0, 4.0], [0.6, 0.8]])  # distances 5 and 1
    label = torch.tensor([1.0, 0.0])
    # adjacent at 5: (5 - 1) / 2; not adjacent at 1: (1.2 - 1) / 2
    assert loss(a, b, label).item() == pytest.approx(2.0 + 0.1)
    with pytest.raises(ValueError, match="margin"):
        AdjacencyLoss(nn.Identity(), 1.2, 1.0)


def test_the_adjacency_penalty_by_hand_and_its_gradient_reaches_the_subgoal_only():
    penalty = AdjacencyPenalty(nn.Identity(), [0, 1], resolution=0.5, epsilon=1.1)
    state = torch.tensor([[0.0, 0.0, 9.0], [1.0, 1.0, 9.0]])
    subgoal = torch.tensor([[1.5, 2.0], [0.25, 0.0]])  # (3, 4) and (0.5, 0) grid units
    assert penalty(state, subgoal).item() == pytest.approx((5.0 - 1.1 + 0.0) / 2)

    net = nn.Linear(2, 3)
    penalty = AdjacencyPenalty(net, [0, 1], resolution=0.5)
    subgoal = torch.tensor([[3.0, 4.0]], requires_grad=True)
    penalty(state[:1], subgoal).backward()
    assert subgoal.grad is not None and subgoal.grad.abs().sum() > 0
    assert all(p.grad is None for p in net.parameters()) and all(p.requires_grad for p in net.parameters())


def _segments(b=16, c=4, state_dim=5, act_dim=2, seed=0):
    """A batch of random high-level transitions (some segments cut short)."""
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "segment_states": torch.randn(b, c, state_dim, generator=g),
        "segment_actions": torch.rand(b, c, act_dim, generator=g) * 2 - 1,
        "segment_length": torch.randint(1, c + 1, (b, 1), generator=g),
        "subgoal_proposal": torch.rand(b, 2, generator=g) * 2 - 1,
        "next": {"state": torch.randn(b, state_dim, generator=g)},
    }, [b])


@pytest.mark.parametrize("actor", ["library", "other"])
@pytest.mark.parametrize("rows", [4, 7, 127, 2048])
def test_the_blocked_correction_gives_the_one_pass_actions_and_choices(actor, rows, monkeypatch):
    # "library": make_deterministic_actor's MLP and TanhModule on plain tensors; "other":
    # any actor, on each block's tensordict. Either way each row's action is the one-pass
    # action bit for bit, so the choices and the relabelled proposals are too. 384 rows:
    # 127 leaves 3 over, which join the last block.
    from torchrl.data import Bounded

    from torchrl_has.modules.subgoal import make_deterministic_actor
    from torchrl_has.objectives import hiro

    torch.manual_seed(0)
    if actor == "library":
        low_actor = make_deterministic_actor(7, Bounded(-2.0, 0.5, shape=(2,)), in_keys=["state_norm", "subgoal_norm"],
                                             out_key="action", hidden=(32, 32))
    else:
        net = nn.Sequential(nn.Linear(7, 16), nn.Tanh(), nn.Linear(16, 2))
        low_actor = TensorDictModule(lambda s, g: net(torch.cat([s, g], -1)), in_keys=["state_norm", "subgoal_norm"],
                                     out_keys=["action"])
    norm = ObservationNorm(5, in_key="state", out_key="state_norm")
    norm.norm.update(torch.randn(100, 5) * 3 + 1)
    indices, scale = torch.tensor([0, 2]), torch.tensor([0.5, 0.3])
    batch = _segments()
    seen, out = {}, {}
    for path, r in (("one pass", None), ("blocked", rows)):
        def record(actions, predicted, length, path=path):  # the actions the actor gave
            seen[path] = predicted.clone()
            return subgoal_log_likelihood(actions, predicted, length)
        monkeypatch.setattr(hiro, "subgoal_log_likelihood", record)
        out[path] = correct_subgoals(batch.clone(), low_actor, norm, indices, scale, 6,
                                     generator=torch.Generator().manual_seed(1), rows=r)
    assert seen["one pass"].shape == (16, 6, 4, 2)
    assert torch.equal(seen["blocked"], seen["one pass"])
    assert torch.equal(out["blocked"][0], out["one pass"][0]) and torch.equal(out["blocked"][1], out["one pass"][1])
    assert out["one pass"][1].unique().numel() > 1  # the choices differ between transitions


def test_the_correction_refuses_blocks_under_4_rows():
    with pytest.raises(ValueError, match="rows must be >= 4"):
        correct_subgoals(_segments(), _low_actor(), _identity_norm(), INDICES, SCALE, rows=3)
