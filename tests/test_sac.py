"""SAC parts: flat Adam, networks, losses reach only their parameters, buffer, learning."""

import numpy as np
import pytest
import torch

from nsrl.agents import OracleAgent, SACAgent, SACConfig, SpaceSpec
from nsrl.agents.buffers import Batch, ReplayBuffer
from nsrl.agents.networks import TanhGaussianActor, TwinQ
from nsrl.agents.sac import SACLearner
from nsrl.agents.sac_losses import actor_loss, alpha_loss, critic_loss, soft_target
from nsrl.envs import make_env
from nsrl.optim.flat import FlatAdam


def test_flat_adam_matches_torch_adam():
    torch.manual_seed(0)
    a = torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.Tanh(), torch.nn.Linear(7, 2))
    b = torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.Tanh(), torch.nn.Linear(7, 2))
    b.load_state_dict(a.state_dict())
    oa, ob = FlatAdam(a.parameters(), lr=1e-2), torch.optim.Adam(b.parameters(), lr=1e-2)
    x = torch.randn(32, 5)
    for _ in range(25):
        for net, opt in ((a, oa), (b, ob)):
            opt.zero_grad()
            net(x).pow(2).sum().backward()
            opt.step()
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.allclose(pa, pb, atol=1e-6)
    oa.flat.check_views()


def test_flat_adam_state_dict_round_trip():
    net = torch.nn.Linear(3, 3)
    opt = FlatAdam(net.parameters(), lr=0.1)
    net(torch.ones(1, 3)).sum().backward()
    opt.step()
    net2 = torch.nn.Linear(3, 3)
    opt2 = FlatAdam(net2.parameters(), lr=0.5)
    opt2.load_state_dict(opt.state_dict())
    assert opt2.param_groups[0]["lr"] == 0.1
    s1, s2 = opt.state_dict()["state"][0], opt2.state_dict()["state"][0]
    assert float(s2["step"]) == 1 and torch.equal(s1["exp_avg"], s2["exp_avg"])


def test_twin_q_members_are_independent_and_shapes():
    q = TwinQ(4, 2, [16, 16])
    obs, act = torch.randn(9, 4), torch.randn(9, 2)
    out = q(obs, act)
    assert out.shape == (2, 9)
    assert not torch.allclose(out[0], out[1])
    out[0].sum().backward()  # gradient of member 0 only touches member 0's weights
    for p in q.parameters():
        assert p.grad[1].abs().sum() == 0 and p.grad[0].abs().sum() > 0


def test_actor_samples_in_bounds_with_finite_log_prob():
    actor = TanhGaussianActor(3, 2, [16])
    act, logp = actor.sample(torch.randn(100, 3) * 10)
    assert act.shape == (100, 2) and logp.shape == (100,)
    assert act.abs().max() <= 1 and torch.isfinite(logp).all()


def batch(n=16, obs_dim=3, act_dim=1):
    return Batch(torch.randn(n, obs_dim), torch.rand(n, act_dim) * 2 - 1, torch.randn(n),
                 torch.randn(n, obs_dim), torch.zeros(n))


def test_critic_loss_reaches_only_the_critic():
    actor, critic, target = TanhGaussianActor(3, 1, [8]), TwinQ(3, 1, [8]), TwinQ(3, 1, [8])
    b = batch()
    loss, _ = critic_loss(b, critic, soft_target(b, actor, target, torch.tensor(0.2), 0.99))
    loss.backward()
    assert all(p.grad is not None for p in critic.parameters())
    assert all(p.grad is None for p in actor.parameters())
    assert all(p.grad is None for p in target.parameters())


def test_actor_loss_with_frozen_critic_reaches_only_the_actor():
    actor, critic = TanhGaussianActor(3, 1, [8]), TwinQ(3, 1, [8])
    critic.requires_grad_(False)
    loss, _ = actor_loss(torch.randn(16, 3), actor, critic, torch.tensor(0.2))
    loss.backward()
    assert all(p.grad is not None for p in actor.parameters())
    assert all(p.grad is None for p in critic.parameters())


def test_terminal_transitions_do_not_bootstrap():
    actor, critic, target = TanhGaussianActor(3, 1, [8]), TwinQ(3, 1, [8]), TwinQ(3, 1, [8])
    b = batch()
    b.terminated_B = torch.ones(16)
    with torch.no_grad():
        target.net.layers[-1].bias.fill_(1e6)  # a huge next-state value must not leak in
    loss, _ = critic_loss(b, critic, soft_target(b, actor, target, torch.tensor(0.2), 0.99))
    assert loss.item() < 1e3


def test_learner_update_changes_params_and_moves_target_slowly():
    learner = SACLearner(3, 1, SACConfig(hidden_sizes=[16, 16], batch_size=16))
    before = [p.clone() for p in learner.critic_target.parameters()]
    critic_before = [p.clone() for p in learner.critic.parameters()]
    stats = learner.update(batch())
    assert stats.shape == (5,) and torch.isfinite(stats).all()
    moved = [(p - q).abs().max().item() for p, q in zip(learner.critic.parameters(), critic_before,
                                                        strict=True)]
    tmoved = [(p - q).abs().max().item() for p, q in zip(learner.critic_target.parameters(), before,
                                                         strict=True)]
    assert max(moved) > 0 and 0 < max(tmoved) < max(moved)


def test_replay_buffer_wraps_and_round_trips():
    buf = ReplayBuffer(5, 2, 1, seed=0)
    for i in range(7):
        buf.add(np.full(2, i), np.zeros(1), i, np.full(2, i + 1), i == 6)
    assert len(buf) == 5 and buf.ptr == 2
    assert sorted(buf.rew.tolist()) == [2, 3, 4, 5, 6]
    other = ReplayBuffer(5, 2, 1, seed=1)
    other.load_state_dict(buf.state_dict())
    assert torch.equal(other.sample(4).obs_BO, buf.sample(4).obs_BO)


def test_oracle_sees_scaled_hidden_and_sac_does_not():
    env = make_env("Pendulum-v1", hidden=["m=0.5:2.0"], task=[2.0])
    spec = SpaceSpec.from_env(env)
    obs, info = env.reset(seed=0)
    sac = SACAgent(spec, SACConfig(hidden_sizes=[8]), 0)
    oracle = OracleAgent(spec, SACConfig(hidden_sizes=[8]), 0)
    sac.begin_episode(obs, info)
    oracle.begin_episode(obs, info)
    assert sac._aug.shape == (3,) and oracle._aug.shape == (4,)
    assert oracle._aug[-1] == pytest.approx(1.0)  # 2.0 is the top of 0.5:2.0


@pytest.mark.slow
def test_sac_learns_pendulum():
    """SAC at its defaults but 64-unit layers (the same fused update, a quarter of the cost) reaches
    a good Pendulum return within 8k steps (random: ~ -1200; seeds 0 and 1 gave -127 and -146)."""
    torch.manual_seed(0)
    torch.set_num_threads(1)
    env = make_env("Pendulum-v1", hidden=["m=1.0:1.0001"], dynamics=0.0)
    agent = SACAgent(SpaceSpec.from_env(env), SACConfig(hidden_sizes=[64, 64]), 0)
    obs, info = env.reset(seed=0)
    agent.begin_episode(obs, info)
    returns, ret = [], 0.0
    for _ in range(8000):
        a = agent.act()
        obs, r, term, trunc, info = env.step(a)
        agent.observe(a, r, obs, term, trunc, info)
        agent.update()
        ret += r
        if term or trunc:
            returns.append(ret)
            ret = 0.0
            obs, info = env.reset()
            agent.begin_episode(obs, info)
    assert np.mean(returns[-5:]) > -400, returns


def test_parallel_update_is_deterministic_and_matches_its_sequential_definition():
    """parallel_update = the actor steps against the critic from before the critic step."""
    cfg = SACConfig(hidden_sizes=[16, 16], batch_size=16, parallel_update=True)
    torch.manual_seed(0)
    a = SACLearner(3, 1, cfg)
    torch.manual_seed(0)
    b = SACLearner(3, 1, cfg)
    data = [batch() for _ in range(5)]
    for learner in (a, b):
        torch.manual_seed(1)
        for d in data:
            learner.update(d)
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters(), strict=True):
        assert torch.equal(pa, pb)
    # reference: sequential with the actor's loss on the pre-step critic and the same noise
    torch.manual_seed(0)
    ref = SACLearner(3, 1, SACConfig(hidden_sizes=[16, 16], batch_size=16))
    frozen = TwinQ(3, 1, [16, 16]).requires_grad_(False)
    torch.manual_seed(1)
    for d in data:
        alpha = ref.log_alpha.detach().exp()
        target = soft_target(d, ref.actor, ref.critic_target, alpha, 0.99)
        frozen.load_state_dict(ref.critic.state_dict())
        eps = torch.randn(16, 1)
        ref._critic_step(d, target)
        _, logp = ref._actor_step(d.obs_BO, frozen, alpha, eps)
        ref.alpha_opt.zero_grad()
        alpha_loss(ref.log_alpha, logp, ref.target_entropy).backward()
        ref.alpha_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(ref.target_params, ref.online_params, 0.005)
    for pa, pr in zip(a.actor.parameters(), ref.actor.parameters(), strict=True):
        assert torch.allclose(pa, pr, atol=1e-6)
    for pa, pr in zip(a.critic.parameters(), ref.critic.parameters(), strict=True):
        assert torch.allclose(pa, pr, atol=1e-6)
