"""``lstm-sac``: SAC whose actor and critic read the recent history through recurrent encoders.

The generic answer to a partially observed task (Ni, Eysenbach, Salakhutdinov 2022, "Recurrent
model-free RL can be a strong baseline for many POMDPs"): the policy and the Q-functions see
``f_t = [h_t, s_t]``, where ``h_t`` is a GRU's (or LSTM's) state after reading
``x_k = (s_k, a_{k-1}, r_{k-1})`` for the last ``seq_len`` steps of the episode, from a zero state.
As in Ni et al., actor and critic have separate encoders, each trained by its own loss (the actor
never moves the critic's encoder), and the critic's target has a Polyak copy of its encoder.

Training replays windows of ``seq_len`` consecutive steps (:class:`~nsrl.agents.sequence_buffer.
SequenceReplay`); the losses are SAC's (:mod:`nsrl.agents.sac_losses`) on the last
``seq_len - burn_in`` steps of each window, the ``burn_in`` steps before only warm the state (the
usual burn-in approximation, as in R2D2). A window is left-aligned at its episode's start when
the episode began inside it. The window's last step reads exactly the history the policy acts on
(the last ``seq_len`` inputs, from a zero state); the earlier loss steps read shorter histories
that start mid-episode, and each step's successor reads one input more.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from nsrl.agents.base import Agent, SpaceSpec
from nsrl.agents.buffers import Batch
from nsrl.agents.sac import SACConfig, SACLearner
from nsrl.agents.sac_core import SACCore
from nsrl.agents.sac_losses import actor_loss, critic_loss, soft_target
from nsrl.agents.sequence_buffer import SeqBatch, SequenceReplay
from nsrl.errors import UsageError


@dataclass
class RecurrentConfig:
    """The recurrent encoders of ``lstm-sac`` (everything else is the ``[sac]`` section)."""

    cell: str = "lstm"
    """``lstm`` or ``gru`` (on a CPU, torch's LSTM trains faster than its GRU here)."""
    hidden: int = 128
    """Size of the recurrent state ``h`` (Ni et al. 2022 use 128 in most tasks)."""
    embed: int = 128
    """Width of the ReLU layer that embeds ``(s, a_prev, r_prev)`` before the recurrent cell."""
    seq_len: int = 32
    """Steps of history the actor and the critic read (the replayed window's length)."""
    burn_in: int = 16
    """First steps of each replayed window that only warm the recurrent state (no loss)."""
    batch_size: int = 16
    """Windows per gradient step: ``batch_size * (seq_len - burn_in)`` steps get a loss
    (256 by default, SAC's batch)."""

    def __post_init__(self) -> None:
        if self.cell not in ("gru", "lstm"):
            raise UsageError(f"recurrent.cell must be gru|lstm, got {self.cell!r}")
        for name in ("hidden", "embed", "seq_len", "batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"recurrent.{name} must be a positive integer, got {value!r}")
        if not 0 <= self.burn_in < self.seq_len:
            raise UsageError(f"recurrent.burn_in must be in [0, seq_len), got {self.burn_in}")


class HistoryEncoder(nn.Module):
    """``x_BLI -> f_BLF = [h_BLH, s_BLO]``: a recurrent state over the inputs, plus the current
    observation (the first ``obs_dim`` inputs), as Ni et al. feed their heads."""

    def __init__(self, obs_dim: int, in_dim: int, cfg: RecurrentConfig) -> None:
        super().__init__()
        self.obs_dim = obs_dim
        self.embed = nn.Sequential(nn.Linear(in_dim, cfg.embed), nn.ReLU())
        rnn = nn.GRU if cfg.cell == "gru" else nn.LSTM
        self.rnn = rnn(cfg.embed, cfg.hidden, batch_first=True)
        self.out_dim = cfg.hidden + obs_dim

    def forward(self, x_BLI: torch.Tensor) -> torch.Tensor:
        h_BLH, _ = self.rnn(self.embed(x_BLI))
        return torch.cat([h_BLH, x_BLI[..., : self.obs_dim]], dim=-1)


def left_align(seq: SeqBatch) -> SeqBatch:
    """Shift each window so that its valid steps start at index 0 (the padding moves to the end)."""
    mask_BL = seq.mask_BL
    L = mask_BL.shape[1]
    shift_B = L - mask_BL.sum(1).long()
    src_BL = (torch.arange(L)[None] + shift_B[:, None]).clamp(max=L - 1)
    keep_BL = torch.arange(L)[None] < (L - shift_B)[:, None]

    def take(x: torch.Tensor) -> torch.Tensor:
        idx = src_BL if x.dim() == 2 else src_BL[..., None].expand(-1, -1, x.shape[-1])
        out = torch.gather(x, 1, idx)
        k = keep_BL if x.dim() == 2 else keep_BL[..., None]
        return out * k

    return SeqBatch(
        take(seq.obs_BLO), take(seq.act_BLA), take(seq.rew_BL), take(seq.next_obs_BLO),
        take(seq.terminated_BL), keep_BL.float(), take(seq.prev_act_BLA), take(seq.prev_rew_BL),
    )


def history_inputs(seq: SeqBatch) -> torch.Tensor:
    """``x_B(L+1)I`` of a left-aligned window: ``x_0 = (s_0, a_{-1}, r_{-1})`` and
    ``x_{j+1} = (s'_j, a_j, r_j)``, so step ``j`` reads ``x_0..x_j`` and its successor ``x_0..x_{j+1}``."""
    first = torch.cat([seq.obs_BLO[:, :1], seq.prev_act_BLA[:, :1], seq.prev_rew_BL[:, :1, None]], dim=-1)
    rest = torch.cat([seq.next_obs_BLO, seq.act_BLA, seq.rew_BL[..., None]], dim=-1)
    return torch.cat([first, rest], dim=1)


class RecurrentSACLearner(SACCore):
    """Encoders, SAC heads on their features, optimizers, and one gradient step on windows."""

    STAT_NAMES = SACLearner.STAT_NAMES

    def __init__(self, spec: SpaceSpec, sac: SACConfig, rec: RecurrentConfig) -> None:
        self.sac, self.rec = sac, rec
        in_dim = spec.obs_dim + spec.act_dim + 1
        self.actor_enc = HistoryEncoder(spec.obs_dim, in_dim, rec)
        self.critic_enc = HistoryEncoder(spec.obs_dim, in_dim, rec)
        self.critic_enc_target = HistoryEncoder(spec.obs_dim, in_dim, rec)
        self.critic_enc_target.load_state_dict(self.critic_enc.state_dict())
        self.critic_enc_target.requires_grad_(False)
        f = self.actor_enc.out_dim
        super().__init__(f, f, spec.act_dim, sac, actor_also=self.actor_enc.parameters(),
                         critic_also=self.critic_enc.parameters(),
                         target_also=self.critic_enc_target.parameters())

    def loss_mask(self, seq: SeqBatch) -> torch.Tensor:
        """``B x L`` booleans: the valid steps after the burn-in (the last ``seq_len - burn_in``
        valid steps of each window)."""
        n_B = seq.mask_BL.sum(1)
        j_L = torch.arange(seq.mask_BL.shape[1])
        first_B = n_B - (self.rec.seq_len - self.rec.burn_in)
        return (j_L[None] < n_B[:, None]) & (j_L[None] >= first_B[:, None])

    def update(self, seq: SeqBatch) -> torch.Tensor:
        """One step on left-aligned windows; returns SAC's stats."""
        x = history_inputs(seq)
        m = self.loss_mask(seq)
        f_pi = self.actor_enc(x)  # B, L+1, F
        f_q = self.critic_enc(x)
        with torch.no_grad():
            f_q_target = self.critic_enc_target(x)
        alpha = self.log_alpha.detach().exp()
        batch = Batch(f_q[:, :-1][m], seq.act_BLA[m], seq.rew_BL[m], f_q_target[:, 1:][m],
                      seq.terminated_BL[m])
        target_B = soft_target(batch, self.actor, self.critic_target, alpha, self.sac.gamma,
                               policy_next_obs_BO=f_pi[:, 1:][m].detach())
        c_loss, q_mean = critic_loss(batch, self.critic, target_B)
        self.critic_opt.zero_grad(set_to_none=True)
        c_loss.backward()
        self.critic_opt.step()

        self.critic.requires_grad_(False)
        a_loss, logp_B = actor_loss(f_pi[:, :-1][m], self.actor, self.critic, alpha,
                                    critic_obs_BO=f_q[:, :-1][m].detach())
        self.critic.requires_grad_(True)
        self.actor_opt.zero_grad(set_to_none=True)
        a_loss.backward()
        self.actor_opt.step()

        self.temperature_and_targets(logp_B, self.sac.tau)
        return torch.stack([c_loss.detach(), a_loss.detach(), alpha, q_mean, -logp_B.detach().mean()])

    MODULES = ("actor_enc", "critic_enc", "critic_enc_target", "actor", "critic", "critic_target")
    OPTIMIZERS = ("actor_opt", "critic_opt", "alpha_opt")

    def state_dict(self) -> dict[str, Any]:
        state = {name: getattr(self, name).state_dict() for name in (*self.MODULES, *self.OPTIMIZERS)}
        return {**state, "log_alpha": self.log_alpha.detach().clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in (*self.MODULES, *self.OPTIMIZERS):
            getattr(self, name).load_state_dict(state[name])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])


class RecurrentSACAgent(Agent):
    """``lstm-sac``: acts on the actor encoder's features of the episode's last ``seq_len`` steps."""

    name = "lstm-sac"

    def __init__(self, spec: SpaceSpec, sac: SACConfig, rec: RecurrentConfig, seed: int) -> None:
        self.spec, self.cfg, self.rec = spec, sac, rec
        self.learner = RecurrentSACLearner(spec, sac, rec)
        self.buffer = SequenceReplay(sac.buffer_size, spec.obs_dim, spec.act_dim, seed)
        self.rng = np.random.default_rng([seed, 0x2EC])
        self.env_steps = 0
        self.updates = 0
        self._history: deque[np.ndarray] = deque(maxlen=rec.seq_len)
        self._obs: np.ndarray | None = None
        self._act = np.zeros(spec.act_dim, dtype=np.float32)
        self._first = True
        self._stats: torch.Tensor | None = None

    def _input(self, obs: np.ndarray, prev_act: np.ndarray, prev_rew: float) -> np.ndarray:
        obs = np.asarray(obs, np.float32).reshape(-1)
        return np.concatenate([obs, prev_act, [prev_rew]]).astype(np.float32)

    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self._obs = np.asarray(obs, np.float32)
        self._history.clear()
        self._history.append(self._input(obs, np.zeros(self.spec.act_dim, np.float32), 0.0))
        self._first = True

    def act(self, explore: bool = True) -> np.ndarray:
        assert self._history, "begin_episode() first"
        if explore and self.env_steps < self.cfg.learning_starts:
            a = self.rng.uniform(-1.0, 1.0, self.spec.act_dim).astype(np.float32)
        else:
            with torch.inference_mode():
                x_1LI = torch.from_numpy(np.stack(self._history)).unsqueeze(0)
                f_1F = self.learner.actor_enc(x_1LI)[:, -1]
                actor = self.learner.actor
                a = (actor.sample(f_1F)[0] if explore else actor.deterministic(f_1F))[0].numpy()
        self._act = a
        return self.spec.to_env_action(a)

    def observe(self, action, reward, next_obs, terminated, truncated, info, learn=True) -> None:  # type: ignore[override]
        if learn:
            self.buffer.add(self._obs, self._act, reward, next_obs, terminated, first=self._first)
            self.env_steps += 1
        self._first = False
        self._obs = np.asarray(next_obs, np.float32)
        self._history.append(self._input(next_obs, self._act, float(reward)))

    def update(self) -> None:
        if self.env_steps < self.cfg.learning_starts or len(self.buffer) < self.rec.batch_size:
            return
        for _ in range(self.cfg.updates_per_step):
            seq = left_align(self.buffer.sample(self.rec.batch_size, self.rec.seq_len))
            self._stats = self.learner.update(seq)
            self.updates += 1

    def stats(self) -> dict[str, float]:
        if self._stats is None:
            return {}
        values = self._stats.tolist()
        return {f"train/{k}": v for k, v in zip(self.learner.STAT_NAMES, values, strict=True)}

    def state_dict(self) -> dict[str, Any]:
        return {
            "learner": self.learner.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "env_steps": self.env_steps,
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.env_steps = int(state["env_steps"])
        self.updates = int(state["updates"])
