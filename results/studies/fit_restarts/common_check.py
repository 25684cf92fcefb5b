# One fresh check set (40 fixed tasks x 100 random-policy transitions, seed 987654) for every saved model
# of nav2d_build and nav2d_build_stratified: v_task_share and v_linear on it, beside the probe r2_v.
# python results/studies/fit_restarts/common_check.py  (models in runs/fit_restarts*, from the two studies)
import glob, json, sys
import numpy as np
from nsrl.envs import make_env
from nsrl.tde.data import collect_task_data
from nsrl.tde.networks import TDEModel
from nsrl.tde.quality import fit_quality, v_linear
import torch
torch.set_num_threads(1)
env = make_env("nsrl/Nav2D-v0")
check = collect_task_data(env, 40, 100, 987654)
rows = {}
for f in ["nav2d_build", "nav2d_build_stratified"]:
    for l in open(f"results/studies/fit_restarts/{f}/rows.jsonl"):
        r = json.loads(l); rows[(f, r["fit_seed"], r["restart"])] = r
out = []
for (f, s, k), r in rows.items():
    d = "runs/fit_restarts" if f == "nav2d_build" else "runs/fit_restarts_stratified"
    m = TDEModel.load(f"{d}/nsrl_Nav2D-v0-s{s}-r{k}.pt")
    q = fit_quality(m, check.tau_NMT, 0)
    out.append((f[12:] or "uniform", s, k, np.mean(r["r2_v"]), q["v_task_share"], v_linear(m, check.tau_NMT)))
for o in sorted(out, key=lambda o: o[3]):
    print("%-10s s%d r%d r2_v %.3f share %.3f lin %.3f" % o)
a = np.array([o[3] for o in out]); b = np.array([o[4] for o in out])
ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
print("spearman share", np.corrcoef(ra, rb)[0, 1], "n", len(out))
