"""The fit's phases on screen: a bar per phase on a terminal, plain lines otherwise."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO


class PhaseProgress:
    """One rich progress bar per phase on a terminal; about ten plain lines per phase otherwise."""

    def __init__(self, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self._rich: Any = None
        if enabled and self.stream.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._rich = Progress(
                TextColumn("[bold]{task.description:<18}"), BarColumn(), MofNCompleteColumn(),
                TimeElapsedColumn(), TextColumn("{task.fields[info]}"), console=Console(file=self.stream),
            )

    @contextmanager
    def phase(self, name: str, total: int) -> Iterator[Any]:
        """Yields ``advance(n=1, info="")``."""
        if self._rich is not None:
            self._rich.start()
            task = self._rich.add_task(name, total=total, info="")

            def advance(n: int = 1, info: str = "") -> None:
                self._rich.update(task, advance=n, info=info)

            try:
                yield advance
            finally:
                self._rich.stop()
            return
        done, every, t0 = [0], max(total // 10, 1), time.perf_counter()

        def advance_plain(n: int = 1, info: str = "") -> None:
            done[0] += n
            if self.enabled and (done[0] % every < n or done[0] == total):
                print(f"tde {name}: {done[0]}/{total} ({time.perf_counter() - t0:.0f}s) {info}".rstrip(),
                      file=self.stream, flush=True)

        yield advance_plain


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
