"""v_task_share of every saved model of the building studies on ONE fresh check set (40 fixed tasks x
100 random-policy transitions, seed 987654), beside the probe's r2_v; docs/tde.md, "Failed fits".

    python results/studies/fit_restarts/common_check.py  # models in runs/fit_restarts*, from the two studies
"""

import json
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from nsrl.envs import make_env
from nsrl.tde.data import collect_task_data
from nsrl.tde.networks import TDEModel
from nsrl.tde.quality import fit_quality, v_linear

HERE = Path(__file__).parent
STUDIES = {"uniform": ("nav2d_build", "runs/fit_restarts"),
           "stratified": ("nav2d_build_stratified", "runs/fit_restarts_stratified")}

torch.set_num_threads(1)
check = collect_task_data(make_env("nsrl/Nav2D-v0"), 40, 100, 987654)
out = []
for name, (study, models) in STUDIES.items():
    for line in (HERE / study / "rows.jsonl").read_text().splitlines():
        r = json.loads(line)
        m = TDEModel.load(f"{models}/nsrl_Nav2D-v0-s{r['fit_seed']}-r{r['restart']}.pt")
        share = fit_quality(m, check.tau_NMT, 0)["v_task_share"]
        out.append((name, r["fit_seed"], r["restart"], float(np.mean(r["r2_v"])), share,
                    v_linear(m, check.tau_NMT)))
for name, seed, restart, r2, share, lin in sorted(out, key=lambda o: o[3]):
    print(f"{name:<10} s{seed} r{restart} r2_v {r2:.3f} share {share:.3f} lin {lin:.3f}")
rho = spearmanr([o[3] for o in out], [o[4] for o in out]).statistic
print(f"spearman share {rho} n {len(out)}")
