"""nsrl installed from its wheel, outside the repository, has every command: the paper's sweep files
and the demo's reference curves ship inside the package."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, timeout=600)
    said = proc.stdout[-2000:] + proc.stderr[-2000:]
    assert proc.returncode == 0, f"{cmd} failed ({proc.returncode}): {said}"
    return proc


def test_the_wheel_works_outside_the_repository(tmp_path):
    dist = tmp_path / "dist"
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist),
         str(ROOT)], cwd=tmp_path)
    (wheel,) = dist.glob("nsrl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "nsrl/data/paper/small/fig5_nav2d.toml" in names and "nsrl/data/demo/tde-ogd-s0.csv" in names
    # A fresh venv with the wheel alone; its dependencies come from this environment's site-packages
    # (a path in a .pth file: that folder's own .pth files, e.g. the editable install's, are not read).
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", str(venv)], cwd=tmp_path)
    site = next((venv / "lib").glob("python3*/site-packages"))
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run([str(venv / "bin" / "pip"), "install", "-q", "--no-deps", "--no-index", str(wheel)], cwd=tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = run([str(venv / "bin" / "python"), "-c", "import nsrl; print(nsrl.__file__)"], elsewhere, env)
    assert where.stdout.strip().startswith(str(site)), where.stdout
    nsrl = str(venv / "bin" / "nsrl")
    assert "nsrl/Nav2D-v0" in run([nsrl, "envs"], elsewhere, env).stdout
    plan = run([nsrl, "reproduce", "fig5", "--budget", "smoke", "--dry-run"], elsewhere, env).stdout
    assert "fig5 nav2d: 18 runs" in plan and str(site) in plan
    run([nsrl, "train", "--env", "Pendulum-v1", "--steps", "300", "--out", "r", "--threads", "1",
         "--set", "sac.learning_starts=100", "--set", "sac.hidden_sizes=[16, 16]"], elsewhere, env)
    assert (elsewhere / "r" / "metrics.csv").read_text().count("\n") >= 2
