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

import copy
import itertools
import os
import re
import socket
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from nsrl.agents import AGENTS
from nsrl.errors import UsageError
from nsrl.experiments.config import (
    RunConfig,
    added_keys_missing,
    dump_config,
    from_dict,
    load_config,
    read_settings,
    set_dotted,
    to_dict,
)
from nsrl.experiments.run_folder import RunFolder
from nsrl.experiments.runner import validate

SWEEP_FILE = "sweep.toml"


@dataclass
class SweepRun:
    name: str
    values: dict[str, Any]
    config: RunConfig
    out: Path
    label: str = ""  # how progress and results name it (default: its name)

    def __post_init__(self) -> None:
        self.label = self.label or self.name

    @property
    def config_file(self) -> Path:
        """Where the sweep records this run's config (what a new run starts from)."""
        return self.out.parent / "configs" / f"{self.name}.toml"


def read_sweep(path: Path) -> tuple[dict[str, Any], dict[str, list[Any]]]:
    """``(base config data, grid)`` of a sweep file; one-line errors for a bad file or grid."""
    if not path.is_file():
        raise UsageError(f"sweep file {str(path)!r} not found")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"malformed TOML in {path}: {e}") from None
    grid = data.pop("grid", None)
    if not isinstance(grid, dict) or not grid:
        raise UsageError(f"{path}: a sweep needs a [grid] table of config paths and lists of values")
    for key, values in grid.items():
        if not isinstance(values, list):
            raise UsageError(f"{path}: grid key {key!r} must be a list of values, got {values!r}")
        if not values:
            raise UsageError(f"{path}: grid key {key!r} has an empty list")
    return data, grid


def run_name(values: dict[str, Any]) -> str:
    """A folder name from the grid values, e.g. ``agent-sac_seed-0_uncertainty-high``."""
    leaves = [k.split(".")[-1] for k in values]
    parts = []
    for key, leaf in zip(values, leaves, strict=True):
        label = leaf if leaves.count(leaf) == 1 else key
        text = str(values[key]).replace("/", "-")
        parts.append(f"{label}-{text}")
    return re.sub(r"[^A-Za-z0-9._=-]+", "", "_".join(parts))


def expand(path: Path, out: Path) -> list[SweepRun]:
    """Every run of the sweep, validated (nothing is started or written)."""
    base, grid = read_sweep(path)
    template = to_dict(RunConfig(), keep_none=True)
    template["agent"] = ""
    keys = list(grid)
    runs = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        values = dict(zip(keys, combo, strict=True))
        data = copy.deepcopy(base)
        for key, value in values.items():
            set_dotted(data, key, value, f"grid key {key!r}", template)
        data.setdefault("train", {}).setdefault("threads", 1)
        where = ", ".join(f"{k}={v!r}" for k, v in values.items())
        try:
            cfg = from_dict(RunConfig, data)
            validate(cfg)
            if cfg.agent not in AGENTS:
                raise UsageError(f"unknown agent {cfg.agent!r}; choose from {', '.join(sorted(AGENTS))}")
        except UsageError as e:
            raise UsageError(f"sweep run ({where}): {e}") from None
        runs.append(SweepRun(run_name(values), values, cfg, out / run_name(values)))
    names = [r.name for r in runs]
    if len(set(names)) != len(names):
        raise UsageError("two grid combinations give the same folder name; make the values distinct")
    return runs


def status(run: SweepRun) -> str:
    """``done``, ``resume`` (a partial run: started, to go on) or ``new`` (:class:`RunFolder`)."""
    state = RunFolder(run.out).status(run.config.train.steps)
    return "resume" if state == "partial" else state


def check_unchanged(run: SweepRun) -> None:
    """A started run's folder must hold the sweep's config for it; only a higher ``train.steps`` may
    differ (the run is then extended), since a rerun resumes the folder's own config."""
    if not (run.out / "config.toml").is_file():
        return
    saved = load_config(run.out / "config.toml", saved=True)
    ours, theirs = read_settings(run.config), read_settings(saved)
    ours["train"]["steps"] = theirs["train"]["steps"] = 0
    # A run made before a key existed keeps the value it was made with (it resumes so).
    for name in added_keys_missing(run.out / "config.toml"):
        section, key = name.split(".")
        if section in ours and section in theirs:
            ours[section][key] = theirs[section][key]
    if ours != theirs or run.config.train.steps < saved.train.steps:
        raise UsageError(f"{run.out} holds a run with other settings than this sweep gives it; sweep into"
                         " a new --out (or remove that run folder)")


def record(path: Path, out: Path, runs: list[SweepRun], record_as: str = SWEEP_FILE) -> None:
    """``out/record_as``: the resolved sweep; ``out/configs/NAME.toml``: each run's config."""
    base, grid = read_sweep(path)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"source": str(path), "base": base, "grid": grid,
           "runs": [{"name": r.name, **{k: v for k, v in r.values.items()}} for r in runs]}
    (out / record_as).write_text(tomli_w.dumps(doc))
    (out / "configs").mkdir(exist_ok=True)
    for r in runs:
        r.config_file.write_text(dump_config(r.config))


def prepare(path: Path, out: Path, record_as: str = SWEEP_FILE) -> list[SweepRun]:
    """The sweep's runs, checked against what ``out`` already holds, and recorded there."""
    runs = expand(path, out)
    for r in runs:
        check_unchanged(r)
    record(path, out, runs, record_as)
    return runs


def die_with_parent() -> None:
    """In a run's process (Linux): end it when the sweep's process ends, even by SIGKILL, so that a
    rerun never finds the run still going in a second process."""
    import ctypes
    import signal

    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def train_once(run: SweepRun) -> tuple[int, str]:
    """One ``nsrl train`` process for ``run`` (start or resume); ``(exit status, last error line)``."""
    if status(run) == "new":
        cmd = ["train", "--config", str(run.config_file), "--out", str(run.out)]
    else:  # with the sweep's step target, which may have grown since the run started
        cmd = ["train", "--resume", str(run.out), "--steps", str(run.config.train.steps)]
    env = {**os.environ, "OMP_NUM_THREADS": str(run.config.train.threads or 1)}
    proc = subprocess.run([sys.executable, "-m", "nsrl.cli", *cmd], capture_output=True, text=True, env=env,
                          preexec_fn=die_with_parent if sys.platform == "linux" else None)
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    return proc.returncode, lines[-1] if lines else ""


def check_backend(backend: str, workers: int | None, address: str | None) -> None:
    if backend not in ("local", "ray"):
        raise UsageError(f"--backend must be local or ray, got {backend!r}")
    if address is not None and backend != "ray":
        raise UsageError("--address is for --backend ray")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    if backend == "ray":
        import_ray()  # a missing Ray is an error before anything is written


def sweep(path: Path, out: Path, backend: str = "local", workers: int | None = None,
          address: str | None = None, echo: Any = print, live: bool = False) -> dict[str, Any]:
    """Run (or go on with) the sweep in ``path`` under ``out``; returns what happened to each run."""
    check_backend(backend, workers, address)
    runs = prepare(path, out)
    return execute(runs, backend, workers, address, echo, live) | {"out": str(out)}


def execute(runs: list[SweepRun], backend: str = "local", workers: int | None = None,
            address: str | None = None, echo: Any = print, live: bool = False,
            after: Callable[[SweepRun], None] | None = None) -> dict[str, Any]:
    """Train every run of ``runs`` not yet done (they are prepared and recorded); ``live``: a rich
    progress display (on a terminal) instead of a line per finished run; ``after(run)`` is called
    (in this thread) as each run ends, done or failed."""
    todo = [r for r in runs if status(r) != "done"]
    results: dict[str, str] = {r.label: "done" for r in runs if r not in todo}
    with Progress(len(runs), len(runs) - len(todo), len(todo), echo, live) as progress:
        if backend == "local":
            k = workers or cores()
            progress.line(f"sweep: {len(runs)} runs, {progress.done} already done, {len(todo)} to run,"
                          f" {k} at a time")
            with ThreadPoolExecutor(max_workers=k) as pool:
                futures = [pool.submit(attempt, r, progress) for r in todo]
                for fut in as_completed(futures):
                    run, rc, err = fut.result()
                    results[run.label] = progress.finished(run.label, rc, err)
                    if after is not None:
                        after(run)
        elif todo:  # nothing to run: no Ray instance to start
            results.update(run_on_ray(import_ray(), todo, workers, address, progress, after))
    return {"runs": results, "failed": progress.failed}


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


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise UsageError("--backend ray needs Ray: pip install 'nsrl[ray]'") from None
    return ray


def check_reachable(address: str) -> None:
    """A ``HOST:PORT`` that accepts no connection is a one-line error within seconds (Ray itself
    would keep retrying for minutes); other forms (``auto``, ``ray://...``) are left to Ray."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "/" in address:
        return
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as e:
        raise UsageError(f"cannot connect to Ray at {address!r}: {e.strerror or e}") from None


class RunFailed(RuntimeError):
    """A run's ``nsrl train`` exited with an error (Ray retries the task once on it)."""


def run_on_ray(ray: Any, todo: list[SweepRun], workers: int | None, address: str | None,
               progress: Progress, after: Callable[[SweepRun], None] | None = None) -> dict[str, str]:
    """Each run a Ray task of ``train.threads`` CPUs (default 1); Ray schedules them, retries a
    failed one once, and connects to the cluster at ``address`` (a local instance by default).
    On a cluster every node needs nsrl installed and ``DIR`` on a shared file system."""
    if address is not None:
        check_reachable(address)
    if not ray.is_initialized():
        try:
            ray.init(address=address, num_cpus=workers if address is None else None,
                     include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise UsageError(f"cannot connect to Ray at {address!r}: {str(e).splitlines()[0]}") from None

    def one(run: SweepRun) -> tuple[str, int, str]:
        rc, err = train_once(run)
        if rc != 0:
            raise RunFailed(err)
        return run.name, rc, err

    remote = ray.remote(max_retries=1, retry_exceptions=[RunFailed])(one)
    pending = {
        remote.options(num_cpus=r.config.train.threads or 1).remote(r): r
        for r in todo
    }
    cpus = int(ray.cluster_resources().get("CPU", 1))
    progress.line(f"sweep: {progress.total} runs, {progress.done} already done, {len(todo)} to run on Ray"
                  f" ({cpus} CPUs)")
    progress.ray_running = min(cpus, len(todo))
    results = {}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        run = pending.pop(ready[0])
        try:
            _, rc, err = ray.get(ready[0])
        except Exception as e:  # the task failed twice: the last error line of its run
            cause = getattr(e, "cause", e)
            rc, err = 1, str(cause).strip().splitlines()[-1] if str(cause).strip() else type(e).__name__
        results[run.label] = progress.finished(run.label, rc, err, running=min(cpus, len(pending)))
        if after is not None:
            after(run)
    return results
