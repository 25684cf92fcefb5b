"""Scripted controllers on the shared rollout loop, for the gap checks.

A gap check runs one hand-written controller twice, once told the hidden value and once not. The
controller is a function ``act(obs, hidden) -> action``; :class:`Scripted` makes it an agent that
:class:`~nsrl.rollout.Rollout` drives, so the studies play episodes exactly as
training and evaluation do.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from nsrl.rollout import Rollout, Transition, ZeroActionAgent

#: The six (dynamics, uncertainty) cells of the paper's Fig. 4 and 8, for the gap checks' ``--grid``.
GRID: dict[str, dict[str, Any]] = {
    f"dynamics={d}, uncertainty={u}": {"dynamics": d, "uncertainty": u}
    for d in ("low", "high") for u in ("low", "mid", "high")
}

Controller = Callable[[np.ndarray, np.ndarray], np.ndarray]
Outcome = Callable[[Transition, float, int], dict[str, float]]


class Scripted(ZeroActionAgent):
    """An agent acting ``controller(obs, info["hidden"])`` on the latest observation and info
    (an empty ``hidden`` on an env without the nsrl wrapper)."""

    name = "scripted"

    def __init__(self, env: gym.Env, controller: Controller) -> None:
        super().__init__(env)
        self.controller = controller
        self._obs: Any = None
        self._hidden: np.ndarray = np.zeros(0)

    def begin_episode(self, obs: Any, info: dict[str, Any]) -> None:
        self._obs, self._hidden = obs, info.get("hidden", self._hidden)

    def act(self, explore: bool = True) -> np.ndarray:
        return self.controller(self._obs, self._hidden)

    def observe(self, action, reward, next_obs, terminated, truncated, info, learn=True) -> None:  # type: ignore[override]
        self._obs, self._hidden = next_obs, info.get("hidden", self._hidden)


def lifelong_means(
    env: gym.Env, controller: Controller, episodes: int, seed: int, outcome: Outcome
) -> dict[str, float]:
    """The mean of ``outcome(last transition, return, length)`` over ``episodes`` lifelong
    episodes: one seeded reset, the hidden process running on across episodes."""
    roll = Rollout(Scripted(env, controller), env, explore=False, learn=False)
    rows: list[dict[str, float]] = []
    for k in range(episodes):
        roll.reset(seed if k == 0 else None)
        while not (t := roll.step()).done:
            pass
        rows.append(outcome(t, roll.episode_return, roll.episode_length))
    return {key: float(np.mean([r[key] for r in rows])) for key in rows[0]}


def goal_outcome(t: Transition, ret: float, length: int) -> dict[str, float]:
    """Return, success, collision and length of a goal-reaching episode (Nav2D, DroneWind)."""
    info = t.next_info
    return {"return": ret, "success": float(info["is_success"]),
            "collision": float(info["collision"] is not None), "length": float(length)}
