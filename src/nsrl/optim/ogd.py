"""Sliding-window orthogonal gradient descent (the paper's Algorithm 2, eq. 12-14).

Each step projects the current flat gradient ``g`` off the last ``N`` applied directions
(eq. 13, Gram-Schmidt against the FIFO ``Lambda``),

    lambda = g - sum_{l in Lambda} (g.l / l.l) l,

applies ``theta <- theta - alpha * lambda`` (eq. 14) and enqueues ``lambda`` (a FIFO of length ``N``).

Why the window stays orthogonal. Write ``W_t`` for the window before step ``t``. If ``W_t`` is
mutually orthogonal, eq. 13 (projections of ``g`` onto each member, all computed from the same ``g``)
gives a ``lambda_t`` orthogonal to every member of ``W_t``. ``W_{t+1}`` is ``W_t`` minus possibly its
oldest member plus ``lambda_t``: pairs inside ``W_t`` stay orthogonal (dropping a vector does not
change the others), and ``lambda_t`` is orthogonal to all the survivors by construction. By
induction every window is mutually orthogonal, so the one-pass (classical) Gram-Schmidt of eq. 13
is exact in exact arithmetic, and each applied direction is orthogonal to the whole window it saw.

Numerics. In floating point the one pass of eq. 13 (classical Gram-Schmidt) leaves ``lambda`` with
a component along each window member of relative size about ``u * ||g|| / ||lambda||`` (``u`` the
unit round-off), and, worse, it inherits the window's own loss of orthogonality amplified by
``||Sigma|| / ||lambda||`` (removed over kept norm, eq. 18 notation). That factor exceeds 1 whenever
the projection removes more than half of the gradient's energy, and since each new ``lambda``
joins the window the error compounds geometrically: on a stream of gradients that mostly lie in a
low-dimensional subspace (plausible for consecutive RL minibatches) one pass drifts to cosines
near 1 in float32 *and* in float64 (float64 only delays it; see tests/test_ogd.py).
Two measures, both leaving exact-arithmetic eq. 13 unchanged:

* the window and the projection can be float64 (``dtype``, this class's default; ``u ~ 1e-16``
  instead of ``6e-8``). A float32 window (the TDE agents' default, ``ogd.dtype``) halves the
  memory traffic; with "gram" it takes a second projection where ``||g|| / ||lambda||`` exceeds
  ``F32_SECOND_PASS_RATIO`` (one float32 pass leaves a cosine of about ``u ||g|| / ||lambda||``);
* the projection's coefficients come from the window's Gram matrix ``M = G G^T`` (``reorth="gram"``,
  the default): ``c = M^{-1} G g`` instead of ``c_l = g.l / l.l``. For an orthogonal window ``M`` is
  diagonal and the two agree (eq. 13); where round-off has left the window slightly non-orthogonal,
  the solve still removes the whole component of ``g`` in the window's span, so errors do not
  compound. ``M`` is kept up to date at no extra pass over the window: the row of the direction
  enqueued at step ``t`` is measured at step ``t + 1`` in the same matrix product that computes
  ``G g`` (``[g; l_t] @ G^T``). So a step reads the window twice (that product and ``G^T c``), like
  the literal one-pass formula.

  The alternatives are the classical ones: ``reorth="auto"`` runs a second Gram-Schmidt pass
  ("twice is enough", Giraud et al. 2005) when the first removed more than half of the energy,
  ``||lambda||^2 < ||g||^2 / 2`` (the Daniel-Gragg-Kaufman-Stewart criterion; below it the
  amplification factor is <= 1); ``"always"`` makes the second pass unconditional; ``"never"`` is
  the literal one-pass formula. Where the projection removes half of a gradient's norm or more
  (as in SAC: docs/ogd.md), "auto" takes the second pass on most steps, four reads of the window
  instead of two; "gram" gives the same orthogonality at the cost of one pass.

The window's ``lambda`` is what is enqueued; its float32 rounding is what lands in the parameters
(with a float64 window, a relative perturbation of ~6e-8 per step that does not accumulate,
because the window keeps the float64 copy). Directions with ``||lambda|| <= eps * ||g||`` are
round-off (``g`` already in the window span, e.g. the same gradient twice) or come from a
zero/non-finite gradient: they are zeroed and not enqueued, so no projection ever divides by ~0
and the window never holds noise.

Cost. The window is a preallocated ``(N + 1, P)`` ring buffer (the extra row is a scratch
slot that skipped directions are written to, so the skip needs no data-dependent branch; "gram" and
"never" read nothing back to the host, "auto" reads one scalar per step); one read of the window is
a matrix-vector product, O(N * P).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable
from typing import Any, Literal

import torch
from torch import nn

from nsrl.optim.flat import FlatParams


class SlidingWindowOGD(torch.optim.Optimizer):
    """Sliding-window OGD over the flat gradient of all parameters (eq. 13-14, Algorithm 2).

    Two modes:

    * ``base=None`` (plain, the paper's update): ``lambda`` from eq. 13, then
      ``theta <- theta - lr * lambda`` (eq. 14), then ``lambda`` is enqueued. ``window=0`` is SGD
      exactly. The paper's analysis (eq. 15-19) assumes the plain update.
    * ``base=<optimizer class>``: ``lambda`` is written into the flat gradient and the wrapped
      optimizer, built as ``base(params, lr=lr, **base_kwargs)``, takes the step (e.g.
      ``torch.optim.Adam`` or :class:`nsrl.optim.FlatAdam`). The enqueued direction is ``lambda``,
      the direction fed to the optimizer, not the (e.g. Adam-rescaled) parameter change.

    Which mode an agent uses by default is decided by the agent, not here.

    In both modes the parameters' ``.grad`` hold ``lambda`` (float32-rounded) after :meth:`step`.
    Gradients live in one :class:`FlatParams` buffer, so :meth:`zero_grad` zeroes in place and
    never sets grads to ``None`` (``set_to_none`` is ignored); zero gradients through this
    optimizer, not through the base one. A near-zero ``lambda`` (``||lambda|| <= eps * ||g||``,
    including a zero or non-finite gradient) is replaced by zero and not enqueued; see
    :attr:`last_stats` for the ``skipped`` flag.

    Args:
        params: parameters (a single group; all are flattened together).
        window: ``N``, the number of most recent applied directions projected out; 0 disables.
        lr: ``alpha`` of eq. 14 (plain mode) or the base optimizer's ``lr``.
        base: optional optimizer class that takes the step on the projected gradient.
        base_kwargs: extra keyword arguments for ``base`` (``lr`` is passed separately).
        eps: relative norm below which ``lambda`` counts as zero (default ``1e-6``).
        reorth: how round-off is kept from compounding: ``"gram"`` (default; coefficients from the
            window's Gram matrix, one pass), a second Gram-Schmidt pass ``"auto"`` (when the first
            removed over half the energy) or ``"always"``, or ``"never"`` (the literal one-pass
            eq. 13); see the module notes.
    """

    F32_SECOND_PASS_RATIO = 30.0
    """float32 window, ``reorth="gram"``: a second projection where ``||g|| / ||lambda||`` exceeds
    this (round-off ``~6e-8 * ||g||`` could then tilt ``lambda`` by more than ~1e-6 rad)."""

    def __init__(
        self,
        params: Iterable[nn.Parameter],
        window: int = 10,
        lr: float = 3e-4,
        base: type[torch.optim.Optimizer] | Callable[..., torch.optim.Optimizer] | None = None,
        base_kwargs: dict[str, Any] | None = None,
        eps: float = 1e-6,
        reorth: Literal["gram", "auto", "always", "never"] = "gram",
        dtype: torch.dtype = torch.float64,
    ) -> None:
        if window < 0:
            raise ValueError(f"window must be >= 0, got {window}")
        if not eps > 0:
            raise ValueError(f"eps must be > 0, got {eps}")
        if reorth not in ("gram", "auto", "always", "never"):
            raise ValueError(f"reorth must be 'gram', 'auto', 'always' or 'never', got {reorth!r}")
        if base is None and base_kwargs:
            raise ValueError("base_kwargs given without a base optimizer")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        self.dtype = dtype
        flat = FlatParams(params)
        super().__init__(flat.params, {"lr": lr})
        self.window = int(window)
        self.eps = float(eps)
        self.reorth = reorth
        self.base: torch.optim.Optimizer | None = None
        if base is not None:
            self.base = base(flat.params, lr=lr, **(base_kwargs or {}))
            # A flat-buffer base (FlatAdam) re-points the parameters to its own FlatParams:
            # adopt it, so that both optimizers see the same flat gradient.
            flat = getattr(self.base, "flat", flat)
            if not isinstance(flat, FlatParams):
                raise TypeError("base optimizer's .flat is not a FlatParams")
            # One set of hyper-parameters: schedulers acting on this optimizer drive the base.
            self.param_groups = self.base.param_groups
        self.flat = flat
        self._check_views()

        n, like = len(self.flat), self.flat.data
        f64 = {"dtype": torch.float64, "device": like.device}
        # Rows 0..N-1: the window (ring buffer); row N: scratch slot for skipped directions.
        self._dirs = torch.zeros(self.window + 1, n, dtype=dtype, device=like.device)
        # 1 / (l.l) per row; 0 for empty rows and the scratch row, so they project nothing.
        self._inv_sq = torch.zeros(self.window + 1, **f64)
        self._ptr = torch.zeros((), dtype=torch.int64, device=like.device)  # next slot to write
        self._count = torch.zeros((), dtype=torch.int64, device=like.device)  # filled slots
        # reorth="gram": the window's Gram matrix (rows/columns of inactive slots are 0), and the
        # slot whose row is not yet measured (the scratch row N when there is none).
        self._gram = torch.zeros(self.window + 1, self.window + 1, **f64)
        self._pending = torch.full((), self.window, dtype=torch.int64, device=like.device)
        # [g; the pending direction] (see _project_gram)
        self._pair = torch.zeros(2, n, dtype=dtype, device=like.device)
        self._eps_sq = self.eps**2
        zero = torch.zeros((), **f64)
        self._last: tuple[torch.Tensor, torch.Tensor, torch.Tensor] = (
            zero,
            zero,
            torch.zeros((), dtype=torch.bool, device=like.device),
        )
        self._last_passes = 0
        # removed_frac() summed over the steps since the last pop_removed_mean() (no host sync)
        self._removed_sum = torch.zeros((), **f64)
        self._removed_steps = 0

    # ------------------------------------------------------------------ stepping

    def zero_grad(self, set_to_none: bool = True) -> None:
        del set_to_none  # the flat views must survive
        self.flat.zero_grad()

    @torch.no_grad()
    def step(self, closure: Callable[[], Any] | None = None) -> Any:  # type: ignore[override]
        """Project the flat gradient (eq. 13), write it to ``.grad``, step (eq. 14), enqueue it."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        self.project()
        if self.base is not None:
            self.base.step()
        else:
            self.flat.data.add_(self.flat.grad, alpha=-self.param_groups[0]["lr"])  # eq. 14
        return loss

    @torch.no_grad()
    def project(self) -> None:
        """Eq. 13 and Algorithm 2's enqueue, without the step: the flat gradient becomes ``lambda``
        (float32-rounded) and ``lambda`` joins the window. :meth:`step` is this, then the step."""
        g = self.flat.grad
        if self.window == 0:
            keep = torch.ones((), dtype=torch.bool, device=g.device)
            g_sq = torch.dot(g, g).to(torch.float64)
            self._last, self._last_passes = (g_sq, g_sq, keep), 0
        else:
            if self.reorth == "gram":
                g64, lam = self._project_gram(g)
            else:
                g64 = g.to(self.dtype)  # no copy if already of the window's dtype; only read below
                # Eq. 13: c_l = g.l / l.l for every row at once, then lambda = g - sum_l c_l l.
                coef = torch.mv(self._dirs, g64).mul_(self._inv_sq)
                lam = torch.addmv(g64, self._dirs.t(), coef, alpha=-1.0)
            g_sq = torch.dot(g64, g64).to(torch.float64)
            lam_sq = torch.dot(lam, lam).to(torch.float64)
            passes = 1
            if self.reorth == "gram" and self.dtype == torch.float32 and bool(
                lam_sq * self.F32_SECOND_PASS_RATIO**2 < g_sq
            ):
                # float32 round-off in lambda = g - G^T c is about u ||g||: where the projection
                # removed nearly all of g it is large against ||lambda||, so project lambda again.
                b = torch.mv(self._dirs, lam).to(torch.float64).mul_(self._scale)
                coef = torch.linalg.solve(self._system, b).mul_(self._scale).to(self.dtype)
                lam.addmv_(self._dirs.t(), coef, alpha=-1.0)
                lam_sq = torch.dot(lam, lam).to(torch.float64)
                passes = 2
            if self.reorth == "always" or (self.reorth == "auto" and bool(lam_sq < 0.5 * g_sq)):
                # "Twice is enough": the same projection applied to lambda removes what round-off
                # and the window's residual non-orthogonality left along the window.
                coef = torch.mv(self._dirs, lam).mul_(self._inv_sq)
                lam.addmv_(self._dirs.t(), coef, alpha=-1.0)
                lam_sq = torch.dot(lam, lam).to(torch.float64)
                passes = 2
            keep = lam_sq > g_sq * self._eps_sq  # False for g = 0 and for NaN/inf
            lam.masked_fill_(~keep, 0.0)
            # Enqueue (Algorithm 2) without a host branch: a skipped direction goes to the
            # scratch row N with coefficient 0; the pointer and count advance only on keep.
            slot = torch.where(keep, self._ptr, self.window).view(1)
            self._dirs.index_copy_(0, slot, lam.view(1, -1))
            self._inv_sq.index_copy_(0, slot, torch.where(keep, lam_sq.reciprocal(), 0.0).view(1))
            step_k = keep.to(torch.int64)
            self._ptr.add_(step_k).remainder_(self.window)
            self._count.add_(step_k).clamp_(max=self.window)
            self._pending.copy_(slot[0])  # its Gram row is measured at the next step
            self._last, self._last_passes = (g_sq, lam_sq, keep), passes
            g.copy_(lam)  # the projected gradient, float32-rounded, is what gets applied
        self._removed_sum += self.removed_frac()
        self._removed_steps += 1

    # ------------------------------------------------------------------ inspection

    @property
    def window_count(self) -> int:
        """How many directions the window holds now (<= ``window``)."""
        return int(self._count)

    def directions(self) -> torch.Tensor:
        """The window as a float64 ``(count, P)`` copy, oldest direction first."""
        n, ptr = self.window_count, int(self._ptr)
        if n < self.window:
            return self._dirs[:n].clone()
        return torch.cat([self._dirs[ptr : self.window], self._dirs[:ptr]])

    def removed_frac(self) -> torch.Tensor:
        """Share of the last step's gradient norm the projection removed, ``1 - ||lambda|| / ||g||``
        (0 for a zero gradient; 1 for a skipped direction), as a 0-d tensor; never syncs."""
        g_sq, lam_sq, keep = self._last
        has_g = g_sq > 0
        kept = (torch.where(keep, lam_sq, 0.0) / torch.where(has_g, g_sq, 1.0)).sqrt()
        return torch.where(has_g, 1.0 - kept, 0.0)

    def pop_removed_mean(self) -> float | None:
        """The mean :meth:`removed_frac` over the steps since the last call (``None`` if there
        were none); syncs once, so call it at log time, not per step."""
        if not self._removed_steps:
            return None
        mean = float(self._removed_sum) / self._removed_steps
        self._removed_sum.zero_()
        self._removed_steps = 0
        return mean

    @property
    def last_stats(self) -> dict[str, torch.Tensor]:
        """Diagnostics of the last step as 0-d tensors (derived lazily; :meth:`step` never syncs).

        ``grad_norm`` (``||g||``), ``proj_norm`` (``||lambda||`` of eq. 13, before the skip test),
        ``kept_frac`` (``||applied lambda|| / ||g||``, 0 for a zero gradient), ``removed_frac``
        (``1 - kept_frac``: share of the gradient norm removed by the projection, 0 for a zero
        gradient), ``skipped`` (the direction was near zero and not enqueued), ``passes`` (Gram-Schmidt
        passes done: 0 for ``window=0``, 1 or 2) and ``window`` (the count after the step).
        """
        g_sq, lam_sq, keep = self._last
        removed = self.removed_frac()
        return {
            "grad_norm": g_sq.sqrt(),
            "proj_norm": lam_sq.sqrt(),
            "kept_frac": torch.where(g_sq > 0, 1.0 - removed, 0.0),
            "removed_frac": removed,
            "skipped": ~keep,
            "passes": torch.tensor(self._last_passes),
            "window": self._count.clone(),
        }

    # ------------------------------------------------------------------ (de)serialisation

    def state_dict(self) -> dict[str, Any]:
        """A snapshot (copies, not views): window rows, pointer, count, hyper-parameters, base state."""
        return {
            "window": self.window,
            "eps": self.eps,
            "reorth": self.reorth,
            "dirs": self._dirs[: self.window].clone(),
            "inv_sq": self._inv_sq[: self.window].clone(),
            "ptr": int(self._ptr),
            "count": int(self._count),
            "gram": self._gram.clone(),
            "pending": int(self._pending),
            "param_groups": [{k: v for k, v in g.items() if k != "params"} for g in self.param_groups],
            "base": None if self.base is None else copy.deepcopy(self.base.state_dict()),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["window"]) != self.window:
            raise ValueError(f"state has window {state['window']}, this optimizer {self.window}")
        if tuple(state["dirs"].shape) != (self.window, len(self.flat)):
            raise ValueError(f"state window shape {tuple(state['dirs'].shape)} does not match")
        if (state["base"] is None) != (self.base is None):
            raise ValueError("state and optimizer disagree on whether a base optimizer is used")
        self._dirs[: self.window].copy_(state["dirs"])
        self._dirs[self.window].zero_()
        self._inv_sq[: self.window].copy_(state["inv_sq"])
        self._inv_sq[self.window] = 0.0
        self._ptr.fill_(int(state["ptr"]))
        self._count.fill_(int(state["count"]))
        if "gram" in state:
            self._gram.copy_(state["gram"])
            self._pending.fill_(int(state["pending"]))
            self._pair[1].copy_(self._dirs[int(state["pending"])])
        else:  # a state saved before reorth="gram" existed: measure the window now
            active = (self._inv_sq > 0).to(torch.float64)
            self._gram.copy_(self._dirs @ self._dirs.t() * active.view(-1, 1) * active.view(1, -1))
            self._pending.fill_(self.window)
            self._pair[1].zero_()
        self.eps = float(state["eps"])
        self._eps_sq = self.eps**2
        self.reorth = state.get("reorth", self.reorth)
        if self.base is not None:
            # Deep copy: torch optimizers may keep the loaded tensors themselves as their state.
            self.base.load_state_dict(copy.deepcopy(state["base"]))
        else:
            for group, saved in zip(self.param_groups, state["param_groups"], strict=True):
                group.update(saved)

    # ------------------------------------------------------------------ helpers

    def _project_gram(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(g, lambda)`` in float64: ``g`` minus its projection onto the window's span.

        One product ``[g; l_p] @ G^T`` reads the window once and yields both ``G g`` and the Gram
        row of ``l_p``, the direction enqueued at the previous step (not yet measured; it is kept
        in row 1 of a ``(2, P)`` buffer, where this step's ``lambda`` is written). Solving
        ``M c = G g`` with the (diagonally scaled) Gram matrix ``M`` then gives the coefficients of
        the orthogonal projection even where round-off has left the window slightly non-orthogonal,
        so ``lambda = g - G^T c`` needs no second pass. For an exactly orthogonal window ``M`` is
        diagonal and ``c_l = g.l / l.l``: eq. 13.
        """
        dirs, gram, pending, pair = self._dirs, self._gram, self._pending.view(1), self._pair
        pair[0].copy_(g)
        active = (self._inv_sq > 0).to(torch.float64)  # window rows; 0 for empty and scratch rows
        both = torch.mm(pair, dirs.t()).to(torch.float64)
        row = both[1].mul_(active).mul_(active.index_select(0, pending))
        gram.index_copy_(0, pending, row.view(1, -1))
        gram.index_copy_(1, pending, row.view(-1, 1))
        scale = torch.where(active > 0, gram.diagonal().clamp_min(1e-300).rsqrt(), 0.0)
        system = gram * scale.view(-1, 1) * scale.view(1, -1) + torch.diag(1.0 - active)
        coef = torch.linalg.solve(system, both[0].mul_(scale)).mul_(scale).to(self.dtype)
        self._system, self._scale = system, scale  # for a second pass (float32 window)
        return pair[0], torch.addmv(pair[0], dirs.t(), coef, alpha=-1.0, out=pair[1])

    def _check_views(self) -> None:
        self.flat.check_views()
        ptr = self.flat.grad.untyped_storage().data_ptr()
        for p in self.flat.params:
            if p.grad is None or p.grad.untyped_storage().data_ptr() != ptr:
                raise RuntimeError("a parameter's .grad no longer views the flat gradient buffer")


class PackOGD(torch.optim.Optimizer):
    """Sliding-window OGD for a pack of ``seeds`` seeds stacked on each parameter's first axis:
    seed ``k``'s part of the flat gradient is projected against seed ``k``'s own window, as a
    single run's :class:`SlidingWindowOGD` projects its gradient (the same vector, the same ops:
    bit for bit), then one step takes all seeds (``base``, e.g. :class:`~nsrl.optim.FlatAdam`, or
    eq. 14's plain step). ``seed_state_dict(k)`` is what the single run's optimizer saves."""

    def __init__(self, params: Iterable[nn.Parameter], seeds: int, window: int = 10, lr: float = 3e-4,
                 base: Callable[..., torch.optim.Optimizer] | None = None, **ogd_kwargs: Any) -> None:
        params = list(params)
        self.base: torch.optim.Optimizer | None = base(params, lr=lr) if base is not None else None
        flat = getattr(self.base, "flat", None) if self.base is not None else FlatParams(params)
        if not isinstance(flat, FlatParams):
            raise TypeError("PackOGD's base must step a FlatParams buffer (FlatAdam)")
        self.flat, self.seeds = flat, seeds
        super().__init__(flat.params, {"lr": lr})
        if self.base is not None:
            self.param_groups = self.base.param_groups
        self.index = [flat.seed_index(k, seeds) for k in range(seeds)]
        # One projector per seed, on a buffer as long as that seed's part (its gradient is copied
        # in, projected, and copied back: the single run's vector, in the single run's order).
        self.projectors = [SlidingWindowOGD([nn.Parameter(torch.zeros(len(idx), device=flat.data.device))],
                                            window=window, lr=lr, **ogd_kwargs) for idx in self.index]

    def zero_grad(self, set_to_none: bool = True) -> None:
        del set_to_none  # the flat views must survive
        self.flat.zero_grad()

    @torch.no_grad()
    def step(self, closure: Callable[[], Any] | None = None) -> Any:  # type: ignore[override]
        assert closure is None, "PackOGD does not take a closure"
        g = self.flat.grad
        for idx, proj in zip(self.index, self.projectors, strict=True):
            proj.flat.grad.copy_(g[idx])
            proj.project()
            g[idx] = proj.flat.grad
        if self.base is not None:
            self.base.step()
        else:
            self.flat.data.add_(g, alpha=-self.param_groups[0]["lr"])  # eq. 14
        return None

    def seed_state_dict(self, k: int, seeds: int) -> dict[str, Any]:
        """Seed ``k``'s state: what :class:`SlidingWindowOGD` on that seed alone saves."""
        if seeds != self.seeds:
            raise ValueError(f"this pack has {self.seeds} seeds, not {seeds}")
        state = self.projectors[k].state_dict()
        state["param_groups"] = [{key: v for key, v in g.items() if key != "params"}
                                 for g in self.param_groups]
        seed_base = getattr(self.base, "seed_state_dict", None)
        state["base"] = None if self.base is None else copy.deepcopy(seed_base(k, seeds))  # type: ignore[misc]
        return state

    def load_seed_state_dict(self, k: int, seeds: int, state: dict[str, Any]) -> None:
        if (state["base"] is None) != (self.base is None):
            raise ValueError("state and optimizer disagree on whether a base optimizer is used")
        proj = self.projectors[k]  # a projector only: its own hyper-parameters stay
        own = [{key: v for key, v in g.items() if key != "params"} for g in proj.param_groups]
        proj.load_state_dict({**state, "base": None, "param_groups": own})
        if self.base is not None:
            self.base.load_seed_state_dict(k, seeds, state["base"])  # type: ignore[attr-defined]

    def pop_removed_mean(self, k: int) -> float | None:
        """Seed ``k``'s mean share of the gradient norm removed since the last call."""
        return self.projectors[k].pop_removed_mean()
