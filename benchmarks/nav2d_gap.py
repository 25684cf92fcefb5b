"""Does Nav2D's hidden current matter? A scripted check without RL.

Two copies of one hand-written controller drive ``nsrl/Nav2D-v0``: the *privileged* one is told
the true current (``info["hidden"]``, the value in force for the next step) and crabs so that its
ground velocity points where it wants to go; the *blind* one assumes still water. Everything else
(goal attraction, lidar repulsion, obstacle look-ahead, velocity control) is shared. A clear gap
under a fast-changing, unpredictable current (``dynamics="high", uncertainty="high"``) means an
agent that can infer the current has something to gain; at a fixed zero current both must tie.

    .venv/bin/python benchmarks/nav2d_gap.py --episodes 100
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import numpy as np

from nsrl.envs import make_env
from nsrl.envs.nav2d import AGENT_RADIUS, Nav2DEnv

SAFE_RANGE = 1.2  # m: lidar hits closer than this push the agent away
LOOKAHEAD = 3.0  # s: horizon of the closest-approach test against the nearest obstacles
MARGIN = 0.6  # m: clearance wanted beyond the two radii at closest approach
VEL_GAIN = 5.0  # 1/s: proportional gain of the through-water velocity loop


@dataclass
class Controller:
    """Goal pursuit with reactive and predictive obstacle avoidance.

    ``privileged`` decides whether the controller uses the true current or assumes zero; that is
    the only difference between the two arms of the comparison.
    """

    env: Nav2DEnv
    privileged: bool

    def act(self, obs: np.ndarray, current: np.ndarray) -> np.ndarray:
        e = self.env
        r, k = e.num_rays, e.num_nearest
        c_hat = np.asarray(current, dtype=np.float64) if self.privileged else np.zeros(2)
        goal_dir = obs[r + 1 : r + 3].astype(np.float64)
        v_water = obs[r + 3 : r + 5] * e.max_speed
        v_ground = v_water + c_hat  # what the controller believes it moves at over ground
        push = goal_dir.copy()
        rays = np.array(e._rays) / e.lidar_range
        dist = obs[:r] * e.lidar_range
        close = dist < SAFE_RANGE
        push -= (((SAFE_RANGE - dist[close]) / SAFE_RANGE) ** 2 * 3.0) @ rays[close]
        feats = obs[r + 5 : r + 5 + 5 * k].reshape(k, 5)
        for dx, dy, ux, uy, present in feats:
            if not present:
                continue
            p = np.array([dx, dy]) * e.arena_size
            w = np.array([ux, uy]) * e.max_speed - v_ground
            t = float(np.clip(-(p @ w) / max(w @ w, 1e-9), 0.0, LOOKAHEAD))
            miss = p + w * t
            safe = e.obstacle_radius + AGENT_RADIUS + MARGIN
            m = float(np.linalg.norm(miss))
            if m < safe:
                away = -miss / max(m, 1e-6)
                push += away * 2.0 * (safe - m) / safe / (1.0 + t)
        heading = push / max(float(np.linalg.norm(push)), 1e-9)
        target = crab(heading, c_hat, e.max_speed)
        a = (e.friction * target + VEL_GAIN * (target - v_water)) / e.thrust
        return a.astype(np.float32)


def crab(heading: np.ndarray, current: np.ndarray, vmax: float) -> np.ndarray:
    """Through-water velocity (|.| <= vmax) whose ground velocity runs along ``heading``, fastest."""
    c_par = float(current @ heading)
    c_perp2 = max(float(current @ current) - c_par**2, 0.0)
    s = c_par + math.sqrt(max(vmax**2 - c_perp2, 0.0))
    target = max(s, 0.0) * heading - current
    n = float(np.linalg.norm(target))
    return target * (vmax / n) if n > vmax else target


def evaluate(privileged: bool, episodes: int, seed: int, **kw: object) -> dict[str, float]:
    env = make_env("nsrl/Nav2D-v0", **kw)  # type: ignore[arg-type]
    ctrl = Controller(env.unwrapped, privileged)  # type: ignore[arg-type]
    rets, succ, coll, lens = [], [], [], []
    obs, info = env.reset(seed=seed)
    for _ in range(episodes):
        ret, n, done = 0.0, 0, False
        while not done:
            obs, rew, term, trunc, info = env.step(ctrl.act(obs, info["hidden"]))
            ret, n, done = ret + rew, n + 1, term or trunc
        rets.append(ret)
        succ.append(info["is_success"])
        coll.append(info["collision"] is not None)
        lens.append(n)
        obs, info = env.reset()
    return {"return": float(np.mean(rets)), "success": float(np.mean(succ)),
            "collision": float(np.mean(coll)), "length": float(np.mean(lens))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    settings = {
        "changing current (dynamics=high, uncertainty=high)": {"dynamics": "high", "uncertainty": "high"},
        "fixed current 0": {"task": [0.0, 0.0]},
    }
    print(f"{'setting':<52} {'controller':<11} {'return':>7} {'success':>8} {'collide':>8} {'length':>7}")
    for name, kw in settings.items():
        for privileged in (True, False):
            t0 = time.perf_counter()
            m = evaluate(privileged, args.episodes, args.seed, **kw)
            label = "privileged" if privileged else "blind"
            print(f"{name:<52} {label:<11} {m['return']:7.2f} {m['success']:8.0%} "
                  f"{m['collision']:8.0%} {m['length']:7.1f}  ({time.perf_counter() - t0:.1f}s)")


if __name__ == "__main__":
    main()
