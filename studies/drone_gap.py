"""Does DroneWind's hidden wind matter? A scripted check, without RL.

One hand-written planner flies ``nsrl/DroneWind-v0`` twice. At every step it tries 53 commands
(full and half thrust along 26 directions, and hover), rolls the drone's dynamics forward
``LOOKAHEAD`` seconds (thrust lag and drag as the env integrates them), and picks the command
whose predicted track comes closest to the goal while keeping ``MARGIN`` clear of the lidar returns
and of the room's floor, ceiling and walls. The *privileged* copy rolls out with the true wind
(``info["hidden"]``, the value in force for the next step); the *blind* copy assumes still air.
Nothing else differs: both read the same observation and the same controller state.

A clear gap under a fast-changing, unpredictable wind (``dynamics="high", uncertainty="high"``:
a fresh independent wind every ~10 steps) says an agent that can infer the wind has much to gain;
at a fixed zero wind the two copies act identically and must tie.

``--velocity ground`` runs the env variant that observes ground velocity instead of airspeed: there
a velocity feedback absorbs most of the wind and the gap shrinks (docs/envs/drone.md).

Run (about 2 minutes per velocity mode on one core):

    .venv/bin/python studies/drone_gap.py [--velocity air|ground]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
from scripted import GRID, goal_outcome, lifelong_means

from nsrl.envs import make_env
from nsrl.envs.drone import DRONE_RADIUS, DroneWindEnv

LOOKAHEAD = 1.5  # s of look-ahead
MARGIN = 0.4  # m of clearance wanted beyond contact along the predicted track
CLEARANCE_WEIGHT = 20.0  # cost per metre of missing clearance, against metres of goal distance
TIME_WEIGHT = 0.5  # m per second: prefer reaching the goal sooner among equally close tracks


def _candidates() -> np.ndarray:
    """Full-thrust commands along 26 directions (cube faces, edges, corners), half thrust, hover."""
    grid = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)], float)
    unit = grid[np.any(grid != 0, axis=1)]
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    return np.concatenate([unit, 0.5 * unit, np.zeros((1, 3))])


class Pilot:
    """Sampling model-predictive control on the drone's dynamics with a believed wind."""

    def __init__(self, env: DroneWindEnv, privileged: bool, names: tuple[str, ...]) -> None:
        self.env, self.privileged = env, privileged
        self.axes = [("wind_x", "wind_y", "wind_z").index(n) for n in names]
        self.actions = _candidates()
        self.horizon = max(round(LOOKAHEAD / env.dt), 1)

    def act(self, obs: np.ndarray, hidden: np.ndarray) -> np.ndarray:
        e, n = self.env, len(self.env.rays)
        wind = np.zeros(3)
        if self.privileged:
            wind[self.axes] = hidden
        vel = obs[n + 3 : n + 6].astype(np.float64) * e.top_speed
        if e.velocity == "air":  # over ground the drone moves at its airspeed plus the wind it believes
            vel = vel + wind
        goal = obs[n + 10 : n + 13] * e.arena_size  # relative to the drone
        track = self._rollout(vel, wind)  # (horizon, n_actions, 3), relative to the drone
        reach = np.linalg.norm(track - goal, axis=-1) + TIME_WEIGHT * e.dt * np.arange(self.horizon)[:, None]
        clearance = self._clearance(obs, track).min(axis=0)
        cost = reach.min(axis=0) + CLEARANCE_WEIGHT * np.maximum(MARGIN - clearance, 0.0)
        return self.actions[int(np.argmin(cost))].astype(np.float32)

    def _rollout(self, vel: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """Positions under constant commands, integrated as the env does (thrust lag, exact drag)."""
        e = self.env
        thrust = np.broadcast_to(e.thrust, self.actions.shape)  # controller state (the attitude shows it)
        v, x = np.broadcast_to(vel, self.actions.shape), np.zeros(self.actions.shape)
        track = np.empty((self.horizon, *self.actions.shape))
        for t in range(self.horizon):
            thrust = thrust + e._lag * (e.max_accel * self.actions - thrust)
            x, v = e._fly(x, v, thrust, wind)
            track[t] = x
        return track

    def _clearance(self, obs: np.ndarray, track: np.ndarray) -> np.ndarray:
        """Gap to the nearest lidar return or room boundary along each track, (horizon, n_actions)."""
        e, n = self.env, len(self.env.rays)
        pos = e.pos  # the observation gives it (normalised); read unrounded here
        world = track + pos
        s, h = e.arena_size, e.ceiling
        gap = np.minimum.reduce([world[..., 0], s - world[..., 0], world[..., 1], s - world[..., 1],
                                 world[..., 2], h - world[..., 2]]) - DRONE_RADIUS
        hit = obs[:n] < 1.0
        if hit.any():
            points = obs[:n][hit, None] * e.rays[hit]
            d = np.linalg.norm(track[:, :, None] - points[None, None], axis=-1)
            gap = np.minimum(gap, d.min(axis=-1) - DRONE_RADIUS)
        return gap


def evaluate(privileged: bool, episodes: int, seed: int, **make_kw: Any) -> dict[str, float]:
    """Mean return, success, collision rate and length over ``episodes`` lifelong episodes."""
    env = make_env("nsrl/DroneWind-v0", **make_kw)
    pilot = Pilot(env.unwrapped, privileged, env.hidden_names)  # type: ignore[arg-type]
    result = lifelong_means(env, pilot.act, episodes, seed, goal_outcome)
    env.close()
    return result

SETTINGS: dict[str, dict[str, Any]] = {
    "changing wind (dynamics=high, uncertainty=high)": {"dynamics": "high", "uncertainty": "high"},
    "slowly changing wind (dynamics=low, uncertainty=mid)": {"dynamics": "low", "uncertainty": "mid"},
    "fixed wind 0": {"task": [0.0, 0.0]},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", action="store_true", help="Fig. 8's six (dynamics, uncertainty) cells")
    ap.add_argument("--velocity", choices=("air", "ground"), default="air",
                    help="the env's observed velocity (DroneWindEnv(velocity=...))")
    args = ap.parse_args()
    print(f"{'setting':<54} {'pilot':<11} {'return':>7} {'success':>8} {'collide':>8} {'length':>7}")
    for name, kw in (GRID if args.grid else SETTINGS).items():
        for privileged in (True, False):
            t0 = time.perf_counter()
            m = evaluate(privileged, args.episodes, args.seed, env_kwargs={"velocity": args.velocity}, **kw)
            print(f"{name:<54} {'privileged' if privileged else 'blind':<11} {m['return']:7.2f} "
                  f"{m['success']:8.0%} {m['collision']:8.0%} {m['length']:7.1f}"
                  f"  ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
