import contextlib
import io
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


def nsrl(*args, check=True) -> subprocess.CompletedProcess:
    """Run the CLI as a user would, through its entry point ``main(argv)``, in this process (a
    subprocess per call would pay a torch import each time): exit status, stdout and stderr as
    a subprocess would give them. ``nsrl_process`` below is the real subprocess."""
    import torch

    from nsrl.cli.main import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    saved_argv = sys.argv
    # What a run sets process-wide (configure_torch, the seed): put back afterwards, so that the
    # tests after it see the process as a fresh one would.
    torch_state = (torch.get_num_threads(), torch.get_float32_matmul_precision(),
                   torch.backends.mkldnn.matmul.fp32_precision, torch.get_rng_state())
    sys.argv = ["nsrl", *argv]  # what provenance records as the command line
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:  # argparse's --help
                code = e.code if isinstance(e.code, int) else 0
    finally:
        sys.argv = saved_argv
        torch.set_num_threads(torch_state[0])
        torch.set_float32_matmul_precision(torch_state[1])
        torch.backends.mkldnn.matmul.fp32_precision = torch_state[2]
        torch.set_rng_state(torch_state[3])
    proc = subprocess.CompletedProcess(["nsrl", *argv], code, out.getvalue(), err.getvalue())
    if check and proc.returncode != 0:
        raise AssertionError(f"nsrl {args} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture
def sweep_in_process(monkeypatch):
    """A sweep's runs through ``main(argv)`` in this process, one at a time, instead of one ``nsrl
    train`` process each (``--workers 1`` only). The real processes are tested by test_sweep's
    kill test and the Ray test."""
    from nsrl.experiments.sweep import local

    def train_once(run):
        p = nsrl(*local.train_argv(run), check=False)
        return p.returncode, local.last_line(p.stderr)

    def train_pack_once(runs):
        from nsrl.errors import UsageError
        from nsrl.experiments.sweep import pack_worker

        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                code = pack_worker.main([str(a) for r in runs for a in (r.config_file, r.out)])
        except UsageError as e:
            code, err = 2, io.StringIO(f"nsrl: error: {e}")
        return code, local.last_line(err.getvalue())

    monkeypatch.setattr(local, "train_once", train_once)
    monkeypatch.setattr(local, "train_pack_once", train_pack_once)


def nsrl_process(*args, check=True, **kw) -> subprocess.CompletedProcess:
    """Run the CLI in a subprocess (``python -m nsrl.cli``)."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    proc = subprocess.run([sys.executable, "-m", "nsrl.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"nsrl {args} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def committed_files(*patterns: str) -> list[Path]:
    """The checkout's committed files (matching git pathspecs ``patterns``); skips outside git."""
    root = Path(__file__).resolve().parents[1]
    listed = subprocess.run(["git", "ls-files", "-z", *patterns], cwd=root, capture_output=True, text=True)
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    return [root / name for name in listed.stdout.split("\0") if name]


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
