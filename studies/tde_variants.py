"""Two TDE-agent variants on the same seeds: returns, paired gains with intervals, and the TDE probes.

    python studies/tde_variants.py --a runs/i12/base --b runs/i12/improved --seeds 10 11 12 13 14 \\
        --out results/comparisons/tde_agent_variants

Run folders are ``<prefix>-s<seed>``. Per run: the mean train-episode return over the last third
of the steps, the mean deterministic-eval return over the same span, the on-policy probe
(``nsrl tde probe --run``, 100 episodes) and the fixed-task / moving-process probe of the run's
final TDE (``tde_refit.pt`` if it refitted, else ``tde.pt``; ``--changing-steps 20000`` in the
run's own process). Then per-seed differences ``b - a`` with their mean, standard error and a 95%
percentile-bootstrap interval over seeds (10000 resamples), for returns and probes. Writes
``summary.md`` and ``runs.jsonl`` to ``--out`` and copies each run's ``metrics.csv``,
``config.toml`` and ``tde_report.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from summarize_runs import summarize

from nsrl.experiments.runner import load_run_config


def cli_json(*args: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "nsrl.cli", *args, "--json"], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout)


CACHE = "tde_variants_measure.json"


def measure(run: Path) -> dict:
    """The run's numbers; cached in the run folder (``tde_variants_measure.json``) once measured."""
    cache = run / CACHE
    if cache.is_file():
        return json.loads(cache.read_text())
    row = summarize(run)
    cfg = load_run_config(run)
    onp = cli_json("tde", "probe", "--run", str(run), "--episodes", "100")
    model = run / "tde_refit.pt" if (run / "tde_refit.pt").is_file() else run / "tde.pt"
    fixed = cli_json("tde", "probe", str(model), "--env", cfg.env.id, "--seed", "2", "--changing-steps",
                     "20000", "--dynamics", str(cfg.env.dynamics), "--uncertainty", str(cfg.env.uncertainty))
    report = json.loads((run / "tde_report.json").read_text())
    out = {
        "run": str(run), "seed": row["seed"], "train": row["train"], "eval": row["eval"],
        "wall_s": row["wall"], "onpolicy_r2_v": onp["r2_v"], "onpolicy_r2_u": onp["r2_u"],
        "onpolicy_r2_s": onp["r2_s"], "probe_model": model.name, "r2_v": fixed["r2_v"],
        "r2_v_changing": fixed["r2_v_changing"], "r2_u_beyond_s": fixed["r2_u_beyond_s"],
        "fit_env_steps": report.get("env_steps", 0), "refit_env_steps": report.get("refit_env_steps", 0),
        "v_task_share": report.get("quality", {}).get("v_task_share"),
    }
    cache.write_text(json.dumps(out))
    return out


def paired(a: list[float], b: list[float], rng: np.random.Generator) -> str:
    d = np.asarray(b) - np.asarray(a)
    se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
    boot = d[rng.integers(0, len(d), size=(10000, len(d)))].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return f"{d.mean():+.2f} ± {se:.2f} [{lo:+.2f}, {hi:+.2f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", required=True, help="prefix of variant A's run folders (<prefix>-s<seed>)")
    ap.add_argument("--b", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--measure-only", nargs="+", type=Path, metavar="RUN",
                    help="only measure (and cache) these finished runs")
    args = ap.parse_args()
    if args.measure_only:
        for run in args.measure_only:
            print(json.dumps(measure(run)))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    rows = {"a": [], "b": []}
    with open(args.out / "runs.jsonl", "w") as f:
        for key, prefix in (("a", args.a), ("b", args.b)):
            for s in args.seeds:
                run = Path(f"{prefix}-s{s}")
                r = measure(run)
                rows[key].append(r)
                f.write(json.dumps({"variant": key, **r}) + "\n")
                dest = args.out / f"{run.name}"
                dest.mkdir(exist_ok=True)
                for name in ("metrics.csv", "config.toml", "tde_report.json"):
                    shutil.copy(run / name, dest / name)
    rng = np.random.default_rng(0)
    cols = [("train", "train return, last third"), ("eval", "eval return, last third"),
            ("onpolicy_r2_v", "on-policy r2_v"), ("r2_v", "probe r2_v (fixed tasks)"),
            ("r2_v_changing", "probe r2_v_changing"), ("r2_u_beyond_s", "r2_u_beyond_s")]
    lines = [f"# {args.a} (a) vs {args.b} (b), seeds {' '.join(map(str, args.seeds))}", "",
             "| variant | seeds | " + " | ".join(c[1] for c in cols) + " | TDE env steps | wall/run |",
             "|---|---|" + "---|" * len(cols) + "---|---|"]
    for key, prefix in (("a", args.a), ("b", args.b)):
        rs = rows[key]
        cells = []
        for c, _ in cols:
            xs = [r[c] for r in rs]
            sd = statistics.stdev(xs) / len(xs) ** 0.5 if len(xs) > 1 else 0.0
            cells.append(f"{statistics.fmean(xs):.2f} ± {sd:.2f}")
        steps = statistics.fmean(r["fit_env_steps"] + r["refit_env_steps"] for r in rs)
        wall = statistics.fmean(r["wall_s"] for r in rs) / 60
        lines.append(f"| {key}: `{prefix}` | {len(rs)} | " + " | ".join(cells)
                     + f" | {steps:.0f} | {wall:.0f} min |")
    lines += ["", "Per-seed differences b - a: mean ± standard error [95% bootstrap interval over seeds]", "",
              "| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols),
              "| " + " | ".join(paired([r[c] for r in rows["a"]], [r[c] for r in rows["b"]], rng)
                                for c, _ in cols) + " |", "",
              "| seed | " + " | ".join(f"a {c[0]} | b {c[0]}" for c in cols[:3]) + " |",
              "|---|" + "---|---|" * 3]
    for ra, rb in zip(rows["a"], rows["b"], strict=True):
        pairs = " | ".join(f"{ra[c]:.2f} | {rb[c]:.2f}" for c, _ in cols[:3])
        lines.append(f"| {ra['seed']} | {pairs} |")
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
