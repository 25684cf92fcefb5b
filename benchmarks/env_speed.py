"""Env steps/s under uniformly random actions, through the NonStationary wrapper agents step.

No learning: this is the env's own cost (physics, sensing, the hidden process), resets included.
The best of ``--repeats`` timings is reported, so a busy neighbour on the machine inflates it less.

    .venv/bin/python benchmarks/env_speed.py nsrl/DroneWind-v0 nsrl/Nav2D-v0 --steps 20000
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nsrl.envs import make_env


def steps_per_second(env_id: str, steps: int, seed: int = 0) -> tuple[float, int]:
    """Random-action steps/s and the number of episodes they spanned."""
    env = make_env(env_id, dynamics="high", uncertainty="high")
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=seed)
    episodes, t0 = 0, time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            episodes += 1
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate, episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("envs", nargs="+")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    for env_id in args.envs:
        runs = [steps_per_second(env_id, args.steps, seed) for seed in range(args.repeats)]
        rates = np.array([r for r, _ in runs])
        print(f"{env_id:<22} best {rates.max():8.0f} steps/s   median {np.median(rates):8.0f}"
              f"   ({args.steps} random steps x {args.repeats}, {runs[0][1]} episodes in the first)")


if __name__ == "__main__":
    main()
