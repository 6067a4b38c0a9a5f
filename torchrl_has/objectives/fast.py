"""Fast paths for the two HAS SAC losses, flat SAC's and TD3's (HIRO, HRAC): the same math
on plain tensors.

TorchRL's ``SACLoss`` spends most of an update on this CPU in TensorDict bookkeeping
(profiled on this CPU: its forward pass took about twice as long as its backward).
:class:`FastSACLoss` computes exactly what ``loss(tensordict)`` computes for
:class:`~torchrl_has.objectives.LowLevelSACLoss` and
:class:`~torchrl_has.objectives.HighLevelSACLoss`, reading the loss's own parameters (so
its optimiser, target updater and checkpoints are unchanged):

- the twin critics run as one batched matmul per layer over their stacked parameters;
- TorchRL's ``TanhNormal`` is written out: the same draw (``normal_`` on the location's
  shape, as ``Normal.rsample``), TorchRL's own safe tanh, and the log-probability of
  ``rsample_and_log_prob`` (the Normal's density at the pre-tanh value minus the tanh's and
  the bounds' log-Jacobians), term for term;
- the parameters are read once, at construction: they are the loss's own tensors, which
  the optimiser, the target updater and ``load_state_dict`` change in place;
- the target: TD(0) with SAC's V(s') (low level) or the Eq. 6 V(s') (high level), where
  Q(s', o+) and Q(s', o_t) share one pass.

The losses backpropagate through autograd, over plain tensors. (A hand-written backward of
the same losses was 4-11% faster in the training loop, under the 10% that would pay for a
second implementation of backpropagation; docs/PERFORMANCE.md has the figures.)

``tests/test_fast_loss.py`` checks that the fast path gives the reference path's losses and
gradients on the same batch and seed (also with clamped actions, non-unit bounds, single
losses and weighted sums of them).

:class:`FastTD3Loss` does the same for TorchRL's ``TD3Loss`` on this library's deterministic
actors and critics, with the very operations TorchRL's vmapped critics run (one batched
matmul and a bias add per layer), so its losses and gradients are bitwise those of
``TD3Loss`` on this torch (``tests/test_fast_td3_loss.py``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.modules import TanhModule
from torchrl.modules.distributions import TanhNormal
from torchrl.objectives import SACLoss, SoftUpdate, TD3Loss
from torchrl.objectives.sac import compute_rsample_log_prob
from torchrl.objectives.utils import distance_loss

from torchrl_has._torchrl import loss_mask_keys, tanh_module_box
from torchrl_has.modules._nets import is_relu_mlp, stacked_linear_layers, stacked_mlp
from torchrl_has.objectives.high_level import HighLevelSACLoss, extended_state_value
from torchrl_has.objectives.low_level import LowLevelSACLoss


class FastSACLoss:
    """``loss(tensordict)`` of a low- or high-level HAS SAC loss, or of the flat baseline's
    TorchRL ``SACLoss``, without TensorDict overhead.

    Args:
        loss: a :class:`LowLevelSACLoss`, a :class:`HighLevelSACLoss` or a plain
            ``SACLoss`` (flat SAC's, :class:`~torchrl_has.agents.sac.FlatSACAgent`) built on
            this library's networks (``make_intra_option_policy`` / ``make_option_policy``
            or ``NormalHead`` actors, ``make_critic`` twin critics), with a smooth-L1 or L2
            critic loss and TD(0).

    Returns (when called): a dict with ``loss_actor``, ``loss_qvalue``, ``loss_alpha``,
    ``alpha`` and ``entropy`` (the batch's mean of -log pi), as the loss's own output.
    """

    def __init__(self, loss: LowLevelSACLoss | HighLevelSACLoss) -> None:
        if not (isinstance(loss, (LowLevelSACLoss, HighLevelSACLoss)) or type(loss) is SACLoss):
            raise TypeError("FastSACLoss takes a LowLevelSACLoss, a HighLevelSACLoss or TorchRL's "
                            f"SACLoss, got {type(loss).__name__}")
        if loss.loss_function not in ("smooth_l1", "l2") or type(loss.value_estimator).__name__ != "TD0Estimator":
            raise ValueError("FastSACLoss reproduces the smooth-L1 or L2 critic loss with a TD(0) target only")
        if loss.skip_done_states or loss.reduction != "mean":
            raise ValueError("FastSACLoss needs skip_done_states=False and reduction='mean'")
        self.loss = loss
        self.high = isinstance(loss, HighLevelSACLoss)
        keys = loss.tensor_keys
        self.action_key = keys.action
        self.reward_key = ("next", keys.reward)
        self.terminated_key = ("next", keys.terminated)
        self.actor_keys = list(loss.actor_network.in_keys)
        self.critic_keys = list(loss.qvalue_network.in_keys)
        self.action_slot = self.critic_keys.index(self.action_key)
        context = getattr(loss, "context_key", None)
        # the high level's context input: 0 wherever the critic scores a new option
        self.context_slot = None if context is None else self.critic_keys.index(context)
        head = loss.actor_network.module[0]
        self.actor_net = head.module  # its parameters are the loss's actor parameters
        dist_module = loss.actor_network.module[-1]
        self.dist_class = dist_module.distribution_class
        self.dist_kwargs = dict(dist_module.distribution_kwargs)
        self._bounds = self._tanh_normal_bounds()
        if not is_relu_mlp(loss.qvalue_network.module):
            raise ValueError("FastSACLoss reproduces critics that are ReLU MLPs (make_critic) only")
        self.online = self._layers(loss.qvalue_network_params)
        self.target = self._layers(loss.target_qvalue_network_params)

    def _tanh_normal_bounds(self):
        """``None``: the distribution is not written out (any other class or setting is
        sampled through its own class); else the affine map of ``[-1, 1]`` to the bounds
        (shift, half-width, log half-width), ``()`` for the identity."""
        kwargs = dict(self.dist_kwargs)
        low, high = kwargs.pop("low", -1.0), kwargs.pop("high", 1.0)
        if self.dist_class is not TanhNormal or kwargs.get("tanh_loc", False) or not kwargs.get("safe_tanh", True):
            return None
        if set(kwargs) - {"tanh_loc", "safe_tanh", "upscale"}:
            return None
        low, high = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
        if not ((high != 1.0).any() or (low != -1.0).any()):
            return ()
        half = (high - low) / 2
        return (high + low) / 2, half, half.abs().log()

    # --- the networks on tensors -------------------------------------------------------------
    def _sample(self, inputs: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        loc, scale = self.actor_net(*inputs)
        if self._bounds is None:
            return compute_rsample_log_prob(self.dist_class(loc, scale, **self.dist_kwargs))
        # TanhNormal.rsample_and_log_prob, written out
        u = loc + torch.empty(loc.shape, dtype=loc.dtype, device=loc.device).normal_() * scale
        return self._action_and_log_prob(u, loc, scale, _SafeTanh.apply(u))

    def _action_and_log_prob(self, u, loc, scale, squashed) -> tuple[torch.Tensor, torch.Tensor]:
        """The action (``squashed`` = safe tanh(u), mapped to the bounds) and
        ``TanhNormal.rsample_and_log_prob``'s log-probability of the pre-tanh draw ``u``."""
        log_prob = (-((u - loc) ** 2) / (2 * scale**2) - scale.log() - _LOG_SQRT_2PI).sum(-1)
        log_det = 2.0 * (_LOG_2 - u - F.softplus(-2.0 * u))
        action = squashed
        if self._bounds:
            shift, half, log_half = (t.to(loc.device, loc.dtype) for t in self._bounds)
            action = shift + half * squashed
            log_det = log_det + log_half.expand(u.shape)
        return action, log_prob - log_det.sum(-1)

    @staticmethod
    def _layers(params) -> list[tuple[torch.Tensor, torch.Tensor]]:
        layers = stacked_linear_layers(params)
        if layers is None:
            raise ValueError("FastSACLoss reads critics of Linear layers (weight and bias) only")
        return layers

    def _critic_input(self, td: TensorDictBase, prefix: tuple, action: torch.Tensor | None = None,
                      *, fresh: bool = False) -> torch.Tensor:
        parts = self._get(td, prefix, self.critic_keys)
        if action is not None:
            parts[self.action_slot] = action
        if fresh and self.context_slot is not None:
            parts[self.context_slot] = torch.zeros_like(parts[self.context_slot])
        return torch.cat(parts, -1)

    def _get(self, td: TensorDictBase, prefix: tuple, keys) -> list[torch.Tensor]:
        return [td.get(prefix + (k,) if isinstance(k, str) else prefix + tuple(k)) for k in keys]

    # --- the loss ----------------------------------------------------------------------------------
    def __call__(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        return self._losses(td)

    def _target(self, td: TensorDictBase, sample) -> torch.Tensor:
        """The TD(0) target [B] (no gradient); ``sample`` draws (a', log pi(a'|s'))."""
        loss = self.loss
        alpha = loss._alpha
        nxt = ("next",)
        with torch.no_grad():
            target_layers = self.target
            next_action, next_log_prob = sample(self._get(td, nxt, self.actor_keys))
            next_log_prob = next_log_prob.unsqueeze(-1)
            if self.high:
                # Eq. 6: Q'(s', o+) and Q'(s', o_t), one pass
                x_plus = self._critic_input(td, nxt, next_action, fresh=True)
                x_prev = self._critic_input(td, nxt, td.get(self.action_key))
                q = stacked_mlp(target_layers, torch.cat([x_plus, x_prev], 0)).min(0)[0]
                q_plus, q_prev = q.chunk(2, 0)
                beta = loss.target_switch_probability(q_plus, q_prev)
                next_value = extended_state_value(q_plus, q_prev, beta, next_log_prob, alpha)
            else:
                q = stacked_mlp(target_layers, self._critic_input(td, nxt, next_action))
                next_value = (q - alpha * next_log_prob).min(0)[0]
            not_terminated = (~td.get(self.terminated_key)).int()
            target = td.get(self.reward_key) + loss.value_estimator.gamma * not_terminated * next_value
            return target.squeeze(-1)

    def _losses(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        loss = self.loss
        alpha = loss._alpha
        online = self.online
        target = self._target(td, self._sample)

        pred = stacked_mlp(online, self._critic_input(td, ())).squeeze(-1)
        loss_qvalue = distance_loss(pred, target.expand_as(pred), loss_function=loss.loss_function).sum(0).mean()

        action, log_prob = self._sample(self._get(td, (), self.actor_keys))
        detached = [(w.detach(), b.detach()) for w, b in online]
        q_new = stacked_mlp(detached, self._critic_input(td, (), action, fresh=True)).min(0)[0].squeeze(-1)
        loss_actor = (alpha * log_prob - q_new).mean()
        loss_alpha = (-loss.log_alpha * (log_prob.detach() + loss.target_entropy)).mean()
        return {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue, "loss_alpha": loss_alpha,
                "alpha": alpha, "entropy": -log_prob.detach().mean()}


class FastTD3Loss:
    """``loss(tensordict)``'s ``loss_actor`` and ``loss_qvalue`` of TorchRL's ``TD3Loss``,
    without TensorDict overhead.

    On this CPU TD3Loss's tensordict building and vmap took about half of its forward pass,
    a quarter to a third of a HIRO TD3 step (docs/PERFORMANCE.md). This path reads the loss's own parameters (so its optimisers, target
    updater and checkpoints are unchanged) and runs, term for term, what ``TD3Loss`` runs:

    - the twin critics as vmap runs them: per layer one ``bmm`` over the stacked weights and
      a bias add (not ``baddbmm``, whose rounding differs), ReLU between;
    - the actor's loss, -Q_1(s, mu(s)) with the critics' parameters detached; both critics
      run, as in ``TD3Loss`` (the first alone, as one matmul, rounds differently);
    - the target: the target actor's action plus the clipped smoothing noise (the same draw,
      ``randn_like`` of the stored action, after the actor's loss as in ``TD3Loss``),
      clamped to the action box, min over the target critics, TD(0).

    Where the batch holds what this path does not reproduce (prioritised-replay weights,
    a loss mask, steps to the next observation), the call is ``loss(tensordict)`` itself. It does not write the
    ``td_error`` priority into the batch, as ``TD3Loss`` does: no prioritised buffer reads it
    here.

    Args:
        loss: a ``TD3Loss`` with target networks, a TD(0) value estimator and mean reduction,
            on an actor of ``make_deterministic_actor`` (a ReLU MLP and a ``TanhModule``) and
            ReLU-MLP critics (``make_critic``).
    """

    def __init__(self, loss: TD3Loss) -> None:
        if not isinstance(loss, TD3Loss):
            raise TypeError(f"FastTD3Loss takes a TD3Loss, got {type(loss).__name__}")
        if type(loss.value_estimator).__name__ != "TD0Estimator" or loss.reduction != "mean":
            raise ValueError("FastTD3Loss reproduces a TD(0) target with mean reduction only")
        if not (loss.delay_actor and loss.delay_qvalue):
            raise ValueError("FastTD3Loss needs the target actor and critics (delay_actor, delay_qvalue)")
        if loss.value_estimator.average_rewards:
            raise ValueError("FastTD3Loss does not standardise rewards")
        actor = loss.actor_network
        modules = list(actor.module) if isinstance(actor, TensorDictSequential) else []
        if (len(modules) != 2 or not isinstance(modules[1], TanhModule)
                or not is_relu_mlp(getattr(modules[0], "module", None))):
            raise ValueError("FastTD3Loss reproduces make_deterministic_actor actors (a ReLU MLP and a TanhModule)")
        if not is_relu_mlp(loss.qvalue_network.module):
            raise ValueError("FastTD3Loss reproduces critics that are ReLU MLPs (make_critic) only")
        self.loss = loss
        head, self.squash = modules
        keys = loss.tensor_keys
        self.action_key = keys.action
        self.reward_key = ("next", keys.reward)
        self.terminated_key = ("next", keys.terminated)
        self.done_key = ("next", keys.done)
        self.actor_keys = list(head.in_keys)
        self.critic_keys = list(loss.qvalue_network.in_keys)
        self.action_slot = self.critic_keys.index(self.action_key)
        # what makes TD3Loss read more of the batch (a mask, priority weights, a multi-step
        # discount): then the reference is called
        self.fallback_keys = [*loss_mask_keys(loss), loss.value_estimator.tensor_keys.steps_to_next_obs]
        if loss.use_prioritized_weights in (True, "auto"):
            self.fallback_keys.append(keys.priority_weight)
        # the parameters themselves, which the optimisers, the target updater and
        # load_state_dict change in place
        self.actor = self._actor(loss.actor_network_params)
        self.target_actor = self._actor(loss.target_actor_network_params)
        self.critics = FastSACLoss._layers(loss.qvalue_network_params)
        self.target_critics = FastSACLoss._layers(loss.target_qvalue_network_params)

    def _actor(self, params) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor, torch.Tensor]:
        """The actor's (weight, bias) pairs and its TanhModule's box, from its parameters."""
        # the TensorDictSequential's module 0 is the MLP's TensorDictModule, 1 the TanhModule
        layers = stacked_linear_layers(params.get("module").get("0").get("module"))
        if layers is None:
            raise ValueError("FastTD3Loss reads actors of Linear layers (weight and bias) only")
        return (layers, *tanh_module_box(params.get("module").get("1"), self.squash.out_keys[0]))

    def _act(self, actor, inputs: list[torch.Tensor]) -> torch.Tensor:
        """The deterministic action: the MLP (as TorchRL's ``MLP``), then TanhModule's map."""
        layers, low, high = actor
        x = torch.cat(inputs, -1)
        for i, (w, b) in enumerate(layers):
            x = F.linear(x, w, b)
            if i < len(layers) - 1:
                x = torch.relu(x)
        x = x.tanh()
        if self.squash.clamp:
            eps = torch.finfo(x.dtype).resolution
            x = x.clamp(-1 + eps, 1 - eps)
        if self.squash.non_trivial:  # as TanhModule tests it
            x = low + (high - low) * (x + 1) / 2
        return x

    @staticmethod
    def _critics(layers, x: torch.Tensor) -> torch.Tensor:
        """Every critic on ``x`` ([B, in]) -> [heads, B]: what vmap over the critic runs."""
        h = x.expand(layers[0][0].shape[0], *x.shape)
        for i, (w, b) in enumerate(layers):
            h = torch.bmm(h, w.transpose(-1, -2)) + b.unsqueeze(-2)
            if i < len(layers) - 1:
                h = torch.relu_(h)  # the add's backward does not need its output
        return h.squeeze(-1)

    def _critic_input(self, td: TensorDictBase, prefix: tuple, action: torch.Tensor | None = None) -> torch.Tensor:
        parts = [td.get(prefix + (k,) if isinstance(k, str) else prefix + tuple(k)) for k in self.critic_keys]
        if action is not None:
            parts[self.action_slot] = action
        return torch.cat(parts, -1)

    def _actor_input(self, td: TensorDictBase, prefix: tuple) -> list[torch.Tensor]:
        return [td.get(prefix + (k,) if isinstance(k, str) else prefix + tuple(k)) for k in self.actor_keys]

    def __call__(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        if any(td.get(key, None) is not None for key in self.fallback_keys):
            return self.loss(td)
        loss = self.loss
        action = self._act(self.actor, self._actor_input(td, ()))
        detached = [(w.detach(), b.detach()) for w, b in self.critics]
        loss_actor = (-self._critics(detached, self._critic_input(td, (), action))[0]).mean()

        stored = td.get(self.action_key)
        noise = (torch.randn_like(stored) * loss.policy_noise).clamp(-loss.noise_clip, loss.noise_clip)
        with torch.no_grad():
            next_action = (self._act(self.target_actor, self._actor_input(td, ("next",))) + noise).clamp(
                loss.min_action, loss.max_action)
            next_value = self._critics(self.target_critics, self._critic_input(td, ("next",), next_action)).min(0)[0]
            terminated = td.get(self.terminated_key, None)
            not_terminated = (~(td.get(self.done_key) if terminated is None else terminated)).int()
            target = (td.get(self.reward_key) + loss.value_estimator.gamma * not_terminated
                      * next_value.unsqueeze(-1)).squeeze(-1)
        current = self._critics(self.critics, self._critic_input(td, ()))
        loss_qvalue = distance_loss(current, target.expand_as(current), loss_function=loss.loss_function).sum(0).mean()
        return {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue}


class ForeachSoftUpdate(SoftUpdate):
    """TorchRL's ``SoftUpdate``, its per-tensor ``lerp_`` calls made as one foreach call.

    The same lerp with the same weight, so the targets are bit-identical (tested); on this
    CPU it took ~0.08 ms against ~0.5 ms for an update of a twin 256x256 critic.
    """

    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError(f"{type(self).__name__} must be initialized (init_()) before step()")
        for name in self._target_names:  # as SoftUpdate.step: lets the loss materialise them
            getattr(self.loss_module, name)
        if getattr(self, "_pairs", None) is None:
            # the leaves themselves (not their .data), so an optimiser or load_state_dict
            # that changes them in place is seen
            sources, targets = [], []
            for key, source in self._sources.items():
                target = self._targets.get(f"target_{key}")
                for leaf_key, leaf in source.items(True, True):
                    sources.append(leaf)
                    targets.append(target.get(leaf_key))
            self._pairs = sources, targets
        sources, targets = self._pairs
        if any(t.requires_grad for t in targets):
            raise RuntimeError("the target parameter is part of a graph.")
        with torch.no_grad():
            torch._foreach_lerp_(targets, sources, 1 - self.eps)


class _SafeTanh(torch.autograd.Function):
    """TorchRL's ``safetanh_noeps`` (tanh clamped off +-1, gradient from the clamped
    output), as a classic autograd Function: the same forward and backward, without the
    signature binding that a Function with ``setup_context`` runs on every call (25 against
    62 us a call on a [256, 4] batch here)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        out = _safe_tanh(x)
        ctx.save_for_backward(out)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (out,) = ctx.saved_tensors
        return grad * (1 - out.pow(2))


def _safe_tanh(x: torch.Tensor) -> torch.Tensor:
    """tanh clamped off +-1, as TorchRL's ``safetanh_noeps``."""
    lim = 1.0 - torch.finfo(x.dtype).resolution
    return x.tanh().clamp(-lim, lim)


_LOG_2 = math.log(2.0)
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
