"""The local backend: each run one ``nsrl train`` process, ``workers`` at a time."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed

from nsrl.agents import PACKS
from nsrl.experiments.config import seedless
from nsrl.experiments.sweep.progress import Progress
from nsrl.experiments.sweep.spec import SweepRun, status
from nsrl.tde.store import STORE_ENV

#: The folder beside a sweep's runs where they share their TDE fits.
FITS_DIR = "tde_fits"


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


def run_environ(run: SweepRun) -> dict[str, str]:
    """The environment of ``run``'s process: one torch thread unless its config says more, and the
    TDE fits shared by the runs beside it in ``tde_fits/`` (:mod:`nsrl.tde.store`; a
    ``NSRL_TDE_FITS`` already set, empty included, is kept)."""
    env = {**os.environ, "OMP_NUM_THREADS": str(run.config.train.threads or 1)}
    env.setdefault(STORE_ENV, str(run.out.parent / FITS_DIR))
    return env


def train_once(run: SweepRun) -> tuple[int, str]:
    """One ``nsrl train`` process for ``run`` (start or resume); ``(exit status, last error line)``."""
    cmd = train_argv(run)
    env = run_environ(run)
    proc = subprocess.run([sys.executable, "-m", "nsrl.cli", *cmd], capture_output=True, text=True, env=env,
                          preexec_fn=die_with_parent if sys.platform == "linux" else None)
    return proc.returncode, last_line(proc.stderr)


def train_pack_once(runs: list[SweepRun]) -> tuple[int, str]:
    """One process training the new ``runs`` (they differ only in their seed) as one pack."""
    args = [str(a) for r in runs for a in (r.config_file, r.out)]
    env = run_environ(runs[0])
    cmd = [sys.executable, "-m", "nsrl.experiments.sweep.pack_worker", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env,
                          preexec_fn=die_with_parent if sys.platform == "linux" else None)
    return proc.returncode, last_line(proc.stderr)


def packs(todo: list[SweepRun], k: int) -> list[list[SweepRun]]:
    """``todo`` as jobs: new runs of an agent that packs whose configs differ only in their seed go
    in packs of up to ``k``; every other run (one to resume, an agent that does not pack) alone."""
    jobs: list[list[SweepRun]] = []
    groups: dict[str, list[SweepRun]] = {}
    for run in todo:
        if k <= 1 or status(run) != "new" or run.config.agent not in PACKS:
            jobs.append([run])
            continue
        groups.setdefault(seedless(run.config), []).append(run)
    for group in groups.values():
        jobs += [group[i:i + k] for i in range(0, len(group), k)]
    return jobs


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def attempt(job: list[SweepRun], progress: Progress) -> list[tuple[SweepRun, int, str]]:
    """The job's runs (one, or a pack), and once more, alone, each run that failed (a crash or a
    kill resumes from its checkpoint)."""
    for run in job:
        progress.started(run.label)
    try:
        if len(job) == 1:
            rc, err = train_once(job[0])
            outcomes = [(job[0], rc, err)]
        else:
            rc, err = train_pack_once(job)
            outcomes = [(run, 0 if status(run) == "done" else rc or 1, err) for run in job]
        return [(run, *((rc, err) if rc == 0 else train_once(run))) for run, rc, err in outcomes]
    finally:
        for run in job:
            progress.stopped(run.label)


def run_local(todo: list[SweepRun], workers: int, progress: Progress,
              after: Callable[[SweepRun], None] | None = None, pack: int = 1) -> dict[str, str]:
    """Every run of ``todo`` on a thread pool of ``workers`` processes at a time; runs that differ
    only in their seed train ``pack`` to a process (:func:`packs`)."""
    results: dict[str, str] = {}
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(attempt, job, progress) for job in packs(todo, pack)]
        for fut in as_completed(futures):
            for run, rc, err in fut.result():
                results[run.label] = progress.finished(run.label, rc, err)
                if after is not None:
                    after(run)
    return results
