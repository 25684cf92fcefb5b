"""Network builders shared by the agents and TDE (both import from here, never from each other)."""

from __future__ import annotations

from collections.abc import Sequence

from torch import nn


def mlp(in_dim: int, out_dim: int, layers: Sequence[int]) -> nn.Sequential:
    """A ReLU MLP ``in_dim -> layers[0] -> ... -> layers[-1] -> out_dim`` (linear output).

    ``layers`` are the widths of the inner layers; empty gives a single linear map.
    """
    modules: list[nn.Module] = []
    for a, b in zip([in_dim, *layers], layers, strict=False):
        modules += [nn.Linear(a, b), nn.ReLU()]
    modules.append(nn.Linear(layers[-1] if layers else in_dim, out_dim))
    return nn.Sequential(*modules)
