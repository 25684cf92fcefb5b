"""Summarise run folders as a markdown table and copy their metrics into a results folder.

    python scripts/summarize_runs.py runs/nav2d_hu/*-s* --copy-to results/nav2d_sac_vs_oracle

Per agent: seeds, mean train-episode return over the last 1/3 of the steps (mean +- standard error
over seeds), mean deterministic-eval return over the same span, and wall time per run.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import statistics
import tomllib
from collections import defaultdict
from pathlib import Path


def summarize(run: Path) -> dict:
    cfg = tomllib.loads((run / "config.toml").read_text())
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    steps = cfg["train"]["steps"]
    late = [r for r in rows if int(r["step"]) >= steps * 2 / 3]
    train = [float(r["return"]) for r in late if r["phase"] == "train"]
    evals = [float(r["return"]) for r in late if r["phase"] == "eval"]
    return {
        "agent": cfg["agent"], "seed": cfg["train"]["seed"], "steps": steps,
        "train": statistics.fmean(train) if train else float("nan"),
        "eval": statistics.fmean(evals) if evals else float("nan"),
        "wall": float(rows[-1]["wall_time"]) if rows else 0.0,
    }


def mean_se(xs: list[float]) -> str:
    if len(xs) < 2:
        return f"{xs[0]:.2f}"
    return f"{statistics.fmean(xs):.2f} ± {statistics.stdev(xs) / len(xs) ** 0.5:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--copy-to", type=Path)
    args = ap.parse_args()
    by_agent: dict[str, list[dict]] = defaultdict(list)
    for run in args.runs:
        by_agent[summarize(run)["agent"]].append(summarize(run))
        if args.copy_to:
            args.copy_to.mkdir(parents=True, exist_ok=True)
            shutil.copy(run / "metrics.csv", args.copy_to / f"{run.name}.csv")
            shutil.copy(run / "config.toml", args.copy_to / f"{run.name}.toml")
    print("| agent | seeds | steps | train return, last third | eval return, last third | wall time/run |")
    print("|---|---|---|---|---|---|")
    for agent, rs in by_agent.items():
        seeds = ",".join(str(r["seed"]) for r in rs)
        walls = statistics.fmean(r["wall"] for r in rs)
        print(f"| `{agent}` | {seeds} | {rs[0]['steps']} | {mean_se([r['train'] for r in rs])} | "
              f"{mean_se([r['eval'] for r in rs])} | {walls / 60:.0f} min |")


if __name__ == "__main__":
    main()
