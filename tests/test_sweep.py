"""``nsrl sweep``: grid expansion and checks, folder names, skip/resume on rerun, a failure reported."""

import pytest
from conftest import nsrl

from nsrl.errors import UsageError
from nsrl.experiments.checkpoint import list_checkpoints
from nsrl.experiments.sweep import expand, run_name, status

BASE = """agent = "sac"
[env]
id = "Pendulum-v1"
hidden = ["m=0.5:2.0"]
[train]
steps = 400
checkpoint_every = 200
[sac]
hidden_sizes = [32, 32]
batch_size = 32
learning_starts = 100
"""


def sweep_file(tmp_path, grid: str):
    path = tmp_path / "sweep.toml"
    path.write_text(BASE + "[grid]\n" + grid + "\n")
    return path


def test_every_combination_is_one_validated_run(tmp_path):
    grid = 'agent = ["sac", "oracle"]\n"train.seed" = [0, 1, 2]\n"env.uncertainty" = ["low", "high"]'
    path = sweep_file(tmp_path, grid)
    runs = expand(path, tmp_path / "out")
    assert len(runs) == 12 and len({r.name for r in runs}) == 12
    first = runs[0]
    assert first.name == "agent-sac_seed-0_uncertainty-low" and first.config.train.threads == 1
    assert first.config.sac.batch_size == 32 and first.config.env.uncertainty == "low"
    assert run_name({"env.dynamics": 0.1, "tde.dynamics": "x"}) == "env.dynamics-0.1_tde.dynamics-x"
    assert status(first) == "new"


@pytest.mark.parametrize("grid, message", [
    ('"sac.nope" = [1]', "grid key 'sac.nope' is not a config setting"),
    ('"nope.x" = [1]', "no section 'nope'"),
    ("agent = []", "has an empty list"),
    ('"train.seed" = 3', "must be a list of values"),
    ('"sac.batch_size" = ["x"]', "sac.batch_size must be int"),
    ('agent = ["sac", "bogus"]', "unknown agent 'bogus'"),
    ('"train.steps" = [0]', "--steps must be positive"),
])
def test_bad_sweep_files_are_one_line_errors_before_anything_runs(tmp_path, grid, message):
    path = sweep_file(tmp_path, grid)
    p = nsrl("sweep", path, "--out", tmp_path / "out", check=False)
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_settings_without_a_default_value_can_be_swept_and_a_changed_sweep_is_refused(tmp_path):
    from nsrl.experiments.config import dump_config
    from nsrl.experiments.sweep import check_unchanged

    path = sweep_file(tmp_path, 'agent = ["slac"]\n"slac.pretrain_steps" = [5, 10]')
    runs = expand(path, tmp_path / "out")
    assert [r.config.slac.pretrain_steps for r in runs] == [5, 10]
    run = runs[0]
    run.out.mkdir(parents=True)
    (run.out / "config.toml").write_text(dump_config(run.config))
    check_unchanged(run)  # the same settings: fine
    run.config.train.steps = 800
    check_unchanged(run)  # a higher step target extends the run
    run.config.sac.batch_size = 64
    with pytest.raises(UsageError, match="holds a run with other settings"):
        check_unchanged(run)


def test_a_sweep_file_may_name_a_base_config_and_override_it_table_by_table(tmp_path):
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "base.toml").write_text(BASE)
    sweeps = tmp_path / "configs" / "sweeps"
    sweeps.mkdir()
    path = sweeps / "s.toml"
    path.write_text('base = "../base.toml"\n[sac]\nbatch_size = 16\n[grid]\n"train.seed" = [0, 1]\n')
    runs = expand(path, tmp_path / "out")
    assert [r.config.train.seed for r in runs] == [0, 1]
    cfg = runs[0].config
    assert cfg.sac.batch_size == 16 and cfg.sac.learning_starts == 100 and cfg.env.id == "Pendulum-v1"
    for text, message in [('base = "../none.toml"\n[grid]\nagent = ["sac"]\n', "base config"),
                          ('base = 3\n[grid]\nagent = ["sac"]\n', "base must be the path of a run config"),
                          ('base = "s.toml"\n[grid]\nagent = ["sac"]\n', "not a sweep file")]:
        path.write_text(text)
        p = nsrl("sweep", path, "--out", tmp_path / "out", check=False)
        assert p.returncode == 2 and message in p.stderr and len(p.stderr.splitlines()) == 1


def test_several_grid_tables_give_the_union_of_their_runs(tmp_path):
    """E.g. every agent at ten seeds, and a costly one at five: ``[[grid]]`` tables over the same keys."""
    path = tmp_path / "s.toml"
    path.write_text(BASE + '[[grid]]\nagent = ["sac", "oracle"]\n"train.seed" = [0, 1, 2]\n'
                    '[[grid]]\nagent = ["lilac", "sac"]\n"train.seed" = [0]\n')
    runs = expand(path, tmp_path / "out")
    assert [r.name for r in runs] == [f"agent-{a}_seed-{s}" for a in ("sac", "oracle") for s in (0, 1, 2)] \
        + ["agent-lilac_seed-0"]  # sac at seed 0 is in both: one run
    path.write_text(BASE + '[[grid]]\nagent = ["sac"]\n[[grid]]\n"train.seed" = [0]\n')
    p = nsrl("sweep", path, "--out", tmp_path / "out", check=False)
    assert p.returncode == 2 and "must name the same keys" in p.stderr and len(p.stderr.splitlines()) == 1


def test_no_grid_and_bad_options(tmp_path):
    (tmp_path / "plain.toml").write_text(BASE)
    with pytest.raises(UsageError, match=r"needs a \[grid\] table"):
        expand(tmp_path / "plain.toml", tmp_path / "out")
    path = sweep_file(tmp_path, 'agent = ["sac"]')
    for args, message in [(["--backend", "dask"], "local or ray"), (["--workers", "0"], "at least 1"),
                          (["--address", "x:1"], "for --backend ray")]:
        p = nsrl("sweep", path, "--out", tmp_path / "out", *args, check=False)
        assert p.returncode == 2 and message in p.stderr


def test_a_rerun_skips_finished_runs_resumes_interrupted_ones_and_reports_failures(
        tmp_path, sweep_in_process):
    path = sweep_file(tmp_path, '"train.seed" = [0, 1]\n"env.hidden" = [["m=0.5:2.0"], ["nope=1:2"]]')
    out = tmp_path / "out"
    p = nsrl("sweep", path, "--out", out, "--workers", "1", check=False)
    assert p.returncode == 1  # the two runs on a hidden parameter Pendulum lacks fail, twice each
    assert p.stdout.count("failed twice") == 2
    assert p.stdout.splitlines()[-1].startswith("sweep: 4/4 runs, 0 running, 2 failed, 0 left")
    good = [r for r in expand(path, out) if r.values["env.hidden"] == ["m=0.5:2.0"]]
    assert all(status(r) == "done" for r in good) and (out / "sweep.toml").is_file()
    def metrics():  # without the wall_time column
        return [line.rsplit(",", 1)[0] for line in (good[0].out / "metrics.csv").read_text().splitlines()]

    before = metrics()
    list_checkpoints(good[0].out / "checkpoints")[-1].unlink()  # as if killed after its first checkpoint
    assert status(good[0]) == "resume"
    p = nsrl("sweep", path, "--out", out, "--workers", "1", check=False)
    assert "4 runs, 1 already done, 3 to run" in p.stdout
    assert status(good[0]) == "done" and metrics() == before


def test_the_ray_backend_runs_each_run_as_a_task_and_reports_a_failure(tmp_path):
    """On a local Ray instance: one run done, one failing twice (Ray's own retry), reported."""
    pytest.importorskip("ray")
    path = sweep_file(tmp_path, '"env.hidden" = [["m=0.5:2.0"], ["nope=1:2"]]\n"train.steps" = [200]')
    out = tmp_path / "out"
    p = nsrl("sweep", path, "--out", out, "--backend", "ray", "--workers", "2", check=False)
    assert p.returncode == 1, p.stderr
    assert "on Ray" in p.stdout and p.stdout.count("failed twice") == 1 and "no attribute 'nope'" in p.stdout
    (good,) = [r for r in expand(path, out) if r.values["env.hidden"] == ["m=0.5:2.0"]]
    assert status(good) == "done"
    p = nsrl("sweep", path, "--out", out, "--backend", "ray", "--address", "127.0.0.1:1", check=False)
    assert p.returncode == 2 and "cannot connect to Ray" in p.stderr and len(p.stderr.splitlines()) == 1


def test_a_killed_sweep_takes_its_runs_with_it_and_a_rerun_finishes_them(tmp_path):
    """SIGKILL of the sweep ends its runs' processes too (no second process on a folder later)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    path = sweep_file(tmp_path, '"train.steps" = [1600]')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "nsrl.cli", "sweep", str(path), "--out", str(out), "--workers", "1"]
    sweeper = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    (run,) = expand(path, out)
    deadline = time.time() + 120
    while not list_checkpoints(run.out / "checkpoints") and time.time() < deadline:
        time.sleep(0.1)
    os.kill(sweeper.pid, signal.SIGKILL)
    sweeper.wait()
    time.sleep(1.0)
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(run.out) not in ps  # the run's nsrl train died with the sweep
    assert status(run) == "resume"
    p = nsrl("sweep", path, "--out", out)
    assert "1 to run" in p.stdout and status(run) == "done"


def test_a_run_made_before_a_setting_existed_is_kept_with_the_value_it_was_made_with(tmp_path):
    from nsrl.experiments.config import dump_config
    from nsrl.experiments.sweep import check_unchanged

    run = expand(sweep_file(tmp_path, '"train.seed" = [0]'), tmp_path / "out")[0]
    run.out.mkdir(parents=True)
    old = dump_config(run.config).replace('update = "fused"\n', "").replace('matmul = "auto"\n', "")
    (run.out / "config.toml").write_text(old)
    check_unchanged(run)  # sac.update/matmul absent: the run resumes as it began (autograd, fp32)
    (run.out / "config.toml").write_text(old.replace("[sac]\n", '[sac]\nupdate = "autograd"\n'))
    with pytest.raises(UsageError, match="holds a run with other settings"):
        check_unchanged(run)  # written after the key existed: the values must agree


def test_keys_added_to_a_sections_table_are_filled_with_the_value_old_runs_were_made_with(tmp_path):
    """``[tde.fit]`` is a table of the ``tde`` section: its added keys (``task_sampling``, the
    restarts) are filled in for a run folder written before them, at any depth."""
    from nsrl.experiments.config import RunConfig, added_keys_missing, dump_config, load_config
    from nsrl.experiments.sweep import check_unchanged

    cfg = RunConfig(agent="tde-ogd")
    cfg.tde.fit.task_sampling = "stratified"  # as if the default had changed since the run was made
    text = dump_config(cfg)
    for line in ('task_sampling = "stratified"\n', "restarts = 1\n", 'select = "v_min_share"\n',
                 "check_tasks = 40\n", "fits = 2\n"):
        assert line in text
        text = text.replace(line, "")
    path = tmp_path / "config.toml"
    path.write_text(text)
    assert {"tde.fit.task_sampling", "tde.fit.restarts"} <= added_keys_missing(path)
    old = load_config(path, saved=True).tde.fit
    assert (old.task_sampling, old.select, old.fits) == ("uniform", "v_linear", 1)  # what it was made with
    run = expand(sweep_file(tmp_path, '"train.seed" = [0]'), tmp_path / "out")[0]
    run.config = cfg
    run.out.mkdir(parents=True)
    (run.out / "config.toml").write_text(text)
    check_unchanged(run)  # the sweep accepts it so (its other settings agree)


def test_runs_that_differ_only_in_their_seed_train_as_packs_and_write_what_single_runs_write(
        tmp_path, sweep_in_process):
    path = sweep_file(tmp_path, 'agent = ["sac", "lilac"]\n"train.seed" = [0, 1, 2]')
    p = nsrl("sweep", path, "--out", tmp_path / "packed", "--workers", "1", "--pack", "2")
    assert "seeds in packs of up to 2" in p.stdout and "6/6 runs, 0 running, 0 failed" in p.stdout
    runs = expand(path, tmp_path / "packed")
    packed = {r.name: (r.out / "provenance.jsonl").read_text() for r in runs}
    assert '"pack": [0, 1]' in packed["agent-sac_seed-1"] and '"pack"' not in packed["agent-sac_seed-2"]
    assert '"pack"' not in packed["agent-lilac_seed-0"]  # lilac does not pack: one run each
    nsrl("sweep", path, "--out", tmp_path / "single", "--workers", "1")
    for r in runs:
        if r.values["agent"] == "sac":
            alone = tmp_path / "single" / r.name
            assert (r.out / "metrics.csv").read_text().count("\n") == 3
            assert [ln.rsplit(",", 1)[0] for ln in (r.out / "metrics.csv").read_text().splitlines()] == \
                [ln.rsplit(",", 1)[0] for ln in (alone / "metrics.csv").read_text().splitlines()]
    p = nsrl("sweep", path, "--out", tmp_path / "x", "--pack", "0", check=False)
    assert p.returncode == 2 and "--pack must be at least 1" in p.stderr
