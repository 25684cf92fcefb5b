"""The local backend: each run one ``nsrl train`` process, ``workers`` at a time."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed

from nsrl.experiments.sweep.progress import Progress
from nsrl.experiments.sweep.spec import SweepRun, status


def die_with_parent() -> None:
    """In a run's process (Linux): end it when the sweep's process ends, even by SIGKILL, so that a
    rerun never finds the run still going in a second process."""
    import ctypes
    import signal

    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def train_argv(run: SweepRun) -> list[str]:
    """The ``nsrl`` arguments that start ``run``, or resume it."""
    if status(run) == "new":
        return ["train", "--config", str(run.config_file), "--out", str(run.out)]
    # with the sweep's step target, which may have grown since the run started
    return ["train", "--resume", str(run.out), "--steps", str(run.config.train.steps)]


def last_line(stderr: str) -> str:
    """What a run's failure is reported by: the last line it wrote to stderr."""
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def train_once(run: SweepRun) -> tuple[int, str]:
    """One ``nsrl train`` process for ``run`` (start or resume); ``(exit status, last error line)``."""
    cmd = train_argv(run)
    env = {**os.environ, "OMP_NUM_THREADS": str(run.config.train.threads or 1)}
    proc = subprocess.run([sys.executable, "-m", "nsrl.cli", *cmd], capture_output=True, text=True, env=env,
                          preexec_fn=die_with_parent if sys.platform == "linux" else None)
    return proc.returncode, last_line(proc.stderr)


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def attempt(run: SweepRun, progress: Progress) -> tuple[SweepRun, int, str]:
    """The run, and once more if it fails (a crash or a kill resumes from its checkpoint)."""
    progress.started(run.label)
    try:
        rc, err = train_once(run)
        if rc != 0:
            rc, err = train_once(run)
    finally:
        progress.stopped(run.label)
    return run, rc, err


def run_local(todo: list[SweepRun], workers: int, progress: Progress,
              after: Callable[[SweepRun], None] | None = None) -> dict[str, str]:
    """Every run of ``todo`` on a thread pool of ``workers`` processes at a time."""
    results: dict[str, str] = {}
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(attempt, r, progress) for r in todo]
        for fut in as_completed(futures):
            run, rc, err = fut.result()
            results[run.label] = progress.finished(run.label, rc, err)
            if after is not None:
                after(run)
    return results
