"""``nsrl reproduce fig3|fig4|fig5|fig7|fig8|all --budget smoke|small|full --out DIR``.

Each figure of the paper is one or more panels; each panel is a sweep file,
``configs/paper/<budget>/<figure>_<panel>.toml`` (``nsrl sweep`` runs any of them alone). The runs
of a panel live in ``DIR/runs/<panel>/``, shared between figures: Fig. 4's Nav2D cell at high
dynamics and high uncertainty holds the same runs as Fig. 3's Nav2D panel, and Fig. 5's
``tde-ogd`` runs are Fig. 4's, so ``all`` trains each run once. Every run of every requested figure
goes into one pool (local processes or Ray tasks, as in ``nsrl sweep``); a rerun goes on where it
stopped. Then each figure is written from its finished runs:

- ``DIR/figN.png``: learning curves (mean over seeds, 95% bootstrap band) or final-performance
  bars (mean, 95% bootstrap interval), in the paper's layout;
- ``DIR/figN.csv``: the numbers behind the picture;
- ``DIR/figN.md``: the paper's claims beside ours with 95% stratified-bootstrap intervals over
  seeds, the scores of every group, the check that the ``oracle`` beats ``sac`` (that the hidden
  parameter matters at this budget), and how the numbers were made.

A run's score is ``nsrl aggregate``'s: its mean train-episode return over the last third of its
steps (its eval return beside it). The paper states its claims as percentages: a gain of B over A
is ``100 (mean_B - mean_A) / |mean_A|``, a drop from A to B is ``100 (mean_A - mean_B) / |mean_A|``,
averaged over the cells the paper averages over; the interval resamples the seeds of every group
independently (rliable's stratified bootstrap), and the absolute difference is given beside it,
since a percentage of a mean near zero says little.
"""

from __future__ import annotations

import csv
import json
import math
import platform
import shlex
import time
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from nsrl.errors import UsageError
from nsrl.experiments import stats
from nsrl.experiments.aggregate import finished, read_rows, run_score, summary
from nsrl.experiments.config import read_settings
from nsrl.experiments.figures import binned_curve
from nsrl.experiments.provenance import git_sha, portable_path
from nsrl.experiments.provenance import read as read_provenance
from nsrl.experiments.sweep import (
    SweepRun,
    check_backend,
    check_unchanged,
    cores,
    execute,
    expand,
    record,
    status,
)

BUDGETS = ("smoke", "small", "full")
#: The paper's sweep files, shipped in the package (``configs/paper`` in a checkout links here).
CONFIG_DIR = Path(str(resources.files("nsrl") / "data" / "paper"))
UNCERTAINTY_ORDER = ("low", "mid", "high")
GRID_KEYS = ("agent", "env.dynamics", "env.uncertainty", "train.seed")
MARKER = "reproduce.toml"


@dataclass(frozen=True)
class Contrast:
    """Two groups of runs, each picked by the values it has (``agent``, ``panel``, ``dynamics``,
    ``uncertainty``): ``ref`` is the base of the percentage."""

    ref: tuple[tuple[str, str], ...]
    new: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Claim:
    text: str
    paper: float | None  # the paper's percentage; 0 for "no significant degradation"
    paper_text: str
    sign: int  # +1: gain of new over ref; -1: drop from ref to new
    contrasts: tuple[Contrast, ...]


@dataclass(frozen=True)
class Figure:
    name: str
    caption: str  # the paper's caption
    kind: str  # "curves" or "bars"
    panels: tuple[str, ...]
    claims: tuple[Claim, ...] = ()
    notes: tuple[str, ...] = ()


def sel(**values: str) -> tuple[tuple[str, str], ...]:
    return tuple(sorted(values.items()))


def gain(text: str, paper: float | None, new: str, ref: str, cells: list[dict[str, str]]) -> Claim:
    """Agent ``new`` over agent ``ref``, averaged over ``cells``."""
    shown = "-" if paper is None else f"+{paper:g}%"
    return Claim(text, paper, shown, +1,
                 tuple(Contrast(sel(agent=ref, **c), sel(agent=new, **c)) for c in cells))


def drop(text: str, paper: float | None, agent: str, key: str, lo: str, hi: str,
         cells: list[dict[str, str]]) -> Claim:
    """How much ``agent`` loses from ``key = lo`` to ``key = hi``, averaged over ``cells``."""
    shown = "no significant drop" if paper == 0 else "-" if paper is None else f"{paper:g}%"
    return Claim(text, paper, shown, -1,
                 tuple(Contrast(sel(agent=agent, **{key: lo}, **c), sel(agent=agent, **{key: hi}, **c))
                       for c in cells))


#: The bounds whose drops are shown beside the paper's agents': how much the env itself gets harder.
REFERENCE_AGENTS = ("sac", "oracle")


def _grid_claims(panel: str, unc_drops: dict[str, float]) -> tuple[Claim, ...]:
    """The paper's drops for its agents, then the same drops of ``sac`` and ``oracle`` (no paper value):
    an agent's drop means robustness only beside what the change of condition does to the bounds."""
    # (agent, label, the paper's uncertainty drop, the paper's dynamics drop: 0 = "no significant drop")
    rows = [(a, f"`{a}`", paper, 0.0) for a, paper in unc_drops.items()]
    rows += [(a, f"`{a}` (reference)", None, None) for a in REFERENCE_AGENTS]
    unc = [drop(f"{label}: drop from low to high task uncertainty, mean over low and high dynamics",
                paper, agent, "uncertainty", "low", "high",
                [{"panel": panel, "dynamics": d} for d in ("low", "high")])
           for agent, label, paper, _ in rows]
    dyn = [drop(f"{label}: drop from low to high task dynamics, mean over low, mid and high uncertainty",
                paper, agent, "dynamics", "low", "high",
                [{"panel": panel, "uncertainty": u} for u in UNCERTAINTY_ORDER])
           for agent, label, _, paper in rows]
    return (*unc, *dyn)


FIGURES: dict[str, Figure] = {
    "fig3": Figure(
        "fig3", "Performance in non-stationary environments (2-d navigation, minitaur)", "curves",
        ("nav2d", "minitaur"),
        (gain("`tde-ogd` over `lilac`, mean of Nav2D and Minitaur", 46.4, "tde-ogd", "lilac",
              [{"panel": "nav2d"}, {"panel": "minitaur"}]),
         gain("`tde-ogd` over `lilac`, Nav2D", None, "tde-ogd", "lilac", [{"panel": "nav2d"}]),
         gain("`tde-ogd` over `lilac`, Minitaur", None, "tde-ogd", "lilac", [{"panel": "minitaur"}])),
        ("The paper's \"46.4% improvement on average over LILAC\" is read here as the mean of the two"
         " panels' gains of the final score; the abstract says \"up to 46.4%\", and the paper does not"
         " say over what it averages (its Fig. 7 claim, on one env, is also \"on average\").",
         "Nav2D at high dynamics and high uncertainty (`configs/nav2d_high_uncertainty.toml`); Minitaur"
         " with the base mass redrawn per episode (`configs/minitaur.toml`), the setting in which the"
         " `oracle` was shown to beat `sac` (from 2x10^5 steps on).",
         "`lstm-sac` is not in the paper: the generic recurrent baseline a reviewer asks for.")),
    "fig4": Figure(
        "fig4", "Various condition tests in 2-d navigation", "bars", ("nav2d",),
        _grid_claims("nav2d", {"tde-ogd": 17.3, "lilac": 62.1}),
        ("Task dynamics: the change probability per step (low 0.01, high 0.1); task uncertainty: the"
         " autocorrelation of successive values (low 0.9, mid 0.5, high 0).",)),
    "fig5": Figure(
        "fig5", "Effects of TDE and OGD", "bars", ("nav2d",),
        tuple(gain(f"`tde-ogd` over `{other}`, {u} uncertainty", paper, "tde-ogd", other,
                   [{"panel": "nav2d", "uncertainty": u}])
              for other, papers in (("te-ogd", (6.2, 14.4, 18.6)), ("tde", (6.2, 8.3, 10.1)))
              for u, paper in zip(UNCERTAINTY_ORDER, papers, strict=True)),
        ("At high task dynamics (the paper does not say which). The paper's 6.2% at low uncertainty is"
         " stated \"over the others\", i.e. over both variants.",)),
    "fig7": Figure(
        "fig7", "Performance in Airsim-based drone flying environments", "curves", ("drone",),
        (gain("`tde-ogd` over `lilac`", 67.4, "tde-ogd", "lilac", [{"panel": "drone"}]),),
        ("DroneWind stands in for AirSim (docs/envs/drone.md), at high dynamics and high"
         " uncertainty (`configs/drone_wind.toml`).",
         "`lstm-sac` is not in the paper: the generic recurrent baseline a reviewer asks for.")),
    "fig8": Figure(
        "fig8", "Various condition tests in Airsim-based drone flying environments", "bars", ("drone",),
        _grid_claims("drone", {"tde-ogd": 8.6, "lilac": 12.28}),
        ("DroneWind stands in for AirSim (docs/envs/drone.md).",)),
}


@dataclass
class RunScore:
    run: SweepRun
    keys: dict[str, str]  # panel, agent, dynamics, uncertainty
    seed: int
    scored: bool
    train: float
    eval: float
    rows: list[dict[str, str]] = field(default_factory=list)
    done: bool = True  # reached its step target (``scored`` also needs a train episode to score)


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


def check_budget(out: Path, budget: str, config_dir: Path) -> None:
    """One ``--out`` holds one budget of one set of sweep files (their figures would overwrite)."""
    marker = out / MARKER
    if not marker.is_file():
        return
    held = tomllib.loads(marker.read_text())
    if held.get("budget") != budget:
        raise UsageError(f"{out} holds the {held.get('budget')!r} budget's figures; give the {budget!r}"
                         " budget another --out")
    if held.get("configs") != str(config_dir.resolve()):
        raise UsageError(f"{out} holds figures of the sweep files in {held.get('configs')}; give these"
                         " another --out")


def describe(names: list[str], budget: str, out: Path, config_dir: Path = CONFIG_DIR) -> list[str]:
    """What ``reproduce`` would run, without running or writing anything (``--dry-run``)."""
    layout = plan(parse_figures(names), budget, out, config_dir)
    check_budget(out, budget, config_dir)
    lines, unique = [], {}
    for fig, panels in layout.items():
        for panel, runs in panels.items():
            agents = sorted({r.config.agent for r in runs})
            steps = sorted({r.config.train.steps for r in runs})
            done = sum(status(r) == "done" for r in runs)
            lines.append(f"{fig} {panel}: {len(runs)} runs ({done} done), {', '.join(map(str, steps))} steps,"
                         f" agents {', '.join(agents)} ({sweep_file(config_dir, budget, fig, panel)})")
            unique.update({r.out: r for r in runs})
    todo = sum(status(r) != "done" for r in unique.values())
    lines.append(f"{len(unique)} distinct runs (figures share some), {todo} to train, under {out / 'runs'}")
    return lines


def reproduce(names: list[str], budget: str, out: Path, backend: str = "local", workers: int | None = None,
              address: str | None = None, config_dir: Path = CONFIG_DIR, echo: Any = print,
              live: bool = False, command: str | None = None) -> dict[str, Any]:
    """Train (or go on with) every run the figures need, then write each figure's PNG, CSV and MD
    (each as soon as all its runs have ended). ``command``: how it was called, for the pages."""
    figs = parse_figures(names)
    check_backend(backend, workers, address)
    layout = plan(figs, budget, out, config_dir)
    check_budget(out, budget, config_dir)
    unique: dict[Path, SweepRun] = {}
    for panels in layout.values():
        for runs in panels.values():
            for r in runs:
                check_unchanged(r)
                unique.setdefault(r.out, r)
    for fig, panels in layout.items():
        for panel, runs in panels.items():
            path = sweep_file(config_dir, budget, fig, panel)
            record(path, out / "runs" / panel, runs, f"{fig}.sweep.toml")
    (out / MARKER).write_text(tomli_w.dumps({"budget": budget, "configs": str(config_dir.resolve())}))
    t0 = time.time()
    command = command or shlex.join(["nsrl", "reproduce", *names, "--budget", budget, "--out", str(out)])
    written: dict[str, dict[str, str]] = {}
    ended: set[Path] = {r.out for r in unique.values() if status(r) == "done"}

    def write_ready(run: SweepRun | None = None) -> None:
        """Each figure as soon as all its runs have ended (a long ``all`` shows figures early)."""
        if run is not None:
            ended.add(run.out)
        for fig, panels in layout.items():
            if fig not in written and all(r.out in ended for rs in panels.values() for r in rs):
                try:
                    written[fig] = write_figure(FIGURES[fig], budget, panels, out, command,
                                                time.time() - t0, config_dir)
                except Exception as e:  # a damaged run file: the other runs and figures go on
                    written[fig] = {"error": f"{type(e).__name__}: {e}"}
                    echo(f"reproduce: could not write {fig}: {written[fig]['error']}")
                    continue
                echo(f"reproduce: wrote {written[fig]['md']}")

    write_ready()
    ran = execute(list(unique.values()), backend, workers, address, echo, live, after=write_ready)
    broken = sum("error" in w for w in written.values())
    return {"figures": written, "failed": ran["failed"] + broken, "runs": ran["runs"]}


# --- scores -----------------------------------------------------------------------------------------


def score_runs(panels: dict[str, list[SweepRun]]) -> list[RunScore]:
    out = []
    for panel, runs in panels.items():
        for r in runs:
            cfg = r.config
            keys = {"panel": panel, "agent": cfg.agent, "dynamics": str(cfg.env.dynamics),
                    "uncertainty": str(cfg.env.uncertainty)}
            rows = read_rows(r.out) if (r.out / "metrics.csv").is_file() else []
            done = bool(rows) and finished(r.out, cfg.train.steps)
            train, ev = run_score(rows, cfg.train.steps, None) if done else (math.nan, math.nan)
            scored = done and not math.isnan(train)
            out.append(RunScore(r, keys, cfg.train.seed, scored, train, ev, rows, done))
    return out


def pick(scores: list[RunScore], selector: tuple[tuple[str, str], ...], metric: str = "train") -> np.ndarray:
    return np.array([getattr(s, metric) for s in scores
                     if s.scored and all(s.keys[k] == v for k, v in selector)])


def claim_value(claim: Claim, scores: list[RunScore], metric: str = "train", seed: int = 0) -> dict[str, Any]:
    """The claim's percentage and absolute difference with 95% stratified-bootstrap intervals
    (:func:`nsrl.experiments.stats.stratified_interval`: each group's seeds resampled on their own).

    A percentage of a base whose interval holds 0 (Nav2D's returns cross 0) is no measure: then
    ``pct`` and its interval are NaN, ``base_near_zero`` is set and the verdict goes by the absolute
    difference."""
    selectors = list(dict.fromkeys(s for c in claim.contrasts for s in (c.ref, c.new)))
    groups = {s: pick(scores, s, metric) for s in selectors}
    missing = [", ".join(f"{k}={v}" for k, v in s) for s in selectors if len(groups[s]) == 0]
    if missing:
        return {"missing": missing}
    n = min(len(x) for x in groups.values())
    pos = {s: i for i, s in enumerate(selectors)}
    pairs = [(pos[c.new], pos[c.ref]) for c in claim.contrasts]

    def diff(*xs: np.ndarray, axis: int = -1) -> np.ndarray:
        m = [np.mean(x, axis=axis) for x in xs]
        return np.mean([claim.sign * (m[i] - m[j]) for i, j in pairs], axis=0)

    def pct(*xs: np.ndarray, axis: int = -1) -> np.ndarray:
        m = [np.mean(x, axis=axis) for x in xs]
        return np.mean([claim.sign * 100 * (m[i] - m[j]) / np.abs(m[j]) for i, j in pairs], axis=0)

    samples = [groups[s] for s in selectors]
    base_ci = [stats.interval(groups[c.ref], "mean", seed) for c in claim.contrasts]
    near_zero = any(float(np.mean(groups[c.ref])) == 0 or (n > 1 and lo <= 0 <= hi)
                    for c, (lo, hi) in zip(claim.contrasts, base_ci, strict=True))
    nan2 = [math.nan, math.nan]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        pct_ci = stats.stratified_interval(samples, pct, seed) if n > 1 and not near_zero else nan2
        diff_ci = stats.stratified_interval(samples, diff, seed) if n > 1 else nan2
        pct0 = float(pct(*samples))
    return {"pct": math.nan if near_zero else pct0, "pct_ci": pct_ci,
            "diff": float(diff(*samples)), "diff_ci": diff_ci, "min_seeds": n,
            "base_near_zero": near_zero}


def verdict(claim: Claim, value: dict[str, Any]) -> str:
    if "missing" in value:
        return "not measured: no finished runs of " + "; ".join(value["missing"])
    if value.get("base_near_zero"):
        lo, hi = value["diff_ci"]
        what = "drop" if claim.sign < 0 else "difference"
        if math.isnan(lo):
            return "no percentage (the base is 0); one seed: no interval"
        side = "above 0" if lo > 0 else "below 0" if hi < 0 else "not separated from 0"
        return f"no percentage: the base's interval holds 0; the absolute {what} is {side}"
    lo, hi = value["pct_ci"]
    if math.isnan(lo):
        return "one seed: no interval"
    if claim.paper is None:
        if claim.sign < 0:
            return "a drop" if lo > 0 else "a gain (the score rises)" if hi < 0 else "interval includes 0"
        return "above 0" if lo > 0 else "below 0" if hi < 0 else "interval includes 0"
    if claim.paper == 0:  # the paper's "no significant degradation"
        if lo > 0:
            return "a significant drop, where the paper finds none"
        return "a gain (no degradation)" if hi < 0 else f"no drop detected (n={value['min_seeds']} seeds)"
    if lo <= claim.paper <= hi:
        if lo <= 0 <= hi:
            return "inconclusive: our interval holds both 0 and the paper's value"
        return "consistent with the paper (its value is inside our interval)"
    side = "larger" if lo > claim.paper else "smaller"
    opposite = (claim.paper > 0 and hi < 0) or (claim.paper < 0 and lo > 0)
    return f"{side} than the paper's" + (", and of the opposite sign" if opposite else "")


def group_table(scores: list[RunScore]) -> list[dict[str, Any]]:
    """Per (panel, dynamics, uncertainty, agent): seeds, mean, IQM, 95% bootstrap interval, eval."""
    cells: dict[tuple, list[RunScore]] = {}
    for s in scores:
        cell = tuple(s.keys[k] for k in ("panel", "dynamics", "uncertainty", "agent"))
        cells.setdefault(cell, []).append(s)
    out = []
    for (panel, dyn, unc, agent), items in cells.items():
        row: dict[str, Any] = {"panel": panel, "dynamics": dyn, "uncertainty": unc, "agent": agent,
                               "runs": len(items), "seeds": [s.seed for s in items if s.scored]}
        for metric in ("train", "eval"):
            x = [getattr(s, metric) for s in items if s.scored]
            row[metric] = {"n": sum(not math.isnan(v) for v in x), **summary(x)}  # aggregate's statistics
        out.append(row)
    return out


def bound_checks(scores: list[RunScore]) -> list[dict[str, Any]]:
    """``oracle`` - ``sac`` in every cell that has both: whether the hidden parameter matters here."""
    cells = list(dict.fromkeys(tuple((k, s.keys[k]) for k in ("panel", "dynamics", "uncertainty"))
                               for s in scores))  # in the sweep files' order (low before high)
    out = []
    for cell in cells:
        where = dict(cell)
        claim = gain("oracle over sac", None, "oracle", "sac", [where])
        if len(pick(scores, sel(agent="oracle", **where))) and len(pick(scores, sel(agent="sac", **where))):
            out.append({**where, **claim_value(claim, scores)})
    return out


# --- outputs -------------------------------------------------------------------------------------------


def fmt(v: float, pct: bool = False) -> str:
    if math.isnan(v):
        return "-"
    return f"{v:+.1f}%" if pct else f"{v:.2f}"


def fmt_ci(ci: list[float], pct: bool = False) -> str:
    if any(math.isnan(v) for v in ci):
        return "-"
    return f"[{ci[0]:+.1f}%, {ci[1]:+.1f}%]" if pct else f"[{ci[0]:.2f}, {ci[1]:.2f}]"


def agents_in_order(scores: list[RunScore]) -> list[str]:
    return list(dict.fromkeys(s.keys["agent"] for s in scores))


def write_figure(fig: Figure, budget: str, panels: dict[str, list[SweepRun]], out: Path, command: str,
                 elapsed: float, config_dir: Path = CONFIG_DIR) -> dict[str, str]:
    scores = score_runs(panels)
    png, csv_path, md = out / f"{fig.name}.png", out / f"{fig.name}.csv", out / f"{fig.name}.md"
    out.mkdir(parents=True, exist_ok=True)
    if fig.kind == "curves":
        curves = plot_curves(fig, scores, png)
        write_csv(csv_path, ["panel", "agent", "step", "n", "mean", "ci_lo", "ci_hi"], curves)
    else:
        plot_bars(fig, scores, png)
    table = group_table(scores)
    if fig.kind == "bars":
        header = ["panel", "dynamics", "uncertainty", "agent", "n", "seeds", "mean", "iqm", "ci_lo", "ci_hi",
                  "eval_mean", "eval_ci_lo", "eval_ci_hi"]
        write_csv(csv_path, header,
                  [[g["panel"], g["dynamics"], g["uncertainty"], g["agent"], g["train"]["n"],
                    " ".join(map(str, g["seeds"])), g["train"]["mean"], g["train"]["iqm"],
                    *g["train"]["ci95"], g["eval"]["mean"], *g["eval"]["ci95"]] for g in table])
    files = [portable_path(sweep_file(config_dir, budget, fig.name, p)) for p in fig.panels]
    md.write_text(figure_markdown(fig, budget, scores, table, command, elapsed, files))
    return {"png": str(png), "csv": str(csv_path), "md": str(md)}


def write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row])


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: One colour per agent in every figure (matplotlib's tab10 order).
AGENT_COLORS = {"tde-ogd": "C0", "lilac": "C1", "slac": "C2", "lstm-sac": "C3", "sac": "C7", "oracle": "C8",
                "te-ogd": "C4", "tde": "C5"}


def agent_color(agent: str) -> str:
    return AGENT_COLORS.get(agent, "C9")


PANEL_TITLES = {"nav2d": "2-D navigation", "minitaur": "Minitaur", "drone": "DroneWind"}


def plot_curves(fig: Figure, scores: list[RunScore], png: Path, bins: int = 30) -> list[list[Any]]:
    """Train return per agent over env steps, one subplot per panel; returns the CSV rows."""
    plt = _plt()
    f, axes = plt.subplots(1, len(fig.panels), figsize=(max(6 * len(fig.panels), 7), 4.6), squeeze=False)
    rows: list[list[Any]] = []
    for ax, panel in zip(axes[0], fig.panels, strict=True):
        here = [s for s in scores if s.keys["panel"] == panel and s.scored]  # the runs the claims use
        steps = max((s.run.config.train.steps for s in here), default=1)
        edges = np.linspace(0, steps, bins + 1)
        centers = (edges[:-1] + edges[1:]) / 2
        for agent in agents_in_order(here):
            curves = []
            for s in here:
                if s.keys["agent"] != agent:
                    continue
                train = [r for r in s.rows if r.get("phase", "train") == "train"]
                if train:
                    curves.append(binned_curve(np.array([int(r["step"]) for r in train]),
                                               np.array([float(r["return"]) for r in train]), edges))
            if not curves:
                continue
            mean, lo, hi = stats.curve_band(np.vstack(curves))
            ax.plot(centers, mean, label=f"{agent} (n={len(curves)})", color=agent_color(agent))
            if len(curves) > 1:
                ax.fill_between(centers, lo, hi, alpha=0.2, color=agent_color(agent))
            rows += [[panel, agent, int(c), len(curves), float(m), float(a), float(b)]
                     for c, m, a, b in zip(centers, mean, lo, hi, strict=True)]
        ax.set_title(PANEL_TITLES.get(panel, panel))
        ax.set_xlabel("env steps")
        ax.set_ylabel("train episode return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    f.suptitle(f"{fig.name}: {fig.caption}\n(mean over seeds, 95% bootstrap band)", fontsize=10)
    f.tight_layout()
    f.savefig(png, dpi=110)
    plt.close(f)
    return rows


def plot_bars(fig: Figure, scores: list[RunScore], png: Path) -> None:
    """Final train return per agent, grouped by uncertainty, one subplot per dynamics."""
    plt = _plt()
    table = group_table(scores)
    dyns = list(dict.fromkeys(g["dynamics"] for g in table))
    uncs = [u for u in UNCERTAINTY_ORDER if any(g["uncertainty"] == u for g in table)]
    uncs += [u for u in dict.fromkeys(g["uncertainty"] for g in table) if u not in uncs]
    agents = agents_in_order(scores)
    f, axes = plt.subplots(1, len(dyns), figsize=(max(5.5 * len(dyns), 7), 4.6), squeeze=False, sharey=True)
    width = 0.8 / max(len(agents), 1)
    by_cell = {(g["dynamics"], g["uncertainty"], g["agent"]): g for g in table}
    for ax, dyn in zip(axes[0], dyns, strict=True):
        for k, agent in enumerate(agents):
            xs, ys, err = [], [], [[], []]
            for i, unc in enumerate(uncs):
                g = by_cell.get((dyn, unc, agent))
                if g is None or g["train"]["n"] == 0:
                    continue
                xs.append(i + (k - (len(agents) - 1) / 2) * width)
                ys.append(g["train"]["mean"])
                lo, hi = g["train"]["ci95"]
                err[0].append(0 if math.isnan(lo) else g["train"]["mean"] - lo)
                err[1].append(0 if math.isnan(hi) else hi - g["train"]["mean"])
            ax.bar(xs, ys, width, yerr=err, capsize=3, label=agent, color=agent_color(agent))
        ax.set_xticks(range(len(uncs)), [f"{u} uncertainty" for u in uncs])
        ax.set_title(f"{PANEL_TITLES.get(fig.panels[0], fig.panels[0])}, {dyn} dynamics")
        ax.set_ylabel("train return, last third of steps")
        ax.axhline(0, color="k", lw=0.6)
        ax.grid(alpha=0.3, axis="y")
    axes[0][0].legend(fontsize=8)
    f.suptitle(f"{fig.name}: {fig.caption}\n(mean over seeds, 95% bootstrap interval)", fontsize=10)
    f.tight_layout()
    f.savefig(png, dpi=110)
    plt.close(f)


def provenance(scores: list[RunScore]) -> dict[str, Any]:
    """Git SHAs the runs were trained at, and their compute time (the runs' own clocks)."""
    shas: set[str] = set()
    hosts: set[str] = set()
    seconds = 0.0
    for s in scores:
        for entry in read_provenance(s.run.out):
            hosts.add(str(entry.get("host", "?")))
            shas.add(str(entry.get("git") or "")[:7] + ("-dirty" if entry.get("git_dirty") else ""))
        if s.rows:
            seconds += float(s.rows[-1].get("wall_time") or 0)
        report = s.run.out / "tde_report.json"
        if report.is_file():
            seconds += sum(float(v) for v in json.loads(report.read_text()).get("seconds", {}).values()
                           if isinstance(v, int | float))
    return {"shas": sorted(shas), "hosts": sorted(hosts), "core_hours": seconds / 3600}


def git_head() -> str:
    return git_sha() or "unknown"


def figure_markdown(fig: Figure, budget: str, scores: list[RunScore], table: list[dict[str, Any]],
                    command: str, elapsed: float, files: list[str]) -> str:
    prov = provenance(scores)
    scored = [s for s in scores if s.scored]
    seeds = sorted({s.seed for s in scored})
    lines = [f"# {fig.name}: {fig.caption}", "",
             f"The paper's Figure {fig.name[3:]} reproduced by nsrl at the `{budget}` budget.", "",
             f"- Command: `{command}`; sweep files {', '.join(f'`{f}`' for f in files)}",
             f"- Runs: {len(scored)} of {len(scores)} finished and scored; seeds {seeds}",
             f"- Git: the runs were trained at {', '.join(prov['shas']) or 'unknown'}; this page was"
             f" written at {git_head()}",
             f"- Machine: the runs trained on {', '.join(prov['hosts']) or 'unknown'} (hosts in their"
             f" provenance); this page was written on {platform.node()}: {platform.machine()},"
             f" {platform.system()}, {cores()} cores, Python {platform.python_version()}",
             f"- Compute: {prov['core_hours']:.2f} core-hours (the runs' own clocks); this sitting of the"
             f" command: {elapsed / 60:.1f} min wall", ""]
    if fig.claims:
        lines += ["## The paper's claims and ours", "",
                  "Score: mean train return over the last third of each run's steps. Percentages as the"
                  " paper states them; 95% stratified-bootstrap intervals over seeds.", "",
                  "| claim | paper | ours | 95% CI | absolute difference [95% CI] | seeds per group"
                  " | verdict |",
                  "|---|---|---|---|---|---|---|"]
        for claim in fig.claims:
            v = claim_value(claim, scores)
            if "missing" in v:
                lines.append(f"| {claim.text} | {claim.paper_text} | - | - | - | 0 | {verdict(claim, v)} |")
                continue
            lines.append(f"| {claim.text} | {claim.paper_text} | {fmt(v['pct'], True)}"
                         f" | {fmt_ci(v['pct_ci'], True)} | {v['diff']:+.2f} {fmt_ci(v['diff_ci'])}"
                         f" | {v['min_seeds']} | {verdict(claim, v)} |")
        lines.append("")
    checks = bound_checks(scores)
    if checks:
        lines += ["## Does the hidden parameter matter here? `oracle` - `sac`", "",
                  "A comparison of methods means little in a cell where the `oracle`, which is told the"
                  " hidden value, does not clearly beat `sac`.", "",
                  "| panel | dynamics | uncertainty | oracle - sac [95% CI] | gain | oracle clearly ahead |",
                  "|---|---|---|---|---|---|"]
        for c in checks:
            ahead = "-" if math.isnan(c["diff_ci"][0]) else "yes" if c["diff_ci"][0] > 0 else "**no**"
            lines.append(f"| {c['panel']} | {c['dynamics']} | {c['uncertainty']} | {c['diff']:+.2f}"
                         f" {fmt_ci(c['diff_ci'])} | {fmt(c['pct'], True)} | {ahead} |")
        lines.append("")
    lines += ["## Scores per group", "",
              "| panel | dynamics | uncertainty | agent | n | mean | IQM | 95% CI | eval mean"
              " | eval 95% CI |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for g in table:
        t, e = g["train"], g["eval"]
        lines.append(f"| {g['panel']} | {g['dynamics']} | {g['uncertainty']} | `{g['agent']}` | {t['n']} |"
                     f" {fmt(t['mean'])} | {fmt(t['iqm'])} | {fmt_ci(t['ci95'])} | {fmt(e['mean'])} |"
                     f" {fmt_ci(e['ci95'])} |")
    lines += ["", f"Files: `{fig.name}.png` (the figure), `{fig.name}.csv` (the numbers behind it)."]
    unfinished = [s.run.out.name for s in scores if not s.done]
    unscored = [s.run.out.name for s in scores if s.done and not s.scored]
    if unfinished:
        lines += ["", f"Not finished, so not scored: {', '.join(unfinished)}."]
    if unscored:
        lines += ["", "Finished, but no train episode ended in the last third of the steps:"
                  f" {', '.join(unscored)}."]
    if fig.notes:
        lines += ["", "## Notes", "", *[f"- {n}" for n in fig.notes]]
    return "\n".join(lines) + "\n"


