"""The one answer to "is this run finished?" (RunFolder.status), on folders built by hand."""

from __future__ import annotations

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
