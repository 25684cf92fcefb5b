"""How much of the seeds' spread is episode noise? (issue 26: is the score stable across its seeds?)

A run's score is the mean of its train-episode returns over the last third of its steps (as every
nsrl table). Those returns scatter widely (on Nav2D an episode ends near +8 on arrival and below 0
on a collision), so a score carries its own sampling error: the standard error of that mean,
``SE = sd(returns) / sqrt(episodes)``, even for a learner that would do the same on every seed.

For every group (env, dynamics, uncertainty, agent) of finished runs under the given folders
this prints the episodes a score averages, the runs' mean SE and the SD of the scores over seeds;
then per env, pooled over its groups, the SD over seeds (the within-group variances pooled) beside
the mean SE. Where the two are close the seeds differ about as much as their episodes' luck
predicts, so more episodes or more seeds, not another metric, narrow the intervals. With
``--paired A:B`` also per cell the SD of the per-seed differences ``B - A`` beside
``sqrt(SE_A^2 + SE_B^2)``, the SD the differences would have from episode luck if the two runs'
episodes were independent. Runs at one seed share the hidden process's draws, so their episodes'
luck is partly shared: an SD below that value is what pairing by seed removes.

    python studies/score_noise.py results/paper/full/runs/nav2d --paired sac:oracle
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from nsrl.errors import OneLineParser, UsageError, run_script
from nsrl.experiments.aggregate import find_runs, finished, read_rows
from nsrl.experiments.config import load_config


def window_returns(rows: list[dict[str, str]], steps: int) -> np.ndarray:
    """The train returns a run's score averages (``aggregate.run_score``'s default window)."""
    return np.array([float(r["return"]) for r in rows
                     if int(r["step"]) >= steps * 2 / 3 and r.get("phase", "train") == "train"])


def run_noise(returns: np.ndarray) -> dict[str, float]:
    n = len(returns)
    se = float(returns.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return {"episodes": n, "score": float(returns.mean()) if n else math.nan, "se": se}


def group_noise(runs: list[dict[str, float]]) -> dict[str, float]:
    """Runs, episodes per score, mean SE (root mean square) and the scores' SD over seeds."""
    scores = np.array([r["score"] for r in runs])
    return {"runs": len(runs), "episodes": float(np.mean([r["episodes"] for r in runs])),
            "se": math.sqrt(float(np.mean([r["se"] ** 2 for r in runs]))),
            "sd": float(scores.std(ddof=1)) if len(scores) > 1 else math.nan}


def pooled_noise(groups: list[list[dict[str, float]]]) -> dict[str, float]:
    """Over groups: the within-group variance of the scores pooled (``sum (n-1) var / sum (n-1)``)
    and the mean SE^2 of their runs, as SDs."""
    dof = sum(len(g) - 1 for g in groups if len(g) > 1)
    ss = sum(float(np.var([r["score"] for r in g], ddof=1)) * (len(g) - 1) for g in groups if len(g) > 1)
    runs = [r for g in groups for r in g]
    return {"runs": len(runs), "groups": len(groups), "dof": dof,
            "sd": math.sqrt(ss / dof) if dof else math.nan,
            "se": math.sqrt(float(np.mean([r["se"] ** 2 for r in runs])))}


Cell = tuple[str, str, str]  # env, dynamics, uncertainty


def collect(roots: list[Path]) -> dict[tuple[str, Cell], dict[int, dict[str, float]]]:
    """``{(agent, (env, dynamics, uncertainty)): {seed: run_noise}}`` over the finished runs."""
    out: dict[tuple[str, Cell], dict[int, dict[str, float]]] = {}
    for root in roots:
        for run in find_runs(root):
            cfg = load_config(run / "config.toml", saved=True)
            if not finished(run, cfg.train.steps):
                continue
            noise = run_noise(window_returns(read_rows(run), cfg.train.steps))
            if noise["episodes"] < 2:
                continue
            key = (cfg.agent, (cfg.env.id, str(cfg.env.dynamics), str(cfg.env.uncertainty)))
            out.setdefault(key, {})[cfg.train.seed] = noise
    return out


def paired_noise(a: dict[int, dict[str, float]], b: dict[int, dict[str, float]]) -> dict[str, Any]:
    seeds = sorted(set(a) & set(b))
    d = np.array([b[s]["score"] - a[s]["score"] for s in seeds])
    floor = math.sqrt(np.mean([a[s]["se"] ** 2 + b[s]["se"] ** 2 for s in seeds])) if seeds else math.nan
    return {"seeds": len(seeds), "mean": float(d.mean()) if len(d) else math.nan,
            "sd": float(d.std(ddof=1)) if len(d) > 1 else math.nan, "noise_sd": floor}


def f2(v: float) -> str:
    return "-" if math.isnan(v) else f"{v:.2f}"


def main() -> None:
    ap = OneLineParser(prog="score_noise.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("roots", type=Path, nargs="+", help="folders of runs (searched at any depth)")
    ap.add_argument("--paired", action="append", default=[], metavar="A:B",
                    help="also the per-seed differences B - A per cell (repeatable)")
    args = ap.parse_args()
    missing = [str(r) for r in args.roots if not r.is_dir()]
    if missing:
        ap.error(f"no such folder: {missing[0]}")
    pairs = []
    for p in args.paired:
        a, sep, b = p.partition(":")
        if not sep or not a or not b:
            ap.error(f"--paired takes A:B (two agents), got {p!r}")
        pairs.append((a, b))
    groups = collect(args.roots)
    if not groups:
        raise UsageError(f"no finished run under {', '.join(map(str, args.roots))}")
    print("| env | dynamics | uncertainty | agent | runs | episodes per score | mean SE | SD over seeds |")
    print("|---|---|---|---|---|---|---|---|")
    for (agent, (env, dyn, unc)), runs in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        g = group_noise(list(runs.values()))
        print(f"| {env} | {dyn} | {unc} | {agent} | {g['runs']} | {g['episodes']:.0f} | {f2(g['se'])}"
              f" | {f2(g['sd'])} |")
    print("\nPooled over each env's groups: the SD over seeds (within-group variances pooled) beside the"
          " mean SE\n")
    print("| env | groups | runs | degrees of freedom | SD over seeds | mean SE |")
    print("|---|---|---|---|---|---|")
    for env in sorted({cell[0] for _, cell in groups}):
        p = pooled_noise([list(r.values()) for (_, cell), r in groups.items() if cell[0] == env])
        print(f"| {env} | {p['groups']} | {p['runs']} | {p['dof']} | {f2(p['sd'])} | {f2(p['se'])} |")
    for a, b in pairs:
        cells = sorted({cell for agent, cell in groups if agent in (a, b)})
        print(f"\n{b} - {a} per seed: the differences' SD beside sqrt(SE_A^2 + SE_B^2), their SD from"
              " episode luck were the two runs' episodes independent\n")
        print("| env | dynamics | uncertainty | seeds | mean | SD of the differences"
              " | independent episode-noise SD |")
        print("|---|---|---|---|---|---|---|")
        for cell in cells:
            if (a, cell) in groups and (b, cell) in groups:
                p = paired_noise(groups[(a, cell)], groups[(b, cell)])
                print(f"| {cell[0]} | {cell[1]} | {cell[2]} | {p['seeds']} | {p['mean']:+.2f} | {f2(p['sd'])}"
                      f" | {f2(p['noise_sd'])} |")


if __name__ == "__main__":
    run_script("score_noise.py", main)
