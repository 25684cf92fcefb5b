"""Return of a trained run (or of the zero action) binned by the hidden parameter's value.

Does a policy do equally well whatever the hidden parameter is? For each run given, deterministic
episodes of its latest checkpoint on the run's own env (hidden process included) are played from
one seeded reset; each episode is filed under the mean value its first hidden parameter took, and
the mean return is printed per equal-width bin of that parameter's range. ``--zero`` plays the
zero action on the first run's env instead (on ``nsrl/Minitaur-v0``: the reference trot alone).

    .venv/bin/python scripts/return_by_hidden.py runs/minitaur/sac-s0 runs/minitaur/oracle-s0 --episodes 40
"""

from __future__ import annotations

import argparse
import itertools
import statistics
from pathlib import Path

import numpy as np

from nsrl.errors import UsageError
from nsrl.experiments.runner import EVAL_SEED_OFFSET, load_trained


class ZeroAction:
    """The do-nothing policy, with the agent interface :func:`play` uses."""

    def __init__(self, env) -> None:
        self.zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)

    def begin_episode(self, obs, info) -> None:
        pass

    def act(self, explore: bool) -> np.ndarray:
        return self.zero

    def observe(self, *args, **kwargs) -> None:
        pass


def play(env, agent, episodes: int) -> list[tuple[float, float]]:
    """``(mean value of the first hidden parameter, return)`` per deterministic episode."""
    out = []
    for _ in range(episodes):
        obs, info = env.reset()
        agent.begin_episode(obs, info)
        total, seen, done = 0.0, [], False
        while not done:
            action = agent.act(explore=False)
            obs, reward, terminated, truncated, info = env.step(action)
            agent.observe(action, float(reward), obs, terminated, truncated, info, learn=False)
            total, done = total + float(reward), terminated or truncated
            seen.append(float(np.asarray(info["hidden"]).reshape(-1)[0]))
        out.append((statistics.fmean(seen), total))
    return out


def table(label: str, results: list[tuple[float, float]], low: float, high: float, bins: int) -> str:
    edges = np.linspace(low, high, bins + 1)
    rows = [f"{label}: return {statistics.fmean(r for _, r in results):.1f} over {len(results)} episodes"]
    for lo, hi in itertools.pairwise(edges):
        got = [r for h, r in results if lo <= h < hi or (hi == high and h == hi)]
        mean = f"{statistics.fmean(got):7.1f}" if got else "      -"
        rows.append(f"  {lo:6.2f}-{hi:6.2f}: {mean}  ({len(got)} episodes)")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--bins", type=int, default=4)
    ap.add_argument("--seed", type=int, help="first reset's seed (default: the run's evaluation seed)")
    ap.add_argument("--zero", action="store_true", help="play the zero action on the first run's env")
    args = ap.parse_args()
    if args.episodes < 1 or args.bins < 1:
        ap.error(f"--episodes and --bins must be >= 1, got {args.episodes} and {args.bins}")
    if args.seed is not None and args.seed < 0:
        ap.error(f"--seed must be >= 0, got {args.seed}")
    try:
        loaded = [load_trained(run) for run in (args.runs[:1] if args.zero else args.runs)]
    except UsageError as e:
        ap.error(str(e))
    for path, (run, _) in zip(args.runs, loaded, strict=False):
        env = run.make()
        ns = env
        while not hasattr(ns, "hidden_names"):  # the NonStationary wrapper, under any others
            ns = ns.env
        name, low, high = ns.hidden_names[0], float(ns.hidden_low[0]), float(ns.hidden_high[0])
        env.reset(seed=run.cfg.train.seed + 2 * EVAL_SEED_OFFSET if args.seed is None else args.seed)
        agent = ZeroAction(env) if args.zero else run.agent
        label = f"zero action on {run.cfg.env.id}" if args.zero else f"{path} ({run.cfg.agent})"
        results = play(env, agent, args.episodes)
        print(table(f"{label}, by {name}", results, low, high, args.bins), flush=True)
        env.close()


if __name__ == "__main__":
    main()
