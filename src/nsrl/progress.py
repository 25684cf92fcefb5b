"""Every long job's progress on screen, shown one way: training, the TDE fit and sweeps.

On a terminal a rich bar per task (count, elapsed, time left, a line of detail); otherwise plain
lines (a log file, CI), each ``name: done/total unit, detail, ETA ..., ... so far``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TextIO


def fmt_seconds(s: float | None) -> str:
    """``42s``, ``7 min``, ``2.5 h`` (``-`` when unknown)."""
    if s is None:
        return "-"
    if s < 120:
        return f"{s:.0f}s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


class Task:
    """One job's count (see :meth:`Display.task`); its rate and ETA count only what this process did."""

    def __init__(self, display: Display, name: str, total: int, completed: int, unit: str,
                 lines: int | None) -> None:
        self.display, self.name, self.total, self.unit = display, name, total, unit
        self.completed = self.start = completed
        self.every = None if lines is None else max(total // max(lines, 1), 1)
        self.info = ""
        self.t0 = time.perf_counter()
        self._id: Any = None

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    @property
    def rate(self) -> float:
        """Units per second since the task began here."""
        return (self.completed - self.start) / max(self.elapsed, 1e-9)

    def eta(self) -> float | None:
        """Seconds left at the rate so far (``None`` before any progress)."""
        if self.completed <= self.start:
            return None
        return max(self.total - self.completed, 0) / max(self.rate, 1e-12)

    def line(self) -> str:
        info = f", {self.info}" if self.info else ""
        return (f"{self.name}: {self.completed}/{self.total} {self.unit}{info},"
                f" ETA {fmt_seconds(self.eta())}, {fmt_seconds(self.elapsed)} so far")

    def update(self, completed: int | None = None, info: str | Callable[[Task], str] | None = None,
               advance: int = 0) -> None:
        """Set (``completed``) or add to (``advance``) the count, and the detail text (or a function
        of the task that gives it, called after the count is set, e.g. to show the rate). Plain
        output prints a line per update, or (``lines``) as the count crosses each ``total/lines``."""
        before = self.completed
        self.completed = (self.completed if completed is None else completed) + advance
        if info is not None:
            self.info = info(self) if callable(info) else info
        d = self.display
        if d._rich is not None:
            d._rich.update(self._id, completed=self.completed, info=self.info)
        elif d.enabled and (self.every is None or self.completed == self.total
                            or self.completed // self.every > before // self.every):
            d.echo(self.line())

    def advance(self, n: int = 1, info: str = "") -> None:
        self.update(info=info or None, advance=n)


class Display:
    """Where the tasks show: ``live`` (default: whether ``stream`` is a terminal) draws rich bars on
    ``stream``; otherwise lines go to ``echo`` (default: ``stream``, stderr). ``enabled=False``
    shows nothing."""

    def __init__(self, stream: TextIO | None = None, echo: Callable[[str], Any] | None = None,
                 live: bool | None = None, enabled: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.echo = echo or (lambda text: print(text, file=self.stream, flush=True))
        self.enabled = enabled
        self._rich: Any = None
        self._open = 0
        if enabled and (self.stream.isatty() if live is None else live):
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._rich = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[unit]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"), console=Console(file=self.stream), transient=False,
            )

    def print(self, text: str) -> None:
        """A line of its own (above the bars on a terminal)."""
        if not self.enabled:
            return
        if self._rich is not None:
            self._rich.console.print(text)
        else:
            self.echo(text)

    @contextmanager
    def task(self, name: str, total: int, completed: int = 0, unit: str = "steps",
             lines: int | None = None) -> Iterator[Task]:
        """A task counting to ``total``; ``lines``: in plain output about that many lines in all
        (``None``: one per update)."""
        task = Task(self, name, total, completed, unit, lines)
        if self._rich is not None:
            if not self._open:
                self._rich.start()
            self._open += 1
            task._id = self._rich.add_task(name, total=total, completed=completed, unit=unit, info="")
        try:
            yield task
        finally:
            if self._rich is not None:
                self._rich.refresh()
                self._open -= 1
                if not self._open:
                    self._rich.stop()  # prints the bars once more; a later task starts without them
                    for task_id in list(self._rich.task_ids):
                        self._rich.remove_task(task_id)
