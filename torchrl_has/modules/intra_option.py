"""The intra-option policy pi_o(a|s,o) and the critics of both levels (paper Sec. 3.1).

The intra-option policy acts on the extended state (s, o): SAC's tanh-Gaussian actor over
the concatenation of the standardised observation and the activated option
(:class:`FixedSkill` is a non-learned one, the option as the action's command). The critics
are TorchRL ``ValueOperator``s over (s, x): x is the action for the low level, the option
for the high level.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from torchrl_has import _keys
from torchrl_has.modules._nets import NormalHead, check_positive_int


def make_intra_option_policy(
    obs_dim: int,
    option_dim: int,
    action_spec: Bounded,
    *,
    hidden: Sequence[int] = (256, 256),
    obs_key: NestedKey = _keys.OBSERVATION_NORM,
    option_key: NestedKey = _keys.OPTION,
    action_key: NestedKey = _keys.ACTION,
    extra_keys: Sequence[NestedKey] = (),
    extra_dim: int = 0,
) -> ProbabilisticActor:
    """Builds pi_o(a|s,o) as a ``ProbabilisticActor`` reading ``obs_key`` and ``option_key``
    (and ``extra_keys``, of total size ``extra_dim``, concatenated after them: anchored
    skills read the displacement since the option's start).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> pi = make_intra_option_policy(4, 3, Bounded(-1.0, 1.0, shape=(2,)))
        >>> td = TensorDict({"observation_norm": torch.randn(5, 4), "option": torch.rand(5, 3)}, [5])
        >>> pi(td)["action"].shape
        torch.Size([5, 2])
    """
    check_positive_int("obs_dim", obs_dim)
    check_positive_int("option_dim", option_dim)
    act_dim = action_spec.shape[-1]
    net = NormalHead(obs_dim + option_dim + extra_dim, act_dim, hidden)
    module = TensorDictModule(net, in_keys=[obs_key, option_key, *extra_keys], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={
            "low": action_spec.space.low,
            "high": action_spec.space.high,
        },
        return_log_prob=True,
    )


def make_critic(
    obs_dim: int,
    input_dim: int,
    *,
    hidden: Sequence[int] = (256, 256),
    obs_key: NestedKey = _keys.OBSERVATION_NORM,
    input_key: NestedKey = _keys.ACTION,
    extra_keys: Sequence[NestedKey] = (),
    extra_dim: int = 0,
) -> ValueOperator:
    """Q(s, x) as a ``ValueOperator`` writing ``"state_action_value"``.

    Args:
        obs_dim: observation size.
        input_dim: size of x (the action for the low level, the option for the high level).
        hidden: hidden layer sizes.
        obs_key: observation key.
        input_key: key of x.
        extra_keys: further inputs concatenated after x (the low level's option).
        extra_dim: their total size.
    """
    check_positive_int("obs_dim", obs_dim)
    check_positive_int("input_dim", input_dim)
    net = MLP(
        in_features=obs_dim + input_dim + extra_dim,
        out_features=1,
        num_cells=list(hidden),
        activation_class=nn.ReLU,
    )
    # out_keys given explicitly: ValueOperator writes "state_value" unless an in_key is
    # literally "action", and SACLoss needs "state_action_value".
    return ValueOperator(
        net,
        in_keys=[obs_key, input_key, *extra_keys],
        out_keys=["state_action_value"],
    )


def make_discrete_critic(
    obs_dim: int,
    num_options: int,
    *,
    hidden: Sequence[int] = (256, 256),
    obs_key: NestedKey = _keys.OBSERVATION_NORM,
) -> TensorDictModule:
    """Q(s, .) over N discrete options, writing ``"action_value"`` (TorchRL's DiscreteSACLoss)."""
    check_positive_int("num_options", num_options)
    net = MLP(
        in_features=obs_dim,
        out_features=num_options,
        num_cells=list(hidden),
        activation_class=nn.ReLU,
    )
    return TensorDictModule(net, in_keys=[obs_key], out_keys=["action_value"])


class FixedSkill(TensorDictModuleBase):
    """A fixed, non-learned intra-option policy: the option is the action's command.

    a[:n] = c + h * o and a[n:] = c (the box's centre), for the box of centre c and
    half-width h: on Fetch with n = 3 the option is the gripper's displacement per step
    (the finger command stays at the centre). Kept for k steps, an option then acts as
    flat SAC's action repeated, so HAS over fixed skills measures the scheduler and the
    high level without the layer of learned skills (``low_level_skills="fixed"``).

    Args:
        option_dim: n, at most the action's size.
        action_spec: the action box (one env's; the agent passes its scaled box).
        option_key, action_key: where the option is read and the action written.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> skill = FixedSkill(2, Bounded(-0.5, 0.5, shape=(3,)))
        >>> skill(TensorDict({"option": torch.tensor([[1.0, -0.5]])}, [1]))["action"]
        tensor([[ 0.5000, -0.2500,  0.0000]])
    """

    def __init__(
        self,
        option_dim: int,
        action_spec: Bounded,
        *,
        option_key: NestedKey = _keys.OPTION,
        action_key: NestedKey = _keys.ACTION,
    ) -> None:
        super().__init__()
        check_positive_int("option_dim", option_dim)
        act_dim = action_spec.shape[-1]
        if option_dim > act_dim:
            raise ValueError(
                f"fixed skills map the option onto the action: option_dim ({option_dim}) must "
                f"be at most the action's size ({act_dim})"
            )
        low, high = action_spec.space.low.reshape(-1, act_dim)[0], action_spec.space.high.reshape(-1, act_dim)[0]
        half = torch.zeros(act_dim, dtype=low.dtype)
        half[:option_dim] = (high - low)[:option_dim] / 2
        self.register_buffer("centre", (high + low) / 2)
        self.register_buffer("half_width", half)
        self.option_dim = option_dim
        self.in_keys, self.out_keys = [option_key], [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        option = tensordict.get(self.in_keys[0]).clamp(-1.0, 1.0)
        shape = (*option.shape[:-1], self.half_width.shape[0] - self.option_dim)
        padded = torch.cat([option, option.new_zeros(shape)], -1)
        tensordict.set(self.out_keys[0], self.centre + self.half_width * padded)
        return tensordict
