"""The paper's agents (Algorithm 2) and its ablations, built from SAC's parts.

``tde-ogd``: a TDE is fitted first (Algorithm 1; its env steps are reported apart from the RL
steps), then SAC acts and learns on ``(s_t, v_t)`` with ``v_0 = 0`` at reset and
``v_{t+1} = enc(s_t, a_t, r_t, s_{t+1})|_V``, transitions stored with their ``v``'s, and the actor's
and critic's gradients pass through a sliding-window OGD (each network its own window).
``tde``: the same without OGD. ``te-ogd``: an auto-encoder fitted on sampled transitions without
CycleGAN pairs (no ``L_sim``), with OGD (the paper's Figure 5 ablation).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from nsrl.agents.base import AgentBuild, Context
from nsrl.agents.sac import OptimizerFactory, SACAgent, adam
from nsrl.errors import UsageError
from nsrl.optim.flat import FlatAdam
from nsrl.optim.ogd import SlidingWindowOGD
from nsrl.tde import TDEConfig, TDEModel, fit_tde
from nsrl.tde.filter import VFilter

TDE_FILE = "tde.pt"
TDE_REPORT = "tde_report.json"


@dataclass
class OGDConfig:
    """Sliding-window OGD (Algorithm 2) for the actor and the critic, each with its own window."""

    window: int = 10
    """N, the applied directions each new gradient is orthogonalised against (eq. 13)."""
    mode: str = "adam"
    """``adam``: the projected gradient lambda is fed to Adam (default: SAC's losses are tuned for
    Adam, and plain SGD at SAC's learning rate learns far slower); ``plain``: the paper's
    ``theta <- theta - lr * lambda`` (eq. 14), which its analysis (eq. 15-19) assumes."""
    lr: float | None = None
    """Step size; ``None`` = ``sac.lr``."""
    reorth: str = "gram"
    """How round-off is kept from compounding in the window: ``gram`` (default), ``auto``,
    ``always`` or ``never`` (see :class:`nsrl.optim.SlidingWindowOGD`)."""

    def __post_init__(self) -> None:
        if self.window < 0:
            raise UsageError(f"ogd.window must be >= 0, got {self.window}")
        if self.mode not in ("adam", "plain"):
            raise UsageError(f"ogd.mode must be adam|plain, got {self.mode!r}")
        if self.reorth not in ("gram", "auto", "always", "never"):
            raise UsageError(f"ogd.reorth must be gram|auto|always|never, got {self.reorth!r}")


@dataclass
class TDEAgentConfig:
    """Where the agent's TDE comes from."""

    file: str = ""
    """A TDE fitted beforehand (``nsrl tde fit --out FILE``); empty = fit one at the start."""
    fit: TDEConfig = field(default_factory=TDEConfig)
    """Settings of the fit when there is no file."""
    filter_window: int = 1
    """``v`` the policy sees: the mean over the last this many transitions of the episode
    (:class:`~nsrl.tde.filter.VFilter`); 1 = the paper's one transition."""
    filter_reset_z: float = 3.0
    """With ``filter_window > 1``: restart the mean when a new ``v`` lies more than this many of
    the fit's within-task deviations from it (a detected change of task); 0 = never restart."""

    def __post_init__(self) -> None:
        VFilter(self.filter_window, self.filter_reset_z)  # validates both, one line on error


def ogd_optimizer(cfg: OGDConfig) -> OptimizerFactory:
    def make(params: Iterable[nn.Parameter], lr: float) -> torch.optim.Optimizer:
        base = FlatAdam if cfg.mode == "adam" else None
        return SlidingWindowOGD(
            params, window=cfg.window, lr=cfg.lr or lr, base=base, reorth=cfg.reorth  # type: ignore[arg-type]
        )

    return make


class TDEContext(Context):
    """``v_t`` inferred by the TDE encoder from the latest transition; ``v_0 = 0`` (Algorithm 2).

    With ``window > 1`` the policy sees the running estimate of a :class:`VFilter` instead.
    """

    def __init__(self, model: TDEModel, window: int = 1, reset_z: float = 0.0) -> None:
        self.model = model.eval()
        self.dim = model.v_dim
        self._zero = np.zeros(self.dim, dtype=np.float32)
        self.filter = VFilter(window, reset_z, model.v_noise_std) if window > 1 else None

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        if self.filter is not None:
            self.filter.reset()
        return self._zero

    def step(self, obs, act, rew, next_obs, info) -> np.ndarray:  # type: ignore[override]
        v = self.model.infer_v(obs, act, rew, next_obs)
        return v if self.filter is None else self.filter.update(v)

    def state_dict(self) -> dict[str, Any]:
        return {"tde": {k: v.clone() for k, v in self.model.state_dict().items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["tde"])


def obtain_tde(b: AgentBuild, fit_cfg: TDEConfig, file: str) -> tuple[TDEModel, dict[str, Any]]:
    """The run's TDE: from the run folder (resume), from ``file``, or fitted now on fresh envs."""
    obs_dim, act_dim = b.spec.obs_dim, b.spec.act_dim
    if b.run_dir is not None and (b.run_dir / TDE_FILE).is_file():
        return TDEModel.load(b.run_dir / TDE_FILE, obs_dim, act_dim), {}
    if file:
        return TDEModel.load(file, obs_dim, act_dim), {"source": str(file)}
    if b.make_env is None:
        raise UsageError(
            "fitting a TDE needs fresh envs: pass a callable that makes the env (not an env instance),"
            " or a fitted TDE (tde.file)"
        )
    model, report = fit_tde(b.make_env, fit_cfg, seed=b.seed)
    return model, report


class TDEAgent(SACAgent):
    """SAC on ``(s, v)`` with ``v`` from a TDE; optionally sliding-window OGD on its gradients."""

    def __init__(self, b: AgentBuild, name: str, cyclegan: bool, ogd: bool) -> None:
        if not b.spec.hidden_names:
            raise UsageError(
                f"agent {name} infers a hidden parameter, and this env has none; give it one"
                " (--hidden NAME=LOW:HIGH) or use sac"
            )
        cfg = b.config
        fit_cfg = cfg.tde.fit if cyclegan else replace(cfg.tde.fit, cyclegan=False)
        model, self.tde_report = obtain_tde(b, fit_cfg, cfg.tde.file)
        make_opt = ogd_optimizer(cfg.ogd) if ogd else adam
        context = TDEContext(model, cfg.tde.filter_window, cfg.tde.filter_reset_z)
        super().__init__(b.spec, cfg.sac, b.seed, context=context, make_optimizer=make_opt)
        self.name = name  # type: ignore[misc]
        self.model = model
        self._ogd = {net: opt for net, opt in (("actor", self.learner.actor_opt),
                                                ("critic", self.learner.critic_opt))
                     if isinstance(opt, SlidingWindowOGD)}

    def stats(self) -> dict[str, float]:
        """SAC's statistics, plus ``ogd/removed_frac_actor|critic``: the mean share of the gradient
        norm OGD's projection removed over the updates since the last call."""
        out = super().stats()
        for net, opt in self._ogd.items():
            mean = opt.pop_removed_mean()
            if mean is not None:
                out[f"ogd/removed_frac_{net}"] = mean
        return out

    @property
    def tde_env_steps(self) -> int:
        return int(self.tde_report.get("env_steps", 0))

    def save_artifacts(self, run_dir: Path) -> None:
        self.model.save(run_dir / TDE_FILE)
        report = {k: v for k, v in self.tde_report.items() if k != "losses"}
        (run_dir / TDE_REPORT).write_text(json.dumps(report, indent=2, default=str))

