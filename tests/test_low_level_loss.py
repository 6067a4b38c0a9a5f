"""Tests of torchrl_has.objectives.low_level: SAC of pi_o(a|s,o) on the intrinsic reward of Eq. 3.

The critic is a hand-built linear Q(s, a, o) with set weights (target heads other than the
online heads); the next action a' ~ pi_o(.|s', o) is reproduced by re-seeding torch.
"""

from __future__ import annotations


import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.objectives import ValueEstimators

from torchrl_has.modules import make_intra_option_policy
from torchrl_has.objectives import LowLevelSACLoss

OBS, N, ACT, B = 3, 2, 2, 6
GAMMA, ALPHA = 0.9, 0.5
SPEC = Bounded(-1.0, 1.0, shape=(ACT,))
OPTION_END = torch.tensor([True, False, False, True, False, False]).unsqueeze(-1)
# row 2: the env terminated but option_end is False: the low level reads option_end only
ENV_TERMINATED = torch.tensor([False, False, True, False, False, False]).unsqueeze(-1)
INTRINSIC = torch.tensor([0.7, -1.3, 0.2, 2.5, 0.0, -0.4]).unsqueeze(-1)
ENV_REWARD = torch.tensor([-0.1, -0.1, 0.0, -0.1, -0.1, 0.0]).unsqueeze(-1)


class CatLinear(nn.Module):
    def __init__(self, in_features: int) -> None:
        super().__init__()
        self.lin = nn.Linear(in_features, 1)

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        return self.lin(torch.cat(xs, -1))


def heads(seed: int, scale: float):
    g = torch.Generator().manual_seed(seed)
    return (
        torch.randn(2, 1, OBS + ACT + N, generator=g) * scale,
        torch.randn(2, 1, generator=g) * scale,
    )


W_ON, B_ON = heads(1, 1.0)
W_TG, B_TG = heads(2, 1.5)


def set_heads(params, w, b) -> None:
    params.get(("module", "lin", "weight")).data.copy_(w)
    params.get(("module", "lin", "bias")).data.copy_(b)


def q_heads(w, b, *xs):
    return torch.einsum("bi,hoi->hbo", torch.cat(xs, -1), w) + b[:, None, :]


def make_actor(action_key="action", option_key="option"):
    torch.manual_seed(0)
    return make_intra_option_policy(
        OBS, N, SPEC, hidden=(8,), action_key=action_key, option_key=option_key
    )


def make_critic(action_key="action", option_key="option"):
    # the layout of make_critic(obs, act, extra_keys=["option"]): (s, a, o)
    return TensorDictModule(
        CatLinear(OBS + ACT + N),
        in_keys=["observation_norm", action_key, option_key],
        out_keys=["state_action_value"],
    )


def make_loss(actor=None, critic=None, estimator=True) -> LowLevelSACLoss:
    loss = LowLevelSACLoss(
        actor if actor is not None else make_actor(),
        critic if critic is not None else make_critic(),
        action_spec=SPEC,
        alpha_init=ALPHA,
    )
    if estimator:
        loss.make_value_estimator(ValueEstimators.TD0, gamma=GAMMA)
    set_heads(loss.qvalue_network_params, W_ON, B_ON)
    set_heads(loss.target_qvalue_network_params, W_TG, B_TG)
    return loss


def make_batch() -> TensorDict:
    g = torch.Generator().manual_seed(3)
    option = torch.rand(B, N, generator=g) * 2 - 1
    return TensorDict(
        {
            "observation_norm": torch.randn(B, OBS, generator=g),
            "option": option,
            "action": torch.rand(B, ACT, generator=g) * 2 - 1,
            "state": torch.randn(B, 2, generator=g),
            "next": {
                "observation_norm": torch.randn(B, OBS, generator=g),
                "option": option.clone(),
                "state": torch.randn(B, 2, generator=g),
                "intrinsic_reward": INTRINSIC.clone(),
                "reward": ENV_REWARD.clone(),
                "option_end": OPTION_END.clone(),
                "done": ENV_TERMINATED.clone(),
                "terminated": ENV_TERMINATED.clone(),
            },
        },
        [B],
    )


def sample_action(actor, obs, option):
    """a = tanh(loc + scale * eps) with eps the next torch.randn draw, and log pi(a|s,o)."""
    with torch.no_grad():
        p = actor.module[0](TensorDict({"observation_norm": obs, "option": option}, [obs.shape[0]]))
    loc, scale = p["loc"], p["scale"]
    pre = loc + scale * torch.randn(loc.shape)
    logp = torch.distributions.Normal(loc, scale).log_prob(pre) - torch.log1p(-torch.tanh(pre) ** 2)
    return torch.tanh(pre), logp.sum(-1, keepdim=True)


def hand_target(loss, td, w=W_TG, b=B_TG, end_key="option_end"):
    nxt = td["next"]
    a, logp = sample_action(loss.actor_network, nxt["observation_norm"], nxt["option"])
    v = q_heads(w, b, nxt["observation_norm"], a, nxt["option"]).min(0).values - ALPHA * logp
    return (nxt["intrinsic_reward"] + GAMMA * (~nxt[end_key]).float() * v).squeeze(-1)


def grad_norm(params) -> float:
    return sum(p.grad.abs().sum().item() for p in params if p.grad is not None)


def test_default_keys():
    loss = make_loss()
    assert loss.tensor_keys.reward == "intrinsic_reward"
    assert loss.tensor_keys.terminated == "option_end"
    assert loss.tensor_keys.action == "action"
    assert loss.value_estimator.tensor_keys.reward == "intrinsic_reward"
    assert loss.value_estimator.tensor_keys.terminated == "option_end"
    assert ("next", "intrinsic_reward") in loss.in_keys
    assert ("next", "option_end") in loss.in_keys
    assert float(loss.target_entropy) == -float(ACT)


@pytest.mark.parametrize("explicit_estimator", [True, False])
def test_target_matches_hand_computation(explicit_estimator):
    loss = make_loss(estimator=explicit_estimator)
    if not explicit_estimator:
        # the loss's default estimator (TD0) with TorchRL's default gamma
        loss.make_value_estimator(gamma=GAMMA)
    td = make_batch()
    torch.manual_seed(9)
    y = loss._compute_target_v2(td)
    torch.manual_seed(9)
    y_hand = hand_target(loss, td)
    torch.testing.assert_close(y, y_hand, atol=1e-5, rtol=1e-5)
    # teeth: the online heads, or bootstrapping stopped at the env's terminated, differ
    torch.manual_seed(9)
    assert (hand_target(loss, td, W_ON, B_ON) - y_hand).abs().max() > 1e-2
    torch.manual_seed(9)
    assert (hand_target(loss, td, end_key="terminated") - y_hand).abs().max() > 1e-2


def test_option_end_stops_bootstrapping():
    loss = make_loss()
    td = make_batch()
    torch.manual_seed(0)
    y = loss._compute_target_v2(td)
    end = OPTION_END.squeeze(-1)
    r = INTRINSIC.squeeze(-1)
    assert torch.equal(y[end], r[end])
    # option not over (the env-terminated row 2 included): bootstraps, so differs from r_in
    assert ((y[~end] - r[~end]).abs() > 1e-3).all()
    # flipping option_end on a row changes its target, and only its target
    td2 = td.clone()
    td2["next", "option_end"][1] = True
    torch.manual_seed(0)
    y2 = loss._compute_target_v2(td2)
    assert y2[1] == r[1]
    mask = torch.ones(B, dtype=torch.bool)
    mask[1] = False
    torch.testing.assert_close(y2[mask], y[mask])


def test_reads_intrinsic_not_env_reward():
    loss = make_loss()
    td = make_batch()
    torch.manual_seed(0)
    y = loss._compute_target_v2(td)

    other_env_reward = td.clone()
    other_env_reward["next", "reward"] = torch.full((B, 1), 100.0)
    torch.manual_seed(0)
    assert torch.equal(loss._compute_target_v2(other_env_reward), y)

    shifted = td.clone()
    shifted["next", "intrinsic_reward"] = INTRINSIC + 1.5
    torch.manual_seed(0)
    torch.testing.assert_close(loss._compute_target_v2(shifted), y + 1.5)

    no_env_reward = td.clone().exclude(("next", "reward"))
    torch.manual_seed(0)
    loss(no_env_reward)  # runs without the env reward

    # no silent fall-back to the env reward (TorchRL's TD0 fails on the missing entry)
    missing = td.clone().exclude(("next", "intrinsic_reward"))
    with pytest.raises((KeyError, AttributeError)):
        loss(missing)


def test_forward_qvalue_loss_matches_hand_computation():
    loss = make_loss()
    td = make_batch()
    torch.manual_seed(13)
    out = loss(td)
    torch.manual_seed(13)
    y = hand_target(loss, td).unsqueeze(-1)
    pred = q_heads(W_ON, B_ON, td["observation_norm"], td["action"], td["option"])
    d = pred - y
    loss_q = torch.where(d.abs() < 1, 0.5 * d.pow(2), d.abs() - 0.5).sum(0).mean()
    torch.testing.assert_close(out["loss_qvalue"], loss_q, atol=1e-5, rtol=1e-5)


def test_input_tensordict_unchanged():
    loss = make_loss()
    td = make_batch()
    before = td.clone()
    loss(td)
    for key in before.keys(True, True):
        assert torch.equal(before.get(key), td.get(key)), key


def test_each_loss_term_sends_gradient_only_to_its_parameters():
    loss = make_loss()
    out = loss(make_batch())
    actor = list(loss.actor_network_params.values(True, True))
    critic = list(loss.qvalue_network_params.values(True, True))
    target = list(loss.target_qvalue_network_params.values(True, True))
    assert not any(p.requires_grad for p in target)
    assert not {id(p) for p in target} & {id(p) for p in loss.parameters()}
    groups = {"actor": actor, "critic": critic, "alpha": [loss.log_alpha]}
    for term, own in (("loss_actor", "actor"), ("loss_qvalue", "critic"), ("loss_alpha", "alpha")):
        loss.zero_grad(set_to_none=True)
        out[term].backward(retain_graph=True)
        for name, group in groups.items():
            if name == own:
                assert grad_norm(group) > 0, f"{term} gives no gradient to {name}"
            else:
                assert grad_norm(group) == 0, f"{term} gives gradient to {name}"
        assert all(p.grad is None for p in target), term


def test_renamed_keys_give_the_same_losses():
    ref = make_loss()
    td = make_batch()
    renamed = make_loss(
        make_actor(action_key="act", option_key="opt"),
        make_critic(action_key="act", option_key="opt"),
    )
    renamed.set_keys(action="act", reward="r_in", terminated="end", done="dn")
    assert renamed.value_estimator.tensor_keys.reward == "r_in"
    td2 = td.clone().rename_key_("action", "act").rename_key_("option", "opt")
    nxt = td2["next"]
    nxt.rename_key_("option", "opt").rename_key_("intrinsic_reward", "r_in")
    nxt.rename_key_("option_end", "end").rename_key_("done", "dn")
    nxt.exclude("terminated", "reward", inplace=True)
    torch.manual_seed(2)
    out_ref = ref(td)
    torch.manual_seed(2)
    out_new = renamed(td2)
    for key in ("loss_actor", "loss_qvalue", "loss_alpha"):
        torch.testing.assert_close(out_new[key], out_ref[key])
