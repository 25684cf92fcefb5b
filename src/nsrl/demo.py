"""``make demo``: a short SAC-vs-oracle training on Nav2D at high uncertainty, ending in a PNG.

Short on purpose (a few minutes on 2 CPU cores): it shows the pipeline end to end. The README's
curves come from the longer runs whose commands it lists.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from nsrl.experiments.config import RunConfig
from nsrl.experiments.figures import plot_runs
from nsrl.experiments.runner import start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("runs/demo"))
    ap.add_argument("--steps", type=int, default=4000)
    args = ap.parse_args()
    t0 = time.time()
    runs = []
    for agent in ("sac", "oracle"):
        cfg = RunConfig(agent=agent)
        cfg.env.id = "nsrl/Nav2D-v0"
        cfg.env.dynamics, cfg.env.uncertainty = "high", "high"
        cfg.train.steps, cfg.train.seed = args.steps, 0
        cfg.train.checkpoint_every = args.steps
        cfg.train.log_every = 1000
        print(f"== training {agent} on {cfg.env.id} for {args.steps} steps", flush=True)
        runs.append(start(cfg, args.out / agent, force=True))
    png = plot_runs(runs, args.out / "demo.png", title="Nav2D, high uncertainty (demo budget)")
    print(f"\ndemo done in {time.time() - t0:.0f}s")
    for r in runs:
        print(f"  run folder: {r}  (metrics.csv, config.toml, tb/, checkpoints/)")
    print(f"  learning curves: {png}")
    print(f"  evaluate one: .venv/bin/nsrl eval {runs[0]} --episodes 5")


if __name__ == "__main__":
    main()
