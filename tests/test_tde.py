"""TDE (Algorithm 1): losses (eq. 7-11) and where their gradients go, model files, online inference,
fitting determinism, the CLI, and decomposition on a toy env where ``v`` is plainly identifiable."""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn
from torch.nn import functional as F

from nsrl.cli.tde import add_tde_commands, run_tde_command
from nsrl.envs import HiddenParam, NonStationary, make_env
from nsrl.errors import OneLineParser, UsageError
from nsrl.experiments.config import RunConfig, from_dict
from nsrl.nn import mlp
from nsrl.tde import TDEConfig, TDEModel, collect_task_data, fit_tde, probe
from nsrl.tde.cyclegan import LOSS_NAMES, train_cyclegans, train_pairs
from nsrl.tde.data import TaskSwitcher
from nsrl.tde.filter import VFilter
from nsrl.tde.fit import choose_pairs, config_from_dict, new_model
from nsrl.tde.loss_log import LossLog
from nsrl.tde.losses import (
    AEWeights,
    ae_loss,
    autoencoder_losses,
    cycle_loss,
    gan_d_loss,
    gan_g_loss,
    recon_loss,
    rms_norm,
    sim_loss,
    sim_loss_decoded,
    swap_loss,
    variance_floor,
)
from nsrl.tde.networks import Decoder, Discriminator, Encoder, Generator, Normalizer, StackedMLP
from nsrl.tde.probe import crossfit_knn, crossfit_predictions, ols_r2, r2_score, task_bootstrap_r2
from nsrl.tde.quality import fit_quality, task_share


# -- a toy env: s' = s + a + v, with s drawn afresh each (one-step) episode ---------------------------
class Drift(gym.Env):
    """``s' = s + a + (vx, vy)``, reward ``-|s'|``; one-step episodes from ``s ~ U(-1, 1)^2``."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.vx, self.vy = 0.0, 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self.s = self.np_random.uniform(-1, 1, 2)
        return self.s.astype(np.float32), {}

    def step(self, a: Any) -> tuple[Any, float, bool, bool, dict]:
        self.s = self.s + np.asarray(a, dtype=np.float64) + np.array([self.vx, self.vy])
        return self.s.astype(np.float32), float(-np.linalg.norm(self.s)), False, True, {}


def drift_env() -> NonStationary:
    return NonStationary(Drift(), [HiddenParam("vx", -1, 1), HiddenParam("vy", -1, 1)], 0.0, 1.0)


#: Small and short: the toy's decomposition in about 15 s on one thread.
TOY = dict(fits=1, tasks=6, transitions=400, gan_steps=400, ae_steps=1200, batch_size=64, gen_layers=(64, 64),
           disc_layers=(64, 64), ae_layers=(64, 64), u_dim=8)
#: Tiny: for plumbing (files, determinism, CLI), not quality.
TINY = dict(fits=1, tasks=3, transitions=40, gan_steps=5, ae_steps=5, batch_size=16, gen_layers=(8,),
            disc_layers=(8,), ae_layers=(8,), u_dim=3, log_every=2)


@pytest.fixture(autouse=True)
def _one_thread() -> Any:
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _grads(module: nn.Module) -> list[torch.Tensor | None]:
    return [p.grad for p in module.parameters()]


def _reached(module: nn.Module) -> bool:
    """Whether a backward pass put a non-zero gradient on some parameter of ``module``."""
    return any(g is not None and bool(g.abs().sum() > 0) for g in _grads(module))


class Shift(nn.Module):
    """A 'generator' that adds a constant."""

    def __init__(self, c: float) -> None:
        super().__init__()
        self.c = c

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.c


class Const(nn.Module):
    """A 'discriminator' with a constant score."""

    def __init__(self, c: float) -> None:
        super().__init__()
        self.c = c

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full((x.shape[0],), self.c)


# -- loss values on hand-made cases -------------------------------------------------------------------
def test_rms_norm_is_per_sample_l2_over_sqrt_dim() -> None:
    x = torch.tensor([[3.0, 4.0], [0.0, 0.0]])
    y = torch.zeros(2, 2)
    # sample 0: ||(3, 4)|| / sqrt(2) = 5 / sqrt 2; sample 1: 0 (plus the sqrt's epsilon)
    assert float(rms_norm(x, y)) == pytest.approx((5 / math.sqrt(2) + 1e-4) / 2, abs=1e-5)


def test_cycle_loss_value() -> None:
    x = torch.randn(5, 3)
    assert float(cycle_loss(nn.Identity(), nn.Identity(), x, x)) == 0.0
    # G_ji(G_ij(x)) = x + 2 - 0.5: |1.5| in each direction (eq. 10)
    assert float(cycle_loss(Shift(2.0), Shift(-0.5), x, x)) == pytest.approx(3.0)


def test_gan_losses_values() -> None:
    x = torch.randn(4, 3)
    c = 0.3
    assert float(gan_d_loss(Const(c), x, x, "lsgan")) == pytest.approx(0.5 * ((c - 1) ** 2 + c**2))
    assert float(gan_g_loss(Const(c), x, "lsgan")) == pytest.approx(0.5 * (c - 1) ** 2)
    # eq. 11 at D = sigmoid(0) = 1/2: -log(1/2) - log(1 - 1/2)
    assert float(gan_d_loss(Const(0.0), x, x, "bce")) == pytest.approx(2 * math.log(2))
    assert float(gan_g_loss(Const(0.0), x, "bce")) == pytest.approx(math.log(2))
    with pytest.raises(ValueError):
        gan_d_loss(Const(0.0), x, x, "wgan")


@torch.no_grad()
def test_autoencoder_loss_values() -> None:
    dec = Decoder(3, 2, 1, (4,))
    for p in dec.parameters():
        nn.init.zeros_(p)  # dec(...) = 0
    x = torch.tensor([[1.0, 2.0, 2.0]])  # ||x|| = 3
    u, v = torch.ones(1, 2), torch.ones(1, 1)
    assert float(ae_loss(dec, u, v, x)) == pytest.approx(3 / math.sqrt(3), abs=1e-5)  # eq. 9
    assert float(recon_loss(dec, u, x)) == pytest.approx(3 / math.sqrt(3), abs=1e-5)  # eq. 7
    assert float(swap_loss(dec, u, v, x)) == pytest.approx(3 / math.sqrt(3), abs=1e-5)
    u2 = torch.tensor([[1.0, 3.0]])
    assert float(sim_loss(u, u2)) == pytest.approx(2 / math.sqrt(2), abs=1e-5)  # eq. 8
    assert float(sim_loss_decoded(dec, u, u2)) == pytest.approx(0.0, abs=1e-3)


def test_variance_floor_value() -> None:
    u = torch.tensor([[0.0, 0.0], [2.0, 0.0]])  # batch stds: sqrt(2), 0
    assert float(variance_floor(u, 1.0)) == pytest.approx((0.0 + 1.0) / 2)
    assert float(variance_floor(u[:1], 1.0)) == 0.0


# -- gradients reach only the intended networks --------------------------------------------------------
def test_discriminator_loss_does_not_reach_generators() -> None:
    g, d = Generator(6, 2, (8,)), Discriminator(6, (8,))
    nn.init.normal_(g.net[-1].weight)  # leave the identity start, so G's output depends on its weights
    x_i, x_j = torch.randn(8, 6), torch.randn(8, 6)
    gan_d_loss(d, x_j, g(x_i)).backward()
    assert _reached(d)
    assert all(grad is None for grad in _grads(g))


def test_generator_losses_reach_generators() -> None:
    g_ij, g_ji, d = Generator(6, 2, (8,)), Generator(6, 2, (8,)), Discriminator(6, (8,))
    for g in (g_ij, g_ji):
        nn.init.normal_(g.net[-1].weight)  # off the identity, where eq. 10 is exactly 0 and flat
    x_i, x_j = torch.randn(8, 6), torch.randn(8, 6)
    (gan_g_loss(d, g_ij(x_i)) + cycle_loss(g_ij, g_ji, x_i, x_j)).backward()
    assert _reached(g_ij)
    assert _reached(g_ji)


def test_sim_loss_reaches_encoder_only() -> None:
    enc, dec = Encoder(6, 3, 2, (8,)), Decoder(6, 3, 2, (8,))
    x, x2 = torch.randn(8, 6), torch.randn(8, 6)
    sim_loss(enc(x)[0], enc(x2)[0]).backward()
    assert _reached(enc.net_u)
    assert not _reached(enc.net_v)  # eq. 8 is on u only
    assert all(grad is None for grad in _grads(dec))


def test_reconstruction_losses_reach_encoder_and_decoder() -> None:
    enc, dec = Encoder(6, 3, 2, (8,)), Decoder(6, 3, 2, (8,))
    x = torch.randn(8, 6)
    u, v = enc(x)
    recon_loss(dec, u, x).backward()  # eq. 7: u only
    assert _reached(dec) and _reached(enc.net_u) and not _reached(enc.net_v)
    enc.zero_grad()
    dec.zero_grad()
    u, v = enc(x)
    ae_loss(dec, u, v, x).backward()  # eq. 9: both codes
    assert _reached(dec) and _reached(enc.net_u) and _reached(enc.net_v)


def test_autoencoder_losses_terms_and_weights() -> None:
    torch.manual_seed(0)
    enc, dec = Encoder(6, 3, 2, (8,)), Decoder(6, 3, 2, (8,))
    x, xp, xs = torch.randn(8, 6), torch.randn(8, 6), torch.randn(8, 6)
    w = AEWeights(w_ae=1.0, w_sim=2.0, w_recon=0.5, w_var=0.0, w_swap=3.0)
    total, terms = autoencoder_losses(enc, dec, x, xp, w, xs)
    assert set(terms) == {"ae", "recon", "sim", "swap"}
    expected = terms["ae"] + 2 * terms["sim"] + 0.5 * terms["recon"] + 3 * terms["swap"]
    assert float(total.detach()) == pytest.approx(expected, rel=1e-5)


# -- networks and the model file -------------------------------------------------------------------
def test_normalizer_delta_and_inverse() -> None:
    rng = np.random.default_rng(0)
    tau = rng.normal(size=(100, 2 * 3 + 1 + 1)).astype(np.float32)  # obs 3, act 1
    tau[:, 3] = 5.0  # a constant dimension: centred, not divided by ~0
    norm = Normalizer(8, delta_obs=3).fit(tau)
    x = norm(torch.from_numpy(tau))
    delta = tau[:, 5:] - tau[:, :3]
    np.testing.assert_allclose(x[:, 5:].numpy(), (delta - delta.mean(0)) / delta.std(0), atol=1e-4)
    assert float(norm.std_T[3]) == 1.0 and torch.all(x[:, 3] == 0)
    np.testing.assert_allclose(norm.inverse(x).numpy(), tau, atol=1e-5)


def test_generator_starts_at_identity_and_keeps_state_action() -> None:
    g = Generator(7, 3, (8,))
    x = torch.randn(5, 7)
    assert torch.equal(g(x), x)
    nn.init.normal_(g.net[-1].weight)
    assert torch.equal(g(x)[:, :3], x[:, :3])
    assert not torch.equal(g(x)[:, 3:], x[:, 3:])


def _model(obs_dim: int = 3, act_dim: int = 2, discrete: bool = False) -> TDEModel:
    torch.manual_seed(0)
    m = TDEModel(obs_dim, act_dim, u_dim=4, v_dim=2, layers=(16,), discrete=discrete, hidden_names=("g",))
    m.normalizer.fit(np.random.default_rng(0).normal(size=(50, m.tau_dim)))
    return m.eval()


def test_save_load_round_trip(tmp_path: Path) -> None:
    m = _model()
    path = m.save(tmp_path / "sub" / "tde.pt", extra={"note": 1})
    assert not list(tmp_path.glob("**/*.tmp"))  # the temp file was renamed away
    m2 = TDEModel.load(path, obs_dim=3, act_dim=2)
    assert m2.config() == m.config()
    tau = torch.randn(7, m.tau_dim)
    for a, b in zip(m.encode(tau), m2.encode(tau), strict=True):
        assert torch.equal(a, b)
    torch.testing.assert_close(m2.normalizer.mean_T, m.normalizer.mean_T)


def test_files_and_configs_of_earlier_versions_still_load(tmp_path: Path) -> None:
    # Widths were called "hidden" before "hidden" came to mean the hidden parameter only.
    m = _model()
    path = m.save(tmp_path / "tde.pt")
    payload = torch.load(path, weights_only=False)
    payload["config"]["hidden"] = payload["config"].pop("layers")
    torch.save(payload, tmp_path / "old.pt")
    old = TDEModel.load(tmp_path / "old.pt")
    assert old.layers == (16,) and old.config() == m.config()
    cfg = config_from_dict({"ae_hidden": [32], "gen_hidden": [8, 8], "tasks": 3})
    assert cfg.ae_layers == (32,) and cfg.gen_layers == (8, 8) and cfg.tasks == 3
    run_cfg = from_dict(RunConfig, {"tde": {"fit": {"disc_hidden": [4]}}})
    assert run_cfg.tde.fit.disc_layers == (4,)


def test_load_errors(tmp_path: Path) -> None:
    path = _model().save(tmp_path / "tde.pt")
    msg = r"fitted for obs_dim=3, act_dim=2; this env has obs_dim=4, act_dim=2$"
    with pytest.raises(UsageError, match=msg):
        TDEModel.load(path, obs_dim=4, act_dim=2)
    with pytest.raises(UsageError, match="no TDE model file"):
        TDEModel.load(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_text("not a model")
    with pytest.raises(UsageError, match="cannot read"):
        TDEModel.load(tmp_path / "junk.pt")
    torch.save({"something": "else"}, tmp_path / "other.pt")
    with pytest.raises(UsageError, match="not an nsrl TDE model"):
        TDEModel.load(tmp_path / "other.pt")


def test_infer_v_equals_batch_encode() -> None:
    m = _model()
    rng = np.random.default_rng(1)
    s, a, s2 = rng.normal(size=(6, 3)), rng.normal(size=(6, 2)), rng.normal(size=(6, 3))
    r = rng.normal(size=6)
    tau = torch.from_numpy(np.concatenate([s, a, r[:, None], s2], axis=1).astype(np.float32))
    _, v_batch = m.encode(tau)
    for k in range(6):
        v = m.infer_v(s[k], a[k], float(r[k]), s2[k])
        assert v.shape == (2,) and v.dtype == np.float32
        np.testing.assert_allclose(v, v_batch[k].detach().numpy(), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="do not match"):
        m.infer_v(s[0][:2], a[0], 0.0, s2[0])


def test_infer_v_one_hot_for_discrete_actions() -> None:
    m = _model(obs_dim=2, act_dim=3, discrete=True)
    np.testing.assert_array_equal(m.transition([1, 2], 2, 0.5, [3, 4]), [1, 2, 0, 0, 1, 0.5, 3, 4])


# -- data, pairing, config ----------------------------------------------------------------------------
def test_collect_task_data_shapes_and_fixed_tasks() -> None:
    data = collect_task_data(drift_env(), 3, 20, seed=0)
    assert data.tau_NMT.shape == (3, 20, 7) and data.tau_NMT.dtype == np.float32
    assert data.env_steps == 60 and data.hidden_names == ("vx", "vy")
    s, a, s2 = data.tau_NMT[..., :2], data.tau_NMT[..., 2:4], data.tau_NMT[..., 5:]
    # each task's transitions follow its own fixed v exactly
    np.testing.assert_allclose(s2 - s - a, np.broadcast_to(data.tasks_NH[:, None], s.shape), atol=1e-5)
    again = collect_task_data(drift_env(), 3, 20, seed=0)
    np.testing.assert_array_equal(again.tau_NMT, data.tau_NMT)


def test_switching_collection_labels_every_transition_with_the_task_it_ran_under() -> None:
    data = collect_task_data(drift_env(), 4, 50, seed=0, switch_prob=0.3)
    assert data.tau_NMT.shape == (4, 50, 7) and data.env_steps == 200
    s, a, s2 = data.tau_NMT[..., :2], data.tau_NMT[..., 2:4], data.tau_NMT[..., 5:]
    np.testing.assert_allclose(s2 - s - a, np.broadcast_to(data.tasks_NH[:, None], s.shape), atol=1e-5)
    env = drift_env()
    switcher = TaskSwitcher(env, env.sample_tasks(4, np.random.default_rng(0)), 50, 0.3, seed=1)
    switcher.start()
    for _ in range(200):
        switcher.before_step()
    order = np.asarray(switcher.order)
    assert np.bincount(order, minlength=4).tolist() == [50] * 4
    assert 30 < np.count_nonzero(np.diff(order)) < 90  # about 0.3 x 200 x 3/4 switches, not one per task
    np.testing.assert_array_equal(collect_task_data(drift_env(), 4, 50, seed=0, switch_prob=0.3).tau_NMT,
                                  data.tau_NMT)
    with pytest.raises(UsageError, match="task_switch_prob"):
        TaskSwitcher(env, switcher.tasks_NH, 5, 1.5, seed=0)


def test_collect_through_outer_wrappers() -> None:
    data = collect_task_data(gym.make("nsrl/Nav2D-v0"), 2, 5, seed=0)
    assert data.tau_NMT.shape == (2, 5, 2 * 42 + 2 + 1) and data.hidden_names == ("current_x", "current_y")


def test_ring_pairs_connect_all_tasks() -> None:
    pairs = choose_pairs(6, TDEConfig(tasks=6), np.random.default_rng(0))
    assert len(pairs) == 6
    degree = np.zeros(6, int)
    for i, j in pairs:
        degree[i] += 1
        degree[j] += 1
    assert np.all(degree == 2)  # a single cycle through every task
    assert choose_pairs(2, TDEConfig(tasks=2), np.random.default_rng(0)) in ([(0, 1)], [(1, 0)])
    assert len(choose_pairs(6, TDEConfig(tasks=6, pairing="random", pairs=9), np.random.default_rng(0))) == 9


@pytest.mark.parametrize(
    "bad", [dict(tasks=1), dict(gan_loss="wgan"), dict(sim_on="v"), dict(u_dim=0), dict(w_sim=-1.0),
            dict(ae_layers=()), dict(pairs=7, tasks=6), dict(gan_beta1=1.0)],
)
def test_config_rejects_bad_values(bad: dict[str, Any]) -> None:
    with pytest.raises(UsageError):
        TDEConfig(**bad)


def test_ols_r2() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 2))
    y = np.stack([3 * x[:, 0] - x[:, 1] + 2, rng.normal(size=200)], axis=1)
    r2 = ols_r2(x[:100], y[:100], x[100:], y[100:])
    assert r2[0] == pytest.approx(1.0) and r2[1] < 0.1


# -- fitting ------------------------------------------------------------------------------------------
def test_fit_is_deterministic_and_reports_losses() -> None:
    m1, rep1 = fit_tde(drift_env, TDEConfig(**TINY), seed=3, progress=False)
    m2, rep2 = fit_tde(drift_env(), TDEConfig(**TINY), seed=3, progress=False)
    for (k, a), b in zip(m1.state_dict().items(), m2.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert rep1["losses"] == rep2["losses"]
    assert {"gan/g_adv", "gan/cycle", "gan/d", "gan/pair", "ae/ae", "ae/recon", "ae/sim", "ae/total"} <= set(
        rep1["losses"]
    )
    assert rep1["env_steps"] == 3 * 40 and len(rep1["pairs"]) == 3
    assert len(rep1["losses"]["ae/ae"]) == 3  # windows of 2 steps over 5 steps, the last one partial
    assert len(rep1["losses"]["gan/pair"]) == 3 * 3
    m3, _ = fit_tde(drift_env, TDEConfig(**TINY), seed=4, progress=False)
    assert not torch.equal(m3.normalizer.mean_T, m1.normalizer.mean_T)


def test_fit_without_cyclegan_is_the_te_ablation() -> None:
    _, rep = fit_tde(drift_env, TDEConfig(**TINY, cyclegan=False), seed=0, progress=False)
    assert rep["pairs"] == [] and not any(k.startswith("gan/") for k in rep["losses"])
    assert "ae/sim" not in rep["losses"] and "ae/swap" in rep["losses"]


def test_fit_rejects_a_stationary_env() -> None:
    with pytest.raises(UsageError, match="non-stationary"):
        fit_tde(Drift(), TDEConfig(**TINY), progress=False)


@pytest.fixture(scope="module")
def toy_fit() -> tuple[TDEModel, dict[str, Any]]:
    torch.set_num_threads(1)
    return fit_tde(drift_env, TDEConfig(**TOY), seed=0, progress=False)


def test_task_share_is_the_share_of_spread_the_task_explains() -> None:
    rng = np.random.default_rng(0)
    per_task = rng.normal(size=(6, 1, 3)).repeat(40, axis=1)  # each task one point
    assert task_share(per_task) == pytest.approx(1.0)
    assert abs(task_share(rng.normal(size=(6, 400, 3)))) < 0.02  # tasks alike
    half = per_task + rng.normal(size=(6, 40, 3)) * per_task.std()  # equal parts: about one half
    assert 0.3 < task_share(half) < 0.7
    assert task_share(np.zeros((3, 5, 2))) == 0.0


def test_fit_report_tells_a_good_fit_from_a_failed_one_without_true_values(toy_fit) -> None:
    q = toy_fit[1]["quality"]
    assert q["v_task_share"] > 0.8 and q["u_task_share"] < 0.5, q
    assert q["tasks"] == TOY["tasks"] and {"ae", "recon", "swap"} <= set(q)
    data = collect_task_data(drift_env(), 6, 50, seed=3)
    untrained = fit_quality(new_model(data, TDEConfig(**TOY)), data.tau_NMT)
    assert untrained["v_task_share"] < q["v_task_share"] - 0.3, untrained


def test_toy_decomposition_identifies_v(toy_fit) -> None:
    """On s' = s + a + v, v (not u) must carry the task: linear-probe R^2 on unseen tasks."""
    model, report = toy_fit
    result = probe(model, drift_env(), tasks=40, transitions=50, seed=1)
    assert result["r2_v"] > 0.9, result
    assert result["r2_u"] < 0.5, result
    assert result["r2_u_beyond_s"] < 0.2 and -1 <= result["r2_s"] <= 1, result  # u adds little to s
    assert report["losses"]["ae/sim"][-1] < report["losses"]["ae/sim"][0]
    # The probe measures: another probe seed (other tasks) agrees, and each lies in the other's
    # interval over task resamples.
    other = probe(model, drift_env(), tasks=40, transitions=50, seed=2)
    assert abs(other["r2_v"] - result["r2_v"]) < 0.05, (result, other)
    assert result["r2_v_knn"] > 0.8, result  # v that is linear in the value: the non-linear probe agrees
    lo, hi = result["r2_v_ci95"]
    assert lo <= result["r2_v"] <= hi


def test_crossfit_scores_every_task_out_of_fold_and_clips_to_the_bounds() -> None:
    rng = np.random.default_rng(0)
    y_NMH = np.repeat(rng.uniform(-1, 1, size=(200, 1, 1)), 20, axis=1)
    z_NMZ = y_NMH + 0.1 * rng.normal(size=y_NMH.shape)
    z_NMZ[3, 5, 0] = 10.0  # one wild code, as a rare transition can give
    bounds = np.array([-1.0]), np.array([1.0])
    clipped = crossfit_predictions(z_NMZ, y_NMH, 5, *bounds)
    raw = crossfit_predictions(z_NMZ, y_NMH, 5)
    assert np.all(np.abs(clipped) <= 1.0) and abs(raw[3, 5, 0]) > 5.0
    r2_clipped = r2_score(y_NMH.reshape(-1, 1), clipped.reshape(-1, 1))[0]
    r2_raw = r2_score(y_NMH.reshape(-1, 1), raw.reshape(-1, 1))[0]
    assert r2_clipped > r2_raw + 0.03  # one transition no longer decides the score
    # out of fold: a task's prediction does not depend on its own values
    y2 = y_NMH.copy()
    y2[0] += 5.0
    wide = np.array([-10.0]), np.array([10.0])
    np.testing.assert_allclose(crossfit_predictions(z_NMZ, y2, 5, *wide)[0],
                               crossfit_predictions(z_NMZ, y_NMH, 5, *wide)[0])


def test_task_bootstrap_interval_narrows_with_more_tasks() -> None:
    rng = np.random.default_rng(1)

    def width(n: int) -> float:
        y = np.repeat(rng.uniform(-1, 1, size=(n, 1, 1)), 10, axis=1)
        pred = y + 0.5 * rng.normal(size=y.shape)
        r2 = task_bootstrap_r2(y, pred, np.random.default_rng(0), resamples=500)
        return float(np.percentile(r2, 97.5) - np.percentile(r2, 2.5))

    assert width(400) < 0.6 * width(40)


# -- CLI ------------------------------------------------------------------------------------------
def _cli(*argv: str) -> tuple[int, str]:
    parser = OneLineParser(prog="nsrl")
    add_tde_commands(parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser))
    out = io.StringIO()
    with redirect_stdout(out):
        rc = run_tde_command(parser.parse_args(list(argv)))
    return rc, out.getvalue()


def _tiny_sets() -> list[str]:
    sets = []
    for k, v in TINY.items():
        if k not in ("tasks", "transitions", "fits"):  # the CLI's fits: its default
            sets += ["--set", f"{k}={list(v) if isinstance(v, tuple) else v}"]
    return sets


def test_cli_fit_probe_and_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "pend.pt"
    env = ["--env", "Pendulum-v1", "--hidden", "g=5:15"]
    rc, text = _cli("tde", "fit", *env, "--tasks", "4", "--transitions", "30", "--seed", "0",
                    "--out", str(out), *_tiny_sets(), "--report", str(tmp_path / "rep.json"))
    assert rc == 0 and out.is_file() and "wrote" in text and "final ae losses" in text
    assert "fit quality (its own 4 tasks, no true values): v_task_share" in text
    assert json.loads((tmp_path / "rep.json").read_text())["env_steps"] == 2 * 120 + 40 * 100  # 2 fits
    assert "2 independent fits, kept fit" in text and "by v_min_share on fresh tasks" in text
    with pytest.raises(UsageError, match="--force"):
        _cli("tde", "fit", *env, "--tasks", "4", "--seed", "0", "--out", str(out))
    rc, text = _cli("tde", "probe", str(out), *env, "--seed", "1", "--tasks", "4", "--transitions", "10",
                    "--folds", "2", "--json")
    result = json.loads(text)
    assert rc == 0 and set(result["r2_v_per_dim"]) == {"g"} and result["folds"] == 2
    lo, hi = result["r2_v_ci95"]
    assert lo <= hi and len(result["r2_u_ci95"]) == 2
    with pytest.raises(UsageError, match="at least 2 tasks per fold"):
        _cli("tde", "probe", str(out), *env, "--tasks", "9", "--folds", "5")
    with pytest.raises(UsageError, match="fitted for obs_dim=3"):
        _cli("tde", "probe", str(out), "--env", "nsrl/Nav2D-v0", "--seed", "1")


@pytest.mark.parametrize(("env_id", "names"), [("nsrl/Minitaur-v0", {"base_mass"}),
                                               ("nsrl/DroneWind-v0", {"wind_x", "wind_y"})])
def test_cli_fit_and_probe_on_the_pybullet_envs(tmp_path: Path, env_id: str, names: set[str]) -> None:
    out, env = tmp_path / "tde.pt", ["--env", env_id, "--env-kwarg", "max_steps=50"]
    rc, _ = _cli("tde", "fit", *env, "--tasks", "3", "--transitions", "40", "--seed", "0",
                 "--out", str(out), *_tiny_sets())
    rc2, text = _cli("tde", "probe", str(out), *env, "--seed", "1", "--tasks", "4", "--transitions", "20",
                     "--folds", "2", "--json")
    result = json.loads(text)
    assert rc == rc2 == 0 and set(result["r2_v_per_dim"]) == names and result["tasks"] == 4


def test_cli_user_errors(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="unknown TDE config key"):
        _cli("tde", "fit", "--env", "Pendulum-v1", "--hidden", "g=5:15", "--out", str(tmp_path / "x.pt"),
             "--set", "nope=1")
    with pytest.raises(UsageError):
        _cli("tde", "fit", "--env", "Pendulum-v1", "--out", str(tmp_path / "x.pt"))  # no --hidden
    with pytest.raises(UsageError):
        _cli("tde", "probe", "--env", "Pendulum-v1")  # no model file argument
    assert not (tmp_path / "x.pt").exists()


def test_vfilter_averages_recent_v_and_restarts_at_a_change() -> None:
    f = VFilter(window=3, reset_z=3.0, noise_std=[1.0])
    out = [float(f.update(np.array([x]))[0]) for x in (1.0, 2.0, 3.0, 4.0)]
    assert out == [1.0, 1.5, 2.0, 3.0]  # the mean of the last three
    assert float(f.update(np.array([20.0]))[0]) == 20.0 and f.restarts == 1  # 17 deviations: a change
    f.reset()
    assert float(f.update(np.array([7.0]))[0]) == 7.0  # a new episode forgets the old one
    never = VFilter(window=2, reset_z=0.0, noise_std=[1.0])
    assert [float(never.update(np.array([x]))[0]) for x in (0.0, 100.0)] == [0.0, 50.0]
    starts = np.array([True, False, True, False])
    np.testing.assert_allclose(VFilter(5).run(np.array([[1.0], [3.0], [10.0], [20.0]]), starts)[:, 0],
                               [1.0, 2.0, 10.0, 15.0])
    for bad in (0, 1.5, True):
        with pytest.raises(UsageError, match="filter_window"):
            VFilter(bad)  # type: ignore[arg-type]
    with pytest.raises(UsageError, match="filter_reset_z"):
        VFilter(2, reset_z=-1.0)


def test_probe_scores_a_filter_and_a_changing_stream(toy_fit) -> None:
    model, _ = toy_fit
    assert model.v_noise_std is not None and len(model.v_noise_std) == model.v_dim
    env = drift_env()
    env.process.change_prob, env.process.rho = 0.05, 0.0
    result = probe(model, env, tasks=40, transitions=50, seed=1, filter_window=4, changing_steps=2000)
    # On fixed tasks a mean over 4 transitions can only steady the reading of the task.
    assert result["r2_v_filtered"] >= result["r2_v"] - 0.01, result
    assert result["changing"]["task_changes"] > 50 and -1.0 < result["r2_v_changing"] <= 1.0
    assert "r2_v_filtered_changing" in result and result["filter"]["window"] == 4


@pytest.mark.parametrize("split", [True, False])
def test_encoder_u_or_v_alone_equals_the_full_encoder(split: bool) -> None:
    from nsrl.tde.networks import Encoder

    torch.manual_seed(0)
    enc = Encoder(7, u_dim=3, v_dim=2, layers=(8,), split=split)
    x = torch.randn(5, 7)
    assert torch.equal(enc.v(x), enc(x)[1]) and torch.equal(enc.u(x), enc(x)[0])


def test_the_knn_probe_reads_a_bent_code_the_linear_probe_misses_out_of_fold() -> None:
    """A code that holds the value but bent (here along most of a circle) scores low linearly and
    high with the nearest-neighbour probe; a code with no value scores about 0 with both."""
    rng = np.random.default_rng(0)
    y_NMH = np.repeat(rng.uniform(-1, 1, size=(100, 1, 1)), 20, axis=1)
    noise = 0.03 * rng.normal(size=(100, 20, 2))
    bent = np.concatenate([np.cos(3 * y_NMH), np.sin(3 * y_NMH)], axis=-1) + noise
    flat = (-1, 1)
    r2 = {name: r2_score(y_NMH.reshape(flat), f(z, y_NMH, 5).reshape(flat))[0]
          for name, f in (("linear", crossfit_predictions), ("knn", crossfit_knn))
          for z in [bent]}
    assert r2["knn"] > 0.95 and r2["linear"] < 0.7, r2
    empty = rng.normal(size=(100, 20, 2))
    assert abs(r2_score(y_NMH.reshape(flat), crossfit_knn(empty, y_NMH, 5).reshape(flat))[0]) < 0.15
    y2 = y_NMH.copy()
    y2[0] += 5.0  # out of fold: task 0's prediction does not use task 0's values
    np.testing.assert_allclose(crossfit_knn(bent, y2, 5)[0], crossfit_knn(bent, y_NMH, 5)[0])


#: A fit of seconds (for the tests of restarts and independent fits: what is kept, not how good).
TINY_FIT = {"fits": 1, "tasks": 4, "transitions": 100, "gan_steps": 5, "ae_steps": 30, "ae_layers": [16],
            "gen_layers": [16], "disc_layers": [16], "check_tasks": 10}


def test_restarts_keep_the_auto_encoder_their_criterion_ranks_first_restart_0_being_todays_fit() -> None:
    from nsrl.tde.fit import restart_scores

    tiny = TINY_FIT
    env = make_env("nsrl/Nav2D-v0")
    plain, _ = fit_tde(env, config_from_dict(tiny), seed=3, progress=False)
    models: list = []
    chosen, report = fit_tde(env, config_from_dict({**tiny, "restarts": 3, "select": "consensus"}), seed=3,
                             progress=False, restart_models=models)
    assert len(models) == 3 and len(report["restarts"]) == 3 and chosen is models[report["restart"]]
    a, b = plain.state_dict(), models[0].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)  # restart 0 is the fit without restarts
    weight = next(k for k in a if k.startswith("encoder") and k.endswith("weight"))
    assert not torch.equal(a[weight], models[1].state_dict()[weight])  # the others start afresh
    scores = [s["consensus"] for s in report["restarts"]]
    assert report["restart"] == int(np.argmax(scores))
    assert restart_scores(models, env, config_from_dict({**tiny, "restarts": 3}), 3) == report["restarts"]
    with pytest.raises(UsageError, match="needs restarts >= 3"):
        config_from_dict({"select": "consensus", "restarts": 2, "fits": 1})


def test_stratified_tasks_fill_the_hidden_space_uniform_ones_may_leave_holes() -> None:
    """A Latin hypercube of 8 tasks leaves no point of the (unit) hidden square further than 0.4 from
    a task on any of 20 seeds; i.i.d. uniform tasks do (to 0.77 here). Same seed, same tasks."""
    from nsrl.tde.data import draw_tasks

    env = make_env("nsrl/Nav2D-v0")
    grid = np.stack(np.meshgrid(np.linspace(0, 1, 41), np.linspace(0, 1, 41)), -1).reshape(-1, 2)

    def hole(tasks):  # the largest distance from a point of the square to its nearest task
        unit = (tasks - env.hidden_low) / (env.hidden_high - env.hidden_low)
        return np.sqrt(((grid[:, None] - unit[None]) ** 2).sum(-1)).min(1).max()

    holes = {s: [hole(draw_tasks(env, 8, np.random.default_rng(seed), s)) for seed in range(20)]
             for s in ("uniform", "stratified")}
    assert max(holes["stratified"]) < 0.4 < max(holes["uniform"]), holes
    strat = draw_tasks(env, 8, np.random.default_rng(3), "stratified")
    assert np.array_equal(strat, draw_tasks(env, 8, np.random.default_rng(3), "stratified"))
    assert np.all((strat >= env.hidden_low) & (strat <= env.hidden_high))
    with pytest.raises(UsageError, match=r"task_sampling must be one of uniform\|stratified"):
        config_from_dict({"task_sampling": "grid"})


def test_independent_fits_keep_the_one_whose_v_tells_fresh_tasks_apart_best() -> None:
    from nsrl.tde.fit import fit_seed

    tiny = TINY_FIT
    env = make_env("nsrl/Nav2D-v0")
    plain, plain_report = fit_tde(env, config_from_dict(tiny), seed=3, progress=False)
    models: list = []
    kept, report = fit_tde(env, config_from_dict({**tiny, "fits": 3, "select": "v_task_share"}), seed=3,
                           progress=False, fit_models=models)
    assert len(models) == 3 and kept is models[report["fit"]]
    a, b = plain.state_dict(), models[0].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)  # fit 0 is the fit of the seed itself
    assert [f["seed"] for f in report["fits"]] == [3, fit_seed(3, 1), fit_seed(3, 2)]
    shares = [f["v_task_share"] for f in report["fits"]]
    assert report["fit"] == int(np.argmax(shares)) and len(set(shares)) == 3
    # Every fit's collection counts, and the 10 x 100 check transitions that chose between them.
    assert report["env_steps"] == 3 * plain_report["env_steps"] + 10 * 100
    assert report["seconds"]["check"] > 0
    # Another criterion, the same three fits, scored on the same check set: its own pick.
    _, by_min = fit_tde(env, config_from_dict({**tiny, "fits": 3, "select": "v_min_share"}), seed=3,
                        progress=False)
    mins = [f["v_min_share"] for f in by_min["fits"]]
    assert [f["v_task_share"] for f in by_min["fits"]] == shares and by_min["fit"] == int(np.argmax(mins))
    with pytest.raises(UsageError, match=r"ranks restarts, not independent fits \(fits = 3\): set fits = 1"):
        config_from_dict({**tiny, "fits": 3, "select": "consensus", "restarts": 3})
    with pytest.raises(UsageError, match="collects each fit's own transitions"):
        fit_tde(env, config_from_dict({**tiny, "fits": 2}), seed=3, progress=False,
                data=collect_task_data(env, 4, 100, 3))


def test_the_weakest_axis_share_flags_a_code_that_folded_two_hidden_directions_onto_one() -> None:
    from nsrl.tde.quality import task_share, weakest_axis_share

    rng = np.random.default_rng(0)
    tasks = rng.uniform(-1, 1, size=(40, 2))  # two hidden parameters per task
    noise = 0.1 * rng.normal(size=(40, 100, 2))
    good = tasks[:, None, :] + noise  # v holds both
    folded = np.stack([tasks[:, 0] + tasks[:, 1], tasks[:, 0] + tasks[:, 1]], axis=-1)[:, None, :] + noise
    assert weakest_axis_share(good) > 0.9 and task_share(good) > 0.9
    assert task_share(folded) > 0.9  # the overall share does not see the lost direction
    assert weakest_axis_share(folded) < 0.1
    # Only the leading axes count: a third, unused dimension of v does not sink a good code.
    wide = np.concatenate([good, 0.1 * rng.normal(size=(40, 100, 1))], axis=-1)
    assert weakest_axis_share(wide, axes=2) > 0.9 > weakest_axis_share(wide)


# -- the CycleGANs of a fit's pairs, trained side by side ---------------------------------------------
@pytest.fixture
def one_thread():
    """One torch thread, what runs use."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.usefixtures("one_thread")
@pytest.mark.parametrize(("inp", "hidden", "out", "batch"), [
    (9, (32, 16), 5, 24), (9, (32, 16), 1, 24),  # one output: F.linear's matrix-vector path
    (87, (128, 128), 43, 128), (87, (128, 128), 1, 128),  # a fit's generators and discriminators
    (7, (128, 128), 5, 37), (5, (8,), 3, 1),
])
def test_stacked_mlp_gives_each_networks_own_outputs_and_gradients(
        inp: int, hidden: tuple[int, ...], out: int, batch: int) -> None:
    """Equal up to rounding (the same products, batched; where they keep every bit is measured,
    not asserted: ``benchmarks/cyclegan_pairs.py --check-bits``)."""
    torch.manual_seed(0)
    nets = [mlp(inp, out, hidden) for _ in range(3)]
    stacked = StackedMLP(nets)
    x_KBI, g_KBO = torch.randn(3, batch, inp, requires_grad=True), torch.randn(3, batch, out)
    y = stacked(x_KBI)
    y.backward(g_KBO)
    for k, net in enumerate(nets):
        x = x_KBI[k].detach().clone().requires_grad_()
        y_k = net(x)
        y_k.backward(g_KBO[k])
        torch.testing.assert_close(y[k], y_k)
        torch.testing.assert_close(x_KBI.grad[k], x.grad)
        grads = [p.grad for lin in net if isinstance(lin, nn.Linear) for p in (lin.weight, lin.bias)]
        mine = [p.grad[k] for pair in zip(stacked.weights, stacked.biases, strict=True) for p in pair]
        for a, b in zip(grads, mine, strict=True):
            torch.testing.assert_close(a, b)


def test_stacked_mlp_refuses_networks_it_would_stack_wrongly() -> None:
    with pytest.raises(ValueError, match="one shape"):
        StackedMLP([mlp(9, 2, (8,)), mlp(9, 2, (4,))])
    with pytest.raises(ValueError, match="ReLU between"):
        StackedMLP([nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 1))])
    with pytest.raises(ValueError, match="with bias"):
        StackedMLP([nn.Sequential(nn.Linear(3, 1, bias=False))])


@pytest.mark.usefixtures("one_thread")
def test_cyclegan_losses_keep_the_bits_of_their_one_batch_formulas() -> None:
    """The losses reduce over a batch's own axes, so that stacked pairs get one loss each; on one
    batch they are the formulas they replaced (F.l1_loss, a plain mean, BCE's own reduction), bit
    for bit, values and gradients: the fits made before stacking stand."""
    torch.manual_seed(3)
    a, x = torch.randn(128, 43, requires_grad=True), torch.randn(128, 43)
    s = torch.randn(128, requires_grad=True)
    ident = nn.Identity()
    g1, g2 = nn.Linear(43, 43), nn.Linear(43, 43)
    bce = F.binary_cross_entropy_with_logits
    ones, zeros = torch.ones_like(s), torch.zeros_like(s)
    cases = [
        (lambda: cycle_loss(g1, g2, a, x), lambda: F.l1_loss(g2(g1(a)), a) + F.l1_loss(g1(g2(x)), x)),
        (lambda: gan_g_loss(ident, s, "lsgan"), lambda: 0.5 * (s - 1).pow(2).mean()),
        (lambda: gan_d_loss(ident, s, s, "lsgan"),
         lambda: 0.5 * ((s - 1).pow(2).mean() + s.detach().pow(2).mean())),
        (lambda: gan_g_loss(ident, s, "bce"), lambda: bce(s, ones)),
        (lambda: gan_d_loss(ident, s, s, "bce"), lambda: bce(s, ones) + bce(s.detach(), zeros)),
    ]
    for new, old in cases:
        grads = []
        for f in (new, old):
            a.grad = s.grad = None
            value = f()
            value.backward()
            grads.append((value.detach(), None if a.grad is None else a.grad.clone(),
                          None if s.grad is None else s.grad.clone()))
        (v1, a1, s1), (v2, a2, s2) = grads
        assert torch.equal(v1, v2)
        assert (a1 is None and a2 is None) or torch.equal(a1, a2)
        assert (s1 is None and s2 is None) or torch.equal(s1, s2)


@pytest.mark.usefixtures("one_thread")
@pytest.mark.parametrize(("gan_loss", "dim", "keep", "width", "batch", "steps"), [
    ("lsgan", 11, 6, 24, 16, 12), ("bce", 11, 6, 24, 16, 12), ("lsgan", 11, 0, 24, 16, 6),
    ("lsgan", 87, 44, 128, 128, 3),  # a Nav2D fit's shapes
])
def test_cyclegans_side_by_side_are_the_pairs_trained_one_at_a_time(
        gan_loss: str, dim: int, keep: int, width: int, batch: int, steps: int) -> None:
    cfg = TDEConfig(gan_steps=steps, batch_size=batch, gen_layers=(width, width), disc_layers=(width, width),
                    log_every=5, gan_loss=gan_loss)
    x_NMT = torch.randn(4, 150, dim)
    pairs = [(0, 1), (1, 2), (3, 0)]
    torch.manual_seed(5)
    rng = np.random.default_rng(7)
    losses: dict[str, list[float]] = {}
    logs = [LossLog(losses, "gan", cfg.log_every, tags={"pair": k}) for k in range(3)]
    gens = train_cyclegans(x_NMT, pairs, keep, cfg, rng, logs, lambda *a: None)
    after = rng.integers(0, 2**31)
    torch.manual_seed(5)
    rng = np.random.default_rng(7)
    expected: dict[str, list[float]] = {}
    plain = train_pairs(x_NMT, pairs, keep, cfg, rng, expected)
    assert rng.integers(0, 2**31) == after  # the same minibatch draws, in the same order
    for (g_ij, g_ji), (p_ij, p_ji, _) in zip(gens, plain, strict=True):
        mine, theirs = [*g_ij.parameters(), *g_ji.parameters()], [*p_ij.parameters(), *p_ji.parameters()]
        for a, b in zip(mine, theirs, strict=True):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)  # bits: --check-bits, not asserted
        assert not torch.equal(mine[-1], torch.zeros_like(mine[-1]))  # trained (a generator starts at 0)
    # each pair's window averages, pair after pair, as one pair at a time logged them
    assert list(losses) == list(expected) and losses["gan/pair"] == expected["gan/pair"]
    for key in LOSS_NAMES:
        assert losses[f"gan/{key}"] == pytest.approx(expected[f"gan/{key}"], rel=1e-4, abs=1e-5)
