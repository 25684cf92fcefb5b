"""Algorithm 1, steps 1-2: a CycleGAN per chosen pair of fixed tasks, and the paired transitions."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from nsrl.optim.flat import FlatAdam
from nsrl.progress import Display
from nsrl.tde.config import TDEConfig
from nsrl.tde.loss_log import LossLog, fmt_means
from nsrl.tde.losses import (
    cycle_loss,
    gan_d_loss,
    gan_g_loss,
)
from nsrl.tde.networks import Discriminator, Generator, StackedDiscriminator, StackedGenerator


def choose_pairs(n_tasks: int, cfg: TDEConfig, rng: np.random.Generator) -> list[tuple[int, int]]:
    """The task pairs that get a CycleGAN (see ``TDEConfig.pairing``)."""
    if cfg.pairing == "ring":
        order = [int(i) for i in rng.permutation(n_tasks)]
        ring = [(order[k], order[(k + 1) % n_tasks]) for k in range(n_tasks if n_tasks > 2 else 1)]
        return ring[: cfg.pairs or len(ring)]
    everything = [(i, j) for i in range(n_tasks) for j in range(i + 1, n_tasks)]
    chosen = rng.choice(len(everything), size=cfg.pairs or n_tasks, replace=False)
    return [everything[int(k)] for k in chosen]


def train_cyclegans(
    x_NMT: torch.Tensor, pairs: list[tuple[int, int]], keep: int, cfg: TDEConfig, rng: np.random.Generator,
    logs: list[LossLog], advance: Callable[[int, str], None],
) -> list[tuple[Generator, Generator]]:
    """Algorithm 1 step (1) for every pair ``(i, j)`` of tasks of ``x_NMT`` (normalised
    transitions), side by side: fresh ``G_ij, G_ji, D_i, D_j`` per pair, trained together as
    stacked networks (:class:`~nsrl.tde.networks.StackedMLP`).

    The pairs do not interact, and the result is that of :func:`train_pair` on each pair one after
    another: each pair's networks are drawn from torch's generator and its minibatches from
    ``rng`` in the order one pair at a time draws them (``tests/test_tde.py``), and the products
    are the one-pair products, batched (bit for bit on the AMD host at the shipped configs'
    shapes: :class:`~nsrl.tde.networks.StackedMLP`). Pair k's window-averaged losses go to
    ``logs[k]``. On the 2-core AMD host a fit's 16 pairs train 1.67x faster than one at a time
    (``benchmarks/cyclegan_pairs.py``; ``docs/tde.md``, "Speed").
    """
    k_pairs, m, b, steps = len(pairs), x_NMT.shape[1], cfg.batch_size, cfg.gan_steps
    dim = x_NMT.shape[2]
    nets = [(Generator(dim, keep, cfg.gen_layers), Generator(dim, keep, cfg.gen_layers),
             Discriminator(dim, cfg.disc_layers), Discriminator(dim, cfg.disc_layers)) for _ in pairs]
    gens_ij, gens_ji, discs_i, discs_j = (list(n) for n in zip(*nets, strict=True))
    idx_i, idx_j = np.empty((2, k_pairs, steps, b), dtype=np.int32)  # the draws as one pair at a time
    for k in range(k_pairs):
        for t in range(steps):
            idx_i[k, t] = rng.integers(0, m, size=b)
            idx_j[k, t] = rng.integers(0, m, size=b)
    task_i = torch.tensor([i for i, _ in pairs]).unsqueeze(1)
    task_j = torch.tensor([j for _, j in pairs]).unsqueeze(1)
    g_ij, g_ji = StackedGenerator(gens_ij), StackedGenerator(gens_ji)
    d_i, d_j = StackedDiscriminator(discs_i), StackedDiscriminator(discs_j)
    betas = (cfg.gan_beta1, 0.999)
    opt_g = FlatAdam([*g_ij.parameters(), *g_ji.parameters()], lr=cfg.gan_lr, betas=betas)
    opt_d = FlatAdam([*d_i.parameters(), *d_j.parameters()], lr=cfg.gan_lr, betas=betas)
    d_params = [*d_i.parameters(), *d_j.parameters()]
    idx_i_t, idx_j_t = torch.from_numpy(idx_i), torch.from_numpy(idx_j)
    shown = LossLog({}, "gan", cfg.log_every)  # the pairs' mean, for the progress line only
    values_T3K: list[torch.Tensor] = []
    for t in range(steps):
        bi, bj = x_NMT[task_i, idx_i_t[:, t].long()], x_NMT[task_j, idx_j_t[:, t].long()]  # (K, b, T)
        # generators: fool both discriminators, and map back to where they came from (eq. 10, 11);
        # the discriminators' gradients from this loss would be zeroed before their own step
        fake_j, fake_i = g_ij(bi), g_ji(bj)
        for p in d_params:
            p.requires_grad_(False)
        adv = gan_g_loss(d_j, fake_j, cfg.gan_loss) + gan_g_loss(d_i, fake_i, cfg.gan_loss)
        con = cycle_loss(g_ij, g_ji, bi, bj)
        opt_g.zero_grad()
        (adv + cfg.lambda_con * con).sum().backward()
        opt_g.step()
        for p in d_params:
            p.requires_grad_(True)
        # discriminators: real transitions of their task against the generated ones (eq. 11); the
        # fakes are those of this step's generator update, made before it (detached in the loss)
        d_loss = gan_d_loss(d_j, bj, fake_j, cfg.gan_loss) + gan_d_loss(d_i, bi, fake_i, cfg.gan_loss)
        opt_d.zero_grad()
        d_loss.sum().backward()
        opt_d.step()
        values_3K = torch.stack([adv.detach(), con.detach(), d_loss.detach()])
        values_T3K.append(values_3K)
        means = shown.add(dict(zip(LOSS_NAMES, values_3K.mean(1).tolist(), strict=True)))
        advance(k_pairs, fmt_means(means) if means else "")
    per_pair = torch.stack(values_T3K).permute(2, 0, 1).tolist()  # (K, T, 3)
    for log, values in zip(logs, per_pair, strict=True):
        log_steps(log, values)
    g_ij.copy_to(gens_ij)
    g_ji.copy_to(gens_ji)
    return list(zip(gens_ij, gens_ji, strict=True))


#: The CycleGAN's logged losses per step: the generators' adversarial loss, the cycle loss, the
#: discriminators' loss.
LOSS_NAMES = ("g_adv", "cycle", "d")


def log_steps(log: LossLog, step_losses: Sequence[Sequence[float]]) -> None:
    """One pair's losses, step after step (:data:`LOSS_NAMES`), into its window averages."""
    for values in step_losses:
        log.add(dict(zip(LOSS_NAMES, values, strict=True)))
    log.flush()


def train_pair(
    x_i: torch.Tensor, x_j: torch.Tensor, keep: int, cfg: TDEConfig, rng: np.random.Generator,
    log: LossLog | None = None,
) -> tuple[Generator, Generator, list[tuple[float, float, float]]]:
    """Algorithm 1 step (1) for one pair, written plainly (``nn.Linear`` networks, one pair, every
    gradient): the reference :func:`train_cyclegans` is checked against, and the baseline of
    ``benchmarks/cyclegan_pairs.py``. Returns the generators and each step's losses (:data:`LOSS_NAMES`),
    also written into ``log``'s window averages when given."""
    dim = x_i.shape[1]
    g_ij, g_ji = Generator(dim, keep, cfg.gen_layers), Generator(dim, keep, cfg.gen_layers)
    d_i, d_j = Discriminator(dim, cfg.disc_layers), Discriminator(dim, cfg.disc_layers)
    betas = (cfg.gan_beta1, 0.999)
    opt_g = FlatAdam([*g_ij.parameters(), *g_ji.parameters()], lr=cfg.gan_lr, betas=betas)
    opt_d = FlatAdam([*d_i.parameters(), *d_j.parameters()], lr=cfg.gan_lr, betas=betas)
    losses = []
    for _ in range(cfg.gan_steps):
        bi = x_i[torch.from_numpy(rng.integers(0, x_i.shape[0], size=cfg.batch_size))]
        bj = x_j[torch.from_numpy(rng.integers(0, x_j.shape[0], size=cfg.batch_size))]
        fake_j, fake_i = g_ij(bi), g_ji(bj)
        adv = gan_g_loss(d_j, fake_j, cfg.gan_loss) + gan_g_loss(d_i, fake_i, cfg.gan_loss)
        con = cycle_loss(g_ij, g_ji, bi, bj)
        opt_g.zero_grad()
        (adv + cfg.lambda_con * con).backward()
        opt_g.step()
        d_loss = gan_d_loss(d_j, bj, fake_j, cfg.gan_loss) + gan_d_loss(d_i, bi, fake_i, cfg.gan_loss)
        opt_d.zero_grad()
        d_loss.backward()
        opt_d.step()
        losses.append((float(adv.detach()), float(con.detach()), float(d_loss.detach())))
    if log is not None:
        log_steps(log, losses)
    return g_ij, g_ji, losses


def train_pairs(
    x_NMT: torch.Tensor, pairs: list[tuple[int, int]], keep: int, cfg: TDEConfig, rng: np.random.Generator,
    losses: dict[str, list[float]] | None = None,
) -> list[tuple[Generator, Generator, list[tuple[float, float, float]]]]:
    """:func:`train_pair` on each pair, one after another: the plain counterpart of
    :func:`train_cyclegans` (the same arguments; pair k's window averages, tagged ``pair`` k, go
    to ``losses`` when given)."""
    return [train_pair(x_NMT[i], x_NMT[j], keep, cfg, rng,
                       None if losses is None else LossLog(losses, "gan", cfg.log_every, tags={"pair": k}))
            for k, (i, j) in enumerate(pairs)]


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


def paired_transitions(
    x_NMT: torch.Tensor, pairs: list[tuple[int, int]], keep: int, cfg: TDEConfig, rng: np.random.Generator,
    losses: dict[str, list[float]], bars: Display,
) -> PairedBuffer:
    """Algorithm 1 steps (1)-(2) for every pair: train its CycleGAN, then pair each transition of
    task i with ``G_ij(tau)`` and each of task j with ``G_ji(tau)`` (normalised transitions)."""
    real, paired, task = [], [], []
    m = x_NMT.shape[1]
    logs = [LossLog(losses, "gan", cfg.log_every, tags={"pair": k}) for k in range(len(pairs))]
    with bars.task("tde cyclegan", len(pairs) * cfg.gan_steps, lines=10) as bar:
        gens = train_cyclegans(x_NMT, pairs, keep, cfg, rng, logs, bar.advance)
    for (i, j), (g_ij, g_ji) in zip(pairs, gens, strict=True):
        real += [x_NMT[i], x_NMT[j]]
        paired += [_map_all(g_ij, x_NMT[i]), _map_all(g_ji, x_NMT[j])]
        task += [torch.full((m,), i), torch.full((m,), j)]
    return PairedBuffer(torch.cat(real), torch.cat(paired), torch.cat(task), x_NMT)


def unpaired_transitions(x_NMT: torch.Tensor) -> PairedBuffer:
    """The buffer without CycleGAN (``cyclegan=False``): every real transition, paired with itself."""
    n, m, _ = x_NMT.shape
    x_NT = x_NMT.reshape(n * m, -1)
    return PairedBuffer(x_NT, x_NT, torch.arange(n).repeat_interleave(m), x_NMT)


