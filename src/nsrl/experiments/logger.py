"""Run outputs: ``metrics.csv`` rows, TensorBoard scalars, and progress on the terminal."""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path
from typing import Any, TextIO

METRIC_COLUMNS = ["step", "episode", "return", "length", "phase", "wall_time"]


class MetricsCSV:
    """Append-only ``metrics.csv``; one row per finished training episode or evaluation.

    ``rows`` counts data rows, so a resumed run can cut the file back to its checkpoint.
    """

    def __init__(self, path: Path, keep_rows: int | None = None) -> None:
        self.path = path
        if keep_rows is None or not path.exists():
            with open(path, "w", newline="") as f:
                csv.writer(f).writerow(METRIC_COLUMNS)
            self.rows = 0
        else:
            self.rows = truncate_rows(path, keep_rows)
        self._f: TextIO = open(path, "a", newline="")  # noqa: SIM115 (closed in close())
        self._w = csv.writer(self._f)

    def write(self, step: int, episode: int, ret: float, length: int, phase: str, wall: float) -> None:
        self._w.writerow([step, episode, f"{ret:.6g}", length, phase, f"{wall:.2f}"])
        self._f.flush()  # a row survives a SIGKILL a moment later
        self.rows += 1

    def close(self) -> None:
        self._f.close()


def truncate_rows(path: Path, keep: int) -> int:
    """Cut ``path`` to its header plus the first ``keep`` data rows; returns the rows kept."""
    lines = path.read_text().splitlines(keepends=True)
    kept = lines[: 1 + keep]
    # A row torn by a kill has no newline: drop it.
    if kept and not kept[-1].endswith("\n"):
        kept = kept[:-1]
    path.write_text("".join(kept))
    return len(kept) - 1


class Progress:
    """A rich progress bar on a terminal; plain log lines when output is piped or in CI."""

    def __init__(self, total: int, start: int, stream: TextIO | None = None) -> None:
        self.total, self.start = total, start
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.last_return: float | None = None
        self._bar: Any = None
        if self.stream.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, TextColumn, TimeRemainingColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn("[bold]train"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total} steps"),
                TextColumn("{task.fields[sps]:.0f} steps/s"),
                TextColumn("return {task.fields[ret]}"),
                TimeRemainingColumn(),
                console=Console(file=self.stream),
                transient=False,
            )
            self._task = self._bar.add_task("train", total=total, completed=start, sps=0.0, ret="-")
            self._bar.start()

    def steps_per_second(self, step: int) -> float:
        return (step - self.start) / max(time.perf_counter() - self.t0, 1e-9)

    def update(self, step: int) -> None:
        sps = self.steps_per_second(step)
        ret = "-" if self.last_return is None else f"{self.last_return:.1f}"
        if self._bar is not None:
            self._bar.update(self._task, completed=step, sps=sps, ret=ret)
        else:
            eta = (self.total - step) / max(sps, 1e-9)
            print(
                f"step {step}/{self.total} | {sps:.0f} steps/s | last return {ret} | ETA {eta:.0f}s",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


class TensorBoard:
    """Namespaced scalars (``train/critic_loss``, ``episode/return``) to TensorBoard events."""

    def __init__(self, folder: Path, purge_step: int | None) -> None:
        from torch.utils.tensorboard import SummaryWriter  # imported late: it is slow to import

        self._w = SummaryWriter(str(folder), purge_step=purge_step)

    def scalars(self, values: dict[str, float], step: int) -> None:
        for k, v in values.items():
            self._w.add_scalar(k, v, step)

    def close(self) -> None:
        self._w.close()
