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
from nsrl.tde.quality import fit_quality

__all__ = ["PAIRINGS", "PairedBuffer", "TDEConfig", "choose_pairs", "config_dict",
           "config_from_dict", "fit_tde", "new_model", "paired_transitions", "refit_tde", "within_task_std"]


def fit_tde(
    env: EnvSource,
    cfg: TDEConfig | None = None,
    seed: int = 0,
    progress: bool = True,
    stream: TextIO | None = None,
    data: TaskData | None = None,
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

    Returns:
        ``(model, report)``; ``report["losses"]`` maps ``"gan/<term>"``, ``"ae/<term>"`` to lists of
        window-averaged values (``"gan/pair"`` names the pair of each ``gan`` entry), and the
        report also holds ``env_steps``, the tasks, the pairs, seconds per phase, the config and
        ``quality``: :func:`~nsrl.tde.quality.fit_quality` on the fit's own transitions (how well
        ``v`` tells its tasks apart, without true hidden values).
    """
    cfg = cfg or TDEConfig()
    bars = Display(stream, enabled=progress)
    seconds: dict[str, float] = {}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        rng = np.random.default_rng([int(seed), 0xF17])
        t0 = time.perf_counter()
        if data is None:
            ns = as_nonstationary(env)
            with bars.task("tde collect", cfg.tasks, unit="tasks", lines=10) as bar:
                data = collect_task_data(ns, cfg.tasks, cfg.transitions, seed,
                                         on_task=lambda i: bar.advance(1), switch_prob=cfg.task_switch_prob)
            ns.set_task(None)
        seconds["collect"] = time.perf_counter() - t0
        model, report = _fit_on_data(data, cfg, seed, rng, bars, seconds)
    return model, report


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


def _train_on_data(
    model: TDEModel, data: TaskData, cfg: TDEConfig, rng: np.random.Generator, bars: Display,
    seconds: dict[str, float], losses: dict[str, list[float]],
) -> list[tuple[int, int]]:
    """Algorithm 1 steps (1)-(3) on ``data`` with ``model``'s normaliser: pairs (or, without
    CycleGAN, the real transitions), then the auto-encoder from its current weights; sets
    ``model.v_noise_std``. Fills ``seconds`` and ``losses``; returns the task pairs."""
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

    t0 = time.perf_counter()
    model.train()
    with bars.task("tde autoencoder", cfg.ae_steps, lines=10) as bar:
        train_autoencoder(model, buffer, cfg, rng, LossLog(losses, "ae", cfg.log_every), bar.advance)
    model.eval()
    seconds["autoencoder"] = time.perf_counter() - t0
    model.v_noise_std = within_task_std(model, x_NMT)
    return pairs


def _fit_on_data(
    data: TaskData, cfg: TDEConfig, seed: int, rng: np.random.Generator, bars: Display,
    seconds: dict[str, float],
) -> tuple[TDEModel, dict[str, Any]]:
    model = new_model(data, cfg)
    losses: dict[str, list[float]] = {}
    pairs = _train_on_data(model, data, cfg, rng, bars, seconds, losses)
    report = {
        "seed": int(seed), "env_steps": int(data.env_steps), "hidden_names": list(data.hidden_names),
        "tasks": data.tasks_NH.tolist(), "pairs": [list(p) for p in pairs], "losses": losses,
        "seconds": seconds, "config": config_dict(cfg), "quality": fit_quality(model, data.tau_NMT, seed),
    }
    return model, report


