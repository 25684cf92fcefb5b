"""``slac``: Stochastic Latent Actor-Critic (Lee, Nagabandi, Abbeel, Levine 2020, arXiv 1907.00953)
on state vectors instead of images.

The sequential latent model has two latents per step, ``z1`` (32-d) and ``z2`` (256-d):

- prior: ``p(z1_1) = N(0, I)``, ``p(z2_1 | z1_1)``, ``p(z1_{t+1} | z2_t, a_t)``,
  ``p(z2_{t+1} | z1_{t+1}, z2_t, a_t)``;
- filtering posterior: ``q(z1_1 | x_1)``, ``q(z1_{t+1} | x_{t+1}, z2_t, a_t)``, and for ``z2`` the
  prior's own conditionals (shared, so ``z2``'s KL is zero);
- decoder ``p(x_t | z1_t, z2_t)`` and reward model ``p(r_t | z_t, a_t, z_{t+1})``, Gaussians.

Model loss over a window of ``seq_len`` transitions (``seq_len + 1`` observations): the negative
log-likelihoods of the observations and rewards plus ``KL(q(z1_t | ...) || p(z1_t | ...))``,
summed over the window and averaged over the batch. The critic ``Q(z_t, a_t)`` (twin, SAC's soft
Bellman target with the env's reward) trains on posterior samples of the window's last two steps;
the actor ``pi(a | x_{t-7:t}, a_{t-7:t-1})`` reads the last 8 observations and 7 actions (steps
before the episode's start repeat its first observation with zero actions). Neither the critic's
nor the actor's gradient reaches the model. Before RL updates the model is pretrained for
``pretrain_steps`` on the random-action data. ``docs/baselines/slac.md`` lists the deviations.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from nsrl.agents.base import Agent, SpaceSpec
from nsrl.agents.baselines.gaussian import gaussian_nll, gaussian_params, kl_diag, rsample
from nsrl.agents.baselines.recurrent import left_align
from nsrl.agents.buffers import Batch
from nsrl.agents.sac import SACConfig, SACLearner
from nsrl.agents.sac_core import SACCore, adam
from nsrl.agents.sac_losses import actor_loss, critic_loss, soft_target
from nsrl.agents.sequence_buffer import SeqBatch, SequenceReplay
from nsrl.errors import UsageError
from nsrl.nn import mlp


@dataclass
class SLACConfig:
    """SLAC's latent model and schedule (the actor-critic's own settings are the ``[sac]`` section)."""

    z1_dim: int = 32
    """Size of ``z1`` (paper: 32)."""
    z2_dim: int = 256
    """Size of ``z2`` (paper: 256)."""
    model_hidden: int = 256
    """Width of the model's 2-layer MLPs (paper: 256)."""
    seq_len: int = 8
    """Transitions per model window (paper: 8); the actor reads ``seq_len`` observations and
    ``seq_len - 1`` actions."""
    model_batch_size: int = 32
    """Windows per model step (paper: 32)."""
    rl_batch_size: int = 256
    """Windows per critic/actor step (paper: 256)."""
    model_lr: float = 1e-4
    """Adam rate of the model (paper: 1e-4)."""
    pretrain_steps: int | None = None
    """Model steps on the random-action data before the RL updates start (paper: 100k for runs of
    millions of steps); ``None`` = a tenth of ``train.steps``, at most 100k."""

    def __post_init__(self) -> None:
        for name in ("z1_dim", "z2_dim", "model_hidden", "seq_len", "model_batch_size", "rl_batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"slac.{name} must be a positive integer, got {value!r}")
        if self.seq_len < 2:
            raise UsageError(f"slac.seq_len must be at least 2, got {self.seq_len}")
        if self.model_lr <= 0 or (self.pretrain_steps is not None and self.pretrain_steps < 0):
            raise UsageError("slac: need model_lr > 0 and pretrain_steps >= 0")


class GaussianNet(nn.Module):
    """A 2-layer MLP to a diagonal Gaussian over ``out_dim``."""

    def __init__(self, in_dim: int, out_dim: int, hidden: int) -> None:
        super().__init__()
        self.net = mlp(in_dim, 2 * out_dim, [hidden, hidden])

    def forward(self, *xs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return gaussian_params(self.net(torch.cat(xs, dim=-1)))


class LatentModel(nn.Module):
    """SLAC's sequential latent variable model on state vectors."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: SLACConfig) -> None:
        super().__init__()
        z1, z2, h = cfg.z1_dim, cfg.z2_dim, cfg.model_hidden
        self.z1_dim, self.z2_dim = z1, z2
        self.z2_first = GaussianNet(z1, z2, h)  # p(z2_1 | z1_1) = q(z2_1 | z1_1)
        self.z1_prior = GaussianNet(z2 + act_dim, z1, h)  # p(z1_{t+1} | z2_t, a_t)
        self.z2_next = GaussianNet(z1 + z2 + act_dim, z2, h)  # p = q(z2_{t+1} | z1_{t+1}, z2_t, a_t)
        self.z1_post_first = GaussianNet(obs_dim, z1, h)  # q(z1_1 | x_1)
        self.z1_post = GaussianNet(obs_dim + z2 + act_dim, z1, h)  # q(z1_{t+1} | x_{t+1}, z2_t, a_t)
        self.decoder = GaussianNet(z1 + z2, obs_dim, h)  # p(x_t | z1_t, z2_t)
        self.reward = GaussianNet(2 * (z1 + z2) + act_dim, 1, h)  # p(r_t | z_t, a_t, z_{t+1})

    def filter(
        self, x_BTO: torch.Tensor, a_BLA: torch.Tensor, with_kl: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior samples ``z_BTZ`` (``z = [z1, z2]``) along ``T = L + 1`` observations and the
        KL of each step's ``z1`` from its prior (``kl_BT``; the first step's prior is N(0, I)).
        ``with_kl=False`` skips the prior (the critic's latents need only the posterior)."""
        T = x_BTO.shape[1]
        mq, sq = self.z1_post_first(x_BTO[:, 0])
        z1 = rsample(mq, sq)
        z2 = rsample(*self.z2_first(z1))
        kls = [kl_diag(mq, sq, torch.zeros_like(mq), torch.ones_like(sq))]
        zs = [torch.cat([z1, z2], -1)]
        for t in range(1, T):
            a = a_BLA[:, t - 1]
            if with_kl:
                mp, sp = self.z1_prior(z2, a)
            mq, sq = self.z1_post(x_BTO[:, t], z2, a)
            if with_kl:
                kls.append(kl_diag(mq, sq, mp, sp))
            z1 = rsample(mq, sq)
            z2 = rsample(*self.z2_next(z1, z2, a))
            zs.append(torch.cat([z1, z2], -1))
        kl_BT = torch.stack(kls, 1) if with_kl else torch.zeros(x_BTO.shape[:2])
        return torch.stack(zs, 1), kl_BT

    def loss(self, seq: SeqBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(loss, obs_nll, reward_nll, kl)`` on left-aligned windows (padded steps masked)."""
        x_BTO = torch.cat([seq.obs_BLO[:, :1], seq.next_obs_BLO], dim=1)
        mask_BL = seq.mask_BL
        mask_BT = torch.cat([torch.ones_like(mask_BL[:, :1]), mask_BL], dim=1)
        z_BTZ, kl_BT = self.filter(x_BTO, seq.act_BLA)
        obs_nll_BT = gaussian_nll(x_BTO, *self.decoder(z_BTZ))
        r_mean, r_std = self.reward(z_BTZ[:, :-1], seq.act_BLA, z_BTZ[:, 1:])
        rew_nll_BL = gaussian_nll(seq.rew_BL[..., None], r_mean, r_std)
        B = x_BTO.shape[0]
        obs_nll = (obs_nll_BT * mask_BT).sum() / B
        rew_nll = (rew_nll_BL * mask_BL).sum() / B
        kl = (kl_BT * mask_BT).sum() / B
        return obs_nll + rew_nll + kl, obs_nll, rew_nll, kl


def actor_history(obs_BLO: torch.Tensor, next_obs_BLO: torch.Tensor, act_BLA: torch.Tensor) -> torch.Tensor:
    """The actor's input after a right-aligned window: its last ``L`` observations and ``L - 1``
    actions, flattened (padding already repeats the first observation with zero actions)."""
    x = torch.cat([obs_BLO[:, 1:], next_obs_BLO[:, -1:]], dim=1)
    return torch.cat([x.flatten(1), act_BLA[:, 1:].flatten(1)], dim=1)


class SLACLearner(SACCore):
    """The latent model, the critic on latents, the actor on histories, and their updates."""

    STAT_NAMES = (*SACLearner.STAT_NAMES, "obs_nll", "reward_nll", "kl")

    def __init__(self, spec: SpaceSpec, sac: SACConfig, cfg: SLACConfig) -> None:
        self.sac, self.cfg = sac, cfg
        self.model = LatentModel(spec.obs_dim, spec.act_dim, cfg)
        z = cfg.z1_dim + cfg.z2_dim
        hist = cfg.seq_len * spec.obs_dim + (cfg.seq_len - 1) * spec.act_dim
        super().__init__(hist, z, spec.act_dim, sac)
        self.model_opt = adam(self.model.parameters(), cfg.model_lr)
        self._model_stats = torch.zeros(3)

    def model_step(self, seq: SeqBatch) -> None:
        loss, obs_nll, rew_nll, kl = self.model.loss(left_align(seq))
        self.model_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.model_opt.step()
        self._model_stats = torch.stack([obs_nll.detach(), rew_nll.detach(), kl.detach()])

    def rl_step(self, seq: SeqBatch) -> torch.Tensor:
        """Critic and actor on right-aligned windows; latents from the (frozen) model's filter."""
        aligned = left_align(seq)
        with torch.no_grad():
            x_BTO = torch.cat([aligned.obs_BLO[:, :1], aligned.next_obs_BLO], dim=1)
            z_BTZ = self.model.filter(x_BTO, aligned.act_BLA, with_kl=False)[0]
            n_B = aligned.mask_BL.sum(1).long()  # valid transitions; the last is index n - 1
            rows = torch.arange(z_BTZ.shape[0])
            z_t, z_next = z_BTZ[rows, n_B - 1], z_BTZ[rows, n_B]
        h_next = actor_history(seq.obs_BLO, seq.next_obs_BLO, seq.act_BLA)
        batch = Batch(z_t, seq.act_BLA[:, -1], seq.rew_BL[:, -1], z_next, seq.terminated_BL[:, -1])
        alpha = self.log_alpha.detach().exp()
        target_B = soft_target(batch, self.actor, self.critic_target, alpha, self.sac.gamma,
                               policy_next_obs_BO=h_next)
        c_loss, q_mean = critic_loss(batch, self.critic, target_B)
        self.critic_opt.zero_grad(set_to_none=True)
        c_loss.backward()
        self.critic_opt.step()

        self.critic.requires_grad_(False)
        a_loss, logp_B = actor_loss(h_next, self.actor, self.critic, alpha, critic_obs_BO=z_next)
        self.critic.requires_grad_(True)
        self.actor_opt.zero_grad(set_to_none=True)
        a_loss.backward()
        self.actor_opt.step()
        self.temperature_and_targets(logp_B, self.sac.tau)
        return torch.cat([torch.stack([c_loss.detach(), a_loss.detach(), alpha, q_mean,
                                       -logp_B.detach().mean()]), self._model_stats])

    MODULES = ("model", "actor", "critic", "critic_target")
    OPTIMIZERS = ("model_opt", "actor_opt", "critic_opt", "alpha_opt")

    def state_dict(self) -> dict[str, Any]:
        state = {n: getattr(self, n).state_dict() for n in (*self.MODULES, *self.OPTIMIZERS)}
        extra = {"log_alpha": self.log_alpha.detach().clone(), "model_stats": self._model_stats.clone()}
        return {**state, **extra}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for n in (*self.MODULES, *self.OPTIMIZERS):
            getattr(self, n).load_state_dict(state[n])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self._model_stats = state["model_stats"].clone()


class SLACAgent(Agent):
    """SLAC: model and critic learn from replayed windows; the actor acts on its recent history."""

    name = "slac"

    def __init__(
        self, spec: SpaceSpec, sac: SACConfig, cfg: SLACConfig, seed: int, train_steps: int
    ) -> None:
        self.spec, self.cfg, self.scfg = spec, sac, cfg
        self.pretrain_steps = (
            cfg.pretrain_steps if cfg.pretrain_steps is not None else min(100_000, train_steps // 10)
        )
        self.learner = SLACLearner(spec, sac, cfg)
        self.buffer = SequenceReplay(sac.buffer_size, spec.obs_dim, spec.act_dim, seed)
        self.rng = np.random.default_rng([seed, 0x51AC])
        self.env_steps = 0
        self.updates = 0
        self.pretrained = False
        L = cfg.seq_len
        self._obs_hist: deque[np.ndarray] = deque(maxlen=L)
        self._act_hist: deque[np.ndarray] = deque(maxlen=L - 1)
        self._obs: np.ndarray | None = None
        self._act = np.zeros(spec.act_dim, np.float32)
        self._first = True
        self._stats: torch.Tensor | None = None

    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self._obs = np.asarray(obs, np.float32)
        L = self.scfg.seq_len
        self._obs_hist.extend([self._obs] * L)  # steps before the start repeat the first observation
        self._act_hist.extend([np.zeros(self.spec.act_dim, np.float32)] * (L - 1))
        self._first = True

    def act(self, explore: bool = True) -> np.ndarray:
        assert self._obs is not None, "begin_episode() first"
        if explore and self.env_steps < self.cfg.learning_starts:
            a = self.rng.uniform(-1.0, 1.0, self.spec.act_dim).astype(np.float32)
        else:
            with torch.inference_mode():
                h = np.concatenate([np.concatenate(self._obs_hist), np.concatenate(self._act_hist)])
                h_1H = torch.from_numpy(h.astype(np.float32))[None]
                actor = self.learner.actor
                a = (actor.sample(h_1H)[0] if explore else actor.deterministic(h_1H))[0].numpy()
        self._act = a
        return self.spec.to_env_action(a)

    def observe(self, action, reward, next_obs, terminated, truncated, info, learn=True) -> None:  # type: ignore[override]
        next_obs = np.asarray(next_obs, np.float32)
        if learn:
            self.buffer.add(self._obs, self._act, reward, next_obs, terminated, first=self._first)
            self.env_steps += 1
        self._first = False
        self._obs = next_obs
        self._obs_hist.append(next_obs)
        self._act_hist.append(self._act)

    def update(self) -> None:
        cfg = self.scfg
        if self.env_steps < self.cfg.learning_starts or len(self.buffer) < cfg.model_batch_size:
            return
        if not self.pretrained:  # SLAC: the model first learns alone on the random-action data
            for _ in range(self.pretrain_steps):
                self.learner.model_step(self.buffer.sample(cfg.model_batch_size, cfg.seq_len))
            self.pretrained = True
        for _ in range(self.cfg.updates_per_step):
            self.learner.model_step(self.buffer.sample(cfg.model_batch_size, cfg.seq_len))
            self._stats = self.learner.rl_step(self.buffer.sample(cfg.rl_batch_size, cfg.seq_len))
            self.updates += 1

    def stats(self) -> dict[str, float]:
        if self._stats is None:
            return {}
        names = [n if n in SACLearner.STAT_NAMES else f"slac_{n}" for n in self.learner.STAT_NAMES]
        return {f"train/{k}": v for k, v in zip(names, self._stats.tolist(), strict=True)}

    def state_dict(self) -> dict[str, Any]:
        return {
            "learner": self.learner.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "env_steps": self.env_steps,
            "updates": self.updates,
            "pretrained": self.pretrained,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.env_steps = int(state["env_steps"])
        self.updates = int(state["updates"])
        self.pretrained = bool(state["pretrained"])
