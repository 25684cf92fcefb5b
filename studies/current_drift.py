"""How far does Nav2D's hidden current move the agent, per step and over a stretch? (issue 26)

Issue 26 asks, for a cell where the ``oracle`` does not clearly beat ``sac``, how far the current
moves the agent per step at low dynamics. This runs the env's own hidden process (the wrapper's
``HiddenProcess`` and its generator, seeded as a run seeds it; no training, no physics) in each cell
of Fig. 4 and prints, per cell:

- the mean speed of the current ``|c|`` (m/s) and the share of steps where it is faster than the
  agent's top speed through the water (``max_speed``): then no thrust holds the agent in place;
- the distance the current carries the agent in one step, ``|c| dt``;
- how long a value lasts (the mean number of steps between changes);
- the drift over ``k`` steps, ``|sum of c dt|`` (root mean square over windows), for an agent that
  does not correct for it: what a memoryless policy, which sees only its speed through the water,
  has to absorb by feedback.

    python studies/current_drift.py --steps 200000
"""

from __future__ import annotations

import argparse

import numpy as np

from nsrl.envs import make_env
from nsrl.errors import OneLineParser, run_script

ENV = "nsrl/Nav2D-v0"
CELLS = [(d, u) for d in ("low", "high") for u in ("low", "mid", "high")]


def process_of(env):
    """The wrapper that owns the hidden process (``NonStationary``)."""
    e = env
    while not hasattr(e, "process"):
        e = e.env
    return e


def trajectory(env_id: str, dynamics: str, uncertainty: str, steps: int, seed: int
               ) -> tuple[np.ndarray, float, float]:
    """``steps`` values of the hidden vector as a run at ``seed`` lives through them, the env's
    ``dt`` and its agent's top speed."""
    env = make_env(env_id, dynamics=dynamics, uncertainty=uncertainty)
    env.reset(seed=seed)
    w = process_of(env)
    values = np.empty((steps, w.process.dim))
    for t in range(steps):
        values[t] = w.process.value
        w.process.step(w._rng)
    base = env.unwrapped
    dt, top = float(base.dt), float(base.max_speed)
    env.close()
    return values, dt, top


def drift(values: np.ndarray, dt: float, k: int) -> float:
    """Root mean square of ``|sum_{t in window} c_t dt|`` over the windows of ``k`` steps."""
    n = len(values) // k
    sums = values[: n * k].reshape(n, k, -1).sum(axis=1) * dt
    return float(np.sqrt(np.mean(np.sum(sums**2, axis=1))))


def main() -> None:
    ap = OneLineParser(prog="current_drift.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=200_000, help="steps of the process per cell")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--windows", default="10,100,1000", help="drift windows in steps, comma-separated")
    args = ap.parse_args()
    if args.steps < 1000:
        ap.error(f"--steps must be at least 1000, got {args.steps}")
    try:
        windows = [int(k) for k in args.windows.split(",")]
    except ValueError:
        ap.error(f"--windows takes step counts like 10,100, got {args.windows!r}")
    if any(k < 1 or k > args.steps for k in windows):
        ap.error(f"--windows must be between 1 and --steps ({args.steps}), got {args.windows!r}")
    head = ["dynamics", "uncertainty", "mean \\|c\\| (m/s)", "steps with \\|c\\| > top speed",
            "\\|c\\| dt per step (m)", "steps a value lasts", *[f"drift over {k} steps (m)" for k in windows]]
    print(f"{ENV}, seed {args.seed}, {args.steps} steps per cell\n")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for dyn, unc in CELLS:
        v, dt, top = trajectory(ENV, dyn, unc, args.steps, args.seed)
        speed = np.linalg.norm(v, axis=1)
        changes = int(np.count_nonzero(np.any(np.diff(v, axis=0) != 0, axis=1)))
        lasts = (len(v) - 1) / max(changes, 1)
        cells = [dyn, unc, f"{speed.mean():.2f}", f"{100 * np.mean(speed > top):.0f}%",
                 f"{dt * speed.mean():.3f}", f"{lasts:.0f}", *[f"{drift(v, dt, k):.1f}" for k in windows]]
        print("| " + " | ".join(cells) + " |")
    print(f"\n(dt {dt:g} s, the agent's top speed through the water {top:g} m/s)")


if __name__ == "__main__":
    run_script("current_drift.py", main)
