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

PAD = 64
"""Elements the flat buffer is padded to a multiple of (16 float lanes of AVX-512, 4 at a time)."""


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
        # The optimizer steps a buffer padded to whole SIMD blocks (zeros, never moved): every
        # element then takes the kernel's vector path, none its scalar tail, so an element's
        # arithmetic does not depend on where it lies, e.g. its seed's place in a pack.
        padded = -(-n // PAD) * PAD
        device = self.params[0].device
        storage = torch.zeros(padded, dtype=dtype, device=device)
        grad_storage = torch.zeros(padded, dtype=dtype, device=device)
        self.data, self.grad = storage[:n], grad_storage[:n]
        offset = 0
        for p in self.params:
            k = p.numel()
            self.data[offset : offset + k].copy_(p.data.reshape(-1))
            p.data = self.data[offset : offset + k].view_as(p)
            p.grad = self.grad[offset : offset + k].view_as(p)
            offset += k
        # The whole (padded) buffer as one parameter, for optimizers that should see a single tensor.
        self.param = nn.Parameter(storage, requires_grad=False)
        self.param.grad = grad_storage

    def __len__(self) -> int:
        return self.data.numel()

    def zero_grad(self) -> None:
        self.grad.zero_()

    def seed_index(self, k: int, seeds: int) -> torch.Tensor:
        """Where seed ``k`` of a pack of ``seeds`` lies in the flat buffer: every parameter holds
        the seeds on its first axis, so seed ``k`` owns the ``k``-th of ``seeds`` equal runs of each
        parameter's elements. Indexing a flat tensor with it gives what a pack of one holds."""
        parts, offset = [], 0
        for p in self.params:
            n = p.numel()
            if n % seeds:
                raise ValueError(f"a parameter of shape {tuple(p.shape)} does not split into {seeds} seeds")
            per = n // seeds
            parts.append(torch.arange(offset + k * per, offset + (k + 1) * per))
            offset += n
        return torch.cat(parts).to(self.data.device)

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
            [self.flat.param], [self.flat.param.grad], [state["exp_avg"]], [state["exp_avg_sq"]], [], [step],
            amsgrad=False, lr=group["lr"], beta1=group["betas"][0], beta2=group["betas"][1],
            weight_decay=group["weight_decay"], eps=group["eps"], maximize=group["maximize"],
        )

    def state_dict(self) -> dict[str, Any]:
        """Adam's state without the buffer's padding (as saved before there was any)."""
        state = self.inner.state_dict()
        inner = state["state"].get(0)
        if inner is not None:
            n = len(self.flat)
            state = {**state, "state": {0: {**inner, "exp_avg": inner["exp_avg"][:n].clone(),
                                             "exp_avg_sq": inner["exp_avg_sq"][:n].clone()}}}
        return state

    def seed_state_dict(self, k: int, seeds: int) -> dict[str, Any]:
        """Seed ``k``'s part of :meth:`state_dict` (a pack's seeds share only the step count)."""
        state = self.inner.state_dict()
        idx = self.flat.seed_index(k, seeds)
        inner = state["state"].get(0)
        if inner is not None:
            inner = {**inner, "exp_avg": inner["exp_avg"][idx], "exp_avg_sq": inner["exp_avg_sq"][idx]}
            state = {**state, "state": {0: inner}}
        return state

    def load_seed_state_dict(self, k: int, seeds: int, state: dict[str, Any]) -> None:
        """Put seed ``k``'s part (:meth:`seed_state_dict`, or a pack of one's :meth:`state_dict`)."""
        mine = self.inner.state.get(self.flat.param)
        theirs = state["state"].get(0)
        if theirs is None:
            if mine is not None:
                raise ValueError("the seeds of a pack must have taken the same number of steps")
            return
        if mine is None:  # a pack put together from its seeds' states: the first seed makes room
            mine = self.inner.state[self.flat.param] = {
                "step": theirs["step"].clone(), "exp_avg": torch.zeros_like(self.flat.param),
                "exp_avg_sq": torch.zeros_like(self.flat.param)}
        if not torch.equal(mine["step"], theirs["step"]):
            raise ValueError("the seeds of a pack must have taken the same number of steps")
        idx = self.flat.seed_index(k, seeds)
        mine["exp_avg"][idx] = theirs["exp_avg"]
        mine["exp_avg_sq"][idx] = theirs["exp_avg_sq"]

    def load_state_dict(self, state: dict[str, Any]) -> None:
        inner = state["state"].get(0)
        if inner is not None:
            pad = self.flat.param.numel() - len(self.flat)
            moments = {k: torch.cat([inner[k], inner[k].new_zeros(pad)]) for k in ("exp_avg", "exp_avg_sq")}
            state = {**state, "state": {0: {**inner, **moments}}}
        self.inner.load_state_dict(state)
        self.param_groups = self.inner.param_groups  # torch rebuilt the list
