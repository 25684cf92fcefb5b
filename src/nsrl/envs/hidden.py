"""The hidden process: how the unobserved task parameter ``v_t`` moves over time.

The paper (eq. 4) writes a non-stationary MDP as a sequence of MDPs parameterised by a hidden
variable ``v_t ~ p(v_{t-1})``. Its experiments vary two knobs of ``p``: *task dynamics*, the
probability that the task changes at a step, and *task uncertainty*, set by the autocorrelation of
successive tasks. We model ``p`` as a clipped AR(1) jump process::

    with probability change_prob:  v <- clip(mu + rho * (v - mu) + sqrt(1 - rho^2) * sigma * eps)

so ``rho = 1`` never moves, ``rho = 0`` draws a fresh independent task at every change, and
``change_prob = 0`` is a fixed task.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nsrl.errors import UsageError

#: ``--dynamics`` presets: probability that the task changes at an env step.
DYNAMICS_PRESETS: dict[str, float] = {"low": 0.01, "high": 0.1}
#: ``--uncertainty`` presets: autocorrelation ``rho`` of successive tasks (high rho = low uncertainty).
UNCERTAINTY_PRESETS: dict[str, float] = {"low": 0.9, "mid": 0.5, "high": 0.0}
DEFAULT_DYNAMICS = "low"
DEFAULT_UNCERTAINTY = "mid"


@dataclass(frozen=True)
class HiddenParam:
    """One named scalar hidden parameter with inclusive bounds ``[low, high]``."""

    name: str
    low: float
    high: float

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise UsageError(f"hidden parameter name {self.name!r} is not an identifier")
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise UsageError(f"hidden parameter {self.name}: bounds must be finite numbers")
        if not self.low < self.high:
            raise UsageError(
                f"hidden parameter {self.name}: empty range {self.low}:{self.high} (need LOW < HIGH)"
            )


def parse_hidden_spec(spec: str) -> HiddenParam:
    """Parse ``NAME=LOW:HIGH`` (the CLI's ``--hidden``) into a :class:`HiddenParam`."""
    name, sep, rng = spec.partition("=")
    low_s, sep2, high_s = rng.partition(":")
    if not sep or not sep2 or not name:
        raise UsageError(f"bad --hidden {spec!r}: expected NAME=LOW:HIGH, e.g. g=8:12")
    try:
        low, high = float(low_s), float(high_s)
    except ValueError:
        raise UsageError(f"bad --hidden {spec!r}: LOW and HIGH must be numbers") from None
    return HiddenParam(name.strip(), low, high)


def resolve_change_prob(value: str | float | None) -> float:
    """A ``--dynamics`` preset name or a probability in [0, 1]."""
    return _resolve(value, DYNAMICS_PRESETS, DEFAULT_DYNAMICS, "dynamics (change probability)")


def resolve_autocorrelation(value: str | float | None) -> float:
    """A ``--uncertainty`` preset name or an autocorrelation in [0, 1]."""
    return _resolve(value, UNCERTAINTY_PRESETS, DEFAULT_UNCERTAINTY, "uncertainty (autocorrelation)")


def _resolve(value: str | float | None, presets: dict[str, float], default: str, what: str) -> float:
    if value is None:
        return presets[default]
    if isinstance(value, str) and value in presets:
        return presets[value]
    try:
        x = float(value)
    except (TypeError, ValueError):
        names = "|".join(presets)
        raise UsageError(f"bad {what} {value!r}: use {names} or a number in [0, 1]") from None
    if not 0.0 <= x <= 1.0:
        raise UsageError(f"bad {what} {value!r}: must be in [0, 1]")
    return x


class HiddenProcess:
    """A vector ``v_t`` of named hidden parameters moved by a clipped AR(1) jump process.

    Args:
        params: the parameters, in the order of the vector.
        change_prob: probability of a change at each :meth:`step` ("task dynamics").
        autocorrelation: ``rho`` of a change; high rho means low "task uncertainty".
        sigma: stationary standard deviation of a change per parameter; defaults to a quarter of
            each range, so ``mu +- 2 sigma`` spans the bounds.
        mu: mean per parameter; defaults to the middle of each range.

    The initial value is drawn uniformly within the bounds (so different seeds give different
    tasks); :meth:`fix` pins the process to one value for good (a fixed task). With no parameters
    the process is empty: ``v`` has length 0 and never changes (a stationary env).

    Example:
        >>> p = HiddenProcess([HiddenParam("g", 8.0, 12.0)], change_prob=0.1, autocorrelation=0.5)
        >>> v = p.reset(np.random.default_rng(0))
        >>> bool(8.0 <= v[0] <= 12.0)
        True
    """

    def __init__(
        self,
        params: Sequence[HiddenParam],
        change_prob: float,
        autocorrelation: float,
        sigma: Sequence[float] | None = None,
        mu: Sequence[float] | None = None,
    ) -> None:
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise UsageError(f"hidden parameter names repeat: {names}")
        if not 0.0 <= change_prob <= 1.0:
            raise UsageError(f"change_prob must be in [0, 1], got {change_prob}")
        if not 0.0 <= autocorrelation <= 1.0:
            raise UsageError(f"autocorrelation must be in [0, 1], got {autocorrelation}")
        self.params = tuple(params)
        self.change_prob = float(change_prob)
        self.rho = float(autocorrelation)
        self.low = np.array([p.low for p in params], dtype=np.float64)
        self.high = np.array([p.high for p in params], dtype=np.float64)
        self.mu = (self.low + self.high) / 2 if mu is None else np.asarray(mu, dtype=np.float64)
        self.sigma = (
            (self.high - self.low) / 4 if sigma is None else np.asarray(sigma, dtype=np.float64)
        )
        self.value = self.mu.copy()
        self.fixed: np.ndarray | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    @property
    def dim(self) -> int:
        return len(self.params)

    def check_value(self, value: Sequence[float]) -> np.ndarray:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
        if v.shape != (self.dim,):
            raise UsageError(f"task needs {self.dim} values ({', '.join(self.names)}), got {v.size}")
        if np.any(v < self.low) or np.any(v > self.high):
            raise UsageError(f"task {v.tolist()} is outside the bounds {self.bounds_str()}")
        return v

    def bounds_str(self) -> str:
        return ", ".join(f"{p.name}={p.low:g}:{p.high:g}" for p in self.params)

    def fix(self, value: Sequence[float] | None) -> None:
        """Pin the process to ``value`` (a fixed task); ``None`` unpins it."""
        self.fixed = None if value is None else self.check_value(value)
        if self.fixed is not None:
            self.value = self.fixed.copy()

    def sample_uniform(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        shape = (self.dim,) if n is None else (n, self.dim)
        return rng.uniform(self.low, self.high, size=shape)

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the initial value (or take the fixed task) and return a copy of it."""
        self.value = self.fixed.copy() if self.fixed is not None else self.sample_uniform(rng)
        return self.value.copy()

    def step(self, rng: np.random.Generator) -> bool:
        """Advance one env step; returns whether the value changed.

        Two draws are taken from ``rng`` at every step whether or not a change happens, so the
        random stream (and with it every later task) does not depend on the outcome.
        """
        coin = rng.random()
        eps = rng.standard_normal(self.dim)
        if self.fixed is not None or coin >= self.change_prob or not self.params:
            return False
        new = self.mu + self.rho * (self.value - self.mu) + math.sqrt(1 - self.rho**2) * self.sigma * eps
        self.value = np.clip(new, self.low, self.high)
        return True


def checked_hidden_value(known: Iterable[str], name: str, value: Any) -> float:
    """``value`` as a finite float for the hidden parameter ``name`` of an env whose parameters
    are ``known``; a one-line :class:`UsageError` otherwise (what every ``set_hidden`` checks)."""
    known = list(known)
    if name not in known:
        raise UsageError(f"unknown hidden parameter {name!r}; choose from {', '.join(known)}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"hidden parameter {name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise UsageError(f"hidden parameter {name} must be a finite number, got {value}")
    return value
