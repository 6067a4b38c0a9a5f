"""Running standardisation of observations, applied when a network reads them.

The HER baselines standardise Fetch observations with running statistics; TorchRL's
``VecNorm`` does this inside the env, which stores already-normalised data in the replay
buffer (normalised with the statistics of the moment it was collected). We normalise at
use time instead, so replayed and relabelled data always see the current statistics, and
the networks themselves hold no buffers (TorchRL losses copy a critic's buffers when they
stack its twin heads, which would freeze the statistics inside the loss).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl_has import _keys


class RunningNorm(nn.Module):
    """Per-dimension running mean and variance with clipped standardisation.

    Statistics are merged batch by batch (Chan et al.'s parallel variance formula), so
    the result does not depend on how the data was split into batches.

    Args:
        dim: size of the last dimension of the normalised tensors.
        clip: standardised values are clipped to ``[-clip, clip]``.
        eps: floor on the standard deviation.
        center: subtract the running mean (``False``: only divide by the std, so 0 stays 0).

    Example:
        >>> norm = RunningNorm(3)
        >>> norm.update(torch.randn(100, 3) * 5 + 2)
        >>> norm(torch.full((1, 3), 2.0)).abs().max() < 0.5
        tensor(True)
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-2, *, center: bool = True) -> None:
        super().__init__()
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        if clip <= 0:
            raise ValueError(f"clip must be > 0, got {clip}")
        self.clip = clip
        self.eps = eps
        self.center = bool(center)
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merges the statistics of ``x`` (any leading shape, last dim = ``dim``)."""
        x = x.reshape(-1, x.shape[-1]).to(self.mean.dtype)
        n = x.shape[0]
        if n == 0:
            return
        batch_mean = x.mean(0)
        batch_var = x.var(0, unbiased=False)
        total = self.count + n
        delta = batch_mean - self.mean
        w = n / total
        new_mean = self.mean + delta * w.to(self.mean.dtype)
        m_a = self.var * self.count.to(self.var.dtype)
        m_b = batch_var * n
        m2 = m_a + m_b + delta.pow(2) * (self.count * n / total).to(self.var.dtype)
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total.to(self.var.dtype))
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        std = self.var.sqrt().clamp_min(self.eps)
        centred = x - self.mean if self.center else x
        return (centred / std).clamp(-self.clip, self.clip)


class ObservationNorm(TensorDictModuleBase):
    """Writes the standardised observation beside the raw one, at the root and in ``"next"``.

    Place it first in the acting policy and call it on every sampled batch before a loss,
    so actors and critics read ``"observation_norm"`` computed with the current statistics.

    Args:
        obs_dim: observation size.
        in_key: the raw observation key.
        out_key: where the standardised observation is written.
        clip: clip of the standardised values.
        center: subtract the running mean (``False``: only divide by the std, so 0 stays 0).
        enabled: ``False``: ``out_key`` gets the raw observation and no statistics are kept
            up to date, so a learner can be run on raw inputs without rewiring its keys.

    Example:
        >>> from tensordict import TensorDict
        >>> norm = ObservationNorm(4)
        >>> td = TensorDict({"observation": torch.randn(8, 4)}, [8])
        >>> norm.update(td)
        >>> norm(td)["observation_norm"].shape
        torch.Size([8, 4])
    """

    def __init__(
        self,
        obs_dim: int,
        in_key: NestedKey = _keys.OBSERVATION,
        out_key: NestedKey = _keys.OBSERVATION_NORM,
        clip: float = 5.0,
        *,
        center: bool = True,
        enabled: bool = True,
    ) -> None:
        super().__init__()
        self.in_keys = [in_key]
        self.out_keys = [out_key]
        self.enabled = bool(enabled)
        self.norm = RunningNorm(obs_dim, clip=clip, center=center)

    def update(self, tensordict: TensorDictBase) -> None:
        """Adds the raw observations of a collected batch to the statistics."""
        if self.enabled:
            self.norm.update(tensordict.get(self.in_keys[0]))

    def _standardise(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x) if self.enabled else x

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        in_key, out_key = self.in_keys[0], self.out_keys[0]
        tensordict.set(out_key, self._standardise(tensordict.get(in_key)))
        nxt = tensordict.get("next", None)
        if nxt is not None and in_key in nxt.keys(True):
            nxt.set(out_key, self._standardise(nxt.get(in_key)))
        return tensordict
