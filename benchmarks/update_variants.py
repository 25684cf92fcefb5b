"""SAC gradient updates per second under implementation variants (the update alone, no env).

Measures the choices docs/performance.md discusses: per-tensor Adam vs nsrl's flat-buffer Adam, fp32 vs
bf16-inside-matmul precision, the two-thread ``parallel_update``, and ``torch.compile``.
Variants are interleaved round by round; medians are printed.

    python benchmarks/update_variants.py                 # 1 thread, Pendulum-sized inputs
    python benchmarks/update_variants.py --threads 2 --compile
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Iterable

import torch
from torch import nn

from nsrl.agents.buffers import Batch
from nsrl.agents.sac import SACConfig, SACLearner


def torch_adam(params: Iterable[nn.Parameter], lr: float) -> torch.optim.Optimizer:
    return torch.optim.Adam(params, lr=lr, fused=True)


def make(variant: str, obs_dim: int, act_dim: int) -> SACLearner:
    torch.manual_seed(0)
    cfg = SACConfig(parallel_update=variant == "parallel_update", compile=variant == "compile")
    if variant == "torch_fused_adam":
        return SACLearner(obs_dim, act_dim, cfg, make_optimizer=torch_adam)
    return SACLearner(obs_dim, act_dim, cfg)


def rate(learner: SACLearner, batch: Batch, n: int, precision: str) -> float:
    torch.set_float32_matmul_precision(precision)
    t0 = time.perf_counter()
    for _ in range(n):
        learner.update(batch)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--obs-dim", type=int, default=3)
    ap.add_argument("--act-dim", type=int, default=1)
    ap.add_argument("--updates", type=int, default=100, help="updates per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--compile", action="store_true", help="also torch.compile (slow to start)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.set_flush_denormal(True)
    b = 256
    batch = Batch(torch.randn(b, args.obs_dim), torch.rand(b, args.act_dim) * 2 - 1, torch.randn(b),
                  torch.randn(b, args.obs_dim), torch.zeros(b))
    variants = [("default (flat Adam, fp32)", "default", "highest"),
                ("torch.optim.Adam(fused=True)", "torch_fused_adam", "highest"),
                ("matmul_precision=medium", "default", "medium"),
                ("parallel_update", "parallel_update", "highest")]
    if args.compile:
        variants.append(("torch.compile", "compile", "highest"))
    learners = {}
    for label, variant, precision in variants:
        learners[label] = make(variant, args.obs_dim, args.act_dim)
        t0 = time.perf_counter()
        rate(learners[label], batch, 10, precision)  # warm-up (and compile)
        print(f"warm-up {label}: {time.perf_counter() - t0:.1f}s", flush=True)
    results: dict[str, list[float]] = {label: [] for label, _, _ in variants}
    for _ in range(args.rounds):
        for label, _, precision in variants:
            results[label].append(rate(learners[label], batch, args.updates, precision))
    print(f"{'variant':32} {'updates/s':>9}  rounds   ({args.threads} thread(s))")
    for label, runs in results.items():
        print(f"{label:32} {statistics.median(runs):>9.1f}  " + " ".join(f"{r:.1f}" for r in runs))


if __name__ == "__main__":
    main()
