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
from typing import Any

import torch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


Generators = Sequence[torch.Generator] | None


class EnsembleLinear(nn.Module):
    """``n`` independent linear layers applied to a ``(n, B, in)`` input in one ``baddbmm``.

    Initialised as ``nn.Linear`` is (uniform in +-1/sqrt(in), weight and bias). A pack's seed
    ``k`` owns the ``per`` members ``k*per .. k*per+per-1`` (``per=2``: its twin critics) and
    ``generators[k]`` draws them (torch's global generator where ``generators`` is ``None``), so a
    member's weights depend on its seed alone, not on how many seeds are stacked beside it.
    ``layout="linear"`` draws each member's weight in ``nn.Linear``'s ``(out, in)`` layout, then
    its bias (as an ``nn.Sequential`` MLP is drawn); ``"block"`` draws a seed's ``per`` weights in
    one call in the stored ``(per, in, out)`` layout, then their biases.
    """

    def __init__(self, n: int, in_features: int, out_features: int, generators: Generators = None,
                 per: int = 1, layout: str = "block") -> None:
        super().__init__()
        if n % per or (generators is not None and len(generators) * per != n):
            raise ValueError(f"{n} members in seeds of {per} do not match {generators!r}")
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(n, 1, out_features))
        bound = 1 / math.sqrt(in_features)
        gens = list(generators) if generators is not None else [None] * (n // per)
        with torch.no_grad():
            for k, g in enumerate(gens):
                members = slice(k * per, (k + 1) * per)
                if layout == "linear":
                    for i in range(members.start, members.stop):
                        w = torch.empty(out_features, in_features).uniform_(-bound, bound, generator=g)
                        self.weight[i].copy_(w.t())
                        self.bias[i].uniform_(-bound, bound, generator=g)
                else:
                    self.weight[members].uniform_(-bound, bound, generator=g)
                    self.bias[members].uniform_(-bound, bound, generator=g)

    def forward(self, x_NBI: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x_NBI, self.weight)


class EnsembleMLP(nn.Module):
    """``n`` ReLU MLPs evaluated together; input ``(B, in)`` (shared by every member) or
    ``(n, B, in)``. A member's layers are drawn layer after layer (``nn.Sequential``'s order)."""

    def __init__(self, n: int, in_dim: int, out_dim: int, layers: Sequence[int],
                 generators: Generators = None, per: int = 1, layout: str = "block") -> None:
        super().__init__()
        self.n = n
        dims = [in_dim, *layers, out_dim]
        self.layers = nn.ModuleList(
            EnsembleLinear(n, a, b, generators, per, layout) for a, b in itertools.pairwise(dims)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x.expand(self.n, *x.shape) if x.dim() == 2 else x
        for layer in self.layers[:-1]:
            h = torch.relu(layer(h))
        return self.layers[-1](h)

    def member(self, k: int, x_1BI: torch.Tensor) -> torch.Tensor:
        """Member ``k`` alone on ``(1, B, in)``: the same ``baddbmm`` on its slice of the weights, so
        the same numbers as the whole ensemble gives for it."""
        h = x_1BI
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            h = torch.baddbmm(layer.bias[k:k + 1], h, layer.weight[k:k + 1])
            if i < last:
                h = torch.relu(h)
        return h


def twin_inputs(x_KBI: torch.Tensor) -> torch.Tensor:
    """``(K, B, I)`` -> ``(2K, B, I)``: each seed's input for both of its Q-networks."""
    k, b, i = x_KBI.shape
    return x_KBI.unsqueeze(1).expand(k, 2, b, i).reshape(2 * k, b, i)


class TwinQ(nn.Module):
    """Two Q-functions ``Q_j(s, a)`` for each of ``seeds`` seeds, one ``EnsembleMLP`` of
    ``2 * seeds`` members (seed ``k``'s at ``2k, 2k+1``). A ``(B, .)`` input (one seed) gives
    ``q`` of shape ``(2, B)``; a ``(K, B, .)`` input gives ``(K, 2, B)``."""

    def __init__(self, obs_dim: int, act_dim: int, layers: Sequence[int], seeds: int = 1,
                 generators: Generators = None) -> None:
        super().__init__()
        self.seeds = seeds
        self.net = EnsembleMLP(2 * seeds, obs_dim + act_dim, 1, layers, generators, per=2)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], dim=-1)
        if x.dim() == 2:
            return self.net(x).squeeze(-1)
        return self.net(twin_inputs(x)).view(x.shape[0], 2, x.shape[1])


class TanhGaussianActor(nn.Module):
    """A Gaussian policy squashed by tanh into [-1, 1]^A (SAC, Haarnoja et al. 2018, app. C)."""

    def __init__(self, obs_dim: int, act_dim: int, layers: Sequence[int], seeds: int = 1,
                 generators: Generators = None) -> None:
        super().__init__()
        self.trunk = EnsembleMLP(seeds, obs_dim, 2 * act_dim, layers, generators, layout="linear")
        self.act_dim, self.seeds = act_dim, seeds

    def _load_from_state_dict(self, state: dict[str, Any], prefix: str, *args: Any) -> None:
        # A checkpoint from before packs holds the trunk as an nn.Sequential of nn.Linear
        # ("trunk.0.weight", (out, in)): the same numbers, stored as a one-member ensemble.
        head = prefix + "trunk."
        old = {k[len(head):].split(".")[0] for k in state if k.startswith(head)}
        old_layers = sorted(int(i) for i in old if i.isdigit())
        for i, index in enumerate(old_layers):
            w, b = state.pop(f"{head}{index}.weight"), state.pop(f"{head}{index}.bias")
            state[f"{prefix}trunk.layers.{i}.weight"] = w.t().unsqueeze(0).contiguous()
            state[f"{prefix}trunk.layers.{i}.bias"] = b.view(1, 1, -1)
        super()._load_from_state_dict(state, prefix, *args)

    def dist_params(
        self, obs_BO: torch.Tensor, member: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, log_std)``; input ``(B, O)`` for one seed (``member`` of a pack, or the one
        seed) or ``(K, B, O)`` for ``K`` seeds."""
        if obs_BO.dim() == 3:
            out = self.trunk(obs_BO)
        elif member is None or self.seeds == 1:
            out = self.trunk(obs_BO.unsqueeze(0))[0]
        else:
            out = self.trunk.member(member, obs_BO.unsqueeze(0))[0]
        mean_BA, raw_BA = out.chunk(2, dim=-1)
        # Smoothly squash log-std into its range (no dead gradient at a hard clamp).
        log_std_BA = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw_BA) + 1)
        return mean_BA, log_std_BA

    def sample(
        self, obs_BO: torch.Tensor, eps_BA: torch.Tensor | None = None, member: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action in [-1, 1] and its log-probability ``logp_B``.

        ``eps_BA`` is the standard-normal noise; drawn here when not given.
        """
        mean_BA, log_std_BA = self.dist_params(obs_BO, member)
        std_BA = log_std_BA.exp()
        if eps_BA is None:
            eps_BA = torch.randn_like(mean_BA)  # torch's global generator
        pre_BA = mean_BA + std_BA * eps_BA
        act_BA = torch.tanh(pre_BA)
        # log N(pre; mean, std) - log|d tanh/d pre|, the latter in the stable softplus form.
        logp_BA = (
            -0.5 * eps_BA.pow(2) - log_std_BA - 0.5 * math.log(2 * math.pi)
            - 2.0 * (math.log(2.0) - pre_BA - nn.functional.softplus(-2.0 * pre_BA))
        )
        return act_BA, logp_BA.sum(-1)

    def deterministic(self, obs_BO: torch.Tensor, member: int | None = None) -> torch.Tensor:
        return torch.tanh(self.dist_params(obs_BO, member)[0])
