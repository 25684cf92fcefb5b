"""Helpers nsrl's own envs share: keyword checks with one-line errors, and raster drawing."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nsrl.errors import UsageError


def check_number(name: str, value: Any, integer: bool = False, zero_ok: bool = False) -> Any:
    """A finite number > 0 (>= 0 with ``zero_ok``), else a UsageError that names the keyword."""
    ok = isinstance(value, int | np.integer) if integer else isinstance(value, int | float | np.number)
    if isinstance(value, bool) or not ok or not math.isfinite(value) or value < (0 if zero_ok else 1e-12):
        kind = "an integer" if integer else "a number"
        raise UsageError(f"{name} must be {kind} {'>=' if zero_ok else '>'} 0, got {value!r}")
    return int(value) if integer else float(value)


def check_range(name: str, value: Any, low: float, high: float) -> tuple[float, float]:
    """A pair ``(lo, hi)`` with ``low <= lo <= hi <= high``."""
    try:
        lo, hi = (float(x) for x in value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a pair (low, high), got {value!r}") from None
    if not low <= lo <= hi <= high:
        raise UsageError(f"{name}=({lo:g}, {hi:g}) must satisfy {low:g} <= low <= high <= {high:g}")
    return lo, hi


def fill_circle(img: np.ndarray, cx: float, cy: float, r: float, color: tuple[int, int, int]) -> None:
    """Paint a filled disc (pixel coordinates, y down) into ``img`` in place."""
    h, w, _ = img.shape
    x0, x1 = max(int(cx - r), 0), min(int(cx + r) + 2, w)
    y0, y1 = max(int(cy - r), 0), min(int(cy + r) + 2, h)
    if x0 < x1 and y0 < y1:
        yy, xx = np.ogrid[y0:y1, x0:x1]
        img[y0:y1, x0:x1][(xx - cx) ** 2 + (yy - cy) ** 2 <= max(r, 1.0) ** 2] = color
