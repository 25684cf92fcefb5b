"""How much of the true hidden parameter a fitted TDE's ``v`` (and ``u``) carries: a linear probe.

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

from nsrl.errors import UsageError
from nsrl.tde.data import EnvSource, as_nonstationary, collect_task_data, space_dims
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
    model: TDEModel, env: EnvSource, tasks: int = 20, transitions: int = 200, seed: int = 0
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


def probe(
    model: TDEModel, env: EnvSource, tasks: int = 20, transitions: int = 200, seed: int = 0
) -> dict[str, Any]:
    """Linear-probe ``R^2`` of the hidden parameter from ``v`` and from ``u`` on fresh tasks.

    Args:
        model: a fitted :class:`TDEModel`.
        env: the env (or a factory) it was fitted for; observation/action sizes must match.
        tasks: fresh fixed tasks (at least 4); the OLS map is fitted on the first half and scored on
            the second.
        transitions: random-policy transitions per task.
        seed: the probe's seed (salted, so even the fitting seed gives other tasks).

    Returns:
        ``r2_v``/``r2_u`` (mean over hidden dimensions), ``r2_v_per_dim``/``r2_u_per_dim`` (by
        name), ``r2_v_task_mean`` (the same probe on each task's mean ``v``, which shows how much is
        lost to per-transition noise), ``hidden_names``, ``tasks``, ``transitions``, ``fit_tasks``,
        ``test_tasks``, ``env_steps``, ``seed``.
    """
    ns = as_nonstationary(env)
    obs_dim, act_dim, _ = space_dims(ns)
    if (obs_dim, act_dim) != (model.obs_dim, model.act_dim):
        raise UsageError(
            f"the TDE model was fitted for obs_dim={model.obs_dim}, act_dim={model.act_dim};"
            f" this env has obs_dim={obs_dim}, act_dim={act_dim}"
        )
    if tasks < 4:
        raise UsageError(f"the probe needs at least 4 tasks (half to fit, half to score), got {tasks}")
    if transitions < 1:
        raise UsageError(f"the probe needs at least 1 transition per task, got {transitions}")
    data = collect_task_data(ns, tasks, max(transitions, 2), probe_seed(seed))
    ns.set_task(None)
    tau_NMT = data.tau_NMT[:, :transitions]
    n_fit = tasks // 2
    y_NMH = np.broadcast_to(data.tasks_NH[:, None, :], (*tau_NMT.shape[:2], data.tasks_NH.shape[1]))
    u_all, v_all = encode_all(model, tau_NMT.reshape(-1, tau_NMT.shape[-1]))
    u_NMU = u_all.reshape(*tau_NMT.shape[:2], -1)
    v_NMV = v_all.reshape(*tau_NMT.shape[:2], -1)

    def split_r2(z_NMZ: np.ndarray) -> np.ndarray:
        z_fit, z_test = z_NMZ[:n_fit].reshape(-1, z_NMZ.shape[-1]), z_NMZ[n_fit:].reshape(-1, z_NMZ.shape[-1])
        y_fit, y_test = y_NMH[:n_fit].reshape(-1, y_NMH.shape[-1]), y_NMH[n_fit:].reshape(-1, y_NMH.shape[-1])
        return ols_r2(z_fit, y_fit, z_test, y_test)

    r2_v, r2_u = split_r2(v_NMV), split_r2(u_NMU)
    vm = v_NMV.mean(axis=1)
    r2_vm = ols_r2(vm[:n_fit], data.tasks_NH[:n_fit], vm[n_fit:], data.tasks_NH[n_fit:])
    names = list(data.hidden_names)
    return {
        "r2_v": float(r2_v.mean()), "r2_u": float(r2_u.mean()),
        "r2_v_per_dim": dict(zip(names, map(float, r2_v), strict=True)),
        "r2_u_per_dim": dict(zip(names, map(float, r2_u), strict=True)),
        "r2_v_task_mean": float(r2_vm.mean()),
        "hidden_names": names, "tasks": int(tasks), "transitions": int(transitions),
        "fit_tasks": int(n_fit), "test_tasks": int(tasks - n_fit), "env_steps": int(data.env_steps),
        "seed": int(seed),
    }
