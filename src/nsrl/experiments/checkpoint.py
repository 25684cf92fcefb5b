"""Complete, atomic checkpoints of a run (agent, envs, RNGs, counters)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from nsrl.envs.nonstationary import find_nonstationary

FORMAT_VERSION = 1
KEEP = 2  # checkpoints kept on disk; older ones are removed after a successful write


def env_state(env: gym.Env) -> dict[str, Any]:
    """What an env carries between episodes: its RNG and the hidden process."""
    state: dict[str, Any] = {"np_random": env.unwrapped.np_random.bit_generator.state}
    wrapper = find_nonstationary(env)  # under any wrappers gymnasium.make or a toolkit added
    if wrapper is not None:
        state["hidden"] = wrapper.state_dict()
    return state


def load_env_state(env: gym.Env, state: dict[str, Any]) -> None:
    rng = np.random.default_rng()
    rng.bit_generator.state = state["np_random"]
    env.unwrapped.np_random = rng
    wrapper = find_nonstationary(env)
    if "hidden" in state and wrapper is not None:
        wrapper.load_state_dict(state["hidden"])


def checkpoint_path(folder: Path, step: int) -> Path:
    return folder / f"step_{step:010d}.pt"


def save_checkpoint(folder: Path, step: int, payload: dict[str, Any]) -> Path:
    """Write ``payload`` to ``folder/step_N.pt`` via a temp file and an atomic rename."""
    folder.mkdir(parents=True, exist_ok=True)
    path = checkpoint_path(folder, step)
    tmp = path.with_suffix(".pt.tmp")
    torch.save({"format": FORMAT_VERSION, **payload}, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    for old in list_checkpoints(folder)[:-KEEP]:
        old.unlink(missing_ok=True)
    return path


def list_checkpoints(folder: Path) -> list[Path]:
    return sorted(folder.glob("step_*.pt")) if folder.is_dir() else []


def latest_step(folder: Path) -> int | None:
    """The env step of the newest checkpoint in ``folder`` (``None`` without one)."""
    ckpts = list_checkpoints(folder)
    return int(ckpts[-1].stem.split("_")[1]) if ckpts else None


def load_latest(folder: Path) -> dict[str, Any] | None:
    """The newest checkpoint that loads (a torn write is never visible thanks to the rename)."""
    for path in reversed(list_checkpoints(folder)):
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
        except (OSError, RuntimeError, EOFError):
            continue
        if state.get("format") == FORMAT_VERSION:
            return state
    return None
