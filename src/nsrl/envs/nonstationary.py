"""The wrapper that makes an env non-stationary: it applies ``v_t`` through named setters."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from nsrl.envs.hidden import HiddenParam, HiddenProcess
from nsrl.errors import UsageError

Setter = Callable[[gym.Env, str, float], None]

#: When the hidden process moves: after every env step (the paper's setting) or only at resets.
CHANGE_AT = ("step", "episode")


def attribute_setter(env: gym.Env, name: str, value: float) -> None:
    """Default setter for plain gymnasium envs: ``setattr(env.unwrapped, name, value)``."""
    setattr(env.unwrapped, name, float(value))


def check_attributes(env: gym.Env, params: Sequence[HiddenParam]) -> None:
    """Fail clearly when a generic env has no numeric attribute of a hidden parameter's name."""
    base = env.unwrapped
    for p in params:
        if not hasattr(base, p.name):
            raise UsageError(
                f"{type(base).__name__} has no attribute {p.name!r} to vary"
                f" (--hidden names an attribute of env.unwrapped)"
            )
        current = getattr(base, p.name)
        if isinstance(current, bool) or not isinstance(current, int | float | np.number):
            raise UsageError(
                f"{type(base).__name__}.{p.name} is {type(current).__name__}, not a number"
            )
        if isinstance(current, int | np.integer):  # the process moves v continuously
            raise UsageError(
                f"{type(base).__name__}.{p.name} is an integer; a hidden parameter must be a float"
                " attribute (a custom setter can round it: nsrl.NonStationary(..., setter=...))"
            )


def find_nonstationary(env: gym.Env) -> NonStationary | None:
    """The :class:`NonStationary` wrapper anywhere in ``env``'s wrapper chain (None if there is none).

    ``gymnasium.make`` (and other toolkits) wrap envs in further layers, so the wrapper is looked
    for below the outermost one too.
    """
    layer: Any = env
    while True:
        if isinstance(layer, NonStationary):
            return layer
        if not isinstance(layer, gym.Wrapper):
            return None
        layer = layer.env


class NonStationary(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Applies a :class:`HiddenProcess` to the wrapped env, one value per env step.

    Timing: the transition ``s_t -> s_{t+1}`` happens under ``v_t``; after it the process moves
    to ``v_{t+1}``, which is applied at once and reported in ``info["hidden"]`` (so the info
    returned by :meth:`reset` holds ``v_0`` and each step's info the value in force for the
    *next* step). Only the ``oracle`` agent and diagnostics may read ``info["hidden"]``.

    By default the process runs on across episodes (lifelong); ``reset_each_episode=True`` draws a
    new initial value at every reset. A task change is never a termination or a truncation.

    ``change_at="episode"`` (LILAC's setting, a DP-MDP) lets the process take its step -- the same
    clipped AR(1) jump, with probability ``change_prob`` -- only at each reset after the first, so
    ``v`` is constant within an episode and correlated across episodes; the default ``"step"``
    moves it after every env step.

    Example:
        >>> env = NonStationary(gym.make("Pendulum-v1"), [HiddenParam("m", 0.5, 2.0)],
        ...                     change_prob=0.1, autocorrelation=0.5)
        >>> obs, info = env.reset(seed=0)
        >>> info["hidden"].shape
        (1,)
    """

    def __init__(
        self,
        env: gym.Env,
        params: Sequence[HiddenParam],
        change_prob: float,
        autocorrelation: float,
        setter: Setter = attribute_setter,
        task: Sequence[float] | None = None,
        reset_each_episode: bool = False,
        sigma: Sequence[float] | None = None,
        change_at: str = "step",
    ) -> None:
        if change_at not in CHANGE_AT:
            raise UsageError(f"change_at must be one of {'|'.join(CHANGE_AT)}, got {change_at!r}")
        if change_at == "episode" and reset_each_episode:
            raise UsageError("reset_each_episode already redraws the hidden value at every reset;"
                             " drop change_at='episode' (or reset_each_episode)")
        gym.utils.RecordConstructorArgs.__init__(
            self, params=list(params), change_prob=change_prob, autocorrelation=autocorrelation,
            setter=setter, task=task, reset_each_episode=reset_each_episode, sigma=sigma,
            change_at=change_at,
        )
        self.change_at = change_at
        gym.Wrapper.__init__(self, env)
        self.process = HiddenProcess(params, change_prob, autocorrelation, sigma=sigma)
        self.setter = setter
        self.reset_each_episode = bool(reset_each_episode)
        self.process.fix(task)
        self._rng: np.random.Generator | None = None
        self._started = False

    # -- the fixed-task interface used by TDE's data collection ---------------------------------
    def set_task(self, value: Sequence[float] | None) -> None:
        """Fix ``v`` to ``value`` from now on (``None`` lets the process move again)."""
        self.process.fix(value)
        if value is not None:
            self._apply()

    def sample_tasks(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` fixed tasks drawn uniformly over the bounds, shape ``(k, dim)``."""
        return self.process.sample_uniform(rng, k)

    @property
    def hidden_names(self) -> tuple[str, ...]:
        return self.process.names

    @property
    def hidden_low(self) -> np.ndarray:
        return self.process.low.copy()

    @property
    def hidden_high(self) -> np.ndarray:
        return self.process.high.copy()

    # -- gymnasium API --------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if seed is not None or self._rng is None:
            # Own stream, derived from the reset seed, so the base env's draws stay its own.
            self._rng = np.random.default_rng(None if seed is None else [int(seed), 0x5EED])
        changed = False
        if not self._started or self.reset_each_episode:
            self.process.reset(self._rng)
            self._started = True
        elif self.change_at == "episode":
            changed = self.process.step(self._rng)
        obs, info = self.env.reset(seed=seed, options=options)
        self._apply()  # after the base reset, which may rebuild the simulation
        return obs, self._info(info, changed=changed)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        assert self._rng is not None, "call reset() before step()"
        changed = self.change_at == "step" and self.process.step(self._rng)
        if changed:
            self._apply()
        return obs, reward, terminated, truncated, self._info(info, changed)

    def _apply(self) -> None:
        for p, x in zip(self.process.params, self.process.value, strict=True):
            self.setter(self.env, p.name, float(x))

    def _info(self, info: dict[str, Any], changed: bool) -> dict[str, Any]:
        info = dict(info)
        info["hidden"] = self.process.value.astype(np.float32)
        info["task_changed"] = changed
        return info

    # -- checkpointing --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "rng": None if self._rng is None else self._rng.bit_generator.state,
            "value": self.process.value.tolist(),
            "started": self._started,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["rng"] is not None:
            self._rng = np.random.default_rng()
            self._rng.bit_generator.state = state["rng"]
        self.process.value = np.asarray(state["value"], dtype=np.float64)
        self._started = bool(state["started"])
        self._apply()
