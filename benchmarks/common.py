"""The training loop the benchmarks time (the runner's loop, without its files and logging)."""

from __future__ import annotations

import time

import gymnasium as gym

from nsrl.agents import Agent


def timed_steps(agent: Agent, env: gym.Env, learning_starts: int, steps: int) -> float:
    """Seconds for ``steps`` env steps of training after ``learning_starts`` random ones."""
    obs, info = env.reset(seed=0)
    agent.begin_episode(obs, info)
    t0 = 0.0
    for t in range(learning_starts + steps):
        if t == learning_starts:
            t0 = time.perf_counter()
        action = agent.act()
        obs, reward, terminated, truncated, info = env.step(action)
        agent.observe(action, float(reward), obs, terminated, truncated, info)
        agent.update()
        if terminated or truncated:
            obs, info = env.reset()
            agent.begin_episode(obs, info)
    return time.perf_counter() - t0
