"""v_min_share and v_task_share of every saved model of the fit studies on ONE fresh check set per
env (40 fixed tasks x 100 random-policy transitions, seed 987654), beside the probe's r2_v; the
Spearman of each with r2_v (docs/tde.md, "Failed fits"). Models are in runs/ (megabytes each).

    python results/studies/fit_restarts/min_share.py > results/studies/fit_restarts/min_share.txt
"""

import json
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from nsrl.envs import make_env
from nsrl.tde.data import collect_task_data
from nsrl.tde.networks import TDEModel
from nsrl.tde.probe import encode_all
from nsrl.tde.quality import task_share, weakest_axis_share

HERE = Path(__file__).parent
# env: (study folder, models folder, candidate letter: f = fit, r = restart)
STUDIES = {
    "nsrl/Nav2D-v0": [("nav2d_validate_300", "runs/fit_validate", "f"),
                      ("nav2d_validate_305", "runs/fit_validate", "f"),
                      ("nav2d_build", "runs/fit_restarts", "r"),
                      ("nav2d_build_stratified", "runs/fit_restarts_stratified", "r"),
                      ("nav2d_tasks16", "runs/fit_tasks16", "f"),
                      ("nav2d_tasks16_strat_300", "runs/fit_tasks16_strat", "f"),
                      ("nav2d_tasks16_strat_303", "runs/fit_tasks16_strat", "f")],
    "nsrl/DroneWind-v0": [("drone_validate_300", "runs/fit_validate", "f"),
                          ("drone_validate_305", "runs/fit_validate", "f"),
                          ("drone_tasks16_validate", "runs/fit_tasks16_drone", "f")],
}

torch.set_num_threads(1)
for env_id, studies in STUDIES.items():
    env = make_env(env_id)
    check = collect_task_data(env, 40, 100, 987654).tau_NMT
    out = []
    for study, models, letter in studies:
        for line in (HERE / study / "rows.jsonl").read_text().splitlines():
            r = json.loads(line)
            k = r.get("fit", r.get("restart"))
            model = TDEModel.load(f"{models}/{env_id.replace('/', '_')}-s{r['fit_seed']}-{letter}{k}.pt")
            _, v = encode_all(model, check.reshape(-1, check.shape[-1]))
            v = v.reshape(*check.shape[:2], -1)
            out.append((study, r["fit_seed"], k, float(np.mean(r["r2_v"])),
                        weakest_axis_share(v, len(model.hidden_names)), task_share(v)))
    print(f"# {env_id}: {len(out)} models")
    print(f"{'study':<26} {'seed':>5} {'#':>2} {'r2_v':>6} {'v_min_share':>11} {'v_task_share':>12}")
    for o in sorted(out, key=lambda o: o[3]):
        print(f"{o[0]:<26} {o[1]:>5} {o[2]:>2} {o[3]:6.3f} {o[4]:11.3f} {o[5]:12.3f}")
    truth = [o[3] for o in out]
    print(f"Spearman with r2_v: v_min_share {spearmanr([o[4] for o in out], truth).statistic:+.2f},"
          f" v_task_share {spearmanr([o[5] for o in out], truth).statistic:+.2f}\n")
