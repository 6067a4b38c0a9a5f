"""The discriminator q_psi(o|s') and the intrinsic reward of Eq. 3.

q_psi is the variational posterior of the option given what the option did: a diagonal
Gaussian over o in [-1, 1]^n whose mean is a tanh MLP (a categorical over N options for
HAS-CO). Its input is one of three forms (``docs/DESIGN.md``, "The discriminator and the intrinsic reward (Eq. 3)"):

- ``"state"``: s_{t+1}, the paper's form (default);
- ``"state_action"``: (s_{t+1}, a_t), HIDIO's default;
- ``"state_difference"``: s_{t+1} - s_t, for observations without velocities;
- ``"displacement"``: s_{t+1} - s_start, the state's displacement since the option's first
  step (anchored skills: keeping the option holds the place it leads to; see
  :mod:`torchrl_has.modules.displacement`). Needs the scheduler's ``"option_origin"``.

The input is standardised with running statistics (clipped to +-5): Fetch's state
dimensions move by 0.001-0.07 under random actions, and unstandardised the discriminator
stays at the likelihood of an uninformed Gaussian.

The intrinsic reward r_in = log q_psi(o_t|s_{t+1}) - log p(o_t) (Eq. 3), with p uniform on
[-1, 1]^n (log p = -n log 2) or on the N discrete options (log p = -log N).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl_has import _keys
from torchrl_has.modules._nets import check_positive_int, mlp
from torchrl_has.modules.displacement import active_origin
from torchrl_has.modules.normalization import RunningNorm

INPUT_FORMS = ("state", "state_action", "state_difference", "displacement")


class OptionDiscriminator(TensorDictModuleBase):
    """q_psi(o | s'): writes ``"discriminator_log_prob"`` = log q_psi(o_t | input).

    Args:
        state_dim: size of the state the discriminator reads (Fetch: the goal-free
            observation).
        option_dim: option dimension n (or N when ``discrete``).
        input_form: one of ``"state"``, ``"state_action"``, ``"state_difference"``,
            ``"displacement"``.
        action_dim: action size (needed for ``"state_action"``).
        discrete: categorical over one-hot options instead of a Gaussian.
        hidden: hidden layer sizes.
        learn_std: learn a state-independent diagonal std (else fixed at ``std``).
        std: the fixed std, or the initial one when learned.
        min_std: floor of a learned std (keeps the log-likelihood bounded).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> disc = OptionDiscriminator(state_dim=2, option_dim=3)
        >>> td = TensorDict({"option": torch.rand(4, 3), "next": {"state": torch.randn(4, 2)}}, [4])
        >>> disc(td)["discriminator_log_prob"].shape
        torch.Size([4, 1])
    """

    @dataclass
    class _AcceptedKeys:
        state: NestedKey = _keys.STATE
        next_state: NestedKey = ("next", _keys.STATE)
        action: NestedKey = _keys.ACTION
        option: NestedKey = _keys.OPTION
        origin: NestedKey = _keys.OPTION_ORIGIN
        prev_option: NestedKey = _keys.PREV_OPTION
        is_init: NestedKey = _keys.IS_INIT
        log_prob: NestedKey = "discriminator_log_prob"

    def __init__(
        self,
        state_dim: int,
        option_dim: int,
        *,
        input_form: str = "state",
        action_dim: int | None = None,
        discrete: bool = False,
        hidden: Sequence[int] = (256, 256),
        learn_std: bool = True,
        std: float = 0.5,
        min_std: float = 0.05,
    ) -> None:
        super().__init__()
        check_positive_int("state_dim", state_dim)
        check_positive_int("option_dim", option_dim)
        if input_form not in INPUT_FORMS:
            raise ValueError(f"input_form must be one of {INPUT_FORMS}, got {input_form!r}")
        if input_form == "state_action":
            if action_dim is None:
                raise ValueError("input_form='state_action' needs action_dim")
            check_positive_int("action_dim", action_dim)
        if not 0 < min_std <= std:
            raise ValueError(f"need 0 < min_std <= std, got min_std={min_std}, std={std}")
        self.input_form = input_form
        self.option_dim = option_dim
        self.discrete = discrete
        in_dim = state_dim + (action_dim if input_form == "state_action" else 0)
        self.input_norm = RunningNorm(in_dim)
        self.net = mlp(in_dim, option_dim, hidden)
        self.min_log_std = math.log(min_std)
        log_std = torch.full((option_dim,), math.log(std))
        if learn_std:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)
        self.tensor_keys = self._AcceptedKeys()
        self._set_io_keys()

    def _set_io_keys(self) -> None:
        k = self.tensor_keys
        keys = [k.next_state, k.option]
        if self.input_form == "state_action":
            keys.append(k.action)
        elif self.input_form == "state_difference":
            keys.append(k.state)
        elif self.input_form == "displacement":
            keys += [k.state, k.origin, k.prev_option, k.is_init]
        self.in_keys = keys
        self.out_keys = [k.log_prob]

    def set_keys(self, **kwargs: NestedKey) -> OptionDiscriminator:
        """Renames tensordict keys, e.g. ``set_keys(next_state=("next", "obs"))``."""
        _keys.rename(self.tensor_keys, "OptionDiscriminator", **kwargs)
        self._set_io_keys()
        return self

    def features(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The raw (unstandardised) discriminator input of each transition."""
        k = self.tensor_keys
        next_state = tensordict.get(k.next_state)
        if self.input_form == "state":
            return next_state
        if self.input_form == "state_action":
            return torch.cat([next_state, tensordict.get(k.action)], -1)
        state = tensordict.get(k.state)
        if self.input_form == "displacement":
            origin = active_origin(
                state, tensordict.get(k.origin), tensordict.get(k.option),
                tensordict.get(k.prev_option), tensordict.get(k.is_init),
            )
            return next_state - origin
        return next_state - state

    def update_norm(self, tensordict: TensorDictBase) -> None:
        """Adds a collected batch's inputs to the running statistics."""
        self.input_norm.update(self.features(tensordict))

    def log_prob(self, tensordict: TensorDictBase) -> torch.Tensor:
        """log q_psi(o_t | input), shape [..., 1]."""
        out = self.net(self.input_norm(self.features(tensordict)))
        option = tensordict.get(self.tensor_keys.option).to(out.dtype)
        if self.discrete:
            return (torch.log_softmax(out, -1) * option).sum(-1, keepdim=True)
        loc = torch.tanh(out)
        log_std = self.log_std.clamp_min(self.min_log_std)
        z = (option - loc) / log_std.exp()
        logp = -0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        return logp.sum(-1, keepdim=True)

    def log_prior(self) -> float:
        """log p(o) of the uniform option prior."""
        return -math.log(self.option_dim) if self.discrete else -self.option_dim * math.log(2.0)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.tensor_keys.log_prob, self.log_prob(tensordict))
        return tensordict


class IntrinsicReward(TensorDictModuleBase):
    """Writes r_in = log q_psi(o_t|s_{t+1}) - log p(o_t) (Eq. 3) to ``("next", "intrinsic_reward")``.

    Computed without gradient when a low-level batch is sampled, with the current
    discriminator (relabelling, as HIDIO does).

    Args:
        discriminator: the :class:`OptionDiscriminator`.
        out_key: where the reward is written.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> reward = IntrinsicReward(OptionDiscriminator(2, 3))
        >>> td = TensorDict({"option": torch.rand(4, 3), "next": {"state": torch.randn(4, 2)}}, [4])
        >>> reward(td)["next", "intrinsic_reward"].shape
        torch.Size([4, 1])
    """

    def __init__(
        self,
        discriminator: OptionDiscriminator,
        out_key: NestedKey = ("next", _keys.INTRINSIC_REWARD),
    ) -> None:
        super().__init__()
        self.discriminator = discriminator
        self.out_keys = [out_key]

    @property
    def in_keys(self):
        # the discriminator's, so that renaming its keys later is seen here too
        return self.discriminator.in_keys

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        d = self.discriminator
        tensordict.set(self.out_keys[0], d.log_prob(tensordict) - d.log_prior())
        return tensordict
