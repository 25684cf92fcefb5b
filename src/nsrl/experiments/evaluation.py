"""``nsrl eval``: deterministic episodes of a trained run (or of the zero action), as JSON.

Protocol: one seeded reset (by default the run's ``train.seed + 2 * EVAL_SEED_OFFSET``, a stream
neither training nor its periodic evaluation uses), then each episode starts with a fresh reset
of the run's own env, hidden process included. ``by_hidden`` files each episode under the mean
value each hidden parameter took over the steps it was played under, and reports the mean return
per equal-width bin of that parameter's range.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from nsrl.agents import Agent
from nsrl.envs.nonstationary import find_nonstationary
from nsrl.errors import UsageError
from nsrl.experiments.config import RunConfig
from nsrl.experiments.runner import (
    EVAL_SEED_OFFSET,
    EnvFactory,
    SingleEnv,
    check_seed,
    configure_torch,
    env_factory,
    load_run_config,
    load_trained,
)
from nsrl.rollout import Transition, ZeroActionAgent, evaluate


def eval_seed(cfg: RunConfig, seed: int | None) -> int:
    """The first reset's seed: ``seed`` if given, else the run's own evaluation seed."""
    return cfg.train.seed + 2 * EVAL_SEED_OFFSET if seed is None else check_seed(seed)


class HiddenLog:
    """A rollout hook: the hidden values each step of the current episode ran under."""

    def __init__(self) -> None:
        self.episodes: list[np.ndarray] = []
        self._current: list[np.ndarray] = []

    def __call__(self, t: Transition) -> None:
        self._current.append(np.asarray(t.info.get("hidden", ()), dtype=np.float64).reshape(-1))
        if t.done:
            self.episodes.append(np.mean(self._current, axis=0))
            self._current = []


def bin_index(value: float, low: float, high: float, bins: int) -> int:
    """Which of ``bins`` equal-width bins of ``[low, high]`` holds ``value`` (ends clamp inward)."""
    return min(bins - 1, max(0, int((value - low) / (high - low) * bins)))


def returns_by_hidden(
    env: gym.Env, returns: list[float], means_EH: list[np.ndarray], bins: int
) -> dict[str, list[dict[str, Any]]]:
    """Per hidden parameter: ``[{low, high, episodes, return_mean}]`` over equal-width bins."""
    wrapper = find_nonstationary(env)
    assert wrapper is not None, "play() checks for the wrapper"
    out: dict[str, list[dict[str, Any]]] = {}
    for h, name in enumerate(wrapper.hidden_names):
        low, high = float(wrapper.hidden_low[h]), float(wrapper.hidden_high[h])
        per_bin: list[list[float]] = [[] for _ in range(bins)]
        for ret, means in zip(returns, means_EH, strict=True):
            per_bin[bin_index(float(means[h]), low, high, bins)].append(ret)
        edges = np.linspace(low, high, bins + 1)
        out[name] = [
            {"low": float(edges[k]), "high": float(edges[k + 1]), "episodes": len(got),
             "return_mean": statistics.fmean(got) if got else None}
            for k, got in enumerate(per_bin)
        ]
    return out


def play(
    agent: Agent, env: gym.Env, episodes: int, seed: int, by_hidden: bool, bins: int
) -> dict[str, Any]:
    """The protocol of the module docstring; the JSON-able summary of ``episodes`` episodes."""
    if episodes <= 0:
        raise UsageError(f"--episodes must be positive, got {episodes}")
    if bins < 1:
        raise UsageError(f"--bins must be >= 1, got {bins}")
    wrapper = find_nonstationary(env)
    if by_hidden and (wrapper is None or not wrapper.hidden_names):
        raise UsageError("--by-hidden needs an env with a hidden parameter")
    log = HiddenLog()
    env.reset(seed=seed)
    results = evaluate(agent, env, episodes, hooks=[log])
    returns = [r for r, _ in results]
    summary: dict[str, Any] = {
        "episodes": episodes,
        "seed": seed,
        "return_mean": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "return_se": float(np.std(returns, ddof=1) / np.sqrt(episodes)) if episodes > 1 else None,
        "length_mean": float(np.mean([n for _, n in results])),
        "returns": returns,
        "lengths": [n for _, n in results],
    }
    if by_hidden:
        summary["by_hidden"] = returns_by_hidden(env, returns, log.episodes, bins)
    return summary


def eval_run(
    out: Path,
    episodes: int,
    seed: int | None = None,
    make: EnvFactory | None = None,
    *,
    by_hidden: bool = False,
    bins: int = 4,
    zero_action: bool = False,
) -> dict[str, Any]:
    """Deterministic episodes of the run in ``out``: its latest checkpoint, or the zero action."""
    if zero_action:
        result = eval_zero_action(load_run_config(out), episodes, seed, make, by_hidden=by_hidden, bins=bins)
        return {"run": str(out), **result}
    run, state = load_trained(out, make)
    if not isinstance(make, SingleEnv):
        run.env.close()  # the training env the run built; a fresh one is played
    configure_torch(run.cfg)
    head = {"run": str(out), "agent": run.cfg.agent, "env": run.cfg.env.id,
            "checkpoint_step": state["loop"]["step"]}
    return _play_on(run.make, lambda env: run.agent, head, run.cfg, episodes, seed, by_hidden, bins)


def eval_zero_action(
    cfg: RunConfig,
    episodes: int,
    seed: int | None = None,
    make: EnvFactory | None = None,
    *,
    by_hidden: bool = False,
    bins: int = 4,
) -> dict[str, Any]:
    """The zero action on the env of ``cfg`` (a run's config or a config file's)."""
    head = {"agent": ZeroActionAgent.name, "env": cfg.env.id}
    return _play_on(make or env_factory(cfg), ZeroActionAgent, head, cfg, episodes, seed, by_hidden, bins)


def _play_on(
    make: EnvFactory, agent_for: Callable[[gym.Env], Agent], head: dict[str, Any], cfg: RunConfig,
    episodes: int, seed: int | None, by_hidden: bool, bins: int,
) -> dict[str, Any]:
    """:func:`play` on a fresh env from ``make``, closed afterwards (unless it is the user's own)."""
    env = make()
    try:
        return {**head, **play(agent_for(env), env, episodes, eval_seed(cfg, seed), by_hidden, bins)}
    finally:
        if not isinstance(make, SingleEnv):
            env.close()
