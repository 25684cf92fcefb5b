"""A fit's CycleGANs: K task pairs trained side by side (stacked networks, one batched product per
layer, what ``nsrl tde fit`` does) against the same K pairs trained one after another.

Both give the same bits at one thread (``tests/test_tde.py``); this measures the time. Random
normalised transitions of Nav2D's size (observation 42, action 2: tau of 87, the generator
rewrites 43), TDE's default networks and batch; rounds interleaved, medians printed.

    python benchmarks/cyclegan_pairs.py                  # 16 pairs (a fit's ring), 100 steps
    python benchmarks/cyclegan_pairs.py --pairs 4 16 --obs 12 --act 3
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import numpy as np
import torch

from nsrl import hardware
from nsrl.tde.config import TDEConfig
from nsrl.tde.cyclegan import train_cyclegans
from nsrl.tde.loss_log import LossLog


def seconds(pairs_x: list[tuple[torch.Tensor, torch.Tensor]], keep: int, cfg: TDEConfig,
            together: bool) -> float:
    rng = np.random.default_rng(0)
    groups = [pairs_x] if together else [[p] for p in pairs_x]
    t0 = time.perf_counter()
    for group in groups:
        logs = [LossLog({}, "gan", cfg.log_every) for _ in group]
        train_cyclegans(group, keep, cfg, rng, logs, lambda *a: None)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--pairs", type=int, nargs="+", default=[16])
    ap.add_argument("--obs", type=int, default=42)
    ap.add_argument("--act", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100, help="CycleGAN steps per pair and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = replace(TDEConfig(), gan_steps=args.steps)
    dim, keep = 2 * args.obs + args.act + 1, args.obs + args.act
    print(f"cpu: {hardware.cpu_model()} | torch {torch.__version__} | {args.threads} thread(s) | tau {dim}, "
          f"generators rewrite {dim - keep} | networks {cfg.gen_layers}/{cfg.disc_layers}, "
          f"batch {cfg.batch_size} | "
          f"{args.steps} steps a pair, {args.rounds} rounds, medians")
    print("| pairs | one at a time, ms per pair-step | side by side | speed-up |\n|---|---|---|---|")
    for k in args.pairs:
        g = torch.Generator().manual_seed(k)
        pairs_x = [(torch.randn(2000, dim, generator=g), torch.randn(2000, dim, generator=g))
                   for _ in range(k)]
        alone, together = [], []
        for _ in range(args.rounds):
            alone.append(seconds(pairs_x, keep, cfg, together=False))
            together.append(seconds(pairs_x, keep, cfg, together=True))
        a, b = statistics.median(alone), statistics.median(together)
        per = 1000 / (k * args.steps)
        print(f"| {k} | {a * per:.2f} | {b * per:.2f} | {a / b:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
