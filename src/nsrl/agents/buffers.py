"""A preallocated replay buffer of torch tensors (no per-sample Python objects)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch


@dataclass
class Batch:
    obs_BO: torch.Tensor
    act_BA: torch.Tensor
    rew_B: torch.Tensor
    next_obs_BO: torch.Tensor
    terminated_B: torch.Tensor  # 1.0 where s' is terminal (not merely truncated)

    def map(self, fn: Callable[[torch.Tensor], torch.Tensor]) -> Batch:
        """``fn`` applied to every field (e.g. ``t.unsqueeze(0)``: a one-seed batch with a seed axis)."""
        return Batch(*(fn(getattr(self, f.name)) for f in fields(self)))

    @staticmethod
    def stack(batches: list[Batch]) -> Batch:
        """Seeds' batches as one, the seeds on the first axis of every field."""
        return Batch(*(torch.stack([getattr(b, f.name) for b in batches]) for f in fields(Batch)))


class ReplayBuffer:
    """Ring buffer of ``(s, a, r, s', terminated)``; sampling uses its own seeded generator.

    ``terminated`` is stored, ``truncated`` is not: a time-limit cut still bootstraps from ``s'``.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, seed: int, device: str = "cpu") -> None:
        if capacity <= 0:
            raise ValueError("replay buffer capacity must be positive")
        self.capacity = int(capacity)
        self.device = torch.device(device)
        self.obs = torch.zeros(self.capacity, obs_dim, device=self.device)
        self.next_obs = torch.zeros(self.capacity, obs_dim, device=self.device)
        self.act = torch.zeros(self.capacity, act_dim, device=self.device)
        self.rew = torch.zeros(self.capacity, device=self.device)
        self.terminated = torch.zeros(self.capacity, device=self.device)
        self.ptr = 0
        self.size = 0
        self.generator = torch.Generator().manual_seed(int(seed))  # on the CPU: the same draws everywhere

    def add(
        self, obs: np.ndarray, act: np.ndarray, rew: float, next_obs: np.ndarray, terminated: bool
    ) -> None:
        i = self.ptr
        self.obs[i] = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        self.act[i] = torch.from_numpy(np.asarray(act, dtype=np.float32))
        self.next_obs[i] = torch.from_numpy(np.asarray(next_obs, dtype=np.float32))
        self.rew[i] = float(rew)
        self.terminated[i] = float(terminated)
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        idx = torch.randint(0, self.size, (batch_size,), generator=self.generator).to(self.device)
        return Batch(
            self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx], self.terminated[idx]
        )

    def __len__(self) -> int:
        return self.size

    # Only the filled part is saved, in ring order, so a checkpoint scales with the data held.
    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {
            "ptr": self.ptr,
            "size": n,
            "obs": self.obs[:n].clone(),
            "next_obs": self.next_obs[:n].clone(),
            "act": self.act[:n].clone(),
            "rew": self.rew[:n].clone(),
            "terminated": self.terminated[:n].clone(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        if n > self.capacity or state["obs"].shape[1:] != self.obs.shape[1:]:
            raise ValueError("checkpointed replay buffer does not fit this buffer's shape")
        for name in ("obs", "next_obs", "act", "rew", "terminated"):
            getattr(self, name)[:n] = state[name]
        self.ptr, self.size = int(state["ptr"]), n
        self.generator.set_state(state["generator"])
