"""The Python API on envs it did not make: instances, and callables that go through gymnasium.make."""

import csv
import os
import runpy
import signal
import subprocess
import sys
import textwrap
import time

import gymnasium as gym
import pytest

import nsrl
from nsrl.errors import UsageError

FAST = {"hidden_sizes": [16], "batch_size": 16, "learning_starts": 50}

# A toolkit's env reached through gymnasium.make: the NonStationary wrapper sits under
# gymnasium's own layers (OrderEnforcing, PassiveEnvChecker), not at the outside.
SCRIPT = textwrap.dedent(
    """
    import sys
    import gymnasium as gym
    import nsrl

    gym.register("apitest/PendulumMass-v0", entry_point=lambda: nsrl.make_env(
        "Pendulum-v1", hidden=["m=0.5:2.0"], dynamics="high", uncertainty="high"))
    make = lambda: gym.make("apitest/PendulumMass-v0")
    mode, out = sys.argv[1], sys.argv[2]
    fast = {"hidden_sizes": [16], "batch_size": 16, "learning_starts": 50}
    if mode == "train":
        nsrl.train(make, agent="oracle", steps=1000, seed=5, out=out, sac=fast,
                   train={"checkpoint_every": 200, "threads": 1})
    else:
        nsrl.resume(out, env=make)
    """
)


def in_process(script, *args):
    """``python SCRIPT ARGS`` in this process (no torch import to pay), its torch state put back."""
    import torch

    saved = sys.argv, torch.get_num_threads(), torch.get_rng_state()
    sys.argv = [str(script), *map(str, args)]
    try:
        runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv = saved[0]
        torch.set_num_threads(saved[1])
        torch.set_rng_state(saved[2])


def table(run):
    with open(run / "metrics.csv", newline="") as f:
        return [(r["step"], r["episode"], r["return"]) for r in csv.DictReader(f)]


def test_resume_after_sigkill_through_the_api_with_a_gym_make_callable(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    a, c = tmp_path / "a", tmp_path / "c"
    in_process(script, "train", a)  # the uninterrupted run; only the killed one needs a process
    proc = subprocess.Popen([sys.executable, script, "train", c], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while not list((c / "checkpoints").glob("step_*.pt")) and time.time() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        assert proc.poll() is None, "run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert len(table(c)) < len(table(a))
    in_process(script, "resume", c)
    # The hidden process's state was found under gymnasium's wrappers and restored: the oracle
    # sees the same mass sequence, so the resumed run equals the uninterrupted one.
    assert table(c) == table(a)


def test_env_instance_with_evaluation_is_refused_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    instance = nsrl.make_env("Pendulum-v1", hidden=["m=0.5:2"])
    with pytest.raises(UsageError, match="evaluation during training needs a second env"):
        nsrl.train(instance, steps=300, out=out, sac=FAST, train={"eval_every": 100})
    assert not out.exists()


def test_env_instance_cannot_fit_a_tde(tmp_path):
    out = tmp_path / "run"
    instance = nsrl.make_env("Pendulum-v1", hidden=["m=0.5:2"])
    with pytest.raises(UsageError, match="fitting a TDE needs fresh envs"):
        nsrl.train(instance, agent="tde", steps=300, out=out, sac=FAST)
    assert not out.exists()


def test_env_instance_trains_and_a_callable_evaluates_during_training(tmp_path):
    run = nsrl.train(gym.make("Pendulum-v1"), steps=250, out=tmp_path / "obj", sac=FAST,
                     train={"threads": 1})
    assert len(table(run)) == 1
    make = lambda: nsrl.make_env("Pendulum-v1", hidden=["m=0.5:2"])  # noqa: E731
    run = nsrl.train(make, agent="oracle", steps=400, out=tmp_path / "call", sac=FAST,
                     train={"eval_every": 200, "eval_episodes": 1, "threads": 1})
    with open(run / "metrics.csv", newline="") as f:
        phases = [r["phase"] for r in csv.DictReader(f)]
    assert phases.count("eval") == 2 and phases.count("train") == 2
    assert "<callable" in (run / "config.toml").read_text()
    summary = nsrl.evaluate(run, episodes=2, env=make)
    assert summary["agent"] == "oracle" and len(summary["returns"]) == 2


def test_a_run_with_evaluation_can_be_evaluated_on_an_env_instance(tmp_path):
    make = lambda: nsrl.make_env("Pendulum-v1", hidden=["m=0.5:2"])  # noqa: E731
    run = nsrl.train(make, steps=200, out=tmp_path / "r", sac=FAST,
                     train={"eval_every": 200, "eval_episodes": 1, "threads": 1})
    summary = nsrl.evaluate(run, episodes=1, env=make())  # evaluating trains nothing: one env is enough
    assert len(summary["returns"]) == 1
