"""One SAC training run of one library, timed; run by ``benchmarks/peers.py`` as its own process.

    python benchmarks/peer_worker.py nsrl|sb3|sbx --steps 6000 --threads 1

All three train SAC on Pendulum-v1 at the same settings: 2x256 MLPs, batch 256, lr 3e-4,
gamma 0.99, tau 0.005, buffer 1e6, 1000 uniform random steps, then one gradient step per env step,
automatic entropy. Prints one JSON line: ``{"lib", "threads", "train_s", "learn_s"}`` (the whole
``steps``, and the part after the random steps), imports and set-up excluded.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

LEARNING_STARTS = 1000
SETTINGS = {"learning_starts": LEARNING_STARTS, "batch_size": 256, "buffer_size": 1_000_000,
            "learning_rate": 3e-4, "gamma": 0.99, "tau": 0.005, "train_freq": 1, "gradient_steps": 1}


def peer(lib: str, steps: int) -> tuple[float, float]:
    """SB3 or SBX: ``model.learn`` with a callback that notes when learning starts."""
    import gymnasium as gym
    from stable_baselines3.common.callbacks import BaseCallback

    if lib == "sbx":
        from sbx import SAC
    else:
        from stable_baselines3 import SAC

    class Clock(BaseCallback):
        t_learn = 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps == LEARNING_STARTS:
                Clock.t_learn = time.perf_counter()
            return True

    kw = {"device": "cpu"} if lib == "sb3" else {}
    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), seed=0, verbose=0,
                policy_kwargs={"net_arch": [256, 256]}, **SETTINGS, **kw)
    t0 = time.perf_counter()
    model.learn(steps, callback=Clock())
    t1 = time.perf_counter()
    return t1 - t0, t1 - Clock.t_learn


def nsrl_run(steps: int, variant: str = "") -> tuple[float, float]:
    """nsrl's ``sac`` in the runner's own loop (:class:`~nsrl.rollout.Rollout`).

    ``variant``: ``before`` = the autograd update in fp32 (nsrl before issue 15); ``medium`` = the
    autograd update under torch's global ``matmul_precision = "medium"``."""
    import gymnasium as gym
    import torch

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from common import train_steps

    from nsrl.agents import SACAgent, SACConfig, SpaceSpec
    from nsrl.rollout import Rollout

    torch.manual_seed(0)
    env = gym.make("Pendulum-v1")
    fields = {"update": "autograd", "matmul": "fp32"} if variant in ("before", "medium") else {}
    if variant == "medium":
        torch.set_float32_matmul_precision("medium")
    agent = SACAgent(SpaceSpec.from_env(env), SACConfig(learning_starts=LEARNING_STARTS, **fields), 0)
    roll = Rollout(agent, env, explore=True, learn=True)
    t0 = time.perf_counter()
    roll.reset(seed=0)
    train_steps(roll, LEARNING_STARTS)
    t_learn = time.perf_counter()
    train_steps(roll, steps - LEARNING_STARTS)
    t1 = time.perf_counter()
    return t1 - t0, t1 - t_learn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("lib", choices=["nsrl", "nsrl-before", "nsrl-medium", "sb3", "sbx"])
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if args.lib == "sbx" and args.threads == 1:
        # XLA's CPU client: one intra-op thread when the run has one core (set before jax loads).
        os.environ["XLA_FLAGS"] = ("--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1 "
                                   + os.environ.get("XLA_FLAGS", ""))
    import torch

    torch.set_num_threads(args.threads)
    if args.lib.startswith("nsrl"):
        train_s, learn_s = nsrl_run(args.steps, args.lib.partition("-")[2])
    else:
        train_s, learn_s = peer(args.lib, args.steps)
    print(json.dumps({"lib": args.lib, "threads": args.threads, "train_s": round(train_s, 2),
                      "learn_s": round(learn_s, 2)}))


if __name__ == "__main__":
    main()
