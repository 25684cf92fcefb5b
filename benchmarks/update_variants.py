"""SAC gradient updates per second under implementation variants (the update alone, no env).

Measures the choices docs/performance.md discusses: the fused update (hand-written backward) with
bf16 or fp32 hidden matmuls against autograd, per-tensor Adam vs nsrl's flat-buffer Adam, torch's
global ``matmul_precision=medium``, the two-thread ``parallel_update``, and ``torch.compile``.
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

from nsrl import hardware
from nsrl.agents.buffers import Batch
from nsrl.agents.sac import SACConfig, SACLearner


def torch_adam(params: Iterable[nn.Parameter], lr: float) -> torch.optim.Optimizer:
    return torch.optim.Adam(params, lr=lr, fused=True)


VARIANTS = {  # label: (SACConfig fields, torch.optim.Adam instead of FlatAdam, global precision)
    "fused, bf16 hidden matmuls asked": ({"matmul": "bf16"}, False, "highest"),
    "fused, fp32": ({"matmul": "fp32"}, False, "highest"),
    "autograd, fp32 (before)": ({"update": "autograd"}, False, "highest"),
    "autograd, torch.optim.Adam(fused=True)": ({"update": "autograd"}, True, "highest"),
    "autograd, matmul_precision=medium": ({"update": "autograd"}, False, "medium"),
    "parallel_update (autograd, 2 cores)": ({"parallel_update": True}, False, "highest"),
}
COMPILE = {"torch.compile (autograd)": ({"compile": True}, False, "highest")}


def make(fields: dict, torch_optim: bool, obs_dim: int, act_dim: int) -> SACLearner:
    torch.manual_seed(0)
    cfg = SACConfig(**fields)
    if torch_optim:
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
    variants = {**VARIANTS, **(COMPILE if args.compile else {})}
    learners = {}
    for label, (fields, torch_optim, precision) in variants.items():
        learners[label] = make(fields, torch_optim, args.obs_dim, args.act_dim)
        t0 = time.perf_counter()
        rate(learners[label], batch, 10, precision)  # warm-up (and compile)
        print(f"warm-up {label}: {time.perf_counter() - t0:.1f}s", flush=True)
    results: dict[str, list[float]] = {label: [] for label in variants}
    for _ in range(args.rounds):
        for label, (_, _, precision) in variants.items():
            results[label].append(rate(learners[label], batch, args.updates, precision))
    torch.set_float32_matmul_precision("highest")
    # "ran": what the hidden matmuls really ran in (oneDNN honours a bf16 request on AMX only).
    print(f"{hardware.cpu_model()} | amx={hardware.has_amx()} bf16_matmuls_run={hardware.bf16_matmuls_run()}"
          f" | sac.matmul=auto takes {'bf16' if hardware.bf16_pays() else 'fp32'} here")
    print(f"{'variant':40} {'ran':>8} {'updates/s':>9}  rounds   ({args.threads} thread(s))")
    for label, runs in results.items():
        ran = learners[label].hidden_matmuls()
        print(f"{label:40} {ran:>8} {statistics.median(runs):>9.1f}  " + " ".join(f"{r:.1f}" for r in runs))


if __name__ == "__main__":
    main()
