"""Summarise run folders as a markdown table and copy their metrics into a results folder.

Superseded by ``nsrl aggregate`` (groups, IQM, bootstrap intervals, ``--paired``, a tidy CSV); kept
because the commands recorded beside the earlier results in ``results/`` call it.

    python scripts/summarize_runs.py runs/nav2d_hu/*-s* --copy-to results/nav2d_sac_vs_oracle

Per agent: seeds, mean train-episode return over the last 1/3 of the steps (mean +- standard error
over seeds), mean deterministic-eval return over the same span, wall time per run, and the mean
length of the span's train episodes (below the env's limit where episodes end early, e.g. falls).
``--paired sac:oracle`` adds a table of the per-seed differences (oracle - sac; seed s of two
agents trained from one config sees the same hidden sequence), with their mean +- standard error.
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import statistics
import tomllib
from collections import defaultdict
from pathlib import Path

from nsrl.cli.args import OneLineParser


def summarize(run: Path, window: tuple[int, int] | None = None) -> dict:
    """Mean train and eval return over the last third of the run's steps, or over ``window``
    (steps in ``(lo, hi]``)."""
    cfg = tomllib.loads((run / "config.toml").read_text())
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    steps = cfg["train"]["steps"]
    if window is None:
        late = [r for r in rows if int(r["step"]) >= steps * 2 / 3]
    else:
        late = [r for r in rows if window[0] < int(r["step"]) <= window[1]]
    train = [float(r["return"]) for r in late if r["phase"] == "train"]
    evals = [float(r["return"]) for r in late if r["phase"] == "eval"]
    lengths = [float(r["length"]) for r in late if r["phase"] == "train"]
    return {
        "agent": cfg["agent"], "seed": cfg["train"]["seed"], "steps": steps,
        "train": statistics.fmean(train) if train else float("nan"),
        "eval": statistics.fmean(evals) if evals else float("nan"),
        "length": statistics.fmean(lengths) if lengths else float("nan"),
        "wall": float(rows[-1]["wall_time"]) if rows else 0.0,
    }


def mean_se(xs: list[float]) -> str:
    if any(math.isnan(x) for x in xs):
        return "- (a run has no rows in the span)"
    if len(xs) < 2:
        return f"{xs[0]:.2f}"
    return f"{statistics.fmean(xs):.2f} ± {statistics.stdev(xs) / len(xs) ** 0.5:.2f}"


def paired_table(by_agent: dict[str, list[dict]], a: str, b: str) -> list[str]:
    """Markdown rows of the per-seed differences ``b - a`` (train and eval) and their mean +- SE."""
    runs_a = {r["seed"]: r for r in by_agent[a]}
    runs_b = {r["seed"]: r for r in by_agent[b]}
    seeds = sorted(set(runs_a) & set(runs_b))
    lines = [f"| seed | `{a}` train | `{b}` train | {b} - {a} | `{a}` eval | `{b}` eval | {b} - {a} |",
             "|---|---|---|---|---|---|---|"]
    for s in seeds:
        ra, rb = runs_a[s], runs_b[s]
        lines.append(f"| {s} | {ra['train']:.2f} | {rb['train']:.2f} | {rb['train'] - ra['train']:+.2f} | "
                     f"{ra['eval']:.2f} | {rb['eval']:.2f} | {rb['eval'] - ra['eval']:+.2f} |")
    d_train = [runs_b[s]["train"] - runs_a[s]["train"] for s in seeds]
    d_eval = [runs_b[s]["eval"] - runs_a[s]["eval"] for s in seeds]
    lines.append(f"| mean ± SE | | | {mean_se(d_train)} | | | {mean_se(d_eval)} |")
    return lines


def main() -> None:
    ap = OneLineParser(prog="summarize_runs.py", description=__doc__,
                       formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--copy-to", type=Path)
    ap.add_argument("--window", metavar="LO:HI",
                    help="average over steps in (LO, HI] instead of the last third")
    ap.add_argument("--paired", metavar="A:B",
                    help="also print the per-seed differences B - A between two agents")
    args = ap.parse_args()
    pair = None
    if args.paired is not None:
        pair = args.paired.split(":")
        if len(pair) != 2 or not all(pair) or pair[0] == pair[1]:
            ap.error(f"--paired must be A:B with two different agent names, got {args.paired!r}")
    window = None
    if args.window is not None:
        try:
            window = tuple(int(x) for x in args.window.split(":"))
        except ValueError:
            window = ()
        if len(window) != 2 or not 0 <= window[0] < window[1]:
            ap.error(f"--window must be LO:HI with 0 <= LO < HI, got {args.window!r}")
    by_agent: dict[str, list[dict]] = defaultdict(list)
    for run in args.runs:
        summary = summarize(run, window)
        by_agent[summary["agent"]].append(summary)
    if pair is not None:
        missing = [a for a in pair if a not in by_agent]
        if missing:
            ap.error(f"--paired: no run of agent {missing[0]!r} among the runs "
                     f"(agents: {', '.join(sorted(by_agent))})")
        if not {r["seed"] for r in by_agent[pair[0]]} & {r["seed"] for r in by_agent[pair[1]]}:
            ap.error(f"--paired: agents {pair[0]!r} and {pair[1]!r} have no seed in common")
    if args.copy_to:
        args.copy_to.mkdir(parents=True, exist_ok=True)
        for run in args.runs:
            shutil.copy(run / "metrics.csv", args.copy_to / f"{run.name}.csv")
            shutil.copy(run / "config.toml", args.copy_to / f"{run.name}.toml")
    span = "last third" if window is None else f"steps {window[0]}-{window[1]}"
    print(f"| agent | seeds | steps | train return, {span} | eval return, {span} | wall time/run | "
          "train episode length |")
    print("|---|---|---|---|---|---|---|")
    for agent, rs in by_agent.items():
        seeds = ",".join(str(r["seed"]) for r in rs)
        walls = statistics.fmean(r["wall"] for r in rs)
        print(f"| `{agent}` | {seeds} | {rs[0]['steps']} | {mean_se([r['train'] for r in rs])} | "
              f"{mean_se([r['eval'] for r in rs])} | {walls / 60:.0f} min | "
              f"{mean_se([r['length'] for r in rs])} |")
    if pair is not None:
        print()
        print("\n".join(paired_table(by_agent, *pair)))


if __name__ == "__main__":
    main()
