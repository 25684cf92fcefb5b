"""The training loop the benchmarks time: the runner's :class:`~nsrl.experiments.rollout.Rollout`."""

from __future__ import annotations

import time

import gymnasium as gym

from nsrl.agents import Agent
from nsrl.experiments.rollout import Rollout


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
