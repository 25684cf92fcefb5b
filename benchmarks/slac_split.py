"""Where ``slac``'s update time goes: its model step, its critic-and-actor step, and inside the latter
the posterior filter that gives the critic its latents (Nav2D, one thread, the paper's sizes).

    python benchmarks/slac_split.py
"""

from __future__ import annotations

import argparse
import time

import torch
from common import train_steps

from nsrl.agents import AgentBuild, SpaceSpec, make_agent
from nsrl.agents.baselines.recurrent import left_align
from nsrl.experiments.config import RunConfig
from nsrl.experiments.runner import env_factory
from nsrl.rollout import Rollout


def timed(fn, reps: int) -> float:
    t0 = time.process_time()
    for _ in range(reps):
        fn()
    return (time.process_time() - t0) / reps * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--env", default="nsrl/Nav2D-v0")
    ap.add_argument("--reps", type=int, default=30)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = RunConfig(agent="slac")
    cfg.env.id = args.env
    cfg.slac.pretrain_steps = 5
    make = env_factory(cfg)
    env = make()
    agent = make_agent("slac", AgentBuild.of("slac", SpaceSpec.from_env(env), cfg, 0, make))
    roll = Rollout(agent, env, explore=True, learn=True)
    roll.reset(seed=0)
    train_steps(roll, cfg.sac.learning_starts + 50)
    learner, buf, s = agent.learner, agent.buffer, cfg.slac
    seq = left_align(buf.sample(s.rl_batch_size, s.seq_len))
    x = torch.cat([seq.obs_BLO[:, :1], seq.next_obs_BLO], dim=1)

    def filter_only() -> None:
        with torch.no_grad():
            learner.model.filter(x, seq.act_BLA, with_kl=False)

    rows = {
        f"model step ({s.model_batch_size} windows)": timed(
            lambda: learner.model_step(buf.sample(s.model_batch_size, s.seq_len)), args.reps),
        f"critic + actor step ({s.rl_batch_size} windows)": timed(
            lambda: learner.rl_step(buf.sample(s.rl_batch_size, s.seq_len)), args.reps),
        f"  of which the posterior filter ({s.rl_batch_size} x {s.seq_len + 1} steps)": timed(
            filter_only, args.reps),
    }
    print(f"{args.env}, 1 thread, cpu clock, {args.reps} repetitions")
    for name, ms in rows.items():
        print(f"{name:55} {ms:7.1f} ms")


if __name__ == "__main__":
    main()
