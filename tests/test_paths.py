"""No committed file holds an absolute path of a machine: pages and records name paths relative to
the repository or the run folder, so a reader elsewhere can use them."""

from __future__ import annotations

import re
from pathlib import Path

from conftest import committed_files

from nsrl.experiments.provenance import portable_argv, portable_path

ROOT = Path(__file__).resolve().parents[1]
#: Folders a machine's paths start with (this checkout's own root is checked too).
MACHINE = re.compile(r"(?<![\w.~-])/(?:home|Users|root|work|mnt|srv)/[\w.+-]+/")


def test_no_committed_file_holds_a_machines_absolute_path():
    found = []
    for path in committed_files():
        name = str(path.relative_to(ROOT))
        if path.is_symlink() or not path.is_file() or name == "tests/test_paths.py":
            continue
        data = path.read_bytes()
        if b"\0" in data[:4096]:
            continue  # binary (a PNG, a checkpoint)
        text = data.decode("utf-8", "replace")
        if str(ROOT) + "/" in text or MACHINE.search(text):
            found.append(name)
    assert not found, f"absolute paths in {len(found)} files, e.g. {found[:5]}"


def test_records_make_paths_portable(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").mkdir()
    assert portable_path(tmp_path / "runs" / "a") == "runs/a"
    assert portable_path("/elsewhere/x") == "/elsewhere/x" and portable_path("rel/x") == "rel/x"
    argv = ["/some/venv/bin/nsrl", "train", "--out", str(tmp_path / "runs" / "a"), "--steps", "5"]
    assert portable_argv(argv) == ["nsrl", "train", "--out", "runs/a", "--steps", "5"]
    module = ["/site/nsrl/cli/__main__.py", f"--out={tmp_path / 'runs' / 'b'}", "x=1"]
    assert portable_argv(module) == ["nsrl", "--out=runs/b", "x=1"]
