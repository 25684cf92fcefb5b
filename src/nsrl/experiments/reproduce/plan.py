"""Which runs each figure needs at a budget: the sweep files, the plan, the dry run."""

from __future__ import annotations

import statistics
import tomllib
from collections import Counter, defaultdict
from importlib import resources
from pathlib import Path
from typing import Any

from nsrl.errors import UsageError
from nsrl.experiments import provenance
from nsrl.experiments.config import read_settings
from nsrl.experiments.reproduce.claims import FIGURES
from nsrl.experiments.sweep import (
    SweepRun,
    expand,
    status,
)

BUDGETS = ("smoke", "small", "full")
#: The paper's sweep files, shipped in the package (``configs/paper`` in a checkout links here).
CONFIG_DIR = Path(str(resources.files("nsrl") / "data" / "paper"))
GRID_KEYS = ("agent", "env.dynamics", "env.uncertainty", "train.seed")
MARKER = "reproduce.toml"



def sweep_file(config_dir: Path, budget: str, fig: str, panel: str) -> Path:
    return config_dir / budget / f"{fig}_{panel}.toml"


def parse_figures(names: list[str]) -> list[str]:
    out: list[str] = []
    for name in names:
        if name == "all":
            out.extend(FIGURES)
        elif name in FIGURES:
            out.append(name)
        else:
            raise UsageError(f"unknown figure {name!r}; choose from {', '.join(FIGURES)} or all")
    return list(dict.fromkeys(out))


def plan(figs: list[str], budget: str, out: Path, config_dir: Path = CONFIG_DIR
         ) -> dict[str, dict[str, list[SweepRun]]]:
    """``{figure: {panel: runs}}``, checked (nothing is started or written). Two figures that put a
    run in the same folder must give it the same settings."""
    if budget not in BUDGETS:
        raise UsageError(f"--budget must be one of {', '.join(BUDGETS)}, got {budget!r}")
    if not config_dir.is_dir():
        raise UsageError(f"the paper's sweep files are not at {config_dir} (nsrl reproduce runs from a"
                         " clone of the repository, or give --configs DIR)")
    result: dict[str, dict[str, list[SweepRun]]] = {}
    seen: dict[Path, tuple[str, dict[str, Any]]] = {}
    for fig in figs:
        result[fig] = {}
        for panel in FIGURES[fig].panels:
            path = sweep_file(config_dir, budget, fig, panel)
            if not path.is_file():
                raise UsageError(f"{fig} has no {budget} sweep file for its {panel} panel ({path})")
            runs = expand(path, out / "runs" / panel)
            extra = [k for k in runs[0].values if k not in GRID_KEYS]
            if extra:
                raise UsageError(f"{path.name} grids over {', '.join(extra)}; a figure's groups are"
                                 f" {', '.join(GRID_KEYS)} (set other values in the file's tables, or"
                                 " use nsrl sweep and nsrl aggregate)")
            for r in runs:
                r.label = f"{panel}/{r.name}"
                settings = read_settings(r.config)
                if r.out in seen and seen[r.out][1] != settings:
                    raise UsageError(f"{seen[r.out][0]} and {path.name} give the run {r.out.name} other"
                                     " settings; the paper's sweep files must agree where they share runs")
                seen.setdefault(r.out, (path.name, settings))
            result[fig][panel] = runs
    return result


def end_wall_s(run: SweepRun) -> float | None:
    """The training wall time in a run's last ``end`` record (it adds up a resumed run's stretches;
    the TDE fit before training is not in it); ``None`` without one."""
    ends = [r for r in provenance.read(run.out) if r.get("event") == "end" and "wall_s" in r]
    return float(ends[-1]["wall_s"]) if ends else None


def cost_left(runs: list[SweepRun]) -> list[str]:
    """An estimate of the wall time the runs left need, one core each: for each panel and agent (and
    step target), the runs left times the median training wall time of that group's finished runs.
    A run cut off counts whole; a group with no finished run is not priced, and the lines say so
    (nothing at all before any run has finished)."""
    walls: dict[tuple[str, str, int], list[float]] = defaultdict(list)
    left: Counter[tuple[str, str, int]] = Counter()
    for r in runs:
        group = (r.out.parent.name, r.config.agent, r.config.train.steps)
        if status(r) != "done":
            left[group] += 1
        elif (wall := end_wall_s(r)) is not None:
            walls[group].append(wall)
    per_panel: dict[str, list[str]] = defaultdict(list)
    total_s, unpriced, priced = 0.0, 0, 0
    for group, n in sorted(left.items()):
        panel, agent, _ = group
        if walls[group]:
            median = statistics.median(walls[group])
            total_s += n * median
            priced += n
            per_panel[panel].append(f"{agent} {n} x {median:.0f} s")
        else:
            unpriced += n
            per_panel[panel].append(f"{agent} {n} (none finished)")
    if not priced:
        return []
    lines = ["left, per panel and agent: runs x the median training wall time of its finished runs:"]
    lines += [f"  {panel}: {', '.join(parts)}" for panel, parts in per_panel.items()]
    tail = f"; {unpriced} runs not priced (no finished run of their group)" if unpriced else ""
    lines.append(f"about {total_s / 3600:.1f} core-hours left (an estimate: one core a run, TDE fits"
                 f" not counted{tail})")
    return lines


SHIPPED = "nsrl's shipped sweep files"


def configs_id(config_dir: Path) -> str:
    """How a reproduce folder records its sweep files: the shipped ones by that name (wherever the
    package is installed; an older record's checkout path that links there counts as them), others
    by their resolved path."""
    if str(config_dir) == SHIPPED or config_dir.resolve() == CONFIG_DIR.resolve():
        return SHIPPED
    return str(config_dir.resolve())


def check_budget(out: Path, budget: str, config_dir: Path) -> None:
    """One ``--out`` holds one budget of one set of sweep files (their figures would overwrite)."""
    marker = out / MARKER
    if not marker.is_file():
        return
    held = tomllib.loads(marker.read_text())
    if held.get("budget") != budget:
        raise UsageError(f"{out} holds the {held.get('budget')!r} budget's figures; give the {budget!r}"
                         " budget another --out")
    if configs_id(Path(str(held.get("configs")))) != configs_id(config_dir):
        raise UsageError(f"{out} holds figures of the sweep files in {held.get('configs')}; give these"
                         " another --out")


def only_agents(runs: dict[Path, SweepRun], agents: list[str] | None) -> dict[Path, SweepRun]:
    """The runs of ``agents`` (``None``: all); a one-line error for an agent the figures lack."""
    if agents is None:
        return runs
    known = sorted({r.config.agent for r in runs.values()})
    unknown = [a for a in agents if a not in known]
    if unknown or not agents:
        raise UsageError(f"--agents {','.join(agents)}: {', '.join(unknown) or 'none given'} not among"
                         f" these figures' agents ({', '.join(known)})")
    return {k: r for k, r in runs.items() if r.config.agent in agents}


def describe(names: list[str], budget: str, out: Path, config_dir: Path = CONFIG_DIR,
             agents: list[str] | None = None) -> list[str]:
    """What ``reproduce`` would run, without running or writing anything (``--dry-run``)."""
    layout = plan(parse_figures(names), budget, out, config_dir)
    check_budget(out, budget, config_dir)
    lines, unique = [], {}
    for fig, panels in layout.items():
        for panel, runs in panels.items():
            kinds = sorted({r.config.agent for r in runs})
            steps = sorted({r.config.train.steps for r in runs})
            done = sum(status(r) == "done" for r in runs)
            lines.append(f"{fig} {panel}: {len(runs)} runs ({done} done), {', '.join(map(str, steps))} steps,"
                         f" agents {', '.join(kinds)} ({sweep_file(config_dir, budget, fig, panel)})")
            unique.update({r.out: r for r in runs})
    todo = sum(status(r) != "done" for r in unique.values())
    lines.append(f"{len(unique)} distinct runs (figures share some), {todo} to train, under {out / 'runs'}")
    lines.extend(cost_left(list(unique.values())))
    if agents is not None:
        now = only_agents(unique, agents)
        lines.append(f"--agents {','.join(agents)}: {sum(status(r) != 'done' for r in now.values())} of them"
                     " to train now (the figures are written once all their runs are done)")
    return lines


