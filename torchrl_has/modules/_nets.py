"""Small network builders shared by the HAS modules."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor
from torch import nn
from torchrl.modules import MLP

from torchrl_has.settings import ConfigError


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
    """Raises a ConfigError (a ValueError) naming ``name`` unless ``value`` is an int >=
    ``minimum`` (an integral float passes: 3.0 is 3)."""
    integral = isinstance(value, int) or (isinstance(value, float) and value.is_integer())
    if isinstance(value, bool) or not integral or value < minimum:
        raise ConfigError(name, value, f"an integer >= {minimum}")
    return int(value)


def stacked_linear_layers(params) -> list[tuple[torch.Tensor, torch.Tensor]] | None:
    """The (weight, bias) pairs of an MLP's stacked parameters (e.g. a TorchRL loss's twin
    critic params, weights [heads, out, in]), in layer order; ``None`` if they are not all
    Linear weights and biases."""
    flat = params.flatten_keys(".")
    names = sorted({k.rsplit(".", 1)[0] for k in flat.keys()}, key=lambda n: int(n.rsplit(".", 1)[-1]))
    if set(flat.keys()) != {f"{n}.{p}" for n in names for p in ("weight", "bias")}:
        return None
    return [(flat.get(f"{n}.weight"), flat.get(f"{n}.bias")) for n in names]


def stacked_mlp(layers: list[tuple[torch.Tensor, torch.Tensor]], x: torch.Tensor) -> torch.Tensor:
    """A ReLU MLP of every head at once on ``x`` ([..., in]) -> [heads, ..., out]: one
    batched matmul per layer over the stacked ([heads, out, in]) parameters."""
    h = x.reshape(1, -1, x.shape[-1]).expand(layers[0][0].shape[0], -1, -1)
    for i, (w, b) in enumerate(layers):
        h = torch.baddbmm(b.unsqueeze(-2), h, w.transpose(-1, -2))
        if i < len(layers) - 1:
            h = torch.relu_(h)  # the matmul's backward does not need its output
    return h.reshape(h.shape[0], *x.shape[:-1], h.shape[-1])


def is_relu_mlp(module: nn.Module) -> bool:
    """Whether ``module`` is a plain stack of Linear layers with ReLU between them."""
    layers = list(module.children()) if isinstance(module, nn.Sequential) else []
    if not layers or not all(isinstance(m, nn.Linear) for m in layers[::2]):
        return False
    return all(type(m) is nn.ReLU for m in layers[1::2]) and isinstance(layers[-1], nn.Linear)
