"""SAC updates per second per seed: a pack of K seeds (one fused update over K stacked members)
against K single learners updated one after another (the same work), the update alone (no env).

Interleaved round by round; medians printed. What it answers: how much of a SAC update is the
fixed cost of its ops (paid once per pack) and how much is arithmetic (paid per seed), on this
CPU and at these widths.

    python benchmarks/pack_update.py                        # 2x256 (SAC's default), 1 thread
    python benchmarks/pack_update.py --hidden 64 64 --packs 1 2 5 10 20
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from nsrl import hardware
from nsrl.agents.buffers import Batch
from nsrl.agents.sac import SACConfig, SACLearner


def batch(k: int, b: int, obs_dim: int, act_dim: int, seed: int, device: str = "cpu") -> Batch:
    g = torch.Generator().manual_seed(seed)
    shape = (k, b) if k else (b,)
    parts = (torch.randn(*shape, obs_dim, generator=g), torch.rand(*shape, act_dim, generator=g) * 2 - 1,
             torch.randn(*shape, generator=g), torch.randn(*shape, obs_dim, generator=g), torch.zeros(*shape))
    return Batch(*(t.to(device) for t in parts))


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def per_second(step, n: int, device: str = "cpu") -> float:
    sync(device)
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    sync(device)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--obs", type=int, default=10, help="observation size (Pendulum's is 3, Nav2D's 42)")
    ap.add_argument("--act", type=int, default=2)
    ap.add_argument("--packs", type=int, nargs="+", default=[1, 2, 5, 10])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--device", default="cpu", help="cpu or cuda (the pack benchmark on a GPU)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--updates", type=int, default=20, help="updates per round and variant")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = SACConfig(hidden_sizes=args.hidden, batch_size=args.batch, matmul="fp32")
    gpu = torch.cuda.get_device_name() if args.device.startswith("cuda") else "no GPU"
    print(f"cpu: {hardware.cpu_model()} | {gpu} | torch {torch.__version__} | {args.threads} thread(s) | "
          f"hidden {args.hidden}, batch {args.batch}, obs {args.obs}, act {args.act}")
    dev = args.device
    singles = [SACLearner(args.obs, args.act, cfg, seeds=1, generators=[torch.Generator().manual_seed(s)],
                          device=dev) for s in range(max(args.packs))]
    one = [batch(0, args.batch, args.obs, args.act, s, dev) for s in range(max(args.packs))]
    packs = {k: SACLearner(args.obs, args.act, cfg, seeds=k, generators=[torch.Generator().manual_seed(s)
                                                                          for s in range(k)], device=dev)
             for k in args.packs}
    stacked = {k: batch(k, args.batch, args.obs, args.act, 100 + k, dev) for k in args.packs}
    rates: dict[str, list[float]] = {}
    for _ in range(args.rounds):
        for k in args.packs:
            single = per_second(lambda k=k: [singles[i].update(one[i]) for i in range(k)], args.updates,
                                dev) * k
            rates.setdefault(f"{k} single", []).append(single)
            rates.setdefault(f"pack {k}", []).append(per_second(lambda k=k: packs[k].update(stacked[k]),
                                                                args.updates, dev) * k)
    print(f"{'K':>3} {'singles: seed-updates/s':>24} {'pack: seed-updates/s':>22} {'pack / singles':>15}")
    for k in args.packs:
        s, p = statistics.median(rates[f"{k} single"]), statistics.median(rates[f"pack {k}"])
        print(f"{k:>3} {s:>24.1f} {p:>22.1f} {p / s:>14.2f}x")


if __name__ == "__main__":
    main()
