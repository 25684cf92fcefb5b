"""Runs share TDE fits through a store (nsrl.tde.store): the same bits as fitting, trained once."""

import json
import threading
import time

import numpy as np
import pytest
import torch
from conftest import PENDULUM, nsrl
from test_tde import TINY, drift_env
from test_tde_agents import FAST, TINY_TDE, table

from nsrl.experiments.sweep import local
from nsrl.experiments.sweep.spec import expand
from nsrl.tde.config import TDEConfig, config_dict
from nsrl.tde.data import TaskData
from nsrl.tde.fit import config_from_dict, fit_tde, new_model
from nsrl.tde.store import STORE_ENV, FitStore, fit_key

TWO_FITS = ["--set", "tde.fit.fits=2", "--set", "tde.fit.check_tasks=10"]


def tiny_data(seed=0, n_tasks=3, transitions=20, obs_dim=3, act_dim=1):
    rng = np.random.default_rng(seed)
    return TaskData(tau_NMT=rng.normal(size=(n_tasks, transitions, 2 * obs_dim + act_dim + 1)),
                    tasks_NH=rng.uniform(size=(n_tasks, 1)), hidden_names=("m",), obs_dim=obs_dim,
                    act_dim=act_dim, discrete=False, env_steps=n_tasks * transitions)


def test_runs_in_other_cells_load_the_fit_and_train_what_a_fresh_fit_trains(tmp_path, monkeypatch):
    args = [*PENDULUM, "--agent", "tde-ogd", "--seed", 5, "--steps", 300, *TINY_TDE, *TWO_FITS, *FAST]
    monkeypatch.setenv(STORE_ENV, str(tmp_path / "fits"))
    nsrl("train", *args, "--dynamics", "low", "--out", tmp_path / "low")
    nsrl("train", *args, "--dynamics", "high", "--out", tmp_path / "high")
    monkeypatch.setenv(STORE_ENV, "")  # no store: fitted in the run
    nsrl("train", *args, "--dynamics", "high", "--out", tmp_path / "alone")

    first, second, alone = (json.loads((tmp_path / r / "tde_report.json").read_text())
                            for r in ("low", "high", "alone"))
    assert [s["hit"] for s in first["store"]] == [False, False]  # each of the two fits trained once
    assert [s["hit"] for s in second["store"]] == [True, True]  # and loaded in the other cell
    assert [s["key"] for s in second["store"]] == [s["key"] for s in first["store"]]
    assert "store" not in alone
    # the loaded fits are the fits: the same kept fit, weights and report, and the same training
    same = lambda r: {k: v for k, v in r.items() if k not in ("store", "seconds")}  # noqa: E731
    assert same(second) == same(alone)
    a, b = torch.load(tmp_path / "high" / "tde.pt"), torch.load(tmp_path / "alone" / "tde.pt")
    assert a["config"] == b["config"] and a["state_dict"].keys() == b["state_dict"].keys()
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in b["state_dict"])
    # the seconds a run reports are its own: a loaded fit's training seconds are the trainer's
    assert set(second["seconds"]) == {"collect", "check"} and "autoencoder" in first["seconds"]
    assert [s["seconds"] for s in second["store"]] == [s["seconds"] for s in first["store"]]
    assert table(tmp_path / "high") == table(tmp_path / "alone")
    assert table(tmp_path / "high") != table(tmp_path / "low")  # the cells differ after the fit


@pytest.mark.parametrize("env_id", ["nsrl/Nav2D-v0", "nsrl/DroneWind-v0"])
def test_a_fits_transitions_are_the_same_in_every_cell(env_id):
    """Why one seed's runs in Fig. 4's six cells can share a fit: its tasks are pinned."""
    from nsrl import make_env
    from nsrl.tde.data import collect_task_data

    data = [collect_task_data(make_env(env_id, dynamics=d, uncertainty=u), 3, 100, 7, switch_prob=0.1).tau_NMT
            for d, u in (("low", "low"), ("high", "high"), ("low", "mid"))]
    assert all(np.array_equal(data[0], d) for d in data[1:])


def test_agents_share_a_fit_only_where_its_settings_agree(tmp_path, monkeypatch):
    monkeypatch.setenv(STORE_ENV, str(tmp_path / "fits"))
    args = [*PENDULUM, "--seed", 6, "--steps", 150, *TINY_TDE, *FAST]  # one fit: its store is one entry
    reports = {}
    for agent in ("tde-ogd", "te-ogd", "tde"):
        nsrl("train", *args, "--agent", agent, "--out", tmp_path / agent)
        reports[agent] = json.loads((tmp_path / agent / "tde_report.json").read_text())["store"]
    assert reports["tde-ogd"]["hit"] is False
    assert reports["te-ogd"]["hit"] is False  # no CycleGAN: another fit
    assert reports["tde"] == {**reports["tde-ogd"], "hit": True}  # no OGD: the same fit, loaded
    assert reports["te-ogd"]["key"] != reports["tde-ogd"]["key"]


def test_a_fit_key_changes_with_every_input_of_the_fit():
    data, cfg = tiny_data(), config_dict(TDEConfig(tasks=3))
    rng = lambda: np.random.default_rng([0, 0xF17])  # noqa: E731
    torch.manual_seed(0)
    key = fit_key(data, cfg, 0, rng())
    torch.manual_seed(0)
    assert fit_key(tiny_data(), config_dict(TDEConfig(tasks=3)), 0, rng()) == key  # equal inputs, equal keys
    changed = tiny_data()
    changed.tau_NMT[1, 2, 3] += 1e-12
    others = [fit_key(changed, cfg, 0, rng()),
              fit_key(data, config_dict(TDEConfig(tasks=3, ae_steps=7)), 0, rng()),
              fit_key(data, cfg, 1, rng()),
              fit_key(data, cfg, 0, np.random.default_rng(1))]
    torch.manual_seed(1)
    others.append(fit_key(data, cfg, 0, rng()))  # another torch RNG state
    torch.manual_seed(0)
    before = torch.get_float32_matmul_precision()
    try:
        torch.set_float32_matmul_precision("medium")  # other numerics
        others.append(fit_key(data, cfg, 0, rng()))
    finally:
        torch.set_float32_matmul_precision(before)
    assert len({key, *others}) == 7


def test_two_processes_wanting_one_fit_train_it_once(tmp_path):
    store, data, cfg = FitStore(tmp_path), tiny_data(), TDEConfig(tasks=3)
    trained, results = [], []

    def train():
        trained.append(1)
        time.sleep(0.3)  # long enough for the other to ask while this one trains
        return new_model(data, cfg), {"seed": 0}

    threads = [threading.Thread(target=lambda: results.append(store.fit("k" * 64, 3, 1, train)))
               for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(trained) == 1
    assert sorted(r["store"]["hit"] for _, r in results) == [False, True]
    assert [r["seed"] for _, r in results] == [0, 0]


def test_of_two_fits_one_trains_while_another_process_trains_the_other(tmp_path):
    cfg = config_from_dict({**TINY, "fits": 2, "check_tasks": 10})
    _, ref = fit_tde(drift_env, cfg, seed=4, progress=False, store=FitStore(tmp_path / "ref"))
    first, second = (s["key"] for s in ref["store"])
    store, result = FitStore(tmp_path / "store"), []
    with store.claim(first):  # another process trains fit 0 now
        worker = threading.Thread(target=lambda: result.append(fit_tde(drift_env, cfg, seed=4, progress=False,
                                                                         store=store)))
        worker.start()
        deadline = time.monotonic() + 60
        # (has(), not get(): loading a model here would draw from the torch RNG the fit draws from)
        while not store.has(second) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert store.has(second)  # fit 1 trained meanwhile, not waiting for fit 0
        assert worker.is_alive() and not store.has(first)
    # the other process ended without storing fit 0: the waiting run trains it itself
    worker.join(60)
    _, report = result[0]
    assert [s["hit"] for s in report["store"]] == [False, False]
    assert report["fit"] == ref["fit"] and json.dumps(report["fits"]) == json.dumps(ref["fits"])  # nan-safe


def test_a_failed_fit_stores_nothing(tmp_path):
    store = FitStore(tmp_path)

    def fail():
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        store.fit("f" * 64, 3, 1, fail)
    assert store.get("f" * 64, 3, 1) is None


def test_an_unreadable_entry_is_fitted_again_and_an_unwritable_store_only_warns(tmp_path):
    data, cfg = tiny_data(), TDEConfig(tasks=3)
    trained = []

    def train():
        trained.append(1)
        return new_model(data, cfg), {"seed": 0}

    store = FitStore(tmp_path / "store")
    store.fit("a" * 64, 3, 1, train)
    (tmp_path / "store" / "aa" / ("a" * 64) / "report.json").write_text("")  # cut short by a crash
    assert store.get("a" * 64, 3, 1) is None
    _, report = store.fit("a" * 64, 3, 1, train)
    assert len(trained) == 2 and report["store"]["hit"] is False and store.get("a" * 64, 3, 1) is not None
    (tmp_path / "file").write_text("")
    with pytest.warns(UserWarning, match="not stored"):
        assert not FitStore(tmp_path / "file" / "store").put("b" * 64, new_model(data, cfg), {})
    assert len(trained) == 2


def test_a_sweep_gives_its_runs_one_store_and_keeps_one_the_user_set(tmp_path, monkeypatch):
    spec = tmp_path / "s.toml"
    spec.write_text('agent = "sac"\n[env]\nid = "Pendulum-v1"\n[train]\nsteps = 10\n'
                    '[grid]\n"train.seed" = [0, 1]\n')
    runs = expand(spec, tmp_path / "out")
    monkeypatch.delenv(STORE_ENV, raising=False)
    assert {local.run_environ(r)[STORE_ENV] for r in runs} == {str(tmp_path / "out" / "tde_fits")}
    monkeypatch.setenv(STORE_ENV, "")
    assert local.run_environ(runs[0])[STORE_ENV] == ""


def test_the_code_a_fit_runs_is_tde_and_the_layers_below_it():
    import tomllib
    from pathlib import Path

    from nsrl.tde.store import FIT_CODE

    layers = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    contract = layers["tool"]["importlinter"]["contracts"][0]["layers"]
    below = [m.strip().removeprefix("nsrl.") for layer in contract[contract.index("nsrl.tde"):]
             for m in layer.split("|")]
    assert sorted(FIT_CODE) == sorted(below)
