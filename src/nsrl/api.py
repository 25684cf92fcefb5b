"""The Python API; it mirrors the CLI so notebooks and other toolkits can drive nsrl."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym

from nsrl.errors import UsageError
from nsrl.experiments import evaluation, runner
from nsrl.experiments.config import RunConfig, from_dict, to_dict

EnvLike = str | gym.Env | Callable[[], gym.Env]


def _factory(env: EnvLike, cfg: RunConfig) -> runner.EnvFactory | None:
    if isinstance(env, str):
        cfg.env.id = env
        return None
    if isinstance(env, gym.Env):
        cfg.env.id = f"<object {type(env.unwrapped).__name__}>"
        return runner.SingleEnv(env)
    if callable(env):
        cfg.env.id = f"<callable {getattr(env, '__name__', type(env).__name__)}>"
        return env
    raise UsageError(f"env must be an env id, a gymnasium.Env or a callable making one, got {env!r}")


def train(
    env: EnvLike,
    /,
    agent: str = "sac",
    steps: int = 50_000,
    seed: int = 0,
    out: str | Path = "runs/run",
    *,
    seeds: list[int] | None = None,
    force: bool = False,
    config: RunConfig | None = None,
    **overrides: Any,
) -> Path:
    """Train one run and return its folder (with ``seeds``: one run per seed, as one pack, in
    ``out/seed-N``; returns ``out``).

    ``env`` is an env id (nsrl or gymnasium), a ``gymnasium.Env`` instance or a callable that makes
    one (e.g. an env from another non-stationary toolkit). An instance is the one env the run
    has, so what needs a second env (evaluation during training, fitting a TDE) asks for a
    callable instead. ``overrides`` set config sections, e.g. ``env={"uncertainty": "high",
    "hidden": ["m=0.5:2"]}, sac={"batch_size": 128}`` (``env`` is positional-only, so the keyword
    ``env=`` is the env section).

    Example:
        >>> nsrl.train("Pendulum-v1", agent="oracle", steps=2000, out="runs/p",
        ...            env={"hidden": ["m=0.5:2.0"], "uncertainty": "high"})  # doctest: +SKIP
    """
    data = to_dict(config or RunConfig())
    data["agent"] = agent
    data["train"].update(steps=steps, seed=seed)
    for section, values in overrides.items():
        if section not in data or not isinstance(data[section], dict):
            raise UsageError(f"unknown config section {section!r}")
        data[section].update(values)
    cfg = from_dict(RunConfig, data)
    make = _factory(env, cfg)
    if seeds is not None:
        runner.start_pack(cfg, list(seeds), Path(out), force=force, make=make)
        return Path(out)
    return runner.start(cfg, Path(out), force=force, make=make)


def resume(out: str | Path, env: gym.Env | Callable[[], gym.Env] | None = None) -> Path:
    """Continue a run; pass ``env`` again if the run was started with an env object."""
    make = None if env is None else _factory(env, RunConfig())
    return runner.resume(Path(out), make=make)


def evaluate(
    out: str | Path,
    episodes: int = 10,
    seed: int | None = None,
    env: gym.Env | Callable[[], gym.Env] | None = None,
    *,
    by_hidden: bool = False,
    bins: int = 4,
    zero_action: bool = False,
) -> dict[str, Any]:
    """The JSON summary of ``nsrl eval``; pass ``env`` for a run started with an env object.

    ``by_hidden`` adds the mean return per bin of each hidden parameter; ``zero_action`` plays
    the all-zero action on the run's env instead of its checkpoint.
    """
    make = None if env is None else _factory(env, RunConfig())
    return evaluation.eval_run(Path(out), episodes, seed, make, by_hidden=by_hidden, bins=bins,
                               zero_action=zero_action)
