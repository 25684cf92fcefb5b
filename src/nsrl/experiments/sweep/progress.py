"""A sweep's count of runs (done, running, failed, left), shown by :mod:`nsrl.progress`: a line per
finished run, or a live bar on a terminal, with failures printed above it."""

from __future__ import annotations

import contextlib
import threading
from typing import Any

from nsrl.progress import Display


class Progress:
    """Runs finished (done or failed) / running / failed / left, and an ETA at the rate runs have
    finished so far."""

    def __init__(self, total: int, done: int, todo: int, echo: Any, live: bool = False) -> None:
        self.total, self.done, self.todo = total, done, todo
        self.count, self.failed = 0, 0
        self.running: set[str] = set()
        self.ray_running: int | None = None  # Ray says how many tasks run, not which
        self.lock = threading.Lock()
        self.display = Display(echo=echo, live=live)
        self._task: Any = None

    def __enter__(self) -> Progress:
        self._stack = contextlib.ExitStack()
        self._task = self._stack.enter_context(self.display.task("sweep", self.total, completed=self.done,
                                                                 unit="runs"))
        self._task.info = self.detail()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stack.close()

    @property
    def left(self) -> int:
        return self.todo - self.count

    def line(self, text: str) -> None:
        self.display.print(text)

    def detail(self) -> str:
        """``1 running, 0 failed, 2 left`` (and the running runs' names on a live display)."""
        with self.lock:
            running = len(self.running) if self.ray_running is None else self.ray_running
            names = sorted(self.running)
        text = f"{running} running, {self.failed} failed, {max(self.left - running, 0)} left"
        if self.display._rich is not None and names:
            text += " (" + ", ".join(names) + ")"
        return text

    def _show(self, line: bool) -> None:
        """Redraw; ``line``: also a plain line (one per finished run)."""
        if self._task is None:
            return
        if line or self.display._rich is not None:
            self._task.update(self.done + self.count, self.detail())  # finished: done or failed

    def started(self, name: str) -> None:
        with self.lock:
            self.running.add(name)
        self._show(line=False)

    def stopped(self, name: str) -> None:
        """The run's process has ended (its result is counted by ``finished``, in the main thread)."""
        with self.lock:
            self.running.discard(name)

    def finished(self, name: str, rc: int, err: str, running: int | None = None) -> str:
        with self.lock:
            self.count += 1
            self.running.discard(name)  # already gone where its worker said ``stopped``
            if running is not None:
                self.ray_running = min(running, self.left)
        if rc != 0:
            self.failed += 1
            self.line(f"sweep: {name} failed twice: {err}")
        self._show(line=True)
        return "done" if rc == 0 else f"failed: {err}"
