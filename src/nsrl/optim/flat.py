"""Parameters and gradients as views of ONE flat tensor, and an Adam that steps it as one.

Why: the flat gradient is exactly what gradient projections (the paper's OGD, eq. 13) work on,
and an optimizer step is one kernel over one tensor. (Inside whole SAC updates the step itself is
not measurably faster than ``torch.optim.Adam(fused=True)``; see ``benchmarks/update_variants.py``.)
"""

from __future__ import annotations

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
        # The whole buffer as one parameter, for optimizers that should see a single tensor.
        self.param = nn.Parameter(self.data, requires_grad=False)
        self.param.grad = self.grad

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
    """``torch.optim.Adam`` (fused kernel) stepping ONE flat tensor instead of one per parameter.

    Same math as ``torch.optim.Adam``, with one fused kernel over one tensor instead of a pass over
    each parameter tensor (``benchmarks/update_variants.py`` compares the two inside SAC updates).
    """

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
        fused = self.flat.data.device.type in ("cpu", "cuda")
        self.inner = torch.optim.Adam([self.flat.param], lr=lr, betas=betas, eps=eps, fused=fused)
        self.param_groups = self.inner.param_groups  # one source of truth for lr etc.

    def zero_grad(self, set_to_none: bool = True) -> None:
        del set_to_none  # the flat views must survive; zeroing in place is one op anyway
        self.flat.zero_grad()

    @torch.no_grad()
    def step(self, closure: Any = None) -> None:  # type: ignore[override]
        """``self.inner.step()``; once its state exists, the same fused kernel called directly
        (``torch.optim.Adam``'s own dispatch costs more than the kernel on a small network)."""
        assert closure is None, "FlatAdam does not take a closure"
        state = self.inner.state.get(self.flat.param)
        group = self.param_groups[0]
        if (not state or not self.inner.defaults["fused"] or isinstance(group["lr"], torch.Tensor)
                or torch.compiler.is_compiling()):
            self.inner.step()
            return
        step = state["step"]
        step.add_(1)
        torch._fused_adam_(
            [self.flat.param], [self.flat.grad], [state["exp_avg"]], [state["exp_avg_sq"]], [], [step],
            amsgrad=False, lr=group["lr"], beta1=group["betas"][0], beta2=group["betas"][1],
            weight_decay=group["weight_decay"], eps=group["eps"], maximize=group["maximize"],
        )

    def state_dict(self) -> dict[str, Any]:
        return self.inner.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.inner.load_state_dict(state)
        self.param_groups = self.inner.param_groups  # torch rebuilt the list
