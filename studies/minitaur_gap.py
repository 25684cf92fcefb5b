"""Does Minitaur's hidden base mass matter? A scripted check, without RL.

One family of hand-written controllers drives ``nsrl/Minitaur-v0``: open-loop trots on the gait
clock. Per leg, with ``phi`` the leg's phase: swing ``A sin(phi)`` (rad), and an extension offset
of ``E max(0, cos phi)`` in the stance half-cycle minus ``(0.4 + L) max(0, -cos phi)`` in the
swing half (a stepping lift of 0.4 rad plus ``L``). That is the env's reference gait with
``reference_swing=A, reference_stance=E, reference_lift=0.4+L``, so each member is run exactly as
the env's reference under a zero action (the env's default reference is the member ``(0.3, 0.15,
0.1)``, the best one found for the middle mass on a finer grid, and ``(0.35, 0.15, 0.1)`` was
the soft legs' one, ``--env-kwarg kp=3 --env-kwarg kd=0.03``). Why this family: the stride a
given swing reaches and how much the base bounces depend on the load, and the stance extension
and lift trade sag against toe clearance, so the best ``(A, E, L)`` moves with the mass, and a
miss costs in both directions (overshooting or bouncing a light base, stalling a heavy one).

``(A, E, L)`` is tuned by grid search on tuning seeds, separately per mass on a grid of masses
across the range. Then, on other seeds:

- *privileged*: at every step uses the setting tuned for the mass nearest the true one
  (``info["hidden"]``, the value in force for the next step);
- *blind*: the single setting with the best mean return over all tuning masses (the best this
  family can do without knowing the mass);
- *mid-tuned*: the setting tuned for the middle of the range.

They are compared where the mass is a fixed task drawn uniformly per episode; where it drifts
within episodes (``dynamics="high", uncertainty="low"``, the paper's setting); where it
jumps to an independent value every ~100 steps (``dynamics="low", uncertainty="high"``); and at
one fixed mid-range mass, where privileged and mid-tuned are the same controller. (The hidden
process keeps the mass near the middle of its range, within +-1 quarter-range 68% of the time, so
the changing scenes spend less time at the extremes than the uniform draws do.)

Run (about 11 minutes on one core of a busy 2-core machine):

    OMP_NUM_THREADS=1 .venv/bin/python studies/minitaur_gap.py
"""

from __future__ import annotations

import argparse
import itertools
import time
from typing import Any

import numpy as np
from scripted import Scripted, lifelong_means

from nsrl.cli.args import key_values
from nsrl.envs import make_env
from nsrl.envs.minitaur import MinitaurEnv
from nsrl.errors import OneLineParser, UsageError, run_script
from nsrl.rollout import Rollout, Transition

AMPLITUDES = (0.2, 0.3, 0.4, 0.5)  # A, rad of swing
STANCE_EXTENSIONS = (0.0, 0.25, 0.5)  # E, rad added to a leg's extension in stance
LIFTS = (0.0, 0.25)  # L, rad taken off a leg's extension in swing
TUNE_MASSES = 5  # masses (kg) on an even grid over the range, each with its own tuned setting
TUNE_SEEDS = (100, 101)
STEPPING_LIFT = 0.4  # rad, the lift of every member in its swing half before L
Setting = tuple[float, float, float]


def trot(setting: Setting, env: MinitaurEnv) -> np.ndarray:
    """The open-loop trot ``setting``: the env's own reference gait set to it, and a zero action."""
    amplitude, stance, lift = setting
    env.reference_swing, env.reference_stance, env.reference_lift = amplitude, stance, STEPPING_LIFT + lift
    return np.zeros(8, dtype=np.float32)


def episode_return(env: MinitaurEnv, setting: Setting, seed: int) -> float:
    """One episode of the trot ``setting`` on the bare env (a fixed mass), from ``reset(seed)``."""
    roll = Rollout(Scripted(env, lambda obs, hidden: trot(setting, env)), env, explore=False, learn=False)
    return roll.episode(seed)[0]


SETTINGS: list[Setting] = list(itertools.product(AMPLITUDES, STANCE_EXTENSIONS, LIFTS))
#: The finer grid of ``--tune-mass`` (the env's default reference came from it at 4.5 kg).
FINE_SETTINGS: list[Setting] = list(itertools.product((0.2, 0.25, 0.3, 0.35, 0.4, 0.45),
                                                      (0.0, 0.15, 0.25, 0.35, 0.5), (0.0, 0.1, 0.25)))


ENV_KWARGS: dict[str, Any] = {}  # --env-kwarg: the same for every env this script builds


def fine_tune(mass: float, top: int = 10) -> None:
    """Print the ``top`` settings of the finer grid at one mass (mean over the tuning seeds)."""
    env = MinitaurEnv(**ENV_KWARGS)
    env.set_hidden("base_mass", mass)
    scored = sorted(((float(np.mean([episode_return(env, s, seed) for seed in TUNE_SEEDS])), s)
                     for s in FINE_SETTINGS), reverse=True)
    env.close()
    print(f"base_mass {mass:g} kg, {len(FINE_SETTINGS)} settings x seeds {TUNE_SEEDS}; best (A, E, L):")
    for ret, setting in scored[:top]:
        print(f"  {setting}: return {ret:6.1f}")


def tune(masses: np.ndarray) -> np.ndarray:
    """Mean return of every setting at every tuning mass, shape (masses, settings)."""
    env = MinitaurEnv(**ENV_KWARGS)
    table = np.zeros((len(masses), len(SETTINGS)))
    for i, m in enumerate(masses):
        env.set_hidden("base_mass", float(m))
        for j, s in enumerate(SETTINGS):
            table[i, j] = np.mean([episode_return(env, s, seed) for seed in TUNE_SEEDS])
    env.close()
    return table


def evaluate(choose: Any, episodes: int, seed: int, **make_kw: Any) -> dict[str, float]:
    """Mean return, length, speed and falls of ``choose(mass) -> (A, E, L)`` over lifelong episodes."""
    env = make_env("nsrl/Minitaur-v0", env_kwargs=ENV_KWARGS, **make_kw)
    base: MinitaurEnv = env.unwrapped  # type: ignore[assignment]

    def outcome(t: Transition, ret: float, n: int) -> dict[str, float]:
        return {"return": ret, "length": float(n), "speed": t.next_info["x"] / (n * base.control_dt),
                "fell": float(t.terminated)}

    result = lifelong_means(env, lambda obs, hidden: trot(choose(hidden[0]), base), episodes, seed, outcome)
    env.close()
    return result

def main() -> None:
    ap = OneLineParser(prog="minitaur_gap.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tune-mass", type=float, metavar="KG",
                    help="only search the finer grid at this mass and print the best settings")
    ap.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE",
                    help="a MinitaurEnv keyword for every env built here (e.g. kp=30), repeatable")
    ap.add_argument("--first-scene", action="store_true",
                    help="evaluate only the first scene (the mass drawn per episode)")
    args = ap.parse_args()
    try:
        ENV_KWARGS.update(key_values(args.env_kwarg, "--env-kwarg"))
        MinitaurEnv(**ENV_KWARGS).close()
    except (UsageError, TypeError) as e:
        ap.error(str(e))
    owned = sorted(k for k in ENV_KWARGS if k.startswith("reference_"))
    if owned:
        ap.error(f"--env-kwarg {owned[0]}: the trots set the reference themselves; leave it out")
    if args.episodes < 1 or args.seed < 0:
        ap.error(f"need --episodes >= 1 and --seed >= 0, got {args.episodes} and {args.seed}")
    if args.first_scene and args.tune_mass is not None:
        ap.error("--first-scene is for the full comparison; --tune-mass only searches the grid")
    low, high = MinitaurEnv.HIDDEN_PARAMS["base_mass"]
    if args.tune_mass is not None:
        if not low <= args.tune_mass <= high:
            ap.error(f"--tune-mass must be in [{low:g}, {high:g}] kg, got {args.tune_mass:g}")
        fine_tune(args.tune_mass)
        return
    masses = np.linspace(low, high, TUNE_MASSES)
    t0 = time.perf_counter()
    table = tune(masses)
    print(f"tuning: {len(masses)} masses x {len(SETTINGS)} settings x {len(TUNE_SEEDS)} seeds"
          f" ({time.perf_counter() - t0:.0f} s)")
    for m, row in zip(masses, table, strict=True):
        best = SETTINGS[int(np.argmax(row))]
        print(f"  base_mass {m:4.1f} kg: best (A, E, L) = {best}, return {row.max():6.1f}")
    blind = SETTINGS[int(np.argmax(table.mean(axis=0)))]
    mid = SETTINGS[int(np.argmax(table[len(masses) // 2]))]
    print(f"  blind setting {blind}; mid-tuned {mid}")

    def privileged(mass: float) -> Setting:
        return SETTINGS[int(np.argmax(table[int(np.argmin(np.abs(masses - mass)))]))]

    controllers = {"privileged": privileged, "blind": lambda m: blind, "mid-tuned": lambda m: mid}
    scenes: dict[str, dict[str, Any]] = {
        "fixed mass per episode, uniform draw": {"dynamics": 0.0, "reset_each_episode": True},
        "changing mass (dynamics=high, uncertainty=low)": {"dynamics": "high", "uncertainty": "low"},
        "jumping mass (dynamics=low, uncertainty=high)": {"dynamics": "low", "uncertainty": "high"},
        f"fixed mid mass {(low + high) / 2:g} kg": {"task": [(low + high) / 2]},
    }
    print(f"{'setting':<48} {'controller':<11} {'return':>7} {'speed':>6} {'falls':>6} {'length':>7}")
    for name, kw in list(scenes.items())[: 1 if args.first_scene else None]:
        for label, choose in controllers.items():
            t0 = time.perf_counter()
            m = evaluate(choose, args.episodes, args.seed, **kw)
            print(f"{name:<48} {label:<11} {m['return']:7.1f} {m['speed']:6.2f} {m['fell']:6.0%}"
                  f" {m['length']:7.1f}  ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    run_script("minitaur_gap.py", main)
