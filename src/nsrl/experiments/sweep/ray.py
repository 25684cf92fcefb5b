"""The Ray backend: each run a Ray task, on a local instance or a cluster."""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Any

from nsrl.errors import UsageError
from nsrl.experiments.sweep.local import train_once
from nsrl.experiments.sweep.progress import Progress
from nsrl.experiments.sweep.spec import SweepRun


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
