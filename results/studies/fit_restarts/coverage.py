"""How well each Nav2D fit's fixed tasks cover the hidden square, beside the probe's r2_v
(docs/tde.md, "Failed fits"). The gap: the largest distance from a point of the square (a 61 x 61
grid) to its nearest task, in units of the range (3 m/s); the mean gap likewise.

    python results/studies/fit_restarts/coverage.py > results/studies/fit_restarts/coverage.txt
"""

import json
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from nsrl.envs import make_env
from nsrl.tde.data import as_nonstationary, draw_tasks
from nsrl.tde.fit import fit_seed

HERE = Path(__file__).parent
# (study folder, tasks, task sampling): fit 0 and fit 1 of every seed, restart 0 only.
STUDIES = (("nav2d_validate_300", 8, "uniform"), ("nav2d_validate_305", 8, "uniform"),
           ("nav2d_build", 8, "uniform"), ("nav2d_build_stratified", 8, "stratified"),
           ("nav2d_tasks16", 16, "uniform"))

ns = as_nonstationary(make_env("nsrl/Nav2D-v0"))
lo, hi = ns.hidden_low, ns.hidden_high
grid = np.stack(np.meshgrid(*[np.linspace(a, b, 61) for a, b in zip(lo, hi, strict=True)]), -1).reshape(-1, 2)


def gaps(tasks: np.ndarray) -> tuple[float, float]:
    d = np.linalg.norm(grid[:, None] - tasks[None], axis=-1).min(axis=1) / float(hi[0] - lo[0])
    return float(d.max()), float(d.mean())


rows = []
for study, n, sampling in STUDIES:
    for line in (HERE / study / "rows.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r.get("restart", 0) != 0:
            continue
        seed = fit_seed(r["fit_seed"], r.get("fit", 0))
        tasks = draw_tasks(ns, n, np.random.default_rng([int(seed), 0x7DE]), sampling)
        r2 = float(np.mean(r["r2_v"]))
        rows.append((study, r["fit_seed"], r.get("fit", 0), n, sampling, r2, *gaps(tasks)))
print(f"{'study':<24} {'seed':>5} {'fit':>3} {'tasks':>5} {'sampling':<10} {'r2_v':>6} {'max gap':>8}"
      f" {'mean gap':>8}")
for r in sorted(rows, key=lambda r: r[5]):
    print(f"{r[0]:<24} {r[1]:>5} {r[2]:>3} {r[3]:>5} {r[4]:<10} {r[5]:6.3f} {r[6]:8.3f} {r[7]:8.3f}")
for label, sub in (("8 tasks", [r for r in rows if r[3] == 8]), ("16 tasks", [r for r in rows if r[3] == 16]),
                   ("all", rows)):
    rho_max = spearmanr([r[5] for r in sub], [r[6] for r in sub]).statistic
    rho_mean = spearmanr([r[5] for r in sub], [r[7] for r in sub]).statistic
    print(f"{label}: {len(sub)} fits, Spearman of r2_v with the max gap {rho_max:+.2f}, with the mean gap"
          f" {rho_mean:+.2f}")
