"""SAC training time: nsrl against Stable-Baselines3 and SBX (SB3's JAX version), whole processes.

Each measurement is one process (``benchmarks/peer_worker.py``): Pendulum-v1, 6000 steps (1000
random, then one update per step), identical settings in all three libraries, pinned with
``taskset`` to core 0 (1 core, 1 thread) or cores 0-1 (2 cores, 2 threads). Rounds are interleaved
(every setup once, then again), so a change in the machine's load hits all alike; medians are
reported. ``nsrl-before`` is nsrl's autograd fp32 update (before the fused one),
``nsrl-medium`` the same under torch's global ``matmul_precision = "medium"``. ``side by side``
starts two nsrl runs at once on the two cores, each with the thread count a user gets by default,
and reports the slower one: two runs must not collapse.

SBX runs in its own environment (``make bench-setup`` makes ``benchmarks/.venv-sbx``; SBX is no
dependency of nsrl); without it, its rows say so.

    python benchmarks/peers.py                          # 3 rounds, 1 and 2 cores
    python benchmarks/peers.py --rounds 1 --steps 3000 --cores 1
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from common import git_sha, write_csv

from nsrl import hardware

HERE = Path(__file__).resolve().parent
WORKER = HERE / "peer_worker.py"
SBX_PY = HERE / ".venv-sbx" / "bin" / "python"
CPUS = {1: "0", 2: "0,1"}


def launch(lib: str, cores: int, threads: int, steps: int) -> subprocess.Popen:
    python = str(SBX_PY) if lib == "sbx" else sys.executable
    cmd = ["taskset", "-c", CPUS[cores], python, str(WORKER), lib, "--steps", str(steps),
           "--threads", str(threads)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def result(p: subprocess.Popen) -> dict:
    out, err = p.communicate()
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, p.args))} failed:\n{err[-2000:]}")
    return json.loads(out.strip().splitlines()[-1])


def measure(setup: tuple[str, int, int], steps: int) -> float:
    lib, cores, threads = setup
    if lib == "side by side":  # two nsrl runs at once, default threads; the slower one counts
        procs = [launch("nsrl", cores, default_threads(cores), steps) for _ in range(2)]
        return max(result(p)["train_s"] for p in procs)
    return result(launch(lib, cores, threads, steps))["train_s"]


def default_threads(cores: int) -> int:
    """The torch threads ``nsrl train`` gives a run by default (``train.threads``)."""
    from nsrl.experiments.config import TrainConfig

    return TrainConfig().threads or min(2, cores)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cores", nargs="+", type=int, default=[1, 2], choices=[1, 2])
    ap.add_argument("--csv", type=Path, default=Path("results/benchmarks/performance/peers.csv"))
    args = ap.parse_args()
    if len(os.sched_getaffinity(0)) < max(args.cores):
        sys.exit(f"peers.py: --cores {max(args.cores)} needs that many cores; this process has "
                 f"{len(os.sched_getaffinity(0))}")
    libs = ["sb3", "sbx", "nsrl"] if SBX_PY.exists() else ["sb3", "nsrl"]
    setups = [(lib, c, c) for c in args.cores for lib in libs]
    if 1 in args.cores:  # nsrl before issue 15's update, and torch's global bf16 setting on it
        setups += [("nsrl-before", 1, 1), ("nsrl-medium", 1, 1)]
    if 2 in args.cores:
        setups.append(("side by side", 2, default_threads(2)))
    times: dict[tuple, list[float]] = {s: [] for s in setups}
    print(f"nsrl @ {git_sha()} | {hardware.cpu_model()} | Pendulum-v1, "
          f"{args.steps} steps | {args.rounds} interleaved rounds", flush=True)
    for r in range(args.rounds):
        for s in setups:
            times[s].append(measure(s, args.steps))
            print(f"round {r + 1}: {s[0]:12} {s[1]} core(s) {times[s][-1]:7.1f} s", flush=True)
    rows = []
    print(f"\n{'library':14} {'cores':>5} {'threads':>7} {'train s':>8}  runs")
    for s, ts in times.items():
        med = statistics.median(ts)
        print(f"{s[0]:14} {s[1]:>5} {s[2]:>7} {med:>8.1f}  " + " ".join(f"{t:.1f}" for t in ts))
        rows.append({"library": s[0], "cores": s[1], "threads": s[2], "train_s": round(med, 2),
                     "runs": " ".join(f"{t:.2f}" for t in ts)})
    if "sbx" not in libs:
        print("sbx: not measured (make bench-setup installs it in benchmarks/.venv-sbx)")
    med = {s: statistics.median(ts) for s, ts in times.items()}
    for c in args.cores:
        for peer in [x for x in libs if x != "nsrl"]:
            ratio = med[(peer, c, c)] / med[("nsrl", c, c)]
            print(f"{c} core(s): nsrl is {ratio:.2f}x {peer}")
            rows.append({"library": f"speed-up over {peer}", "cores": c, "threads": c,
                         "train_s": round(ratio, 2), "runs": ""})
    if 2 in args.cores:
        sbs = med[("side by side", 2, default_threads(2))]
        print(f"side by side ({default_threads(2)} thread(s) each, nsrl's default): the slower of two"
              f" runs took {sbs:.1f} s "
              f"(one alone on 2 cores: {med[('nsrl', 2, 2)]:.1f} s, on 1 core: "
              f"{med.get(('nsrl', 1, 1), float('nan')):.1f} s)")
    write_csv(args.csv, rows, cpu=hardware.cpu_model(), steps=args.steps,
              rounds=args.rounds)


if __name__ == "__main__":
    main()
