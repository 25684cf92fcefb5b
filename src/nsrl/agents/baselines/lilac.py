"""``lilac``: Lifelong Latent Actor-Critic (Xie, Harrison, Finn 2021, arXiv 2006.10701).

LILAC models a DP-MDP: one latent ``z^i`` per episode, moving across episodes. Its parts:

- inference network ``q_phi(z^i | tau^i)``: a diagonal Gaussian from the mean of a per-transition
  embedding of ``(s, a, r, s')`` over the episode's transitions;
- decoder ``p(s_{t+1}, r_t | s_t, a_t, z^i)``: a diagonal Gaussian over ``(s' - s, r)``;
- prior ``p_psi(z^i | z^{<i})``: an LSTM over the posterior means of the previous episodes;
- actor ``pi(a | s, z)`` and twin critic ``Q(s, a, z)`` (SAC, from :mod:`nsrl.agents.sac_losses`).

Losses (Algorithm 1): the representation bound ``J_dec + J_KL`` with ``J_dec = -E_q log p(s', r |
s, a, z)`` and ``J_KL = KL(q(z^i | tau^i) || p(z^i | z^{<i}))``; the critic's soft Bellman error
``J_Q`` on ``z ~ q(z^i | tau^i)`` of the transition's own episode. The encoder is trained by
``J_dec + J_KL + J_Q``, the decoder by ``J_dec``, the prior by ``J_KL``, the critic by ``J_Q``, the
actor by ``J_pi`` on a detached ``z`` (the actor never moves the encoder).

Acting (Algorithm 1): at each episode's start ``z^i ~ p(z^i | z^{<i})`` from the prior given the
finished episodes, held for the whole episode (its own posterior exists only once it ends).
Deterministic evaluation acts on the prior's mean. Training streams and evaluation streams of
episodes (``explore`` True / False) each keep their own history, as they are separate envs.
``docs/baselines/lilac.md`` lists what the paper does not fix and what nsrl chose.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from nsrl.agents.base import Agent, SpaceSpec
from nsrl.agents.baselines.gaussian import gaussian_nll, gaussian_params, kl_diag, rsample
from nsrl.agents.buffers import Batch
from nsrl.agents.sac import SACConfig, SACLearner
from nsrl.agents.sac_core import SACCore, adam
from nsrl.agents.sac_losses import actor_loss, critic_loss, soft_target
from nsrl.agents.sequence_buffer import SequenceReplay
from nsrl.errors import UsageError
from nsrl.nn import mlp

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass
class LILACConfig:
    """LILAC's latent model (the actor-critic is the ``[sac]`` section)."""

    latent_dim: int = 8
    """Size of the per-episode latent ``z`` (not given in the paper)."""
    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """Inner widths of the inference network and the decoder (SAC's width; not in the paper)."""
    prior_hidden: int = 256
    """LSTM size of the prior over past episodes' latents."""
    prior_context: int = 3
    """Past episodes the prior reads (its LSTM starts from zero this many episodes back, when
    training as when acting)."""
    chunks: int = 2
    """Runs of ``prior_context + 1`` consecutive episodes per gradient step."""
    transitions_per_episode: int = 32
    """Transitions drawn from each episode of a run: the inference network's input and the
    decoder's, critic's and actor's batch (``chunks * (prior_context + 1) *`` this: 256 by default,
    SAC's batch)."""
    model_lr: float | None = None
    """Adam rate of the inference network, decoder and prior; ``None`` = ``sac.lr``."""
    kl_weight: float = 1.0
    """Weight of ``J_KL`` (the paper's bound has none: 1)."""

    def __post_init__(self) -> None:
        for name in ("latent_dim", "prior_hidden", "prior_context", "chunks", "transitions_per_episode"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"lilac.{name} must be a positive integer, got {value!r}")
        if not self.hidden_sizes or any(h < 1 for h in self.hidden_sizes):
            raise UsageError(f"lilac.hidden_sizes must be positive widths, got {self.hidden_sizes!r}")
        if self.kl_weight < 0 or (self.model_lr is not None and self.model_lr <= 0):
            raise UsageError("lilac: need kl_weight >= 0 and model_lr > 0")


class EpisodeEncoder(nn.Module):
    """``q(z | tau)``: per-transition embedding, mean over the episode's transitions, Gaussian head."""

    def __init__(self, tau_dim: int, latent: int, hidden: list[int]) -> None:
        super().__init__()
        self.embed = nn.Sequential(mlp(tau_dim, hidden[-1], hidden[:-1]), nn.ReLU())
        self.head = nn.Linear(hidden[-1], 2 * latent)

    def forward(self, tau_NKT: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return gaussian_params(self.head(self.embed(tau_NKT).mean(dim=-2)))


class EpisodePrior(nn.Module):
    """``p(z^i | z^{<i})``: an LSTM over previous posterior means (a zero vector before the first)."""

    def __init__(self, latent: int, hidden: int) -> None:
        super().__init__()
        self.rnn = nn.LSTM(latent, hidden, batch_first=True)
        self.head = nn.Linear(hidden, 2 * latent)

    def forward(self, past_CPZ: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Prior of the episode after each prefix: output ``k`` follows inputs ``0..k``."""
        h, _ = self.rnn(past_CPZ)
        return gaussian_params(self.head(h))


class Decoder(nn.Module):
    """``p(s' - s, r | s, a, z)``: a diagonal Gaussian with learnt, bounded log-std."""

    def __init__(self, obs_dim: int, act_dim: int, latent: int, hidden: list[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim + latent, 2 * (obs_dim + 1), hidden)

    def nll(
        self, s: torch.Tensor, a: torch.Tensor, r: torch.Tensor, s2: torch.Tensor, z: torch.Tensor
    ) -> torch.Tensor:
        mean, raw = self.net(torch.cat([s, a, z], dim=-1)).chunk(2, dim=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw) + 1)
        target = torch.cat([s2 - s, r[..., None]], dim=-1)
        return gaussian_nll(target, mean, log_std.exp())


class LILACLearner(SACCore):
    """LILAC's networks and optimizers; :meth:`update` is one gradient step on runs of episodes."""

    STAT_NAMES = (*SACLearner.STAT_NAMES, "decoder_nll", "kl")

    def __init__(self, spec: SpaceSpec, sac: SACConfig, cfg: LILACConfig) -> None:
        self.sac, self.cfg = sac, cfg
        o, a, z = spec.obs_dim, spec.act_dim, cfg.latent_dim
        self.obs_dim, self.tau_dim = o, 2 * o + a + 1
        self.encoder = EpisodeEncoder(self.tau_dim, z, cfg.hidden_sizes)
        self.decoder = Decoder(o, a, z, cfg.hidden_sizes)
        self.prior = EpisodePrior(z, cfg.prior_hidden)
        super().__init__(o + z, o + z, a, sac)
        model = [*self.encoder.parameters(), *self.decoder.parameters(), *self.prior.parameters()]
        self.model_opt = adam(model, cfg.model_lr or sac.lr)

    def update(
        self, tau_CEKT: torch.Tensor, terminated_CEK: torch.Tensor, length_CE: torch.Tensor
    ) -> torch.Tensor:
        """One step on ``C`` runs of ``E`` consecutive episodes, ``K`` transitions drawn from each of
        ``length_CE`` steps.

        The representation bound sums the decoder's log-likelihood over an episode's ``T`` steps and
        subtracts one KL per episode; divided by ``T`` (so that it is on the per-transition scale of
        the critic's loss), that is the mean log-likelihood over the drawn transitions minus
        ``KL / T``, an unbiased estimate of the bound per step.
        """
        C, E, K, _ = tau_CEKT.shape
        o, a = self.obs_dim, self.actor.act_dim
        s, act, r, s2 = tau_CEKT.split([o, a, 1, o], dim=-1)
        r = r.squeeze(-1)
        mq, sq = self.encoder(tau_CEKT)  # C, E, Z
        z_CEZ = rsample(mq, sq)
        z_CEKZ = z_CEZ[:, :, None].expand(C, E, K, -1)
        dec_nll = self.decoder.nll(s, act, r, s2, z_CEKZ).mean()
        if E > 1:  # the prior of episodes 1..E-1 from the (detached) means of the ones before
            mp, sp = self.prior(mq[:, :-1].detach())
            kl_CE = kl_diag(mq[:, 1:], sq[:, 1:], mp, sp)
            kl, kl_per_step = kl_CE.mean(), (kl_CE / length_CE[:, 1:]).mean()
        else:
            kl = kl_per_step = torch.zeros(())
        # SAC on (s, z) with z sampled from the transition's own episode's posterior.
        flat = lambda x: x.reshape(C * E * K, -1)  # noqa: E731
        z_N = flat(z_CEKZ)
        obs_z, next_z = torch.cat([flat(s), z_N], -1), torch.cat([flat(s2), z_N.detach()], -1)
        batch = Batch(obs_z, flat(act), r.reshape(-1), next_z, terminated_CEK.reshape(-1))
        alpha = self.log_alpha.detach().exp()
        target_B = soft_target(batch, self.actor, self.critic_target, alpha, self.sac.gamma)
        c_loss, q_mean = critic_loss(batch, self.critic, target_B)
        # One backward: the encoder gets J_dec + J_KL + J_Q, decoder J_dec, prior J_KL, critic J_Q.
        self.model_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        (c_loss + dec_nll + self.cfg.kl_weight * kl_per_step).backward()
        self.model_opt.step()
        self.critic_opt.step()

        self.critic.requires_grad_(False)
        a_loss, logp_B = actor_loss(obs_z.detach(), self.actor, self.critic, alpha)
        self.critic.requires_grad_(True)
        self.actor_opt.zero_grad(set_to_none=True)
        a_loss.backward()
        self.actor_opt.step()
        self.temperature_and_targets(logp_B, self.sac.tau)
        return torch.stack([c_loss.detach(), a_loss.detach(), alpha, q_mean, -logp_B.detach().mean(),
                            dec_nll.detach(), kl.detach()])

    @torch.no_grad()
    def posterior_mean(self, tau_KT: torch.Tensor) -> torch.Tensor:
        return self.encoder(tau_KT)[0]

    @torch.no_grad()
    def prior_of(self, past_PZ: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The prior of the next episode given the last posterior means (oldest first)."""
        z = self.cfg.latent_dim
        inputs = torch.stack(past_PZ) if past_PZ else torch.zeros(1, z)
        mp, sp = self.prior(inputs[None])
        return mp[0, -1], sp[0, -1]

    MODULES = ("encoder", "decoder", "prior", "actor", "critic", "critic_target")
    OPTIMIZERS = ("model_opt", "actor_opt", "critic_opt", "alpha_opt")

    def state_dict(self) -> dict[str, Any]:
        state = {n: getattr(self, n).state_dict() for n in (*self.MODULES, *self.OPTIMIZERS)}
        return {**state, "log_alpha": self.log_alpha.detach().clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for n in (*self.MODULES, *self.OPTIMIZERS):
            getattr(self, n).load_state_dict(state[n])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])


class LILACAgent(Agent):
    """LILAC acting on ``(s, z^i)``, ``z^i`` drawn from the prior at the episode's first action."""

    name = "lilac"

    def __init__(self, spec: SpaceSpec, sac: SACConfig, cfg: LILACConfig, seed: int) -> None:
        self.spec, self.cfg, self.lcfg = spec, sac, cfg
        self.learner = LILACLearner(spec, sac, cfg)
        self.buffer = SequenceReplay(sac.buffer_size, spec.obs_dim, spec.act_dim, seed)
        self.rng = np.random.default_rng([seed, 0x111AC])
        self.gen = torch.Generator().manual_seed(int(np.random.default_rng([seed, 0x2]).integers(2**62)))
        # Each lifelong stream of episodes (training: explore=True, evaluation: False) keeps the
        # posterior means of its last finished episodes, oldest first.
        self.streams: dict[bool, deque[torch.Tensor]] = {
            True: deque(maxlen=cfg.prior_context), False: deque(maxlen=cfg.prior_context)}
        self.env_steps = 0
        self.updates = 0
        self._episode: list[np.ndarray] = []  # the running episode's transitions
        self._episode_stream: bool | None = None  # which stream it belongs to (set at its first act)
        self._z = np.zeros(cfg.latent_dim, np.float32)
        self._obs: np.ndarray | None = None
        self._act = np.zeros(spec.act_dim, np.float32)
        self._first = True
        self._stats: torch.Tensor | None = None

    # -- acting ------------------------------------------------------------------------------------
    def _close_episode(self) -> None:
        """The finished episode's posterior mean joins its stream's history."""
        if self._episode and self._episode_stream is not None:
            tau = torch.from_numpy(np.stack(self._episode))
            self.streams[self._episode_stream].append(self.learner.posterior_mean(tau))
        self._episode, self._episode_stream = [], None

    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self._close_episode()
        self._obs = np.asarray(obs, np.float32)
        self._first = True

    def act(self, explore: bool = True) -> np.ndarray:
        assert self._obs is not None, "begin_episode() first"
        if self._episode_stream is None:  # the episode's first action: draw its z from the prior
            self._episode_stream = explore
            past = list(self.streams[explore])
            # The prior is trained on past posteriors only; before a stream's first finished
            # episode there are none, and z comes from N(0, I).
            mp, sp = self.learner.prior_of(past) if past else (torch.zeros(self.lcfg.latent_dim),
                                                                 torch.ones(self.lcfg.latent_dim))
            self._z = (rsample(mp, sp, self.gen) if explore else mp).numpy().astype(np.float32)
        if explore and self.env_steps < self.cfg.learning_starts:
            a = self.rng.uniform(-1.0, 1.0, self.spec.act_dim).astype(np.float32)
        else:
            with torch.inference_mode():
                x_1I = torch.from_numpy(np.concatenate([self._obs, self._z]))[None]
                actor = self.learner.actor
                a = (actor.sample(x_1I)[0] if explore else actor.deterministic(x_1I))[0].numpy()
        self._act = a
        return self.spec.to_env_action(a)

    def observe(self, action, reward, next_obs, terminated, truncated, info, learn=True) -> None:  # type: ignore[override]
        next_obs = np.asarray(next_obs, np.float32)
        self._episode.append(np.concatenate([self._obs, self._act, [reward], next_obs]).astype(np.float32))
        if learn:
            self.buffer.add(self._obs, self._act, reward, next_obs, terminated, first=self._first)
            self.env_steps += 1
        self._first = False
        self._obs = next_obs

    # -- learning ----------------------------------------------------------------------------------
    def sample_runs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
        """``C`` runs of up to ``prior_context + 1`` consecutive finished episodes, ``K`` transitions
        drawn from each: ``(tau_CEKT, terminated_CEK, length_CE)``; ``None`` before an episode has
        finished."""
        starts_E, lengths_E = self.buffer.episode_table()
        n = starts_E.shape[0]
        if n == 0:
            return None
        c, k = self.lcfg.chunks, self.lcfg.transitions_per_episode
        e = min(self.lcfg.prior_context + 1, n)
        g = self.buffer.generator
        first_C = torch.randint(0, n - e + 1, (c,), generator=g)
        ep_CE = first_C[:, None] + torch.arange(e)
        offs_CEK = (torch.rand(c, e, k, generator=g) * lengths_E[ep_CE][..., None]).long()
        slot = (starts_E[ep_CE][..., None] + offs_CEK) % self.buffer.capacity
        b = self.buffer
        tau = torch.cat([b.obs[slot], b.act[slot], b.rew[slot][..., None], b.next_obs[slot]], dim=-1)
        return tau, b.terminated[slot], lengths_E[ep_CE].float()

    def update(self) -> None:
        if self.env_steps < self.cfg.learning_starts:
            return
        for _ in range(self.cfg.updates_per_step):
            runs = self.sample_runs()
            if runs is None:
                return
            self._stats = self.learner.update(*runs)
            self.updates += 1

    def stats(self) -> dict[str, float]:
        if self._stats is None:
            return {}
        names = [n if n in SACLearner.STAT_NAMES else f"lilac_{n}" for n in self.learner.STAT_NAMES]
        return {f"train/{k}": v for k, v in zip(names, self._stats.tolist(), strict=True)}

    def state_dict(self) -> dict[str, Any]:
        return {
            "learner": self.learner.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "gen": self.gen.get_state(),
            "streams": {k: [z.clone() for z in v] for k, v in self.streams.items()},
            "episode": [t.copy() for t in self._episode],
            "episode_stream": self._episode_stream,
            "env_steps": self.env_steps,
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.gen.set_state(state["gen"])
        for k, past in state["streams"].items():
            self.streams[k] = deque((z.clone() for z in past), maxlen=self.lcfg.prior_context)
        self._episode = [t.copy() for t in state["episode"]]
        self._episode_stream = state["episode_stream"]
        self.env_steps = int(state["env_steps"])
        self.updates = int(state["updates"])
