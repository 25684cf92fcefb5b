"""The command line: train/eval/envs/plot, and every bad input -> one line, exit 2, nothing written."""

import csv
import json
from pathlib import Path

import pytest
from conftest import FAST, PENDULUM, nsrl

from nsrl.cli import main
from nsrl.experiments.config import load_config
from nsrl.experiments.runner import env_factory, validate


def rows(run):
    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_train_eval_plot_round_trip(tmp_runs):
    out = tmp_runs / "run"
    p = nsrl("train", *PENDULUM, "--agent", "oracle", "--steps", 600, "--seed", 1, "--out", out,
             "--eval-every", 400, "--eval-episodes", 1, "--checkpoint-every", 300, *FAST)
    assert "run folder" in p.stdout
    assert {"config.toml", "metrics.csv", "tb", "checkpoints"} <= {x.name for x in out.iterdir()}
    r = rows(out)
    train = [x for x in r if x["phase"] == "train"]
    assert [int(x["episode"]) for x in train] == [0, 1, 2]  # Pendulum: 200-step episodes
    assert [x for x in r if x["phase"] == "eval"]
    assert list(r[0])[:4] == ["step", "episode", "return", "length"]
    assert any(f.name.startswith("events") for f in (out / "tb").iterdir())
    cfg = (out / "config.toml").read_text()
    assert 'agent = "oracle"' in cfg and "hidden_sizes" in cfg  # fully resolved
    summary = json.loads(nsrl("eval", out, "--episodes", 2).stdout)
    assert summary["episodes"] == 2 and len(summary["returns"]) == 2
    assert summary["checkpoint_step"] == 600
    png = tmp_runs / "curve.png"
    nsrl("plot", out, "--out", png)
    assert png.stat().st_size > 1000


def test_gymnasium_env_without_hidden_trains_as_a_stationary_task(tmp_runs):
    # Where a user comparing with SB3 starts: no --hidden, plain SAC.
    out = tmp_runs / "run"
    nsrl("train", "--env", "Pendulum-v1", "--agent", "sac", "--steps", 400, "--out", out, *FAST)
    assert [int(x["step"]) for x in rows(out)] == [200, 400]
    assert load_config(out / "config.toml").env.hidden == []
    summary = json.loads(nsrl("eval", out, "--episodes", 1).stdout)
    assert summary["checkpoint_step"] == 400


def test_envs_lists_nav2d_and_presets():
    out = nsrl("envs").stdout
    assert "nsrl/Nav2D-v0" in out and "current_x" in out and "--uncertainty presets" in out


def test_config_file_and_flags_compose(tmp_runs):
    cfg = tmp_runs / "c.toml"
    cfg.write_text('agent = "sac"\n[train]\nsteps = 250\n[sac]\nbatch_size = 16\n')
    out = tmp_runs / "run"
    nsrl("train", *PENDULUM, "--config", cfg, "--out", out, "--set", "sac.learning_starts=50",
         "--threads", 1)
    text = (out / "config.toml").read_text()
    assert "steps = 250" in text and "batch_size = 16" in text and "learning_starts = 50" in text


BAD = [
    (["train", "--env", "NoSuchEnv-v0", "--hidden", "x=0:1"], "unknown env"),
    (["train", "--env", "Pendulum-v1", "--hidden", "m=0.5:2", "--agent", "nope"], "unknown agent"),
    (["train", *PENDULUM, "--steps", "-5"], "steps must be positive"),
    (["train", *PENDULUM, "--steps", "ten"], "invalid int value"),
    (["train", "--env", "Pendulum-v1", "--hidden", "m=2:1"], "empty range"),
    (["train", "--env", "Pendulum-v1", "--hidden", "nosuch=0:1"], "no attribute"),
    (["train", "--env", "Pendulum-v1", "--hidden", "m"], "NAME=LOW:HIGH"),
    (["train", "--env", "Pendulum-v1", "--agent", "oracle"], "this env has none"),
    (["train", "--env", "Pendulum-v1", "--agent", "tde-ogd"], "this env has none"),
    (["train", "--env", "Pendulum-v1", "--agent", "te-ogd"], "this env has none"),
    (["train", *PENDULUM, "--dynamics", "often"], "bad dynamics"),
    (["train", "--env", "Pendulum-v1", "--dynamics", "high"], "has no hidden parameter for --dynamics"),
    (["train", "--env", "Pendulum-v1", "--task", "1.0"], "has no hidden parameter for --task"),
    (["train", *PENDULUM, "--seed", "-1"], "--seed must be an integer in [0, 4294967295]"),
    (["train", *PENDULUM, "--seed", "99999999999999999999"], "--seed must be an integer"),
    (["train", "--env", "Pendulum-v1", "--env-kwarg", "g=abc"], "the env fails on its first step"),
    (["train", *PENDULUM, "--uncertainty", "2"], "must be in [0, 1]"),
    (["train", *PENDULUM, "--task", "1,x"], "bad --task"),
    (["train", *PENDULUM, "--set", "sac.nosuch=1"], "unknown key"),
    (["train", *PENDULUM, "--set", "sac.batch_size=big"], "must be int"),
    (["train", "--env", "nsrl/Nav2D-v0", "--hidden", "gravity=0:1"], "unknown hidden parameter"),
    (["train", "--resume", "/nonexistent/run"], "not found"),
    (["eval", "/nonexistent/run"], "not found"),
    (["plot", "/nonexistent/run", "--out", "x.png"], "not found"),
    (["frobnicate"], "invalid choice"),
    (["train", *PENDULUM, "--agent", "sac", "--tde", "x.pt"], "--tde is for the agents"),
    (["train", *PENDULUM, "--agent", "tde-ogd", "--tde", "/nonexistent/x.pt"], "no TDE model file"),
    (["train", *PENDULUM, "--set", "ogd.reorth=twice"], "ogd.reorth must be"),
]


@pytest.mark.parametrize(("args", "message"), BAD, ids=[m for _, m in BAD])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_runs, args, message, capsys, monkeypatch):
    out = tmp_runs / "run"
    if args[0] == "train" and "--resume" not in args:
        args = [*args, "--out", str(out)]
    monkeypatch.chdir(tmp_runs)
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert not out.exists()
    assert list(tmp_runs.iterdir()) == []


def test_malformed_toml_and_unknown_key_in_file(tmp_runs):
    bad = tmp_runs / "bad.toml"
    bad.write_text("agent = \n")
    p = nsrl("train", *PENDULUM, "--config", bad, "--out", tmp_runs / "r", check=False)
    assert p.returncode == 2 and "malformed TOML" in p.stderr
    bad.write_text("[train]\nstepz = 3\n")
    p = nsrl("train", *PENDULUM, "--config", bad, "--out", tmp_runs / "r", check=False)
    assert p.returncode == 2 and "unknown key [train] 'stepz'" in p.stderr
    assert not (tmp_runs / "r").exists()


def test_existing_run_is_not_overwritten_without_force(tmp_runs):
    out = tmp_runs / "run"
    nsrl("train", *PENDULUM, "--steps", 200, "--out", out, *FAST)
    before = (out / "metrics.csv").read_text()
    p = nsrl("train", *PENDULUM, "--steps", 400, "--out", out, *FAST, check=False)
    assert p.returncode == 2 and "already holds a run" in p.stderr
    assert (out / "metrics.csv").read_text() == before
    nsrl("train", *PENDULUM, "--steps", 400, "--out", out, "--force", *FAST)
    assert len(rows(out)) == 2


def test_eval_of_folder_without_run_and_bad_episodes(tmp_runs):
    p = nsrl("eval", tmp_runs, check=False)
    assert p.returncode == 2 and "holds no run" in p.stderr
    out = tmp_runs / "run"
    nsrl("train", *PENDULUM, "--steps", 200, "--out", out, *FAST)
    p = nsrl("eval", out, "--episodes", 0, check=False)
    assert p.returncode == 2 and "--episodes must be positive" in p.stderr


def test_every_shipped_config_loads_validates_and_makes_its_env():
    paths = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.toml"))
    assert len(paths) >= 4
    for path in paths:
        cfg = load_config(path)
        validate(cfg)
        env = env_factory(cfg)()
        env.reset(seed=0)
        env.close()


def test_every_help_page_prints(capsys):
    # argparse formats help strings with %: a stray "95%" once crashed `nsrl --help` itself.
    import argparse

    from nsrl.cli.main import build_parser

    def pages(parser, prefix):
        yield prefix
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    yield from pages(child, [*prefix, name])

    for argv in pages(build_parser(), []):
        with pytest.raises(SystemExit) as e:
            main([*argv, "--help"])
        assert e.value.code == 0, argv
        assert "usage:" in capsys.readouterr().out


def test_out_that_is_a_file_or_a_folder_of_other_files_is_refused_and_kept(tmp_path):
    file = tmp_path / "notes.txt"
    file.write_text("mine")
    p = nsrl("train", *PENDULUM, "--steps", 200, "--out", file, *FAST, check=False)
    assert p.returncode == 2 and "is a file, not a folder" in p.stderr and file.read_text() == "mine"
    folder = tmp_path / "things"
    folder.mkdir()
    (folder / "a.txt").write_text("keep")
    for extra in ([], ["--force"]):
        p = nsrl("train", *PENDULUM, "--steps", 200, "--out", folder, *FAST, *extra, check=False)
        assert p.returncode == 2 and "holds other files but no run" in p.stderr
        assert sorted(x.name for x in folder.iterdir()) == ["a.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    nsrl("train", *PENDULUM, "--steps", 200, "--out", empty, *FAST)  # an empty folder is fine


def test_misspelt_env_id_gets_a_did_you_mean(tmp_path):
    p = nsrl("train", "--env", "nsrl/Nav2d-v0", "--steps", 100, "--out", tmp_path / "r", check=False)
    assert p.returncode == 2 and "did you mean 'nsrl/Nav2D-v0'?" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_reproduce_dry_run_needs_no_out_and_a_real_run_does():
    p = nsrl("reproduce", "fig5", "--budget", "smoke", "--dry-run")
    assert "fig5 nav2d: 18 runs" in p.stdout
    p = nsrl("reproduce", "fig5", "--budget", "smoke", check=False)
    assert p.returncode == 2 and "reproduce needs --out DIR" in p.stderr


def test_a_reader_that_goes_away_ends_the_command_quietly(monkeypatch, capsys):
    """``nsrl aggregate ... | head``: the pipe closes under the output; no traceback, exit 141."""
    import importlib

    cli = importlib.import_module("nsrl.cli.main")  # the module (nsrl.cli.main is also the function)

    def gone(_args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setitem(cli.COMMANDS, "envs", gone)
    assert main(["envs"]) == 141
    assert capsys.readouterr().err == ""


def test_a_pipe_closed_before_the_output_ends_quietly():
    """A real pipe whose reader is gone before the first write (``nsrl envs | true``)."""
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-m", "nsrl.cli", "envs"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141
    assert "Traceback" not in err and "Exception ignored" not in err, err
