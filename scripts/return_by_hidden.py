"""Return of a trained run (or of the zero action) binned by the hidden parameter's value.

Does a policy do equally well whatever the hidden parameter is? For each run given, deterministic
episodes of its latest checkpoint on the run's own env (hidden process included) are played from
one seeded reset; each episode is filed under the mean value its first hidden parameter took over
the steps it was played under, and the mean return is printed per equal-width bin of that
parameter's range. ``--zero`` plays the zero action on the run's env instead (on
``nsrl/Minitaur-v0``: the reference trot alone; the run needs no checkpoint for that).

    .venv/bin/python scripts/return_by_hidden.py runs/minitaur/sac-s0 runs/minitaur/oracle-s0 --episodes 40
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from nsrl.cli.args import OneLineParser
from nsrl.errors import UsageError
from nsrl.experiments.config import load_config
from nsrl.experiments.runner import EVAL_SEED_OFFSET, env_factory, evaluate, load_trained


class ZeroAction:
    """The do-nothing policy, with the agent interface :func:`play` uses."""

    def __init__(self, env: gym.Env) -> None:
        self.zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)

    def begin_episode(self, obs: Any, info: dict[str, Any]) -> None:
        pass

    def act(self, explore: bool) -> np.ndarray:
        return self.zero

    def observe(self, *args: Any, **kwargs: Any) -> None:
        pass


class HiddenRecorder(gym.Wrapper):
    """Keeps the first hidden parameter's values each step of the current episode ran under.

    The reset's ``info["hidden"]`` is the value the first step runs under, and each step's is the
    value for the next one, so the value reported after an episode's last step is left out.
    """

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.values = [first_hidden(info)]
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if not (terminated or truncated):
            self.values.append(first_hidden(info))
        return obs, reward, terminated, truncated, info


def first_hidden(info: dict[str, Any]) -> float:
    return float(np.asarray(info["hidden"], dtype=np.float64).reshape(-1)[0])


def play(env: gym.Env, agent: Any, episodes: int) -> list[tuple[float, float]]:
    """``(mean value of the first hidden parameter, return)`` per deterministic episode
    (:func:`nsrl.experiments.runner.evaluate`, one episode at a time)."""
    recorder = HiddenRecorder(env)
    out = []
    for _ in range(episodes):
        [(ret, _)] = evaluate(agent, recorder, 1)
        out.append((statistics.fmean(recorder.values), ret))
    return out


def bin_index(value: float, low: float, high: float, bins: int) -> int:
    """Which of ``bins`` equal-width bins of ``[low, high]`` holds ``value`` (ends clamp inward)."""
    return min(bins - 1, max(0, int((value - low) / (high - low) * bins)))


def table(label: str, results: list[tuple[float, float]], low: float, high: float, bins: int) -> str:
    per_bin: list[list[float]] = [[] for _ in range(bins)]
    for value, ret in results:
        per_bin[bin_index(value, low, high, bins)].append(ret)
    edges = np.linspace(low, high, bins + 1)
    rows = [f"{label}: return {statistics.fmean(r for _, r in results):.1f} over {len(results)} episodes"]
    for k, got in enumerate(per_bin):
        mean = f"{statistics.fmean(got):7.1f}" if got else "      -"
        rows.append(f"  {edges[k]:6.2f}-{edges[k + 1]:6.2f}: {mean}  ({len(got)} episodes)")
    return "\n".join(rows)


def hidden_bounds(env: gym.Env) -> tuple[str, float, float]:
    """Name and bounds of the first hidden parameter of the NonStationary wrapper under ``env``."""
    inner = env
    while not hasattr(inner, "hidden_names"):
        inner = inner.env
    return inner.hidden_names[0], float(inner.hidden_low[0]), float(inner.hidden_high[0])


def main() -> None:
    ap = OneLineParser(prog="return_by_hidden.py", description=__doc__)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--bins", type=int, default=4)
    ap.add_argument("--seed", type=int,
                    help="the first reset's seed (default: the one `nsrl eval` uses for the run)")
    ap.add_argument("--zero", action="store_true", help="play the zero action on the run's env (one run)")
    args = ap.parse_args()
    if args.episodes < 1 or args.bins < 1:
        ap.error(f"--episodes and --bins must be >= 1, got {args.episodes} and {args.bins}")
    if args.seed is not None and args.seed < 0:
        ap.error(f"--seed must be >= 0, got {args.seed}")
    if args.zero and len(args.runs) > 1:
        ap.error(f"--zero takes one run (its env is the one played), got {len(args.runs)}")
    try:
        if args.zero:
            if not (args.runs[0] / "config.toml").is_file():
                raise UsageError(f"{args.runs[0]} holds no run (no config.toml)")
            cfg = load_config(args.runs[0] / "config.toml")
            jobs = [(cfg, env_factory(cfg)(), None, None)]
        else:
            jobs = []
            for path in args.runs:
                run, state = load_trained(path)
                run.env.close()  # the training env Run builds; a fresh one is played below
                jobs.append((run.cfg, run.make(), run.agent, state["loop"]["step"]))
    except UsageError as e:
        ap.error(str(e))
    for path, (cfg, env, agent, step) in zip(args.runs, jobs, strict=True):
        name, low, high = hidden_bounds(env)
        seed = cfg.train.seed + 2 * EVAL_SEED_OFFSET if args.seed is None else args.seed
        env.reset(seed=seed)
        if agent is None:
            results = play(env, ZeroAction(env), args.episodes)
            label = f"zero action on {cfg.env.id} ({path}'s env, reset seed {seed})"
        else:
            results = play(env, agent, args.episodes)
            label = f"{path} ({cfg.agent}, checkpoint at step {step}, reset seed {seed})"
        print(table(f"{label}, by {name}", results, low, high, args.bins), flush=True)
        env.close()


if __name__ == "__main__":
    main()
