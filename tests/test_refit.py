"""The refit of a TDE agent: the replay buffer's v are recomputed with the new encoder."""

import gymnasium as gym
import numpy as np
import torch

from nsrl import make_env as nsrl_make_env
from nsrl.agents import AgentBuild, SpaceSpec, make_agent
from nsrl.experiments.config import RunConfig
from nsrl.rollout import Rollout


def make_env() -> gym.Env:
    return nsrl_make_env("Pendulum-v1", hidden=["m=0.5:2.0"], change_prob=0.2)


def small_agent(window: int):
    cfg = RunConfig(agent="tde-ogd")
    cfg.sac.hidden_sizes, cfg.sac.batch_size, cfg.sac.learning_starts = [16, 16], 16, 50
    fit = cfg.tde.fit
    fit.fits, fit.tasks, fit.transitions, fit.gan_steps, fit.ae_steps, fit.batch_size = 1, 2, 100, 5, 10, 32
    fit.ae_layers, fit.gen_layers, fit.disc_layers, fit.u_dim = (16,), (16,), (16,), 4
    cfg.tde.filter_window, cfg.tde.refit_at, cfg.tde.refit_transitions = window, [10**9], 40
    fit.task_switch_prob = 0.0 if window == 1 else 0.2  # the refit's stream switches tasks too
    env = make_env()
    return make_agent("tde-ogd", AgentBuild.of("tde-ogd", SpaceSpec.from_env(env), cfg, 0, make_env)), env


def test_refit_recomputes_every_stored_v_as_the_new_encoder_reads_it():
    for window in (1, 3):
        agent, env = small_agent(window)
        roll = Rollout(agent, env, explore=True, learn=True)
        roll.reset(seed=0)
        for _ in range(450):  # episodes of 200 steps: three episode starts in the buffer
            if roll.step().done:
                roll.reset()
        before = agent.buffer.obs[: agent.buffer.size].clone()
        agent.refit()
        buf, od, n = agent.buffer, agent.spec.obs_dim, agent.buffer.size
        assert not torch.equal(before, buf.obs[:n])  # the encoder changed, and so did the stored v
        starts = [0, 200, 400]
        # a fresh pass of the new context along the stored transitions gives the stored v
        ctx = agent.tde_context
        for k in range(n):
            if k in starts:
                assert torch.all(buf.obs[k, od:] == 0)
                expected_prev = ctx.reset(None, {})
            else:
                assert torch.equal(buf.obs[k, od:], buf.next_obs[k - 1, od:])
            a = agent.spec.to_env_action(buf.act[k].numpy())
            v = ctx.step(buf.obs[k, :od].numpy(), a, float(buf.rew[k]), buf.next_obs[k, :od].numpy(), {})
            np.testing.assert_allclose(buf.next_obs[k, od:].numpy(), v, rtol=1e-5, atol=1e-5)
        del expected_prev
        assert len(agent.refits) == 1 and agent.refit_env_steps == 2 * 40
