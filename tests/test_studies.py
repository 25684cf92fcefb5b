"""The studies the docs quote: they run, and refuse bad input in one line."""

import contextlib
import importlib.util
import io
import re
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def script(path: str, *args) -> subprocess.CompletedProcess:
    """The study, in this process (:func:`study_in_process`); its failure fails the test."""
    proc = study_in_process(path, *args)
    if proc.returncode != 0:
        raise AssertionError(f"{path} {args} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def pairing_r2(out: str) -> float:
    return float(re.search(r"R\^2 (-?\d+\.\d+)", out).group(1))


def test_pendulum_pairing_scores_the_cyclegan_against_the_true_dynamics():
    args = ["--pairs", 1, "--transitions", 500, "--hidden", "g=5:15"]
    trained = script("studies/pendulum_pairing.py", *args, "--gan-steps", 400).stdout
    untrained = script("studies/pendulum_pairing.py", *args, "--gan-steps", 1).stdout
    assert "pair 0: g 6.055 -> 13.762" in trained  # the seed's two tasks
    assert pairing_r2(trained) > 0.8 and pairing_r2(untrained) < 0.2  # near-identity pairs nothing


def load(path: str):
    spec = importlib.util.spec_from_file_location(Path(path).stem, ROOT / path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def study_in_process(path: str, *args) -> subprocess.CompletedProcess:
    """A study run as ``python STUDY ARGS`` would run it, in this process (no torch import to pay)."""
    out, err = io.StringIO(), io.StringIO()
    import torch

    saved = sys.argv, list(sys.path)
    torch_state = torch.get_num_threads(), torch.get_rng_state()
    sys.argv, sys.path[:0] = [str(ROOT / path), *map(str, args)], [str((ROOT / path).parent)]
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            runpy.run_path(str(ROOT / path), run_name="__main__")
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv, sys.path[:] = saved[0], saved[1]
        torch.set_num_threads(torch_state[0])
        torch.set_rng_state(torch_state[1])
    return subprocess.CompletedProcess([path, *args], code, out.getvalue(), err.getvalue())


def test_studies_refuse_bad_input_in_one_line(tmp_path):
    cases = [
        ("studies/pendulum_pairing.py", ["--hidden", "x=1:2"], "must name one of m, g, l"),
        ("studies/pendulum_pairing.py", ["--pairs", 0], "--pairs must be >= 1"),
        ("studies/hidden_in_obs.py", ["--env", "Pendulum-v1"], "must be an nsrl env"),
        ("studies/hidden_in_obs.py", ["--env-kwarg", "kp=-1"], "kp must be a number > 0"),
        ("studies/hidden_in_obs.py", ["--env-kwarg", "kp"], "expected KEY=VALUE"),
        ("studies/minitaur_gap.py", ["--env-kwarg", "stiffness=3"], "unexpected keyword argument"),
        ("studies/minitaur_gap.py", ["--env-kwarg", "reference_lift=0.2"], "set the reference themselves"),
        ("studies/minitaur_gap.py", ["--seed", -1], "--seed >= 0"),
        ("studies/pack_bits.py", ["--seeds", 1], "--seeds >= 2"),
        ("studies/fit_restarts.py", ["--fit-seeds", 1, "--restarts", 2, "--fits", 2, "--out",
                                     tmp_path / "fr"], "give --restarts R or --fits F"),
        ("studies/inference_vs_return.py", [tmp_path / "none", "--out", tmp_path / "ivr"], "no such folder"),
        ("studies/score_noise.py", [tmp_path / "none"], "no such folder"),
        ("studies/current_drift.py", ["--steps", 10], "--steps must be at least 1000"),
        ("studies/current_drift.py", ["--windows", "5,x"], "--windows takes step counts"),
        ("studies/score_noise.py", [tmp_path, "--paired", "sac"], "--paired takes A:B"),
        ("studies/score_noise.py", [tmp_path], "holds no runs"),
        ("studies/inference_vs_return.py", [tmp_path, "--out", tmp_path / "ivr"], "holds no runs"),
        ("studies/inference_vs_return.py", [tmp_path, "--episodes", 1, "--out", tmp_path / "ivr"],
         "--episodes must be at least 2"),
        ("studies/fit_restarts.py", ["--fit-seeds", 1, "--restarts", 3, "--set", "cyclegan=false",
                                     "--out", tmp_path / "fr"],
         "keep cyclegan = true"),
    ]
    for path, args, message in cases:
        p = study_in_process(path, *args)
        assert p.returncode == 2, (path, args, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and p.stdout == "", (path, args, p.stderr)


def test_mlp_probe_reads_a_nonlinear_function_the_linear_probe_misses():
    probe = load("studies/hidden_in_obs.py")
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(3000, 4))
    # odd in x2, so squares of the entries do not help the linear probe
    y = (np.abs(x[:, :1]) + 0.5 * np.sin(3 * x[:, 1:2])) * np.sign(x[:, 2:3])
    fit = np.arange(3000) < 2400
    mlp = probe.r2(probe.mlp_probe(x, y, fit, seed=0)[:, 0], y[~fit, 0])
    linear = probe.r2(probe.linear_probe(x, y, fit, clock=False)[:, 0], y[~fit, 0])
    assert mlp > 0.9 and linear < 0.6, (mlp, linear)


def test_hidden_in_obs_runs_on_an_env_with_the_mlp_probe():
    out = script("studies/hidden_in_obs.py", "--env", "nsrl/Nav2D-v0", "--episodes", 8, "--skip", 0,
                 "--probe", "mlp").stdout
    assert "mlp probe" in out and out.count("R^2 per step") == 2  # current_x and current_y


def test_fit_restarts_keeps_todays_fit_as_restart_0_and_scores_every_restart(tmp_path):
    tiny = ["--set", "tasks=4", "--set", "transitions=100", "--set", "gan_steps=5", "--set", "ae_steps=20",
            "--set", "ae_layers=[16]", "--set", "gen_layers=[16]", "--set", "disc_layers=[16]",
            "--set", "check_tasks=10", "--probe-tasks", 20, "--probe-transitions", 10]
    out = tmp_path / "fr"
    text = script("studies/fit_restarts.py", "--fit-seeds", 3, "--restarts", 3, *tiny, "--out", out).stdout
    import json

    import torch

    from nsrl.envs import make_env
    from nsrl.tde.fit import config_from_dict, fit_tde
    from nsrl.tde.networks import TDEModel

    rows = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert [r["restart"] for r in rows] == [0, 1, 2] and all(len(r["r2_v_knn"]) == 2 for r in rows)
    assert "Spearman with the probe's r2_v over 3 models" in text and (out / "summary.md").is_file()
    cfg = config_from_dict({"fits": 1, "tasks": 4, "transitions": 100, "gan_steps": 5, "ae_steps": 20,
                            "ae_layers": [16], "gen_layers": [16], "disc_layers": [16], "check_tasks": 10})
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the study ran
    try:
        model, _ = fit_tde(make_env("nsrl/Nav2D-v0"), cfg, seed=3, progress=False)
    finally:
        torch.set_num_threads(threads)
    saved = TDEModel.load(out / "models" / "nsrl_Nav2D-v0-s3-r0.pt").state_dict()
    assert all(torch.equal(t, saved[k]) for k, t in model.state_dict().items())  # restart 0 = the fit
    rerun = script("studies/fit_restarts.py", "--fit-seeds", 3, "--restarts", 3, *tiny, "--out", out)
    assert "fit seed 3:" not in rerun.stdout  # done seeds are skipped


def test_pack_bits_finds_no_differing_shape_at_one_thread_and_a_minibatch_of_32():
    # 32, not 16: on an AVX-512 host (AMD Zen 5) a minibatch of 16 differs for odd action counts
    out = script("studies/pack_bits.py", "--threads", 1, "--inputs", 5, 6, "--actions", 1, "--hidden", 16,
                 "--batch", 32).stdout
    assert "0 of 2 (inputs, actions) shapes differ" in out


def test_inference_vs_return_ranks_within_cells_apart_from_the_cells_difficulty():
    ivr = load("studies/inference_vs_return.py")
    up = np.arange(6.0)
    # Within each cell more r2_v goes with more return, but the cell where v reads better is the
    # harder one: pooled, the two go the other way.
    cells = [(0.9 + 0.01 * up, -5.0 + up), (0.5 + 0.01 * up, 10.0 + up)]
    result = ivr.rank_correlations(cells, reps=200)
    assert result["within"]["rho"] == 1.0 and result["within"]["ci95"] == [1.0, 1.0]
    assert result["pooled"]["rho"] < 0 and result["runs"] == 12 and result["cells"] == 2
    noise = np.random.default_rng(0).normal(size=(2, 40))
    loose = ivr.rank_correlations([(noise[0], noise[1])], reps=200)
    assert loose["within"]["ci95"][0] < 0 < loose["within"]["ci95"][1]
    # one run per cell: a rank correlation pooled over cells, but nothing to resample within a cell
    ones = [(np.array([a]), np.array([b])) for a, b in [(1, 2), (2, 1), (3, 5)]]
    single = ivr.rank_correlations(ones, reps=50)
    assert single["pooled"]["rho"] == 0.5 and single["pooled"]["ci95"] is None
    assert np.isnan(single["within"]["rho"]) and single["within"]["ci95"] is None


def test_inference_vs_return_probes_each_run_once(tmp_path):
    from conftest import FAST, PENDULUM, nsrl

    tiny = [f"--set=tde.fit.{kv}" for kv in ("fits=1", "tasks=3", "transitions=60", "gan_steps=5",
                                             "ae_steps=5", "ae_layers=[16]", "gen_layers=[16]",
                                             "disc_layers=[16]", "u_dim=4")]
    for seed in (0, 1):
        nsrl("train", *PENDULUM, "--agent", "tde", "--steps", 200, "--seed", seed, "--out",
             tmp_path / "runs" / f"tde-{seed}", *FAST, *tiny)
    out = tmp_path / "ivr"
    args = [tmp_path / "runs", "--agent", "tde", "--episodes", 2, "--out", out]
    first = script("studies/inference_vs_return.py", *args).stdout
    assert "2 runs in 1 cells" in first and (out / "runs.csv").is_file()
    assert len((out / "probes.jsonl").read_text().splitlines()) == 2
    script("studies/inference_vs_return.py", *args)
    assert len((out / "probes.jsonl").read_text().splitlines()) == 2  # cached, not probed again
    assert main_refuses_other_agents(tmp_path / "runs", out)
    # A finished run kept without its checkpoints (as under results/) and never probed is left out
    # and named; the cached probes of the others still count, though their checkpoints are gone too.
    import shutil

    nsrl("train", *PENDULUM, "--agent", "tde", "--steps", 200, "--seed", 2, "--out",
         tmp_path / "runs" / "tde-2", *FAST, *tiny)
    for seed in (0, 1, 2):
        shutil.rmtree(tmp_path / "runs" / f"tde-{seed}" / "checkpoints")
    third = script("studies/inference_vs_return.py", *args).stdout
    assert "2 runs in 1 cells" in third and "Not probed: 1 finished runs" in third
    assert "tde-2" in (out / "summary.md").read_text()
    assert len((out / "probes.jsonl").read_text().splitlines()) == 2
    p = study_in_process("studies/inference_vs_return.py", tmp_path / "runs", "--agent", "tde",
                         "--episodes", 3, "--out", out)  # other episodes: no cached probe fits
    assert p.returncode == 2 and "none of the 3 finished runs could be probed: 3 have no" in p.stderr
    # A run whose probe fails (here a checkpoint that is not one) is said and named; the rest count.
    (tmp_path / "runs" / "tde-2" / "checkpoints").mkdir()
    (tmp_path / "runs" / "tde-2" / "checkpoints" / "step_0000000200.pt").write_bytes(b"not a checkpoint")
    p = study_in_process("studies/inference_vs_return.py", *args)
    assert p.returncode == 0 and "tde-2: probe failed: " in p.stderr
    assert "2 runs in 1 cells" in p.stdout and "Probe failed: 1 runs" in p.stdout


def main_refuses_other_agents(root, out) -> bool:
    p = study_in_process("studies/inference_vs_return.py", root, "--out", out)  # tde-ogd by default
    return p.returncode == 2 and "no finished run of tde-ogd" in p.stderr


def test_score_noise_separates_episode_luck_from_the_seeds_spread(tmp_path):
    import csv

    from test_reproduce import fake_finished_runs

    from nsrl.experiments.reproduce import plan

    runs = [r for r in plan(["fig4"], "smoke", tmp_path)["fig4"]["nav2d"]
            if r.config.agent in ("sac", "oracle")]
    fake_finished_runs(runs, lambda r: 0.0)
    for r in runs:  # in the last third four episodes, +-1 about a level: SE = std([-1, 1, -1, 1]) / 2
        seed, steps = r.config.train.seed, r.config.train.steps
        level = 1.0 + seed + (2.0 + 0.5 * seed if r.config.agent == "oracle" else 0.0)
        with open(r.out / "metrics.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["step", "episode", "return", "length", "phase", "wall_time"])
            w.writerow([steps // 3, 0, -50.0, 1, "train", 0.0])  # outside the window
            for k, d in enumerate((-1.0, 1.0, -1.0, 1.0)):
                w.writerow([steps - 3 + k, k + 1, level + d, 1, "train", 0.0])
    out = script("studies/score_noise.py", tmp_path / "runs", "--paired", "sac:oracle").stdout
    se = np.std([-1, 1, -1, 1], ddof=1) / 2
    # Columns: agent, env.dynamics, env.uncertainty (the settings that differ), then the noise.
    # sac: scores 1 and 2 over seeds 0, 1 (SD 0.71); the oracle 3 and 4.5 (SD 1.06).
    assert f"| sac | high | high | 2 | 4 | {se:.2f} | 0.71 |" in out
    assert f"| oracle | high | high | 2 | 4 | {se:.2f} | 1.06 |" in out
    pooled = np.sqrt((0.5 + 1.125) / 2)  # 6 cells of each: the two variances pooled
    assert f"| all runs | 12 | 24 | 12 | {pooled:.2f} | {se:.2f} |" in out
    # oracle - sac per seed: 2.0 and 2.5 in every cell (SD 0.35); were the scores unrelated across
    # seeds, sqrt(0.71^2 + 1.06^2); independent episode luck alone would give sqrt(2) SE.
    unrelated = np.sqrt(0.5 + 1.125)
    assert (f"| env.dynamics=low, env.uncertainty=mid | 2 | +2.25 | 0.35 | {unrelated:.2f}"
            f" | {np.sqrt(2) * se:.2f} |") in out


def test_current_drift_drives_the_envs_own_process_as_a_run_lives_through_it():
    drift = load("studies/current_drift.py")
    low, dt, top = drift.trajectory(drift.ENV, "low", "high", 20_000, seed=100)
    high, _, _ = drift.trajectory(drift.ENV, "high", "high", 3000, seed=100)
    assert (dt, top) == (0.1, 1.0) and low.shape == (20_000, 2)
    changes = np.count_nonzero(np.any(np.diff(low, axis=0) != 0, axis=1))
    assert 150 < changes < 250  # change probability 0.01 per step
    # The env stepped as a run steps it (episodes end and reset, the process runs on) gives the same
    # values: info["hidden"] after step t is the process's value t + 1.
    from nsrl.envs import make_env

    env = make_env(drift.ENV, dynamics="high", uncertainty="high")
    env.reset(seed=100)
    seen, resets = [], 0
    for _ in range(2999):
        _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        seen.append(info["hidden"])
        if terminated or truncated:
            env.reset()
            resets += 1
    assert resets > 0 and np.array_equal(np.array(seen), high[1:].astype(np.float32))
    # A value held for k steps carries the agent k |c| dt; the drift of a constant current is exact.
    assert drift.drift(np.ones((100, 2)), 0.1, 10) == pytest.approx(np.sqrt(2.0))
