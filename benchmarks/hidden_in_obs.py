"""How much of an env's hidden parameter can be read off its observations? A linear probe.

If a plain policy can read the hidden parameter from what it observes, the ``oracle`` (which is
told it) has little edge over ``sac``. This fits a least-squares probe from the observation
(its entries, their squares and, where the env has a gait clock, their products with the clock's
sin and cos) to each hidden parameter, on episodes with the parameter drawn uniformly and held
(``dynamics=0, reset_each_episode``), under small random actions (Gaussian, ``--action-std``),
and scores R^2 on held-out episodes: per step, and with the prediction averaged over a window of
``--window`` steps (what a policy with memory could integrate).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/hidden_in_obs.py --env nsrl/Minitaur-v0
"""

from __future__ import annotations

import argparse

import numpy as np

from nsrl.envs import make_env
from nsrl.envs.minitaur import MinitaurEnv


def features(obs: np.ndarray, clock: bool) -> np.ndarray:
    parts = [obs, obs**2]
    if clock:  # Minitaur: the last two entries are sin and cos of the gait clock
        parts += [obs[:, :-2] * obs[:, -2:-1], obs[:, :-2] * obs[:, -1:]]
    return np.hstack([*parts, np.ones((len(obs), 1))])


def r2(pred: np.ndarray, y: np.ndarray) -> float:
    return float(1 - ((pred - y) ** 2).sum() / ((y - y.mean()) ** 2).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="nsrl/Minitaur-v0")
    ap.add_argument("--episodes", type=int, default=24, help="three quarters fit, one quarter scores")
    ap.add_argument("--action-std", type=float, default=0.2)
    ap.add_argument("--window", type=int, default=25)
    ap.add_argument("--skip", type=int, default=25, help="first steps of each episode left out")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.episodes < 4 or args.window < 1 or args.skip < 0 or args.action_std < 0:
        ap.error("need --episodes >= 4, --window >= 1, --skip >= 0 and --action-std >= 0")
    env = make_env(args.env, dynamics=0.0, reset_each_episode=True)
    clock = isinstance(env.unwrapped, MinitaurEnv)
    rng = np.random.default_rng(args.seed)
    obs_list, hidden, episode = [], [], []
    env.reset(seed=args.seed)
    for e in range(args.episodes):
        n, done = 0, False
        while not done:
            a = np.clip(rng.normal(0.0, args.action_std, env.action_space.shape), env.action_space.low,
                        env.action_space.high).astype(env.action_space.dtype)
            obs, _, terminated, truncated, info = env.step(a)
            done, n = terminated or truncated, n + 1
            if n > args.skip and not done:
                obs_list.append(obs)
                hidden.append(info["hidden"])
                episode.append(e)
        env.reset()
    env.close()
    x, y, ep = features(np.array(obs_list, dtype=np.float64), clock), np.array(hidden), np.array(episode)
    fit = ep < args.episodes * 3 // 4
    w = np.linalg.lstsq(x[fit], y[fit], rcond=None)[0]
    pred, truth, ep_test = x[~fit] @ w, y[~fit], ep[~fit]
    print(f"{args.env}: {fit.sum()} fit steps, {(~fit).sum()} scored steps ({args.episodes} episodes)")
    for j, name in enumerate(env.hidden_names):
        windowed_pred, windowed_truth = [], []
        for e in np.unique(ep_test):  # windows within one episode only
            p, t = pred[ep_test == e, j], truth[ep_test == e, j]
            if len(p) >= args.window:
                kernel = np.ones(args.window) / args.window
                windowed_pred.append(np.convolve(p, kernel, "valid"))
                windowed_truth.append(t[args.window - 1:])
        windowed = (r2(np.concatenate(windowed_pred), np.concatenate(windowed_truth))
                    if windowed_pred else float("nan"))
        print(f"  {name}: R^2 per step {r2(pred[:, j], truth[:, j]):.3f},"
              f" averaged over {args.window} steps {windowed:.3f}")


if __name__ == "__main__":
    main()
