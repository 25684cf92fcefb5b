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

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, TextIO

import numpy as np
import torch

from nsrl.errors import UsageError
from nsrl.optim.flat import FlatAdam
from nsrl.tde.data import EnvSource, TaskData, as_nonstationary, collect_task_data
from nsrl.tde.losses import (
    GAN_LOSSES,
    SIM_ON,
    AEWeights,
    autoencoder_losses,
    cycle_loss,
    gan_d_loss,
    gan_g_loss,
)
from nsrl.tde.networks import Discriminator, Generator, TDEModel
from nsrl.tde.quality import fit_quality

PAIRINGS = ("ring", "random")


@dataclass
class TDEConfig:
    """Settings of :func:`fit_tde`.

    The paper's appendix of hyperparameters is not available: every default below is our choice,
    with its reason. Those marked "not in the paper" are additions, each off with a weight of 0 or
    a flag. The measurements behind the defaults (fits of ``nsrl/Nav2D-v0`` and of a toy env
    ``s' = s + a + v``) are in ``docs/tde.md``.
    """

    tasks: int = 8
    """N, the fixed tasks sampled uniformly over the hidden bounds (Algorithm 1, first loop)."""
    transitions: int = 2000
    """M, random-policy transitions collected per task."""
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
        for f, allowed in (("pairing", PAIRINGS), ("gan_loss", GAN_LOSSES), ("sim_on", SIM_ON)):
            if getattr(self, f) not in allowed:
                choices = "|".join(allowed)
                raise UsageError(f"TDE config {f} must be one of {choices}, got {getattr(self, f)!r}")
        for f in ("gen_layers", "disc_layers", "ae_layers"):
            sizes = tuple(getattr(self, f))
            if not sizes or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in sizes):
                raise UsageError(f"TDE config {f} must be a non-empty list of positive integers, got {sizes}")
            setattr(self, f, sizes)
        ring = self.tasks if self.tasks > 2 else 1
        max_pairs = ring if self.pairing == "ring" else self.tasks * (self.tasks - 1) // 2
        if self.pairs is not None and self.pairs > max_pairs:
            raise UsageError(f"{self.pairs} {self.pairing} pairs of {self.tasks} tasks: at most {max_pairs}")

    def _check_ints(self) -> None:
        for f in ("tasks", "transitions", "gan_steps", "ae_steps", "batch_size", "u_dim", "log_every"):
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


def choose_pairs(n_tasks: int, cfg: TDEConfig, rng: np.random.Generator) -> list[tuple[int, int]]:
    """The task pairs that get a CycleGAN (see ``TDEConfig.pairing``)."""
    if cfg.pairing == "ring":
        order = [int(i) for i in rng.permutation(n_tasks)]
        ring = [(order[k], order[(k + 1) % n_tasks]) for k in range(n_tasks if n_tasks > 2 else 1)]
        return ring[: cfg.pairs or len(ring)]
    everything = [(i, j) for i in range(n_tasks) for j in range(i + 1, n_tasks)]
    chosen = rng.choice(len(everything), size=cfg.pairs or n_tasks, replace=False)
    return [everything[int(k)] for k in chosen]


# -- progress ------------------------------------------------------------------------------------
class PhaseProgress:
    """One rich progress bar per phase on a terminal; about ten plain lines per phase otherwise."""

    def __init__(self, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self._rich: Any = None
        if enabled and self.stream.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._rich = Progress(
                TextColumn("[bold]{task.description:<18}"), BarColumn(), MofNCompleteColumn(),
                TimeElapsedColumn(), TextColumn("{task.fields[info]}"), console=Console(file=self.stream),
            )

    @contextmanager
    def phase(self, name: str, total: int) -> Iterator[Any]:
        """Yields ``advance(n=1, info="")``."""
        if self._rich is not None:
            self._rich.start()
            task = self._rich.add_task(name, total=total, info="")

            def advance(n: int = 1, info: str = "") -> None:
                self._rich.update(task, advance=n, info=info)

            try:
                yield advance
            finally:
                self._rich.stop()
            return
        done, every, t0 = [0], max(total // 10, 1), time.perf_counter()

        def advance_plain(n: int = 1, info: str = "") -> None:
            done[0] += n
            if self.enabled and (done[0] % every < n or done[0] == total):
                print(f"tde {name}: {done[0]}/{total} ({time.perf_counter() - t0:.0f}s) {info}".rstrip(),
                      file=self.stream, flush=True)

        yield advance_plain


class _LossLog:
    """Window averages of named losses, appended to ``report['losses'][prefix/name]`` every few steps.

    ``tags`` (e.g. ``{"pair": 3}``) are appended alongside each window's averages.
    """

    def __init__(self, losses: dict[str, list[float]], prefix: str, every: int,
                 tags: dict[str, float] | None = None) -> None:
        self.losses, self.prefix, self.every, self.tags = losses, prefix, every, tags or {}
        self._sums: dict[str, float] = {}
        self._n = 0

    def add(self, values: dict[str, float]) -> dict[str, float] | None:
        """Add one step's values; returns the window's averages when a window closes."""
        for k, v in values.items():
            self._sums[k] = self._sums.get(k, 0.0) + v
        self._n += 1
        if self._n < self.every:
            return None
        return self.flush()

    def flush(self) -> dict[str, float] | None:
        """Log the open window's averages now (at the end of a phase); ``None`` if it is empty."""
        if not self._n:
            return None
        means = {k: s / self._n for k, s in self._sums.items()}
        for k, v in {**means, **self.tags}.items():
            self.losses.setdefault(f"{self.prefix}/{k}", []).append(float(v))
        self._sums, self._n = {}, 0
        return means


def _fmt(means: dict[str, float] | None) -> str:
    return "" if not means else " ".join(f"{k} {v:.3f}" for k, v in means.items())


# -- phase 2: CycleGAN ---------------------------------------------------------------------------
def train_cyclegan(
    x_i: torch.Tensor, x_j: torch.Tensor, keep: int, cfg: TDEConfig, rng: np.random.Generator,
    log: _LossLog, advance: Any,
) -> tuple[Generator, Generator]:
    """Algorithm 1 step (1) for one pair: fresh ``G_ij, G_ji, D_i, D_j`` (normalised transitions)."""
    dim = x_i.shape[1]
    g_ij, g_ji = Generator(dim, keep, cfg.gen_layers), Generator(dim, keep, cfg.gen_layers)
    d_i, d_j = Discriminator(dim, cfg.disc_layers), Discriminator(dim, cfg.disc_layers)
    betas = (cfg.gan_beta1, 0.999)
    opt_g = FlatAdam([*g_ij.parameters(), *g_ji.parameters()], lr=cfg.gan_lr, betas=betas)
    opt_d = FlatAdam([*d_i.parameters(), *d_j.parameters()], lr=cfg.gan_lr, betas=betas)
    n_i, n_j, b = x_i.shape[0], x_j.shape[0], cfg.batch_size
    for _ in range(cfg.gan_steps):
        bi = x_i[torch.from_numpy(rng.integers(0, n_i, size=b))]
        bj = x_j[torch.from_numpy(rng.integers(0, n_j, size=b))]
        # generators: fool both discriminators, and map back to where they came from (eq. 10, 11)
        fake_j, fake_i = g_ij(bi), g_ji(bj)
        adv = gan_g_loss(d_j, fake_j, cfg.gan_loss) + gan_g_loss(d_i, fake_i, cfg.gan_loss)
        con = cycle_loss(g_ij, g_ji, bi, bj)
        opt_g.zero_grad()
        (adv + cfg.lambda_con * con).backward()
        opt_g.step()
        # discriminators: real transitions of their task against the generated ones (eq. 11); the
        # fakes are those of this step's generator update, made before it (detached in the loss)
        d_loss = gan_d_loss(d_j, bj, fake_j, cfg.gan_loss) + gan_d_loss(d_i, bi, fake_i, cfg.gan_loss)
        opt_d.zero_grad()
        d_loss.backward()
        opt_d.step()
        means = log.add({"g_adv": float(adv.detach()), "cycle": float(con.detach()),
                         "d": float(d_loss.detach())})
        advance(1, _fmt(means) if means else "")
    log.flush()
    return g_ij, g_ji


@torch.no_grad()
def _map_all(g: Generator, x_NT: torch.Tensor, chunk: int = 8192) -> torch.Tensor:
    return torch.cat([g(x_NT[k : k + chunk]) for k in range(0, x_NT.shape[0], chunk)])


# -- phase 3: auto-encoder -----------------------------------------------------------------------
@dataclass
class PairedBuffer:
    """Algorithm 1's buffer D of normalised pairs ``(tau, G(tau))``, with each real row's task.

    ``tasks_NMT`` holds every task's real (normalised) transitions, from which the swap loss draws
    another transition of the same task.
    """

    x_NT: torch.Tensor
    paired_NT: torch.Tensor
    task_N: torch.Tensor
    tasks_NMT: torch.Tensor

    def sample(self, b: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        idx = torch.from_numpy(rng.integers(0, self.x_NT.shape[0], size=b))
        other = torch.from_numpy(rng.integers(0, self.tasks_NMT.shape[1], size=b))
        return self.x_NT[idx], self.paired_NT[idx], self.tasks_NMT[self.task_N[idx], other]


def train_autoencoder(
    model: TDEModel, buffer: PairedBuffer, cfg: TDEConfig, rng: np.random.Generator, log: _LossLog,
    advance: Any,
) -> None:
    """Algorithm 1 step (3): enc/dec on (normalised) pairs ``(tau, G(tau))``."""
    weights = cfg.ae_weights()
    opt = FlatAdam([*model.encoder.parameters(), *model.decoder.parameters()], lr=cfg.ae_lr)
    for _ in range(cfg.ae_steps):
        x_BT, paired_BT, same_BT = buffer.sample(cfg.batch_size, rng)
        total, terms = autoencoder_losses(model.encoder, model.decoder, x_BT, paired_BT, weights, same_BT)
        opt.zero_grad()
        total.backward()
        opt.step()
        means = log.add({"total": float(total.detach()), **terms})
        advance(1, _fmt(means) if means else "")
    log.flush()


# -- the whole of Algorithm 1 --------------------------------------------------------------------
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
    bars = PhaseProgress(stream, enabled=progress)
    seconds: dict[str, float] = {}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        rng = np.random.default_rng([int(seed), 0xF17])
        t0 = time.perf_counter()
        if data is None:
            ns = as_nonstationary(env)
            with bars.phase("collect", cfg.tasks) as advance:
                data = collect_task_data(ns, cfg.tasks, cfg.transitions, seed, on_task=lambda i: advance(1),
                                         switch_prob=cfg.task_switch_prob)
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
    bars = PhaseProgress(stream, enabled=progress)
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


def paired_transitions(
    x_NMT: torch.Tensor, pairs: list[tuple[int, int]], keep: int, cfg: TDEConfig, rng: np.random.Generator,
    losses: dict[str, list[float]], bars: PhaseProgress,
) -> PairedBuffer:
    """Algorithm 1 steps (1)-(2) for every pair: train its CycleGAN, then pair each transition of
    task i with ``G_ij(tau)`` and each of task j with ``G_ji(tau)`` (normalised transitions)."""
    real, paired, task = [], [], []
    m = x_NMT.shape[1]
    with bars.phase("cyclegan", len(pairs) * cfg.gan_steps) as advance:
        for k, (i, j) in enumerate(pairs):
            log = _LossLog(losses, "gan", cfg.log_every, tags={"pair": k})
            g_ij, g_ji = train_cyclegan(x_NMT[i], x_NMT[j], keep, cfg, rng, log, advance)
            real += [x_NMT[i], x_NMT[j]]
            paired += [_map_all(g_ij, x_NMT[i]), _map_all(g_ji, x_NMT[j])]
            task += [torch.full((m,), i), torch.full((m,), j)]
    return PairedBuffer(torch.cat(real), torch.cat(paired), torch.cat(task), x_NMT)


def unpaired_transitions(x_NMT: torch.Tensor) -> PairedBuffer:
    """The buffer without CycleGAN (``cyclegan=False``): every real transition, paired with itself."""
    n, m, _ = x_NMT.shape
    x_NT = x_NMT.reshape(n * m, -1)
    return PairedBuffer(x_NT, x_NT, torch.arange(n).repeat_interleave(m), x_NMT)


def new_model(data: TaskData, cfg: TDEConfig) -> TDEModel:
    """An untrained :class:`TDEModel` for ``data``, its normaliser fitted to all of ``data``."""
    v_dim = cfg.v_dim or data.tasks_NH.shape[1]
    model = TDEModel(data.obs_dim, data.act_dim, cfg.u_dim, v_dim, cfg.ae_layers, data.discrete,
                     data.hidden_names, delta_next=cfg.delta_next, split_encoder=cfg.split_encoder)
    model.normalizer.fit(data.tau_NMT.reshape(-1, data.tau_NMT.shape[-1]))
    return model


def _train_on_data(
    model: TDEModel, data: TaskData, cfg: TDEConfig, rng: np.random.Generator, bars: PhaseProgress,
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
    with bars.phase("autoencoder", cfg.ae_steps) as advance:
        train_autoencoder(model, buffer, cfg, rng, _LossLog(losses, "ae", cfg.log_every), advance)
    model.eval()
    seconds["autoencoder"] = time.perf_counter() - t0
    model.v_noise_std = within_task_std(model, x_NMT)
    return pairs


def _fit_on_data(
    data: TaskData, cfg: TDEConfig, seed: int, rng: np.random.Generator, bars: PhaseProgress,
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


@torch.no_grad()
def within_task_std(model: TDEModel, x_NMT: torch.Tensor) -> list[float]:
    """The pooled within-task standard deviation of ``v`` per dimension over the fit's own tasks
    (normalised transitions ``x_NMT``): how much one transition's ``v`` scatters around its task's."""
    n, m, _ = x_NMT.shape
    _, v = model.encoder(x_NMT.reshape(n * m, -1))
    v_NMV = v.reshape(n, m, -1).to(torch.float64)
    return v_NMV.var(dim=1).mean(dim=0).sqrt().tolist()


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

