"""Does a trained ``lilac`` agent's latent track the hidden parameter? (issue 13)

Along the trained policy's own deterministic episodes in the run's env (a fresh stream from the
run's evaluation seed), per episode: the posterior mean ``mu^i = E q(z^i | tau^i)`` once the
episode has ended, the latent ``z^i`` the agent acted on (the prior's mean given the episodes
before), and the hidden value (its mean over the episode's steps; in LILAC's setting,
``change_at = "episode"``, it is constant). A linear map is fitted on the even episodes and scored
(R^2, predictions clipped to the hidden bounds) on the odd ones, as the TDE's on-policy probe does:

- ``r2_posterior``: how much of ``v`` the episode's own posterior holds (inference);
- ``r2_prior``: how much the ``z`` it acted on holds (inference plus the prior's prediction);
- ``r2_previous_v``: the ceiling of any predictor from past episodes, the R^2 of predicting an
  episode's ``v`` linearly from the previous episode's true ``v``.

    python studies/lilac_posterior.py runs/i13/episodic/lilac-s20 --episodes 100 --json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nsrl.agents.baselines.lilac import LILACAgent
from nsrl.errors import UsageError
from nsrl.experiments.evaluation import eval_seed
from nsrl.experiments.runner import configure_torch, load_trained
from nsrl.rollout import Transition, evaluate
from nsrl.tde.probe import ols_apply, ols_fit, r2_score


def posterior_probe(out: Path, episodes: int = 100, seed: int | None = None) -> dict[str, Any]:
    if episodes < 4:
        raise UsageError(f"--episodes must be at least 4, got {episodes}")
    run, state = load_trained(out)
    agent = run.agent
    if not isinstance(agent, LILACAgent):
        raise UsageError(f"{out}: agent {run.cfg.agent!r} is not lilac")
    configure_torch(run.cfg)
    agent.streams[False].clear()  # a fresh stream of episodes: no history from training's evaluations
    rows: dict[str, list[np.ndarray]] = {"mu": [], "z": [], "v": []}
    hidden: list[np.ndarray] = []

    def hook(t: Transition) -> None:
        hidden.append(np.asarray(t.info["hidden"], np.float64))
        if t.done:
            with torch.no_grad():
                rows["mu"].append(agent.learner.posterior_mean(torch.from_numpy(np.stack(agent._episode))).numpy())
            rows["z"].append(agent._z.astype(np.float64))
            rows["v"].append(np.mean(hidden, axis=0))
            hidden.clear()

    env = run.make()
    first = eval_seed(run.cfg, seed)
    env.reset(seed=first)
    try:
        returns = evaluate(agent, env, episodes, hooks=[hook])
    finally:
        env.close()
    d = {k: np.asarray(v, np.float64) for k, v in rows.items()}
    idx = np.arange(episodes)
    fit, test = idx % 2 == 0, idx % 2 == 1
    lo, hi = run.spec.hidden_low.astype(np.float64), run.spec.hidden_high.astype(np.float64)

    def score(x: np.ndarray, y: np.ndarray, f: np.ndarray, t: np.ndarray) -> float:
        pred = np.clip(ols_apply(ols_fit(x[f], y[f]), x[t]), lo, hi)
        return float(r2_score(y[t], pred).mean())

    prev_fit, prev_test = fit[1:], test[1:]
    return {
        "run": str(out), "agent": run.cfg.agent, "checkpoint_step": state["loop"]["step"],
        "episodes": episodes, "seed": first, "change_at": run.cfg.env.change_at,
        "mean_return": float(np.mean([r for r, _ in returns])),
        "r2_posterior": score(d["mu"], d["v"], fit, test),
        "r2_prior": score(d["z"], d["v"], fit, test),
        "r2_previous_v": score(d["v"][:-1], d["v"][1:], prev_fit, prev_test),
        "v_std": d["v"].std(axis=0).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        results = [posterior_probe(r, args.episodes, args.seed) for r in args.runs]
    except UsageError as e:
        print(f"lilac_posterior: {e}", file=sys.stderr)
        return 2
    for res in results:
        if args.json:
            print(json.dumps(res))
        else:
            print(f"{res['run']}: r2_posterior {res['r2_posterior']:.2f}  r2_prior {res['r2_prior']:.2f}"
                  f"  r2_previous_v {res['r2_previous_v']:.2f}  return {res['mean_return']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
