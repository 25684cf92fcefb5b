"""``nsrl eval`` (plain, --by-hidden, --zero-action) and ``nsrl tde probe --run``: what the runs'
diagnostics are made with, on the one rollout loop every driver shares."""

import json
import sys

import gymnasium as gym
import numpy as np
import pytest
from conftest import FAST, PENDULUM, nsrl

from nsrl.cli import main
from nsrl.experiments.evaluation import HiddenLog, bin_index, play
from nsrl.rollout import Rollout, ZeroActionAgent

TINY_TDE = [f"--set=tde.fit.{kv}" for kv in (
    "fits=1", "tasks=3", "transitions=60", "gan_steps=5", "ae_steps=5", "ae_layers=[16]", "gen_layers=[16]",
    "disc_layers=[16]", "u_dim=4")]


class CountingEnv(gym.Env):
    """Three steps an episode; the hidden value in force for step t is t (reset reports 0)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {"hidden": np.float32([0.0])}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 1.0, False, self.t == 3, {"hidden": np.float32([self.t])}


def test_an_episode_is_filed_under_the_values_it_ran_under():
    env = CountingEnv()
    log = HiddenLog()
    ret, length = Rollout(ZeroActionAgent(env), env, explore=False, learn=False, hooks=[log]).episode()
    assert (ret, length) == (3.0, 3)
    [mean] = log.episodes
    assert mean.tolist() == [1.0]  # steps ran under 0, 1, 2; the value reported after the last is not


def test_bins_clamp_the_ends_inward():
    low, high = 0.5, 2.0
    values = [float(np.float32(low)), float(np.float32(high)), high + 1e-9, low - 1.0]
    assert [bin_index(v, low, high, 3) for v in values] == [0, 2, 2, 0]


def test_play_refuses_bad_counts():
    env = CountingEnv()
    with pytest.raises(ValueError, match="--episodes must be positive"):
        play(ZeroActionAgent(env), env, 0, 0, False, 4)
    with pytest.raises(ValueError, match="--bins must be >= 1"):
        play(ZeroActionAgent(env), env, 2, 0, True, 0)


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("eval") / "run"
    nsrl("train", *PENDULUM, "--dynamics", "0", "--set", "env.reset_each_episode=true", "--steps", 300,
         "--seed", 0, "--out", run, *FAST)
    return run


def test_eval_by_hidden_bins_every_episode(pendulum_run):
    out = json.loads(nsrl("eval", pendulum_run, "--episodes", 5, "--by-hidden", "--bins", 3).stdout)
    bins = out["by_hidden"]["m"]
    assert [b["low"] for b in bins] == pytest.approx([0.5, 1.0, 1.5]) and bins[-1]["high"] == 2.0
    assert sum(b["episodes"] for b in bins) == 5  # every episode lands in one bin of [0.5, 2.0]
    filled = [b for b in bins if b["episodes"]]
    weighted = sum(b["return_mean"] * b["episodes"] for b in filled) / 5
    assert weighted == pytest.approx(out["return_mean"])
    assert out["checkpoint_step"] == 300 and out["agent"] == "sac"


def test_eval_zero_action_on_a_run_and_on_a_config(pendulum_run, tmp_path):
    run = json.loads(nsrl("eval", pendulum_run, "--zero-action", "--episodes", 3, "--seed", 4).stdout)
    assert run["agent"] == "zero-action" and run["seed"] == 4 and len(run["returns"]) == 3
    assert "checkpoint_step" not in run
    cfg = tmp_path / "c.toml"
    cfg.write_text('[env]\nid = "Pendulum-v1"\nhidden = ["m=0.5:2.0"]\ndynamics = "0"\n'
                   "reset_each_episode = true\n[train]\nseed = 0\n")
    from_cfg = json.loads(nsrl("eval", "--zero-action", "--config", cfg, "--episodes", 3, "--seed", 4).stdout)
    assert from_cfg["returns"] == run["returns"]  # the same env, the same seed, the same episodes


def test_tde_probe_along_a_tde_agents_own_episodes(tmp_path):
    run = tmp_path / "tde"
    nsrl("train", *PENDULUM, "--agent", "tde", "--steps", 200, "--out", run, *FAST, *TINY_TDE)
    out = json.loads(nsrl("tde", "probe", "--run", run, "--episodes", 2, "--json").stdout)
    assert out["transitions"] == 400 and out["agent"] == "tde" and set(out["r2_v_per_dim"]) == {"m"}
    assert np.isfinite(out["r2_v"]) and np.isfinite(out["r2_u"])
    assert np.isfinite(out["r2_s"]) and np.isfinite(out["r2_u_beyond_s"])


BAD = [
    (["eval"], "needs a run folder"),
    (["eval", "/nonexistent/run", "--zero-action"], "not found"),
    (["eval", "--zero-action", "--config", "/nonexistent.toml"], "not found"),
    (["eval", "--config", "x.toml"], "is for --zero-action"),
    (["eval", "--zero-action"], "needs a run folder"),
    (["tde", "probe", "--run", "/nonexistent/run"], "not found"),
    (["tde", "probe"], "needs a model file and --env"),
    (["tde", "probe", "--run", "/x", "--env", "Pendulum-v1"], "drop --env"),
    (["tde", "probe", "--run", "/x", "--tasks", "5"], "--tasks is for probing a model file"),
    (["tde", "probe", "--run", "/x", "--filter-window", "-3"], "filter_window must be a positive integer"),
    (["tde", "probe", "--run", "/x", "--seed", "-2"], "--seed must be an integer"),
    (["tde", "probe", "x.pt", "--env", "Pendulum-v1", "--episodes", "7"], "--episodes is for tde"),
    (["tde", "probe", "x.pt", "--env", "Pendulum-v1", "--filter-reset-z", "-1"], "filter_reset_z must be"),
]


@pytest.mark.parametrize(("args", "message"), BAD, ids=[m for _, m in BAD])
def test_bad_eval_and_probe_input_is_one_line(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert list(tmp_path.iterdir()) == []


def test_eval_bins_and_seed_refusals(pendulum_run):
    p = nsrl("eval", pendulum_run, "--by-hidden", "--bins", 0, check=False)
    assert p.returncode == 2 and "--bins must be >= 1" in p.stderr
    p = nsrl("eval", pendulum_run, "--seed", -1, check=False)
    assert p.returncode == 2 and "--seed must be an integer in" in p.stderr
    p = nsrl("tde", "probe", "--run", pendulum_run, check=False)
    assert p.returncode == 2 and "has no TDE" in p.stderr


def test_demo_picture_of_v_against_the_true_hidden_value(tmp_path):
    from nsrl.demo import draw, track_current

    run = tmp_path / "tde"
    nsrl("train", *PENDULUM, "--agent", "tde-ogd", "--steps", 200, "--out", run, *FAST, *TINY_TDE)
    track = track_current(run, episodes=2)
    assert track["names"] == ["m"] and track["true"].shape == track["read"].shape == (400, 1)
    assert np.all((track["true"] >= 0.5) & (track["true"] <= 2.0)) and np.isfinite(track["r2"]).all()
    png = tmp_path / "demo.png"
    draw(track, run, png, "test", 100)
    assert png.stat().st_size > 10_000


def test_by_hidden_on_a_stationary_env_is_refused_before_playing(tmp_path):
    run = tmp_path / "plain"
    nsrl("train", "--env", "Pendulum-v1", "--steps", 200, "--out", run, *FAST)
    p = nsrl("eval", run, "--by-hidden", check=False)
    assert p.returncode == 2
    assert p.stderr.strip() == "nsrl: error: --by-hidden needs an env with a hidden parameter"


def test_onpolicy_probe_refuses_a_hidden_value_that_never_moves(tmp_path):
    run = tmp_path / "fixed"
    nsrl("train", *PENDULUM, "--dynamics", "0", "--agent", "tde", "--steps", 200, "--out", run, *FAST,
         *TINY_TDE)
    p = nsrl("tde", "probe", "--run", run, "--episodes", 4, check=False)
    assert p.returncode == 2 and "R^2 is undefined" in p.stderr and len(p.stderr.splitlines()) == 1


def test_demo_refuses_bad_input_in_one_line(monkeypatch, capsys, tmp_path):
    from nsrl.demo import main
    from nsrl.errors import run_script

    for argv, message in [(["--steps", "0"], "--steps and --episodes must be >= 1"),
                          (["--episodes", "x"], "invalid int value: 'x'")]:
        monkeypatch.setattr(sys, "argv", ["demo", "--out", str(tmp_path / "d"), *argv])
        with pytest.raises(SystemExit) as e:
            run_script("python -m nsrl.demo", main)
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and len(err.splitlines()) == 1
        assert err.startswith("python -m nsrl.demo: error: ") and message in err
        assert not (tmp_path / "d").exists()
