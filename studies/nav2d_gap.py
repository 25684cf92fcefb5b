"""Does Nav2D's hidden current matter? A scripted check, without RL.

One hand-written planner drives ``nsrl/Nav2D-v0`` twice. At every step it tries each of 16
full-thrust directions (and coasting), rolls the agent's dynamics forward ``HORIZON`` steps, and
picks the action whose predicted ground track comes closest to the goal while keeping ``MARGIN``
clear of the nearest obstacles (extrapolated at their observed velocities) and of the lidar hits
(walls included). The *privileged* copy rolls out with the true current (``info["hidden"]``, the
value in force for the next step); the *blind* copy assumes still water, so it takes its log
(velocity through the water) for its ground velocity. Nothing else differs.

A clear gap under a fast-changing, unpredictable current (``dynamics="high", uncertainty="high"``:
a fresh independent current every ~10 steps) says an agent that can infer the current has much to
gain; at a fixed zero current the two copies act identically and must tie.

Why a planner: a purely reactive controller (goal attraction plus lidar repulsion, crabbing
against the known current) gains much less from the current, because feedback on positions
absorbs a zero-mean current that changes every second. The current pays off for an agent that
*anticipates* its ground track; a larger blind margin does not close the gap (docs/envs/nav2d.md
has the numbers).

Run (about 80 s on one core; 300 episodes per arm keep the seed-to-seed spread to a few points):

    .venv/bin/python studies/nav2d_gap.py
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np
from scripted import GRID, goal_outcome, lifelong_means

from nsrl.envs import make_env
from nsrl.envs.nav2d import AGENT_RADIUS, Nav2DEnv

HORIZON = 20  # steps (2 s) of look-ahead
MARGIN = 0.3  # m of clearance wanted beyond contact along the predicted track
CLEARANCE_WEIGHT = 20.0  # cost per metre of missing clearance, against metres of goal distance
TIME_WEIGHT = 0.02  # m per step: prefer reaching the goal sooner among equally close tracks


class Planner:
    """Sampling model-predictive control on the agent's dynamics with a believed current."""

    def __init__(self, env: Nav2DEnv, privileged: bool, n_dirs: int = 16) -> None:
        self.env, self.privileged = env, privileged
        ang = np.linspace(0.0, 2 * math.pi, n_dirs, endpoint=False)
        self.actions = np.concatenate([np.stack([np.cos(ang), np.sin(ang)], axis=1), np.zeros((1, 2))])
        self.rays = np.array(env.rays)
        self.friction = env.nominal_friction()  # friction is not hidden here: both copies know it

    def act(self, obs: np.ndarray, current: np.ndarray) -> np.ndarray:
        e, r = self.env, self.env.num_rays
        c = np.asarray(current, dtype=np.float64) if self.privileged else np.zeros(2)
        goal = obs[r + 1 : r + 3] * obs[r] * e.arena_size * math.sqrt(2)  # relative to the agent
        track = self._rollout(obs[r + 3 : r + 5] * e.max_speed + c, c)  # (HORIZON, n_actions, 2)
        reach = np.linalg.norm(track - goal, axis=-1) + TIME_WEIGHT * np.arange(HORIZON)[:, None]
        clearance = self._clearance(obs, track).min(axis=0)
        cost = reach.min(axis=0) + CLEARANCE_WEIGHT * np.maximum(MARGIN - clearance, 0.0)
        return self.actions[int(np.argmin(cost))].astype(np.float32)

    def _rollout(self, v: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Positions relative to now under constant actions, integrated as Box2D does."""
        e = self.env
        acc, v = e.thrust * self.actions, np.broadcast_to(v, self.actions.shape)
        x, track = np.zeros_like(acc), np.empty((HORIZON, *acc.shape))
        for t in range(HORIZON):
            v = v + e.dt * (acc - self.friction * (v - c))
            x = x + e.dt * v
            track[t] = x
        return track

    def _clearance(self, obs: np.ndarray, track: np.ndarray) -> np.ndarray:
        """Gap to the nearest hazard at each step of each track, shape (HORIZON, n_actions)."""
        e, r, k = self.env, self.env.num_rays, self.env.num_nearest
        feats = obs[r + 5 : r + 5 + 5 * k].reshape(k, 5)
        feats = feats[feats[:, 4] > 0]
        times = e.dt * (np.arange(HORIZON) + 1.0)
        start, vel = feats[:, :2] * e.arena_size, feats[:, 2:4] * e.max_speed
        moving = start[None] + vel[None] * times[:, None, None]  # (HORIZON, n, 2)
        gap = np.full(track.shape[:2], np.inf)
        if len(feats):
            d = np.linalg.norm(track[:, :, None] - moving[:, None], axis=-1)
            gap = np.minimum(gap, d.min(axis=-1) - e.obstacle_radius - AGENT_RADIUS)
        hit = obs[:r] < 1.0
        if hit.any():  # lidar returns: walls, and obstacles beyond the nearest few
            points = obs[:r][hit, None] * self.rays[hit]
            d = np.linalg.norm(track[:, :, None] - points[None, None], axis=-1)
            gap = np.minimum(gap, d.min(axis=-1) - AGENT_RADIUS)
        return gap


def evaluate(privileged: bool, episodes: int, seed: int, **make_kw: Any) -> dict[str, float]:
    """Mean return, success, collision rate and length over ``episodes`` lifelong episodes."""
    env = make_env("nsrl/Nav2D-v0", **make_kw)
    planner = Planner(env.unwrapped, privileged)  # type: ignore[arg-type]
    result = lifelong_means(env, planner.act, episodes, seed, goal_outcome)
    env.close()
    return result

SETTINGS: dict[str, dict[str, Any]] = {
    "changing current (dynamics=high, uncertainty=high)": {"dynamics": "high", "uncertainty": "high"},
    "fixed current 0": {"task": [0.0, 0.0]},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", action="store_true", help="Fig. 4's six (dynamics, uncertainty) cells")
    args = ap.parse_args()
    print(f"{'setting':<52} {'planner':<11} {'return':>7} {'success':>8} {'collide':>8} {'length':>7}")
    for name, kw in (GRID if args.grid else SETTINGS).items():
        for privileged in (True, False):
            t0 = time.perf_counter()
            m = evaluate(privileged, args.episodes, args.seed, **kw)
            print(f"{name:<52} {'privileged' if privileged else 'blind':<11} {m['return']:7.2f} "
                  f"{m['success']:8.0%} {m['collision']:8.0%} {m['length']:7.1f}"
                  f"  ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
