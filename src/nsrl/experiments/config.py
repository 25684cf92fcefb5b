"""Run configuration: nested dataclasses, read from and written to TOML.

A run folder's ``config.toml`` is the fully resolved :class:`RunConfig`; it alone is enough to
rerun the run. Unknown keys and wrongly typed values are errors, never silently ignored.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from nsrl.agents.sac import SACConfig
from nsrl.agents.tde_ogd import OGDConfig, TDEAgentConfig
from nsrl.errors import UsageError


@dataclass
class EnvConfig:
    """Which env, and how its hidden parameter moves."""

    id: str = "nsrl/Nav2D-v0"
    """An nsrl env id (``nsrl envs``) or any gymnasium id."""
    hidden: list[str] = field(default_factory=list)
    """Hidden parameters: ``NAME=LOW:HIGH`` (gymnasium envs) or an nsrl env's names; empty = defaults."""
    dynamics: str = "low"
    """Task dynamics: ``low``/``high`` or a change probability in [0, 1]."""
    uncertainty: str = "mid"
    """Task uncertainty: ``low``/``mid``/``high`` or an autocorrelation in [0, 1]."""
    task: list[float] = field(default_factory=list)
    """A fixed task (one value per hidden parameter); empty = the process moves."""
    reset_each_episode: bool = False
    """Redraw the hidden value at every reset instead of running on across episodes."""
    change_at: str = "step"
    """When the hidden process moves: ``step`` (after every env step, the paper's setting) or
    ``episode`` (only at resets, so ``v`` is constant within an episode: LILAC's DP-MDP)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for the base env's constructor / ``gymnasium.make``."""


@dataclass
class TrainConfig:
    """The training loop."""

    steps: int = 50_000
    """Env steps of training."""
    seed: int = 0
    """Seeds the env, the hidden process, the networks and the replay sampling."""
    checkpoint_every: int = 10_000
    """Checkpoint at the first episode end after every this many steps (and at the end)."""
    eval_every: int = 0
    """Evaluate every this many steps (at the next episode end); 0 = never."""
    eval_episodes: int = 5
    """Deterministic episodes per evaluation."""
    log_every: int = 1000
    """Steps between TensorBoard/progress log lines."""
    threads: int = 0
    """torch intra-op threads; 0 = one per available core, at most 2."""
    matmul_precision: str = "highest"
    """``highest`` = exact fp32 matmuls; ``medium`` lets oneDNN use bf16 (AMX) inside them."""


@dataclass
class RunConfig:
    """Everything that defines a run."""

    agent: str = "sac"
    """Agent name (``sac``, ``oracle``, ...)."""
    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    tde: TDEAgentConfig = field(default_factory=TDEAgentConfig)
    """The TDE of ``tde-ogd``, ``tde``, ``te-ogd`` (ignored by other agents)."""
    ogd: OGDConfig = field(default_factory=OGDConfig)
    """Sliding-window OGD of ``tde-ogd``, ``te-ogd`` (ignored by other agents)."""


def to_dict(cfg: Any) -> dict[str, Any]:
    """A TOML-writable dict (``None`` values dropped, since TOML has no null)."""

    def clean(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    return clean(dataclasses.asdict(cfg))


def _coerce(value: Any, typ: Any, where: str) -> Any:
    origin = typing.get_origin(typ)
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, dict):
            raise UsageError(f"config: [{where}] must be a table")
        return from_dict(typ, value, where)
    if origin in (types.UnionType, typing.Union):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if value is None:
            return None
        for a in args:
            try:
                return _coerce(value, a, where)
            except UsageError:
                continue
        raise UsageError(f"config: {where} has a bad value {value!r}")
    if origin is list:
        (item,) = typing.get_args(typ)
        if not isinstance(value, list | tuple):
            raise UsageError(f"config: {where} must be a list")
        return [_coerce(v, item, where) for v in value]
    if origin is tuple:  # tuple[X, ...]
        item = typing.get_args(typ)[0]
        if not isinstance(value, list | tuple):
            raise UsageError(f"config: {where} must be a list")
        return tuple(_coerce(v, item, where) for v in value)
    if origin is dict or typ is dict:
        if not isinstance(value, dict):
            raise UsageError(f"config: {where} must be a table")
        return dict(value)
    if typ is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if typ is str and isinstance(value, int | float) and not isinstance(value, bool):
        return str(value)  # e.g. dynamics = 0.05
    if typ in (int, str, bool) and type(value) is typ:
        return value
    if typ is Any:
        return value
    raise UsageError(f"config: {where} must be {getattr(typ, '__name__', typ)}, got {value!r}")


def from_dict(cls: type, data: dict[str, Any], where: str = "") -> Any:
    """Build dataclass ``cls`` from ``data``, rejecting unknown keys and bad types."""
    hints = typing.get_type_hints(cls)
    renamed = getattr(cls, "RENAMED_KEYS", {})  # keys of earlier versions, read as their new names
    data = {renamed.get(k, k): v for k, v in data.items()}
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        prefix = f"[{where}] " if where else ""
        raise UsageError(f"config: unknown key {prefix}{sorted(unknown)[0]!r}")
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}" if where else k) for k, v in data.items()}
    return cls(**kwargs)


def load_config(path: str | Path) -> RunConfig:
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"config file {str(p)!r} not found")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"malformed TOML in {p}: {e}") from None
    return from_dict(RunConfig, data)


def dump_config(cfg: RunConfig) -> str:
    return tomli_w.dumps(to_dict(cfg))
