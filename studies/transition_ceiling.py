"""How much of the hidden value one transition holds: a supervised ceiling for any TDE's ``v``.

An MLP is trained on the true hidden value (which TDE never sees) from one transition
``tau = (s, a, r, s')``, in the setting the probe scores: random-policy transitions of fixed
tasks drawn uniformly over the bounds, and random-policy steps of the env's own moving hidden
process (``--dynamics``/``--uncertainty``). Each is scored on held-out data by R^2 (mean over
hidden dimensions, predictions clipped to the bounds as the probe does). No unsupervised encoder
of one transition can be expected above it; the gap to the probe's ``r2_v`` is what TDE leaves.

    python studies/transition_ceiling.py --env nsrl/Nav2D-v0 --dynamics high --uncertainty high
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from torch import nn

from nsrl import make_env
from nsrl.nn import mlp
from nsrl.tde.data import collect_task_data, random_transitions
from nsrl.tde.probe import r2_score


def features(tau: np.ndarray, obs_dim: int) -> np.ndarray:
    """``(s, a, r, s' - s)``: the change of the state, which small against the state itself would
    otherwise be lost to the input scaling (TDE's ``delta_next``)."""
    x = tau.reshape(-1, tau.shape[-1]).astype(np.float64)
    x[:, -obs_dim:] -= x[:, :obs_dim]
    return x


def train_regressor(x: np.ndarray, y: np.ndarray, steps: int, seed: int) -> nn.Module:
    torch.manual_seed(seed)
    xm, xs = x.mean(0), x.std(0) + 1e-6
    ym, ys = y.mean(0), y.std(0) + 1e-6
    net = mlp(x.shape[1], y.shape[1], (256, 256))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    xt = torch.from_numpy((x - xm) / xs).float()
    yt = torch.from_numpy((y - ym) / ys).float()
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        idx = torch.from_numpy(rng.integers(0, len(xt), 256))
        loss = (net(xt[idx]) - yt[idx]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    def predict(x_new: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = net(torch.from_numpy((x_new - xm) / xs).float()).numpy()
        return out * ys + ym

    return predict  # type: ignore[return-value]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="nsrl/Nav2D-v0")
    ap.add_argument("--dynamics", default="high")
    ap.add_argument("--uncertainty", default="high")
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--transitions", type=int, default=200)
    ap.add_argument("--stream", type=int, default=40000, help="moving-process steps (train and test each)")
    ap.add_argument("--steps", type=int, default=4000, help="regressor optimiser steps")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    env = make_env(args.env, dynamics=args.dynamics, uncertainty=args.uncertainty)
    lo, hi = env.hidden_low.astype(np.float64), env.hidden_high.astype(np.float64)
    out: dict = {"env": args.env, "dynamics": args.dynamics, "uncertainty": args.uncertainty,
                 "seed": args.seed, "regressor": "MLP 2x256, Adam 1e-3, batch 256", "steps": args.steps}
    # fixed tasks: train on half the tasks, score on the other half
    data = collect_task_data(env, args.tasks, args.transitions, 10_000 + args.seed)
    env.set_task(None)
    n = args.tasks // 2
    x, y = data.tau_NMT, np.broadcast_to(data.tasks_NH[:, None], (*data.tau_NMT.shape[:2], len(lo)))
    flat = lambda a: a.reshape(-1, a.shape[-1])  # noqa: E731
    od = data.obs_dim
    pred = train_regressor(features(x[:n], od), flat(y[:n]), args.steps, args.seed)
    out["r2_fixed_tasks"] = float(r2_score(flat(y[n:]), np.clip(pred(features(x[n:], od)), lo, hi)).mean())
    # the moving process: train on one stream, score on another
    tr_x, tr_y, _ = random_transitions(env, args.stream, 20_000 + args.seed)
    te_x, te_y, _ = random_transitions(env, args.stream, 30_000 + args.seed)
    # what TDE faces: a reader fitted on fixed tasks only, scored in the moving process
    out["r2_changing_fitted_on_fixed"] = float(
        r2_score(te_y, np.clip(pred(features(te_x, od)), lo, hi)).mean())
    pred = train_regressor(features(tr_x, od), tr_y, args.steps, args.seed)
    out["r2_changing"] = float(r2_score(te_y, np.clip(pred(features(te_x, od)), lo, hi)).mean())
    changed = np.r_[False, np.any(te_y[1:] != te_y[:-1], axis=1)]
    out["changed_frac"] = float(changed.mean())
    keep = ~changed  # drop the transitions whose s was observed under the previous value
    out["r2_changing_no_straddle"] = float(
        r2_score(te_y[keep], np.clip(pred(features(te_x[keep], od)), lo, hi)).mean())
    out["hidden_std_fixed"] = float(flat(y).std(0).mean())
    out["hidden_std_changing"] = float(te_y.std(0).mean())
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
