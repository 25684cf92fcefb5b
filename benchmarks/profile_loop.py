"""Where a training step's time goes: cProfile of nsrl ``sac`` on Pendulum-v1 after learning starts.

    python benchmarks/profile_loop.py --steps 500        # prints the top functions by own time
"""

from __future__ import annotations

import argparse
import cProfile
import pstats

import gymnasium as gym
import torch
from common import train_steps

from nsrl.agents import SACAgent, SACConfig, SpaceSpec
from nsrl.rollout import Rollout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=500, help="profiled steps after learning starts")
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    env = gym.make("Pendulum-v1")
    agent = SACAgent(SpaceSpec.from_env(env), SACConfig(learning_starts=1000), 0)
    roll = Rollout(agent, env, explore=True, learn=True)
    roll.reset(seed=0)
    train_steps(roll, 1100)  # random steps, then 100 updates of warm-up
    prof = cProfile.Profile()
    prof.runcall(train_steps, roll, args.steps)
    stats = pstats.Stats(prof)
    total = stats.total_tt  # type: ignore[attr-defined]
    mm = sum(tt for (_, _, name), (_, _, tt, _, _) in stats.stats.items()  # type: ignore[attr-defined]
             if name in ("<built-in method torch.baddbmm>", "<built-in method torch.bmm>",
                         "<built-in method torch.addmm>", "<built-in method torch.mm>"))
    print(f"{args.steps} steps, {total:.2f} s; matmuls (baddbmm, bmm, addmm, mm): {mm:.2f} s = "
          f"{mm / total:.0%} of the time")
    stats.strip_dirs().sort_stats("tottime").print_stats(args.top)  # no machine paths


if __name__ == "__main__":
    main()
