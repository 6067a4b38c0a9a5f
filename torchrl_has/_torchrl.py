"""The TorchRL internals the library reads, in one place.

TorchRL 0.15 has no public API for these; a new TorchRL version is checked here first.
(A ``GymEnv``'s gymnasium env is public: its attributes, ``unwrapped`` among them, are
forwarded by the wrapper.)
"""

from __future__ import annotations

from tensordict import TensorDictBase


def collector_carrier(collector) -> TensorDictBase:
    """The single-process ``Collector``'s current env step (the next policy input), which
    its ``state_dict`` leaves out: ``Collector._carrier`` (TorchRL 0.15)."""
    return collector._carrier


def serial_envs(env) -> list:
    """The sub-envs of a started ``SerialEnv``: ``SerialEnv._envs`` (TorchRL 0.15)."""
    return list(env._envs)


def ppo_clip_bounds(loss) -> tuple:
    """The (low, high) bounds a ``ClipPPOLoss`` clamps its log-ratio with, the ones its
    ``clip_fraction`` counts: ``ClipPPOLoss._clip_bounds`` (TorchRL 0.15)."""
    return loss._clip_bounds
