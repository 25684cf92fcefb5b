"""Are TDE's paired transitions right? A check of Algorithm 1's CycleGAN against Pendulum's known dynamics.

For each of ``--pairs`` task pairs (i, j), fixed tasks of one Pendulum-v1 parameter (``m``, ``g``
or ``l``), it collects random-policy transitions and trains the pairs' CycleGANs as ``nsrl tde
fit`` does (``nsrl.tde.fit.paired_transitions``, ``TDEConfig``'s defaults or ``--gan-steps``),
then compares the angular velocity each pair ``G_ij(tau)`` writes into ``s'`` with the one
Pendulum's equations give for the same ``(s, a)`` under task j. It prints per pair the spread of
the true change, the spread of the generator's change, and the R^2 of the generator's change
against the true one (1 = the pair is exactly "the same transition under the other task").

    OMP_NUM_THREADS=1 .venv/bin/python studies/pendulum_pairing.py --hidden m=0.5:2.0
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from nsrl.envs import make_env
from nsrl.envs.hidden import HiddenParam, parse_hidden_spec
from nsrl.errors import OneLineParser, UsageError, run_script
from nsrl.progress import Display
from nsrl.tde.data import collect_task_data
from nsrl.tde.fit import TDEConfig, new_model, paired_transitions

NOMINAL = {"m": 1.0, "g": 10.0, "l": 1.0}  # Pendulum-v1's defaults
DT, MAX_SPEED = 0.05, 8.0


def next_speed(tau_MT: np.ndarray, params: dict[str, float]) -> np.ndarray:
    """Pendulum-v1's next angular velocity for the transitions' ``(s, a)`` (cos, sin, thdot, u)
    under ``params`` (``m``, ``g``, ``l``)."""
    m, g, length = params["m"], params["g"], params["l"]
    th = np.arctan2(tau_MT[:, 1], tau_MT[:, 0])
    thdot, u = tau_MT[:, 2], tau_MT[:, 3]
    accel = 3 * g / (2 * length) * np.sin(th) + 3.0 / (m * length**2) * u
    return np.clip(thdot + accel * DT, -MAX_SPEED, MAX_SPEED)


def parse_hidden(spec: str) -> HiddenParam:
    """``--hidden`` as ``nsrl train`` reads it, limited to Pendulum's positive physical constants."""
    param = parse_hidden_spec(spec)
    if param.name not in NOMINAL:
        raise UsageError(f"--hidden must name one of {', '.join(NOMINAL)}, got {param.name!r}")
    if param.low <= 0:
        raise UsageError(f"--hidden bounds must be > 0 for Pendulum's {param.name}, got {spec!r}")
    return param


def main() -> None:
    ap = OneLineParser(prog="pendulum_pairing.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hidden", default="m=0.5:2.0", help="NAME=LOW:HIGH, NAME one of m, g, l")
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--transitions", type=int, default=2000)
    ap.add_argument("--gan-steps", type=int, default=TDEConfig.gan_steps)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    try:
        param = parse_hidden(args.hidden)
    except UsageError as e:
        ap.error(str(e))
    for flag, value, least in (("--pairs", args.pairs, 1), ("--transitions", args.transitions, 2),
                               ("--gan-steps", args.gan_steps, 1), ("--seed", args.seed, 0)):
        if value < least:
            ap.error(f"{flag} must be >= {least}, got {value}")
    torch.manual_seed(args.seed)
    name = param.name
    env = make_env("Pendulum-v1", hidden=[args.hidden])
    data = collect_task_data(env, 2 * args.pairs, args.transitions, seed=args.seed)
    cfg = TDEConfig(gan_steps=args.gan_steps)
    model = new_model(data, cfg)
    with torch.no_grad():
        x_NMT = model.normalizer(torch.from_numpy(data.tau_NMT))
    pairs = [(2 * k, 2 * k + 1) for k in range(args.pairs)]
    keep = data.obs_dim + data.act_dim  # TDEConfig.gen_keeps_sa: the generators rewrite (r, s') only
    buffer = paired_transitions(x_NMT, pairs, keep, cfg, np.random.default_rng([args.seed, 0xF17]), {},
                                Display(enabled=False))
    with torch.no_grad():
        paired_NT = model.normalizer.inverse(buffer.paired_NT).numpy()
    m, tasks = args.transitions, data.tasks_NH[:, 0]
    print(f"Pendulum-v1, {name} in [{param.low:g}, {param.high:g}], {m} transitions per task, "
          f"{args.gan_steps} CycleGAN steps per pair, seed {args.seed}")
    for k, (i, j) in enumerate(pairs):
        tau_MT = data.tau_NMT[i]
        fake_MT = paired_NT[2 * k * m : (2 * k + 1) * m]  # the buffer holds G_ij(task i), then G_ji(task j)
        own = next_speed(tau_MT, {**NOMINAL, name: float(tasks[i])})
        if not np.allclose(own, tau_MT[:, -1], atol=1e-3):  # the equations above are Pendulum's
            raise SystemExit(f"pendulum_pairing.py: Pendulum-v1's dynamics differ from this script's "
                             f"(max error {np.abs(own - tau_MT[:, -1]).max():.3g})")
        true_change = next_speed(tau_MT, {**NOMINAL, name: float(tasks[j])}) - tau_MT[:, -1]
        gen_change = fake_MT[:, -1] - tau_MT[:, -1]
        r2 = 1 - np.mean((gen_change - true_change) ** 2) / np.var(true_change)
        print(f"  pair {k}: {name} {tasks[i]:.3f} -> {tasks[j]:.3f}: true change of thdot' std "
              f"{true_change.std():.3f}, generator's {gen_change.std():.3f}, R^2 {r2:.3f}")

if __name__ == "__main__":
    run_script("pendulum_pairing.py", main)
