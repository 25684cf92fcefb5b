"""The fit's loss logs: window averages of named losses (its progress shows through :mod:`nsrl.progress`)."""

from __future__ import annotations


class LossLog:
    """Window averages of named losses, appended to ``report['losses'][prefix/name]`` every few steps.

    ``tags`` (e.g. ``{"pair": 3}``) are appended alongside each window's averages.
    """

    def __init__(self, losses: dict[str, list[float]], prefix: str, every: int,
                 tags: dict[str, float] | None = None) -> None:
        self.losses, self.prefix, self.every, self.tags = losses, prefix, every, tags or {}
        self._sums: dict[str, float] = {}
        self._n = 0

    def add(self, values: dict[str, float]) -> dict[str, float] | None:
        """Add one step's values; returns the window's averages when a window closes."""
        for k, v in values.items():
            self._sums[k] = self._sums.get(k, 0.0) + v
        self._n += 1
        if self._n < self.every:
            return None
        return self.flush()

    def flush(self) -> dict[str, float] | None:
        """Log the open window's averages now (at the end of a phase); ``None`` if it is empty."""
        if not self._n:
            return None
        means = {k: s / self._n for k, s in self._sums.items()}
        for k, v in {**means, **self.tags}.items():
            self.losses.setdefault(f"{self.prefix}/{k}", []).append(float(v))
        self._sums, self._n = {}, 0
        return means


def fmt_means(means: dict[str, float] | None) -> str:
    return "" if not means else " ".join(f"{k} {v:.3f}" for k, v in means.items())


# -- phase 2: CycleGAN ---------------------------------------------------------------------------
