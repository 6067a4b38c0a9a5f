"""Tests of torchrl_has.objectives.high_level: the Eq. 6 target (HAS) and HAS-CO's discrete target.

The critics are hand-built linear nets with set weights, so every Q is a closed form; the
target heads are given other weights than the online heads, so a loss that bootstraps with
the wrong ones fails. The continuous o+ ~ pi_O(.|s') is reproduced by re-seeding torch and
sampling the same tanh-Gaussian by hand.
"""

from __future__ import annotations

import copy
import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.objectives import ValueEstimators

from torchrl_has.modules import GapScale, TerminationNetwork, make_option_policy
from torchrl_has.objectives import DiscreteHighLevelSACLoss, HighLevelSACLoss

OBS, N, B = 3, 2, 6
GAMMA, ALPHA, TAU = 0.9, 0.3, 0.7
# mixed terminated flags, one truncated-only row (done, not terminated: still bootstraps)
TERMINATED = torch.tensor([False, True, False, False, True, False]).unsqueeze(-1)
TRUNCATED = torch.tensor([False, False, False, True, False, False]).unsqueeze(-1)
REWARD = torch.tensor([-0.3, -0.2, 0.0, -0.1, 0.5, 1.2]).unsqueeze(-1)


class CatLinear(nn.Module):
    """Q(x_1, ..., x_m) = w . [x_1, ..., x_m] + b: a closed-form critic."""

    def __init__(self, in_features: int, out_features: int = 1) -> None:
        super().__init__()
        self.lin = nn.Linear(in_features, out_features)

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        return self.lin(torch.cat(xs, -1))


def smooth_l1(d: torch.Tensor) -> torch.Tensor:
    return torch.where(d.abs() < 1, 0.5 * d.pow(2), d.abs() - 0.5)


def grad_norm(params) -> float:
    total = 0.0
    for p in params:
        if p.grad is not None:
            total += p.grad.abs().sum().item()
    return total


def assert_unchanged(before: TensorDict, after: TensorDict) -> None:
    for key in before.keys(True, True):
        assert key in after.keys(True, True), f"{key} removed from the input"
        assert torch.equal(before.get(key), after.get(key)), f"{key} changed by the loss"


# ------------------------------------------------------------------------------------------
# continuous options (HAS)
# ------------------------------------------------------------------------------------------
def heads(seed: int, scale: float, in_features: int, out_features: int = 1):
    g = torch.Generator().manual_seed(seed)
    w = torch.randn(2, out_features, in_features, generator=g) * scale
    b = torch.randn(2, out_features, generator=g) * scale
    return w, b


W_ON, B_ON = heads(1, 1.0, OBS + N)
W_TG, B_TG = heads(2, 1.5, OBS + N)


def set_heads(params, w: torch.Tensor, b: torch.Tensor) -> None:
    params.get(("module", "lin", "weight")).data.copy_(w)
    params.get(("module", "lin", "bias")).data.copy_(b)


def q_min(w: torch.Tensor, b: torch.Tensor, *xs: torch.Tensor) -> torch.Tensor:
    """min over the twin heads of the linear critic, shape [B, out]."""
    x = torch.cat(xs, -1)
    return (torch.einsum("bi,hoi->hbo", x, w) + b[:, None, :]).min(0).values


def q_heads(w, b, *xs):
    x = torch.cat(xs, -1)
    return torch.einsum("bi,hoi->hbo", x, w) + b[:, None, :]


def make_actor(seed: int = 0, obs_key="observation_norm"):
    torch.manual_seed(seed)
    return make_option_policy(OBS, N, hidden=(8,), in_key=obs_key)


def make_critic(obs_key="observation_norm", option_key="option"):
    return TensorDictModule(
        CatLinear(OBS + N), in_keys=[obs_key, option_key], out_keys=["state_action_value"]
    )


def make_loss(temperature: float = TAU, actor=None, critic=None, **kwargs) -> HighLevelSACLoss:
    loss = HighLevelSACLoss(
        actor if actor is not None else make_actor(),
        critic if critic is not None else make_critic(),
        temperature=temperature,
        alpha_init=ALPHA,
        **kwargs,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=GAMMA)
    set_heads(loss.qvalue_network_params, W_ON, B_ON)
    set_heads(loss.target_qvalue_network_params, W_TG, B_TG)
    return loss


def make_batch(seed: int = 3) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    u = lambda *s: torch.rand(*s, generator=g) * 2 - 1  # noqa: E731
    return TensorDict(
        {
            "observation_norm": torch.randn(B, OBS, generator=g),
            "option": u(B, N),  # o_t, the activated option
            "option_estimate": u(B, N),  # o+_t: must not be what the critic learns
            "prev_option": u(B, N),  # o-_t: must not be what V(s') keeps
            "is_init": torch.zeros(B, 1, dtype=torch.bool),
            "next": {
                "observation_norm": torch.randn(B, OBS, generator=g),
                "reward": REWARD.clone(),
                "done": TERMINATED | TRUNCATED,
                "terminated": TERMINATED.clone(),
                "truncated": TRUNCATED.clone(),
            },
        },
        [B],
    )


def sample_tanh_normal(actor, obs: torch.Tensor):
    """o = tanh(loc + scale * eps), eps the next torch.randn draw; log pi(o|s) with the Jacobian."""
    with torch.no_grad():
        p = actor.module[0](TensorDict({"observation_norm": obs}, [obs.shape[0]]))
    loc, scale = p["loc"], p["scale"]
    eps = torch.randn(loc.shape)
    pre = loc + scale * eps
    logp = torch.distributions.Normal(loc, scale).log_prob(pre) - torch.log1p(-torch.tanh(pre) ** 2)
    return torch.tanh(pre), logp.sum(-1, keepdim=True)


def hand_value(td, o_plus, logp, w=W_TG, b=B_TG, *, tau=TAU, alpha=ALPHA, keep="option"):
    """Eq. 6 with the given critic weights."""
    s1 = td["next", "observation_norm"]
    q_plus = q_min(w, b, s1, o_plus)
    q_prev = q_min(w, b, s1, td[keep])
    beta = torch.sigmoid((q_plus - q_prev) / tau)
    return (1 - beta) * q_prev + beta * (q_plus - alpha * logp)


def hand_target(td, v):
    return td["next", "reward"] + GAMMA * (~td["next", "terminated"]).float() * v


def test_eq6_target_matches_hand_computation():
    loss = make_loss()
    td = make_batch()
    torch.manual_seed(11)
    v = loss.next_state_value(td)
    torch.manual_seed(11)
    y = loss._compute_target_v2(td)

    torch.manual_seed(11)
    o_plus, logp = sample_tanh_normal(loss.actor_network, td["next", "observation_norm"])
    v_hand = hand_value(td, o_plus, logp, W_TG, B_TG)
    y_hand = hand_target(td, v_hand).squeeze(-1)
    assert v.shape == (B, 1)
    torch.testing.assert_close(v, v_hand, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(y, y_hand, atol=1e-5, rtol=1e-5)
    assert not v.requires_grad and not y.requires_grad

    # The check has teeth: each wrong reading gives another value.
    wrong = {
        "online critics": hand_value(td, o_plus, logp, W_ON, B_ON),
        "tau = 1": hand_value(td, o_plus, logp, W_TG, B_TG, tau=1.0),
        "alpha = 1": hand_value(td, o_plus, logp, W_TG, B_TG, alpha=1.0),
        "o- kept": hand_value(td, o_plus, logp, W_TG, B_TG, keep="prev_option"),
        "no entropy": hand_value(td, o_plus, torch.zeros_like(logp), W_TG, B_TG),
    }
    for name, v_wrong in wrong.items():
        assert (v_wrong - v_hand).abs().max() > 1e-2, name


def test_eq6_target_beta_limits():
    """beta -> 1: SAC's V = Q'(s',o+) - alpha log pi; beta -> 0: V = Q'(s', o_t)."""
    td = make_batch()
    # target critic reads the option only: Q' = c * sum(o) (c large), so the gap decides beta
    w = torch.zeros(2, 1, OBS + N)
    w[..., OBS:] = 50.0
    b = torch.zeros(2, 1)
    loss = make_loss()
    set_heads(loss.target_qvalue_network_params, w, b)
    torch.manual_seed(5)
    v = loss.next_state_value(td)
    torch.manual_seed(5)
    o_plus, logp = sample_tanh_normal(loss.actor_network, td["next", "observation_norm"])
    q_plus = 50.0 * o_plus.sum(-1, keepdim=True)
    q_prev = 50.0 * td["option"].sum(-1, keepdim=True)
    expected = torch.where(q_plus > q_prev, q_plus - ALPHA * logp, q_prev)
    big_gap = (q_plus - q_prev).abs() > 20 * TAU
    assert big_gap.sum() >= 3
    torch.testing.assert_close(v[big_gap], expected[big_gap], atol=1e-4, rtol=1e-5)


def test_terminated_rows_target_is_segment_reward():
    loss = make_loss()
    td = make_batch()
    torch.manual_seed(0)
    y = loss._compute_target_v2(td)
    term = TERMINATED.squeeze(-1)
    assert torch.equal(y[term], REWARD.squeeze(-1)[term])
    # not terminated (the truncated row included): bootstraps
    assert ((y[~term] - REWARD.squeeze(-1)[~term]).abs() > 1e-3).all()


def test_forward_losses_match_hand_computation():
    loss = make_loss()
    td = make_batch()
    torch.manual_seed(21)
    out = loss(td)

    torch.manual_seed(21)
    # first draw: o+ at s' in the critic's target; second: the actor's reparametrised o+ at s
    o_next, logp_next = sample_tanh_normal(loss.actor_network, td["next", "observation_norm"])
    o_rep, logp_rep = sample_tanh_normal(loss.actor_network, td["observation_norm"])
    y = hand_target(td, hand_value(td, o_next, logp_next, W_TG, B_TG))
    pred = q_heads(W_ON, B_ON, td["observation_norm"], td["option"])  # Q(s_t, o_t), [2, B, 1]
    loss_q = smooth_l1(pred - y).sum(0).mean()
    loss_actor = (ALPHA * logp_rep - q_min(W_ON, B_ON, td["observation_norm"], o_rep)).mean()
    loss_alpha = (-math.log(ALPHA) * (logp_rep + (-N))).mean()

    torch.testing.assert_close(out["loss_qvalue"], loss_q, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["loss_actor"], loss_actor, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["loss_alpha"], loss_alpha, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["entropy"], -logp_rep.mean(), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["alpha"], torch.tensor(ALPHA), atol=1e-6, rtol=1e-6)
    # the critic learns Q of the activated option, not of o+_t
    pred_wrong = q_heads(W_ON, B_ON, td["observation_norm"], td["option_estimate"])
    assert (smooth_l1(pred_wrong - y).sum(0).mean() - loss_q).abs() > 1e-3


def test_default_keys_and_target_entropy():
    loss = make_loss()
    assert loss.actor_network.dist_sample_keys == ["option_estimate"]
    assert loss.tensor_keys.action == "option"
    assert loss.tensor_keys.log_prob == "option_estimate_log_prob"
    assert loss.tensor_keys.reward == "reward" and loss.tensor_keys.terminated == "terminated"
    assert "option" in loss.in_keys and ("next", "reward") in loss.in_keys
    assert float(loss.target_entropy) == -float(N)


@pytest.mark.parametrize("option_dim", [1, 5])
def test_target_entropy_defaults_to_minus_option_dim(option_dim):
    torch.manual_seed(0)
    actor = make_option_policy(OBS, option_dim, hidden=(4,))
    critic = TensorDictModule(
        CatLinear(OBS + option_dim), in_keys=["observation_norm", "option"],
        out_keys=["state_action_value"],
    )
    assert float(HighLevelSACLoss(actor, critic).target_entropy) == -float(option_dim)
    spec = Bounded(-1.0, 1.0, shape=(option_dim,))
    with_spec = HighLevelSACLoss(actor, copy.deepcopy(critic), action_spec=spec)
    assert float(with_spec.target_entropy) == -float(option_dim)
    explicit = HighLevelSACLoss(actor, copy.deepcopy(critic), target_entropy=-0.25)
    assert float(explicit.target_entropy) == -0.25


@pytest.mark.parametrize("temperature", [0.0, -1.0, float("nan")])
def test_bad_temperature_raises(temperature):
    with pytest.raises(ValueError, match="temperature"):
        HighLevelSACLoss(make_actor(), make_critic(), temperature=temperature)


def test_input_tensordict_unchanged():
    loss = make_loss()
    td = make_batch()
    before = td.clone()
    loss(td)
    assert_unchanged(before, td)
    loss.next_state_value(td)
    assert_unchanged(before, td)


def test_each_loss_term_sends_gradient_only_to_its_parameters():
    loss = make_loss()
    td = make_batch()
    out = loss(td)
    actor = list(loss.actor_network_params.values(True, True))
    critic = list(loss.qvalue_network_params.values(True, True))
    target = list(loss.target_qvalue_network_params.values(True, True))
    assert not any(p.requires_grad for p in target)
    param_ids = {id(p) for p in loss.parameters()}
    assert not any(id(p) in param_ids for p in target)

    groups = {"actor": actor, "critic": critic, "alpha": [loss.log_alpha]}
    for term, own in (("loss_actor", "actor"), ("loss_qvalue", "critic"), ("loss_alpha", "alpha")):
        loss.zero_grad(set_to_none=True)
        out[term].backward(retain_graph=True)
        for name, group in groups.items():
            if name == own:
                assert grad_norm(group) > 0, f"{term} gives no gradient to {name}"
            else:
                assert grad_norm(group) == 0, f"{term} gives gradient to {name}"
        assert all(p.grad is None for p in target), f"{term} reaches the target critics"
    # both twin heads are trained by loss_qvalue
    loss.zero_grad(set_to_none=True)
    out["loss_qvalue"].backward(retain_graph=True)
    w = loss.qvalue_network_params.get(("module", "lin", "weight"))
    assert (w.grad.flatten(1).abs().sum(-1) > 0).all()


def test_optimizer_step_leaves_target_critics_alone():
    loss = make_loss()
    td = make_batch()
    target_before = loss.target_qvalue_network_params.clone()
    online_before = loss.qvalue_network_params.clone()
    opt = torch.optim.SGD(loss.parameters(), lr=0.1)
    out = loss(td)
    opt.zero_grad()
    (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
    opt.step()
    assert (loss.target_qvalue_network_params == target_before).all()
    assert not (loss.qvalue_network_params == online_before).all()


@pytest.mark.parametrize("set_keys_first", [False, True])
def test_renamed_keys_give_the_same_losses(set_keys_first):
    actor = make_actor()
    ref = make_loss(actor=actor)
    td = make_batch()

    renamed = HighLevelSACLoss(
        copy.deepcopy(actor), make_critic(option_key="opt"), temperature=TAU, alpha_init=ALPHA
    )
    names = dict(action="opt", reward="seg_r", terminated="term", done="dn")
    if set_keys_first:
        renamed.set_keys(**names)
    renamed.make_value_estimator(ValueEstimators.TD0, gamma=GAMMA)
    if not set_keys_first:
        renamed.set_keys(**names)
    set_heads(renamed.qvalue_network_params, W_ON, B_ON)
    set_heads(renamed.target_qvalue_network_params, W_TG, B_TG)
    assert renamed.value_estimator.tensor_keys.reward == "seg_r"

    td2 = td.clone().rename_key_("option", "opt")
    nxt = td2["next"]
    nxt.rename_key_("reward", "seg_r").rename_key_("terminated", "term").rename_key_("done", "dn")

    torch.manual_seed(4)
    y_ref = ref._compute_target_v2(td)
    torch.manual_seed(4)
    y_new = renamed._compute_target_v2(td2)
    torch.testing.assert_close(y_new, y_ref)
    torch.manual_seed(4)
    out_ref = ref(td)
    torch.manual_seed(4)
    out_new = renamed(td2)
    for key in ("loss_actor", "loss_qvalue", "loss_alpha"):
        torch.testing.assert_close(out_new[key], out_ref[key])


# ------------------------------------------------------------------------------------------
# discrete options (HAS-CO)
# ------------------------------------------------------------------------------------------
NO = 4  # number of discrete options
DW_ON, DB_ON = heads(6, 1.0, OBS, NO)
DW_TG, DB_TG = heads(7, 1.5, OBS, NO)
D_ALPHA, D_GAMMA = 0.4, 0.95


def make_discrete_parts(obs_key="observation_norm"):
    torch.manual_seed(1)
    actor = make_option_policy(OBS, NO, discrete=True, hidden=(8,), in_key=obs_key)
    critic = TensorDictModule(CatLinear(OBS, NO), in_keys=[obs_key], out_keys=["action_value"])
    term = TerminationNetwork(OBS, NO, hidden=())
    with torch.no_grad():
        term.net[0].weight.copy_(torch.tensor([[0.8, -0.5, 0.3, 1.0, -1.0, 0.5, -0.2]]))
        term.net[0].bias.fill_(0.1)
    return actor, critic, term


def make_discrete_loss(parts=None, **kwargs) -> DiscreteHighLevelSACLoss:
    actor, critic, term = parts if parts is not None else make_discrete_parts()
    loss = DiscreteHighLevelSACLoss(
        actor, critic, term, num_options=NO, alpha_init=D_ALPHA, **kwargs
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=D_GAMMA)
    set_heads(loss.qvalue_network_params, DW_ON, DB_ON)
    set_heads(loss.target_qvalue_network_params, DW_TG, DB_TG)
    return loss


def one_hot(idx):
    return torch.nn.functional.one_hot(torch.tensor(idx), NO).float()


def make_discrete_batch() -> TensorDict:
    g = torch.Generator().manual_seed(8)
    return TensorDict(
        {
            "observation_norm": torch.randn(B, OBS, generator=g),
            "option": one_hot([0, 1, 2, 3, 1, 2]),
            "option_estimate": one_hot([3, 3, 0, 0, 2, 1]),
            "prev_option": one_hot([1, 0, 0, 2, 3, 3]),
            "is_init": torch.zeros(B, 1, dtype=torch.bool),
            "next": {
                "observation_norm": torch.randn(B, OBS, generator=g),
                "reward": REWARD.clone(),
                "done": TERMINATED | TRUNCATED,
                "terminated": TERMINATED.clone(),
                "truncated": TRUNCATED.clone(),
            },
        },
        [B],
    )


def hand_discrete_value(loss, td, w=DW_TG, b=DB_TG, *, with_beta=True):
    s1 = td["next", "observation_norm"]
    with torch.no_grad():
        logits = loss.actor_network.module[0](TensorDict({"observation_norm": s1}, [B]))["logits"]
    probs = torch.softmax(logits, -1)
    q = q_min(w, b, s1)  # [B, NO]
    o = td["option"]
    q_prev = (q * o).sum(-1, keepdim=True)
    v_new = (probs * (q - D_ALPHA * torch.log(probs))).sum(-1, keepdim=True)
    term = loss.termination_network.net[0]
    beta = torch.sigmoid(torch.cat([s1, o], -1) @ term.weight.detach().T + term.bias.detach())
    if not with_beta:
        beta = torch.ones_like(beta)
    return (1 - beta) * q_prev + beta * v_new


def discrete_target(td, v):
    return td["next", "reward"] + D_GAMMA * (~td["next", "terminated"]).float() * v


def test_discrete_target_matches_hand_computation():
    loss = make_discrete_loss()
    td = make_discrete_batch()
    v = loss.next_state_value(td)
    y = loss._compute_target(td)
    v_hand = hand_discrete_value(loss, td)
    y_hand = discrete_target(td, v_hand).squeeze(-1)
    torch.testing.assert_close(v, v_hand, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(y, y_hand, atol=1e-5, rtol=1e-5)
    term = TERMINATED.squeeze(-1)
    assert torch.equal(y[term], REWARD.squeeze(-1)[term])
    # teeth: online critics, or SAC's plain target (beta' = 1), differ
    assert (hand_discrete_value(loss, td, DW_ON, DB_ON) - v_hand).abs().max() > 1e-2
    assert (hand_discrete_value(loss, td, with_beta=False) - v_hand).abs().max() > 1e-2


def test_discrete_forward_losses_match_hand_computation():
    loss = make_discrete_loss()
    td = make_discrete_batch()
    out = loss(td)
    y = discrete_target(td, hand_discrete_value(loss, td))
    s = td["observation_norm"]
    pred = (q_heads(DW_ON, DB_ON, s) * td["option"]).sum(-1, keepdim=True)  # [2, B, 1]
    loss_q = smooth_l1(pred - y).sum(0).mean()
    torch.testing.assert_close(out["loss_qvalue"], loss_q, atol=1e-5, rtol=1e-5)
    with torch.no_grad():
        logits = loss.actor_network.module[0](TensorDict({"observation_norm": s}, [B]))["logits"]
    probs = torch.softmax(logits, -1)
    actor = (probs * (D_ALPHA * torch.log(probs) - q_min(DW_ON, DB_ON, s))).sum(-1).mean()
    torch.testing.assert_close(out["loss_actor"], actor, atol=1e-5, rtol=1e-5)


def test_discrete_default_keys():
    loss = make_discrete_loss()
    assert loss.tensor_keys.action == "option"
    assert loss.tensor_keys.observation == "observation_norm"
    assert loss.tensor_keys.action_value == "action_value"


def test_discrete_input_unchanged_and_gradients():
    loss = make_discrete_loss()
    td = make_discrete_batch()
    before = td.clone()
    out = loss(td)
    assert_unchanged(before, td)

    actor = list(loss.actor_network_params.values(True, True))
    critic = list(loss.qvalue_network_params.values(True, True))
    target = list(loss.target_qvalue_network_params.values(True, True))
    term = list(loss.termination_network.parameters())
    # the termination network has its own loss: not a parameter of this one
    param_ids = {id(p) for p in loss.parameters()}
    assert not any(id(p) in param_ids for p in term + target)
    groups = {"actor": actor, "critic": critic, "alpha": [loss.log_alpha]}
    owners = (("loss_actor", "actor"), ("loss_qvalue", "critic"), ("loss_alpha", "alpha"))
    for term_name, own in owners:
        loss.zero_grad(set_to_none=True)
        for p in term:
            p.grad = None
        out[term_name].backward(retain_graph=True)
        for name, group in groups.items():
            if name == own:
                assert grad_norm(group) > 0, f"{term_name} gives no gradient to {name}"
            else:
                assert grad_norm(group) == 0, f"{term_name} gives gradient to {name}"
        assert all(p.grad is None for p in target), term_name
        assert all(p.grad is None for p in term), f"{term_name} reaches the termination network"


def test_discrete_renamed_keys_give_the_same_losses():
    ref = make_discrete_loss()
    td = make_discrete_batch()
    renamed = make_discrete_loss(make_discrete_parts(obs_key="obs2"))
    renamed.set_keys(action="opt", observation="obs2", reward="seg_r", terminated="term", done="dn")
    td2 = td.clone().rename_key_("option", "opt").rename_key_("observation_norm", "obs2")
    nxt = td2["next"]
    nxt.rename_key_("observation_norm", "obs2").rename_key_("reward", "seg_r")
    nxt.rename_key_("terminated", "term").rename_key_("done", "dn")
    torch.testing.assert_close(renamed.next_state_value(td2), ref.next_state_value(td))
    out_ref, out_new = ref(td), renamed(td2)
    for key in ("loss_actor", "loss_qvalue", "loss_alpha"):
        torch.testing.assert_close(out_new[key], out_ref[key])


def test_scale_free_target_divides_the_gap_by_the_running_scale():
    """beta = sigmoid(gap / (tau c)); the batch's own gaps enter c before it is used."""
    scale = GapScale()
    scale.update(torch.tensor([0.5]))  # one batch seen: c = 0.5
    loss = make_loss(gap_scale=scale)
    td = make_batch()
    torch.manual_seed(11)
    v = loss.next_state_value(td)

    torch.manual_seed(11)
    o_plus, logp = sample_tanh_normal(loss.actor_network, td["next", "observation_norm"])
    s1 = td["next", "observation_norm"]
    gap = q_min(W_TG, B_TG, s1, o_plus) - q_min(W_TG, B_TG, s1, td["option"])
    c = (0.5 + gap.abs().mean()) / 2  # the second batch: the mean of the two batches' means
    v_hand = hand_value(td, o_plus, logp, tau=TAU * c)
    torch.testing.assert_close(v, v_hand, atol=1e-5, rtol=1e-5)
    assert scale.value().item() == pytest.approx(c.item(), abs=1e-6)
    assert (hand_value(td, o_plus, logp) - v_hand).abs().max() > 1e-3  # the scale changes beta


# ------------------------------------------------------------------------------------------
# anchored skills: the critic reads how far the activated option has gone
# ------------------------------------------------------------------------------------------
D = 2  # the displacement's size
W_CT, B_CT = heads(4, 1.5, OBS + N + D)
W_CO, B_CO = heads(5, 1.0, OBS + N + D)


def make_context_loss() -> HighLevelSACLoss:
    critic = TensorDictModule(CatLinear(OBS + N + D), in_keys=["observation_norm", "option", "disp"],
                              out_keys=["state_action_value"])
    loss = HighLevelSACLoss(make_actor(), critic, temperature=TAU, alpha_init=ALPHA, context_key="disp")
    loss.make_value_estimator(ValueEstimators.TD0, gamma=GAMMA)
    set_heads(loss.qvalue_network_params, W_CO, B_CO)
    set_heads(loss.target_qvalue_network_params, W_CT, B_CT)
    return loss


def context_batch() -> TensorDict:
    td = make_batch()
    g = torch.Generator().manual_seed(8)
    td["disp"] = torch.randn(B, D, generator=g)
    td["next", "disp"] = torch.randn(B, D, generator=g)
    return td


def test_the_target_scores_o_plus_as_new_and_o_t_as_kept_at_its_displacement():
    loss, td = make_context_loss(), context_batch()
    torch.manual_seed(11)
    v = loss.next_state_value(td)
    torch.manual_seed(11)
    o_plus, logp = sample_tanh_normal(loss.actor_network, td["next", "observation_norm"])
    s1, kept = td["next", "observation_norm"], td["next", "disp"]

    def value(plus_context, prev_context):
        q_plus = q_min(W_CT, B_CT, s1, o_plus, plus_context)
        q_prev = q_min(W_CT, B_CT, s1, td["option"], prev_context)
        beta = torch.sigmoid((q_plus - q_prev) / TAU)
        return (1 - beta) * q_prev + beta * (q_plus - ALPHA * logp)

    torch.testing.assert_close(v, value(torch.zeros_like(kept), kept), atol=1e-5, rtol=1e-5)
    for wrong in (value(kept, kept), value(torch.zeros_like(kept), torch.zeros_like(kept))):
        assert (wrong - v).abs().max() > 1e-2
    # the regression target's critic input is the activated option's own displacement
    out = loss(td.clone())
    assert out["loss_qvalue"].requires_grad


def test_the_actor_scores_its_sampled_option_as_new():
    loss, td = make_context_loss(), context_batch()
    torch.manual_seed(5)
    loss_actor, _ = loss.actor_loss(td)
    torch.manual_seed(5)
    o_new, logp = sample_tanh_normal(loss.actor_network, td["observation_norm"])
    obs = td["observation_norm"]
    q = q_min(W_CO, B_CO, obs, o_new, torch.zeros(B, D))
    torch.testing.assert_close(loss_actor, (ALPHA * logp - q).mean(), atol=1e-5, rtol=1e-5)
    assert torch.equal(td["disp"], context_batch()["disp"])  # the batch is left as it was


def test_a_context_key_the_critic_does_not_read_is_refused():
    with pytest.raises(ValueError, match="not an input of the critic"):
        HighLevelSACLoss(make_actor(), make_critic(), context_key="disp")


def test_static_scheduling_bootstraps_with_the_new_option_only():
    loss, td = make_loss(keeps_options=False), make_batch()
    torch.manual_seed(11)
    v = loss.next_state_value(td)
    torch.manual_seed(11)
    o_plus, logp = sample_tanh_normal(loss.actor_network, td["next", "observation_norm"])
    q_plus = q_min(W_TG, B_TG, td["next", "observation_norm"], o_plus)
    torch.testing.assert_close(v, q_plus - ALPHA * logp, atol=1e-5, rtol=1e-5)
    adaptive = make_loss()
    torch.manual_seed(11)
    assert (adaptive.next_state_value(td) - v).abs().max() > 1e-2  # adaptive keeps some


@pytest.mark.parametrize("incentive", [0.25, -0.25, 1.0])
def test_the_incentive_in_the_target_shifts_beta_as_the_acting_switch(incentive):
    """beta_eta = clamp(sigmoid(gap / tau) + incentive, 0, 1) in Eq. 6: at +1 the target
    is static scheduling's (beta = 1 on every row)."""
    td = make_batch()
    calls = []
    loss = make_loss(target_incentive=lambda: calls.append(1) or incentive)
    torch.manual_seed(11)
    v = loss.next_state_value(td)
    assert calls  # read when the target is computed, not fixed at construction
    torch.manual_seed(11)
    o_plus, logp = sample_tanh_normal(loss.actor_network, td["next", "observation_norm"])
    s1 = td["next", "observation_norm"]
    q_plus = q_min(W_TG, B_TG, s1, o_plus)
    q_prev = q_min(W_TG, B_TG, s1, td["option"])
    beta = (torch.sigmoid((q_plus - q_prev) / TAU) + incentive).clamp(0.0, 1.0)
    torch.testing.assert_close(v, (1 - beta) * q_prev + beta * (q_plus - ALPHA * logp), atol=1e-5, rtol=1e-5)
    if incentive == 1.0:
        torch.testing.assert_close(v, q_plus - ALPHA * logp, atol=1e-5, rtol=1e-5)
    torch.manual_seed(11)
    plain = make_loss().next_state_value(td)
    assert (plain - v).abs().max() > 1e-2  # the shift changes the target

