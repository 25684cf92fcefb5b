"""The three ways to ask torch for bf16 matmuls on a CPU, on the fused SAC update's hidden layer
(a batch of 256 through a 256 x 256 layer): does bf16 really run, how far from fp32, how fast.

- ``fp32_precision=bf16``: oneDNN's ``fpmath_mode`` on fp32 tensors (what ``sac.matmul = "bf16"``
  uses); the weights and output stay fp32.
- explicit casts: ``addmm`` on ``.bfloat16()`` copies, the output cast back (the casts are
  counted: a layer would pay them every call).
- ``torch.autocast("cpu", torch.bfloat16)`` around ``F.linear`` (casts inside, bf16 output).

"ran bf16" means the output differs from fp32's. Interleaved rounds, medians.

    python benchmarks/bf16_paths.py            # 1 thread
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F

from nsrl import hardware

M = torch.backends.mkldnn.matmul


def paths(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> dict[str, Callable[[], torch.Tensor]]:
    def fp32() -> torch.Tensor:
        return torch.addmm(b, x, w.t())

    def fpmath() -> torch.Tensor:
        M.fp32_precision = "bf16"
        try:
            return torch.addmm(b, x, w.t())
        finally:
            M.fp32_precision = "ieee"

    def casts() -> torch.Tensor:
        return torch.addmm(b.bfloat16(), x.bfloat16(), w.t().bfloat16()).float()

    def autocast() -> torch.Tensor:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return F.linear(x, w, b)

    return {"fp32": fp32, "fp32_precision=bf16": fpmath, "explicit .bfloat16() casts": casts,
            "torch.autocast(bf16)": autocast}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--calls", type=int, default=2000, help="calls per round")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(args.batch, args.hidden, generator=g)
    w = torch.randn(args.hidden, args.hidden, generator=g) / args.hidden**0.5
    b = torch.randn(args.hidden, generator=g)
    M.fp32_precision = "ieee"
    fns = paths(x, w, b)
    ref = fns["fp32"]()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(args.rounds):
        for label, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(args.calls):
                fn()
            times[label].append((time.perf_counter() - t0) / args.calls * 1e6)
    print(f"{hardware.cpu_model()} | torch {torch.__version__} | amx={hardware.has_amx()} "
          f"avx512_bf16={torch.cpu._is_avx512_bf16_supported()} | {args.threads} thread(s) | "
          f"({args.batch} x {args.hidden}) @ ({args.hidden} x {args.hidden})")
    print(f"{'path':28} {'ran bf16':>8} {'max |diff|':>10} {'us/call':>8} {'vs fp32':>7}")
    base = statistics.median(times["fp32"])
    for label, fn in fns.items():
        out = fn().float()
        diff = float((out - ref).abs().max())
        t = statistics.median(times[label])
        print(f"{label:28} {'yes' if diff > 0 else 'no':>8} {diff:>10.2e} {t:>8.1f} {base / t:>6.2f}x")
    print(f"nsrl.hardware: bf16_matmuls_run={hardware.bf16_matmuls_run()} bf16_pays={hardware.bf16_pays()}")


if __name__ == "__main__":
    main()
