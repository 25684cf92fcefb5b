"""Networks for SAC-style agents.

The twin critic is ONE module whose two Q-networks are stacked along a leading ensemble axis and
evaluated with batched matrix multiplies (``baddbmm``): one kernel launch per layer serves both Qs.
On a CPU, where a 256-unit MLP update is dominated by per-op overhead rather than arithmetic, this
halves the critic's op count compared with two separate ``nn.Linear`` stacks.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
from torch import nn

from nsrl.nn import mlp

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class EnsembleLinear(nn.Module):
    """``n`` independent linear layers applied to a ``(n, B, in)`` input in one ``baddbmm``."""

    def __init__(self, n: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(n, 1, out_features))
        # Same init as nn.Linear (kaiming-uniform with a=sqrt(5), fan_in bias), per member.
        bound = 1 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x_NBI: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x_NBI, self.weight)


class EnsembleMLP(nn.Module):
    """``n`` ReLU MLPs evaluated together; input ``(B, in)`` or ``(n, B, in)``."""

    def __init__(self, n: int, in_dim: int, out_dim: int, layers: Sequence[int]) -> None:
        super().__init__()
        self.n = n
        dims = [in_dim, *layers, out_dim]
        self.layers = nn.ModuleList(
            EnsembleLinear(n, a, b) for a, b in itertools.pairwise(dims)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x.expand(self.n, *x.shape) if x.dim() == 2 else x
        for layer in self.layers[:-1]:
            h = torch.relu(layer(h))
        return self.layers[-1](h)


class TwinQ(nn.Module):
    """Two Q-functions ``Q_k(s, a)``; returns ``q_KB`` of shape ``(2, B)``."""

    def __init__(self, obs_dim: int, act_dim: int, layers: Sequence[int], n: int = 2) -> None:
        super().__init__()
        self.net = EnsembleMLP(n, obs_dim + act_dim, 1, layers)

    def forward(self, obs_BO: torch.Tensor, act_BA: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs_BO, act_BA], dim=-1)).squeeze(-1)


class TanhGaussianActor(nn.Module):
    """A Gaussian policy squashed by tanh into [-1, 1]^A (SAC, Haarnoja et al. 2018, app. C)."""

    def __init__(self, obs_dim: int, act_dim: int, layers: Sequence[int]) -> None:
        super().__init__()
        self.trunk = mlp(obs_dim, 2 * act_dim, layers)
        self.act_dim = act_dim

    def dist_params(self, obs_BO: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean_BA, raw_BA = self.trunk(obs_BO).chunk(2, dim=-1)
        # Smoothly squash log-std into its range (no dead gradient at a hard clamp).
        log_std_BA = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw_BA) + 1)
        return mean_BA, log_std_BA

    def sample(
        self, obs_BO: torch.Tensor, eps_BA: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action in [-1, 1] and its log-probability ``logp_B``.

        ``eps_BA`` is the standard-normal noise; drawn here when not given.
        """
        mean_BA, log_std_BA = self.dist_params(obs_BO)
        std_BA = log_std_BA.exp()
        if eps_BA is None:
            eps_BA = torch.randn_like(mean_BA)
        pre_BA = mean_BA + std_BA * eps_BA
        act_BA = torch.tanh(pre_BA)
        # log N(pre; mean, std) - log|d tanh/d pre|, the latter in the stable softplus form.
        logp_BA = (
            -0.5 * eps_BA.pow(2) - log_std_BA - 0.5 * math.log(2 * math.pi)
            - 2.0 * (math.log(2.0) - pre_BA - nn.functional.softplus(-2.0 * pre_BA))
        )
        return act_BA, logp_BA.sum(-1)

    def deterministic(self, obs_BO: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.dist_params(obs_BO)[0])
