"""TDE's settings (:class:`TDEConfig`), with the reasons for every choice the paper leaves open."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

from nsrl.errors import UsageError
from nsrl.tde.data import TASK_SAMPLINGS
from nsrl.tde.losses import (
    GAN_LOSSES,
    SIM_ON,
    AEWeights,
)

PAIRINGS = ("ring", "random")
SELECTS = ("v_linear", "consensus", "v_task_share", "v_min_share")


@dataclass
class TDEConfig:
    """Settings of :func:`fit_tde`.

    The paper's appendix of hyperparameters is not available: every default below is our choice,
    with its reason. Those marked "not in the paper" are additions, each off with a weight of 0 or
    a flag (``fits`` and ``restarts``: off at 1). The measurements behind the defaults (fits of
    ``nsrl/Nav2D-v0`` and of a toy env ``s' = s + a + v``) are in ``docs/tde.md``.
    """

    tasks: int = 16
    """N, the fixed tasks sampled uniformly over the hidden bounds (Algorithm 1, first loop). 16,
    not 8: with 8 a fit lost one of Nav2D's two hidden directions in about one seed of five; 16
    lifted the probe's r2_v on every seed tried (``docs/tde.md``, "Failed fits")."""
    transitions: int = 2000
    """M, random-policy transitions collected per task."""
    task_sampling: str = "uniform"
    """How the N fixed tasks are drawn over the hidden bounds: ``uniform`` (i.i.d., Algorithm 1 as
    written) or ``stratified`` (not in the paper: a space-filling Latin hypercube, each task still
    uniform; :func:`~nsrl.tde.data.draw_tasks`). ``docs/tde.md``, "Failed fits"."""
    task_switch_prob: float = 0.1
    """Not in the paper. 0: each fixed task is collected on its own (Algorithm 1 as written; an
    agent's ``tde.paper = true`` forces it). Above 0 (default 0.1, the change probability of
    dynamics "high"): the N tasks are collected in one stream that switches to another of them
    with this probability per step (:class:`~nsrl.tde.data.TaskSwitcher`), so the fit sees the
    states of a changing env (just after a change the state still shows the old task), still
    labelled by fixed tasks. ``docs/tde.md`` has the measurements."""
    cyclegan: bool = True
    """``False`` skips Algorithm 1 steps (1)-(2): no CycleGAN, no pairs, no ``L_sim``; the
    auto-encoder is fitted on the real transitions with the other terms unchanged. That is the
    paper's "TE" ablation (task embedding without decomposition, Figure 5; agent ``te-ogd``)."""
    pairs: int | None = None
    """Task pairs ``(i, j)`` given a CycleGAN; ``None`` = ``tasks`` (a full ring)."""
    pairing: str = "ring"
    """``ring``: tasks in a random order, each paired with the next and the last with the first,
    so the pairs connect all tasks and eq. 8 ties every task's ``u`` to every other's through a
    chain, at N CycleGANs (not N(N-1)/2); at most ``tasks`` pairs. ``random``: distinct pairs drawn
    uniformly from all N(N-1)/2 (need not connect the tasks)."""
    gan_steps: int = 1000
    """Optimiser steps of each pair's CycleGAN (one G step and one D step each)."""
    ae_steps: int = 8000
    """Optimiser steps of the auto-encoder: 8000 read the hidden value better than 4000 on every
    Nav2D fit seed (``docs/tde.md``)."""
    batch_size: int = 128
    """Minibatch size of both phases (for the CycleGAN: per task). Compute-bound on a CPU."""
    gan_lr: float = 1e-3
    """Adam learning rate of generators and discriminators; higher than CycleGAN's 2e-4, which was
    too slow for the step budget of ``gan_steps``."""
    gan_beta1: float = 0.5
    """Adam beta1 for the CycleGAN (CycleGAN's: less momentum steadies the adversarial game)."""
    ae_lr: float = 1e-3
    """Adam learning rate of the encoder and decoder."""
    gan_loss: str = "lsgan"
    """``lsgan`` (least squares, Mao et al. 2017; CycleGAN's own choice, steadier) or ``bce``
    (eq. 11's log loss, with the non-saturating generator loss)."""
    lambda_con: float = 10.0
    """Weight of the cycle-consistency loss (eq. 10); 10 as in CycleGAN."""
    gen_keeps_sa: bool = True
    """Generators copy ``(s, a)`` and rewrite ``(r, s')``: the paper's paired transitions are "the
    same transitions but [with] different v" (same state and action, the other task's outcome).
    ``False`` lets them rewrite all of ``tau`` (a plain CycleGAN): where state distributions differ
    between tasks its generators move ``s`` too, and eq. 8 then makes ``u`` drop the state."""
    gen_layers: tuple[int, ...] = (128, 128)
    """Inner layer widths of each generator (a residual MLP starting at the identity)."""
    disc_layers: tuple[int, ...] = (128, 128)
    """Inner layer widths of each discriminator."""
    u_dim: int = 64
    """Size of the time-invariant code ``u``. It must hold what paired transitions share, at least
    ``(s, a)``; a small ``u`` leaves task-independent detail to ``v`` or unreconstructed (Nav2D's
    ``(s, a)`` has 44 dimensions)."""
    v_dim: int | None = None
    """Size of the task embedding ``v``; ``None`` = the number of hidden parameters (the smallest
    code that can hold them, which leaves ``v`` no room for other detail). Some hidden
    parameters need a wider ``v``: Pendulum-v1's mass does, its gravity does not
    (``docs/tde.md``)."""
    ae_layers: tuple[int, ...] = (256, 256)
    """Inner layer widths of the encoder's two trunks and of the decoder."""
    split_encoder: bool = True
    """Separate encoder trunks for ``u`` and ``v`` (not in the paper, which only says ``enc(tau) =
    (u, v)``). With one shared trunk, eq. 8's pull on ``u`` also strips the shared features of what
    differs between paired transitions -- the very task information ``v`` needs."""
    delta_next: bool = True
    """Encode ``s' - s`` instead of ``s'`` (an invertible linear change of ``tau``'s coordinates,
    done inside the model; see :class:`~nsrl.tde.networks.Normalizer`). Where the hidden
    parameter shows in the change of the state rather than in the state, this form exposes it."""
    w_ae: float = 1.0
    """Weight of ``L_ae`` (eq. 9, reconstruction from ``(u, v)``)."""
    w_sim: float = 10.0
    """Weight of ``L_sim`` (eq. 8, paired transitions share ``u``). It is what pushes the task out
    of ``u`` and into ``v``; at 0 ``v`` does not carry the task."""
    w_recon: float = 1.0
    """Weight of ``L_recon`` (eq. 7, reconstruction from ``(u, 0)``); with eq. 9 it keeps ``u``
    informative, so eq. 8 cannot be met by a constant ``u``."""
    w_var: float = 1.0
    """Weight of a variance floor on ``u`` (not in the paper; see
    :func:`~nsrl.tde.losses.variance_floor`). Eq. 8 on ``u`` can be lowered by shrinking ``u``,
    which the decoder undoes at the cost of a worse reconstruction; the floor keeps ``u``'s scale.
    0 = off."""
    var_target: float = 1.0
    """The per-dimension batch standard deviation of ``u`` the floor asks for."""
    w_swap: float = 1.0
    """Weight of the same-task swap loss (not in the paper; see :func:`~nsrl.tde.losses.swap_loss`):
    ``dec(u(tau), v(tau'))`` must rebuild ``tau`` for ``tau'`` another transition of the same fixed
    task, so ``v`` describes the task rather than the transition. 0 = off."""
    sim_on: str = "u"
    """Where eq. 8 is measured: ``u`` (as the paper writes) or ``decoded`` (``dec(u, 0)`` against
    ``dec(u', 0)``, which is scale-free but leaves ``u`` itself free to keep the task)."""
    log_every: int = 50
    """Steps between logged (window-averaged) losses in the report."""
    fits: int = 2
    """Not in the paper. Independent fits (each its own fixed tasks, transitions, CycleGAN pairs and
    auto-encoder; fit 0 is the fit of the seed itself); the fit keeps the one ``select`` ranks first
    on ``check_tasks`` fresh fixed tasks (no true values needed; ``select = "consensus"`` is for
    restarts only). Each costs a whole fit. Two, with 16 tasks and ``v_min_share``, kept a worst
    r2_v of 0.87 (Nav2D) and 0.93 (DroneWind) over 10 fresh fit seeds each (``docs/tde.md``,
    "Failed fits"); an agent's ``tde.paper = true`` forces 1."""
    restarts: int = 1
    """Not in the paper. Auto-encoders trained on the same CycleGAN pairs from fresh
    initialisations; the fit keeps the one ``select`` ranks first (``docs/tde.md``, "Failed fits").
    Each restart costs one auto-encoder phase (about 90 s of a one-fit, 8-task Nav2D fit's 160 s)."""
    select: str = "v_min_share"
    """How the fit picks among ``restarts`` or ``fits``, from fresh fixed tasks of its own (task
    identity only, no true hidden values; :mod:`nsrl.tde.quality`): ``v_linear`` (a task's mean
    transition read linearly from its mean ``v``), ``consensus`` (the restart whose ``v`` the
    others' predict best, linearly; restarts only, 3 or more), ``v_task_share`` (the share of
    ``v``'s spread the task explains) or ``v_min_share`` (that share along ``v``'s weakest leading
    axis: low where ``v`` lost one of the hidden directions; the default, as it ranks fits like the
    probe: Spearman 0.92 over 44 Nav2D models)."""
    check_tasks: int = 40
    """Fresh fixed tasks, 100 random-policy transitions each, on which ``select`` scores the
    restarts (drawn with a seed of their own: not the fit's tasks, not a probe's)."""

    def __post_init__(self) -> None:
        self._check_ints()
        for f in ("gan_lr", "ae_lr"):
            if not float(getattr(self, f)) > 0:
                raise UsageError(f"TDE config {f} must be > 0, got {getattr(self, f)!r}")
        if not 0 <= self.task_switch_prob <= 1:
            raise UsageError(f"TDE config task_switch_prob must be in [0, 1], got {self.task_switch_prob!r}")
        if not 0 <= self.gan_beta1 < 1:
            raise UsageError(f"TDE config gan_beta1 must be in [0, 1), got {self.gan_beta1!r}")
        for f in ("lambda_con", "w_ae", "w_sim", "w_recon", "w_var", "var_target", "w_swap"):
            if not float(getattr(self, f)) >= 0:
                raise UsageError(f"TDE config {f} must be >= 0, got {getattr(self, f)!r}")
        for f, allowed in (("pairing", PAIRINGS), ("gan_loss", GAN_LOSSES), ("sim_on", SIM_ON),
                           ("select", SELECTS), ("task_sampling", TASK_SAMPLINGS)):
            if getattr(self, f) not in allowed:
                choices = "|".join(allowed)
                raise UsageError(f"TDE config {f} must be one of {choices}, got {getattr(self, f)!r}")
        for f in ("gen_layers", "disc_layers", "ae_layers"):
            sizes = tuple(getattr(self, f))
            if not sizes or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in sizes):
                raise UsageError(f"TDE config {f} must be a non-empty list of positive integers, got {sizes}")
            setattr(self, f, sizes)
        if self.select == "consensus" and self.fits > 1:
            raise UsageError(f"TDE config select = 'consensus' ranks restarts, not independent fits"
                             f" (fits = {self.fits}): set fits = 1")
        if self.select == "consensus" and self.restarts < 3:
            raise UsageError(f"TDE config select = 'consensus' needs restarts >= 3, got {self.restarts}")
        if self.check_tasks < 10:
            raise UsageError(f"TDE config check_tasks must be at least 10 (5 folds of 2), got"
                             f" {self.check_tasks}")
        ring = self.tasks if self.tasks > 2 else 1
        max_pairs = ring if self.pairing == "ring" else self.tasks * (self.tasks - 1) // 2
        if self.pairs is not None and self.pairs > max_pairs:
            raise UsageError(f"{self.pairs} {self.pairing} pairs of {self.tasks} tasks: at most {max_pairs}")

    def _check_ints(self) -> None:
        for f in ("tasks", "transitions", "gan_steps", "ae_steps", "batch_size", "u_dim", "log_every",
                  "restarts", "check_tasks", "fits"):
            value = getattr(self, f)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"TDE config {f} must be a positive integer, got {value!r}")
        if self.tasks < 2:
            raise UsageError(f"TDE needs at least 2 tasks to pair, got tasks={self.tasks}")
        if self.transitions < 2:
            raise UsageError(f"TDE needs at least 2 transitions per task, got {self.transitions}")
        for f in ("pairs", "v_dim"):
            value = getattr(self, f)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise UsageError(f"TDE config {f} must be a positive integer or None, got {value!r}")
        for f in ("cyclegan", "gen_keeps_sa", "split_encoder", "delta_next"):
            if not isinstance(getattr(self, f), bool):
                raise UsageError(f"TDE config {f} must be true or false, got {getattr(self, f)!r}")

    #: Keys added after runs were made, with the value such a run was made with (a run folder's
    #: saved ``[tde.fit]`` without them resumes as it began; ``experiments.config.fill_added_keys``).
    ADDED_KEYS: ClassVar[dict[str, Any]] = {"task_sampling": "uniform", "restarts": 1, "select": "v_linear",
                                            "check_tasks": 40, "fits": 1}

    #: Keys of earlier versions, read as their new names (config files and run folders stay loadable).
    RENAMED_KEYS: ClassVar[dict[str, str]] = {
        "gen_hidden": "gen_layers", "disc_hidden": "disc_layers", "ae_hidden": "ae_layers",
    }

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def ae_weights(self) -> AEWeights:
        w_sim = self.w_sim if self.cyclegan else 0.0
        return AEWeights(w_ae=self.w_ae, w_sim=w_sim, w_recon=self.w_recon, w_var=self.w_var,
                         var_target=self.var_target, sim_on=self.sim_on, w_swap=self.w_swap)


def config_dict(cfg: TDEConfig) -> dict[str, Any]:
    """The config as plain types (lists, not tuples), for files and JSON."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()}


def config_from_dict(values: dict[str, Any]) -> TDEConfig:
    """A :class:`TDEConfig` from a dict (unknown keys are a UsageError)."""
    values = {TDEConfig.RENAMED_KEYS.get(k, k): v for k, v in values.items()}
    unknown = sorted(set(values) - set(TDEConfig.field_names()))
    if unknown:
        known = ", ".join(TDEConfig.field_names())
        raise UsageError(f"unknown TDE config key {unknown[0]!r}; known: {known}")
    clean = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return TDEConfig(**clean)

