import os
import subprocess
import sys
from pathlib import Path

import pytest

#: Small networks and an early start keep CLI runs to seconds.
FAST = ["--set", "sac.hidden_sizes=[32, 32]", "--set", "sac.batch_size=32",
        "--set", "sac.learning_starts=100", "--threads", "1"]
PENDULUM = ["--env", "Pendulum-v1", "--hidden", "m=0.5:2.0"]


def nsrl(*args, check=True, **kw) -> subprocess.CompletedProcess:
    """Run the CLI in a subprocess, as a user would."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    proc = subprocess.run([sys.executable, "-m", "nsrl.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"nsrl {args} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture
def tmp_runs(tmp_path: Path) -> Path:
    return tmp_path
