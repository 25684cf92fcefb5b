"""A fit's CycleGANs: K task pairs trained side by side (``train_cyclegans``: stacked networks,
batched products where they keep the bits; what ``nsrl tde fit`` does) against the same K pairs
trained one after another by the plain loop (``train_pair``: ``nn.Linear`` networks, as the code
before stacking did).

Both give the same bits (``tests/test_tde.py``); this measures the time. Random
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
from nsrl.tde.cyclegan import train_cyclegans, train_pair
from nsrl.tde.loss_log import LossLog


def seconds(x_NMT: torch.Tensor, pairs: list[tuple[int, int]], keep: int, cfg: TDEConfig,
            together: bool) -> float:
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    if together:
        logs = [LossLog({}, "gan", cfg.log_every) for _ in pairs]
        train_cyclegans(x_NMT, pairs, keep, cfg, rng, logs, lambda *a: None)
    else:
        for i, j in pairs:
            train_pair(x_NMT[i], x_NMT[j], keep, cfg, rng)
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
    print("| pairs | one at a time (train_pair), ms per pair-step | side by side (train_cyclegans) "
          "| speed-up |\n|---|---|---|---|")
    for k in args.pairs:
        g = torch.Generator().manual_seed(k)
        x_NMT = torch.randn(k + 1, 2000, dim, generator=g)
        pairs = [(t, t + 1) for t in range(k)]
        alone, together = [], []
        for _ in range(args.rounds):
            alone.append(seconds(x_NMT, pairs, keep, cfg, together=False))
            together.append(seconds(x_NMT, pairs, keep, cfg, together=True))
        a, b = statistics.median(alone), statistics.median(together)
        per = 1000 / (k * args.steps)
        print(f"| {k} | {a * per:.2f} | {b * per:.2f} | {a / b:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
