import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

#: Small networks and an early start keep CLI runs to seconds.
FAST = ["--set", "sac.hidden_sizes=[32, 32]", "--set", "sac.batch_size=32",
        "--set", "sac.learning_starts=100", "--threads", "1"]
PENDULUM = ["--env", "Pendulum-v1", "--hidden", "m=0.5:2.0"]


def nsrl(*args, check=True, **kw) -> subprocess.CompletedProcess:
    """Run the CLI in a subprocess, as a user would."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    proc = subprocess.run([sys.executable, "-m", "nsrl.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"nsrl {args} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture
def tmp_runs(tmp_path: Path) -> Path:
    return tmp_path


def rollout(env: gym.Env, actions: np.ndarray, seed: int = 0) -> np.ndarray:
    """Observations of one seeded episode under fixed actions (stops early if it ends)."""
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, _, terminated, truncated, _ = env.step(a)
        out.append(obs)
        if terminated or truncated:
            break
    return np.asarray(out)


def check_makes_resets_and_steps(env_id: str, steps: int = 10) -> None:
    """``gymnasium.make(env_id)`` resets into its observation space and steps with finite rewards."""
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.action_space.seed(0)
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert obs.shape == env.observation_space.shape and np.isfinite(reward)
        if terminated or truncated:
            env.reset()
    env.close()
