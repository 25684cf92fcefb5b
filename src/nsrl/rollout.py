"""The one loop in which an actor acts in an env (as SB3's ``collect_rollouts``).

Training (:mod:`nsrl.experiments.runner`), evaluation, the probes, the TDE's random-policy and
on-policy collections and the benchmarks all drive :class:`Rollout`; what each needs to see of
the transitions it gets through a hook or the :class:`Transition` that :meth:`Rollout.step`
returns, never by writing a loop of its own. It sits below ``tde`` and ``agents`` (it imports
neither): an actor is anything with the :class:`Actor` methods, an agent among them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np


@dataclass(frozen=True, slots=True)
class Transition:
    """One env step as the agent lived it.

    ``info`` is the info in force *before* the step (the reset's, or the previous step's): for a
    non-stationary env its ``"hidden"`` is the value the transition ran under. ``next_info`` is
    the step's own info (``"hidden"`` there is the value for the next step).
    """

    obs: Any
    action: np.ndarray
    reward: float
    next_obs: Any
    terminated: bool
    truncated: bool
    info: dict[str, Any]
    next_info: dict[str, Any]

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated


Hook = Callable[[Transition], None]


class Actor(Protocol):
    """What :class:`Rollout` drives: :class:`nsrl.agents.Agent` is one, so are the actors below."""

    def begin_episode(self, obs: Any, info: dict[str, Any]) -> None: ...

    def act(self, explore: bool = True) -> Any: ...

    def observe(self, action: Any, reward: float, next_obs: Any, terminated: bool, truncated: bool,
                info: dict[str, Any], learn: bool = True) -> None: ...

    def update(self) -> None: ...


class Rollout:
    """An agent in an env: ``reset`` starts an episode, ``step`` takes one env step.

    ``explore`` picks stochastic (and, before learning starts, uniform random) actions;
    ``learn`` stores transitions and runs the agent's due gradient steps after each one. Every
    hook is called with every :class:`Transition`; ``before_step``, if given, before each step's
    action is chosen (e.g. to pin the env's next task).

    Example:
        >>> roll = Rollout(agent, env, explore=False, learn=False)  # doctest: +SKIP
        >>> ret, length = roll.episode(seed=0)  # doctest: +SKIP
    """

    def __init__(
        self, agent: Actor, env: gym.Env, *, explore: bool, learn: bool, hooks: Sequence[Hook] = (),
        before_step: Callable[[], None] | None = None,
    ) -> None:
        self.agent, self.env = agent, env
        self.explore, self.learn = explore, learn
        self.hooks = list(hooks)
        self.before_step = before_step
        self.episode_return, self.episode_length = 0.0, 0
        self._obs: Any = None
        self._info: dict[str, Any] = {}

    def reset(self, seed: int | None = None) -> None:
        """Start an episode (``env.reset(seed=seed)``; ``None`` continues the env's own stream)."""
        self._obs, self._info = self.env.reset(seed=seed)
        self.agent.begin_episode(self._obs, self._info)
        self.episode_return, self.episode_length = 0.0, 0

    def step(self) -> Transition:
        """One env step: act, step the env, let the agent observe (and learn), call the hooks."""
        if self.before_step is not None:
            self.before_step()
        action = self.agent.act(explore=self.explore)
        next_obs, reward, terminated, truncated, next_info = self.env.step(action)
        reward = float(reward)
        self.agent.observe(action, reward, next_obs, terminated, truncated, next_info, learn=self.learn)
        if self.learn:
            self.agent.update()
        t = Transition(self._obs, action, reward, next_obs, bool(terminated), bool(truncated),
                       self._info, next_info)
        self._obs, self._info = next_obs, next_info
        self.episode_return += reward
        self.episode_length += 1
        for hook in self.hooks:
            hook(t)
        return t

    def episode(self, seed: int | None = None) -> tuple[float, int]:
        """A whole episode from a reset; returns ``(return, length)``."""
        self.reset(seed)
        while not self.step().done:
            pass
        return self.episode_return, self.episode_length


def evaluate(
    agent: Actor, env: gym.Env, episodes: int, hooks: Sequence[Hook] = ()
) -> list[tuple[float, int]]:
    """Deterministic-policy episodes; ``(return, length)`` per episode. Learns nothing."""
    roll = Rollout(agent, env, explore=False, learn=False, hooks=hooks)
    return [roll.episode() for _ in range(episodes)]


class ZeroActionAgent:
    """The do-nothing policy (all-zero actions): what an agent gets by learning nothing.

    On ``nsrl/Minitaur-v0`` the zero action runs the env's reference trot unchanged.
    """

    name = "zero-action"

    def __init__(self, env: gym.Env) -> None:
        space = env.action_space
        self.zero = np.zeros(space.shape, dtype=space.dtype)

    def begin_episode(self, obs: Any, info: dict[str, Any]) -> None:
        pass

    def act(self, explore: bool = True) -> np.ndarray:
        return self.zero

    def observe(self, action, reward, next_obs, terminated, truncated, info, learn=True) -> None:  # type: ignore[no-untyped-def]
        pass

    def update(self) -> None:
        pass


class RandomActor(ZeroActionAgent):
    """Uniform random actions, ``env.action_space.sample()`` (seed the space for a fixed stream)."""

    name = "random"

    def __init__(self, env: gym.Env) -> None:
        self.space = env.action_space

    def act(self, explore: bool = True) -> Any:
        return self.space.sample()
