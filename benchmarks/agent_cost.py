"""Time per env step of training: ``tde-ogd`` (and ``tde``, ``te-ogd``, the baselines ``lilac``,
``slac``, ``lstm-sac``) against ``sac``, one run.

The TDE fit and SLAC's model pretraining happen before the clock starts (one-off costs);
what is timed is acting (encoder inference for ``v``), storing and one gradient step per env step
through the sliding-window OGD, after learning starts. The agents are timed in interleaved chunks
(agent A 200 steps, agent B 200 steps, ...), so a change in the machine's load hits all of them.
``--clock cpu`` counts the process's CPU time instead of wall time: with one torch thread that is
the work done, and it stays meaningful on a machine that other jobs share.

    python benchmarks/agent_cost.py                          # Nav2D, sac vs tde-ogd, 1 thread
    python benchmarks/agent_cost.py --agents sac tde tde-ogd --clock cpu
    python benchmarks/agent_cost.py --agents sac lilac slac lstm-sac     # the baselines
    python benchmarks/agent_cost.py --agents sac tde-ogd tde-ogd@ogd.dtype=float64

An agent may carry settings after ``@`` (``NAME@SECTION.KEY=VALUE,...``), as ``--set`` gives them.
"""

from __future__ import annotations

import argparse
import time
import tomllib

import torch
from common import train_steps

from nsrl.agents import AgentBuild, SpaceSpec, make_agent
from nsrl.experiments.config import RunConfig, from_dict, to_dict
from nsrl.experiments.runner import env_factory
from nsrl.rollout import Rollout

CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


class Stepper:
    """One agent's training rollout, resumable in chunks (the runner's loop without files/logging)."""

    def __init__(self, label: str, env_id: str, learning_starts: int) -> None:
        torch.manual_seed(0)
        agent_name, _, sets = label.partition("@")
        cfg = RunConfig(agent=agent_name)
        data = to_dict(cfg)
        for kv in filter(None, sets.split(",")):
            key, value = kv.split("=", 1)
            *sections, leaf = key.split(".")
            node = data
            for sec in sections:
                node = node[sec]
            try:
                node[leaf] = tomllib.loads(f"v = {value}")["v"]
            except tomllib.TOMLDecodeError:
                node[leaf] = value
        cfg = from_dict(RunConfig, data)
        cfg.env.id = env_id
        cfg.sac.learning_starts = learning_starts
        cfg.tde.fit.tasks, cfg.tde.fit.transitions = 2, 300  # the fit's quality does not change the cost
        cfg.tde.fit.gan_steps, cfg.tde.fit.ae_steps = 20, 20
        cfg.slac.pretrain_steps = 20  # one-off, like the TDE fit; the per-step cost is what is timed
        make = env_factory(cfg)
        self.env = make()
        build = AgentBuild.of(agent_name, SpaceSpec.from_env(self.env), cfg, 0, make)
        self.agent = make_agent(agent_name, build)
        self.roll = Rollout(self.agent, self.env, explore=True, learn=True)
        self.roll.reset(seed=0)
        self.run(learning_starts)

    def run(self, steps: int) -> None:
        train_steps(self.roll, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--env", default="nsrl/Nav2D-v0")
    ap.add_argument("--agents", nargs="+", default=["sac", "tde-ogd"])
    ap.add_argument("--steps", type=int, default=1000, help="timed steps per agent")
    ap.add_argument("--chunk", type=int, default=200, help="steps per interleaved chunk")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="wall")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    clock = CLOCKS[args.clock]
    steppers = {name: Stepper(name, args.env, 1000) for name in args.agents}
    for s in steppers.values():
        s.run(args.chunk)  # warm-up after learning starts (allocations, first window fills)
    spent = dict.fromkeys(steppers, 0.0)
    for _ in range(max(args.steps // args.chunk, 1)):
        for name, s in steppers.items():
            t0 = clock()
            s.run(args.chunk)
            spent[name] += clock() - t0
    n = max(args.steps // args.chunk, 1) * args.chunk
    base = spent.get("sac")
    print(f"{args.env}, {args.threads} thread(s), {n} steps per agent, {args.clock} clock")
    width = max(10, *map(len, spent))
    print(f"{'agent':{width}} {'ms/step':>8} {'vs sac':>7}")
    for name, sec in spent.items():
        ratio = f"{sec / base:.2f}x" if base else ""
        print(f"{name:{width}} {sec / n * 1e3:>8.2f} {ratio:>7}", flush=True)


if __name__ == "__main__":
    main()
