"""Return of the zero action on a config's env: the floor a residual policy starts from.

On ``nsrl/Minitaur-v0`` the zero action runs the env's reference trot unchanged, so this is what a
learner gets by learning nothing. The env is the config's (hidden process included); episodes
follow one another from one seeded reset (``--seed``, by default the config's ``train.seed``) as
in training; the result is the mean return +- its standard error over ``--episodes`` episodes.

    .venv/bin/python scripts/zero_action_return.py configs/minitaur.toml --episodes 30
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from nsrl.cli.args import OneLineParser
from nsrl.errors import UsageError
from nsrl.experiments.config import load_config
from nsrl.experiments.runner import env_factory


def main() -> None:
    ap = OneLineParser(prog="zero_action_return.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, help="the first reset's seed (default: the config's train.seed)")
    args = ap.parse_args()
    if args.episodes < 2:
        ap.error(f"--episodes must be at least 2, got {args.episodes}")
    if args.seed is not None and args.seed < 0:
        ap.error(f"--seed must be >= 0, got {args.seed}")
    try:
        cfg = load_config(args.config)
        env = env_factory(cfg)()
    except UsageError as e:
        ap.error(str(e))
    if args.seed is None:
        args.seed = cfg.train.seed
    zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    returns = []
    env.reset(seed=args.seed)
    for _ in range(args.episodes):
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(zero)
            total, done = total + float(reward), terminated or truncated
        returns.append(total)
        env.reset()
    env.close()
    se = statistics.stdev(returns) / len(returns) ** 0.5
    print(f"zero action on {args.config}: return {statistics.fmean(returns):.1f} ± {se:.1f}"
          f" over {args.episodes} episodes (seed {args.seed}; min {min(returns):.1f},"
          f" max {max(returns):.1f})")


if __name__ == "__main__":
    main()
