"""How much of the true hidden parameter a fitted TDE's ``v`` (and ``u``) carries: a linear probe
(and, beside it, a nearest-neighbour one).

Fresh fixed tasks (drawn with a seed of their own, so not the fitting tasks) give random-policy
transitions; each transition is encoded to ``(u, v)``. An ordinary least-squares map with
intercept from ``v`` to the true hidden value is fitted on half of the *tasks* and scored by
``R^2`` on the other half, so the score measures inference of task values never seen by the
probe's fit, one transition at a time. The same is done from ``u``: a good decomposition has a
high ``r2_v`` and a low ``r2_u`` (``u`` should not know the task).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from nsrl.envs.nonstationary import NonStationary
from nsrl.errors import UsageError
from nsrl.tde.data import EnvSource, as_nonstationary, collect_task_data, random_transitions, space_dims
from nsrl.tde.filter import VFilter
from nsrl.tde.networks import TDEModel

PROBE_SEED_SALT = 0x9B0BE  # mixed into the seed so probe tasks differ from fitting tasks of the same seed


def probe_seed(seed: int) -> int:
    """The data seed of a probe seed (salted, so probe tasks differ from a same-seed fit's tasks)."""
    return (int(seed) * 1_000_003 + PROBE_SEED_SALT) % (2**31 - 1)


def ols_fit(x_NX: np.ndarray, y_NY: np.ndarray) -> np.ndarray:
    """Least-squares ``coef`` of ``y ~ [x, 1]``, shape ``(X + 1, Y)``; apply with :func:`ols_apply`."""
    a = np.hstack([x_NX, np.ones((len(x_NX), 1))]).astype(np.float64)
    coef, *_ = np.linalg.lstsq(a, y_NY.astype(np.float64), rcond=None)
    return coef


def ols_apply(coef: np.ndarray, x_NX: np.ndarray) -> np.ndarray:
    return np.hstack([x_NX, np.ones((len(x_NX), 1))]).astype(np.float64) @ coef


def r2_score(y_true_NY: np.ndarray, y_pred_NY: np.ndarray) -> np.ndarray:
    """Per-column ``R^2`` of predictions."""
    resid = ((y_true_NY - y_pred_NY) ** 2).sum(axis=0)
    total = ((y_true_NY - y_true_NY.mean(axis=0)) ** 2).sum(axis=0)
    return 1.0 - resid / np.maximum(total, 1e-12)


def ols_r2(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray) -> np.ndarray:
    """Per-column ``R^2`` on the test set of a least-squares fit ``y ~ [x, 1]`` on the train set."""
    return r2_score(y_test, ols_apply(ols_fit(x_train, y_train), x_test))


@torch.no_grad()
def encode_all(model: TDEModel, tau_NT: np.ndarray, chunk: int = 8192) -> tuple[np.ndarray, np.ndarray]:
    """``(u, v)`` of many raw transitions, as float64 arrays."""
    us, vs = [], []
    for k in range(0, len(tau_NT), chunk):
        u, v = model.encode(torch.from_numpy(np.ascontiguousarray(tau_NT[k : k + chunk], dtype=np.float32)))
        us.append(u.numpy())
        vs.append(v.numpy())
    return np.concatenate(us).astype(np.float64), np.concatenate(vs).astype(np.float64)


def v_readout(
    model: TDEModel, env: EnvSource, tasks: int = 200, transitions: int = 100, seed: int = 0
) -> np.ndarray:
    """The affine map from ``v`` to the hidden parameter, fitted on fresh random-policy fixed tasks.

    ``ols_apply(coef, v_NV)`` then reads any ``v`` (e.g. along an agent's own episodes) in the
    hidden parameter's units. Tasks are drawn as :func:`probe` draws them (salted ``seed``).
    """
    ns = as_nonstationary(env)
    data = collect_task_data(ns, tasks, max(transitions, 2), probe_seed(seed))
    ns.set_task(None)
    tau = data.tau_NMT[:, :transitions]
    _, v_all = encode_all(model, tau.reshape(-1, tau.shape[-1]))
    y = np.repeat(data.tasks_NH, tau.shape[1], axis=0)
    return ols_fit(v_all, y)


def crossfit_predictions(
    z_NMZ: np.ndarray, y_NMH: np.ndarray, folds: int, low_H: np.ndarray | None = None,
    high_H: np.ndarray | None = None,
) -> np.ndarray:
    """Out-of-fold least-squares predictions of ``y`` from ``z``, folds made of whole tasks.

    Task ``n`` is in fold ``n % folds`` (tasks are drawn i.i.d., so this split is as random as any);
    each fold is predicted by the map fitted on the other folds, so every task is scored by a map
    that never saw it. With ``low_H``/``high_H`` the predictions are clipped to the hidden
    parameter's bounds: the value is known to lie there, and a rare transition whose code lands far
    outside the fitted region would otherwise dominate the squared error.
    """
    n, m = z_NMZ.shape[:2]
    pred = np.empty(y_NMH.shape, dtype=np.float64)
    fold_N = np.arange(n) % folds
    for k in range(folds):
        test = fold_N == k
        coef = ols_fit(z_NMZ[~test].reshape(-1, z_NMZ.shape[-1]), y_NMH[~test].reshape(-1, y_NMH.shape[-1]))
        pred[test] = ols_apply(coef, z_NMZ[test].reshape(-1, z_NMZ.shape[-1])).reshape(-1, m, y_NMH.shape[-1])
    if low_H is not None and high_H is not None:
        np.clip(pred, low_H, high_H, out=pred)
    return pred


def crossfit_knn(
    z_NMZ: np.ndarray, y_NMH: np.ndarray, folds: int, k: int = 50,
) -> np.ndarray:
    """Out-of-fold k-nearest-neighbour predictions of ``y`` from ``z``, folds of whole tasks as in
    :func:`crossfit_predictions`: the mean ``y`` of the ``k`` nearest transitions of the other
    folds, ``z`` scaled per dimension by the training folds' spread. A non-linear probe: it reads
    any smooth map from ``z`` to ``y``, so a high score with a low linear one means ``v`` holds the
    hidden value bent."""
    from scipy.spatial import cKDTree

    n, m = z_NMZ.shape[:2]
    pred = np.empty(y_NMH.shape, dtype=np.float64)
    fold_N = np.arange(n) % folds
    for f in range(folds):
        test = fold_N == f
        z_train = z_NMZ[~test].reshape(-1, z_NMZ.shape[-1])
        y_train = y_NMH[~test].reshape(-1, y_NMH.shape[-1])
        mu, sd = z_train.mean(axis=0), z_train.std(axis=0) + 1e-12
        tree = cKDTree((z_train - mu) / sd)
        _, idx = tree.query((z_NMZ[test].reshape(-1, z_NMZ.shape[-1]) - mu) / sd, k=min(k, len(z_train)))
        idx = idx.reshape(len(idx), -1)
        pred[test] = y_train[idx].mean(axis=1).reshape(-1, m, y_NMH.shape[-1])
    return pred


def task_bootstrap_r2(
    y_NMH: np.ndarray, pred_NMH: np.ndarray, rng: np.random.Generator, resamples: int = 1000
) -> np.ndarray:
    """``R^2`` (mean over hidden dimensions) of the pooled predictions under ``resamples``
    bootstrap resamples of whole tasks: the spread a fresh draw of tasks would give."""
    n, m, _ = y_NMH.shape
    res_NH = ((y_NMH - pred_NMH) ** 2).sum(axis=1)
    sy_NH, syy_NH = y_NMH.sum(axis=1), (y_NMH**2).sum(axis=1)
    counts_BN = rng.multinomial(n, np.full(n, 1.0 / n), size=resamples).astype(np.float64)
    total = counts_BN.sum(axis=1, keepdims=True) * m
    ss_res = counts_BN @ res_NH
    ss_tot = counts_BN @ syy_NH - (counts_BN @ sy_NH) ** 2 / total
    return (1.0 - ss_res / np.maximum(ss_tot, 1e-12)).mean(axis=1)


def changing_stream(
    model: TDEModel, ns: NonStationary, steps: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``v`` of ``steps`` random-policy transitions in the env's moving hidden process, the hidden
    value each ran under, and where episodes start."""
    ns.set_task(None)
    tau_TT, hidden_TH, starts_T = random_transitions(ns, steps, seed)
    _, v = encode_all(model, tau_TT)
    return v, hidden_TH, starts_T


def changes_in(y_TH: np.ndarray) -> int:
    """How often the hidden value changed from one step to the next (episodes included: the
    process runs on across them)."""
    return int(np.any(np.diff(y_TH, axis=0) != 0, axis=1).sum())


def probe(
    model: TDEModel,
    env: EnvSource,
    tasks: int = 200,
    transitions: int = 100,
    seed: int = 0,
    folds: int = 5,
    filter_window: int = 1,
    filter_reset_z: float = 3.0,
    changing_steps: int = 0,
) -> dict[str, Any]:
    """Linear-probe ``R^2`` of the hidden parameter from ``v`` and from ``u`` on fresh tasks.

    Args:
        model: a fitted :class:`TDEModel`.
        env: the env (or a factory) it was fitted for; observation/action sizes must match.
        tasks: fresh fixed tasks, drawn uniformly over the hidden bounds.
        transitions: random-policy transitions per task.
        seed: the probe's seed (salted, so even the fitting seed gives other tasks).
        folds: the tasks are split into this many folds; each fold is scored by the least-squares
            map fitted on the others (cross-fitting), and ``R^2`` is computed over all tasks'
            out-of-fold predictions.
        filter_window, filter_reset_z: with ``filter_window > 1`` also score the running estimate
            of a :class:`~nsrl.tde.filter.VFilter` along each task's transitions
            (``r2_v_filtered``).
        changing_steps: also score ``v`` (and, with a filter, its running estimate) along this
            many random-policy steps in the env's own moving hidden process, read through the map
            fitted on all the fixed tasks (``r2_v_changing``, ``r2_v_filtered_changing``): where a
            filter's averaging competes with the task's changes.

    Returns:
        ``r2_v``/``r2_u`` (mean over hidden dimensions) with ``r2_v_ci95``/``r2_u_ci95`` (95%
        percentile intervals over bootstrap resamples of whole tasks), ``r2_v_per_dim``/
        ``r2_u_per_dim`` (by name), ``r2_v_knn`` (the same cross-fit with a 50-nearest-neighbour
        regression on ``v`` in place of least squares: a non-linear probe, so ``r2_v_knn`` well
        above ``r2_v`` means ``v`` holds the hidden value, but bent), ``r2_v_task_mean`` (the same
        probe on each task's mean ``v``, which shows how much is lost to per-transition noise),
        ``r2_s`` (the same probe on the
        state ``s`` alone: how much the task shows in where the policy's states lie, which ``u``,
        holding ``s``, cannot avoid) and ``r2_u_beyond_s`` (what ``(s, u)`` reads beyond ``s``
        alone: the task in ``u`` that the state does not explain), ``hidden_names``, ``tasks``,
        ``transitions``, ``folds``, ``env_steps``, ``seed``.
    """
    ns = as_nonstationary(env)
    obs_dim, act_dim, _ = space_dims(ns)
    if (obs_dim, act_dim) != (model.obs_dim, model.act_dim):
        raise UsageError(
            f"the TDE model was fitted for obs_dim={model.obs_dim}, act_dim={model.act_dim};"
            f" this env has obs_dim={obs_dim}, act_dim={act_dim}"
        )
    if folds < 2:
        raise UsageError(f"the probe needs at least 2 folds, got {folds}")
    if tasks < 2 * folds:
        raise UsageError(f"the probe needs at least 2 tasks per fold ({2 * folds} for {folds} folds),"
                         f" got {tasks}")
    if transitions < 1:
        raise UsageError(f"the probe needs at least 1 transition per task, got {transitions}")
    data = collect_task_data(ns, tasks, max(transitions, 2), probe_seed(seed))
    ns.set_task(None)
    tau_NMT = data.tau_NMT[:, :transitions]
    y_NMH = np.broadcast_to(data.tasks_NH[:, None, :], (*tau_NMT.shape[:2], data.tasks_NH.shape[1]))
    u_all, v_all = encode_all(model, tau_NMT.reshape(-1, tau_NMT.shape[-1]))
    u_NMU = u_all.reshape(*tau_NMT.shape[:2], -1)
    v_NMV = v_all.reshape(*tau_NMT.shape[:2], -1)
    flat = (-1, y_NMH.shape[-1])
    lo, hi = ns.hidden_low.astype(np.float64), ns.hidden_high.astype(np.float64)
    pred_v = crossfit_predictions(v_NMV, y_NMH, folds, lo, hi)
    pred_u = crossfit_predictions(u_NMU, y_NMH, folds, lo, hi)
    r2_v = r2_score(y_NMH.reshape(flat), pred_v.reshape(flat))
    r2_v_knn = r2_score(y_NMH.reshape(flat), crossfit_knn(v_NMV, y_NMH, folds).reshape(flat))
    r2_u = r2_score(y_NMH.reshape(flat), pred_u.reshape(flat))
    # the state alone: u must hold s (paired transitions share it), so where the state's
    # distribution depends on the task, a linear read of u finds at least this much of it
    pred_s = crossfit_predictions(tau_NMT[..., :obs_dim].astype(np.float64), y_NMH, folds, lo, hi)
    r2_s = r2_score(y_NMH.reshape(flat), pred_s.reshape(flat))
    su_NMX = np.concatenate([tau_NMT[..., :obs_dim], u_NMU], axis=-1).astype(np.float64)
    pred_su = crossfit_predictions(su_NMX, y_NMH, folds, lo, hi)
    r2_su = r2_score(y_NMH.reshape(flat), pred_su.reshape(flat))
    y_N1H = data.tasks_NH[:, None, :]
    pred_vm = crossfit_predictions(v_NMV.mean(axis=1, keepdims=True), y_N1H, folds, lo, hi)
    r2_vm = r2_score(data.tasks_NH, pred_vm[:, 0])
    rng = np.random.default_rng([int(seed), 0xB007])
    ci_v = np.percentile(task_bootstrap_r2(y_NMH, pred_v, rng), [2.5, 97.5])
    ci_u = np.percentile(task_bootstrap_r2(y_NMH, pred_u, rng), [2.5, 97.5])
    names = list(data.hidden_names)
    extra: dict[str, Any] = {}
    vfilter = VFilter(filter_window, filter_reset_z, model.v_noise_std) if filter_window > 1 else None
    if vfilter is not None:
        vf_NMV = np.stack([vfilter.run(v_MV) for v_MV in v_NMV]).astype(np.float64)
        pred_vf = crossfit_predictions(vf_NMV, y_NMH, folds, lo, hi)
        extra["r2_v_filtered"] = float(r2_score(y_NMH.reshape(flat), pred_vf.reshape(flat)).mean())
        extra["filter"] = {"window": filter_window, "reset_z": filter_reset_z,
                           "noise_std": model.v_noise_std}
    if changing_steps > 0:
        readout = ols_fit(v_NMV.reshape(-1, v_NMV.shape[-1]), y_NMH.reshape(flat))
        v_TV, y_TH, starts_T = changing_stream(model, ns, changing_steps, probe_seed(seed) + 1)
        extra["r2_v_changing"] = float(r2_score(y_TH, np.clip(ols_apply(readout, v_TV), lo, hi)).mean())
        if vfilter is not None:
            vf_TV = vfilter.run(v_TV, starts_T).astype(np.float64)
            extra["r2_v_filtered_changing"] = float(
                r2_score(y_TH, np.clip(ols_apply(readout, vf_TV), lo, hi)).mean())
            extra["filter_restarts_changing"] = int(vfilter.restarts)
        extra["changing"] = {"steps": changing_steps, "change_prob": ns.process.change_prob,
                             "autocorrelation": ns.process.rho,
                             "task_changes": changes_in(y_TH)}
    return {
        **extra,
        "r2_v": float(r2_v.mean()), "r2_v_ci95": [float(x) for x in ci_v],
        "r2_v_knn": float(r2_v_knn.mean()),
        "r2_u": float(r2_u.mean()), "r2_u_ci95": [float(x) for x in ci_u],
        "r2_v_per_dim": dict(zip(names, map(float, r2_v), strict=True)),
        "r2_u_per_dim": dict(zip(names, map(float, r2_u), strict=True)),
        "r2_v_task_mean": float(r2_vm.mean()), "r2_s": float(r2_s.mean()),
        "r2_u_beyond_s": float(r2_su.mean() - r2_s.mean()),
        "hidden_names": names, "tasks": int(tasks), "transitions": int(transitions), "folds": int(folds),
        "env_steps": int(data.env_steps), "seed": int(seed),
    }
