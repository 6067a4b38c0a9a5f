"""The advantage-based termination loss of option-critic / A2OC, for HAS-CO's termination network.

The option-critic termination gradient is -d beta'(s, o-)/d theta (Q(s, o-) - V(s) + xi):
terminate options that are worse than the average, with a margin xi (A2OC's deliberation
cost) that favours keeping options. As a loss to minimise:

    loss_termination = E_s[ beta'(s, o-) * stopgrad(Q(s, o-) - V(s) + xi) ]

with V(s) = sum_o pi_O(o|s) Q(s, o) from the online high-level critic (min over twin
heads), evaluated at decision states that have a previous option (not an episode's
first step).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_has import _keys
from torchrl_has.modules.termination import call_heads
from torchrl_has.objectives.high_level import DiscreteHighLevelSACLoss


class TerminationLoss(LossModule):
    """Trains beta'(s, o-) from the high-level critic's advantage of the previous option.

    Args:
        termination_network: beta'(s, o-).
        high_level_loss: the :class:`DiscreteHighLevelSACLoss` whose actor and online
            critics give Q and V (read without gradient).
        xi: the deliberation margin, >= 0.

    Only the termination network receives gradient.
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = _keys.OBSERVATION_NORM
        prev_option: NestedKey = _keys.PREV_OPTION
        is_init: NestedKey = _keys.IS_INIT

    default_keys = _AcceptedKeys

    def __init__(self, termination_network, high_level_loss: DiscreteHighLevelSACLoss, *, xi: float = 0.01):
        super().__init__()
        if xi < 0:
            raise ValueError(f"xi must be >= 0, got {xi}")
        self.termination_network = termination_network
        self.__dict__["high_level_loss"] = high_level_loss
        self.xi = float(xi)

    @property
    def in_keys(self):
        k = self.tensor_keys
        return [k.observation, k.prev_option, k.is_init]

    def advantage(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Q(s, o-) - V(s), shape [..., 1], without gradient."""
        hl = self.high_level_loss
        with torch.no_grad():
            td = tensordict.select(*hl.qvalue_network.in_keys, *hl.actor_network.in_keys, strict=False)
            with hl.actor_network_params.to_module(hl.actor_network, preserve_module_state=False):
                probs = hl.actor_network.get_dist(td.copy()).probs
            q = call_heads(hl.qvalue_network, hl.qvalue_network_params, td)
            q = q.get(hl.tensor_keys.action_value).min(0)[0]
            prev = tensordict.get(self.tensor_keys.prev_option).to(q.dtype)
            return (q * prev).sum(-1, keepdim=True) - (probs * q).sum(-1, keepdim=True)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        has_prev = ~tensordict.get(k.is_init).reshape(-1)
        beta = self.termination_network(
            tensordict.get(k.observation), tensordict.get(k.prev_option).float()
        ).reshape(-1)
        weight = (self.advantage(tensordict).reshape(-1) + self.xi).detach()
        denom = has_prev.sum().clamp_min(1)
        loss = (beta * weight * has_prev).sum() / denom
        return TensorDict(
            {"loss_termination": loss, "termination_beta": beta.detach().mean()},
            batch_size=[],
        )
