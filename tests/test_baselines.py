"""The baselines ``lilac``, ``slac`` and ``lstm-sac``: sequence replay, shapes, losses, where gradients
go, determinism and exact resume of short CLI runs."""

import csv

import numpy as np
import pytest
import torch
from conftest import FAST, PENDULUM, nsrl

from nsrl.agents import SpaceSpec
from nsrl.agents.baselines.lilac import LILACAgent, LILACConfig
from nsrl.agents.baselines.recurrent import RecurrentConfig, RecurrentSACAgent, history_inputs, left_align
from nsrl.agents.baselines.slac import SLACAgent, SLACConfig
from nsrl.agents.sac import SACConfig
from nsrl.agents.sequence_buffer import SequenceReplay
from nsrl.envs.registration import make_env
from nsrl.errors import UsageError

SPEC = SpaceSpec(3, 2, -np.ones(2, np.float32), np.ones(2, np.float32), (), np.zeros(0), np.zeros(0))
SMALL_SAC = SACConfig(hidden_sizes=[32, 32], batch_size=32, learning_starts=50, buffer_size=5000)


def fill(buf: SequenceReplay, lengths: list[int]) -> list[tuple[int, int]]:
    """Episodes of the given lengths; obs = (episode, step, 0), act = (step, -step); returns bounds."""
    bounds, t = [], 0
    for e, n in enumerate(lengths):
        bounds.append((t, n))
        for k in range(n):
            obs = np.array([e, k, 0], np.float32)
            nxt = obs + np.float32([0, 1, 0])
            buf.add(obs, np.array([k, -k], np.float32), float(k), nxt, k == n - 1, first=k == 0)
            t += 1
    return bounds


# -- sequence replay ---------------------------------------------------------------------------------
def test_windows_stop_at_the_episode_start_and_pad_with_its_first_observation():
    buf = SequenceReplay(100, 3, 2, seed=0)
    fill(buf, [3, 5])
    seq = buf.windows(torch.tensor([4, 7]), length=4)  # episode 1 steps 0..1, and 1..4
    assert seq.mask_BL.tolist() == [[0, 0, 1, 1], [1, 1, 1, 1]]
    assert seq.obs_BLO[0, :, 1].tolist() == [0, 0, 0, 1]  # padding repeats step 0's observation
    assert (seq.obs_BLO[0, :, 0] == 1).all()  # never episode 0's rows
    assert seq.act_BLA[0, :, 0].tolist() == [0, 0, 0, 1] and seq.rew_BL[0].tolist() == [0, 0, 0, 1]
    assert seq.prev_act_BLA[1, :, 0].tolist() == [0, 1, 2, 3]  # zero before the episode's first step
    assert seq.prev_rew_BL[0].tolist() == [0, 0, 0, 0]
    assert seq.terminated_BL[1].tolist() == [0, 0, 0, 1]


def test_ring_overwrite_masks_what_is_gone_and_the_episode_table_keeps_whole_episodes():
    buf = SequenceReplay(6, 3, 2, seed=0)
    fill(buf, [4, 4, 2])  # 10 added, the oldest 4 are gone
    assert len(buf) == 6 and buf.oldest == 4
    seq = buf.windows(torch.tensor([5]), length=4)
    assert seq.mask_BL.tolist() == [[0, 0, 1, 1]]  # episode 1 starts at 4, still held
    starts, lengths = buf.episode_table()
    assert starts.tolist() == [4] and lengths.tolist() == [4]  # the running episode 2 is left out
    fill(buf, [1])  # one more: episode 1 loses its first step, so only episode 2 is whole
    starts, lengths = buf.episode_table()
    assert starts.tolist() == [8] and lengths.tolist() == [2]


def test_sequence_replay_round_trips_through_its_state_dict():
    a, b = SequenceReplay(7, 3, 2, seed=3), SequenceReplay(7, 3, 2, seed=99)
    fill(a, [4, 5, 2])
    b.load_state_dict(a.state_dict())
    for x, y in zip(vars(a.windows(torch.arange(4, 11), 5)).values(),
                    vars(b.windows(torch.arange(4, 11), 5)).values(), strict=True):
        assert torch.equal(x, y)
    assert torch.equal(a.sample_ends(16), b.sample_ends(16))  # the sampling stream goes on alike
    assert [t.tolist() for t in a.episode_table()] == [t.tolist() for t in b.episode_table()]
    with pytest.raises(ValueError, match="does not fit"):
        SequenceReplay(7, 4, 2, seed=0).load_state_dict(a.state_dict())


def test_left_align_moves_padding_to_the_end_and_builds_the_history_inputs():
    buf = SequenceReplay(100, 3, 2, seed=0)
    fill(buf, [3, 5])
    seq = left_align(buf.windows(torch.tensor([4, 7]), length=4))
    assert seq.mask_BL.tolist() == [[1, 1, 0, 0], [1, 1, 1, 1]]
    assert seq.obs_BLO[0, :2, 1].tolist() == [0, 1] and seq.act_BLA[0, 2:].abs().sum() == 0
    x = history_inputs(seq)  # (s, a_prev, r_prev): x_0 from the first step, x_{j+1} = (s'_j, a_j, r_j)
    assert x.shape == (2, 5, 3 + 2 + 1)
    assert x[1, 0].tolist() == [1, 1, 0, 0, 0, 0]  # episode 1 step 1, after step 0's a = (0, 0), r = 0
    assert x[1, 1].tolist() == [1, 2, 0, 1, -1, 1]


# -- the agents' learners ------------------------------------------------------------------------------
def agent_on_data(kind: str):
    torch.manual_seed(0)
    if kind == "lilac":
        agent = LILACAgent(SPEC, SMALL_SAC, LILACConfig(latent_dim=3, hidden_sizes=[32, 32], prior_hidden=16,
                                                         transitions_per_episode=8), seed=0)
    elif kind == "slac":
        agent = SLACAgent(SPEC, SMALL_SAC, SLACConfig(z1_dim=4, z2_dim=8, model_hidden=32, seq_len=4,
                                                       model_batch_size=8, rl_batch_size=16), 0, 1000)
    else:
        agent = RecurrentSACAgent(SPEC, SMALL_SAC, RecurrentConfig(hidden=16, embed=16, seq_len=6, burn_in=2,
                                                                    batch_size=8), seed=0)
    rng = np.random.default_rng(0)
    for e in range(12):
        s = rng.normal(size=3).astype(np.float32)
        for k in range(20):
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            s2 = (0.9 * s + 0.3 * np.r_[a, a[0]] + 0.1 * e).astype(np.float32)
            agent.buffer.add(s, a, float(s2[0]), s2, False, first=k == 0)
            s = s2
    return agent


def grads_of(module: torch.nn.Module) -> float:
    return sum(float(p.grad.abs().sum()) for p in module.parameters() if p.grad is not None)


def test_lilac_shapes_and_its_model_loss_falls_on_a_fixed_batch():
    agent = agent_on_data("lilac")
    tau, term, length = agent.sample_runs()
    assert tau.shape == (2, 4, 8, 3 + 2 + 1 + 3) and term.shape == (2, 4, 8)
    assert (length == 20).all()
    first = agent.learner.update(tau, term, length)
    for _ in range(150):
        last = agent.learner.update(tau, term, length)
    names = agent.learner.STAT_NAMES
    dec = names.index("decoder_nll")
    assert last[dec] < first[dec] - 1.0, (first, last)
    assert np.isfinite(last.numpy()).all()


def test_lilac_gradients_go_where_the_paper_says():
    """The actor's loss never moves the encoder; the critic's does (J_Q trains the inference network);
    the decoder's loss never moves the prior."""
    agent = agent_on_data("lilac")
    learner = agent.learner
    tau, term, length = agent.sample_runs()
    enc_before = [p.detach().clone() for p in learner.encoder.parameters()]
    prior_before = [p.detach().clone() for p in learner.prior.parameters()]
    learner.model_opt.step = lambda: None  # isolate the gradients of the first backward
    learner.actor_opt.step = lambda: None
    learner.critic_opt.step = lambda: None
    learner.update(tau, term, length)
    enc_grad_after_all = grads_of(learner.encoder)
    assert enc_grad_after_all > 0 and grads_of(learner.prior) > 0
    assert all(torch.equal(a, b) for a, b in zip(enc_before, learner.encoder.parameters(), strict=True))
    assert all(torch.equal(a, b) for a, b in zip(prior_before, learner.prior.parameters(), strict=True))
    # The actor's backward (after the model's): the encoder's gradients are those the model left.
    learner.model_opt.zero_grad()
    obs_z = torch.cat([tau[..., :3].reshape(-1, 3), torch.zeros(tau[..., 0].numel(), 3)], -1)
    from nsrl.agents.sac_losses import actor_loss

    learner.critic.requires_grad_(False)
    loss, _ = actor_loss(obs_z, learner.actor, learner.critic, torch.tensor(0.1))
    loss.backward()
    assert grads_of(learner.encoder) == 0 and grads_of(learner.actor) > 0
    # The decoder's loss alone reaches the encoder and the decoder, not the prior or the critic.
    learner.model_opt.zero_grad()
    learner.critic.requires_grad_(True)
    for p in learner.critic.parameters():
        p.grad = None
    s, a, r, s2 = tau.split([3, 2, 1, 3], -1)
    mq, _ = learner.encoder(tau)
    learner.decoder.nll(s, a, r[..., 0], s2, mq[:, :, None].expand(-1, -1, 8, -1)).mean().backward()
    assert grads_of(learner.decoder) > 0 and grads_of(learner.encoder) > 0
    assert grads_of(learner.prior) == 0 and grads_of(learner.critic) == 0


def test_lilac_acts_on_a_prior_draw_held_for_the_episode_and_streams_stay_apart():
    agent = agent_on_data("lilac")
    agent.env_steps = 10**6  # past learning_starts: the policy acts
    obs = np.zeros(3, np.float32)
    agent.begin_episode(obs, {})
    agent.act(explore=True)
    z = agent._z.copy()
    for _ in range(5):
        agent.observe(np.zeros(2), 0.0, obs, False, False, {}, learn=False)
        agent.act(explore=True)
        assert np.array_equal(agent._z, z)  # one z per episode
    agent.begin_episode(obs, {})  # the finished episode's posterior joins the training stream
    assert len(agent.streams[True]) == 1 and len(agent.streams[False]) == 0
    agent.act(explore=False)
    assert not np.any(agent._z)  # evaluation, its own stream still empty: the mean of N(0, I)
    agent.observe(np.zeros(2), 0.0, obs, False, False, {}, learn=False)
    agent.begin_episode(obs, {})
    agent.act(explore=False)
    mp, _ = agent.learner.prior_of(list(agent.streams[False]))
    assert len(agent.streams[False]) == 1 and np.allclose(agent._z, mp.numpy())  # then the prior's mean


def test_slac_model_loss_falls_and_neither_critic_nor_actor_moves_the_model():
    agent = agent_on_data("slac")
    learner = agent.learner
    torch.manual_seed(1)
    seq = agent.buffer.sample(8, 4)
    first = learner.model.loss(left_align(seq))[0].item()
    for _ in range(100):
        learner.model_opt.zero_grad()
        torch.manual_seed(1)
        loss = learner.model.loss(left_align(seq))[0]
        loss.backward()
        learner.model_opt.step()
    assert loss.item() < first - 1.0
    before = [p.detach().clone() for p in learner.model.parameters()]
    learner.model_opt.zero_grad()
    stats = learner.rl_step(agent.buffer.sample(16, 4))
    assert stats.shape == (len(learner.STAT_NAMES),)
    assert grads_of(learner.model) == 0 and grads_of(learner.critic) > 0
    assert all(torch.equal(a, b) for a, b in zip(before, learner.model.parameters(), strict=True))


def test_slac_filter_shapes_and_the_actor_history_matches_acting():
    agent = agent_on_data("slac")
    seq = left_align(agent.buffer.sample(8, 4))
    x = torch.cat([seq.obs_BLO[:, :1], seq.next_obs_BLO], 1)
    z, kl = agent.learner.model.filter(x, seq.act_BLA)
    assert z.shape == (8, 5, 4 + 8) and kl.shape == (8, 5) and (kl >= 0).all()
    # At an episode's second step the actor reads [s0, s0, s0, s1] and [0, 0, a0].
    agent.env_steps = 10**6
    s0, s1 = np.ones(3, np.float32), 2 * np.ones(3, np.float32)
    agent.begin_episode(s0, {})
    agent.act()
    a0 = agent._act.copy()
    agent.observe(a0, 1.0, s1, False, False, {}, learn=False)
    assert [o[0] for o in agent._obs_hist] == [1, 1, 1, 2]
    assert np.array_equal(agent._act_hist[-1], a0) and not np.any(agent._act_hist[0])


def test_lstm_sac_loss_mask_and_its_actor_never_moves_the_critic_encoder():
    agent = agent_on_data("lstm")
    learner = agent.learner
    seq = left_align(agent.buffer.sample(8, 6))
    m = learner.loss_mask(seq)
    n = seq.mask_BL.sum(1)
    assert (m.sum(1) == torch.clamp(n, max=4)).all()  # the last seq_len - burn_in valid steps
    before = [p.detach().clone() for p in learner.critic_enc.parameters()]
    learner.critic_opt.step = lambda: None  # keep the critic (and its encoder) as they are
    learner.update(seq)
    assert grads_of(learner.critic_enc) > 0  # the critic's own loss trains its encoder
    learner.critic_opt.zero_grad()
    learner.update(seq)  # ... and the actor's backward after it adds nothing to the critic's encoder
    g_critic_only = grads_of(learner.critic_enc)
    learner.critic_opt.zero_grad()
    x = history_inputs(seq)
    from nsrl.agents.sac_losses import actor_loss

    f_pi, f_q = learner.actor_enc(x), learner.critic_enc(x).detach()
    learner.critic.requires_grad_(False)
    actor_loss(f_pi[:, :-1][m], learner.actor, learner.critic, torch.tensor(0.1),
               critic_obs_BO=f_q[:, :-1][m])[0].backward()
    assert grads_of(learner.critic_enc) == 0 and grads_of(learner.actor_enc) > 0 and g_critic_only > 0
    assert all(torch.equal(a, b) for a, b in zip(before, learner.critic_enc.parameters(), strict=True))


def test_lstm_sac_critic_loss_falls_on_a_fixed_batch():
    agent = agent_on_data("lstm")
    torch.manual_seed(0)
    seq = left_align(agent.buffer.sample(8, 6))
    agent.learner.sac.gamma = 0.0  # a fixed regression target: the reward
    first = agent.learner.update(seq)[0].item()
    for _ in range(200):
        last = agent.learner.update(seq)[0].item()
    assert last < 0.2 * first


def test_bad_baseline_settings_are_one_line_errors():
    with pytest.raises(UsageError, match=r"recurrent\.burn_in must be in"):
        RecurrentConfig(seq_len=4, burn_in=4)
    with pytest.raises(UsageError, match=r"recurrent\.cell must be"):
        RecurrentConfig(cell="rnn")
    with pytest.raises(UsageError, match=r"lilac\.latent_dim must be a positive integer"):
        LILACConfig(latent_dim=0)
    with pytest.raises(UsageError, match=r"slac\.seq_len must be at least 2"):
        SLACConfig(seq_len=1)


# -- the env's episodic mode, as LILAC assumes it ------------------------------------------------------
def test_episodic_changes_are_constant_within_and_autocorrelated_across_episodes():
    env = make_env("Pendulum-v1", hidden=["m=0.5:2.0"], dynamics=1.0, uncertainty=0.9, change_at="episode")
    _, info = env.reset(seed=0)
    values = []
    for _ in range(3000):
        values.append(float(info["hidden"][0]))
        _, _, _, _, step_info = env.step(env.action_space.sample())
        assert step_info["hidden"][0] == values[-1]
        _, info = env.reset()
    v = np.asarray(values) - np.mean(values)
    rho = float(v[1:] @ v[:-1] / (v @ v))
    assert 0.85 < rho < 0.95, rho  # the AR(1)'s 0.9 (clipping at the bounds lowers it a little)


# -- CLI: short runs, determinism, exact resume ---------------------------------------------------------
SMALL = {
    "lilac": ["--set", "lilac.hidden_sizes=[32, 32]", "--set", "lilac.prior_hidden=16",
              "--set", "lilac.transitions_per_episode=8"],
    "slac": ["--set", "slac.z2_dim=16", "--set", "slac.model_hidden=32", "--set", "slac.pretrain_steps=20",
             "--set", "slac.model_batch_size=8", "--set", "slac.rl_batch_size=32",
             "--set", "slac.seq_len=4"],
    "lstm-sac": ["--set", "recurrent.hidden=16", "--set", "recurrent.embed=16",
                 "--set", "recurrent.seq_len=8", "--set", "recurrent.burn_in=4",
                 "--set", "recurrent.batch_size=4"],
}


def table(run):
    with open(run / "metrics.csv", newline="") as f:
        return [(r["step"], r["episode"], r["return"], r["length"], r["phase"]) for r in csv.DictReader(f)]


@pytest.mark.parametrize("agent", sorted(SMALL))
def test_baseline_runs_are_deterministic_and_resume_exactly(tmp_path, agent):
    args = [*PENDULUM, "--agent", agent, "--seed", 4, "--checkpoint-every", 200, "--dynamics", "high",
            "--eval-every", 400, "--eval-episodes", 1, *FAST, *SMALL[agent]]
    a, c = tmp_path / "a", tmp_path / "c"
    nsrl("train", *args, "--steps", 400, "--out", a)
    assert len(table(a)) == 3  # 2 training episodes, 1 evaluation
    # Another run with the same seed (deterministic), stopped at its checkpoint and resumed.
    nsrl("train", *args, "--steps", 200, "--out", c)
    nsrl("train", "--resume", c, "--steps", 400)
    assert table(c) == table(a)
    text = (a / "config.toml").read_text()
    section = {"lilac": "[lilac]", "slac": "[slac]", "lstm-sac": "[recurrent]"}[agent]
    assert section in text and "[tde]" not in text  # the agent's own sections, no other agent's


def test_tde_flag_is_refused_for_a_baseline(tmp_path):
    p = nsrl("train", *PENDULUM, "--agent", "lilac", "--tde", tmp_path / "x.pt", "--out", tmp_path / "r",
             check=False)
    assert p.returncode == 2 and "--tde is for the agents" in p.stderr and len(p.stderr.splitlines()) == 1
    assert not (tmp_path / "r").exists()
