"""Time per env step of training: ``tde-ogd`` (and ``tde``, ``te-ogd``) against ``sac``, one run.

The TDE fit happens before the clock starts (it is a one-off cost, reported by the fit itself);
what is timed is acting (encoder inference for ``v``), storing and one gradient step per env step
through the sliding-window OGD, after learning starts.

    python benchmarks/agent_cost.py                          # Nav2D, sac vs tde-ogd, 1 thread
    python benchmarks/agent_cost.py --agents sac tde tde-ogd --steps 1000
"""

from __future__ import annotations

import argparse

import torch
from common import timed_steps

from nsrl.agents import AgentBuild, EnvSpec, make_agent
from nsrl.experiments.config import RunConfig
from nsrl.experiments.runner import env_factory


def seconds_per_step(agent_name: str, env_id: str, steps: int, threads: int) -> float:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = RunConfig(agent=agent_name)
    cfg.env.id = env_id
    cfg.sac.learning_starts = 1000
    cfg.tde.fit.tasks, cfg.tde.fit.transitions = 2, 300  # the fit's quality does not change the cost
    cfg.tde.fit.gan_steps, cfg.tde.fit.ae_steps = 20, 20
    make = env_factory(cfg)
    env = make()
    agent = make_agent(agent_name, AgentBuild(EnvSpec.from_env(env), cfg, 0, make))
    return timed_steps(agent, env, cfg.sac.learning_starts, steps) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--env", default="nsrl/Nav2D-v0")
    ap.add_argument("--agents", nargs="+", default=["sac", "tde-ogd"])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    base = None
    print(f"{'agent':10} {'ms/step':>8} {'vs sac':>7}")
    for name in args.agents:
        s = seconds_per_step(name, args.env, args.steps, args.threads)
        base = s if name == "sac" else base
        ratio = f"{s / base:.2f}x" if base else ""
        print(f"{name:10} {s * 1e3:>8.2f} {ratio:>7}", flush=True)


if __name__ == "__main__":
    main()
