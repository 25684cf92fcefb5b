"""Does better inference give more return? (issue 26, part 4)

For every finished run of the given TDE agents under the given folders: its on-policy ``r2_v``
(``nsrl tde probe --run``: the run's own TDE along the trained policy's deterministic episodes)
beside its score (mean train return over the last third of its steps, as every nsrl table). Then
the rank correlation of the two, with 95% bootstrap intervals (runs resampled within their cell):

- *pooled*: Spearman over all runs;
- *within cells*: each (env, dynamics, uncertainty) cell ranked on its own and the ranks
  standardised, then correlated together. Cells differ in difficulty, and the pooled
  correlation also measures whether the easy cells are the ones where ``v`` reads well; this one
  asks only whether, among runs of one cell, the better-inferring runs earn more.

The probes are cached in ``OUT/probes.jsonl`` (one JSON line per run), so a rerun probes only new
runs. A probe needs the run's final checkpoint; a finished run whose checkpoints are gone (a run
folder kept without them, as under ``results/``) and that has no probe cached is left out, and
``summary.md`` names it. So probe a campaign's runs while their checkpoints are there:
``results/paper/full/campaign.sh`` runs this study after every run that ends. Writes
``OUT/summary.md`` and ``OUT/runs.csv``.

    python studies/inference_vs_return.py results/paper/full/runs/nav2d --agent tde-ogd \\
        --out results/studies/inference_vs_return/nav2d
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import rankdata, spearmanr

from nsrl.errors import OneLineParser, UsageError, run_script
from nsrl.experiments import stats
from nsrl.experiments.aggregate import find_runs, finished, read_rows, run_score
from nsrl.experiments.config import load_config
from nsrl.experiments.provenance import git_sha, portable_path
from nsrl.experiments.run_folder import RunFolder


def within_cell_rho(cells: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Correlation of within-cell standardised ranks (a cell of one run, or of ties, adds nothing)."""
    xs, ys = [], []
    for x, y in cells:
        if len(x) < 2:
            continue
        rx, ry = rankdata(x), rankdata(y)
        if rx.std() == 0 or ry.std() == 0:
            continue
        xs.append((rx - rx.mean()) / rx.std())
        ys.append((ry - ry.mean()) / ry.std())
    if not xs:
        return float("nan")
    return float(np.corrcoef(np.concatenate(xs), np.concatenate(ys))[0, 1])


def pooled_rho(cells: list[tuple[np.ndarray, np.ndarray]]) -> float:
    x = np.concatenate([c[0] for c in cells])
    y = np.concatenate([c[1] for c in cells])
    return float(spearmanr(x, y).statistic) if len(x) >= 3 else float("nan")


def rank_correlations(cells: list[tuple[np.ndarray, np.ndarray]], seed: int = 0, reps: int = stats.REPS
                      ) -> dict[str, Any]:
    """Pooled and within-cell rank correlation of ``(x, y)`` per cell, each with a 95% interval
    from resampling every cell's runs on their own, ``reps`` times. Where no cell holds two runs
    nothing can be resampled, and the interval is ``None`` (not a zero-width one)."""
    rng = np.random.default_rng(seed)
    draws: dict[str, list[float]] = {"pooled": [], "within": []}
    for _ in range(reps):
        sample = []
        for x, y in cells:
            k = rng.integers(0, len(x), size=len(x))
            sample.append((x[k], y[k]))
        draws["pooled"].append(pooled_rho(sample))
        draws["within"].append(within_cell_rho(sample))
    alpha = (1 - stats.CONFIDENCE) / 2
    varies = any(len(c[0]) >= 2 for c in cells)  # else every resample is the data itself
    out: dict[str, Any] = {"runs": int(sum(len(c[0]) for c in cells)), "cells": len(cells),
                           "resampled": varies}
    for name, point in (("pooled", pooled_rho(cells)), ("within", within_cell_rho(cells))):
        d = np.array(draws[name])
        d = d[~np.isnan(d)]
        ci = [float(np.quantile(d, alpha)), float(np.quantile(d, 1 - alpha))] if len(d) and varies else None
        out[name] = {"rho": point, "ci95": ci}
    return out


def runs_of(roots: list[Path], agents: list[str]) -> list[tuple[Path, Any]]:
    found = []
    for root in roots:
        for run in find_runs(root):
            cfg = load_config(run / "config.toml", saved=True)
            if cfg.agent in agents and finished(run, cfg.train.steps):
                found.append((run, cfg))
    return found


def is_cached(run: Path, cache: dict[str, dict[str, Any]], episodes: int) -> bool:
    """Whether ``cache`` holds the run's probe over ``episodes`` episodes."""
    return cache.get(portable_path(run), {}).get("episodes") == episodes


def probe_cached(run: Path, cache: dict[str, dict[str, Any]], path: Path, episodes: int) -> dict[str, Any]:
    from nsrl.experiments.probes import onpolicy_probe

    key = portable_path(run)
    if is_cached(run, cache, episodes):
        return cache[key]
    result = {"run": key, **onpolicy_probe(run, episodes)}
    with open(path, "a") as f:
        f.write(json.dumps(result) + "\n")
    cache[key] = result
    return result


def main() -> None:
    ap = OneLineParser(prog="inference_vs_return.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("roots", type=Path, nargs="+", help="folders of runs (searched at any depth)")
    ap.add_argument("--agent", action="append", help="a TDE agent (repeatable; default tde-ogd)")
    ap.add_argument("--episodes", type=int, default=100, help="the probe's episodes per run")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    agents = args.agent or ["tde-ogd"]
    missing = [str(r) for r in args.roots if not r.is_dir()]
    if missing:
        ap.error(f"no such folder: {missing[0]}")
    if args.episodes < 2 or args.threads < 1:
        ap.error("--episodes must be at least 2 (the probe fits on even episodes, scores on odd) and"
                 " --threads at least 1")
    import torch

    torch.set_num_threads(args.threads)
    runs = runs_of(args.roots, agents)
    if not runs:
        raise UsageError(f"no finished run of {', '.join(agents)} under {', '.join(map(str, args.roots))}")
    args.out.mkdir(parents=True, exist_ok=True)
    cache_path = args.out / "probes.jsonl"
    cache = {}
    if cache_path.is_file():
        for line in cache_path.read_text().splitlines():
            if line.strip():
                d = json.loads(line)
                cache[d["run"]] = d
    table, by_cell, gone, failed = [], {}, [], []
    for run, cfg in runs:
        if not is_cached(run, cache, args.episodes) and RunFolder(run).latest_step() is None:
            gone.append(portable_path(run))  # finished, checkpoints deleted, never probed
            continue
        try:
            p = probe_cached(run, cache, cache_path, args.episodes)
        except Exception as e:  # one run's failure is said and the others are probed
            failed.append((portable_path(run), f"{type(e).__name__}: {e}"))
            print(f"{portable_path(run)}: probe failed: {failed[-1][1]}", file=sys.stderr, flush=True)
            continue
        train, _ = run_score(read_rows(run), cfg.train.steps, None)
        cell = (cfg.env.id, str(cfg.env.dynamics), str(cfg.env.uncertainty))
        table.append({"run": portable_path(run), "agent": cfg.agent, "env": cell[0], "dynamics": cell[1],
                      "uncertainty": cell[2], "seed": cfg.train.seed, "r2_v": p["r2_v"], "score": train})
        if not np.isnan(train):
            by_cell.setdefault(cell, []).append((p["r2_v"], train))
        print(f"{portable_path(run)}: r2_v {p['r2_v']:.3f}, score {train:.2f}", flush=True)
    if not table:
        raise UsageError(f"none of the {len(runs)} finished runs could be probed: {len(gone)} have no"
                         f" checkpoints left, {len(failed)} failed")
    cells = [(np.array([a for a, _ in v]), np.array([b for _, b in v])) for v in by_cell.values()]
    result = rank_correlations(cells)
    with open(args.out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)

    def line(name: str) -> str:
        r = result[name]
        if np.isnan(r["rho"]):
            if name == "pooled":
                return "not defined (needs three runs whose r2_v and scores are not all tied)"
            return "not defined (needs a cell of two runs whose ranks differ)"
        if r["ci95"] is None:
            why = ("every resample is tied" if result["resampled"]
                   else "one run per cell, nothing to resample within a cell")
            return f"{r['rho']:+.2f} (no interval: {why})"
        return f"{r['rho']:+.2f} [{r['ci95'][0]:+.2f}, {r['ci95'][1]:+.2f}]"

    text = (f"# Does better inference give more return? ({', '.join(agents)})\n\n"
            f"`python studies/inference_vs_return.py {' '.join(map(portable_path, args.roots))}"
            f" {' '.join('--agent ' + a for a in agents)} --episodes {args.episodes}`, git {git_sha()}\n\n"
            f"{result['runs']} runs in {result['cells']} cells. Spearman of the on-policy r2_v with the"
            " score (95% interval, runs resampled within their cell):\n\n"
            f"- pooled: {line('pooled')}\n- within cells: {line('within')}\n\n"
            "Per run: [`runs.csv`](runs.csv); the probes: [`probes.jsonl`](probes.jsonl).\n")
    if gone:
        text += (f"\nNot probed: {len(gone)} finished runs whose checkpoints were gone before a probe:\n\n"
                 + "".join(f"- `{g}`\n" for g in gone))
    if failed:
        text += (f"\nProbe failed: {len(failed)} runs (rerun the study to try them again):\n\n"
                 + "".join(f"- `{r}`: {why}\n" for r, why in failed))
    (args.out / "summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    run_script("inference_vs_return.py", main)
