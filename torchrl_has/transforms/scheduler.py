"""The HAS scheduler as a TorchRL transform: per-env option state carried by the env.

One env step of HAS (paper Fig. 2): at a decision step (every k-th step of an episode) the
acting policy may switch the activated option; in between it keeps it. This transform
keeps the bookkeeping that makes that possible, in the tensordict (never on ``self``), so
batched envs, partial resets and ``ParallelEnv`` workers each carry their own:

=========================  ==========================================================
``prev_option``            o-, the option active before this step (zeros at reset)
``steps_since_decision``   env steps since the last decision step, in [0, k)
``is_decision``            a scheduling decision happens at this step
``segment_reward``         env reward summed since the last decision; in ``"next"`` it
                           includes this step's reward, so at the step that ends a
                           segment it is the high-level reward R_t of Eq. 2
``option_length``          length of the current uninterrupted run of the option
                           (0 at reset, 1 on the step an option starts)
``option_origin``          with ``origin_key``: the state (under ``origin_key``) at the
                           first step of o-, the option active before this step; the
                           state itself at reset (anchored skills,
                           :mod:`torchrl_has.modules.displacement`)
=========================  ==========================================================

The activated option ``"option"`` is declared as part of the action spec: the acting
policy (option policy -> termination -> intra-option policy) writes it together with the
env action, and a random policy samples it, which is what ``check_env_specs`` needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite, OneHot, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_has import _keys
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.modules.option_policy import option_spec


class OptionScheduler(Transform):
    """Carries the HAS option state across env steps.

    Args:
        option_dim: option dimension n (or N options when ``discrete``); >= 1.
        k: intra-option step, a decision every k env steps; >= 1 (k = 1 decides every step).
        discrete: options are one-hot vectors over ``option_dim`` values (HAS-CO).
        origin_key: an observation key (e.g. ``"state"``): also carry ``"option_origin"``,
            its value where the previous option started (``None``: not carried).

    Keys are renamed with :meth:`set_keys` (``option``, ``prev_option``,
    ``steps_since_decision``, ``is_decision``, ``segment_reward``, ``option_length``,
    ``option_origin``, ``reward``).

    Example:
        >>> from torchrl_has.envs import make_env
        >>> env = make_env("PointMass")
        >>> env.append_transform(OptionScheduler(option_dim=3, k=3))
        >>> td = env.rollout(4)
        >>> td["is_decision"].squeeze(-1).tolist()
        [True, False, False, True]
    """

    @dataclass
    class _AcceptedKeys:
        option: NestedKey = _keys.OPTION
        prev_option: NestedKey = _keys.PREV_OPTION
        steps_since_decision: NestedKey = _keys.STEPS_SINCE_DECISION
        is_decision: NestedKey = _keys.IS_DECISION
        segment_reward: NestedKey = _keys.SEGMENT_REWARD
        option_length: NestedKey = _keys.OPTION_LENGTH
        option_origin: NestedKey = _keys.OPTION_ORIGIN
        reward: NestedKey = _keys.REWARD
        reset: NestedKey = "_reset"

    def __init__(
        self, option_dim: int, k: int = 3, *, discrete: bool = False, origin_key: NestedKey | None = None
    ) -> None:
        self.option_dim = check_positive_int("option_dim", option_dim)
        self.k = check_positive_int("k", k)
        self.discrete = discrete
        self.origin_key = origin_key
        self.tensor_keys = self._AcceptedKeys()
        super().__init__(in_keys=[], out_keys=self._state_keys())

    def _state_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        out = [
            keys.prev_option,
            keys.steps_since_decision,
            keys.is_decision,
            keys.segment_reward,
            keys.option_length,
        ]
        if self.origin_key is not None:
            out.append(keys.option_origin)
        return out

    def set_keys(self, **kwargs: NestedKey) -> OptionScheduler:
        """Renames tensordict keys, e.g. ``set_keys(option="my_option")``."""
        _keys.rename(self.tensor_keys, "OptionScheduler", **kwargs)
        self.out_keys = self._state_keys()
        return self

    # --- state at reset -------------------------------------------------------------------
    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        keys = self.tensor_keys
        batch = tensordict_reset.batch_size
        device = tensordict_reset.device
        reset = None if tensordict is None else tensordict.get(keys.reset, None)
        fresh = {
            keys.prev_option: torch.zeros(*batch, self.option_dim, device=device),
            keys.steps_since_decision: torch.zeros(*batch, 1, dtype=torch.long, device=device),
            keys.is_decision: torch.ones(*batch, 1, dtype=torch.bool, device=device),
            keys.segment_reward: torch.zeros(*batch, 1, device=device),
            keys.option_length: torch.zeros(*batch, 1, dtype=torch.long, device=device),
        }
        if self.origin_key is not None:
            fresh[keys.option_origin] = tensordict_reset.get(self.origin_key).clone()
        for key, value in fresh.items():
            old = None if tensordict is None or reset is None else tensordict.get(key, None)
            if old is not None:
                # partial reset: only the envs flagged in _reset start afresh
                mask = reset.reshape(*batch, *([1] * (value.ndim - len(batch))))
                value = torch.where(mask, value, old)
            tensordict_reset.set(key, value)
        return tensordict_reset

    # --- one env step ------------------------------------------------------------------------
    def _step(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
    ) -> TensorDictBase:
        keys = self.tensor_keys
        option = tensordict.get(keys.option, None)
        if option is None:
            raise KeyError(
                f"OptionScheduler needs the activated option under {keys.option!r} in the "
                "step input: put the HAS termination module (or another module writing it) "
                "in the acting policy"
            )
        prev_option = tensordict.get(keys.prev_option)
        steps = tensordict.get(keys.steps_since_decision)
        is_decision = tensordict.get(keys.is_decision)
        segment_reward = tensordict.get(keys.segment_reward)
        length = tensordict.get(keys.option_length)
        reward = next_tensordict.get(keys.reward)

        # Few ops on purpose: on tensors this small each costs its dispatch (10-20 us here)
        if option.dtype != prev_option.dtype:
            option = option.to(prev_option.dtype)
        if reward.dtype != segment_reward.dtype:
            reward = reward.to(segment_reward.dtype)
        next_steps = steps.add(1).remainder_(self.k)
        changed = (option != prev_option).any(-1, keepdim=True)
        next_tensordict.set(keys.prev_option, option)
        next_tensordict.set(keys.steps_since_decision, next_steps)
        next_tensordict.set(keys.is_decision, next_steps == 0)
        next_tensordict.set(keys.segment_reward, segment_reward.masked_fill(is_decision, 0.0).add_(reward))
        # an option starts (length 1) where it changed; after a reset length is 0, and
        # 0 + 1 is that start's 1 whether or not the option differs from the zeros
        next_tensordict.set(keys.option_length, length.add(1).masked_fill_(changed, 1))
        if self.origin_key is not None:
            # the option run starts where the length restarts: changed, or after a reset
            starts = changed | (length == 0)
            state = tensordict.get(self.origin_key)
            origin = tensordict.get(keys.option_origin)
            next_tensordict.set(keys.option_origin, torch.where(starts, state, origin.to(state.dtype)))
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    # --- specs ----------------------------------------------------------------------------------
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        keys = self.tensor_keys
        shape = observation_spec.shape
        device = observation_spec.device
        observation_spec[keys.prev_option] = Unbounded(
            (*shape, self.option_dim), device=device
        )
        observation_spec[keys.steps_since_decision] = Bounded(
            0, self.k - 1, (*shape, 1), dtype=torch.long, device=device
        )
        observation_spec[keys.is_decision] = Unbounded(
            (*shape, 1), dtype=torch.bool, device=device
        )
        observation_spec[keys.segment_reward] = Unbounded((*shape, 1), device=device)
        observation_spec[keys.option_length] = Unbounded(
            (*shape, 1), dtype=torch.long, device=device
        )
        if self.origin_key is not None:
            if self.origin_key not in observation_spec.keys(True):
                raise KeyError(
                    f"origin_key {self.origin_key!r} is not an observation of the env "
                    f"(it has {sorted(map(str, observation_spec.keys(True, True)))})"
                )
            state_spec = observation_spec[self.origin_key]
            observation_spec[keys.option_origin] = Unbounded(
                state_spec.shape, dtype=state_spec.dtype, device=device
            )
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        action_spec = input_spec["full_action_spec"]
        spec = option_spec(self.option_dim, self.discrete)
        if isinstance(spec, OneHot):
            spec = OneHot(self.option_dim, shape=(*action_spec.shape, self.option_dim),
                          dtype=torch.float32, device=action_spec.device)
        else:
            spec = Bounded(-1.0, 1.0, (*action_spec.shape, self.option_dim),
                           device=action_spec.device)
        action_spec[self.tensor_keys.option] = spec
        return input_spec

    def __repr__(self) -> str:
        origin = "" if self.origin_key is None else f", origin_key={self.origin_key!r}"
        return f"{type(self).__name__}(option_dim={self.option_dim}, k={self.k}, discrete={self.discrete}{origin})"
