"""Would batching a pack's TDE fits over seeds pay? Training steps per second per seed of K MLPs
stacked into one ensemble (one ``baddbmm`` per layer, one Adam over the stacked weights) against K
single MLPs stepped one after another, at the shapes of a TDE fit (a Nav2D transition has 87
numbers; minibatch 128; the CycleGAN's generators and discriminators are 2x128, the auto-encoder's
trunks and decoder 2x256).

A step is forward, a squared-error loss, backward and Adam (torch's own, ``foreach``): the work of
each network of a fit's step, without the fit's losses. Interleaved round by round; medians.

    python benchmarks/ensemble_fit.py                  # widths 128 and 256, K = 1 2 5 10, 1 thread
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn

from nsrl import hardware
from nsrl.agents.networks import EnsembleMLP


def mlp(dim: int, width: int) -> nn.Module:
    return nn.Sequential(nn.Linear(dim, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(),
                         nn.Linear(width, dim))


def stepper(net: nn.Module, x: torch.Tensor, y: torch.Tensor):
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def step() -> None:
        loss = (net(x) - y).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return step


def per_second(steps, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        for s in steps:
            s()
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--widths", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--dim", type=int, default=87, help="transition size (Nav2D: 42 + 2 + 1 + 42)")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--packs", type=int, nargs="+", default=[1, 2, 5, 10])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=30, help="steps per round and variant")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"cpu: {hardware.cpu_model()} | torch {torch.__version__} | {args.threads} thread(s) | "
          f"dim {args.dim}, batch {args.batch}, 2 inner layers")
    print(f"{'width':>5} {'K':>3} {'singles: seed-steps/s':>22} {'ensemble: seed-steps/s':>23} "
          f"{'ensemble / singles':>19}")
    for width in args.widths:
        top = max(args.packs)
        xs = [torch.randn(args.batch, args.dim) for _ in range(top)]
        singles = [stepper(mlp(args.dim, width), x, x.flip(-1)) for x in xs]
        ens = {}
        for k in args.packs:
            x = torch.stack(xs[:k])
            ens[k] = stepper(EnsembleMLP(k, args.dim, args.dim, [width, width]), x, x.flip(-1))
        rates: dict[tuple[str, int], list[float]] = {}
        for _ in range(args.rounds):
            for k in args.packs:
                rates.setdefault(("single", k), []).append(per_second(singles[:k], args.steps) * k)
                rates.setdefault(("ensemble", k), []).append(per_second([ens[k]], args.steps) * k)
        for k in args.packs:
            s, e = statistics.median(rates[("single", k)]), statistics.median(rates[("ensemble", k)])
            print(f"{width:>5} {k:>3} {s:>22.1f} {e:>23.1f} {e / s:>18.2f}x")


if __name__ == "__main__":
    main()
