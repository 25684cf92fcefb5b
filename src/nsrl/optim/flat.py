"""Parameters and gradients as views of ONE flat tensor, and an Adam that updates it in 5 ops.

Why: for the small MLPs of RL on a CPU, per-op overhead rivals arithmetic. ``torch.optim.Adam``
touches every parameter tensor separately (even its fused kernel measured ~0.43 ms per step for a
twin 256x256 critic here); with a flat buffer an Adam step is a handful of vector ops (~0.05 ms).
The flat gradient is also exactly what gradient projections (the paper's OGD, eq. 13) work on.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import torch
from torch import nn


class FlatParams:
    """Re-points parameters (``.data`` and ``.grad``) to views of flat ``data``/``grad`` tensors.

    In-place updates of the flat tensors are updates of the parameters. Autograd accumulates into
    an existing ``.grad`` in place, so gradients land in ``grad`` as long as nobody sets a
    parameter's ``.grad`` to ``None``: zero them with :meth:`zero_grad`, not ``set_to_none``.
    """

    def __init__(self, params: Iterable[nn.Parameter]) -> None:
        self.params = [p for p in params if p.requires_grad]
        if not self.params:
            raise ValueError("FlatParams needs at least one parameter that requires grad")
        dtype = self.params[0].dtype
        n = sum(p.numel() for p in self.params)
        self.data = torch.empty(n, dtype=dtype)
        self.grad = torch.zeros(n, dtype=dtype)
        offset = 0
        for p in self.params:
            k = p.numel()
            self.data[offset : offset + k].copy_(p.data.reshape(-1))
            p.data = self.data[offset : offset + k].view_as(p)
            p.grad = self.grad[offset : offset + k].view_as(p)
            offset += k

    def __len__(self) -> int:
        return self.data.numel()

    def zero_grad(self) -> None:
        self.grad.zero_()

    def check_views(self) -> None:
        """Raise if some code replaced a parameter's storage or gradient (views broken)."""
        for p in self.params:
            if p.grad is None or p.data.untyped_storage().data_ptr() != (
                self.data.untyped_storage().data_ptr()
            ):
                raise RuntimeError("a parameter no longer views the flat buffer")


class FlatAdam(torch.optim.Optimizer):
    """Adam (Kingma & Ba 2015) on a :class:`FlatParams` buffer; same math as ``torch.optim.Adam``."""

    def __init__(
        self,
        params: Iterable[nn.Parameter],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        params = list(params)
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps})
        self.flat = FlatParams(params)
        self.exp_avg = torch.zeros_like(self.flat.data)
        self.exp_avg_sq = torch.zeros_like(self.flat.data)
        self.steps = 0

    def zero_grad(self, set_to_none: bool = True) -> None:
        del set_to_none  # the flat views must survive; zeroing in place is one op anyway
        self.flat.zero_grad()

    @torch.no_grad()
    def step(self, closure: Any = None) -> None:  # type: ignore[override]
        assert closure is None, "FlatAdam does not take a closure"
        group = self.param_groups[0]
        lr, (b1, b2), eps = group["lr"], group["betas"], group["eps"]
        self.steps += 1
        g = self.flat.grad
        self.exp_avg.lerp_(g, 1 - b1)
        self.exp_avg_sq.mul_(b2).addcmul_(g, g, value=1 - b2)
        bc1 = 1 - b1**self.steps
        bc2 = 1 - b2**self.steps
        denom = self.exp_avg_sq.sqrt().div_(math.sqrt(bc2)).add_(eps)
        self.flat.data.addcdiv_(self.exp_avg, denom, value=-lr / bc1)

    def state_dict(self) -> dict[str, Any]:
        return {
            "exp_avg": self.exp_avg.clone(),
            "exp_avg_sq": self.exp_avg_sq.clone(),
            "steps": self.steps,
            "param_groups": [
                {k: v for k, v in g.items() if k != "params"} for g in self.param_groups
            ],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
        self.steps = int(state["steps"])
        for group, saved in zip(self.param_groups, state["param_groups"], strict=True):
            group.update(saved)
