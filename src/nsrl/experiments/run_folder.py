"""A run folder, the unit of a run (as in Dopamine), and the one answer to "is this run finished?".

The runner, the sweep, ``nsrl aggregate`` and ``nsrl reproduce`` all ask :class:`RunFolder`:

- ``new``: the folder holds none of a run's files;
- ``done``: its newest checkpoint is at (or past) the step target; or, its checkpoints deleted
  (to save disk, or the folder kept without them), its provenance's ``end`` record is; or it
  holds a run's record copied elsewhere (``metrics.csv`` with neither ``checkpoints/`` nor
  ``provenance.jsonl``, as some folders under ``results/`` do);
- ``partial``: anything else (started, resumable).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from nsrl.experiments import provenance
from nsrl.experiments.checkpoint import latest_step

Status = Literal["new", "partial", "done"]
RUN_FILES = ("config.toml", "metrics.csv", "checkpoints", provenance.PROVENANCE_FILE)


@dataclass(frozen=True)
class RunFolder:
    path: Path

    def holds_run(self) -> bool:
        """Whether any of a run's files is here."""
        return self.path.is_dir() and any((self.path / f).exists() for f in RUN_FILES)

    def latest_step(self) -> int | None:
        """The env step of the newest checkpoint (``None`` without one)."""
        return latest_step(self.path / "checkpoints")

    def is_copied_record(self) -> bool:
        """Rows kept without the machinery that made them (no checkpoints, no provenance)."""
        p = self.path
        return ((p / "metrics.csv").is_file() and not (p / "checkpoints").is_dir()
                and not (p / provenance.PROVENANCE_FILE).is_file())

    def status(self, steps: int) -> Status:
        """``new``, ``partial`` or ``done`` for a step target of ``steps`` (see the module docstring)."""
        if not self.holds_run():
            return "new"
        step = self.latest_step()
        if step is None:
            step = provenance.finished_step(self.path)
        if (step is not None and step >= steps) or self.is_copied_record():
            return "done"
        return "partial"

    def kept_without_checkpoints(self) -> bool:
        """A finished run whose checkpoints are gone: its rows are final, it cannot go on."""
        return self.latest_step() is None and provenance.finished_step(self.path) is not None
