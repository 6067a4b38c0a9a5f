"""The intra-option policy pi_o(a|s,o) and the critics of both levels (paper Sec. 3.1).

The intra-option policy acts on the extended state (s, o): SAC's tanh-Gaussian actor over
the concatenation of the standardised observation and the activated option. The critics
are TorchRL ``ValueOperator``s over (s, x): x is the action for the low level, the option
for the high level.
"""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.nn import TensorDictModule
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
