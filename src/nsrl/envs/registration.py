"""Building non-stationary envs: nsrl's own ids and any gymnasium id with named attributes."""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from nsrl.envs.hidden import (
    HiddenParam,
    parse_hidden_spec,
    resolve_autocorrelation,
    resolve_change_prob,
)
from nsrl.envs.nonstationary import NonStationary, check_attributes
from nsrl.errors import UsageError


@dataclass(frozen=True)
class NsrlEnv:
    """An env that nsrl ships: its class path and a one-line description."""

    id: str
    entry: str  # "module:Class"; the class has HIDDEN_PARAMS, DEFAULT_HIDDEN and set_hidden()
    description: str

    def load(self) -> type[gym.Env]:
        module, _, name = self.entry.partition(":")
        return getattr(importlib.import_module(module), name)


NSRL_ENVS: dict[str, NsrlEnv] = {
    e.id: e
    for e in [
        NsrlEnv(
            "nsrl/Nav2D-v0",
            "nsrl.envs.nav2d:Nav2DEnv",
            "2-D Box2D navigation among moving obstacles, lidar observations (paper, Fig. 3-5)",
        ),
        NsrlEnv(
            "nsrl/Minitaur-v0",
            "nsrl.envs.minitaur:MinitaurEnv",
            "pybullet Minitaur quadruped running at a target speed, hidden base mass (paper, Fig. 3)",
        ),
        NsrlEnv(
            "nsrl/DroneWind-v0",
            "nsrl.envs.drone:DroneWindEnv",
            "3-D quadcopter flight to a goal among pillars in a hidden wind (stands in for AirSim, Fig. 6-8)",
        ),
    ]
}

#: Keyword arguments that configure the hidden process rather than the base env.
PROCESS_KEYS = frozenset(
    {"hidden", "dynamics", "uncertainty", "change_prob", "autocorrelation", "task",
     "reset_each_episode", "sigma", "change_at"}
)


def _nsrl_setter(env: gym.Env, name: str, value: float) -> None:
    env.unwrapped.set_hidden(name, value)  # type: ignore[attr-defined]


def _as_param(item: str | HiddenParam, defaults: Mapping[str, tuple[float, float]] | None) -> HiddenParam:
    if isinstance(item, HiddenParam):
        return item
    if "=" in item:
        return parse_hidden_spec(item)
    if defaults is None:
        raise UsageError(f"bad --hidden {item!r}: expected NAME=LOW:HIGH for a gymnasium env")
    if item not in defaults:
        raise UsageError(f"unknown hidden parameter {item!r}; choose from {', '.join(defaults)}")
    low, high = defaults[item]
    return HiddenParam(item, low, high)


def resolve_hidden(
    hidden: Sequence[str | HiddenParam] | None,
    defaults: Mapping[str, tuple[float, float]] | None,
    default_names: Sequence[str] = (),
) -> list[HiddenParam]:
    """The hidden parameters to vary: the user's choice, else an nsrl env's defaults.

    A gymnasium env with none named gets none: it trains as a stationary task.
    """
    if not hidden:
        if defaults is None:
            return []  # a gymnasium env with nothing named to vary: a stationary task
        return [_as_param(n, defaults) for n in default_names]
    params = [_as_param(h, defaults) for h in hidden]
    if defaults is not None:
        for p in params:
            if p.name not in defaults:
                raise UsageError(
                    f"unknown hidden parameter {p.name!r}; choose from {', '.join(defaults)}"
                )
    return params


def make_env(
    env_id: str,
    *,
    hidden: Sequence[str | HiddenParam] | None = None,
    dynamics: str | float | None = None,
    uncertainty: str | float | None = None,
    change_prob: float | None = None,
    autocorrelation: float | None = None,
    task: Sequence[float] | None = None,
    reset_each_episode: bool = False,
    sigma: Sequence[float] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    render_mode: str | None = None,
    change_at: str = "step",
) -> NonStationary:
    """Make ``env_id`` non-stationary.

    ``env_id`` is an nsrl id (its hidden parameters are built in; ``hidden`` selects among them or
    narrows their ranges) or any gymnasium id, whose ``hidden`` entries ``NAME=LOW:HIGH`` name
    numeric attributes of ``env.unwrapped``. ``change_prob``/``autocorrelation`` override the
    ``dynamics``/``uncertainty`` presets. ``change_at="episode"`` moves the hidden value only at
    resets (LILAC's setting), ``"step"`` (default) after every step.

    Example:
        >>> env = make_env("Pendulum-v1", hidden=["m=0.5:2.0", "g=8:12"], uncertainty="high")
        >>> env.hidden_names
        ('m', 'g')
    """
    kwargs = dict(env_kwargs or {})
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    cp = resolve_change_prob(dynamics if change_prob is None else change_prob)
    rho = resolve_autocorrelation(uncertainty if autocorrelation is None else autocorrelation)
    if env_id in NSRL_ENVS:
        cls = NSRL_ENVS[env_id].load()
        params = resolve_hidden(hidden, cls.HIDDEN_PARAMS, cls.DEFAULT_HIDDEN)
        try:
            base = cls(**kwargs)
        except TypeError as e:
            raise UsageError(f"bad keyword for {env_id}: {e}") from None
        setter = _nsrl_setter
    else:
        params = resolve_hidden(hidden, None)
        base = _gym_make(env_id, kwargs)
        check_attributes(base, params)
        setter = None
    wrapper = NonStationary(
        base,
        params,
        change_prob=cp,
        autocorrelation=rho,
        task=task,
        reset_each_episode=reset_each_episode,
        sigma=sigma,
        change_at=change_at,
        **({"setter": setter} if setter is not None else {}),
    )
    return wrapper


def _gym_make(env_id: str, kwargs: dict[str, Any]) -> gym.Env:
    if env_id not in gym.registry:
        close = difflib.get_close_matches(env_id, [*NSRL_ENVS, *gym.registry], n=1, cutoff=0.8)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UsageError(f"unknown env {env_id!r}{hint} (`nsrl envs` lists nsrl's, or use a gymnasium id)")
    try:
        return gym.make(env_id, **kwargs)
    except TypeError as e:
        raise UsageError(f"bad keyword for {env_id}: {e}") from None
    except gym.error.Error as e:
        raise UsageError(f"cannot make {env_id}: {e}") from None


def _make_registered(nsrl_id: str, **kwargs: Any) -> NonStationary:
    """gymnasium entry point: ``gym.make("nsrl/Nav2D-v0", uncertainty="high", num_obstacles=8)``."""
    process = {k: kwargs.pop(k) for k in list(kwargs) if k in PROCESS_KEYS}
    render_mode = kwargs.pop("render_mode", None)
    return make_env(nsrl_id, env_kwargs=kwargs, render_mode=render_mode, **process)


def register_envs() -> None:
    for env in NSRL_ENVS.values():
        if env.id not in gym.registry:
            gym.register(env.id, entry_point=_make_registered, kwargs={"nsrl_id": env.id})
