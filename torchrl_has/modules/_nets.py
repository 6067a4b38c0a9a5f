"""Small network builders shared by the HAS modules."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor
from torch import nn
from torchrl.modules import MLP


def mlp(in_features: int, out_features: int, hidden: Sequence[int]) -> MLP:
    """ReLU MLP (TorchRL's ``MLP`` defaults to Tanh, which learns slower on Fetch)."""
    if in_features < 1 or out_features < 1:
        raise ValueError(
            f"network sizes must be >= 1, got in_features={in_features}, "
            f"out_features={out_features}"
        )
    return MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=list(hidden),
        activation_class=nn.ReLU,
    )


class NormalHead(nn.Module):
    """MLP over the concatenation of its inputs, split into SAC's (loc, scale)."""

    def __init__(self, in_features: int, out_features: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(in_features, 2 * out_features, hidden)
        self.extract = NormalParamExtractor()

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.extract(self.net(*inputs))


def check_positive_int(name: str, value: int, minimum: int = 1) -> int:
    """Raises a ValueError naming ``name`` unless ``value`` is an int >= ``minimum``."""
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)
