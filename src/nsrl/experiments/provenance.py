"""Where a run's numbers came from: one JSON line per start, resume or end in ``provenance.jsonl``.

Each line records the event (``start``, ``resume``, ``end``: the run reached its step target,
with that ``step`` and its ``wall_s``), the UTC time, the git commit of the nsrl source
that ran (and whether its tracked files had uncommitted changes), the nsrl, torch, numpy, gymnasium
and Python versions, the host, the command line, and what the run computes in: the CPU model, whether
oneDNN's bf16 matmuls really run on it, torch's ``matmul_precision`` and the agent's own choice
(:meth:`nsrl.agents.Agent.numerics`, e.g. the SAC update's hidden matmuls in ``bf16`` or
``fp32``). A run extended with ``--resume --steps`` gets a second line, so the commit of each
stretch of ``metrics.csv`` is on record.
"""

from __future__ import annotations

import importlib.metadata
import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from nsrl import hardware

PROVENANCE_FILE = "provenance.jsonl"
#: The ``nsrl`` package folder (this file is ``nsrl/experiments/provenance.py``); found without
#: importing the package face, which sits in the layer above.
SOURCE_DIR = Path(__file__).resolve().parents[1]


def nsrl_version() -> str | None:
    """The installed distribution's version (None when nsrl runs from a bare source tree)."""
    try:
        return importlib.metadata.version("nsrl")
    except importlib.metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    """``git args`` run in nsrl's source folder; None when it is no git checkout or git fails."""
    try:
        proc = subprocess.run(["git", *args], cwd=SOURCE_DIR,
                              capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def portable_path(path: str | Path) -> str:
    """``path`` as a reader elsewhere can use it: relative to the working folder when under it, a
    file of the installed package as ``nsrl/...``; otherwise as given."""
    p = Path(path)
    if not p.is_absolute():
        return str(path)
    for base in (Path.cwd(), SOURCE_DIR.parent):
        try:
            return str(p.resolve().relative_to(base.resolve()))
        except ValueError:
            continue
    return str(path)


def portable_argv(argv: list[str]) -> list[str]:
    """The command line with the program's name for its path and every absolute path argument made
    portable (:func:`portable_path`), so that no committed record holds a machine's folders."""
    if not argv:
        return []

    def one(a: str) -> str:
        if a.startswith("/"):
            return portable_path(a)
        key, sep, value = a.partition("=")
        return f"{key}={portable_path(value)}" if sep and value.startswith("/") else a

    name = Path(argv[0]).name
    return ["nsrl" if name == "__main__.py" else name, *map(one, argv[1:])]


def git_sha(short: bool = True) -> str | None:
    """The commit of the nsrl source that runs (None outside a git checkout, e.g. from a wheel)."""
    return _git("rev-parse", *(["--short"] if short else []), "HEAD")


def provenance(event: str, numerics: dict[str, Any] | None = None, **fields: Any) -> dict[str, Any]:
    """The record for ``event`` (see the module docstring); ``numerics`` is the run's own part
    of what it computes in, recorded beside the CPU's (:func:`nsrl.hardware.numerics`);
    ``fields`` are the event's own (an ``end``'s step and wall time)."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "event": event,
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "git": _git("rev-parse", "HEAD"),
        "git_dirty": None if status is None else bool(status),
        "nsrl": nsrl_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
        "host": platform.node(),
        "argv": portable_argv(sys.argv),
        "numerics": {**hardware.numerics(), **(numerics or {})},
        **fields,
    }


def record(out: Path, event: str, numerics: dict[str, Any] | None = None, **fields: Any) -> None:
    """Append the record for ``event`` to ``out/provenance.jsonl``."""
    with open(out / PROVENANCE_FILE, "a") as f:
        f.write(json.dumps(provenance(event, numerics, **fields)) + "\n")


def finished_step(out: Path) -> int | None:
    """The step of the run's newest ``end`` record (its final checkpoint's step), ``None`` if it
    never finished."""
    ends = [r["step"] for r in read(out) if r.get("event") == "end" and "step" in r]
    return int(ends[-1]) if ends else None


def read(out: Path) -> list[dict[str, Any]]:
    """The records of the run in ``out``, oldest first (empty for runs made before this file)."""
    path = out / PROVENANCE_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
