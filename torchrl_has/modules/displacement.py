"""Anchored skills: the state's displacement since the active option started.

With the discriminator input ``"displacement"`` an option is recognised from
s_{t+1} - s_start, where s_start is the state at the option's first step (its *origin*),
instead of from the one-step motion s_{t+1} - s_t. A skill is then "end up this far from
where the option began": once there, the reward is earned by staying, so keeping an
option holds the place it leads to, and keeping it is what the adaptive switch of HAS can
choose. A one-step-motion skill goes on moving for as long as it is kept.

The origin is part of the option state, so the env carries it: the
:class:`~torchrl_has.transforms.OptionScheduler` (with ``origin_key``) writes
``"option_origin"``, the origin of the option active *before* this step, as it writes
``"prev_option"``. The option active at step t started at t when the termination switched
(the option differs from o-, or the episode begins), so

    origin_t = s_t if the option starts at t else option_origin_t
    displacement_t = s_t - origin_t                    (0 on an option's first step)

:class:`OptionDisplacement` computes it for the acting policy (after the termination,
before the intra-option policy, which reads it so that its reward stays Markov) and for
sampled low-level transitions, whose next state carries the same option:
displacement' = s_{t+1} - origin_t.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_has import _keys


def option_starts(option: torch.Tensor, prev_option: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
    """Whether the active option starts at this step: ``[..., 1]`` bool.

    The same rule as the scheduler's option length: the option differs from o-, or the
    episode's first step.
    """
    changed = (option != prev_option.to(option.dtype)).any(-1, keepdim=True)
    return is_init.reshape(changed.shape) | changed


def active_origin(
    state: torch.Tensor,
    carried_origin: torch.Tensor,
    option: torch.Tensor,
    prev_option: torch.Tensor,
    is_init: torch.Tensor,
) -> torch.Tensor:
    """s_start of the option active at this step (this step's state where it starts)."""
    return torch.where(option_starts(option, prev_option, is_init), state, carried_origin.to(state.dtype))


class OptionDisplacement(TensorDictModuleBase):
    """Writes ``"option_displacement"`` = s_t - s_start of the active option.

    Where the tensordict holds ``("next", state)`` (a transition), it writes
    ``("next", "option_displacement")`` = s_{t+1} - s_start too: the next step of the same
    option, where the low level bootstraps.

    Keys are renamed with :meth:`set_keys` (``state``, ``origin``, ``option``,
    ``prev_option``, ``is_init``, ``displacement``).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({
        ...     "state": torch.tensor([[1.0, 2.0], [1.0, 2.0]]),
        ...     "option_origin": torch.tensor([[0.5, 0.5], [0.5, 0.5]]),
        ...     "option": torch.tensor([[0.1], [0.2]]), "prev_option": torch.tensor([[0.1], [0.3]]),
        ...     "is_init": torch.zeros(2, 1, dtype=torch.bool)}, [2])
        >>> OptionDisplacement()(td)["option_displacement"].tolist()  # kept, then a new option
        [[0.5, 1.5], [0.0, 0.0]]
    """

    @dataclass
    class _AcceptedKeys:
        state: NestedKey = _keys.STATE
        origin: NestedKey = _keys.OPTION_ORIGIN
        option: NestedKey = _keys.OPTION
        prev_option: NestedKey = _keys.PREV_OPTION
        is_init: NestedKey = _keys.IS_INIT
        displacement: NestedKey = _keys.OPTION_DISPLACEMENT

    def __init__(self) -> None:
        super().__init__()
        self.tensor_keys = self._AcceptedKeys()
        self._set_io_keys()

    def _set_io_keys(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.state, k.origin, k.option, k.prev_option, k.is_init]
        self.out_keys = [k.displacement]

    def set_keys(self, **kwargs: NestedKey) -> OptionDisplacement:
        """Renames tensordict keys, e.g. ``set_keys(state="obs")``."""
        _keys.rename(self.tensor_keys, "OptionDisplacement", **kwargs)
        self._set_io_keys()
        return self

    def origin(self, tensordict: TensorDictBase) -> torch.Tensor:
        """s_start of each row's active option."""
        values = [tensordict.get(key, None) for key in self.in_keys]
        missing = [key for key, value in zip(self.in_keys, values) if value is None]
        if missing:
            raise KeyError(
                f"OptionDisplacement needs keys {missing} in the tensordict (the scheduler "
                "carries the origin when built with origin_key: OptionScheduler(..., "
                "origin_key='state'))"
            )
        return active_origin(*values)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        origin = self.origin(tensordict)
        tensordict.set(k.displacement, tensordict.get(k.state) - origin)
        nxt = tensordict.get("next", None)
        if nxt is not None:
            next_state = nxt.get(k.state, None)
            if next_state is not None:
                nxt.set(k.displacement, next_state - origin)
        return tensordict
