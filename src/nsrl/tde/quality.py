"""How good a TDE fit is, from what the fit itself sees: no true hidden values (the fit report).

The fit knows which fixed task each of its transitions came from, but not the task's hidden
value. So it can measure how much of ``v``'s spread the task identity explains (its
``task_share``: a decomposition whose ``v`` carries the task and not the transition scores near
1) and how little of ``u``'s (the paper's time-invariant code should not tell tasks apart), and
how well the auto-encoder rebuilds transitions it did not train on. ``docs/tde.md`` shows how
these track the probe's R^2 against the true values across many fits.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from nsrl.tde.losses import rms_norm
from nsrl.tde.networks import TDEModel
from nsrl.tde.probe import crossfit_predictions, encode_all


def task_share(z_NMD: np.ndarray | torch.Tensor) -> float:
    """Share of the spread of codes ``z`` (tasks x transitions x dims) that the task explains:
    ``1 - sum_d mean_n var_m z / sum_d var_nm z`` (1: each task one point; 0: tasks look alike)."""
    z = torch.as_tensor(z_NMD, dtype=torch.float64)
    total = z.reshape(-1, z.shape[-1]).var(dim=0).sum()
    if not float(total) > 0:
        return 0.0
    within = z.var(dim=1).mean(dim=0).sum()
    return float(1.0 - within / total)


def weakest_axis_share(z_NMD: np.ndarray | torch.Tensor, axes: int | None = None) -> float:
    """:func:`task_share` along the weakest of the ``axes`` leading principal axes of the tasks' mean
    codes (default: all of ``z``'s dimensions). Fixed tasks drawn over an H-dimensional hidden box
    differ along H directions, so a code that holds all of the hidden parameters tells the tasks
    apart along each of its H leading axes; a code that lost a direction (two dimensions of ``v``
    folded onto one) tells them apart along one axis only, and its weakest share is low where its
    overall share can still be high. Needs the tasks' identity, no hidden value."""
    z = torch.as_tensor(z_NMD, dtype=torch.float64).numpy()
    means = z.mean(axis=1)  # (N, D)
    if len(means) < 2:
        return 0.0
    _, vecs = np.linalg.eigh(np.cov(means.T).reshape(z.shape[-1], z.shape[-1]))
    k = z.shape[-1] if axes is None else max(1, min(int(axes), z.shape[-1]))
    shares = []
    for j in range(z.shape[-1] - k, z.shape[-1]):  # eigh sorts ascending: the k leading axes last
        proj = z @ vecs[:, j]  # (N, M)
        total = proj.var()
        shares.append(float(proj.mean(axis=1).var() / total) if total > 0 else 0.0)
    return min(shares)


@torch.no_grad()
def fit_quality(model: TDEModel, tau_NMT: np.ndarray | torch.Tensor, seed: int = 0) -> dict[str, Any]:
    """The fit report's numbers on transitions ``tau_NMT`` (raw, tasks x transitions x T) of known
    task identity; none needs a true hidden value.

    - ``v_task_share``, ``u_task_share``: :func:`task_share` of ``v`` and of ``u``;
    - ``v_min_share``: :func:`weakest_axis_share` of ``v`` along its leading axes, as many as the
      model has hidden parameters;
    - ``ae``, ``recon``, ``swap``: RMS errors (normalised units) of ``dec(u, v)``, ``dec(u, 0)`` and
      ``dec(u, v')`` with ``v'`` the code of another transition of the same task.
    """
    tau = torch.as_tensor(tau_NMT, dtype=torch.float32)
    n, m, t = tau.shape
    x_BT = model.normalizer(tau.reshape(n * m, t))
    u_BU, v_BV = model.encoder(x_BT)
    rng = np.random.default_rng([int(seed), 0x9A1])
    other = torch.from_numpy((np.arange(m) + rng.integers(1, m, size=(n, m))) % m).reshape(-1)
    rows = torch.arange(n).repeat_interleave(m) * m + other
    dec = model.decoder
    return {
        "v_task_share": task_share(v_BV.reshape(n, m, -1)),
        "v_min_share": weakest_axis_share(v_BV.reshape(n, m, -1), len(model.hidden_names) or None),
        "u_task_share": task_share(u_BU.reshape(n, m, -1)),
        "ae": float(rms_norm(dec(u_BU, v_BV), x_BT)),
        "recon": float(rms_norm(dec.invariant(u_BU), x_BT)),
        "swap": float(rms_norm(dec(u_BU, v_BV[rows]), x_BT)),
        "tasks": n, "transitions": m,
    }


def pooled_r2(y_NMY: np.ndarray, pred_NMY: np.ndarray) -> float:
    """Share of ``y``'s total variance (all dimensions pooled) that ``pred`` explains."""
    y, p = y_NMY.reshape(-1, y_NMY.shape[-1]), pred_NMY.reshape(-1, y_NMY.shape[-1])
    return float(1.0 - ((y - p) ** 2).sum() / max(((y - y.mean(axis=0)) ** 2).sum(), 1e-12))


def v_linear(model: TDEModel, tau_NMT: np.ndarray, folds: int = 5) -> float:
    """How well a linear map of a task's mean ``v`` predicts the task's mean (normalised)
    transition, cross-fitted over tasks (``tau_NMT``: raw transitions of fixed tasks, whose hidden
    values are not needed). Where the hidden value moves the transitions' means along a line (a
    current or a wind adds to the motion), a ``v`` linear in the value scores high, a bent one not."""
    flat = tau_NMT.reshape(-1, tau_NMT.shape[-1])
    with torch.no_grad():
        x = model.normalizer(torch.from_numpy(np.ascontiguousarray(flat, dtype=np.float32))).numpy()
    _, v = encode_all(model, flat)
    n, m = tau_NMT.shape[:2]
    x_N1X = x.reshape(n, m, -1).mean(axis=1, keepdims=True).astype(np.float64)
    v_N1V = v.reshape(n, m, -1).mean(axis=1, keepdims=True)
    return pooled_r2(x_N1X, crossfit_predictions(v_N1V, x_N1X, folds))


def consensus(vs_NMV: list[np.ndarray], folds: int = 5) -> list[float]:
    """For each of several fits' codes ``v`` of the same transitions: the mean over the other fits
    of how well each linearly predicts the other (cross-fitted over tasks, both ways)."""
    out = []
    for a, va in enumerate(vs_NMV):
        scores = [0.5 * (pooled_r2(vb, crossfit_predictions(va, vb, folds))
                         + pooled_r2(va, crossfit_predictions(vb, va, folds)))
                  for b, vb in enumerate(vs_NMV) if b != a]
        out.append(float(np.mean(scores)) if scores else float("nan"))
    return out
