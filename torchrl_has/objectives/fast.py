"""A fast path for the two HAS SAC losses: the same math on plain tensors.

TorchRL's ``SACLoss`` spends most of an update on this CPU in TensorDict bookkeeping
(profiled on this CPU: its forward pass took about twice as long as its backward).
:class:`FastSACLoss` computes exactly what ``loss(tensordict)`` computes for
:class:`~torchrl_has.objectives.LowLevelSACLoss` and
:class:`~torchrl_has.objectives.HighLevelSACLoss`, reading the loss's own parameters (so
its optimiser, target updater and checkpoints are unchanged):

- the twin critics run as one batched matmul per layer over their stacked parameters;
- the actor's network is called on tensors, and its distribution is TorchRL's own class
  (same sampling, same random draws in the same order, same log-probabilities);
- the target: TD(0) with SAC's V(s') (low level) or the Eq. 6 V(s') (high level), where
  Q(s', o+) and Q(s', o_t) share one pass.

``tests/test_fast_loss.py`` checks that the losses and every gradient equal the reference
path's on the same batch and seed.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torchrl.objectives.sac import compute_rsample_log_prob

from torchrl_has.objectives.high_level import HighLevelSACLoss
from torchrl_has.objectives.low_level import LowLevelSACLoss
from torchrl_has.modules.termination import switch_probability


class FastSACLoss:
    """``loss(tensordict)`` of a low- or high-level HAS SAC loss, without TensorDict overhead.

    Args:
        loss: a :class:`LowLevelSACLoss` or :class:`HighLevelSACLoss` built on this
            library's networks (``make_intra_option_policy`` / ``make_option_policy``
            actors, ``make_critic`` twin critics), with smooth-L1 critic loss and TD(0).

    Returns (when called): a dict with ``loss_actor``, ``loss_qvalue``, ``loss_alpha`` and
    ``alpha``, as the loss's own output.
    """

    def __init__(self, loss: LowLevelSACLoss | HighLevelSACLoss) -> None:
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

    # --- the networks on tensors -------------------------------------------------------------
    def _sample(self, inputs: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        loc, scale = self.actor_net(*inputs)
        return compute_rsample_log_prob(self.dist_class(loc, scale, **self.dist_kwargs))

    @staticmethod
    def _layers(params) -> list[tuple[torch.Tensor, torch.Tensor]]:
        flat = params.flatten_keys(".")
        names = sorted({k.rsplit(".", 1)[0] for k in flat.keys()}, key=lambda n: int(n.rsplit(".", 1)[-1]))
        return [(flat.get(f"{n}.weight"), flat.get(f"{n}.bias")) for n in names]

    @staticmethod
    def _critic(layers, x: torch.Tensor) -> torch.Tensor:
        """Every head on ``x`` ([B, in] or [heads, B, in]) -> [heads, B, 1]."""
        heads = layers[0][0].shape[0]
        if x.dim() == 2:
            x = x.expand(heads, *x.shape)
        for i, (w, b) in enumerate(layers):
            x = torch.baddbmm(b.unsqueeze(-2), x, w.transpose(-1, -2))
            if i < len(layers) - 1:
                x = F.relu(x)
        return x

    def _critic_input(self, td: TensorDictBase, prefix: tuple, action: torch.Tensor | None = None) -> torch.Tensor:
        parts = self._get(td, prefix, self.critic_keys)
        if action is not None:
            parts[self.action_slot] = action
        return torch.cat(parts, -1)

    def _get(self, td: TensorDictBase, prefix: tuple, keys) -> list[torch.Tensor]:
        return [td.get(prefix + (k,) if isinstance(k, str) else prefix + tuple(k)) for k in keys]

    # --- the loss ----------------------------------------------------------------------------------
    def __call__(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        loss = self.loss
        alpha = loss._alpha
        online = self._layers(loss.qvalue_network_params)
        nxt = ("next",)
        with torch.no_grad():
            target_layers = self._layers(loss.target_qvalue_network_params)
            next_action, next_log_prob = self._sample(self._get(td, nxt, self.actor_keys))
            next_log_prob = next_log_prob.unsqueeze(-1)
            if self.high:
                # Eq. 6: Q'(s', o+) and Q'(s', o_t), one pass
                x_plus = self._critic_input(td, nxt, next_action)
                x_prev = self._critic_input(td, nxt, td.get(self.action_key))
                q = self._critic(target_layers, torch.cat([x_plus, x_prev], 0)).min(0)[0]
                q_plus, q_prev = q.chunk(2, 0)
                beta = switch_probability(q_plus, q_prev, loss.temperature)
                next_value = (1 - beta) * q_prev + beta * (q_plus - alpha * next_log_prob)
            else:
                q = self._critic(target_layers, self._critic_input(td, nxt, next_action))
                next_value = (q - alpha * next_log_prob).min(0)[0]
            not_terminated = (~td.get(self.terminated_key)).int()
            target = td.get(self.reward_key) + loss.value_estimator.gamma * not_terminated * next_value
            target = target.squeeze(-1)

        pred = self._critic(online, self._critic_input(td, ())).squeeze(-1)
        loss_qvalue = F.smooth_l1_loss(pred, target.expand_as(pred), reduction="none").sum(0).mean()

        action, log_prob = self._sample(self._get(td, (), self.actor_keys))
        detached = [(w.detach(), b.detach()) for w, b in online]
        q_new = self._critic(detached, self._critic_input(td, (), action)).min(0)[0].squeeze(-1)
        loss_actor = (alpha * log_prob - q_new).mean()
        loss_alpha = (-loss.log_alpha * (log_prob.detach() + loss.target_entropy)).mean()
        return {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue, "loss_alpha": loss_alpha,
                "alpha": alpha}
