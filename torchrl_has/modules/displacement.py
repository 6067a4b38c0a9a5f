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
sampled transitions, whose next state carries the same option:
displacement' = s' - origin_t.

The value of keeping an option depends on how far it has gone, so the high-level critic
reads the displacement too: Q(s, o, d), with d = 0 for a fresh option. At a decision the
termination compares Q(s, o+, 0) with Q(s, o-, s - option_origin), the displacement o-
has if it is kept: ``OptionDisplacement(of="previous")`` writes that, before the
termination.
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
    ``("next", "option_displacement")`` = s' - s_start too: the next state of the same
    option, where the low level bootstraps (and, on a high-level transition, how far the
    kept option has gone at the next decision).

    Args:
        of: ``"active"`` (default): the displacement of the option active at this step
            (after the termination); ``"previous"``: ``"prev_option_displacement"`` =
            s_t - ``option_origin``, how far o- has gone were it kept (before the
            termination, which evaluates keeping it).

    Keys are renamed with :meth:`set_keys` (``state``, ``origin``, ``option``,
    ``prev_option``, ``is_init``, ``displacement``, ``prev_displacement``).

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
        prev_displacement: NestedKey = _keys.PREV_OPTION_DISPLACEMENT

    def __init__(self, of: str = "active") -> None:
        super().__init__()
        if of not in ("active", "previous"):
            raise ValueError(f"of must be 'active' or 'previous', got {of!r}")
        self.of = of
        self.tensor_keys = self._AcceptedKeys()
        self._set_io_keys()

    def _set_io_keys(self) -> None:
        k = self.tensor_keys
        if self.of == "previous":
            self.in_keys = [k.state, k.origin]
            self.out_keys = [k.prev_displacement]
        else:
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
        if self.of == "previous":
            return values[1].to(values[0].dtype)
        return active_origin(*values)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        origin = self.origin(tensordict)
        out = self.out_keys[0]
        tensordict.set(out, tensordict.get(k.state) - origin)
        nxt = tensordict.get("next", None)
        if nxt is None:
            return tensordict
        next_state = nxt.get(k.state, None)
        if next_state is None:
            return tensordict
        if self.of == "active":
            nxt.set(out, next_state - origin)
        elif k.origin in nxt.keys(True):
            # o- at the next step is this step's option, with the origin the env carried
            nxt.set(out, next_state - nxt.get(k.origin).to(next_state.dtype))
        return tensordict
