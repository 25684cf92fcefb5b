"""The one answer to "is this run finished?" (RunFolder.status), on folders built by hand."""

from __future__ import annotations

from nsrl.experiments import provenance
from nsrl.experiments.run_folder import RunFolder


def test_status_new_partial_done_and_a_copied_record(tmp_path):
    run = RunFolder(tmp_path / "r")
    assert run.status(300) == "new" and not run.holds_run()
    run.path.mkdir()
    assert run.status(300) == "new"  # an empty folder holds no run
    (run.path / "config.toml").write_text("")
    assert run.status(300) == "partial"  # started, no checkpoint yet
    (run.path / "provenance.jsonl").write_text("{}\n")
    (run.path / "metrics.csv").write_text("step\n")
    (run.path / "checkpoints").mkdir()
    (run.path / "checkpoints" / "step_0000000200.pt").write_bytes(b"")
    assert run.latest_step() == 200 and run.status(300) == "partial"
    (run.path / "checkpoints" / "step_0000000300.pt").write_bytes(b"")
    assert run.status(300) == "done" and run.status(400) == "partial"
    copied = RunFolder(tmp_path / "copied")
    copied.path.mkdir()
    (copied.path / "metrics.csv").write_text("step\n")
    assert copied.is_copied_record() and copied.status(10**6) == "done"


def test_a_finished_run_stays_done_without_its_checkpoints_and_resume_says_so(tmp_path):
    import shutil

    from conftest import FAST, PENDULUM, nsrl

    out = tmp_path / "r"
    nsrl("train", *PENDULUM, "--steps", 400, "--eval-every", 0, "--out", out, *FAST)
    ends = [r for r in provenance.read(out) if r["event"] == "end"]
    assert [e["step"] for e in ends] == [400] and ends[0]["wall_s"] >= 0
    rows = (out / "metrics.csv").read_text()
    shutil.rmtree(out / "checkpoints")  # kept to save disk, or copied into results/ with its provenance
    folder = RunFolder(out)
    assert folder.kept_without_checkpoints()
    assert folder.status(400) == "done" and folder.status(600) == "partial"
    p = nsrl("train", "--resume", out)
    assert "already done (400 of 400 steps; its checkpoints are gone" in p.stderr
    p = nsrl("train", "--resume", out, "--steps", 600, check=False)
    assert p.returncode == 2 and "its checkpoints are gone: it cannot be extended" in p.stderr
    assert (out / "metrics.csv").read_text() == rows  # nothing lost
