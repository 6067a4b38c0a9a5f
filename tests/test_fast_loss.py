"""The fast path computes the reference losses and gradients (same batch, same seed)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_has import _keys
from torchrl_has.agents.has import HASAgent, HASConfig
from torchrl_has.agents.sac import FlatSACAgent, SACConfig
from torchrl_has.objectives.fast import FastSACLoss, ForeachSoftUpdate
from torchrl.objectives import SoftUpdate
from torchrl_has.settings import replace_settings

B, OBS, ACT, OPT = 32, 7, 3, 4


def _agent(low: float = -1.0, high: float = 1.0, **config) -> HASAgent:
    torch.manual_seed(0)
    config = replace_settings(HASConfig(), {"scheduler.option_dim": OPT, "network.hidden": (24, 24), **config})
    agent = HASAgent(config, obs_dim=OBS, state_dim=5, action_spec=Bounded(low, high, shape=(ACT,)))
    # targets and alpha away from their initial values, so a mix-up between online and
    # target parameters, or a missing alpha, shows
    with torch.no_grad():
        for loss in (agent.low_loss, agent.high_loss):
            for p in loss.target_qvalue_network_params.values(True, True):
                p.add_(0.1 * torch.randn_like(p))
            loss.log_alpha.fill_(-0.7)
    return agent


def _batch() -> TensorDict:
    g = torch.Generator().manual_seed(1)
    u = lambda *s: torch.rand(*s, generator=g) * 2 - 1  # noqa: E731
    return TensorDict({
        _keys.OBSERVATION_NORM: torch.randn(B, OBS, generator=g), _keys.ACTION: u(B, ACT),
        _keys.OPTION: u(B, OPT), _keys.STATE_NORM: torch.randn(B, 5, generator=g),
        _keys.OPTION_DISPLACEMENT_NORM: torch.randn(B, 5, generator=g),
        "next": {_keys.OBSERVATION_NORM: torch.randn(B, OBS, generator=g), _keys.OPTION: u(B, OPT),
                 _keys.STATE_NORM: torch.randn(B, 5, generator=g),
                 _keys.OPTION_DISPLACEMENT_NORM: torch.randn(B, 5, generator=g),
                 _keys.REWARD: -torch.rand(B, 1, generator=g),
                 _keys.INTRINSIC_REWARD: torch.randn(B, 1, generator=g),
                 _keys.OPTION_END: torch.rand(B, 1, generator=g) < 0.3,
                 _keys.TERMINATED: torch.rand(B, 1, generator=g) < 0.3,
                 _keys.DONE: torch.rand(B, 1, generator=g) < 0.3},
    }, [B])


def _losses_and_grads(loss, compute, td, weights=(1.0, 1.0, 1.0)):
    for p in loss.parameters():
        p.grad = None
    torch.manual_seed(123)
    out = compute(td.clone())
    total = sum(w * out[k] for w, k in zip(weights, ("loss_actor", "loss_qvalue", "loss_alpha")) if w)
    total.backward()
    grads = {name: p.grad.clone() for name, p in loss.named_parameters() if p.grad is not None}
    return {k: out[k].detach().clone() for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")}, grads


@pytest.mark.parametrize("level", ["low", "high"])
@pytest.mark.parametrize("case", ["default", "unit_box", "saturated", "bounds", "q_gap", "anchored",
                                  "target_incentive", "l2"])
def test_fast_path_gives_the_reference_losses_and_gradients(level, case):
    # "saturated": the actor's locations pushed far out, so tanh clamps many samples;
    # "bounds": actions in [-2, 0.5], which adds the affine map and its log-Jacobian;
    # "q_gap": the scale-free switch in the high level's target (its running scale is
    # set to the same state before each path takes its batch's gaps)
    # "default": the library's defaults (goal-free skills in a halved box, the scale-free
    # switch); "unit_box": the low level acts in the whole [-1, 1] box (no affine map);
    # "anchored": both critics read the option's displacement, the high level's set to 0
    # where it scores a new option; "target_incentive": the target's beta shifted by
    # the acting incentive (+0.3 at t = 0); "l2": the squared-error critic loss, with TD
    # errors beyond 1, where it and smooth-L1 differ
    whole_box = {"low_level.action_scale": 1.0}
    config = {"bounds": whole_box, "unit_box": whole_box, "saturated": whole_box,
              "q_gap": {"scheduler.beta_scale": "q_gap"}, "anchored": {"discriminator.input": "displacement"},
              "target_incentive": {"scheduler.incentive_in_target": True, "scheduler.incentive_sign": 1,
                                   "scheduler.eta": 0.3},
              "l2": {"optim.critic_loss": "l2"}}.get(case, {})
    agent = _agent(-2.0, 0.5, **config) if case == "bounds" else _agent(**config)
    loss = getattr(agent, f"{level}_loss")
    scale = getattr(loss, "gap_scale", None)
    if scale is not None:
        scale.update(torch.tensor([0.05]))
        saved = {k: v.clone() for k, v in scale.state_dict().items()}

        def compute(path_loss):
            def run(td):
                scale.load_state_dict(saved)
                return path_loss(td)
            return run
    else:
        def compute(path_loss):
            return path_loss
    if case == "saturated":
        with torch.no_grad():
            last = [m for m in loss.actor_network.modules() if isinstance(m, torch.nn.Linear)][-1]
            last.weight.mul_(40.0)
    td = _batch()
    assert loss.loss_function == ("l2" if case == "l2" else "smooth_l1")
    if case == "l2":
        for key in (_keys.REWARD, _keys.INTRINSIC_REWARD):
            td.set(("next", key), 3.0 * td.get(("next", key)))
    ref_out, ref_grads = _losses_and_grads(loss, compute(loss), td)
    ref_scale = None if scale is None else scale.value().clone()
    fast_out, fast_grads = _losses_and_grads(loss, compute(FastSACLoss(loss)), td)
    if scale is not None:  # both paths merged the same gaps
        torch.testing.assert_close(scale.value(), ref_scale)
        assert ref_scale.item() != pytest.approx(0.05)
    for key, value in ref_out.items():
        torch.testing.assert_close(fast_out[key], value, rtol=1e-5, atol=1e-6, msg=key)
    assert fast_grads.keys() == ref_grads.keys()
    assert len(ref_grads) >= 7  # actor, both critic heads' layers, log_alpha
    for name, grad in ref_grads.items():
        assert grad.abs().sum() > 0, name
        torch.testing.assert_close(fast_grads[name], grad, rtol=1e-4, atol=1e-6, msg=name)


@pytest.mark.parametrize("weights", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (2.0, -0.5, 3.0)])
def test_fast_gradients_follow_each_loss_and_its_weight(weights):
    # a single loss's backward reaches only the parameters that loss trains, and a weighted
    # sum scales each loss's gradients, as autograd through the reference does
    agent = _agent()
    loss = agent.low_loss
    td = _batch()
    _, ref_grads = _losses_and_grads(loss, loss, td, weights)
    _, fast_grads = _losses_and_grads(loss, FastSACLoss(loss), td, weights)
    assert fast_grads.keys() == ref_grads.keys() and ref_grads
    for name, grad in ref_grads.items():
        torch.testing.assert_close(fast_grads[name], grad, rtol=1e-4, atol=1e-6, msg=name)


def test_a_different_seed_changes_the_sampled_losses():
    # the comparison above is not vacuous: the losses depend on the random draws
    agent = _agent()
    fast = FastSACLoss(agent.low_loss)
    torch.manual_seed(1)
    a = fast(_batch())["loss_actor"]
    torch.manual_seed(2)
    assert not torch.equal(a, fast(_batch())["loss_actor"])


@pytest.mark.parametrize("critic_loss", ["smooth_l1", "l2"])
@pytest.mark.parametrize("bounds", [(-1.0, 1.0), (-2.0, 0.5)])
def test_flat_sacs_fast_path_gives_torchrls_sac_loss_and_gradients(bounds, critic_loss):
    # the flat baseline's own TorchRL SACLoss (reward "reward", terminated "terminated")
    torch.manual_seed(0)
    agent = FlatSACAgent(SACConfig(hidden=(24, 24), critic_loss=critic_loss), OBS, Bounded(*bounds, shape=(ACT,)))
    loss = agent.loss
    assert loss.loss_function == critic_loss
    with torch.no_grad():
        for p in loss.target_qvalue_network_params.values(True, True):
            p.add_(0.1 * torch.randn_like(p))
        loss.log_alpha.fill_(-0.7)
    td = _batch()
    # TD errors beyond 1, where smooth-L1 and L2 differ
    td.set(("next", _keys.REWARD), 3.0 * td.get(("next", _keys.REWARD)))
    ref_out, ref_grads = _losses_and_grads(loss, loss, td)
    fast_out, fast_grads = _losses_and_grads(loss, FastSACLoss(loss), td)
    for key, value in ref_out.items():
        torch.testing.assert_close(fast_out[key], value, rtol=1e-5, atol=1e-6, msg=key)
    assert fast_grads.keys() == ref_grads.keys() and len(ref_grads) >= 7
    for name, grad in ref_grads.items():
        assert grad.abs().sum() > 0, name
        torch.testing.assert_close(fast_grads[name], grad, rtol=1e-4, atol=1e-6, msg=name)


def test_flat_sac_takes_the_fast_path_when_asked():
    spec = Bounded(-1.0, 1.0, shape=(ACT,))
    stock = FlatSACAgent(SACConfig(hidden=(24, 24)), OBS, spec)
    fast = FlatSACAgent(SACConfig(hidden=(24, 24), fast_loss=True), OBS, spec)
    assert stock._loss_path is stock.loss and type(stock.target_updaters["sac"]) is SoftUpdate
    assert isinstance(fast._loss_path, FastSACLoss) and isinstance(fast.target_updaters["sac"], ForeachSoftUpdate)
    # an update through it trains the loss's own parameters (on raw observations, which
    # the agent standardises)
    td = _batch()
    td.set(_keys.OBSERVATION, 3.0 * td.get(_keys.OBSERVATION_NORM) + 1.0)
    td.set(("next", _keys.OBSERVATION), 3.0 * td.get(("next", _keys.OBSERVATION_NORM)) + 1.0)
    fast.observe(td)
    before = [p.detach().clone() for p in fast.loss.parameters()]
    out = fast.update("sac", td)
    assert set(out) == {"loss_actor", "loss_qvalue", "alpha", "entropy"}
    assert any(not torch.equal(a, b) for a, b in zip(before, fast.loss.parameters()))


def test_other_losses_are_refused():
    from torchrl.objectives import TD3Loss

    agent = _agent()
    with pytest.raises(TypeError, match="LowLevelSACLoss, a HighLevelSACLoss or TorchRL's SACLoss"):
        FastSACLoss(TD3Loss(agent.intra_policy, agent.low_loss.qvalue_network, action_spec=Bounded(-1.0, 1.0, shape=(ACT,))))


def test_foreach_soft_update_gives_the_targets_of_torchrl_soft_update():
    from torchrl.objectives import SoftUpdate

    from torchrl_has.objectives.fast import ForeachSoftUpdate

    a, b = _agent(), _agent()
    stock, fast = SoftUpdate(a.low_loss, tau=0.05), ForeachSoftUpdate(b.low_loss, tau=0.05)
    for step in range(3):
        with torch.no_grad():  # the same online parameters, moved between the steps
            for pa, pb in zip(a.low_loss.qvalue_network_params.values(True, True),
                              b.low_loss.qvalue_network_params.values(True, True)):
                pa.add_(0.1 * (step + 1))
                pb.add_(0.1 * (step + 1))
        stock.step()
        fast.step()
    targets = list(zip(a.low_loss.target_qvalue_network_params.values(True, True),
                       b.low_loss.target_qvalue_network_params.values(True, True)))
    assert len(targets) == 6
    for ta, tb in targets:
        assert torch.equal(ta, tb)
    moved = _agent().low_loss.target_qvalue_network_params
    assert not all(torch.equal(t, m) for (t, _), m in zip(targets, moved.values(True, True)))


def test_a_fixed_alpha_keeps_the_reference_math():
    # log_alpha is then a buffer: no alpha gradient, alpha held where it was set
    from torchrl.objectives import ValueEstimators

    from torchrl_has.objectives import LowLevelSACLoss

    agent = _agent()  # as HASAgent builds its low-level loss, with a fixed alpha
    loss = LowLevelSACLoss(agent.intra_policy, agent.low_loss.qvalue_network, fixed_alpha=True,
                           alpha_init=0.3, action_spec=Bounded(-1.0, 1.0, shape=(ACT,)))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    fast = FastSACLoss(loss)
    td = _batch()
    ref_out, ref_grads = _losses_and_grads(loss, loss, td)
    fast_out, fast_grads = _losses_and_grads(loss, fast, td)
    for key, value in ref_out.items():
        torch.testing.assert_close(fast_out[key], value, rtol=1e-5, atol=1e-6, msg=key)
    assert fast_grads.keys() == ref_grads.keys() and ref_grads
    for name, grad in ref_grads.items():
        torch.testing.assert_close(fast_grads[name], grad, rtol=1e-4, atol=1e-6, msg=name)
