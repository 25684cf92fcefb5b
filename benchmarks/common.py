"""What the benchmarks share: the training loop they time (the runner's
:class:`~nsrl.rollout.Rollout`), the checkout's SHA and the CSV they write."""

from __future__ import annotations

import csv
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import gymnasium as gym

from nsrl.agents import Agent
from nsrl.experiments import provenance
from nsrl.rollout import Rollout


def train_steps(roll: Rollout, steps: int) -> None:
    """``steps`` env steps of training, starting a new episode after each one that ends."""
    for _ in range(steps):
        if roll.step().done:
            roll.reset()


def timed_steps(agent: Agent, env: gym.Env, learning_starts: int, steps: int) -> float:
    """Seconds for ``steps`` env steps of training after ``learning_starts`` random ones."""
    roll = Rollout(agent, env, explore=True, learn=True)
    roll.reset(seed=0)
    train_steps(roll, learning_starts)
    t0 = time.perf_counter()
    train_steps(roll, steps)
    return time.perf_counter() - t0


def git_sha() -> str:
    """The checkout's short HEAD, or ``unknown`` outside a git checkout."""
    return provenance.git_sha() or "unknown"


def write_csv(path: Path, rows: list[dict[str, Any]], **meta: Any) -> None:
    """``rows`` as CSV under a ``# date=.. git=.. KEY=VALUE.. command=..`` line, and say so."""
    meta = {"date": datetime.now(UTC).isoformat(timespec="seconds"), "git": git_sha(), **meta,
            "command": " ".join(["python", *sys.argv])}
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        f.write("# " + " ".join(f"{k}={v}" for k, v in meta.items()) + "\n")
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")
