"""Whole training processes: a pack of K seeds (``nsrl train --seeds``) against single runs
(``nsrl train --seed``), env steps per second per core, fits and all, one torch thread each.

A single run's time is the mean of ``--singles`` runs (runs of one config cost the same whatever
the seed), so K single runs one after another take K times that: what a core does with K runs
without packs.

    python benchmarks/packs.py                                   # sac on Nav2D and Pendulum
    python benchmarks/packs.py --packs 1 2 5 10 --steps 3000
    python benchmarks/packs.py --envs nav2d --agent tde-ogd --set tde.fit.ae_steps=500  # a smaller fit
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from nsrl import hardware

ENVS = {
    "nav2d": ["--env", "nsrl/Nav2D-v0", "--dynamics", "high", "--uncertainty", "high"],
    "pendulum": ["--env", "Pendulum-v1", "--hidden", "m=0.5:2.0"],
}


def seconds(args: list[str], out: Path) -> float:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "nsrl.cli", "train", *args, "--out", str(out), "--threads", "1",
                    "--eval-every", "0"], check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    ap.add_argument("--agent", default="sac")
    ap.add_argument("--packs", type=int, nargs="+", default=[2, 5, 10])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--learning-starts", type=int, default=500)
    ap.add_argument("--singles", type=int, default=2, help="single runs timed (their mean)")
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                    help="config overrides for every run (e.g. a smaller TDE fit)")
    args = ap.parse_args()
    print(f"cpu: {hardware.cpu_model()} | agent {args.agent} | {args.steps} steps, learning from step "
          f"{args.learning_starts} | 1 thread per process | SAC defaults otherwise"
          + (f" | {' '.join(args.set)}" if args.set else ""))
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.envs:
            common = [*ENVS[name], "--agent", args.agent, "--steps", str(args.steps),
                      "--set", f"sac.learning_starts={args.learning_starts}",
                      *(a for kv in args.set for a in ("--set", kv))]
            single = statistics.fmean(seconds([*common, "--seed", str(s)], Path(tmp) / f"{name}-s{s}")
                                      for s in range(args.singles))
            print(f"{name}: a single run {single:.1f} s ({args.steps / single:.0f} env steps/s)")
            for k in args.packs:
                pack = seconds([*common, "--seeds", f"0-{k - 1}"], Path(tmp) / f"{name}-p{k}")
                print(f"  pack of {k:>2}: {pack:6.1f} s, {k * args.steps / pack:5.0f} env steps/s;"
                      f" {k} single runs {k * single:6.1f} s: pack {k * single / pack:.2f}x")


if __name__ == "__main__":
    main()
