"""From finished runs to a figure: scores, the claims' values and verdicts, the PNG, CSV and Markdown."""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nsrl.experiments import stats
from nsrl.experiments.aggregate import finished, read_rows, run_score, summary
from nsrl.experiments.figures import binned_curve, draw_band, pyplot
from nsrl.experiments.provenance import git_sha, portable_path
from nsrl.experiments.provenance import read as read_provenance
from nsrl.experiments.reproduce.claims import FIGURES, UNCERTAINTY_ORDER, Claim, Figure, gain, sel
from nsrl.experiments.reproduce.plan import CONFIG_DIR, sweep_file
from nsrl.experiments.sweep import (
    SweepRun,
    cores,
)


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


def pick_by_seed(scores: list[RunScore], selector: tuple[tuple[str, str], ...], metric: str = "train"
                 ) -> dict[int, float]:
    """The selected runs' scores by seed (one run per seed and selector in a reproduce layout)."""
    return {s.seed: float(getattr(s, metric)) for s in scores
            if s.scored and all(s.keys[k] == v for k, v in selector)}


def claim_value(claim: Claim, scores: list[RunScore], metric: str = "train", seed: int = 0) -> dict[str, Any]:
    """The claim's percentage and absolute difference with 95% bootstrap intervals, two ways:

    - unpaired (``pct_ci``, ``diff_ci``): the stratified bootstrap
      (:func:`nsrl.experiments.stats.stratified_interval`: each group's seeds resampled on their own);
    - ``paired``: over the seeds every group of the claim has, resampling seeds
      (:func:`nsrl.experiments.stats.paired_interval`). Runs at one seed live through the same
      hidden-process trajectory (``tests/test_pairing.py``), so this removes the trajectory's share
      of the spread. ``paired["per_seed"]`` is each such seed's own difference, and
      ``paired["positive"]`` how many of them are above 0.

    ``poi`` is rliable's probability of improvement in the claim's direction (for a gain
    ``P(new > ref)``, for a drop ``P(ref > new)``), averaged over the claim's cells, with a
    stratified-bootstrap interval ``poi_ci``.

    A percentage of a base whose interval holds 0 (Nav2D's returns cross 0) is no measure: then
    ``pct`` and its intervals are NaN, ``base_near_zero`` is set and the verdict goes by the absolute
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

    def poi(*xs: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean([stats.poi_statistic(claim.sign * xs[i], claim.sign * xs[j], axis=axis)
                        for i, j in pairs], axis=0)

    samples = [groups[s] for s in selectors]
    base_ci = [stats.interval(groups[c.ref], "mean", seed) for c in claim.contrasts]
    near_zero = any(float(np.mean(groups[c.ref])) == 0 or (n > 1 and lo <= 0 <= hi)
                    for c, (lo, hi) in zip(claim.contrasts, base_ci, strict=True))
    nan2 = [math.nan, math.nan]
    by_seed = [pick_by_seed(scores, s, metric) for s in selectors]
    common = sorted(set.intersection(*(set(b) for b in by_seed)))
    matched = [np.array([b[k] for k in common]) for b in by_seed]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        pct_ci = stats.stratified_interval(samples, pct, seed) if n > 1 and not near_zero else nan2
        diff_ci = stats.stratified_interval(samples, diff, seed) if n > 1 else nan2
        pct0 = float(pct(*samples))
        per_seed = [float(diff(*[m[k : k + 1] for m in matched])) for k in range(len(common))]
        paired = {"seeds": common, "n": len(common), "per_seed": per_seed,
                  "positive": sum(d > 0 for d in per_seed),
                  "diff": float(diff(*matched)) if common else math.nan,
                  "diff_ci": stats.paired_interval(matched, diff, seed) if common else nan2,
                  "pct": math.nan if near_zero or not common else float(pct(*matched)),
                  "pct_ci": nan2 if near_zero or not common else stats.paired_interval(matched, pct, seed),
                  "base_near_zero": near_zero, "min_seeds": len(common)}
        poi_ci = stats.stratified_interval(samples, poi, seed) if n > 1 else nan2
    return {"pct": math.nan if near_zero else pct0, "pct_ci": pct_ci,
            "diff": float(diff(*samples)), "diff_ci": diff_ci, "min_seeds": n,
            "base_near_zero": near_zero, "paired": paired,
            "poi": float(poi(*samples)), "poi_ci": poi_ci}


def judged(value: dict[str, Any]) -> dict[str, Any]:
    """The intervals a verdict goes by: the paired ones where two or more seeds pair, else the
    unpaired ones."""
    paired = value.get("paired", {})
    return paired if paired.get("n", 0) >= 2 else value


def verdict(claim: Claim, value: dict[str, Any]) -> str:
    """The claim's verdict from its paired intervals where two or more seeds pair (``value["paired"]``),
    else from the unpaired ones."""
    if "missing" in value:
        return "not measured: no finished runs of " + "; ".join(value["missing"])
    value = judged(value)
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


def claim_rows(fig: Figure, scores: list[RunScore]) -> list[dict[str, Any]]:
    """Each of the figure's claims as a flat row: the paired values the verdict uses (``pct``,
    ``diff``, their intervals; ``positive`` of ``n`` paired seeds in the claim's direction), the
    unpaired intervals, rliable's probability of improvement and the verdict. The figure's page and
    the lead table of all figures (:func:`claims_markdown`) are both written from these rows."""
    rows = []
    nan2 = [math.nan, math.nan]
    for claim in fig.claims:
        v = claim_value(claim, scores)
        row: dict[str, Any] = {"figure": fig.name, "claim": claim.text, "paper": claim.paper_text,
                               "paper_value": math.nan if claim.paper is None else claim.paper,
                               "verdict": verdict(claim, v), "missing": "missing" in v}
        if row["missing"]:
            row.update(pct=math.nan, pct_ci=nan2, diff=math.nan, diff_ci=nan2, unpaired_pct_ci=nan2,
                       unpaired_diff_ci=nan2, poi=math.nan, poi_ci=nan2, positive=0, n=0)
        else:
            p = v["paired"]
            row.update(pct=p["pct"], pct_ci=p["pct_ci"], diff=p["diff"], diff_ci=p["diff_ci"],
                       unpaired_pct_ci=v["pct_ci"], unpaired_diff_ci=v["diff_ci"], poi=v["poi"],
                       poi_ci=v["poi_ci"], positive=p["positive"], n=p["n"])
        rows.append(row)
    return rows


#: ``claims.csv``'s columns: a row of :func:`claim_rows`, its intervals as two columns each.
CLAIM_COLUMNS = ["figure", "claim", "paper", "paper_value", "pct", "pct_lo", "pct_hi", "diff", "diff_lo",
                 "diff_hi", "unpaired_pct_lo", "unpaired_pct_hi", "unpaired_diff_lo", "unpaired_diff_hi",
                 "poi", "poi_lo", "poi_hi", "positive", "n", "verdict"]


def claim_csv_row(row: dict[str, Any]) -> list[Any]:
    flat = dict(row)
    for key in ("pct", "diff", "unpaired_pct", "unpaired_diff", "poi"):
        flat[f"{key}_lo"], flat[f"{key}_hi"] = row[f"{key}_ci"]
    return [flat[c] for c in CLAIM_COLUMNS]


def claims_markdown(budget: str, figures: list[tuple[str, list[dict[str, Any]] | None, str]]) -> str:
    """The lead table: every claim of the paper with its number, ours (paired), P(improvement) and the
    verdict. ``figures``: ``(name, rows or None, status)`` in the paper's order; a figure whose runs
    have not all ended has no rows and says how far it is."""
    lines = [f"# The paper's claims at the `{budget}` budget", "",
             "Written by `nsrl reproduce` from the figures' finished runs, when a sitting starts and"
             " whenever a run ends"
             " (each figure's page, `figN.md`, has the unpaired intervals, the bounds check and the"
             " scores of every group). Ours: the percentage where the base's interval excludes 0,"
             " otherwise the absolute difference, with its **paired** 95% bootstrap interval over seeds"
             " (each seed's runs resampled together), which the verdict uses (below two paired seeds"
             " the verdict uses the unpaired interval on the figure's page). P(improvement): rliable's"
             " probability of improvement in the claim's direction, with its 95% interval. \"seeds\":"
             " the paired seeds whose own difference has the claim's direction.", "",
             "| figure | claim | paper | ours [paired 95% CI] | P(improvement) [95% CI] | seeds | verdict |",
             "|---|---|---|---|---|---|---|"]
    waiting = []
    for name, rows, status_text in figures:
        if rows is None:
            waiting.append(f"- {name}: {status_text}")
            continue
        for row in rows:
            if row["missing"]:
                lines.append(f"| [{name}]({name}.md) | {row['claim']} | {row['paper']} | - | - | 0"
                             f" | {row['verdict']} |")
                continue
            ours = (f"{fmt(row['pct'], True)} {fmt_ci(row['pct_ci'], True)}" if not math.isnan(row["pct"])
                    else "-" if math.isnan(row["diff"])
                    else f"{row['diff']:+.2f} {fmt_ci(row['diff_ci'])} (absolute)")
            lines.append(f"| [{name}]({name}.md) | {row['claim']} | {row['paper']} | {ours}"
                         f" | {fmt(row['poi'])} {fmt_ci(row['poi_ci'])} | {row['positive']} of {row['n']}"
                         f" | {row['verdict']} |")
    if waiting:
        lines += ["", "Not in the table yet (a figure's claims come in when all its runs have ended):", "",
                  *waiting]
    return "\n".join(lines) + "\n"


def write_claims(out: Path, budget: str, figures: dict[str, dict[str, list[SweepRun]]]) -> dict[str, str]:
    """``out/claims.md`` and ``out/claims.csv`` over ``figures`` (``{figure: {panel: runs}}``, in the
    paper's order): the claims of each figure whose runs have all ended."""
    listed: list[tuple[str, list[dict[str, Any]] | None, str]] = []
    csv_rows = []
    for name, panels in figures.items():
        scores = score_runs(panels)
        done = sum(s.done for s in scores)
        if done < len(scores):
            listed.append((name, None, f"{done} of {len(scores)} runs finished"))
            continue
        rows = claim_rows(FIGURES[name], scores)
        listed.append((name, rows, "written"))
        csv_rows += [claim_csv_row(r) for r in rows]
    md, csv_path = out / "claims.md", out / "claims.csv"
    # Written aside and renamed: two commands on one --out (two lanes of a campaign) both write them.
    tmp_md, tmp_csv = (p.with_name(f".{p.name}.{os.getpid()}") for p in (md, csv_path))
    tmp_md.write_text(claims_markdown(budget, listed))
    write_csv(tmp_csv, CLAIM_COLUMNS, csv_rows)
    os.replace(tmp_md, md)
    os.replace(tmp_csv, csv_path)
    return {"md": str(md), "csv": str(csv_path)}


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
    profile = plot_profile(fig, scores, out / f"{fig.name}_profile.png")
    write_csv(out / f"{fig.name}_profile.csv", ["panel", "agent", "tau", "fraction", "ci_lo", "ci_hi"],
              profile)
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


#: One colour per agent in every figure (matplotlib's tab10 order).
AGENT_COLORS = {"tde-ogd": "C0", "lilac": "C1", "slac": "C2", "lstm-sac": "C3", "sac": "C7", "oracle": "C8",
                "te-ogd": "C4", "tde": "C5"}


def agent_color(agent: str) -> str:
    return AGENT_COLORS.get(agent, "C9")


PANEL_TITLES = {"nav2d": "2-D navigation", "minitaur": "Minitaur", "drone": "DroneWind"}


def plot_curves(fig: Figure, scores: list[RunScore], png: Path, bins: int = 30) -> list[list[Any]]:
    """Train return per agent over env steps, one subplot per panel; returns the CSV rows."""
    plt = pyplot()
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
            mean, lo, hi = draw_band(ax, centers, np.vstack(curves), agent, agent_color(agent))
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
    plt = pyplot()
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


def plot_profile(fig: Figure, scores: list[RunScore], png: Path, points: int = 101) -> list[list[Any]]:
    """rliable's performance profile per panel: for each agent, the fraction of its runs (over the
    panel's cells and seeds, each cell weighing the same) whose score is above a return ``tau``,
    with a 95% stratified-bootstrap band (:func:`nsrl.experiments.stats.performance_profile`).
    Raw returns: a panel's cells are one env, on one scale. Returns the CSV rows."""
    plt = pyplot()
    f, axes = plt.subplots(1, len(fig.panels), figsize=(max(6 * len(fig.panels), 7), 4.6), squeeze=False)
    rows: list[list[Any]] = []
    for ax, panel in zip(axes[0], fig.panels, strict=True):
        here = [s for s in scores if s.keys["panel"] == panel and s.scored]
        values = [s.train for s in here]
        if not values:
            continue
        span = max(max(values) - min(values), 1e-6)
        taus = np.linspace(min(values) - 0.05 * span, max(values) + 0.05 * span, points)
        for agent in agents_in_order(here):
            cells: dict[tuple[str, str], list[float]] = {}
            for s in here:
                if s.keys["agent"] == agent:
                    cells.setdefault((s.keys["dynamics"], s.keys["uncertainty"]), []).append(s.train)
            frac, lo, hi = stats.performance_profile([np.array(v) for v in cells.values()], taus)
            color = agent_color(agent)
            ax.plot(taus, frac, color=color, label=f"{agent} ({sum(map(len, cells.values()))} runs)")
            ax.fill_between(taus, lo, hi, color=color, alpha=0.2, lw=0)
            rows += [[panel, agent, float(t), float(a), float(b), float(c)]
                     for t, a, b, c in zip(taus, frac, lo, hi, strict=True)]
        ax.set_title(PANEL_TITLES.get(panel, panel))
        ax.set_xlabel("score tau (train return, last third of steps)")
        ax.set_ylabel("fraction of runs with score > tau")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    f.suptitle(f"{fig.name}: performance profile over cells and seeds\n(95% stratified-bootstrap band)",
               fontsize=10)
    f.tight_layout()
    f.savefig(png, dpi=110)
    plt.close(f)
    return rows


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
                  " paper states them, only where the base's interval excludes 0 (otherwise the absolute"
                  " difference). Intervals are 95% bootstrap intervals over seeds: **paired** (seeds"
                  " resampled, each seed's runs together: at one seed every agent lives through the"
                  " same hidden-process trajectory), which the verdict uses, and unpaired (stratified:"
                  " each group's seeds resampled on their own) beside it. P(improvement) is rliable's"
                  " probability of improvement in the claim's direction (for a drop: that the score"
                  " drops), averaged over the claim's cells. \"seeds > 0\": the paired seeds whose own"
                  " difference has the claim's direction.", "",
                  "| claim | paper | ours [paired 95% CI] | absolute difference [paired 95% CI]"
                  " | unpaired 95% CI (%; absolute) | P(improvement) [95% CI] | seeds > 0 | verdict |",
                  "|---|---|---|---|---|---|---|---|"]
        for row in claim_rows(fig, scores):
            if row["missing"]:
                lines.append(f"| {row['claim']} | {row['paper']} | - | - | - | - | 0 | {row['verdict']} |")
                continue
            lines.append(f"| {row['claim']} | {row['paper']} | {fmt(row['pct'], True)}"
                         f" {fmt_ci(row['pct_ci'], True)} | {row['diff']:+.2f} {fmt_ci(row['diff_ci'])}"
                         f" | {fmt_ci(row['unpaired_pct_ci'], True)}; {fmt_ci(row['unpaired_diff_ci'])}"
                         f" | {row['poi']:.2f} {fmt_ci(row['poi_ci'])} | {row['positive']} of {row['n']}"
                         f" | {row['verdict']} |")
        lines.append("")
    checks = bound_checks(scores)
    if checks:
        lines += ["## Does the hidden parameter matter here? `oracle` - `sac`", "",
                  "A comparison of methods means little in a cell where the `oracle`, which is told the"
                  " hidden value, does not clearly beat `sac`: a cell marked **no** (the paired 95%"
                  " interval holds 0) cannot rank methods.", "",
                  "| panel | dynamics | uncertainty | oracle - sac [paired 95% CI] | unpaired 95% CI"
                  " | P(oracle > sac) [95% CI] | seeds with oracle ahead | gain | oracle clearly ahead |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for c in checks:
            p = c["paired"]
            ci = judged(c)["diff_ci"]
            ahead = "-" if math.isnan(ci[0]) else "yes" if ci[0] > 0 else "**no**"
            lines.append(f"| {c['panel']} | {c['dynamics']} | {c['uncertainty']} | {p['diff']:+.2f}"
                         f" {fmt_ci(p['diff_ci'])} | {fmt_ci(c['diff_ci'])}"
                         f" | {c['poi']:.2f} {fmt_ci(c['poi_ci'])}"
                         f" | {p['positive']} of {p['n']} | {fmt(p['pct'], True)} | {ahead} |")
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
    lines += ["", f"Files: `{fig.name}.png` (the figure), `{fig.name}.csv` (the numbers behind it),"
              f" `{fig.name}_profile.png` and `{fig.name}_profile.csv` (rliable's performance profile:"
              " per agent, the fraction of runs, over the cells and seeds, whose score is above each"
              " return tau, with a 95% stratified-bootstrap band)."]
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


