"""A fit's CycleGANs: K task pairs trained side by side (``train_cyclegans``: stacked networks,
batched products; what ``nsrl tde fit`` does) against the same K pairs trained one after another
by the plain loop (``train_pair``: ``nn.Linear`` networks, as the code before stacking did).

Both are the same computation (``tests/test_tde.py``: equal up to rounding); this measures the
time, and ``--check-bits`` whether the bits are the same on this host. Random
normalised transitions of Nav2D's size (observation 42, action 2: tau of 87, the generator
rewrites 43), TDE's default networks and batch; rounds interleaved, medians printed.

    python benchmarks/cyclegan_pairs.py                  # 16 pairs (a fit's ring), 100 steps
    python benchmarks/cyclegan_pairs.py --pairs 4 16 --obs 12 --act 3
    python benchmarks/cyclegan_pairs.py --check-bits      # are the two bit for bit the same here?

``--check-bits`` trains the pairs both ways (20 steps) at the shapes of Nav2D, DroneWind and
Minitaur (TDE's default networks and batch, and the smoke configs': width 16, batch 32) and
prints, per shape, whether every generator weight and every step's losses are equal
(``torch.equal``). Where they are, fits (and so runs) are the same bits either way on this host.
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
from nsrl.tde.cyclegan import train_cyclegans, train_pairs
from nsrl.tde.loss_log import LossLog


def seconds(x_NMT: torch.Tensor, pairs: list[tuple[int, int]], keep: int, cfg: TDEConfig,
            together: bool) -> float:
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    if together:
        logs = [LossLog({}, "gan", cfg.log_every) for _ in pairs]
        train_cyclegans(x_NMT, pairs, keep, cfg, rng, logs, lambda *a: None)
    else:
        train_pairs(x_NMT, pairs, keep, cfg, rng)
    return time.perf_counter() - t0


def check_bits(steps: int = 20) -> None:
    """Side by side against one at a time, bit for bit, at the shipped configs' shapes."""
    for env, obs, act in (("Nav2D", 42, 2), ("DroneWind", 79, 3), ("Minitaur", 30, 8)):
        dim, keep = 2 * obs + act + 1, obs + act
        for width, batch in ((128, 128), (16, 32)):
            cfg = replace(TDEConfig(), gan_steps=steps, gen_layers=(width, width), disc_layers=(width, width),
                          batch_size=batch, log_every=5)
            x_NMT = torch.randn(5, 300, dim, generator=torch.Generator().manual_seed(1))
            pairs = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 0)]
            torch.manual_seed(2)
            losses: dict[str, list[float]] = {}
            logs = [LossLog(losses, "gan", cfg.log_every, tags={"pair": k}) for k in range(len(pairs))]
            gens = train_cyclegans(x_NMT, pairs, keep, cfg, np.random.default_rng(3), logs, lambda *a: None)
            torch.manual_seed(2)
            expected: dict[str, list[float]] = {}
            plain = train_pairs(x_NMT, pairs, keep, cfg, np.random.default_rng(3), expected)
            pairs_of_nets = [([*g1.parameters(), *g2.parameters()], [*p1.parameters(), *p2.parameters()])
                             for (g1, g2), (p1, p2, _) in zip(gens, plain, strict=True)]
            same = all(torch.equal(a, b) for mine, theirs in pairs_of_nets
                       for a, b in zip(mine, theirs, strict=True))
            same_losses = list(losses.items()) == list(expected.items())
            print(f"{env}: tau {dim}, width {width}, batch {batch}, {len(pairs)} pairs x {steps} steps: "
                  f"weights {'equal' if same else 'DIFFER'}, losses {'equal' if same_losses else 'DIFFER'}",
                  flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--pairs", type=int, nargs="+", default=[16])
    ap.add_argument("--obs", type=int, default=42)
    ap.add_argument("--act", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100, help="CycleGAN steps per pair and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--check-bits", action="store_true", help="compare the two bit for bit instead of timing")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.check_bits:
        print(f"cpu: {hardware.cpu_model()} | torch {torch.__version__} | {args.threads} thread(s)")
        check_bits()
        return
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
