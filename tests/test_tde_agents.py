"""The paper's agents end to end: tde-ogd, tde, te-ogd train, checkpoint (TDE + OGD windows), resume."""

import csv
import json

import pytest
from conftest import PENDULUM, nsrl

TINY_TDE = ["--set", "tde.fit.fits=1", "--set", "tde.fit.tasks=2", "--set", "tde.fit.transitions=150",
            "--set", "tde.fit.gan_steps=10",
            "--set", "tde.fit.ae_steps=20", "--set", "tde.fit.batch_size=32",
            "--set", "tde.fit.ae_layers=[16]", "--set", "tde.fit.gen_layers=[16]",
            "--set", "tde.fit.disc_layers=[16]", "--set", "tde.fit.u_dim=4"]
FAST = ["--set", "sac.hidden_sizes=[16, 16]", "--set", "sac.batch_size=16",
        "--set", "sac.learning_starts=100", "--threads", "1", "--set", "ogd.window=3"]


def table(run):
    with open(run / "metrics.csv", newline="") as f:
        return [(r["step"], r["episode"], r["return"], r["length"]) for r in csv.DictReader(f)]


@pytest.mark.parametrize("agent", ["tde-ogd", "tde", "te-ogd"])
def test_agent_trains_and_saves_its_tde(tmp_path, agent):
    out = tmp_path / agent
    two_fits = ["--set", "tde.fit.fits=2", "--set", "tde.fit.check_tasks=10"]  # the default is 2
    nsrl("train", *PENDULUM, "--agent", agent, "--steps", 400, "--out", out, *TINY_TDE, *two_fits, *FAST)
    assert len(table(out)) == 2
    assert (out / "tde.pt").is_file()
    report = json.loads((out / "tde_report.json").read_text())
    # Two fits of 2 tasks x 150 and the 10 x 100 check transitions that chose between them, apart
    # from the 400 RL steps.
    assert report["env_steps"] == 2 * 300 + 10 * 100
    assert len(report["fits"]) == 2 and report["fit"] in (0, 1)
    summary = json.loads(nsrl("eval", out, "--episodes", 1).stdout)
    assert summary["agent"] == agent


def test_tde_ogd_resume_continues_exactly(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    args = [*PENDULUM, "--agent", "tde-ogd", "--seed", 3, *TINY_TDE, *FAST, "--checkpoint-every", 200]
    nsrl("train", *args, "--steps", 800, "--out", a)
    nsrl("train", *args, "--steps", 400, "--out", b)
    nsrl("train", "--resume", b, "--steps", 800)  # extends from the step-400 checkpoint
    # the extension starts a fresh episode at step 400 exactly as the long run does (episodes are
    # 200 steps and the 400-step checkpoint falls on an episode end), so the tables agree
    assert table(b) == table(a)


def test_reusing_a_fitted_tde_file_and_shape_mismatch(tmp_path):
    out = tmp_path / "first"
    nsrl("train", *PENDULUM, "--agent", "tde", "--steps", 200, "--out", out, *TINY_TDE, *FAST)
    again = tmp_path / "again"
    nsrl("train", *PENDULUM, "--agent", "tde", "--steps", 200, "--out", again, *FAST,
         "--tde", out / "tde.pt")
    assert json.loads((again / "tde_report.json").read_text())["source"].endswith("tde.pt")
    p = nsrl("train", *PENDULUM, "--agent", "tde", "--steps", 200, "--out", tmp_path / "none",
             "--tde", tmp_path / "missing.pt", check=False)
    assert p.returncode == 2 and "no TDE model file" in p.stderr and len(p.stderr.splitlines()) == 1
    assert not (tmp_path / "none").exists()
    p = nsrl("train", "--env", "nsrl/Nav2D-v0", "--agent", "tde", "--steps", 200,
             "--out", tmp_path / "bad", "--set", f"tde.file='{out / 'tde.pt'}'", check=False)
    assert p.returncode == 2 and "obs" in p.stderr and not (tmp_path / "bad").exists()


def tb_scalars(run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    return {tag: [e.value for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_ogd_logs_the_share_of_the_gradient_it_removes(tmp_path):
    for agent in ("tde-ogd", "tde"):
        nsrl("train", *PENDULUM, "--agent", agent, "--steps", 400, "--out", tmp_path / agent, *TINY_TDE,
             *FAST, "--set", "train.log_every=100")
    logged = tb_scalars(tmp_path / "tde-ogd")
    for net in ("actor", "critic"):
        values = logged[f"ogd/removed_frac_{net}"]
        assert len(values) == 4  # steps 100, 200, 300, 400: updates start at step 100
        assert values[0] == 0.0  # the one update by step 100 met an empty window
        assert all(0.0 < v < 1.0 for v in values[1:]), values  # a window of 3 removes some, not all
    assert not [t for t in tb_scalars(tmp_path / "tde") if t.startswith("ogd/")]  # tde has no OGD


REFIT = ["--set", "tde.refit_at=[300, 500]", "--set", "tde.refit_transitions=60"]


def test_refit_on_policy_data_resumes_exactly_and_reports_its_env_steps(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    args = [*PENDULUM, "--agent", "tde-ogd", "--seed", 4, *TINY_TDE, *FAST, *REFIT, "--checkpoint-every", 200]
    nsrl("train", *args, "--steps", 800, "--out", a)
    nsrl("train", *args, "--steps", 400, "--out", b)  # the refit at 300 before the checkpoint at 400
    nsrl("train", "--resume", b, "--steps", 800)  # the refit at 500 after it
    assert table(b) == table(a)
    report = json.loads((a / "tde_report.json").read_text())
    assert [r["at_env_step"] for r in report["refits"]] == [300, 500]
    assert report["refit_env_steps"] == 2 * 2 * 60 and report["env_steps"] == 300  # the first fit's
    assert (a / "tde_refit.pt").is_file() and (a / "tde.pt").is_file()
    def untimed(refits):
        return [{k: v for k, v in r.items() if k not in ("seconds", "wall_s")} for r in refits]

    assert untimed(json.loads((b / "tde_report.json").read_text())["refits"]) == untimed(report["refits"])


def test_bad_refit_settings_are_refused_in_one_line(tmp_path):
    for value, words in (("[500, 300]", "increasing"), ("[0]", "positive"), ("3", "list")):
        p = nsrl("train", *PENDULUM, "--agent", "tde-ogd", "--steps", 200, "--out", tmp_path / "x",
                 "--set", f"tde.refit_at={value}", check=False)
        assert p.returncode == 2 and words in p.stderr and len(p.stderr.splitlines()) == 1, p.stderr
        assert not (tmp_path / "x").exists()


def test_paper_flag_gives_the_papers_tde_whatever_the_additions_say():
    from nsrl.agents.tde_ogd import TDEAgentConfig
    from nsrl.tde import TDEConfig

    fit = TDEConfig(task_switch_prob=0.2, ae_steps=50, restarts=3, fits=2)
    cfg = TDEAgentConfig(refit_at=[100], filter_window=3, fit=fit, paper=True)
    paper = cfg.effective()
    assert paper.refit_at == [] and paper.filter_window == 1 and paper.fit.task_switch_prob == 0.0
    assert paper.fit.fits == 1 and paper.fit.restarts == 1  # the paper's one fit
    consensus = TDEConfig(fits=1, restarts=3, select="consensus")  # needs restarts: moot with one fit
    assert TDEAgentConfig(fit=consensus, paper=True).effective().fit.restarts == 1
    assert paper.fit.ae_steps == 50  # the other settings stay
    assert TDEAgentConfig(refit_at=[100]).effective().refit_at == [100]
