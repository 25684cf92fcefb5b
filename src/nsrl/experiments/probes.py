"""The on-policy probe (``nsrl tde probe --run DIR``): does a trained TDE agent's ``v`` track the
hidden parameter along its own trajectories?

``nsrl tde probe FILE`` scores a TDE on random-policy transitions under fixed tasks. This asks
what matters to the agent: along the trained policy's own deterministic episodes in the run's
non-stationary env (the protocol of :mod:`nsrl.experiments.evaluation`), how well does a linear
map from ``v = enc(s_t, a_t, r_t, s_{t+1})|_V`` predict the hidden value that acted during that
transition? The map is fitted on the even episodes and scored (R^2) on the odd ones, its
predictions clipped to the hidden bounds as ``nsrl tde probe`` clips them; the same is done from
``u`` (a good decomposition keeps it low), from the state ``s`` alone (``r2_s``: how much where a trained
policy's states lie already tells of the hidden value) and from ``(s, u)`` beyond ``s``
(``r2_u_beyond_s``).

100 episodes by default: two probe seeds then agree within 0.01 on a Nav2D run, where at 20
episodes they differed by 0.2 (``docs/tde.md``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from nsrl.errors import UsageError
from nsrl.experiments.evaluation import eval_seed
from nsrl.experiments.runner import EnvFactory, configure_torch, load_trained
from nsrl.rollout import Transition, evaluate
from nsrl.tde.filter import VFilter
from nsrl.tde.networks import TDEModel
from nsrl.tde.probe import ols_apply, ols_fit, r2_score


class CodeLog:
    """A rollout hook: ``(u, v)`` of every transition, the hidden value it ran under, its episode."""

    def __init__(self, model: TDEModel) -> None:
        self.model = model
        self.rows: dict[str, list[Any]] = {k: [] for k in ("u", "v", "s", "hidden", "episode", "changed")}
        self._episode = 0

    @torch.no_grad()
    def __call__(self, t: Transition) -> None:
        tau = torch.from_numpy(self.model.transition(t.obs, t.action, t.reward, t.next_obs))[None]
        u, v = self.model.encode(tau)
        self.rows["u"].append(u[0].numpy())
        self.rows["v"].append(v[0].numpy())
        self.rows["s"].append(np.asarray(t.obs, dtype=np.float64).reshape(-1))
        self.rows["hidden"].append(np.asarray(t.info["hidden"], dtype=np.float64))
        self.rows["episode"].append(self._episode)
        self.rows["changed"].append(bool(t.next_info.get("task_changed", False)))
        if t.done:
            self._episode += 1


def onpolicy_probe(
    out: Path, episodes: int = 100, seed: int | None = None, make: EnvFactory | None = None,
    filter_window: int | None = None, filter_reset_z: float | None = None,
) -> dict[str, Any]:
    """The on-policy probe of the run in ``out`` (see the module docstring), as a JSON-able dict.

    With a filter (the run's ``tde.filter_window``, or ``filter_window`` here) it also scores the
    filter's running estimate along each episode (``r2_v_filtered``).
    """
    if episodes < 2:
        raise UsageError(f"--episodes must be at least 2 (even episodes fit, odd ones score), got {episodes}")
    run, state = load_trained(out, make)
    model = getattr(run.agent, "model", None)
    if not isinstance(model, TDEModel):
        raise UsageError(f"{out}: agent {run.cfg.agent!r} has no TDE (the probe is for tde-ogd, tde, te-ogd)")
    configure_torch(run.cfg)
    env = run.make()
    first = eval_seed(run.cfg, seed)
    env.reset(seed=first)
    log = CodeLog(model)
    try:
        evaluate(run.agent, env, episodes, hooks=[log])
    finally:
        env.close()
    d = {k: np.asarray(v) for k, v in log.rows.items()}
    fit, test = d["episode"] % 2 == 0, d["episode"] % 2 == 1
    if np.any(d["hidden"][test].std(axis=0) < 1e-12):
        raise UsageError(
            "the hidden value did not move along the scored episodes, so R^2 is undefined there;"
            " probe more episodes, or a run whose hidden process moves"
        )
    lo, hi = run.spec.hidden_low.astype(np.float64), run.spec.hidden_high.astype(np.float64)

    def score(z: np.ndarray) -> np.ndarray:  # fitted on the even episodes, clipped as the probe does
        pred = np.clip(ols_apply(ols_fit(z[fit], d["hidden"][fit]), z[test]), lo, hi)
        return r2_score(d["hidden"][test], pred)

    r2_v, r2_u = score(d["v"]), score(d["u"])
    r2_s = score(d["s"])  # where the policy's states lie already tells this much (u holds s)
    r2_su = score(np.concatenate([d["s"], d["u"]], axis=1))
    names = list(run.spec.hidden_names)
    extra: dict[str, Any] = {}
    window = filter_window if filter_window is not None else run.cfg.tde.effective().filter_window
    reset_z = filter_reset_z if filter_reset_z is not None else run.cfg.tde.filter_reset_z
    if window > 1:
        starts = np.r_[True, d["episode"][1:] != d["episode"][:-1]]
        vf = VFilter(window, reset_z, model.v_noise_std).run(d["v"], starts).astype(np.float64)
        extra["r2_v_filtered"] = float(score(vf).mean())
        extra["filter"] = {"window": window, "reset_z": reset_z}
    return {
        **extra,
        "run": str(out), "agent": run.cfg.agent, "checkpoint_step": state["loop"]["step"],
        "episodes": episodes, "seed": first, "transitions": len(d["v"]),
        "r2_v": float(r2_v.mean()), "r2_u": float(r2_u.mean()),
        "r2_s": float(r2_s.mean()), "r2_u_beyond_s": float(r2_su.mean() - r2_s.mean()),
        "r2_v_per_dim": dict(zip(names, map(float, r2_v), strict=True)),
        "r2_u_per_dim": dict(zip(names, map(float, r2_u), strict=True)),
        "changed_frac": float(d["changed"].mean()),
    }
