"""nsrl's plotting: learning curves from run folders, one line per agent with the one kind of
interval band every figure draws (mean over seeds, 95% bootstrap band: :func:`draw_band`)."""

from __future__ import annotations

import csv
import tomllib
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from nsrl.errors import UsageError
from nsrl.experiments import stats


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_band(ax: Any, x: np.ndarray, curves_KT: np.ndarray, label: str, color: str | None = None,
              alpha: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mean of ``K`` seeds' curves and its 95% bootstrap band (:func:`stats.curve_band`) on
    ``ax``, labelled ``label (n=K)``; the band is drawn where ``K > 1``. Returns ``(mean, lo, hi)``."""
    mean, lo, hi = stats.curve_band(curves_KT)  # bins before a run's first row: blank
    line = ax.plot(x, mean, label=f"{label} (n={len(curves_KT)})", color=color)[0]
    if len(curves_KT) > 1:
        ax.fill_between(x, lo, hi, alpha=alpha, color=line.get_color())
    return mean, lo, hi


def read_metrics(run: Path, phase: str = "train") -> tuple[np.ndarray, np.ndarray]:
    """``(step, return)`` arrays of one run's rows of ``phase``."""
    path = run / "metrics.csv"
    if not path.is_file():
        raise UsageError(f"{run} holds no metrics.csv")
    return read_metrics_file(path, phase)


def read_metrics_file(path: Path, phase: str = "train") -> tuple[np.ndarray, np.ndarray]:
    """``(step, return)`` arrays of the rows of ``phase`` in a ``metrics.csv``-shaped file."""
    steps, returns = [], []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row.get("phase", "train") == phase:
                steps.append(int(row["step"]))
                returns.append(float(row["return"]))
    return np.asarray(steps), np.asarray(returns)


def run_label(run: Path) -> str:
    cfg_path = run / "config.toml"
    if cfg_path.is_file():
        return str(tomllib.loads(cfg_path.read_text()).get("agent", run.name))
    return run.name


def binned_curve(steps: np.ndarray, returns: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean episode return per step bin, carried forward over bins with no finished episode."""
    idx = np.clip(np.searchsorted(edges, steps, side="right") - 1, 0, len(edges) - 2)
    curve = np.full(len(edges) - 1, np.nan)
    for b in range(len(edges) - 1):
        sel = returns[idx == b]
        if sel.size:
            curve[b] = sel.mean()
        elif b > 0:
            curve[b] = curve[b - 1]
    return curve


def plot_runs(
    runs: list[Path], out: Path, title: str | None = None, phase: str = "train", bins: int = 40,
    labels: dict[Path, str] | None = None,
) -> Path:
    """Plot runs grouped by agent (or by ``labels[run]`` where given): mean over seeds and its 95%
    bootstrap band (:func:`nsrl.experiments.stats.curve_band`)."""
    if out.suffix.lower() != ".png":
        raise UsageError(f"--out must be a .png file, got {out}")
    for r in runs:
        if not r.is_dir():
            raise UsageError(f"run folder {str(r)!r} not found")
    data = {r: read_metrics(r, phase) for r in runs}
    if all(len(s) == 0 for s, _ in data.values()):
        raise UsageError(f"no {phase} rows in the given runs yet")
    plt = pyplot()
    max_step = max(int(s.max()) for s, _ in data.values() if len(s))
    edges = np.linspace(0, max_step, bins + 1)
    groups: dict[str, list[np.ndarray]] = defaultdict(list)
    for r, (s, ret) in data.items():
        if len(s):
            label = (labels or {}).get(r) or run_label(r)
            groups[label].append(binned_curve(s, ret, edges))
    centers = (edges[:-1] + edges[1:]) / 2
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label, curves in groups.items():
        draw_band(ax, centers, np.vstack(curves), label, alpha=0.25)
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"{phase} episode return")
    ax.set_title(title or "learning curves (mean over seeds, 95% bootstrap band)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
