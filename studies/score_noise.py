"""How much of the seeds' spread is episode noise? (issue 26: is the score stable across its seeds?)

A run's score is the mean of its train-episode returns over the last third of its steps (as every
nsrl table). Those returns scatter widely (on Nav2D an episode ends near +8 on arrival and below 0
on a collision), so a score carries its own sampling error, the standard error of that mean,
``SE = sd(returns) / sqrt(episodes)``, even for a learner that would do the same on every seed.
That formula takes the episodes as independent, an approximation: the hidden process runs on across
episodes, so neighbouring episodes share some of their luck.

The groups and pairs are ``nsrl aggregate``'s (the runs grouped by every setting in which they
differ; a copied run is refused). For every group this prints the episodes a score averages, the
runs' SE (root mean square) and the SD of the scores over seeds; then, per env, pooled over its
groups of two or more runs, the SD over seeds (within-group variances pooled) beside the SE. Where
the two are close the seeds differ about as much as their episodes' luck predicts, so more
episodes or more seeds, not another metric, narrow the intervals.

With ``--paired A:B`` (or ``KEY=A:B``, as ``nsrl aggregate``) also per cell: the SD of the per-seed
differences ``B - A``; ``sqrt(SD_A^2 + SD_B^2)``, what that SD would be were the two groups' scores
unrelated across seeds (an SD of the differences below it is what pairing by seed removes: the
shared hidden-process draws, shared luck of episodes, shared difficulty of a seed); and
``sqrt(SE_A^2 + SE_B^2)``, the part of the differences' SD that independent episode luck alone
would give.

    python studies/score_noise.py results/paper/full/runs/nav2d --paired sac:oracle
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from nsrl.errors import OneLineParser, run_script
from nsrl.experiments.aggregate import aggregate, pair_cell, pair_names, parse_pair, window_returns
from nsrl.experiments.config import load_config


def run_noise(returns: np.ndarray) -> dict[str, float]:
    n = len(returns)
    se = float(returns.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return {"episodes": n, "score": float(returns.mean()) if n else math.nan, "se": se}


def group_noise(runs: list[dict[str, float]]) -> dict[str, float]:
    """Runs, episodes per score, the SE (root mean square over runs) and the scores' SD over seeds."""
    scores = np.array([r["score"] for r in runs])
    return {
        "runs": len(runs),
        "episodes": float(np.mean([r["episodes"] for r in runs])),
        "se": math.sqrt(float(np.mean([r["se"] ** 2 for r in runs]))),
        "sd": float(scores.std(ddof=1)) if len(scores) > 1 else math.nan,
    }


def pooled_noise(groups: list[list[dict[str, float]]]) -> dict[str, float]:
    """Over the groups of two or more runs: the within-group variance of the scores pooled
    (``sum (n-1) var / sum (n-1)``) and the mean SE^2 of those groups' runs, as SDs."""
    used = [g for g in groups if len(g) > 1]
    dof = sum(len(g) - 1 for g in used)
    ss = sum(float(np.var([r["score"] for r in g], ddof=1)) * (len(g) - 1) for g in used)
    runs = [r for g in used for r in g]
    return {
        "runs": len(runs),
        "groups": len(used),
        "dof": dof,
        "sd": math.sqrt(ss / dof) if dof else math.nan,
        "se": math.sqrt(float(np.mean([r["se"] ** 2 for r in runs]))) if runs else math.nan,
    }


def paired_noise(a: list[dict[str, float]], b: list[dict[str, float]]) -> dict[str, float]:
    """``a`` and ``b``: the two sides' runs, seed by seed."""
    d = np.array([y["score"] - x["score"] for x, y in zip(a, b, strict=True)])

    def sd(x: list[float]) -> float:
        return float(np.std(x, ddof=1)) if len(x) > 1 else math.nan

    return {
        "seeds": len(d),
        "mean": float(d.mean()),
        "sd": sd(list(d)),
        "unrelated_sd": math.sqrt(sd([x["score"] for x in a]) ** 2 + sd([y["score"] for y in b]) ** 2),
        "noise_sd": math.sqrt(
            float(np.mean([x["se"] ** 2 + y["se"] ** 2 for x, y in zip(a, b, strict=True)]))
        ),
    }


def f2(v: float) -> str:
    return "-" if math.isnan(v) else f"{v:.2f}"


def noise_by_run(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Each scored run's episodes, score and SE, by its folder."""
    out = {}
    for item in result["_runs"]:
        if math.isnan(item["train"]):
            continue  # not finished, or no train episode in its window
        steps = load_config(Path(item["run"]) / "config.toml", saved=True).train.steps
        out[item["run"]] = run_noise(np.array(window_returns(item["rows"], steps)))
    return out


def main() -> None:
    ap = OneLineParser(
        prog="score_noise.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("roots", type=Path, nargs="+", help="folders of runs (searched at any depth)")
    ap.add_argument(
        "--paired",
        action="append",
        default=[],
        metavar="A:B",
        help="also the per-seed differences B - A per cell (A:B agents or KEY=A:B; repeatable)",
    )
    args = ap.parse_args()
    missing = [str(r) for r in args.roots if not r.is_dir()]
    if missing:
        ap.error(f"no such folder: {missing[0]}")
    pairs = [parse_pair(p) for p in args.paired]  # a bad one: UsageError, one line
    result = aggregate(args.roots, paired=pairs or None)
    noise = noise_by_run(result)
    keys = result["keys"]
    print("| " + " | ".join([*keys, "runs", "episodes per score", "SE", "SD over seeds"]) + " |")
    print("|" + "---|" * (len(keys) + 4))
    by_env: dict[str, list[list[dict[str, float]]]] = {}
    for g in result["groups"]:
        runs = [noise[r] for r in g["run_dirs"] if noise[r]["episodes"] > 1]
        if not runs:
            continue
        n = group_noise(runs)
        print(
            "| "
            + " | ".join(
                [*(str(g[k]) for k in keys), str(n["runs"]), f"{n['episodes']:.0f}", f2(n["se"]), f2(n["sd"])]
            )
            + " |"
        )
        by_env.setdefault(str(g.get("env.id", "all runs")), []).append(runs)
    print(
        "\nPooled over the groups of two or more runs: the SD over seeds (within-group variances"
        " pooled) beside the SE\n"
    )
    print("| env | groups | runs | degrees of freedom | SD over seeds | SE |")
    print("|---|---|---|---|---|---|")
    for env, groups in sorted(by_env.items()):
        p = pooled_noise(groups)
        print(f"| {env} | {p['groups']} | {p['runs']} | {p['dof']} | {f2(p['sd'])} | {f2(p['se'])} |")
    shown_pair = None
    for row in result.get("paired", []):
        what = pair_names(row)
        if what != shown_pair:
            shown_pair = what
            print(
                f"\n{what[0]} - {what[1]} per seed: the differences' SD; the SD they would have were the two"
                " groups' scores unrelated across seeds, sqrt(SD_A^2 + SD_B^2); the SD independent episode"
                " luck alone gives them, sqrt(SE_A^2 + SE_B^2)\n"
            )
            print("| cell | seeds | mean | SD of the differences | unrelated SD | episode-noise SD |")
            print("|---|---|---|---|---|---|")
        a = [noise[r] for r in row["runs"]["a"]]
        b = [noise[r] for r in row["runs"]["b"]]
        p = paired_noise(a, b)
        cell = pair_cell(row)
        shown = (f"| {cell or 'all runs'} | {p['seeds']} | {p['mean']:+.2f} | {f2(p['sd'])}"
                 f" | {f2(p['unrelated_sd'])} | {f2(p['noise_sd'])} |")
        print(shown)


if __name__ == "__main__":
    run_script("score_noise.py", main)
