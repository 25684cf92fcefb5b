"""At which network shapes does a pack differ in its last bits from its seeds alone? (issue 25)

For each (inputs, actions): K seeds' SAC learners stacked into one pack, and each seed's learner
alone, take the same updates on the same batches; the shape is listed where a seed's update
statistics differ in any bit. At one thread none do (``tests/test_packs.py``); at two, oneDNN may
split one seed's matmul over the threads differently from the K seeds of a ``bmm``.

    python studies/pack_bits.py --threads 2          # inputs 2-49, actions 1 2 3 4 8, 2x256 nets
"""

from __future__ import annotations

import argparse

import torch

from nsrl.agents.buffers import Batch
from nsrl.agents.sac import SACConfig, SACLearner
from nsrl.errors import OneLineParser, run_script


def batch(seed: int, step: int, b: int, obs: int, act: int) -> Batch:
    g = torch.Generator().manual_seed(seed * 1000 + step)
    return Batch(torch.randn(b, obs, generator=g), torch.rand(b, act, generator=g) * 2 - 1,
                 torch.randn(b, generator=g), torch.randn(b, obs, generator=g),
                 (torch.rand(b, generator=g) < 0.1).float())


def differs(obs: int, act: int, cfg: SACConfig, seeds: int, updates: int) -> bool:
    gens = [torch.Generator().manual_seed(s) for s in range(seeds)]
    pack = SACLearner(obs, act, cfg, seeds=seeds, generators=gens)
    alone = [SACLearner(obs, act, cfg, seeds=1, generators=[torch.Generator().manual_seed(s)])
             for s in range(seeds)]
    for step in range(updates):
        parts = [batch(s, step, cfg.batch_size, obs, act) for s in range(seeds)]
        stats = pack.update(Batch.stack(parts))
        for s in range(seeds):
            if not torch.equal(stats[s], alone[s].update(parts[s].map(lambda t: t.unsqueeze(0)))[0]):
                return True
    return False


def main() -> None:
    ap = OneLineParser(prog="pack_bits.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--inputs", type=int, nargs=2, default=[2, 49], metavar=("LO", "HI"))
    ap.add_argument("--actions", type=int, nargs="+", default=[1, 2, 3, 4, 8])
    ap.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--seeds", type=int, default=3, help="seeds in the pack")
    ap.add_argument("--updates", type=int, default=3)
    args = ap.parse_args()
    lo, hi = args.inputs
    if args.threads < 1 or not 1 <= lo <= hi or min(args.actions) < 1 or args.seeds < 2 or args.updates < 1:
        ap.error("need --threads >= 1, 1 <= LO <= HI, actions >= 1, --seeds >= 2, --updates >= 1")
    torch.set_num_threads(args.threads)
    cfg = SACConfig(hidden_sizes=args.hidden, batch_size=args.batch)
    shapes = [(o, a) for o in range(lo, hi + 1) for a in args.actions]
    bad = [s for s in shapes if differs(*s, cfg, args.seeds, args.updates)]
    print(f"{args.threads} thread(s), {args.hidden} nets, batch {args.batch}, {args.seeds} seeds,"
          f" {args.updates} updates: {len(bad)} of {len(shapes)} (inputs, actions) shapes differ: {bad}")


if __name__ == "__main__":
    run_script("pack_bits.py", main)
