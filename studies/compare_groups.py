"""Compare named groups of runs (one run per seed): learning curves in one figure, the score per
group, and per-seed differences against a reference group with bootstrap intervals (issue 13).

    python studies/compare_groups.py --out results/comparisons/baselines_nav2d --reference sac \\
        --group "sac=runs/i12/sac-s1[012]" --group "lilac=runs/i13/highhigh/lilac-s*" ...

Score: mean train-episode return over the last third of the steps, and the mean deterministic-eval
return over the same span (the form of every results table in nsrl). Seeds pair runs across groups
(seed ``s`` of every agent sees the same hidden sequence). Writes ``summary.md``, ``runs.csv``,
``curves_train.png``, ``curves_eval.png`` and each run's ``metrics.csv`` and ``config.toml`` under
``OUT/runs/<group>-s<seed>/``.
"""

from __future__ import annotations

import argparse
import csv
import glob
import shutil
import statistics
import sys
import tomllib
from pathlib import Path

import numpy as np

from nsrl.experiments import stats
from nsrl.experiments.figures import plot_runs


def score(run: Path) -> dict[str, float | int]:
    cfg = tomllib.loads((run / "config.toml").read_text())
    steps = cfg["train"]["steps"]
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    late = [r for r in rows if int(r["step"]) >= steps * 2 / 3]
    train = [float(r["return"]) for r in late if r["phase"] == "train"]
    evals = [float(r["return"]) for r in late if r["phase"] == "eval"]
    return {
        "seed": int(cfg["train"]["seed"]), "steps": int(rows[-1]["step"]) if rows else 0,
        "train": statistics.fmean(train) if train else float("nan"),
        "eval": statistics.fmean(evals) if evals else float("nan"),
        "wall_min": float(rows[-1]["wall_time"]) / 60 if rows else float("nan"),
    }


def mean_se(xs: list[float]) -> str:
    if not xs:
        return "-"
    se = statistics.stdev(xs) / len(xs) ** 0.5 if len(xs) > 1 else float("nan")
    return f"{statistics.fmean(xs):.2f} ± {se:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--group", action="append", required=True, help="NAME=GLOB of run folders")
    ap.add_argument("--reference", help="group the per-seed differences are taken against")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--title", default="")
    args = ap.parse_args(argv)
    groups: dict[str, list[Path]] = {}
    for spec in args.group:
        name, sep, pattern = spec.partition("=")
        runs = sorted(Path(p) for p in glob.glob(pattern) if (Path(p) / "metrics.csv").is_file())
        if not sep or not runs:
            print(f"compare_groups: bad or empty --group {spec!r}", file=sys.stderr)
            return 2
        groups[name] = runs
    if args.reference and args.reference not in groups:
        print(f"compare_groups: --reference {args.reference!r} is not a group", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    scores = {g: {r: score(r) for r in runs} for g, runs in groups.items()}
    lines = [f"# {args.title}" if args.title else "# Groups of runs", "",
             "Train / eval return over the last third of the steps, mean ± standard error over seeds.", "",
             "| group | seeds | train | eval | wall per run (min) |", "|---|---|---|---|---|"]
    table = []
    for g, per in scores.items():
        vals = list(per.values())
        seeds = ",".join(str(v["seed"]) for v in vals)
        walls = [v["wall_min"] for v in vals]
        lines.append(f"| {g} | {seeds} | {mean_se([v['train'] for v in vals])} | "
                     f"{mean_se([v['eval'] for v in vals])} | {statistics.fmean(walls):.0f} |")
        for r, v in per.items():
            table.append({"group": g, "run": str(r), **v})
    if args.reference:
        ref = {v["seed"]: v for v in scores[args.reference].values()}
        lines += ["", f"Per-seed differences against `{args.reference}` (same seeds), mean ± standard"
                  " error and 95% bootstrap interval of the mean:", "",
                  "| group | seeds | train diff | train 95% | eval diff | eval 95% |",
                  "|---|---|---|---|---|---|"]
        for g, per in scores.items():
            if g == args.reference:
                continue
            pairs = [(v, ref[v["seed"]]) for v in per.values() if v["seed"] in ref]
            if len(pairs) < 2:
                continue
            cells = []
            for key in ("train", "eval"):
                d = np.array([a[key] - b[key] for a, b in pairs])
                lo, hi = stats.interval(d)
                cells += [mean_se(list(d)), f"[{lo:+.2f}, {hi:+.2f}]"]
            lines.append(f"| {g} | {len(pairs)} | " + " | ".join(cells) + " |")
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    with open(args.out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    labels = {r: g for g, runs in groups.items() for r in runs}
    every = [r for runs in groups.values() for r in runs]
    for phase in ("train", "eval"):
        plot_runs(every, args.out / f"curves_{phase}.png", title=args.title or None, phase=phase,
                  labels=labels)
    for g, per in scores.items():
        for r, v in per.items():
            dest = args.out / "runs" / f"{g}-s{v['seed']}"
            dest.mkdir(parents=True, exist_ok=True)
            for name in ("metrics.csv", "config.toml", "provenance.jsonl"):
                if (r / name).is_file():
                    shutil.copy(r / name, dest / name)
    print((args.out / "summary.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
