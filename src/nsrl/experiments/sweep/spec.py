"""A sweep file: a run config plus a ``[grid]`` table (or several ``[[grid]]`` tables, whose runs
are the union of their products); its runs, their folders and records."""

from __future__ import annotations

import copy
import itertools
import re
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
    read_toml,
    set_dotted,
    to_dict,
)
from nsrl.experiments.provenance import portable_path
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


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over``'s keys on top, table by table (a copy; neither is changed)."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


Grid = dict[str, list[Any]]


def read_sweep(path: Path) -> tuple[dict[str, Any], Grid | list[Grid]]:
    """``(base config data, grid)`` of a sweep file; one-line errors for a bad file or grid.

    ``base = "../run.toml"`` (relative to the sweep file) names a run config to start from; the sweep
    file's own keys then override it, table by table. The grid is one table, or a list of tables
    (``[[grid]]``) over the same keys: the runs of each, together (a run two of them give is one
    run)."""
    data = read_toml(path, "sweep file")
    if "base" in data:
        name = data.pop("base")
        if not isinstance(name, str) or not name:
            raise UsageError(f"{path}: base must be the path of a run config, got {name!r}")
        base_path = Path(path).parent / name
        base = read_toml(base_path, f"{path}: base config")
        if "grid" in base or "base" in base:
            raise UsageError(f"{base_path}: a sweep's base must be a run config, not a sweep file")
        data = merged(base, data)
    grid = data.pop("grid", None)
    for table in grid if isinstance(grid, list) and grid else [grid]:
        if not isinstance(table, dict) or not table:
            raise UsageError(f"{path}: a sweep needs a [grid] table of config paths and lists of values"
                             " (or several [[grid]] tables)")
        for key, values in table.items():
            if not isinstance(values, list):
                raise UsageError(f"{path}: grid key {key!r} must be a list of values, got {values!r}")
            if not values:
                raise UsageError(f"{path}: grid key {key!r} has an empty list")
        if list(table) != list(grid[0] if isinstance(grid, list) else grid):
            raise UsageError(f"{path}: every [[grid]] table must name the same keys in the same order"
                             f" ({', '.join(grid[0])}), got {', '.join(table)}")
    return data, grid


def combinations(grid: Grid | list[Grid]) -> list[dict[str, Any]]:
    """The grid's runs' values, in order (each table's product, one after another; repeats once)."""
    out: list[dict[str, Any]] = []
    for table in grid if isinstance(grid, list) else [grid]:
        for combo in itertools.product(*table.values()):
            values = dict(zip(table, combo, strict=True))
            if values not in out:
                out.append(values)
    return out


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
    runs = []
    for values in combinations(grid):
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
        *tables, key = name.split(".")
        a, b = ours, theirs
        for t in tables:
            a, b = a.get(t), b.get(t)
            if not isinstance(a, dict) or not isinstance(b, dict):
                break
        else:
            a[key] = b[key]
    if ours != theirs or run.config.train.steps < saved.train.steps:
        raise UsageError(f"{run.out} holds a run with other settings than this sweep gives it; sweep into"
                         " a new --out (or remove that run folder)")


def record(path: Path, out: Path, runs: list[SweepRun], record_as: str = SWEEP_FILE) -> None:
    """``out/record_as``: the resolved sweep; ``out/configs/NAME.toml``: each run's config."""
    base, grid = read_sweep(path)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"source": portable_path(path), "base": base, "grid": grid,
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


