"""The paper's agents (Algorithm 2) and its ablations, built from SAC's parts.

``tde-ogd``: a TDE is fitted first (Algorithm 1; its env steps are reported apart from the RL
steps), then SAC acts and learns on ``(s_t, v_t)`` with ``v_0 = 0`` at reset and
``v_{t+1} = enc(s_t, a_t, r_t, s_{t+1})|_V``, transitions stored with their ``v``'s, and the actor's
and critic's gradients pass through a sliding-window OGD (each network its own window).
``tde``: the same without OGD. ``te-ogd``: an auto-encoder fitted on sampled transitions without
CycleGAN pairs (no ``L_sim``), with OGD (the paper's Figure 5 ablation).

By default (nsrl's TDE, ``docs/tde.md``) the TDE is refitted on the agent's own policy during
training (``tde.refit_at``) and its fit collects the fixed tasks in a switching stream;
``tde.paper = true`` gives the paper's single fit.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from nsrl.agents.base import AgentBuild, Context
from nsrl.agents.sac import OptimizerFactory, SACAgent, adam
from nsrl.errors import UsageError
from nsrl.optim.flat import FlatAdam
from nsrl.optim.ogd import PackOGD, SlidingWindowOGD
from nsrl.rollout import Rollout
from nsrl.tde import TDEConfig, TDEModel, fit_tde
from nsrl.tde.data import collect_policy_task_data
from nsrl.tde.filter import VFilter
from nsrl.tde.fit import refit_tde
from nsrl.tde.store import FitStore

TDE_FILE = "tde.pt"
TDE_REPORT = "tde_report.json"
TDE_REFIT_FILE = "tde_refit.pt"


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
    dtype: str = "float32"
    """The window's precision: ``float32`` (default; half the memory traffic of OGD, which reads
    the window twice per step) or ``float64``. Either keeps applied directions orthogonal to the
    window to |cos| < 1e-5 (docs/ogd.md#precision)."""

    ADDED_KEYS: ClassVar[dict[str, Any]] = {"dtype": "float64"}
    """What runs saved before these keys existed were made with (read when they resume)."""

    def __post_init__(self) -> None:
        if self.window < 0:
            raise UsageError(f"ogd.window must be >= 0, got {self.window}")
        if self.mode not in ("adam", "plain"):
            raise UsageError(f"ogd.mode must be adam|plain, got {self.mode!r}")
        if self.reorth not in ("gram", "auto", "always", "never"):
            raise UsageError(f"ogd.reorth must be gram|auto|always|never, got {self.reorth!r}")
        if self.dtype not in ("float32", "float64"):
            raise UsageError(f"ogd.dtype must be float32|float64, got {self.dtype!r}")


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

    refit_at: list[int] = field(default_factory=lambda: [5000, 15000])
    """RL env steps at which the TDE is fitted again (not in the paper): fixed tasks are pinned in a
    fresh env as for the first fit, but the transitions come from the agent's current exploring
    policy, so the TDE sees the states the agent visits; fresh CycleGANs pair them and the
    auto-encoder continues from its weights (:func:`~nsrl.tde.fit.refit_tde`). The replay buffer's
    ``v`` are then recomputed with the new encoder. Empty = never (the paper's one fit)."""
    refit_tasks: int | None = None
    """Fixed tasks per refit; ``None`` = ``fit.tasks``."""
    refit_transitions: int | None = None
    """Policy transitions per task and refit; ``None`` = ``fit.transitions``."""
    refit_ae_steps: int | None = None
    """Auto-encoder steps per refit; ``None`` = ``fit.ae_steps``."""

    paper: bool = False
    """``True``: the paper's TDE (Algorithm 1 as written) whatever the fields above say: each fixed
    task collected on its own (``fit.task_switch_prob = 0``), one fit (``fit.fits = 1``,
    ``fit.restarts = 1``), no refits (``refit_at = []``), the policy on one transition's ``v``
    (``filter_window = 1``). The other settings are kept."""

    def __post_init__(self) -> None:
        VFilter(self.filter_window, self.filter_reset_z)  # validates both, one line on error
        steps = list(self.refit_at)
        if any(isinstance(k, bool) or not isinstance(k, int) or k < 1 for k in steps):
            raise UsageError(f"tde.refit_at must be a list of positive env steps, got {steps!r}")
        if steps != sorted(set(steps)):
            raise UsageError(f"tde.refit_at must be increasing without repeats, got {steps!r}")
        for f in ("refit_tasks", "refit_transitions", "refit_ae_steps"):
            value = getattr(self, f)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 2):
                raise UsageError(f"tde.{f} must be an integer >= 2 or unset, got {value!r}")

    def effective(self) -> TDEAgentConfig:
        """The settings in force: with ``paper`` set, the paper's TDE (see ``paper``)."""
        if not self.paper:
            return self
        select = "v_min_share" if self.fit.select == "consensus" else self.fit.select  # moot with one fit
        fit = replace(self.fit, task_switch_prob=0.0, fits=1, restarts=1, select=select)
        return replace(self, refit_at=[], filter_window=1, fit=fit)

    def refit_config(self, cyclegan: bool) -> TDEConfig:
        """The settings of each refit: ``fit``'s, with the ``refit_*`` overrides."""
        return replace(
            self.fit, cyclegan=self.fit.cyclegan and cyclegan,
            tasks=self.refit_tasks or self.fit.tasks,
            transitions=self.refit_transitions or self.fit.transitions,
            ae_steps=self.refit_ae_steps or self.fit.ae_steps,
        )


def ogd_optimizer(cfg: OGDConfig, seeds: int | None = None) -> OptimizerFactory:
    """OGD as ``cfg`` sets it, for one run or (``seeds``) a pack of that many seeds
    (:class:`PackOGD`: a window per seed)."""
    def make(params: Iterable[nn.Parameter], lr: float) -> torch.optim.Optimizer:
        base = FlatAdam if cfg.mode == "adam" else None
        kwargs = dict(window=cfg.window, lr=cfg.lr or lr, base=base, reorth=cfg.reorth,
                      dtype=getattr(torch, cfg.dtype))
        if seeds is not None:
            return PackOGD(params, seeds, **kwargs)  # type: ignore[arg-type]
        return SlidingWindowOGD(params, **kwargs)  # type: ignore[arg-type]

    return make


class TDEContext(Context):
    """``v_t`` inferred by the TDE encoder from the latest transition; ``v_0 = 0`` (Algorithm 2).

    With ``window > 1`` the policy sees the running estimate of a :class:`VFilter` instead.
    """

    def __init__(self, model: TDEModel, window: int = 1, reset_z: float = 0.0) -> None:
        self.model = model.eval()
        self.dim = model.v_dim
        self.window, self.reset_z = window, reset_z
        self._zero = np.zeros(self.dim, dtype=np.float32)
        self.filter = self._new_filter()

    def _new_filter(self) -> VFilter | None:
        return VFilter(self.window, self.reset_z, self.model.v_noise_std) if self.window > 1 else None

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        if self.filter is not None:
            self.filter.reset()
        return self._zero

    def step(self, obs, act, rew, next_obs, info) -> np.ndarray:  # type: ignore[override]
        v = self.model.infer_v(obs, act, rew, next_obs)
        return v if self.filter is None else self.filter.update(v)

    def fork(self) -> TDEContext:
        """The same encoder (shared, read-only here), a filter of its own."""
        twin = copy.copy(self)
        twin.filter = copy.deepcopy(self.filter)
        return twin

    def refitted(self) -> None:
        """The model was fitted again: the filter takes its new noise level (and starts afresh)."""
        self.filter = self._new_filter()

    @torch.no_grad()
    def encode_chains(self, tau_NT: np.ndarray | torch.Tensor, starts_N: np.ndarray) -> torch.Tensor:
        """What :meth:`step` returns along consecutive transitions (``starts_N`` marks episode
        starts), computed in batches; the running filter is left as it was."""
        tau = torch.as_tensor(tau_NT, dtype=torch.float32)
        v_NV = torch.cat([self.model.encode(tau[k : k + 8192])[1] for k in range(0, tau.shape[0], 8192)])
        if self.window == 1:
            return v_NV
        chain = self._new_filter()
        assert chain is not None
        return torch.from_numpy(chain.run(v_NV.numpy(), starts_N))

    def state_dict(self) -> dict[str, Any]:
        return {"tde": {k: v.clone() for k, v in self.model.state_dict().items()},
                "v_noise_std": self.model.v_noise_std}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["tde"])
        if "v_noise_std" in state:
            self.model.v_noise_std = state["v_noise_std"]
            self.refitted()


def obtain_tde(b: AgentBuild, fit_cfg: TDEConfig, file: str) -> tuple[TDEModel, dict[str, Any]]:
    """The run's TDE: from the run folder (resume), from ``file``, or fitted now on fresh envs."""
    obs_dim, act_dim = b.spec.obs_dim, b.spec.act_dim
    if b.run_dir is not None and (b.run_dir / TDE_FILE).is_file():
        saved = b.run_dir / TDE_REPORT
        report = json.loads(saved.read_text()) if saved.is_file() else {}
        report = {k: v for k, v in report.items() if k not in ("refits", "refit_env_steps")}
        return TDEModel.load(b.run_dir / TDE_FILE, obs_dim, act_dim), report
    if file:
        return TDEModel.load(file, obs_dim, act_dim), {"source": str(file)}
    if b.make_env is None:
        raise UsageError(
            "fitting a TDE needs fresh envs: pass a callable that makes the env (not an env instance),"
            " or a fitted TDE (tde.file)"
        )
    # runs that share a fit's inputs share the fit (NSRL_TDE_FITS, set by sweeps: nsrl.tde.store)
    model, report = fit_tde(b.make_env, fit_cfg, seed=b.seed, store=FitStore.from_environ())
    return model, report


class TDEAgent(SACAgent):
    """SAC on ``(s, v)`` with ``v`` from a TDE; optionally sliding-window OGD on its gradients."""

    def __init__(self, b: AgentBuild, name: str, cyclegan: bool, ogd: bool, pack: Any = None) -> None:
        if not b.spec.hidden_names:
            raise UsageError(
                f"agent {name} infers a hidden parameter, and this env has none; give it one"
                " (--hidden NAME=LOW:HIGH) or use sac"
            )
        cfg = b.config
        tde_cfg = cfg.tde.effective()
        fit_cfg = tde_cfg.fit if cyclegan else replace(tde_cfg.fit, cyclegan=False)
        model, self.tde_report = obtain_tde(b, fit_cfg, tde_cfg.file)
        make_opt = ogd_optimizer(cfg.ogd) if ogd else adam
        context = TDEContext(model, tde_cfg.filter_window, tde_cfg.filter_reset_z)
        super().__init__(b.spec, cfg.sac, b.seed, context=context, make_optimizer=make_opt, pack=pack,
                         total_steps=b.total_steps)
        self.name = name  # type: ignore[misc]
        self.model = model
        self.tde_context = context
        self.refit_at = list(tde_cfg.refit_at)
        self.refit_cfg = tde_cfg.refit_config(cyclegan)
        self.refits: list[dict[str, Any]] = []
        self._seed = b.seed
        self._make_env = b.make_env
        if self.refit_at and self._make_env is None:
            raise UsageError(
                "tde.refit_at needs fresh envs to collect on: pass a callable that makes the env"
            )
        self._last: tuple[Any, ...] | None = None
        self._ogd = {net: opt for net, opt in (("actor", self.learner.actor_opt),
                                                ("critic", self.learner.critic_opt))
                     if isinstance(opt, SlidingWindowOGD | PackOGD)}

    # -- refits on the agent's own policy (TDEAgentConfig.refit_at) ------------------------------
    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        super().begin_episode(obs, info)
        self._last = None

    def observe(self, action, reward, next_obs, terminated, truncated, info, learn=True) -> None:  # type: ignore[override]
        self._last = (self._obs, action, reward, next_obs)
        super().observe(action, reward, next_obs, terminated, truncated, info, learn)

    def after_update(self) -> None:
        k = len(self.refits)
        if k < len(self.refit_at) and self.env_steps >= self.refit_at[k]:
            self.refit()

    def refit(self) -> dict[str, Any]:
        """Fit the TDE again on fixed tasks under the current exploring policy, then recompute the
        ``v`` in the replay buffer and the one the policy acts on now. Deterministic for a seed."""
        t0 = time.perf_counter()
        k = len(self.refits)
        seed = int(np.random.default_rng([self._seed, 0x2EF1, k]).integers(0, 2**31 - 1))
        assert self._make_env is not None
        data = collect_policy_task_data(
            self._make_env, self.refit_cfg.tasks, self.refit_cfg.transitions, seed, self._policy_rollout,
            switch_prob=self.refit_cfg.task_switch_prob, sampling=self.refit_cfg.task_sampling,
        )
        report = refit_tde(self.model, data, self.refit_cfg, seed)
        self.tde_context.refitted()
        self._reencode_buffer()
        if self._last is not None:  # the v the policy acts on next, from the new encoder
            v = self.tde_context.encode_chains(self.model.transition(*self._last)[None], np.ones(1, bool))[0]
            self._ctx = v.numpy()
            self._aug = self._augment(self._obs, self._ctx)  # type: ignore[arg-type]
        report.update(at_env_step=self.env_steps, wall_s=time.perf_counter() - t0)
        self.refits.append(report)
        return report

    def _policy_rollout(self, env: Any, steps: int, seed: int, before_step: Any = None) -> np.ndarray:
        """``steps`` transitions of the exploring policy in ``env`` (tasks pinned by the caller,
        or by ``before_step()`` before each step)."""
        roll = Rollout(self.acting_copy(), env, explore=True, learn=False)
        roll.reset(seed=seed)
        tau = np.empty((steps, self.model.tau_dim), dtype=np.float32)
        for m in range(steps):
            if before_step is not None:
                before_step()
            t = roll.step()
            tau[m] = self.model.transition(t.obs, t.action, t.reward, t.next_obs)
            if t.done:
                roll.reset()
        return tau

    @torch.no_grad()
    def _reencode_buffer(self) -> None:
        """Recompute every stored ``v`` (in ``s`` and ``s'`` of each row) with the refitted encoder.

        Rows are taken in the order they were added; a row continues the previous one's episode
        when its augmented state is the previous row's augmented next state (an episode's first
        row has ``v = 0`` and starts a chain)."""
        buf, od = self.buffer, self.spec.obs_dim
        n = buf.size
        if n == 0:
            return
        order = torch.arange(n) if n < buf.capacity else (torch.arange(n) + buf.ptr) % n
        obs, nxt = buf.obs[order], buf.next_obs[order]
        cont = torch.zeros(n, dtype=torch.bool)
        cont[1:] = (obs[1:] == nxt[:-1]).all(dim=1)
        act_env = torch.from_numpy(self.spec.to_env_action(buf.act[order].numpy()))
        tau = torch.cat([obs[:, :od], act_env, buf.rew[order, None], nxt[:, :od]], dim=1)
        next_v = self.tde_context.encode_chains(tau, (~cont).numpy())
        v = torch.zeros_like(next_v)
        v[1:] = next_v[:-1]
        v[~cont] = 0.0
        buf.obs[order, od:] = v
        buf.next_obs[order, od:] = next_v

    def stats(self) -> dict[str, float]:
        """SAC's statistics, plus ``ogd/removed_frac_actor|critic``: the mean share of the gradient
        norm OGD's projection removed over the updates since the last call."""
        out = super().stats()
        for net, opt in self._ogd.items():
            mean = opt.pop_removed_mean(self.member) if isinstance(opt, PackOGD) else opt.pop_removed_mean()
            if mean is not None:
                out[f"ogd/removed_frac_{net}"] = mean
        return out

    @property
    def tde_env_steps(self) -> int:
        return int(self.tde_report.get("env_steps", 0))

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "refits": [dict(r) for r in self.refits]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.refits = [dict(r) for r in state.get("refits", [])]

    @property
    def refit_env_steps(self) -> int:
        """Env steps the refits took so far (apart from the RL steps, like the first fit's)."""
        return sum(int(r["env_steps"]) for r in self.refits)

    def save_artifacts(self, run_dir: Path) -> None:
        """``tde.pt`` (the first fit) and ``tde_report.json``; after refits also ``tde_refit.pt``
        (the latest model) and the refits' reports under ``"refits"``."""
        if self.refits:
            self.model.save(run_dir / TDE_REFIT_FILE)
        else:
            self.model.save(run_dir / TDE_FILE)
            (run_dir / TDE_REFIT_FILE).unlink(missing_ok=True)
        report = {k: v for k, v in self.tde_report.items() if k != "losses"}
        if self.refits:
            report["refits"] = self.refits
            report["refit_env_steps"] = self.refit_env_steps
        (run_dir / TDE_REPORT).write_text(json.dumps(report, indent=2, default=str))

