"""A fast path for the two HAS SAC losses: the same math on plain tensors.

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

For this library's networks (a :class:`~torchrl_has.modules._nets.NormalHead` actor and
``make_critic`` twin critics, ReLU MLPs both) the gradients are written by hand and the
three losses are one autograd node (:class:`_HandWrittenGrads`), so ``backward()`` and the
optimiser are used as before. Beside skipping autograd's graph, that allows two things
autograd cannot do with the same result:

- the actor-loss critic pass backpropagates each row through the head that gave its
  minimum only (:func:`_min_head_input_grad`): half of a twin critic's backward;
- the actor runs once on s' and s stacked (the s' half needs no gradient), and the online
  critics once on (s, a) and (s, a~) stacked (weight gradients from the first half only).

Other networks or distributions take the autograd path over the same math.
``tests/test_fast_loss.py`` checks that both paths give the reference path's losses and
gradients on the same batch and seed (also with clamped actions, non-unit bounds, single
losses and weighted sums of them).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor
from tensordict.nn.utils import biased_softplus
from torchrl.modules.distributions import TanhNormal
from torchrl.objectives import SoftUpdate
from torchrl.objectives.sac import compute_rsample_log_prob

from torchrl_has.modules._nets import NormalHead, is_relu_mlp, relu_mlp_forward, stacked_linear_layers, stacked_mlp
from torchrl_has.objectives.high_level import HighLevelSACLoss
from torchrl_has.objectives.low_level import LowLevelSACLoss


class FastSACLoss:
    """``loss(tensordict)`` of a low- or high-level HAS SAC loss, without TensorDict overhead.

    Args:
        loss: a :class:`LowLevelSACLoss` or :class:`HighLevelSACLoss` built on this
            library's networks (``make_intra_option_policy`` / ``make_option_policy``
            actors, ``make_critic`` twin critics), with smooth-L1 critic loss and TD(0).
        hand_written_gradients: use the hand-written gradients where they apply (see the
            module's docstring); ``False``: the same math through autograd.

    Attributes:
        hand_written_gradients: whether the hand-written gradients are used.

    Returns (when called): a dict with ``loss_actor``, ``loss_qvalue``, ``loss_alpha`` and
    ``alpha``, as the loss's own output. With gradients enabled and this library's networks
    the three losses share one autograd node with hand-written gradients (see the module's
    docstring): each of them, or any weighted sum, can be backpropagated once.
    """

    def __init__(self, loss: LowLevelSACLoss | HighLevelSACLoss, hand_written_gradients: bool = True) -> None:
        if not isinstance(loss, (LowLevelSACLoss, HighLevelSACLoss)):
            raise TypeError(f"FastSACLoss takes a LowLevelSACLoss or HighLevelSACLoss, got {type(loss).__name__}")
        if loss.loss_function != "smooth_l1" or type(loss.value_estimator).__name__ != "TD0Estimator":
            raise ValueError("FastSACLoss reproduces the smooth-L1 critic loss with a TD(0) target only")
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
        self._manual = self._manual_parts() if hand_written_gradients else None
        self.hand_written_gradients = self._manual is not None

    def _manual_parts(self):
        """What the hand-written gradients need, or ``None`` where they do not apply (then
        autograd runs the same math): a tanh-normal actor (:class:`NormalHead`: a ReLU MLP
        and TensorDict's biased-softplus scale, whose floor is never hit)."""
        head = self.actor_net
        if self._bounds is None or not isinstance(head, NormalHead) or not is_relu_mlp(head.net):
            return None
        extract = head.extract
        mapping = getattr(extract, "scale_mapping", None)
        if type(extract) is not NormalParamExtractor or type(mapping) is not biased_softplus:
            return None
        if not mapping.min_val >= extract.scale_lb:  # else the clamp_min could cut the gradient
            return None
        layers = [(m.weight, m.bias) for m in head.net if isinstance(m, torch.nn.Linear)]
        if any(b is None for _, b in layers):
            return None
        actor_params = [t for wb in layers for t in wb]
        critic_params = [t for wb in self.online for t in wb]
        params = [*actor_params, *critic_params, self.loss.log_alpha]
        if {id(p) for p in params} != {id(p) for p in self.loss.parameters()}:
            return None  # the loss trains something these gradients would not cover
        return {"layers": layers, "bias": float(mapping.bias), "min": float(mapping.min_val),
                "params": params}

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

    def _critic_input(self, td: TensorDictBase, prefix: tuple, action: torch.Tensor | None = None) -> torch.Tensor:
        parts = self._get(td, prefix, self.critic_keys)
        if action is not None:
            parts[self.action_slot] = action
        return torch.cat(parts, -1)

    def _get(self, td: TensorDictBase, prefix: tuple, keys) -> list[torch.Tensor]:
        return [td.get(prefix + (k,) if isinstance(k, str) else prefix + tuple(k)) for k in keys]

    # --- the loss ----------------------------------------------------------------------------------
    def __call__(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        if self._manual is not None and torch.is_grad_enabled():
            loss_actor, loss_qvalue, loss_alpha = _HandWrittenGrads.apply(self, td, *self._manual["params"])
            return {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue, "loss_alpha": loss_alpha,
                    "alpha": self.loss._alpha}
        return self._autograd_losses(td)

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
                x_plus = self._critic_input(td, nxt, next_action)
                x_prev = self._critic_input(td, nxt, td.get(self.action_key))
                q = stacked_mlp(target_layers, torch.cat([x_plus, x_prev], 0)).min(0)[0]
                q_plus, q_prev = q.chunk(2, 0)
                beta = loss.target_switch_probability(q_plus, q_prev)
                next_value = (1 - beta) * q_prev + beta * (q_plus - alpha * next_log_prob)
            else:
                q = stacked_mlp(target_layers, self._critic_input(td, nxt, next_action))
                next_value = (q - alpha * next_log_prob).min(0)[0]
            not_terminated = (~td.get(self.terminated_key)).int()
            target = td.get(self.reward_key) + loss.value_estimator.gamma * not_terminated * next_value
            return target.squeeze(-1)

    def _autograd_losses(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        loss = self.loss
        alpha = loss._alpha
        online = self.online
        target = self._target(td, self._sample)

        pred = stacked_mlp(online, self._critic_input(td, ())).squeeze(-1)
        loss_qvalue = F.smooth_l1_loss(pred, target.expand_as(pred), reduction="none").sum(0).mean()

        action, log_prob = self._sample(self._get(td, (), self.actor_keys))
        detached = [(w.detach(), b.detach()) for w, b in online]
        q_new = stacked_mlp(detached, self._critic_input(td, (), action)).min(0)[0].squeeze(-1)
        loss_actor = (alpha * log_prob - q_new).mean()
        loss_alpha = (-loss.log_alpha * (log_prob.detach() + loss.target_entropy)).mean()
        return {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue, "loss_alpha": loss_alpha,
                "alpha": alpha}

    # --- the same losses with hand-written gradients ------------------------------------------
    def _actor_forward(self, next_inputs: list[torch.Tensor], inputs: list[torch.Tensor]):
        """pi's tanh-normal draws at s' and at s as in :meth:`_sample` (the same ops, so the
        same values, and the same two ``normal_`` draws in the reference's order), in one pass
        over the stacked batch. Returns (a', log pi(a'|s')), (a~, log pi(a~|s)) and what the
        gradient at s needs."""
        m = self._manual
        cat = lambda ts: ts[0] if len(ts) == 1 else torch.cat(ts, -1)  # noqa: E731
        first = cat(next_inputs)
        batch = first.shape[0]
        out, acts = relu_mlp_forward(m["layers"], torch.cat([first, cat(inputs)], 0))
        loc, pre = out.chunk(2, -1)
        pre = pre + m["bias"]
        scale = F.softplus(pre) + m["min"]  # NormalParamExtractor's biased softplus (its clamp never acts)
        noise = torch.empty(loc.shape, dtype=loc.dtype, device=loc.device)
        noise[:batch].normal_()
        noise[batch:].normal_()
        u = loc + noise * scale
        squashed = _safe_tanh(u)
        action, log_prob = self._action_and_log_prob(u, loc, scale, squashed)
        saved = ([h[batch:] for h in acts], pre[batch:], scale[batch:], noise[batch:], squashed[batch:])
        return (action[:batch], log_prob[:batch]), (action[batch:], log_prob[batch:]), saved

    def _actor_backward(self, saved, grad_action: torch.Tensor, grad_log_prob: torch.Tensor):
        """Gradients of pi's parameters given dL/d(action) [B, A] and dL/d(log_prob) (a scalar
        for every row). With u = loc + noise * scale and a = tanh(u):
        dL/dloc = dL/da (1 - a^2) + 2 dL/dlogp a (the Normal's two u - loc terms cancel, and
        d log|da/du| / du = -2 tanh u), and dL/dscale = dL/dloc noise - dL/dlogp / scale."""
        acts, pre, scale, noise, squashed = saved
        if self._bounds:
            grad_action = grad_action * self._bounds[1].to(grad_action.device, grad_action.dtype)
        grad_loc = grad_action * (1 - squashed.pow(2)) + (2 * grad_log_prob) * squashed
        grad_scale = grad_loc * noise - grad_log_prob / scale
        grad_pre = grad_scale * torch.sigmoid(pre)  # softplus' derivative
        return _mlp_backward(self._manual["layers"], acts, torch.cat([grad_loc, grad_pre], -1))

    def _losses_and_grads(self, td: TensorDictBase):
        """(loss_actor, loss_qvalue, loss_alpha) and the gradient of each with respect to the
        parameters it trains (in ``self._manual["params"]`` order), without autograd."""
        loss = self.loss
        alpha = loss._alpha
        online = self.online
        next_sample, (action, log_prob), saved = self._actor_forward(
            self._get(td, ("next",), self.actor_keys), self._get(td, (), self.actor_keys))
        target = self._target(td, lambda _: next_sample).unsqueeze(-1)

        # the online critics at (s, a) and (s, a~), one pass
        batch = action.shape[0]
        q, acts = relu_mlp_forward(online, torch.cat([self._critic_input(td, ()), self._critic_input(td, (), action)], 0))
        pred, q_new = q[:, :batch], q[:, batch:]

        # critic: sum over heads of the mean smooth-L1 (beta 1) error
        error = pred - target
        loss_qvalue = F.smooth_l1_loss(error, torch.zeros_like(error), reduction="none").sum(0).mean()
        critic_grads = _mlp_backward(online, [h[:, :batch] for h in acts], error.clamp(-1.0, 1.0) / batch)

        # actor: mean(alpha log pi - min_h Q_h(s, a~)), the critics' parameters held fixed
        acts = [h[:, batch:] for h in acts]
        q_min, head = q_new.min(0)
        loss_actor = (alpha * log_prob - q_min.squeeze(-1)).mean()
        start = sum(t.shape[-1] for t in self._get(td, (), self.critic_keys[: self.action_slot]))
        grad_action = _min_head_input_grad(online, acts, head.squeeze(-1), -1.0 / batch,
                                           slice(start, start + action.shape[-1]))
        actor_grads = self._actor_backward(saved, grad_action, alpha / batch)

        shifted = log_prob + loss.target_entropy
        loss_alpha = (-loss.log_alpha.detach() * shifted).mean()
        alpha_grad = -shifted.mean().reshape(loss.log_alpha.shape)
        return (loss_actor, loss_qvalue, loss_alpha), (actor_grads, critic_grads, [alpha_grad])


class _HandWrittenGrads(torch.autograd.Function):
    """FastSACLoss's losses as one autograd node: the forward computes the losses and their
    hand-written gradients, and the backward scales each loss's gradients by its incoming
    gradient (each parameter is trained by one loss only). So ``loss.backward()`` (of a sum,
    or of each loss in turn) and any optimiser work unchanged, without an autograd graph over
    the networks."""

    @staticmethod
    def forward(ctx, fast: FastSACLoss, td: TensorDictBase, *params: torch.Tensor):
        losses, grads = fast._losses_and_grads(td)
        ctx.grads, ctx.sizes = list(grads), [len(g) for g in grads]
        ctx.set_materialize_grads(False)
        return losses

    @staticmethod
    def backward(ctx, *grad_losses):
        out = [None, None]
        for i, grad_loss in enumerate(grad_losses):
            grads = ctx.grads[i]
            if grad_loss is None:
                out += [None] * ctx.sizes[i]
                continue
            if grads is None:  # handed out as .grad already, maybe changed since
                raise RuntimeError("each of FastSACLoss's losses can be backpropagated once; compute them again")
            ctx.grads[i] = None
            if grad_loss.numel() == 1 and grad_loss.item() == 1.0:  # loss.backward(): no copy
                out += grads
            else:
                out += torch._foreach_mul(grads, grad_loss)
        return tuple(out)


def _min_head_input_grad(layers, acts, head: torch.Tensor, scale: float, columns: slice) -> torch.Tensor:
    """d(scale * min_h Q_h(x)) / d x[:, columns] [B, len(columns)] for stacked one-output
    heads (``acts`` from :func:`~torchrl_has.modules._nets.relu_mlp_forward`): each row
    backpropagates through the head that gave its minimum only (``head`` [B], the first
    minimum, as ``min``'s backward), so a twin critic costs one head's backward, not two."""
    heads = layers[0][0].shape[0]
    grad_input = torch.empty(head.shape[0], columns.stop - columns.start,
                             dtype=acts[0].dtype, device=acts[0].device)
    for k in range(heads):
        rows = (head == k).nonzero().squeeze(-1)
        if rows.numel() == 0:
            continue
        grad = layers[-1][0][k].mul(scale).expand(rows.numel(), -1)  # d out / d last hidden
        for i in range(len(layers) - 1, 0, -1):
            h = acts[i][k].index_select(0, rows)
            if i < len(layers) - 1:
                grad = grad @ layers[i][0][k]
            grad = torch.ops.aten.threshold_backward(grad, h, 0)
        grad_input.index_copy_(0, rows, grad @ layers[0][0][k][:, columns])
    return grad_input


def _mlp_backward(layers, acts, grad: torch.Tensor) -> list[torch.Tensor]:
    """The weight and bias gradients, in ``layers`` order, of the MLP that
    :func:`~torchrl_has.modules._nets.relu_mlp_forward` ran, given ``grad`` = dL/d output."""
    pairs = []
    for i in range(len(layers) - 1, -1, -1):
        h = acts[i]
        pairs.append((grad.transpose(-1, -2) @ h, grad.sum(-2)))
        if i > 0:
            grad = torch.ops.aten.threshold_backward(grad @ layers[i][0], h, 0)  # ReLU's derivative
    return [t for pair in reversed(pairs) for t in pair]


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
