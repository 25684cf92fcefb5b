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
from nsrl.tde.networks import Discriminator, Generator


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
def train_cyclegan(
    x_i: torch.Tensor, x_j: torch.Tensor, keep: int, cfg: TDEConfig, rng: np.random.Generator,
    log: LossLog, advance: Any,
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
        advance(1, fmt_means(means) if means else "")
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


def paired_transitions(
    x_NMT: torch.Tensor, pairs: list[tuple[int, int]], keep: int, cfg: TDEConfig, rng: np.random.Generator,
    losses: dict[str, list[float]], bars: Display,
) -> PairedBuffer:
    """Algorithm 1 steps (1)-(2) for every pair: train its CycleGAN, then pair each transition of
    task i with ``G_ij(tau)`` and each of task j with ``G_ji(tau)`` (normalised transitions)."""
    real, paired, task = [], [], []
    m = x_NMT.shape[1]
    with bars.task("tde cyclegan", len(pairs) * cfg.gan_steps, lines=10) as bar:
        for k, (i, j) in enumerate(pairs):
            log = LossLog(losses, "gan", cfg.log_every, tags={"pair": k})
            g_ij, g_ji = train_cyclegan(x_NMT[i], x_NMT[j], keep, cfg, rng, log, bar.advance)
            real += [x_NMT[i], x_NMT[j]]
            paired += [_map_all(g_ij, x_NMT[i]), _map_all(g_ji, x_NMT[j])]
            task += [torch.full((m,), i), torch.full((m,), j)]
    return PairedBuffer(torch.cat(real), torch.cat(paired), torch.cat(task), x_NMT)


def unpaired_transitions(x_NMT: torch.Tensor) -> PairedBuffer:
    """The buffer without CycleGAN (``cyclegan=False``): every real transition, paired with itself."""
    n, m, _ = x_NMT.shape
    x_NT = x_NMT.reshape(n * m, -1)
    return PairedBuffer(x_NT, x_NT, torch.arange(n).repeat_interleave(m), x_NMT)


