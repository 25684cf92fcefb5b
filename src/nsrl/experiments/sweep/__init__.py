"""``nsrl sweep SWEEP.toml --out DIR``: a grid of runs, resumable, on a local process pool.

A sweep file is a run config (everything ``--config`` accepts) plus a ``[grid]`` table whose keys
are dotted config paths and whose values are lists; every combination is one run, in its own
folder under ``DIR`` named from its grid values. Everything is checked before any run starts (an
unknown key, an empty list, a path that is no config setting, a value of the wrong type: one
line, exit status 2). ``DIR/sweep.toml`` records the resolved sweep. Rerunning the same command
goes on: finished runs are skipped, interrupted ones resume from their checkpoint; a failed run is
retried once, then reported, and never stops the others.

Each run is its own ``nsrl train`` process with one torch thread (two-thread runs sharing two
cores slow each other several-fold), ``workers`` of them at a time (default: one per core), on a
thread pool of the local machine, or as Ray tasks (``backend="ray"``: a local Ray instance, or a
cluster at ``address``; Ray schedules them and retries a failed one once).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from nsrl.errors import UsageError
from nsrl.experiments.sweep.local import cores, run_local, train_once
from nsrl.experiments.sweep.progress import Progress
from nsrl.experiments.sweep.ray import import_ray, run_on_ray
from nsrl.experiments.sweep.spec import (
    SWEEP_FILE,
    SweepRun,
    check_unchanged,
    expand,
    prepare,
    read_sweep,
    record,
    run_name,
    status,
)

__all__ = ["SWEEP_FILE", "Progress", "SweepRun", "check_backend", "check_unchanged", "cores", "execute",
           "expand", "prepare", "read_sweep", "record", "run_name", "status", "sweep", "train_once"]


def check_backend(backend: str, workers: int | None, address: str | None, pack: int = 1) -> None:
    if pack < 1:
        raise UsageError(f"--pack must be at least 1, got {pack}")
    if pack > 1 and backend != "local":
        raise UsageError("--pack is for --backend local (Ray runs each run as a task of its own)")
    if backend not in ("local", "ray"):
        raise UsageError(f"--backend must be local or ray, got {backend!r}")
    if address is not None and backend != "ray":
        raise UsageError("--address is for --backend ray")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    if backend == "ray":
        import_ray()  # a missing Ray is an error before anything is written


def sweep(path: Path, out: Path, backend: str = "local", workers: int | None = None,
          address: str | None = None, echo: Any = print, live: bool = False, pack: int = 1) -> dict[str, Any]:
    """Run (or go on with) the sweep in ``path`` under ``out``; returns what happened to each run."""
    check_backend(backend, workers, address, pack)
    runs = prepare(path, out)
    return execute(runs, backend, workers, address, echo, live, pack=pack) | {"out": str(out)}


def execute(runs: list[SweepRun], backend: str = "local", workers: int | None = None,
            address: str | None = None, echo: Any = print, live: bool = False,
            after: Callable[[SweepRun], None] | None = None, pack: int = 1) -> dict[str, Any]:
    """Train every run of ``runs`` not yet done (they are prepared and recorded); ``live``: a rich
    progress display (on a terminal) instead of a line per finished run; ``after(run)`` is called
    (in this thread) as each run ends, done or failed; ``pack``: new runs that differ only in their
    seed train up to that many to a process (agents that pack)."""
    todo = [r for r in runs if status(r) != "done"]
    results: dict[str, str] = {r.label: "done" for r in runs if r not in todo}
    with Progress(len(runs), len(runs) - len(todo), len(todo), echo, live) as progress:
        if backend == "local":
            k = workers or cores()
            packed = f", seeds in packs of up to {pack}" if pack > 1 else ""
            progress.line(f"sweep: {len(runs)} runs, {progress.done} already done, {len(todo)} to run,"
                          f" {k} at a time{packed}")
            results.update(run_local(todo, k, progress, after, pack))
        elif todo:  # nothing to run: no Ray instance to start
            results.update(run_on_ray(import_ray(), todo, workers, address, progress, after))
    return {"runs": results, "failed": progress.failed}


