"""Fitting TDE (paper, Algorithm 1): collect fixed tasks, CycleGAN per task pair, then the auto-encoder.

Phases, each with a progress bar on a terminal (plain lines otherwise):

1. ``collect``: N fixed tasks x M random-policy transitions (:mod:`nsrl.tde.data`).
2. ``cyclegan``: for each chosen pair ``(i, j)`` fresh ``G_ij, G_ji, D_i, D_j`` are trained on
   ``L_gan(G_ij, D_j) + L_gan(G_ji, D_i) + lambda_con L_con`` (eq. 10, 11); then every transition
   of task i is paired with ``G_ij(tau)`` and every transition of task j with ``G_ji(tau)``
   (Algorithm 1 step 2).
3. ``autoencoder``: enc/dec on the paired buffer with ``w_ae L_ae + w_sim L_sim + w_recon L_recon``
   (eq. 7-9, Algorithm 1 step 3), plus two additions that are not in the paper, each switched
   off by a zero weight: a variance floor on ``u`` (``w_var``) and a same-task swap loss
   (``w_swap``); :class:`TDEConfig` says why (``docs/tde.md`` has the measurements).

Where the paper is silent we chose, and say so in :class:`TDEConfig`: the ring pairing, the
least-squares GAN loss, generators that keep ``(s, a)``, ``s' - s`` in place of ``s'``, separate
encoder trunks for ``u`` and ``v``, and every size and step count.

Determinism: everything is drawn from ``seed`` (numpy generators and a forked torch RNG, so the
caller's global torch RNG is left as it was); with the same thread count the result is bitwise
repeatable.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any, TextIO

import numpy as np
import torch

from nsrl.errors import UsageError
from nsrl.progress import Display
from nsrl.tde.autoencoder import train_autoencoder, within_task_std
from nsrl.tde.config import PAIRINGS, TDEConfig, config_dict, config_from_dict
from nsrl.tde.cyclegan import (
    PairedBuffer,
    choose_pairs,
    paired_transitions,
    unpaired_transitions,
)
from nsrl.tde.data import EnvSource, TaskData, as_nonstationary, collect_task_data
from nsrl.tde.loss_log import LossLog
from nsrl.tde.networks import TDEModel
from nsrl.tde.probe import encode_all
from nsrl.tde.quality import consensus, fit_quality, v_linear
from nsrl.tde.store import FitStore, fit_key

__all__ = ["PAIRINGS", "PairedBuffer", "TDEConfig", "choose_pairs", "config_dict",
           "config_from_dict", "fit_tde", "new_model", "paired_transitions", "refit_tde", "within_task_std"]


def fit_tde(
    env: EnvSource,
    cfg: TDEConfig | None = None,
    seed: int = 0,
    progress: bool = True,
    stream: TextIO | None = None,
    data: TaskData | None = None,
    restart_models: list[TDEModel] | None = None,
    fit_models: list[TDEModel] | None = None,
    store: FitStore | None = None,
) -> tuple[TDEModel, dict[str, Any]]:
    """Fit TDE on ``env`` (an nsrl non-stationary env, or a callable making one): Algorithm 1.

    Args:
        env: the env, or a factory; it must expose ``set_task``/``sample_tasks`` (nsrl's
            :class:`~nsrl.envs.NonStationary`, e.g. from :func:`nsrl.make_env`).
        cfg: settings (:class:`TDEConfig`); defaults if ``None``.
        seed: the seed of tasks, transitions, pairs, initialisation and minibatches.
        progress: show progress (a rich bar per phase on a TTY, plain lines otherwise).
        stream: where progress goes (default stderr).
        data: already collected transitions (skips phase 1; ``cfg.tasks``/``transitions`` unused).
        restart_models: with ``cfg.restarts > 1``, every restart's model is appended here (restart
            0 first), the chosen one among them; with ``cfg.fits > 1`` too, every fit's restarts.
        fit_models: with ``cfg.fits > 1``, every independent fit's model is appended here (fit 0,
            today's fit of ``seed``, first).

    Returns:
        ``(model, report)``; ``report["losses"]`` maps ``"gan/<term>"``, ``"ae/<term>"`` to lists of
        window-averaged values (``"gan/pair"`` names the pair of each ``gan`` entry), and the
        report also holds ``env_steps``, the tasks, the pairs, seconds per phase, the config and
        ``quality``: :func:`~nsrl.tde.quality.fit_quality` on the fit's own transitions (how well
        ``v`` tells its tasks apart, without true hidden values). With ``cfg.restarts > 1`` also
        ``restarts`` (each restart's :func:`restart_scores`) and ``restart`` (the one kept); with
        ``cfg.fits > 1`` the kept fit's report, with ``fits`` (each fit's seed and score) and
        ``fit`` (the one kept), its ``env_steps`` and ``seconds`` those of all fits together.
        Restarts and fits are scored on fresh check tasks: their env steps count in ``env_steps``
        (:func:`check_steps`), their time in ``seconds["check"]``.

        store: a :class:`~nsrl.tde.store.FitStore`: each fit without restarts is loaded from it when
            it holds one with the same inputs, else trained and put there (the same bits either
            way); ``report["store"]`` says which, per fit with ``cfg.fits > 1``.
    """
    cfg = cfg or TDEConfig()
    if cfg.fits > 1:
        return _best_of_fits(env, cfg, seed, progress, stream, data, restart_models, fit_models, store)
    bars = Display(stream, enabled=progress)
    fitted = _one_fit(env, cfg, seed, bars, data, restart_models, store, wait=True)
    assert fitted is not None  # waiting, a fit is always had
    return fitted


def _one_fit(
    env: EnvSource, cfg: TDEConfig, seed: int, bars: Display, data: TaskData | None,
    restart_models: list[TDEModel] | None, store: FitStore | None, wait: bool,
) -> tuple[TDEModel, dict[str, Any]] | None:
    """One fit (``cfg.fits == 1``), from ``store`` where it holds it; ``None`` only with
    ``wait=False`` where another process trains this fit now."""
    seconds: dict[str, float] = {}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        rng = np.random.default_rng([int(seed), 0xF17])
        t0 = time.perf_counter()
        if data is None:
            ns = as_nonstationary(env)
            with bars.task("tde collect", cfg.tasks, unit="tasks", lines=10) as bar:
                data = collect_task_data(ns, cfg.tasks, cfg.transitions, seed,
                                         on_task=lambda i: bar.advance(1), switch_prob=cfg.task_switch_prob,
                                         sampling=cfg.task_sampling)
            ns.set_task(None)
        seconds["collect"] = time.perf_counter() - t0
        if store is None or cfg.restarts > 1:
            return _fit_on_data(data, cfg, seed, rng, bars, seconds, env, restart_models)
        fitted = data
        got = store.fit(fit_key(fitted, config_dict(cfg), seed, rng), fitted.obs_dim, fitted.act_dim,
                        lambda: _fit_on_data(fitted, cfg, seed, rng, bars, seconds, env, restart_models),
                        wait=wait)
    if got is None:
        return None
    # the fit's seconds (the trainer's) in its store record; the run's own are its collection's
    # where it loaded the fit
    model, report = got
    stored = {**report["store"], "seconds": report["seconds"]}
    return model, {**report, "seconds": seconds if stored["hit"] else report["seconds"], "store": stored}


def refit_tde(
    model: TDEModel,
    data: TaskData,
    cfg: TDEConfig,
    seed: int,
    progress: bool = False,
    stream: TextIO | None = None,
) -> dict[str, Any]:
    """Fit ``model`` again, in place, on new fixed-task ``data`` (e.g. collected with an agent's
    policy): fresh CycleGANs pair the new transitions (Algorithm 1 steps 1-2), then the auto-encoder
    continues from its current weights for ``cfg.ae_steps`` steps on them (step 3).

    The normaliser is kept, so ``v`` keeps its meaning as far as the new data allow, and an agent
    trained on the old ``v`` can go on. Returns a report like :func:`fit_tde`'s (without the config).
    """
    if data.obs_dim != model.obs_dim or data.act_dim != model.act_dim:
        raise UsageError(
            f"refit data have obs_dim={data.obs_dim}, act_dim={data.act_dim}; the TDE was fitted for"
            f" obs_dim={model.obs_dim}, act_dim={model.act_dim}"
        )
    bars = Display(stream, enabled=progress)
    seconds: dict[str, float] = {}
    losses: dict[str, list[float]] = {}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        rng = np.random.default_rng([int(seed), 0xF17, 0x2E])
        pairs = _train_on_data(model, data, cfg, rng, bars, seconds, losses)
    final = {k: v[-1] for k, v in losses.items() if k.startswith("ae/") and v}
    return {
        "seed": int(seed), "env_steps": int(data.env_steps), "tasks": data.tasks_NH.tolist(),
        "pairs": [list(p) for p in pairs], "seconds": seconds, "final_ae_losses": final,
        "quality": fit_quality(model, data.tau_NMT, seed),
    }


def new_model(data: TaskData, cfg: TDEConfig) -> TDEModel:
    """An untrained :class:`TDEModel` for ``data``, its normaliser fitted to all of ``data``."""
    v_dim = cfg.v_dim or data.tasks_NH.shape[1]
    model = TDEModel(data.obs_dim, data.act_dim, cfg.u_dim, v_dim, cfg.ae_layers, data.discrete,
                     data.hidden_names, delta_next=cfg.delta_next, split_encoder=cfg.split_encoder)
    model.normalizer.fit(data.tau_NMT.reshape(-1, data.tau_NMT.shape[-1]))
    return model


def fit_seed(seed: int, k: int) -> int:
    """The seed of independent fit ``k`` of a fit seeded ``seed`` (fit 0 is ``seed`` itself)."""
    return int(seed) if k == 0 else int(np.random.default_rng([int(seed), 0xF175, k]).integers(0, 2**31 - 1))


def _best_of_fits(
    env: EnvSource, cfg: TDEConfig, seed: int, progress: bool, stream: TextIO | None, data: TaskData | None,
    restart_models: list[TDEModel] | None, fit_models: list[TDEModel] | None, store: FitStore | None,
) -> tuple[TDEModel, dict[str, Any]]:
    """``cfg.fits`` independent fits (each its own tasks, transitions, pairs and auto-encoder), the one
    ``cfg.select`` ranks first on fresh fixed tasks (:func:`restart_scores`, no true values) kept."""
    if data is not None:
        raise UsageError("TDE fits > 1 collects each fit's own transitions; give the env, not data")
    one = replace(cfg, fits=1)
    bars = Display(stream, enabled=progress)
    found: dict[int, tuple[TDEModel, dict[str, Any]]] = {}
    pending = list(range(cfg.fits))
    in_order = store is None or cfg.restarts > 1  # else first the fits nobody else trains now
    while pending:
        for k in list(pending):
            got = _one_fit(env, one, fit_seed(seed, k), bars, None, restart_models, store, wait=in_order)
            if got is not None:
                found[k] = got
                pending.remove(k)
        if pending:  # each being trained by another process: wait for the first, then try again
            k = pending.pop(0)
            got = _one_fit(env, one, fit_seed(seed, k), bars, None, restart_models, store, wait=True)
            assert got is not None
            found[k] = got
    models = [found[k][0] for k in range(cfg.fits)]
    reports = [found[k][1] for k in range(cfg.fits)]
    t0 = time.perf_counter()
    scores = restart_scores(models, env, cfg, seed)  # every criterion, on one common check set
    check_s = time.perf_counter() - t0
    best = max(range(len(models)), key=lambda k: scores[k][cfg.select])
    phases = dict.fromkeys(phase for r in reports for phase in r["seconds"])  # a loaded fit's: collect only
    seconds = {phase: sum(r["seconds"].get(phase, 0.0) for r in reports) for phase in phases}
    seconds["check"] = seconds.get("check", 0.0) + check_s
    report = {**reports[best], "config": config_dict(cfg), "fit": best,
              "fits": [{"seed": fit_seed(seed, k), **scores[k]} for k in range(cfg.fits)],
              "env_steps": sum(r["env_steps"] for r in reports) + check_steps(cfg),
              "seconds": seconds}
    if any("store" in r for r in reports):
        report["store"] = [r["store"] for r in reports]
    if fit_models is not None:
        fit_models.extend(models)
    return models[best], report


def _pairs(
    model: TDEModel, data: TaskData, cfg: TDEConfig, rng: np.random.Generator, bars: Display,
    seconds: dict[str, float], losses: dict[str, list[float]],
) -> tuple[list[tuple[int, int]], PairedBuffer, torch.Tensor]:
    """Algorithm 1 steps (1)-(2) on ``data`` with ``model``'s normaliser: the task pairs and the
    paired buffer (or, without CycleGAN, the real transitions), and the normalised data."""
    with torch.no_grad():
        x_NMT = model.normalizer(torch.from_numpy(data.tau_NMT))
    keep = data.obs_dim + data.act_dim if cfg.gen_keeps_sa else 0
    pairs = choose_pairs(data.n_tasks, cfg, rng) if cfg.cyclegan else []
    t0 = time.perf_counter()
    if cfg.cyclegan:
        buffer = paired_transitions(x_NMT, pairs, keep, cfg, rng, losses, bars)
    else:
        buffer = unpaired_transitions(x_NMT)
    seconds["cyclegan"] = time.perf_counter() - t0
    return pairs, buffer, x_NMT


def _autoencoder(
    model: TDEModel, buffer: PairedBuffer, x_NMT: torch.Tensor, cfg: TDEConfig, rng: np.random.Generator,
    bars: Display, losses: dict[str, list[float]], name: str = "tde autoencoder",
) -> float:
    """Algorithm 1 step (3): the auto-encoder from its current weights; sets ``model.v_noise_std``.
    Returns its seconds."""
    t0 = time.perf_counter()
    model.train()
    with bars.task(name, cfg.ae_steps, lines=10) as bar:
        train_autoencoder(model, buffer, cfg, rng, LossLog(losses, "ae", cfg.log_every), bar.advance)
    model.eval()
    for p in model.parameters():  # each its own tensor, no gradient: as a model loaded from a file
        p.data, p.grad = p.data.clone(), None
    model.v_noise_std = within_task_std(model, x_NMT)
    return time.perf_counter() - t0


def _train_on_data(
    model: TDEModel, data: TaskData, cfg: TDEConfig, rng: np.random.Generator, bars: Display,
    seconds: dict[str, float], losses: dict[str, list[float]],
) -> list[tuple[int, int]]:
    """Algorithm 1 steps (1)-(3) on ``data``: pairs, then the auto-encoder from ``model``'s current
    weights. Fills ``seconds`` and ``losses``; returns the task pairs."""
    pairs, buffer, x_NMT = _pairs(model, data, cfg, rng, bars, seconds, losses)
    seconds["autoencoder"] = _autoencoder(model, buffer, x_NMT, cfg, rng, bars, losses)
    return pairs


#: Mixed into a fit's seed for the fresh tasks its restarts are scored on (not the fit's, not a probe's).
CHECK_SALT = 0xC4EC
#: Random-policy transitions per fresh check task.
CHECK_TRANSITIONS = 100


def check_steps(cfg: TDEConfig) -> int:
    """The env steps of :func:`check_transitions` (counted in a fit's ``env_steps``)."""
    return cfg.check_tasks * CHECK_TRANSITIONS


def check_transitions(env: EnvSource, cfg: TDEConfig, seed: int) -> np.ndarray:
    """``cfg.check_tasks`` fresh fixed tasks x 100 random-policy transitions (raw ``tau_NMT``), on
    which restarts and independent fits are scored; their seed is salted, so they are neither the
    fit's tasks nor a probe's."""
    ns = as_nonstationary(env)
    check = collect_task_data(ns, cfg.check_tasks, CHECK_TRANSITIONS, int(seed) * 7919 + CHECK_SALT)
    ns.set_task(None)
    return check.tau_NMT


def restart_scores(models: list[TDEModel], env: EnvSource, cfg: TDEConfig, seed: int
                   ) -> list[dict[str, float]]:
    """Each candidate's criteria (:mod:`nsrl.tde.quality`; restarts or independent fits) on
    ``cfg.check_tasks`` fresh fixed tasks of 100 random-policy transitions: ``v_linear``,
    ``v_task_share``, ``v_min_share`` and, with three or more, ``consensus``. Needs only the tasks'
    identity."""
    tau = check_transitions(env, cfg, seed)
    vs = [encode_all(m, tau.reshape(-1, tau.shape[-1]))[1].reshape(*tau.shape[:2], -1) for m in models]
    agree = consensus(vs) if len(models) >= 3 else [float("nan")] * len(models)
    quality = [fit_quality(m, tau, seed) for m in models]
    return [{"v_linear": v_linear(m, tau), "v_task_share": q["v_task_share"], "v_min_share": q["v_min_share"],
             "consensus": a} for m, q, a in zip(models, quality, agree, strict=True)]


def _fit_on_data(
    data: TaskData, cfg: TDEConfig, seed: int, rng: np.random.Generator, bars: Display,
    seconds: dict[str, float], env: EnvSource | None = None, restart_models: list[TDEModel] | None = None,
) -> tuple[TDEModel, dict[str, Any]]:
    model = new_model(data, cfg)
    losses: dict[str, list[float]] = {}
    pairs, buffer, x_NMT = _pairs(model, data, cfg, rng, bars, seconds, losses)
    seconds["autoencoder"] = _autoencoder(model, buffer, x_NMT, cfg, rng, bars, losses)
    extra: dict[str, Any] = {}
    env_steps = int(data.env_steps)
    if cfg.restarts > 1:
        if env is None:
            raise UsageError("TDE restarts score their fits on fresh tasks: give the env, not only data")
        models, ae_losses = [model], [{k: v for k, v in losses.items() if k.startswith("ae/")}]
        for r in range(1, cfg.restarts):  # restart 0 is the fit above, as without restarts
            torch.manual_seed(int(seed) * 1000 + r)
            again, own = new_model(data, cfg), {}
            seconds["autoencoder"] += _autoencoder(again, buffer, x_NMT, cfg, np.random.default_rng(
                [int(seed), 0xF17, r]), bars, own, f"tde autoencoder, restart {r}")
            models.append(again)
            ae_losses.append(own)
        t0 = time.perf_counter()
        scores = restart_scores(models, env, cfg, seed)
        seconds["check"] = time.perf_counter() - t0
        chosen = max(range(len(models)), key=lambda k: scores[k][cfg.select])
        model = models[chosen]
        losses = {**{k: v for k, v in losses.items() if not k.startswith("ae/")}, **ae_losses[chosen]}
        extra = {"restarts": scores, "restart": chosen}
        env_steps += check_steps(cfg)
        if restart_models is not None:
            restart_models.extend(models)
    report = {
        "seed": int(seed), "env_steps": env_steps, "hidden_names": list(data.hidden_names),
        "tasks": data.tasks_NH.tolist(), "pairs": [list(p) for p in pairs], "losses": losses,
        "seconds": seconds, "config": config_dict(cfg), "quality": fit_quality(model, data.tau_NMT, seed),
        **extra,
    }
    return model, report


