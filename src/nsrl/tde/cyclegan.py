"""Algorithm 1, steps 1-2: a CycleGAN per chosen pair of fixed tasks, and the paired transitions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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
    pairs_x: list[tuple[torch.Tensor, torch.Tensor]], keep: int, cfg: TDEConfig, rng: np.random.Generator,
    logs: list[LossLog], advance: Any,
) -> list[tuple[Generator, Generator]]:
    """Algorithm 1 step (1) for K pairs, side by side: fresh ``G_ij, G_ji, D_i, D_j`` per pair
    (normalised transitions ``(M, T)`` of tasks i and j; every task has the same M), trained
    together as stacked networks (:class:`~nsrl.tde.networks.StackedMLP`).

    The pairs do not interact: at one thread each pair's networks, losses and minibatches are,
    bit for bit, those of training the pairs one after another (each pair's networks drawn from
    torch's generator and its minibatches from ``rng`` in the order one pair at a time would draw
    them; ``tests/test_tde.py``). Pair k's window-averaged losses go to ``logs[k]``. On the 2-core
    AMD host the 16 pairs of a fit take about a third of the time they took one at a time
    (``docs/tde.md``, "Speed").
    """
    n_pairs, (m, dim), b, steps = len(pairs_x), pairs_x[0][0].shape, cfg.batch_size, cfg.gan_steps
    nets = [(Generator(dim, keep, cfg.gen_layers), Generator(dim, keep, cfg.gen_layers),
             Discriminator(dim, cfg.disc_layers), Discriminator(dim, cfg.disc_layers)) for _ in pairs_x]
    idx_i, idx_j = np.empty((2, n_pairs, steps, b), dtype=np.int64)
    for k in range(n_pairs):
        for t in range(steps):
            idx_i[k, t] = rng.integers(0, m, size=b)
            idx_j[k, t] = rng.integers(0, m, size=b)
    x_i, x_j = torch.stack([x for x, _ in pairs_x]), torch.stack([y for _, y in pairs_x])
    g_ij, g_ji = StackedGenerator([n[0] for n in nets]), StackedGenerator([n[1] for n in nets])
    d_i, d_j = StackedDiscriminator([n[2] for n in nets]), StackedDiscriminator([n[3] for n in nets])
    betas = (cfg.gan_beta1, 0.999)
    opt_g = FlatAdam([*g_ij.parameters(), *g_ji.parameters()], lr=cfg.gan_lr, betas=betas)
    opt_d = FlatAdam([*d_i.parameters(), *d_j.parameters()], lr=cfg.gan_lr, betas=betas)
    d_params = [*d_i.parameters(), *d_j.parameters()]
    rows = torch.arange(n_pairs).unsqueeze(1)
    idx_i_t, idx_j_t = torch.from_numpy(idx_i), torch.from_numpy(idx_j)
    shown = LossLog({}, "gan", cfg.log_every)  # the pairs' mean, for the progress line only
    values_T3K = []
    for t in range(steps):
        bi, bj = x_i[rows, idx_i_t[:, t]], x_j[rows, idx_j_t[:, t]]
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
        means = shown.add(dict(zip(("g_adv", "cycle", "d"), values_3K.mean(1).tolist(), strict=True)))
        advance(n_pairs, fmt_means(means) if means else "")
    per_pair = torch.stack(values_T3K).permute(2, 0, 1).tolist()  # (K, T, 3)
    for log, values in zip(logs, per_pair, strict=True):
        for adv_v, con_v, d_v in values:
            log.add({"g_adv": adv_v, "cycle": con_v, "d": d_v})
        log.flush()
    gens = [(n[0], n[1]) for n in nets]
    g_ij.copy_to([g for g, _ in gens])
    g_ji.copy_to([g for _, g in gens])
    return gens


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
        gens = train_cyclegans([(x_NMT[i], x_NMT[j]) for i, j in pairs], keep, cfg, rng, logs, bar.advance)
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


