"""Determinism and resume-after-SIGKILL: the resumed run's metrics equal an uninterrupted run's."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
from conftest import FAST, PENDULUM, nsrl

from nsrl.experiments import provenance

ARGS = [*PENDULUM, "--agent", "sac", "--steps", 1200, "--seed", 7, "--checkpoint-every", 300,
        "--dynamics", "high", "--uncertainty", "high", *FAST]


def table(run):
    with open(run / "metrics.csv", newline="") as f:
        return [(r["step"], r["episode"], r["return"], r["length"]) for r in csv.DictReader(f)]


def test_same_seed_same_metrics_and_resume_after_kill(tmp_path):
    a, c = tmp_path / "a", tmp_path / "c"
    nsrl("train", *ARGS, "--out", a)
    assert len(table(a)) == 6

    cmd = [sys.executable, "-m", "nsrl.cli", "train", *map(str, ARGS), "--out", str(c)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while not list((c / "checkpoints").glob("step_*.pt")) and time.time() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)  # let it run on past the checkpoint, writing rows that must be cut
        assert proc.poll() is None, "run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    killed_rows = table(c)
    assert len(killed_rows) < len(table(a))
    nsrl("train", "--resume", c)
    assert table(c) == table(a)  # also: the same seed gives the same run in another process
    # resuming a finished run does nothing
    nsrl("train", "--resume", c)
    assert table(c) == table(a)


def test_resume_with_more_steps_extends_a_finished_run(tmp_path):
    run = tmp_path / "r"
    nsrl("train", *PENDULUM, "--steps", 400, "--out", run, *FAST)
    assert [r[0] for r in table(run)] == ["200", "400"]
    p = nsrl("train", "--resume", run, "--steps", 300, check=False)
    assert p.returncode == 2 and "can only grow" in p.stderr
    done = nsrl("train", "--resume", run)
    assert "is already done (400 of 400 steps)" in done.stderr
    went_on = nsrl("train", "--resume", run, "--steps", 800)
    assert "at step 400 of 800" in went_on.stderr
    assert [r[1] for r in table(run)] == ["0", "1", "2", "3"]
    assert "steps = 800" in (run / "config.toml").read_text()
    # Each start and resume is on record: the commit that ran and the command line.
    records = provenance.read(run)
    assert [r["event"] for r in records] == ["start", "end", "resume", "end"]
    assert [r["step"] for r in records if r["event"] == "end"] == [400, 800]
    assert records[2]["argv"][-2:] == ["--steps", "800"] and records[0]["torch"] == torch.__version__
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                          cwd=Path(__file__).parent)
    if head.returncode == 0:  # tested from a git checkout: the record names its commit
        assert records[0]["git"] == head.stdout.strip() and isinstance(records[0]["git_dirty"], bool)
    nsrl("train", *PENDULUM, "--steps", 200, "--out", run, "--force", *FAST)
    assert [r["event"] for r in provenance.read(run)] == ["start", "end"]  # --force starts the record afresh


def test_change_at_episode_is_saved_and_resumes_exactly(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    args = [*PENDULUM, "--agent", "oracle", "--seed", 2, "--checkpoint-every", 200, "--dynamics", "high",
            "--change-at", "episode", *FAST]
    nsrl("train", *args, "--steps", 800, "--out", a)
    nsrl("train", *args, "--steps", 400, "--out", b)
    nsrl("train", "--resume", b, "--steps", 800)
    assert table(b) == table(a)
    assert 'change_at = "episode"' in (a / "config.toml").read_text()
    p = nsrl("train", "--env", "Pendulum-v1", "--agent", "sac", "--steps", 100, "--out", tmp_path / "c",
             "--change-at", "episode", check=False)
    assert p.returncode == 2 and "no hidden parameter for --change-at" in p.stderr
