"""results/paper/full/campaign.sh, the full campaign's sittings, in a throwaway git repository.

The script works on the repository it sits in (it moves a worktree beside it and starts
processes), so each test copies it into a fresh repository under tmp_path and runs it there;
`start` runs a stand-in for nsrl (PY) that records its arguments and environment.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "results" / "paper" / "full" / "campaign.sh"
REL = "results/paper/full/campaign.sh"

pytestmark = pytest.mark.skipif(
    any(shutil.which(tool) is None for tool in ("bash", "git", "pgrep", "setsid")),
    reason="needs bash, git, pgrep and setsid")


def _git(repo: Path, *args: str) -> str:
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True,
                          text=True, env=env).stdout


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    root = tmp_path / "main"
    (root / "results" / "paper" / "full").mkdir(parents=True)
    shutil.copy(SCRIPT, root / REL)
    subprocess.run(["git", "init", "-q", "-b", "main", str(root)], check=True)
    _git(root, "add", "-A")
    _git(root, "commit", "-q", "-m", "init")
    return root


def _run(repo: Path, *args: str, where: str = ".", **env: str) -> subprocess.CompletedProcess[str]:
    """The script run from ``where`` (a folder of the repository), as a user would type it there."""
    script = os.path.relpath(repo / REL, repo / where)
    return subprocess.run(["bash", script, *args], cwd=repo / where, capture_output=True, text=True,
                          env={**os.environ, **env}, timeout=60)


def _run_folder(repo: Path, panel: str, name: str, last_event: str) -> Path:
    d = repo / "results" / "paper" / "full" / "runs" / panel / name
    d.mkdir(parents=True)
    events = ["start", last_event] if last_event != "start" else ["start"]
    (d / "provenance.jsonl").write_text("".join(f'{{"event": "{e}"}}\n' for e in events))
    (d / "metrics.csv").write_text("step,return\n")
    return d


def test_dry_start_prints_one_command_per_lane_and_changes_nothing(repo: Path) -> None:
    out = _run(repo, "start", "all", "fig4,fig5,fig3", "fig8@sac,oracle", DRY="1")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 3
    assert lines[0].startswith("lane a: OMP_NUM_THREADS=1 PYTHONPATH=../campaign/src")
    assert "reproduce fig4 fig5 fig3 --budget full --out results/paper/full --workers 1" in lines[0]
    assert "--agents" not in lines[0]  # "all": every agent
    assert "reproduce fig8 --budget full" in lines[1]
    assert "--agents sac,oracle --workers 1" in lines[1]
    assert lines[2].startswith("lane p: every 60 s, OMP_NUM_THREADS=1 PYTHONPATH=../campaign/src")
    assert lines[2].endswith("../campaign/studies/inference_vs_return.py PANELS --agent tde-ogd --out "
                             "results/studies/inference_vs_return/full")
    assert not (repo.parent / "campaign").exists()
    assert not (repo / "runs").exists()


def test_dry_start_with_lane_b_none_gives_lane_a_both_workers(repo: Path) -> None:
    out = _run(repo, "start", "sac,oracle", "fig4", "none", DRY="1")
    assert out.returncode == 0, out.stderr
    line, probes = out.stdout.strip().splitlines()
    assert probes.startswith("lane p:")
    assert line.startswith("lane a:")
    assert line.endswith("reproduce fig4 --budget full --out results/paper/full --agents sac,oracle "
                         "--workers 2")


@pytest.mark.parametrize(("lanes", "message"), [
    (("fig4", "fig5"), "both lanes would train the nav2d panel"),
    (("fig3", "fig4"), "both lanes would train the nav2d panel"),
    (("fig7@sac", "fig8"), "both lanes would train the drone panel"),
    (("fig9", "fig8"), "unknown figure fig9"),
    (("fig4", "fig4x"), "unknown figure fig4x"),
])
def test_start_refuses_lanes_that_share_a_panel_or_name_no_figure(
        repo: Path, lanes: tuple[str, str], message: str) -> None:
    out = _run(repo, "start", "sac,oracle", *lanes)  # not DRY: refused before anything starts
    assert out.returncode == 2
    assert message in out.stderr
    assert not (repo.parent / "campaign").exists()
    assert not (repo / "runs").exists()


def test_unknown_command_prints_the_usage(repo: Path) -> None:
    out = _run(repo, "restart")
    assert out.returncode == 2
    assert out.stderr.startswith("usage: results/paper/full/campaign.sh start")


def test_stage_adds_only_runs_whose_last_record_is_end(repo: Path) -> None:
    done = _run_folder(repo, "nav2d", "agent-sac_seed-100", "end")
    _run_folder(repo, "nav2d", "agent-sac_seed-101", "start")
    _run_folder(repo, "drone", "agent-oracle_seed-100", "resume")  # resumed after an older end
    again = _run_folder(repo, "drone", "agent-sac_seed-100", "end")
    out = _run(repo, "stage")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "campaign.sh: staged 2 finished runs"
    staged = set(_git(repo, "diff", "--cached", "--name-only").split())
    rel = {str(p.relative_to(repo)) for p in (done, again)}
    assert staged == {f"{r}/{f}" for r in rel for f in ("provenance.jsonl", "metrics.csv")}
    status = _run(repo, "status").stdout
    assert "finished runs: 2\n  drone: sac 1\n  nav2d: sac 1\n" in status  # per panel and agent


def _checkpoint(run: Path) -> None:
    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "step_0000030000.pt").write_bytes(b"")


def test_probe_passes_the_existing_panels_and_stage_adds_the_probes(repo: Path, tmp_path: Path) -> None:
    fake = tmp_path / "fake-python"  # writes what a pass of the study would, and its arguments
    fake.write_text('#!/usr/bin/env bash\n'
                    'out="${@: -1}"; mkdir -p "$out"\n'
                    'echo "$OMP_NUM_THREADS $PYTHONPATH $*" > "$out/args"\n'
                    'echo \'{"run": "a", "episodes": 100}\' > "$out/probes.jsonl"\n'
                    'echo \'{"run": "a", "episodes": 50}\' >> "$out/probes.jsonl"\n')  # one run twice
    fake.chmod(0o755)
    assert _run(repo, "probe", PYTHON=str(fake)).stdout.strip() == "campaign.sh: no runs to probe yet"
    ended = _run_folder(repo, "nav2d", "agent-tde-ogd_seed-100", "end")
    _run_folder(repo, "minitaur", "agent-tde-ogd_seed-100", "start")
    (repo / "results" / "paper" / "full" / "runs" / "drone" / "configs").mkdir(parents=True)  # no run
    waiting = "campaign.sh: no ended tde-ogd run waits for its probe"
    assert _run(repo, "probe", PYTHON=str(fake)).stdout.strip() == waiting  # no checkpoints: no probe
    _checkpoint(_run_folder(repo, "nav2d_paper_tde", "agent-tde-ogd_seed-100", "end"))  # not a panel
    assert _run(repo, "probe", PYTHON=str(fake)).stdout.strip() == waiting
    _checkpoint(ended)
    out = _run(repo, "probe", PYTHON=str(fake))
    assert out.returncode == 0, out.stderr
    probes = repo / "results" / "studies" / "inference_vs_return" / "full" / "probes.jsonl"
    assert (probes.parent / "args").read_text().strip() == (
        "1 ../campaign/src ../campaign/studies/inference_vs_return.py results/paper/full/runs/nav2d"
        " results/paper/full/runs/minitaur --agent tde-ogd --out results/studies/inference_vs_return/full")
    assert "probed runs: 1" in _run(repo, "status").stdout
    probes.write_text(f'{{"run": "{ended.relative_to(repo)}", "r2_v": 0.9}}\n')  # probed: no pass
    assert _run(repo, "probe", PYTHON=str(fake)).stdout.strip() == waiting
    staged = _run(repo, "stage").stdout
    assert "staged 2 finished runs" in staged and "staged the on-policy probes" in staged
    assert "results/studies/inference_vs_return/full/probes.jsonl" in _git(
        repo, "diff", "--cached", "--name-only").split()


def test_start_runs_each_lane_from_a_clean_worktree_of_main(repo: Path, tmp_path: Path) -> None:
    calls = tmp_path / "calls"
    calls.mkdir()
    hold = tmp_path / "hold"
    hold.touch()
    fake = tmp_path / "fake-nsrl"  # "nsrl" in its command line: status and start see it running
    fake.write_text('#!/usr/bin/env bash\n'
                    'echo "$OMP_NUM_THREADS $PYTHONPATH $*" > "$CALLS/$$"\n'
                    'for _ in $(seq 300); do [ -e "$HOLD" ] || exit 0; sleep 0.1; done\n')
    fake.chmod(0o755)
    probe = tmp_path / "fake-python"  # lane p's pass: records that it ran
    probe.write_text('#!/usr/bin/env bash\ntouch "$CALLS/../probed"\n')
    probe.chmod(0o755)
    _checkpoint(_run_folder(repo, "nav2d", "agent-tde-ogd_seed-100", "end"))
    env = {"PY": str(fake), "CALLS": str(calls), "HOLD": str(hold), "PYTHON": str(probe),
           "PROBE_EVERY": "1"}
    try:
        # started from the script's own folder: lane p still finds the script (and the repository)
        out = _run(repo, "start", "all", "fig4,fig5", "fig8@sac,oracle", where=str(Path(REL).parent), **env)
        assert out.returncode == 0, out.stderr
        assert "lane p: the on-policy probes of ended tde-ogd runs, every 1 s" in out.stdout
        tree = repo.parent / "campaign"
        assert _git(tree, "rev-parse", "HEAD") == _git(repo, "rev-parse", "main")
        deadline = time.monotonic() + 30
        while len(list(calls.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        recorded = sorted(p.read_text().strip() for p in calls.iterdir())
        assert recorded == [
            "1 ../campaign/src reproduce fig4 fig5 --budget full --out results/paper/full --workers 1",
            "1 ../campaign/src reproduce fig8 --budget full --out results/paper/full "
            "--agents sac,oracle --workers 1",
        ]
        status = _run(repo, "status").stdout
        assert "lane a (running)" in status and "lane b (running)" in status
        assert "lane p (running)" in status
        deadline = time.monotonic() + 30
        while not (tmp_path / "probed").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert (tmp_path / "probed").exists()
        again = _run(repo, "start", **env)
        assert again.returncode == 2
        assert "lane a is running" in again.stderr
        assert _run(repo, "stop").stdout.strip() == "campaign.sh: stopped"
        deadline = time.monotonic() + 30
        while "(running)" in _run(repo, "status").stdout and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "(running)" not in _run(repo, "status").stdout
        # an uncommitted edit in the worktree is refused: the runs would not be of a commit
        (tree / "stray.txt").write_text("edit\n")
        refused = _run(repo, "start", **env)
        assert refused.returncode == 2
        assert "has uncommitted changes" in refused.stderr
    finally:
        hold.unlink(missing_ok=True)  # the stand-ins exit within 0.1 s
