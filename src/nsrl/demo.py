"""``make demo``: what TDE does, in one picture, in a few minutes on a laptop's CPU.

Algorithm 2 end to end on Nav2D at high task dynamics and high task uncertainty (the current
jumps to an independent new value about every 10 steps): a demo-sized TDE is fitted first
(Algorithm 1), then ``tde-ogd`` trains briefly. The picture, ``OUT/demo.png``:

* left: along a few deterministic episodes of the trained agent in the changing env, the true
  hidden current beside the current read from the TDE's ``v`` (one transition at a time). ``v``
  is put in m/s by an affine map fitted on fresh random-policy fixed tasks, never on the
  episodes shown, and clipped to the current's bounds as the probe does, so the picture is an
  out-of-sample probe;
* right: the demo's short learning curve, over the shipped 3x10^4-step ``tde-ogd`` curves of the
  Nav2D results (``results/comparisons/nav2d_tde/``), which show where learning goes with a real budget.

``OUT/demo.json`` holds the numbers it prints (the R^2 of the picture, the random-policy probe,
the wall time).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from nsrl.errors import OneLineParser, run_script
from nsrl.experiments.config import RunConfig
from nsrl.experiments.figures import binned_curve, draw_band, pyplot, read_metrics, read_metrics_file
from nsrl.experiments.probes import CodeLog
from nsrl.experiments.runner import load_trained, start
from nsrl.rollout import evaluate
from nsrl.tde.probe import ols_apply, probe, r2_score, v_readout

#: The shipped 30k-step ``tde-ogd`` curves (package data; results/comparisons/nav2d_tde links to them).
SHIPPED = Path(str(resources.files("nsrl") / "data" / "demo"))
EPISODE_SEED = 2024


def nsrl_command() -> str:
    """How to call ``nsrl`` from here: the script beside this Python if there is one (a venv)."""
    beside = Path(sys.executable).parent / "nsrl"
    return str(beside) if beside.is_file() else "nsrl"


def demo_config(steps: int) -> RunConfig:
    cfg = RunConfig(agent="tde-ogd")
    cfg.env.id = "nsrl/Nav2D-v0"
    cfg.env.dynamics, cfg.env.uncertainty = "high", "high"
    cfg.train.steps, cfg.train.seed = steps, 0
    cfg.train.checkpoint_every = steps
    cfg.train.log_every = 500
    # One torch thread: on 2 cores shared with anything else, multi-threaded torch collapses.
    cfg.train.threads = 1
    fit = cfg.tde.fit  # a demo-sized fit: one fit of 8 tasks x 1000 transitions, a quarter of the GAN steps
    fit.tasks, fit.fits, fit.transitions, fit.gan_steps, fit.ae_steps = 8, 1, 1000, 250, 2000
    return cfg


def track_current(run: Path, episodes: int) -> dict[str, Any]:
    """The trained agent's own episodes: true current vs the current read from ``v`` (and the
    random-policy probe of the same TDE on the same fresh tasks the readout is fitted on)."""
    trained, _ = load_trained(run)
    model = trained.agent.model  # type: ignore[attr-defined]
    readout = v_readout(model, trained.make(), seed=1)
    random_policy = probe(model, trained.make(), seed=1)
    env = trained.make()
    env.reset(seed=EPISODE_SEED)
    log = CodeLog(model)
    evaluate(trained.agent, env, episodes, hooks=[log])
    true_TH = np.asarray(log.rows["hidden"])
    low, high = trained.spec.hidden_low, trained.spec.hidden_high
    read_TH = np.clip(ols_apply(readout, np.asarray(log.rows["v"])), low, high)  # as the probe reads v
    return {"true": true_TH, "read": read_TH, "episode": np.asarray(log.rows["episode"]),
            "names": list(trained.spec.hidden_names), "r2": r2_score(true_TH, read_TH),
            "low": low, "high": high,
            "probe": random_policy}


def shipped_curves(edges: np.ndarray) -> np.ndarray | None:
    """The shipped ``tde-ogd`` train curves, binned on ``edges``."""
    paths = sorted(SHIPPED.glob("tde-ogd-s*.csv"))
    curves = [binned_curve(*read_metrics_file(path), edges) for path in paths]
    return np.vstack(curves) if curves else None


def draw(track: dict[str, Any], run: Path, png: Path, title: str, learning_starts: int) -> None:
    plt = pyplot()
    names, true_TH, read_TH = track["names"], track["true"], track["read"]
    fig = plt.figure(figsize=(12, 5.2))
    grid = fig.add_gridspec(len(names), 2, width_ratios=[1.7, 1])
    t = np.arange(len(true_TH))
    ends = np.flatnonzero(np.diff(track["episode"])) + 0.5
    for h, name in enumerate(names):
        ax = fig.add_subplot(grid[h, 0])
        ax.plot(t, read_TH[:, h], ".", ms=2.5, color="tab:orange", alpha=0.6, label="read from v")
        ax.step(t, true_TH[:, h], where="mid", color="black", lw=1.2, label="true (hidden)")
        for x in ends:
            ax.axvline(x, color="0.6", lw=0.8, ls="--")
        ax.set_ylabel(name)
        margin = 0.2 * (track["high"][h] - track["low"][h])
        ax.set_ylim(track["low"][h] - margin, track["high"][h] + margin)
        ax.set_title(f"{name}: R^2 {track['r2'][h]:.2f} along the agent's own episodes", fontsize=10)
        ax.grid(alpha=0.3)
        if h == 0:
            ax.legend(loc="upper right", fontsize=8, ncols=2)
        if h == len(names) - 1:
            ax.set_xlabel("env step (dashed: episode ends)")
    ax = fig.add_subplot(grid[:, 1])
    steps, returns = read_metrics(run)
    edges = np.linspace(0, 30_000, 16)
    shipped = shipped_curves(edges)
    centers = (edges[:-1] + edges[1:]) / 2
    if shipped is not None:
        label = f"tde-ogd, shipped 30k-step runs, seeds 0-{len(shipped) - 1}, 95% band"
        draw_band(ax, centers, shipped, label, "tab:blue")
    # The first learning_starts steps of every run are uniform random actions: shaded, so that the
    # demo's short run is not read as ahead of the long ones there.
    ax.axvspan(0, learning_starts, color="0.85", zorder=0,
               label=f"random actions (first {learning_starts} steps)")
    if len(steps):
        short = np.linspace(0, max(int(steps.max()), 1), 9)
        ax.plot((short[:-1] + short[1:]) / 2, binned_curve(steps, returns, short), "o-", color="tab:orange",
                label=f"tde-ogd, this demo ({int(steps.max())} steps)")
    ax.set_xlabel("env steps")
    ax.set_ylabel("train episode return")
    ax.set_title("learning curve", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = OneLineParser(prog="python -m nsrl.demo", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/demo"))
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--episodes", type=int, default=3, help="episodes drawn in the picture")
    args = ap.parse_args()
    if args.steps < 1 or args.episodes < 1:
        ap.error("--steps and --episodes must be >= 1")
    t0 = time.time()
    cfg = demo_config(args.steps)
    print(f"== tde-ogd on {cfg.env.id}: a TDE fit, then {args.steps} RL steps", flush=True)
    run = start(cfg, args.out / "tde-ogd", force=True)
    t_train = time.time() - t0
    print("== reading the current from v along the agent's own episodes", flush=True)
    track = track_current(run, args.episodes)
    random_probe = track["probe"]
    png = args.out / "demo.png"
    draw(track, run, png, "TDE on Nav2D (high dynamics, high uncertainty): the hidden current and v",
         cfg.sac.learning_starts)
    wall = time.time() - t0
    numbers = {
        "steps": args.steps, "episodes_drawn": args.episodes, "transitions_drawn": len(track["true"]),
        "r2_along_episodes": dict(zip(track["names"], map(float, track["r2"]), strict=True)),
        "probe_random_policy": {"r2_v": random_probe["r2_v"], "r2_u": random_probe["r2_u"],
                                "seed": 1, "tasks": random_probe["tasks"]},
        "seconds": {"fit_and_train": round(t_train, 1), "total": round(wall, 1)},
    }
    (args.out / "demo.json").write_text(json.dumps(numbers, indent=2) + "\n")
    r2 = ", ".join(f"{k} {v:.2f}" for k, v in numbers["r2_along_episodes"].items())
    print(f"\ndemo done in {wall:.0f} s (fit and training {t_train:.0f} s)")
    print(f"  the current read from v along {len(track['true'])} steps of the agent's own episodes: R^2 {r2}")
    print(f"  random-policy probe on fresh tasks: r2_v {random_probe['r2_v']:.2f},"
          f" r2_u {random_probe['r2_u']:.2f} (high r2_v, low r2_u: the current is in v, not in u)")
    print(f"  picture: {png}   numbers: {args.out / 'demo.json'}")
    print(f"  run folder: {run}  (metrics.csv, config.toml, tde.pt, tb/, checkpoints/)")
    print(f"  evaluate it: {nsrl_command()} eval {run} --episodes 5")


if __name__ == "__main__":
    run_script("python -m nsrl.demo", main)
