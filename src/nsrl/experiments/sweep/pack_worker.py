"""A sweep's pack process: ``python -m nsrl.experiments.sweep.pack_worker CONFIG OUT [CONFIG OUT ...]``
trains new runs whose configs differ only in ``train.seed`` as one pack, each into its own folder
(:func:`nsrl.experiments.runner.start_pack`). The sweep starts it; it is not a user command."""

from __future__ import annotations

import sys
from pathlib import Path

from nsrl.errors import UsageError
from nsrl.experiments.config import load_config, seedless
from nsrl.experiments.runner import start_pack


def main(argv: list[str]) -> int:
    if len(argv) < 2 or len(argv) % 2:
        raise UsageError("pack_worker takes CONFIG OUT pairs")
    configs = [load_config(Path(c)) for c in argv[0::2]]
    folders = [Path(o) for o in argv[1::2]]
    if len({seedless(cfg) for cfg in configs}) != 1:
        raise UsageError("a pack's runs must differ only in train.seed")
    start_pack(configs[0], [c.train.seed for c in configs], folders[0].parent, folders=folders)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except UsageError as e:
        print(f"nsrl: error: {e}", file=sys.stderr)
        sys.exit(2)
