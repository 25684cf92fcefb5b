"""What a sweep shows while it runs: a line per finished run, or a live rich display."""

from __future__ import annotations

import threading
import time
from typing import Any


class Progress:
    """Runs done / running / failed / left and an ETA: a line per finished run, or (``live``) a
    rich display that is redrawn in place, with failures printed above it."""

    def __init__(self, total: int, done: int, todo: int, echo: Any, live: bool = False) -> None:
        self.total, self.done, self.todo, self.echo = total, done, todo, echo
        self.count, self.failed, self.t0 = 0, 0, time.time()
        self.running: set[str] = set()
        self.ray_running: int | None = None  # Ray says how many tasks run, not which
        self.lock = threading.Lock()
        self.live: Any = None
        if live:
            from rich.live import Live

            self.live = Live(get_renderable=self.render, refresh_per_second=1, transient=False)

    def __enter__(self) -> Progress:
        if self.live is not None:
            self.live.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.live is not None:
            self.live.refresh()
            self.live.stop()

    @property
    def left(self) -> int:
        return self.todo - self.count

    def line(self, text: str) -> None:
        if self.live is not None:
            self.live.console.print(text)
        else:
            self.echo(text)

    def started(self, name: str) -> None:
        with self.lock:
            self.running.add(name)
        if self.live is not None:
            self.live.refresh()

    def stopped(self, name: str) -> None:
        """The run's process has ended (its result is counted by ``finished``, in the main thread)."""
        with self.lock:
            self.running.discard(name)

    def eta_min(self) -> float | None:
        if not self.count:
            return None
        return (time.time() - self.t0) / self.count * self.left / 60  # at the rate runs finished so far

    def summary(self) -> str:
        eta = self.eta_min()
        with self.lock:
            running = len(self.running) if self.ray_running is None else self.ray_running
        waiting = max(self.left - running, 0)
        return (f"{self.done + self.count - self.failed}/{self.total} done, {running} running,"
                f" {self.failed} failed, {waiting} left, ETA {'-' if eta is None else f'{eta:.0f} min'}")

    def render(self) -> Any:
        from rich.text import Text

        elapsed = (time.time() - self.t0) / 60
        text = Text(f"sweep: {self.summary()}, {elapsed:.0f} min so far", style="bold")
        with self.lock:
            names = sorted(self.running)
        for name in names:
            text.append(f"\n  running {name}", style="dim")
        return text

    def finished(self, name: str, rc: int, err: str, running: int | None = None) -> str:
        with self.lock:
            self.count += 1
            self.running.discard(name)  # already gone where its worker said ``stopped``
            if running is not None:
                self.ray_running = min(running, self.left)
        if rc != 0:
            self.failed += 1
            self.line(f"sweep: {name} failed twice: {err}")
        if self.live is not None:
            self.live.refresh()
        else:
            self.echo(f"sweep: {self.summary()}")
        return "done" if rc == 0 else f"failed: {err}"


