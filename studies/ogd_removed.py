"""How much of each gradient does sliding-window OGD remove in a run? Read from its TensorBoard log.

A ``tde-ogd`` or ``te-ogd`` run logs ``ogd/removed_frac_actor`` and ``ogd/removed_frac_critic``
every ``train.log_every`` steps: the mean share of the gradient norm that the projection removed
over the updates since the previous log line. This prints, per run and tag, the mean over the log
points after the first: each of those averages ``log_every`` updates, while the first covers only
the updates since learning started (a few, and the very first meets an empty window).

    .venv/bin/python studies/ogd_removed.py runs/ogd_removed/tde-ogd-s0
"""

from __future__ import annotations

import statistics
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from nsrl.errors import OneLineParser, run_script

TAGS = ("ogd/removed_frac_actor", "ogd/removed_frac_critic")


def main() -> None:
    ap = OneLineParser(prog="ogd_removed.py", description=__doc__)
    ap.add_argument("runs", nargs="+", type=Path)
    args = ap.parse_args()
    for run in args.runs:
        if not (run / "tb").is_dir():
            ap.error(f"{run} has no TensorBoard log (tb/)")
    for run in args.runs:
        acc = EventAccumulator(str(run / "tb"))
        acc.Reload()
        have = set(acc.Tags()["scalars"])
        if not have & set(TAGS):
            ap.error(f"{run} logged no OGD statistics (is it a tde-ogd or te-ogd run?)")
        for tag in TAGS:
            events = acc.Scalars(tag) if tag in have else []
            values = [e.value for e in events[1:]]
            if values:
                print(f"{run}  {tag}: mean {statistics.fmean(values):.3f} over {len(values)} log points,"
                      f" steps {events[1].step}-{events[-1].step}"
                      f" (min {min(values):.3f}, max {max(values):.3f})")


if __name__ == "__main__":
    run_script("ogd_removed.py", main)
