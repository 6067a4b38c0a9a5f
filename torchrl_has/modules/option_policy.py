"""The option policy pi_O(o+|s): proposes an option at every decision step (paper Sec. 3.1).

Continuous options live in [-1, 1]^n (a tanh-squashed Gaussian, as SAC's actor); the
discrete variant (HAS-CO, one-hot over N options) is a categorical policy. Both write the
estimated option o+ to ``"option_estimate"``; which option is activated is decided by
the termination module that follows it in the acting policy.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, OneHot
from torchrl.modules import OneHotCategorical, ProbabilisticActor, TanhNormal

from torchrl_has import _keys
from torchrl_has.modules._nets import NormalHead, check_positive_int, mlp


class _FloatOneHotCategorical(OneHotCategorical):
    """TorchRL's ``OneHotCategorical`` with one-hot samples in the logits' float dtype.

    TorchRL's samples (and mode) are int64, while the option spec, and every option
    tensor downstream, is float32.
    """

    def sample(self, *args, **kwargs) -> torch.Tensor:
        return super().sample(*args, **kwargs).to(self.logits.dtype)

    @property
    def mode(self) -> torch.Tensor:
        return super().mode.to(self.logits.dtype)


def option_spec(option_dim: int, discrete: bool = False) -> Bounded | OneHot:
    """Spec of an option: a box [-1, 1]^n, or a one-hot vector over n options."""
    check_positive_int("option_dim", option_dim)
    if discrete:
        return OneHot(option_dim, dtype=torch.float32)
    return Bounded(-1.0, 1.0, shape=(option_dim,))


def make_option_policy(
    obs_dim: int,
    option_dim: int,
    *,
    discrete: bool = False,
    hidden: Sequence[int] = (256, 256),
    in_key: NestedKey = _keys.OBSERVATION_NORM,
    out_key: NestedKey = _keys.OPTION_ESTIMATE,
) -> ProbabilisticActor:
    """Builds pi_O as a TorchRL ``ProbabilisticActor``.

    Args:
        obs_dim: size of the observation the policy reads.
        option_dim: option dimension n (continuous), or number of options N (discrete).
        discrete: one-hot options over ``option_dim`` values (HAS-CO) instead of [-1,1]^n.
        hidden: hidden layer sizes.
        in_key: observation key read.
        out_key: where the estimated option o+ is written; its log-probability goes to
            ``<out_key>_log_prob``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> pi = make_option_policy(obs_dim=4, option_dim=3)
        >>> td = pi(TensorDict({"observation_norm": torch.randn(5, 4)}, [5]))
        >>> td["option_estimate"].shape, bool(td["option_estimate"].abs().max() <= 1)
        (torch.Size([5, 3]), True)
    """
    check_positive_int("obs_dim", obs_dim)
    check_positive_int("option_dim", option_dim)
    if discrete:
        net = mlp(obs_dim, option_dim, hidden)
        module = TensorDictModule(net, in_keys=[in_key], out_keys=["logits"])
        dist_class, dist_kwargs = _FloatOneHotCategorical, {}
        dist_keys = ["logits"]
    else:
        net = NormalHead(obs_dim, option_dim, hidden)
        module = TensorDictModule(net, in_keys=[in_key], out_keys=["loc", "scale"])
        dist_class = TanhNormal
        dist_kwargs = {"low": -1.0, "high": 1.0}
        dist_keys = ["loc", "scale"]
    return ProbabilisticActor(
        module,
        in_keys=dist_keys,
        out_keys=[out_key],
        spec=option_spec(option_dim, discrete),
        distribution_class=dist_class,
        distribution_kwargs=dist_kwargs,
        return_log_prob=True,
        log_prob_key=_log_prob_key(out_key),
    )


def _log_prob_key(key: NestedKey) -> NestedKey:
    if isinstance(key, tuple):
        return (*key[:-1], key[-1] + "_log_prob")
    return key + "_log_prob"


class DecisionGate(TensorDictModuleBase):
    """Runs the option policy only at steps where some row makes a scheduling decision.

    Between decisions the termination keeps o- whatever pi_O proposes, so sampling pi_O
    there (2 steps in 3 with k = 3) only costs time. When no row of the batch is a
    decision (or an episode's first step), the wrapped module is not run and its outputs
    are written as placeholders: the option estimate is a copy of ``prev_option``, every
    other output (log-probability, distribution parameters) is zeros. No learner reads
    them: the transitions take the activated option, and at a decision the policy runs.
    When any row decides, the whole batch goes through the policy.

    Args:
        module: the option policy (``make_option_policy``).
        estimate_key: the module's option output.
        prev_option_key, is_decision_key, is_init_key: the scheduler's and
            ``InitTracker``'s keys.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> gate = DecisionGate(make_option_policy(4, 3, in_key="observation"))
        >>> def step(decision):
        ...     return TensorDict({"observation": torch.randn(2, 4), "prev_option": torch.zeros(2, 3),
        ...                        "is_decision": torch.full((2, 1), decision),
        ...                        "is_init": torch.zeros(2, 1, dtype=torch.bool)}, [2])
        >>> _ = gate(step(True))  # a decision: pi_O runs
        >>> gate(step(False))["option_estimate"].abs().sum().item()  # none: prev_option, pi_O not run
        0.0
    """

    def __init__(
        self,
        module: TensorDictModuleBase,
        *,
        estimate_key: NestedKey = _keys.OPTION_ESTIMATE,
        prev_option_key: NestedKey = _keys.PREV_OPTION,
        is_decision_key: NestedKey = _keys.IS_DECISION,
        is_init_key: NestedKey = _keys.IS_INIT,
    ) -> None:
        super().__init__()
        if estimate_key not in module.out_keys:
            raise ValueError(f"the gated module does not write {estimate_key!r} (its out_keys: {module.out_keys})")
        self.module = module
        self.estimate_key = estimate_key
        self.prev_option_key = prev_option_key
        self.is_decision_key = is_decision_key
        self.is_init_key = is_init_key
        self.in_keys = list(dict.fromkeys([*module.in_keys, prev_option_key, is_decision_key, is_init_key]))
        self.out_keys = list(module.out_keys)
        self._outputs: dict | None = None  # trailing shape and dtype of each output, from a real call

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        is_decision = tensordict.get(self.is_decision_key, None)
        is_init = tensordict.get(self.is_init_key, None)
        if self._outputs is None or is_decision is None or is_init is None or is_decision.any() or is_init.any():
            out = self.module(tensordict)
            if self._outputs is None:
                n = out.batch_dims
                self._outputs = {key: (out.get(key).shape[n:], out.get(key).dtype) for key in self.out_keys}
            return out
        batch = tensordict.batch_size
        prev = tensordict.get(self.prev_option_key)
        for key, (shape, dtype) in self._outputs.items():
            if key == self.estimate_key:
                value = prev.to(dtype, copy=True)
            else:
                value = torch.zeros((*batch, *shape), dtype=dtype, device=prev.device)
            tensordict.set(key, value)
        return tensordict
