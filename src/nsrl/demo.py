"""``make demo``: a short ``tde-ogd`` training on Nav2D at high uncertainty, ending in its plot.

Algorithm 2 end to end: a TDE is fitted first (Algorithm 1, at a demo size), SAC then acts and
learns on ``(s_t, v_t)`` with sliding-window OGD on its gradients, and the TDE's decomposition is
probed on fresh tasks. Short on purpose (a few minutes on 2 CPU cores); the README's curves come
from the longer runs whose commands it lists.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from nsrl.agents.tde_ogd import TDE_FILE
from nsrl.envs import make_env
from nsrl.experiments.config import RunConfig
from nsrl.experiments.figures import plot_runs
from nsrl.experiments.runner import start
from nsrl.tde import TDEModel
from nsrl.tde.probe import probe


def demo_config(steps: int) -> RunConfig:
    cfg = RunConfig(agent="tde-ogd")
    cfg.env.id = "nsrl/Nav2D-v0"
    cfg.env.dynamics, cfg.env.uncertainty = "high", "high"
    cfg.train.steps, cfg.train.seed = steps, 0
    cfg.train.checkpoint_every = steps
    cfg.train.log_every = 1000
    # One torch thread: on 2 cores shared with anything else, multi-threaded torch collapses.
    cfg.train.threads = 1
    fit = cfg.tde.fit  # a demo-sized fit: 8 tasks x 1000 transitions, a quarter of the GAN steps
    fit.transitions, fit.gan_steps, fit.ae_steps = 1000, 250, 2000
    return cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("runs/demo"))
    ap.add_argument("--steps", type=int, default=4000)
    args = ap.parse_args()
    t0 = time.time()
    cfg = demo_config(args.steps)
    print(f"== tde-ogd on {cfg.env.id}: TDE fit, then {args.steps} RL steps", flush=True)
    run = start(cfg, args.out / "tde-ogd", force=True)
    model = TDEModel.load(run / TDE_FILE)
    result = probe(model, make_env(cfg.env.id), seed=1)
    png = plot_runs([run], args.out / "demo.png", title="tde-ogd on Nav2D, high uncertainty (demo budget)")
    print(f"\ndemo done in {time.time() - t0:.0f}s")
    print(f"  TDE probe on fresh tasks: r2_v = {result['r2_v']:.2f}, r2_u = {result['r2_u']:.2f}"
          " (high r2_v, low r2_u = the current is in v, not in u)")
    print(f"  run folder: {run}  (metrics.csv, config.toml, tde.pt, tde_report.json, tb/, checkpoints/)")
    print(f"  learning curve: {png}")
    print(f"  evaluate it: .venv/bin/nsrl eval {run} --episodes 5")


if __name__ == "__main__":
    main()
