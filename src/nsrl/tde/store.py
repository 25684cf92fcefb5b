"""A folder of finished TDE fits, shared by runs: one fit is trained once and loaded by the rest.

A run of a TDE agent starts with a fit on fixed tasks (Algorithm 1), and that fit does not depend
on the run's cell: the tasks are pinned while it collects, so the hidden process's ``dynamics`` and
``uncertainty`` never act. The runs of one seed in the six cells of Fig. 4 therefore fit the same
TDE six times. A :class:`FitStore` keeps each fit under a key made of **everything the fit is
computed from**: the collected transitions and tasks themselves (bytes), the fit's settings, its
seed, the state of both random generators when training starts, the source of the nsrl code a fit
runs (:data:`FIT_CODE`), the torch version and the numerics (threads, matmul precision, CPU
model). Equal keys mean the same inputs to the same deterministic computation, so a fit loaded
from the store is the fit the run would have trained, bit for bit (``tests/test_tde_store.py``
checks whole runs against runs without a store).
No assumption about which env settings matter is made: a setting that changed the collected data
changes the key.

Runs find the store through the ``NSRL_TDE_FITS`` environment variable (a folder; empty: none);
``nsrl sweep`` and ``nsrl reproduce`` set it for their runs (``docs/runs.md``). Only fits without
restarts are stored (``restarts = 1``, the default: restarts score candidates on check tasks that
are not part of the key). Two processes that need the same fit at once do not both train it: the
first holds a lock on the key while it trains, the second waits and then loads it (a fit whose
process dies leaves no entry, and the lock goes with the process). Of a run's independent fits
(``fits > 1``) it first trains those nobody else is training, and waits only for the rest.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
import torch

from nsrl.errors import UsageError
from nsrl.hardware import cpu_model
from nsrl.tde.data import TaskData
from nsrl.tde.networks import TDEModel

try:
    import fcntl
except ImportError:  # not POSIX: no lock, so two processes may train the same fit (the same bits)
    fcntl = None  # type: ignore[assignment]

#: The environment variable naming the store's folder (unset or empty: runs use no store).
STORE_ENV = "NSRL_TDE_FITS"
MODEL_FILE, REPORT_FILE = "tde.pt", "report.json"


#: The parts of nsrl a fit runs: ``nsrl.tde`` and the layers below it, which are all it may import
#: (the layers contract in ``pyproject.toml``, checked by import-linter; ``tests/test_tde_store.py``
#: checks that this list is those layers).
FIT_CODE = ("tde", "rollout", "envs", "optim", "nn", "hardware", "progress", "errors")


def source_digest() -> str:
    """sha256 of the ``.py`` files of :data:`FIT_CODE` (paths and bytes): a change of the code a fit
    runs gives fits new keys; a change elsewhere (agents, experiments, the CLI) does not."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if rel.parts[0].removesuffix(".py") in FIT_CODE:
            h.update(str(rel).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


#: Taken as the code is imported: an edit made while a run goes on is not that run's code.
SOURCE_DIGEST = source_digest()


def numerics_key() -> dict[str, Any]:
    """What of the process's numerics a fit's bits depend on."""
    return {"torch": torch.__version__, "numpy": np.__version__, "threads": torch.get_num_threads(),
            "cpu": cpu_model(), "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "dtype": str(torch.get_default_dtype()),
            "matmul_precision": torch.get_float32_matmul_precision(),
            "mkldnn_fp32_precision": str(torch.backends.mkldnn.matmul.fp32_precision),
            "deterministic": torch.are_deterministic_algorithms_enabled(), "python": sys.version.split()[0]}


def fit_key(data: TaskData, config: dict[str, Any], seed: int, rng: np.random.Generator) -> str:
    """The key of a fit on ``data`` with settings ``config`` (:func:`~nsrl.tde.config.config_dict`)
    and ``seed``, trained from the current torch RNG state and ``rng``'s state."""
    h = hashlib.sha256()
    for arr in (data.tau_NMT, data.tasks_NH):
        a = np.ascontiguousarray(arr)
        h.update(f"{a.dtype.str}{a.shape}".encode() + a.tobytes())
    h.update(torch.random.get_rng_state().numpy().tobytes())
    meta = {"config": config, "seed": int(seed), "rng": rng.bit_generator.state,
            "hidden": list(data.hidden_names), "dims": [data.obs_dim, data.act_dim, bool(data.discrete)],
            "env_steps": int(data.env_steps), "code": SOURCE_DIGEST, **numerics_key()}
    h.update(json.dumps(meta, sort_keys=True, default=str).encode())
    return h.hexdigest()




def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # not on every platform
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class FitStore:
    """Finished fits under ``root``: ``root/<key[:2]>/<key>/{tde.pt, report.json}``."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    @classmethod
    def from_environ(cls) -> FitStore | None:
        """The store ``NSRL_TDE_FITS`` names, or ``None``."""
        root = os.environ.get(STORE_ENV, "")
        return cls(root) if root else None

    def _entry(self, key: str) -> Path:
        return self.root / key[:2] / key

    def has(self, key: str) -> bool:
        """Whether the store holds the fit of ``key`` (without loading it)."""
        return (self._entry(key) / REPORT_FILE).is_file()

    def get(self, key: str, obs_dim: int, act_dim: int) -> tuple[TDEModel, dict[str, Any]] | None:
        """The stored fit of ``key`` (model, report), or ``None`` (also for an entry that cannot be
        read, e.g. one a crash of the machine cut short)."""
        entry = self._entry(key)
        if not self.has(key):
            return None
        try:
            report = json.loads((entry / REPORT_FILE).read_text())
            return TDEModel.load(entry / MODEL_FILE, obs_dim, act_dim), report
        except (OSError, ValueError, UsageError):
            return None

    def put(self, key: str, model: TDEModel, report: dict[str, Any]) -> bool:
        """Store a finished fit: written aside, synced, then renamed into place, so an entry is whole
        or absent. A store that cannot be written (full, read-only) costs a warning, not the run:
        returns whether the fit was stored."""
        entry = self._entry(key)
        tmp = None
        try:
            entry.parent.mkdir(parents=True, exist_ok=True)
            if entry.exists():  # unreadable (get() said so): replaced by this fit
                shutil.rmtree(entry)
            tmp = Path(tempfile.mkdtemp(prefix=f".{key[:8]}-", dir=entry.parent))
            tmp.chmod(0o755)  # readable by whoever shares the store, like the files in it
            model.save(tmp / MODEL_FILE)  # synced
            with open(tmp / REPORT_FILE, "w") as f:  # the report file last: has() looks for it
                f.write(json.dumps(report))
                f.flush()
                os.fsync(f.fileno())
            _fsync_dir(tmp)
            os.replace(tmp, entry)
            _fsync_dir(entry.parent)
            return True
        except OSError as e:
            warnings.warn(f"TDE fit not stored in {self.root} ({e}); the run goes on", stacklevel=2)
            return False
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)

    @contextlib.contextmanager
    def claim(self, key: str, wait: bool = True) -> Iterator[bool]:
        """Hold ``key``'s lock while its fit is trained, waiting for another process that holds it;
        with ``wait=False`` yields ``False`` at once instead of waiting (else ``True``)."""
        self.root.mkdir(parents=True, exist_ok=True)
        if fcntl is None:
            yield True
            return
        lock: IO[str] = open(self.root / f".{key}.lock", "a")  # noqa: SIM115 -- held across the yield
        try:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                yield False
                return
            try:
                yield True
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
        finally:
            lock.close()

    def fit(self, key: str, obs_dim: int, act_dim: int, train: Callable[[], tuple[TDEModel, dict[str, Any]]],
            wait: bool = True) -> tuple[TDEModel, dict[str, Any]] | None:
        """The fit of ``key``: loaded if stored (after waiting for a process that trains it now),
        else ``train()``-ed and stored; the report says which (``report["store"]``). With
        ``wait=False``, ``None`` where another process trains it now."""
        found = self.get(key, obs_dim, act_dim)
        if found is None:
            with self.claim(key, wait) as held:
                if not held:
                    return None
                found = self.get(key, obs_dim, act_dim)
                if found is None:
                    model, report = train()
                    report = json.loads(json.dumps(report, default=str))  # as a loaded report reads
                    self.put(key, model, report)
                    return model, {**report, "store": {"key": key, "hit": False}}
        model, report = found
        return model, {**report, "store": {"key": key, "hit": True}}
