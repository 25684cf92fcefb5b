"""Do the fit report's numbers (no true hidden values) track the probe's R^2 (true values)?

For each saved TDE model and its probe row in a JSON-lines file of ``studies/tde_ablations.py``,
this collects fresh fixed-task transitions (not the probe's), computes
:func:`nsrl.tde.quality.fit_quality` on them, and prints both side by side with the rank
correlation over models.

    python studies/fit_quality.py --models runs/tde_models \
        --rows results/studies/tde_ablations/nav2d.jsonl results/studies/tde_fits/nav2d.jsonl \
        results/studies/tde_fits/nav2d_ae8000.jsonl results/studies/tde_fits/drone.jsonl
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from nsrl import make_env
from nsrl.tde import TDEModel
from nsrl.tde.data import collect_task_data
from nsrl.tde.quality import fit_quality


def spearman(a: list[float], b: list[float]) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--rows", type=Path, nargs="+", required=True)
    ap.add_argument("--tasks", type=int, default=8)
    ap.add_argument("--transitions", type=int, default=250)
    ap.add_argument("--seed", type=int, default=31337)
    args = ap.parse_args()
    torch.set_num_threads(1)
    data: dict[str, np.ndarray] = {}
    table = []
    for rows in args.rows:
        for line in rows.read_text().splitlines():
            row = json.loads(line)
            name = f"{row['env'].replace('/', '_')}-{row['variant']}-s{row['fit_seed']}.pt"
            path = args.models / name
            if not path.is_file() or row.get("hidden"):
                continue
            if row["env"] not in data:
                env = make_env(row["env"])
                data[row["env"]] = collect_task_data(env, args.tasks, args.transitions, args.seed).tau_NMT
            q = fit_quality(TDEModel.load(path), data[row["env"]])
            table.append((row["env"], row["variant"], row["fit_seed"], float(np.mean(row["r2_v"])),
                          float(np.mean(row["r2_u"])), q))
    print(f"# fresh fixed tasks: {args.tasks} x {args.transitions} random-policy transitions,"
          f" seed {args.seed}")
    print("| env | variant | fit seed | probe r2_v | probe r2_u | v_task_share | u_task_share"
          " | ae | recon | swap |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    seen = set()
    for env, variant, s, r2v, r2u, q in table:
        if (env, variant, s) in seen:
            continue
        seen.add((env, variant, s))
        print(f"| {env} | {variant} | {s} | {r2v:.3f} | {r2u:.3f} | {q['v_task_share']:.3f} |"
              f" {q['u_task_share']:.3f} | {q['ae']:.3f} | {q['recon']:.3f} | {q['swap']:.3f} |")
    for env in sorted({t[0] for t in table}):
        rows = [t for t in table if t[0] == env]
        if len(rows) > 2:
            r2v, r2u = [t[3] for t in rows], [t[4] for t in rows]
            vs, us = [t[5]["v_task_share"] for t in rows], [t[5]["u_task_share"] for t in rows]
            print(f"{env}: Spearman(r2_v, v_task_share) = {spearman(r2v, vs):.3f},"
                  f" Spearman(r2_u, u_task_share) = {spearman(r2u, us):.3f},"
                  f" Spearman(r2_v, -swap) = {spearman(r2v, [-t[5]['swap'] for t in rows]):.3f}"
                  f" over {len(rows)} fits")


if __name__ == "__main__":
    main()
