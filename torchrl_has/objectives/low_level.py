"""Low-level SAC for the intra-option policy pi_o(a|s,o), on the intrinsic reward of Eq. 3.

This is TorchRL's ``SACLoss`` itself, with keys that point it at the low-level data: the
reward is ``("next", "intrinsic_reward")`` (written by
:class:`~torchrl_has.modules.IntrinsicReward` when the batch is sampled) and bootstrapping
stops at ``("next", "option_end")``: where the next step carries another option, or the
episode terminated (the option's return is its own). Time-limit truncation still
bootstraps. :class:`~torchrl_has.data.TransitionBuilder` writes ``option_end`` and copies
the option into ``"next"`` so the actor and critic see (s', o_t) at the next state.
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.utils import NestedKey
from torchrl.objectives import SACLoss

from torchrl_has import _keys


class LowLevelSACLoss(SACLoss):
    """``SACLoss`` with the low-level defaults ``reward="intrinsic_reward"``, ``terminated="option_end"``.

    Example:
        >>> import torch
        >>> from torchrl.data import Bounded
        >>> from torchrl_has.modules import make_intra_option_policy, make_critic
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> actor = make_intra_option_policy(4, 3, spec)
        >>> critic = make_critic(4, 2, extra_keys=["option"], extra_dim=3)
        >>> loss = LowLevelSACLoss(actor, critic, action_spec=spec)
        >>> loss.tensor_keys.reward, loss.tensor_keys.terminated
        ('intrinsic_reward', 'option_end')
    """

    @dataclass
    class _AcceptedKeys(SACLoss._AcceptedKeys):
        reward: NestedKey = _keys.INTRINSIC_REWARD
        terminated: NestedKey = _keys.OPTION_END

    default_keys = _AcceptedKeys

    def __init__(self, actor_network, qvalue_network, **kwargs):
        kwargs.setdefault("delay_qvalue", True)
        super().__init__(actor_network, qvalue_network, **kwargs)
