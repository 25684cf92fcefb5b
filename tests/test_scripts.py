"""The diagnostic scripts and benchmarks the README quotes: they run, and refuse bad input in one line."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import FAST, PENDULUM, nsrl

ROOT = Path(__file__).resolve().parents[1]


def script(path: str, *args, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(ROOT / path), *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"{path} {args} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def bin_counts(text: str) -> list[int]:
    return [int(n) for n in re.findall(r"\((\d+) episodes\)", text)]


def test_return_by_hidden_bins_every_episode_of_a_run_and_of_the_zero_action(tmp_path):
    run = tmp_path / "run"
    nsrl("train", *PENDULUM, "--dynamics", "0", "--set", "env.reset_each_episode=true", "--steps", 300,
         "--seed", 0, "--out", run, "--eval-every", 300, "--eval-episodes", 1, *FAST)
    out = script("scripts/return_by_hidden.py", run, "--episodes", 5, "--bins", 3).stdout
    assert "(sac), by m" in out
    counts = bin_counts(out)
    assert len(counts) == 3 and sum(counts) == 5  # every episode lands in one bin of [0.5, 2.0]
    zero = script("scripts/return_by_hidden.py", run, "--zero", "--episodes", 4, "--bins", 2).stdout
    assert "zero action on Pendulum-v1, by m" in zero and sum(bin_counts(zero)) == 4


def test_scripts_refuse_bad_input_in_one_line(tmp_path):
    cases = [
        ("scripts/return_by_hidden.py", [tmp_path / "nope"], "not found"),
        ("scripts/return_by_hidden.py", [tmp_path, "--bins", 0], "--bins must be >= 1"),
        ("benchmarks/hidden_in_obs.py", ["--env-kwarg", "kp=-1"], "kp must be a number > 0"),
        ("benchmarks/hidden_in_obs.py", ["--env-kwarg", "kp"], "expected KEY=VALUE"),
        ("benchmarks/minitaur_gap.py", ["--env-kwarg", "stiffness=3"], "unexpected keyword argument"),
    ]
    for path, args, message in cases:
        p = script(path, *args, check=False)
        assert p.returncode == 2, (path, args, p.stderr)
        assert message in p.stderr.strip().splitlines()[-1], (path, args, p.stderr)
    assert not any(tmp_path.iterdir())


def load(path: str):
    spec = importlib.util.spec_from_file_location(Path(path).stem, ROOT / path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_mlp_probe_reads_a_nonlinear_function_the_linear_probe_misses():
    probe = load("benchmarks/hidden_in_obs.py")
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(3000, 4))
    y = (np.abs(x[:, :1]) + 0.5 * np.sin(3 * x[:, 1:2])) * np.sign(x[:, 2:3])  # odd in x2: squares do not help
    fit = np.arange(3000) < 2400
    mlp = probe.r2(probe.mlp_probe(x, y, fit, seed=0)[:, 0], y[~fit, 0])
    linear = probe.r2(probe.linear_probe(x, y, fit, clock=False)[:, 0], y[~fit, 0])
    assert mlp > 0.9 and linear < 0.6, (mlp, linear)


def test_hidden_in_obs_runs_on_an_env_with_the_mlp_probe():
    out = script("benchmarks/hidden_in_obs.py", "--env", "nsrl/Nav2D-v0", "--episodes", 8, "--skip", 0,
                 "--probe", "mlp").stdout
    assert "mlp probe" in out and out.count("R^2 per step") == 2  # current_x and current_y
