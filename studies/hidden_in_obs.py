"""How much of an env's hidden parameter can be read off its observations? A linear probe.

If a plain policy can read the hidden parameter from what it observes, the ``oracle`` (which is
told it) has little edge over ``sac``. This fits a least-squares probe from the observation
(its entries, their squares and, where the env has a gait clock, their products with the clock's
sin and cos) to each hidden parameter, on episodes with the parameter drawn uniformly and held
(``dynamics=0, reset_each_episode``), under small random actions (Gaussian, ``--action-std``),
and scores R^2 on held-out episodes: per step, and with the prediction averaged over a window of
``--window`` steps (what a policy with memory could integrate).

``--probe mlp`` fits a 2x128 ReLU network (the size of the Minitaur config's SAC layers) to the
standardised observation instead, by Adam on the fit episodes: closer to what a plain SAC policy
can pick up from one observation where the relation is far from quadratic. Neither bounds the
other (on little data the network can score below the linear probe), so both are worth running.
``--env-kwarg KEY=VALUE`` passes base env keywords (e.g. stiffer Minitaur motors: ``kp=30``).

    OMP_NUM_THREADS=1 .venv/bin/python studies/hidden_in_obs.py --env nsrl/Minitaur-v0
    OMP_NUM_THREADS=1 .venv/bin/python studies/hidden_in_obs.py --probe mlp --episodes 60
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

from nsrl.cli.args import key_values
from nsrl.envs import make_env
from nsrl.envs.minitaur import MinitaurEnv
from nsrl.errors import OneLineParser, UsageError, run_script
from nsrl.nn import mlp
from nsrl.rollout import Rollout, ZeroActionAgent


class GaussianActions(ZeroActionAgent):
    """Small random actions: ``N(0, std)`` per dimension, clipped to the action bounds."""

    name = "gaussian-actions"

    def __init__(self, env: gym.Env, std: float, seed: int) -> None:
        super().__init__(env)
        self.space, self.std = env.action_space, std
        self.rng = np.random.default_rng(seed)

    def act(self, explore: bool = True) -> np.ndarray:
        a = self.rng.normal(0.0, self.std, self.space.shape)
        return np.clip(a, self.space.low, self.space.high).astype(self.space.dtype)


def features(obs: np.ndarray, clock: bool) -> np.ndarray:
    parts = [obs, obs**2]
    if clock:  # Minitaur: the last two entries are sin and cos of the gait clock
        parts += [obs[:, :-2] * obs[:, -2:-1], obs[:, :-2] * obs[:, -1:]]
    return np.hstack([*parts, np.ones((len(obs), 1))])


def linear_probe(x: np.ndarray, y: np.ndarray, fit: np.ndarray, clock: bool) -> np.ndarray:
    """Least squares on :func:`features`, fitted where ``fit``; predictions where not."""
    f = features(x, clock)
    w = np.linalg.lstsq(f[fit], y[fit], rcond=None)[0]
    return f[~fit] @ w


def mlp_probe(x: np.ndarray, y: np.ndarray, fit: np.ndarray, seed: int, iters: int = 3000) -> np.ndarray:
    """A 2x128 ReLU network on the standardised observation, fitted where ``fit``."""
    torch.manual_seed(seed)
    mu, sd = x[fit].mean(0), x[fit].std(0)
    sd = np.where(sd > 1e-8, sd, 1.0)  # an entry constant over the fit rows is only centred
    y_mu, y_sd = y[fit].mean(0), y[fit].std(0) + 1e-6
    xs = torch.as_tensor((x - mu) / sd, dtype=torch.float32)
    ys = torch.as_tensor((y - y_mu) / y_sd, dtype=torch.float32)
    x_fit, y_fit = xs[torch.as_tensor(fit)], ys[torch.as_tensor(fit)]
    net = mlp(x.shape[1], y.shape[1], [128, 128])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(iters):
        idx = torch.randint(0, len(x_fit), (256,))
        loss = ((net(x_fit[idx]) - y_fit[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return net(xs[torch.as_tensor(~fit)]).numpy() * y_sd + y_mu


def r2(pred: np.ndarray, y: np.ndarray) -> float:
    return float(1 - ((pred - y) ** 2).sum() / ((y - y.mean()) ** 2).sum())


def main() -> None:
    ap = OneLineParser(prog="hidden_in_obs.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="nsrl/Minitaur-v0")
    ap.add_argument("--episodes", type=int, default=24, help="three quarters fit, one quarter scores")
    ap.add_argument("--action-std", type=float, default=0.2)
    ap.add_argument("--window", type=int, default=25)
    ap.add_argument("--skip", type=int, default=25, help="first steps of each episode left out")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--probe", choices=("linear", "mlp"), default="linear")
    ap.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE",
                    help="a base env keyword, repeatable")
    args = ap.parse_args()
    if args.episodes < 4 or args.window < 1 or args.skip < 0 or args.action_std < 0 or args.seed < 0:
        ap.error("need --episodes >= 4, --window >= 1, --skip >= 0, --action-std >= 0 and --seed >= 0")
    if not args.env.startswith("nsrl/"):
        ap.error(f"--env must be an nsrl env (see `nsrl envs`), got {args.env!r}")
    torch.set_num_threads(1)
    try:
        kwargs = key_values(args.env_kwarg, "--env-kwarg")
        env = make_env(args.env, dynamics=0.0, reset_each_episode=True, env_kwargs=kwargs)
    except (UsageError, TypeError) as e:
        ap.error(str(e))
    clock = isinstance(env.unwrapped, MinitaurEnv)
    obs_list, hidden, episode = [], [], []
    roll = Rollout(GaussianActions(env, args.action_std, args.seed), env, explore=True, learn=False)
    roll.reset(seed=args.seed)
    for e in range(args.episodes):
        while True:
            t = roll.step()
            if t.done:
                break
            if roll.episode_length > args.skip:
                obs_list.append(t.next_obs)
                hidden.append(t.next_info["hidden"])
                episode.append(e)
        roll.reset()
    env.close()
    x, y, ep = np.array(obs_list, dtype=np.float64), np.array(hidden, dtype=np.float64), np.array(episode)
    fit = ep < args.episodes * 3 // 4
    if not fit.any() or fit.all():
        ap.error(f"no steps left to {'fit' if not fit.any() else 'score'} after --skip {args.skip};"
                 " lower --skip or raise --episodes")
    pred = linear_probe(x, y, fit, clock) if args.probe == "linear" else mlp_probe(x, y, fit, args.seed)
    truth, ep_test = y[~fit], ep[~fit]
    extra = "".join(f" {kv}" for kv in args.env_kwarg)
    print(f"{args.env}{extra}, {args.probe} probe: {fit.sum()} fit steps, {(~fit).sum()} scored steps"
          f" ({args.episodes} episodes)")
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
    run_script("hidden_in_obs.py", main)
