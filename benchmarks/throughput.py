"""Env steps/s of SAC training: nsrl vs Stable-Baselines3, same settings, same machine, same run.

Both run SAC at the defaults (2x256 MLPs, batch 256, lr 3e-4, gamma 0.99, tau 0.005, buffer 1e6,
learning starts 1000, one gradient step per env step, automatic entropy). Steps/s is measured
over the learning phase only (after ``learning_starts``). The two are interleaved, repeat by
repeat, so a noisy neighbour on the machine slows both alike; the median is reported.

    python benchmarks/throughput.py                      # Pendulum-v1 and nsrl/Nav2D-v0, 1 and 2 cores
    python benchmarks/throughput.py --envs Pendulum-v1 --cores 2 --steps 2000
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import torch
from common import git_sha, timed_steps, write_csv

import nsrl
from nsrl import hardware
from nsrl.agents import SACAgent, SACConfig, SpaceSpec
from nsrl.envs import make_env

LEARNING_STARTS = 1000


def make(env_id: str):
    """The env both libraries train on (a gymnasium id gets a fixed, inert hidden parameter)."""
    if env_id.startswith("nsrl/"):
        return make_env(env_id)
    return make_env(env_id, hidden=["g=9.8:9.81"], dynamics=0.0)


def nsrl_sps(env_id: str, steps: int, threads: int, precision: str, parallel: bool) -> float:
    torch.set_num_threads(threads)
    torch.set_float32_matmul_precision(precision)
    torch.set_flush_denormal(True)
    torch.manual_seed(0)
    env = make(env_id)
    cfg = SACConfig(learning_starts=LEARNING_STARTS, parallel_update=parallel)
    agent = SACAgent(SpaceSpec.from_env(env), cfg, 0)
    return steps / timed_steps(agent, env, LEARNING_STARTS, steps)


def sb3_sps(env_id: str, steps: int, threads: int) -> float:
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        t0 = 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps == LEARNING_STARTS:
                Clock.t0 = time.perf_counter()
            return True

    torch.set_num_threads(threads)
    torch.set_float32_matmul_precision("highest")
    model = SAC("MlpPolicy", make(env_id), learning_starts=LEARNING_STARTS, batch_size=256,
                buffer_size=1_000_000, learning_rate=3e-4, gamma=0.99, tau=0.005, train_freq=1,
                gradient_steps=1, seed=0, device="cpu", verbose=0)
    model.learn(LEARNING_STARTS + steps, callback=Clock())
    return steps / (time.perf_counter() - Clock.t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--envs", nargs="+", default=["Pendulum-v1", "nsrl/Nav2D-v0"])
    ap.add_argument("--cores", nargs="+", type=int, default=[1, 2], help="core counts to compare")
    ap.add_argument("--steps", type=int, default=2000, help="measured steps after learning starts")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--precision", default="highest", help="nsrl's fp32 matmul precision")
    ap.add_argument("--csv", type=Path, default=Path("results/benchmarks/throughput.csv"))
    args = ap.parse_args()

    # (label, library, torch threads, parallel_update, cores used)
    setups = [("sb3", "sb3", 1, False, 1), ("nsrl", "nsrl", 1, False, 1),
              ("sb3", "sb3", 2, False, 2), ("nsrl", "nsrl", 2, False, 2),
              ("nsrl parallel_update", "nsrl", 1, True, 2)]
    setups = [x for x in setups if x[4] in args.cores]
    rows = []
    print(f"nsrl {nsrl.__version__} @ {git_sha()} | torch {torch.__version__} | "
          f"{hardware.cpu_model()} | {len(os.sched_getaffinity(0))} cores")
    print(f"{'env':16} {'setup':22} {'threads':>7} {'cores':>5} {'steps/s':>8}  runs")
    for env_id in args.envs:
        results: dict[tuple, list[float]] = {x: [] for x in setups}
        for _ in range(args.repeats):  # interleaved, so load on the machine hits all alike
            for x in setups:
                label, lib, threads, parallel, _cores = x
                if lib == "sb3":
                    results[x].append(sb3_sps(env_id, args.steps, threads))
                else:
                    results[x].append(nsrl_sps(env_id, args.steps, threads, args.precision, parallel))
        for x, runs in results.items():
            label, lib, threads, parallel, cores = x
            med = statistics.median(runs)
            print(f"{env_id:16} {label:22} {threads:>7} {cores:>5} {med:>8.1f}  "
                  + " ".join(f"{r:.1f}" for r in runs))
            rows.append({"env": env_id, "setup": label, "threads": threads, "cores": cores,
                         "steps_per_s": round(med, 1), "runs": " ".join(f"{r:.1f}" for r in runs)})
        for cores in sorted(set(args.cores)):
            # Each library's best setup that uses at most this many cores.
            best = {lib: max(statistics.median(r) for x, r in results.items()
                             if x[1] == lib and x[4] <= cores) for lib in ("nsrl", "sb3")}
            ratio = best["nsrl"] / best["sb3"]
            print(f"{env_id:16} best within {cores} core(s): nsrl {best['nsrl']:.1f} / "
                  f"sb3 {best['sb3']:.1f} = {ratio:.2f}x")
            rows.append({"env": env_id, "setup": f"ratio, best within {cores} core(s)", "threads": "",
                         "cores": cores, "steps_per_s": round(ratio, 2), "runs": ""})
    write_csv(args.csv, rows, torch=torch.__version__, precision=args.precision, steps=args.steps)


if __name__ == "__main__":
    main()
