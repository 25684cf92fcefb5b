"""Does a trained TDE agent's ``v`` track the hidden parameter along its own trajectories?

``nsrl tde probe`` scores the TDE on random-policy transitions under fixed tasks. This script asks
the question that matters for the agent: along the trained policy's own (deterministic) episodes
in the run's non-stationary env, how well does a linear map from ``v_{t+1} = enc(s_t, a_t, r_t,
s_{t+1})|_V`` predict the hidden value that acted during that transition? The map is fitted on the
even episodes and scored (R^2) on the odd ones. It also reports the same with ``u`` (should be
low) and the share of transitions right after a task change.

    python scripts/onpolicy_probe.py runs/nav2d_hu/tde-ogd-s0 --episodes 20
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from nsrl.experiments.runner import configure_torch, load_trained
from nsrl.tde.probe import ols_r2


def rollouts(run_dir: Path, episodes: int, seed: int) -> dict[str, np.ndarray]:
    run, _ = load_trained(run_dir)
    configure_torch(run.cfg)
    agent, env = run.agent, run.make()
    model = getattr(agent, "model", None)
    if model is None:
        raise SystemExit(f"{run_dir}: agent {run.cfg.agent!r} has no TDE")
    env.reset(seed=seed)
    rows: dict[str, list] = {"v": [], "u": [], "hidden": [], "episode": [], "changed": []}
    for ep in range(episodes):
        obs, info = env.reset()
        agent.begin_episode(obs, info)
        acting, done = info["hidden"], False
        while not done:
            action = agent.act(explore=False)
            nxt, reward, terminated, truncated, info = env.step(action)
            with torch.no_grad():
                tau = torch.from_numpy(model.transition(obs, action, float(reward), nxt))[None]
                u, v = model.encode(tau)
            rows["v"].append(v[0].numpy())
            rows["u"].append(u[0].numpy())
            rows["hidden"].append(acting)
            rows["episode"].append(ep)
            rows["changed"].append(info["task_changed"])
            agent.observe(action, float(reward), nxt, terminated, truncated, info, learn=False)
            acting, obs = info["hidden"], nxt
            done = terminated or truncated
    return {k: np.asarray(v) for k, v in rows.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=12345)
    args = ap.parse_args()
    for run_dir in args.runs:
        d = rollouts(run_dir, args.episodes, args.seed)
        fit, test = d["episode"] % 2 == 0, d["episode"] % 2 == 1
        r2_v = ols_r2(d["v"][fit], d["hidden"][fit], d["v"][test], d["hidden"][test])
        r2_u = ols_r2(d["u"][fit], d["hidden"][fit], d["u"][test], d["hidden"][test])
        print(json.dumps({
            "run": str(run_dir), "transitions": len(d["v"]),
            "r2_v": float(r2_v.mean()), "r2_u": float(r2_u.mean()),
            "r2_v_per_dim": [round(float(x), 3) for x in r2_v],
            "changed_frac": float(d["changed"].mean()),
        }))


if __name__ == "__main__":
    main()
