"""What a run computes in is chosen by what the CPU really runs, refused where it would be silently
different, and on record in the run's provenance."""

from __future__ import annotations

import pytest
from conftest import nsrl as cli

import nsrl
from nsrl import hardware
from nsrl.errors import UsageError
from nsrl.experiments import provenance

SMALL = {"hidden_sizes": [16, 16], "batch_size": 16, "learning_starts": 50}


def test_provenance_records_the_path_the_update_took(tmp_path):
    run = nsrl.train("Pendulum-v1", agent="sac", steps=120, seed=1, out=tmp_path / "r",
                     sac=SMALL, train={"eval_every": 0, "threads": 1})
    rec = provenance.read(run)[0]["numerics"]
    assert rec["cpu"] == hardware.cpu_model() and rec["cpu"]
    assert rec["bf16_matmuls_run"] == hardware.bf16_matmuls_run()
    assert rec["amx"] == hardware.has_amx()
    assert rec["sac.matmul"] == "auto" and rec["sac.update"] == "fused"
    assert rec["sac.hidden_matmuls"] == ("bf16" if hardware.bf16_pays() else "fp32")
    assert rec["train.matmul_precision"] == "highest"


def test_forced_bf16_that_would_not_run_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    monkeypatch.setattr(hardware, "bf16_matmuls_run", lambda: False)
    out = tmp_path / "r"
    with pytest.raises(UsageError, match=r"would run in fp32; use 'auto' or 'fp32'"):
        nsrl.train("Pendulum-v1", agent="sac", steps=120, out=out, sac={**SMALL, "matmul": "bf16"})
    assert not out.exists()


@pytest.mark.skipif(hardware.bf16_matmuls_run(), reason="bf16 runs on this CPU: nothing to refuse")
def test_cli_refuses_forced_bf16_in_one_line(tmp_path):
    p = cli("train", "--env", "Pendulum-v1", "--steps", 100, "--out", tmp_path / "r",
            "--set", "sac.matmul=bf16", check=False)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "sac.matmul = 'bf16'" in p.stderr and not (tmp_path / "r").exists()
