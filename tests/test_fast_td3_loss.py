"""FastTD3Loss computes TD3Loss's losses and gradients (same batch, same seed), bit for bit."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_has import _keys
from torchrl_has.agents.hiro import HIROAgent, HIROConfig
from torchrl_has.objectives.fast import FastTD3Loss

B, OBS, STATE, ACT, G = 64, 13, 10, 4, 3
EXACT = dict(rtol=0.0, atol=0.0)


def _agent(low: float = -1.0, high: float = 1.0, hidden=(24, 24), **config) -> HIROAgent:
    torch.manual_seed(0)
    agent = HIROAgent(HIROConfig(**config), obs_dim=OBS, state_dim=STATE, action_spec=Bounded(low, high, shape=(ACT,)),
                      indices=[0, 1, 2], hidden=hidden)
    # targets away from the online networks, so a mix-up between them shows
    with torch.no_grad():
        for loss in (agent.low_loss, agent.high_loss):
            for params in (loss.target_actor_network_params, loss.target_qvalue_network_params):
                for key, p in params.items(True, True):
                    if key[-1] in ("weight", "bias"):
                        p.add_(0.1 * torch.randn_like(p))
    return agent


def _batch(level: str, low: float = -1.0, high: float = 1.0) -> TensorDict:
    """A batch as each level's update passes it to its loss (inputs normalised)."""
    g = torch.Generator().manual_seed(1)
    n = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    box = lambda *s: low + (high - low) * torch.rand(*s, generator=g)  # noqa: E731
    flags = lambda: torch.rand(B, 1, generator=g) < 0.3  # noqa: E731
    if level == "low":
        return TensorDict({
            _keys.STATE_NORM: n(B, STATE), _keys.SUBGOAL_NORM: n(B, G), _keys.ACTION: box(B, ACT),
            "next": {_keys.STATE_NORM: n(B, STATE), _keys.SUBGOAL_NORM: n(B, G),
                     _keys.SUBGOAL_REWARD: -torch.rand(B, 1, generator=g), _keys.DONE: flags(),
                     _keys.TERMINATED: flags()},
        }, [B])
    return TensorDict({
        _keys.OBSERVATION_NORM: n(B, OBS), _keys.SUBGOAL_PROPOSAL: torch.rand(B, G, generator=g) * 2 - 1,
        "next": {_keys.OBSERVATION_NORM: n(B, OBS), _keys.REWARD: -torch.rand(B, 1, generator=g),
                 _keys.DONE: flags(), _keys.TERMINATED: flags()},
    }, [B])


def _losses_and_grads(loss, compute, td, weights=(1.0, 1.0)):
    for p in loss.parameters():
        p.grad = None
    torch.manual_seed(123)
    out = compute(td.clone())
    total = sum(w * out[k] for w, k in zip(weights, ("loss_actor", "loss_qvalue")) if w)
    total.backward()
    grads = {name: p.grad.clone() for name, p in loss.named_parameters() if p.grad is not None}
    return {k: out[k].detach().clone() for k in ("loss_actor", "loss_qvalue")}, grads


def _assert_same(loss, td, weights=(1.0, 1.0), fast=None, **tolerance):
    ref_out, ref_grads = _losses_and_grads(loss, loss, td, weights)
    fast_out, fast_grads = _losses_and_grads(loss, fast or FastTD3Loss(loss), td, weights)
    for key, value in ref_out.items():
        torch.testing.assert_close(fast_out[key], value, msg=key, **tolerance)
    assert fast_grads.keys() == ref_grads.keys() and ref_grads
    for name, grad in ref_grads.items():
        assert grad.abs().sum() > 0, name
        torch.testing.assert_close(fast_grads[name], grad, msg=name, **tolerance)
    return ref_grads


@pytest.mark.parametrize("level", ["low", "high"])
@pytest.mark.parametrize("case", ["default", "bounds", "wide", "l2"])
def test_fast_path_gives_the_reference_losses_and_gradients(level, case):
    # "bounds": actions in [-2, 0.5] (TanhModule's affine map, the clamp of the smoothed
    # target action); "wide": the library's 2 x 256 networks; "l2": TD3Loss's other loss
    low, high = (-2.0, 0.5) if case == "bounds" else (-1.0, 1.0)
    agent = _agent(low, high, hidden=(256, 256) if case == "wide" else (24, 24))
    loss = getattr(agent, f"{level}_loss")
    if case == "l2":
        loss.loss_function = "l2"
    grads = _assert_same(loss, _batch(level, low, high))
    # both actor and both critics' layers train: 3 + 3 (stacked heads) weights and biases
    assert len(grads) == 12
    # bit for bit: what makes the seeded runs of either path identical
    _assert_same(loss, _batch(level, low, high), **EXACT)


@pytest.mark.parametrize("weights", [(1.0, 0.0), (0.0, 1.0), (2.0, -0.5)])
def test_fast_gradients_follow_each_loss_and_its_weight(weights):
    # the actor's loss reaches the actor only, the critics' loss the critics only
    agent = _agent()
    grads = _assert_same(agent.low_loss, _batch("low"), weights, **EXACT)
    expected = {"actor"} if weights[1] == 0 else {"qvalue"} if weights[0] == 0 else {"actor", "qvalue"}
    assert {name.split("_network")[0] for name in grads} == expected


def test_the_fast_path_reads_the_parameters_the_optimisers_and_the_target_update_change():
    agent = _agent()
    loss, fast = agent.low_loss, FastTD3Loss(agent.low_loss)
    td = _batch("low")
    for _ in range(3):  # TD3 steps of the reference, then both paths again
        out = loss(td.clone())
        for name in ("low_actor", "low_critic"):
            agent.optimizers[name].zero_grad()
        (out["loss_actor"] + out["loss_qvalue"]).backward()
        for name in ("low_actor", "low_critic"):
            agent.optimizers[name].step()
        agent.target_updaters["low"].step()
    _assert_same(loss, td, fast=fast, **EXACT)


def test_a_different_seed_changes_the_target():
    # the comparison above is not vacuous: the critics' loss depends on the smoothing noise
    fast = FastTD3Loss(_agent().low_loss)
    torch.manual_seed(1)
    a = fast(_batch("low"))["loss_qvalue"]
    torch.manual_seed(2)
    assert not torch.equal(a, fast(_batch("low"))["loss_qvalue"])


def test_a_batch_with_priority_weights_takes_the_reference():
    agent = _agent()
    loss = agent.low_loss
    td = _batch("low")
    td.set(loss.tensor_keys.priority_weight, torch.rand(B, generator=torch.Generator().manual_seed(3)) + 0.5)
    _assert_same(loss, td, **EXACT)
    torch.manual_seed(0)
    weighted = FastTD3Loss(loss)(td.clone())["loss_qvalue"]
    torch.manual_seed(0)
    assert not torch.equal(weighted, FastTD3Loss(loss)(_batch("low"))["loss_qvalue"])


def test_other_losses_and_networks_are_refused():
    from tensordict.nn import TensorDictModule
    from torchrl.objectives import TD3Loss

    agent = _agent()
    with pytest.raises(TypeError, match="takes a TD3Loss"):
        FastTD3Loss(agent.target_updaters["low"])
    actor = TensorDictModule(torch.nn.Linear(STATE + G, ACT), in_keys=[_keys.STATE_NORM], out_keys=[_keys.ACTION])
    other = TD3Loss(actor, agent.low_loss.qvalue_network, action_spec=Bounded(-1.0, 1.0, shape=(ACT,)))
    with pytest.raises(ValueError, match="make_deterministic_actor"):
        FastTD3Loss(other)

