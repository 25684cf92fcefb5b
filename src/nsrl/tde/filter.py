"""Inference over more than one transition: a running estimate of ``v`` that restarts at a change.

One transition is a noisy view of the task (``docs/tde.md``), while a task lasts about
``1 / change_prob`` steps. :class:`VFilter` averages the ``v`` of the last ``window`` transitions
of an episode, and starts afresh when a new ``v`` lies more than ``reset_z`` noise deviations from
the running mean on any dimension (a detected change: the new task's ``v`` then is not averaged
with the old task's). The noise deviation is the within-task spread of ``v`` that the fit itself
measured on its fixed tasks (``TDEModel.v_noise_std``), so nothing here uses true hidden values.

``window=1`` is the paper's one-transition inference, unchanged.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from nsrl.errors import UsageError


class VFilter:
    """Mean of the recent ``v`` within an episode, restarted at a detected change.

    Example:
        >>> f = VFilter(window=3, reset_z=3.0, noise_std=[1.0])
        >>> [float(f.update(np.array([x]))[0]) for x in (0.0, 1.0, 2.0, 9.0)]
        [0.0, 0.5, 1.0, 9.0]
    """

    def __init__(self, window: int, reset_z: float = 0.0, noise_std: Sequence[float] | None = None) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise UsageError(f"tde.filter_window must be a positive integer, got {window!r}")
        if not reset_z >= 0:
            raise UsageError(f"tde.filter_reset_z must be >= 0 (0 = never restart), got {reset_z!r}")
        self.window, self.reset_z = window, float(reset_z)
        self.noise_std = None if noise_std is None else np.maximum(np.asarray(noise_std, np.float64), 1e-8)
        self._recent: deque[np.ndarray] = deque(maxlen=window)
        self._sum: np.ndarray | None = None
        self.restarts = 0

    def reset(self) -> None:
        """A new episode: forget every earlier ``v``."""
        self._recent.clear()
        self._sum = None

    def update(self, v_V: np.ndarray) -> np.ndarray:
        """Take the ``v`` of the latest transition; return the running estimate (float32)."""
        v = np.asarray(v_V, dtype=np.float64).reshape(-1)
        if self._recent and self.reset_z > 0 and self.noise_std is not None:
            mean = self._sum / len(self._recent)  # type: ignore[operator]
            if np.any(np.abs(v - mean) > self.reset_z * self.noise_std):
                self.reset()
                self.restarts += 1
        if len(self._recent) == self.window:
            self._sum = self._sum - self._recent[0]  # type: ignore[operator]
        self._recent.append(v)
        self._sum = v.copy() if self._sum is None else self._sum + v
        return (self._sum / len(self._recent)).astype(np.float32)

    def run(self, v_TV: np.ndarray, starts_T: np.ndarray | None = None) -> np.ndarray:
        """The estimates along a sequence of ``v`` (``starts_T`` marks where episodes begin)."""
        out = np.empty(v_TV.shape, dtype=np.float32)
        self.reset()
        for t, v in enumerate(v_TV):
            if starts_T is not None and starts_T[t]:
                self.reset()
            out[t] = self.update(v)
        return out
