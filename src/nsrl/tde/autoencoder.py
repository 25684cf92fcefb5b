"""Algorithm 1, step 3: the auto-encoder that splits a transition into ``u`` and ``v``."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from nsrl.optim.flat import FlatAdam
from nsrl.tde.config import TDEConfig
from nsrl.tde.cyclegan import PairedBuffer
from nsrl.tde.loss_log import LossLog, fmt_means
from nsrl.tde.losses import (
    autoencoder_losses,
)
from nsrl.tde.networks import TDEModel


def train_autoencoder(
    model: TDEModel, buffer: PairedBuffer, cfg: TDEConfig, rng: np.random.Generator, log: LossLog,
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
        advance(1, fmt_means(means) if means else "")
    log.flush()


# -- the whole of Algorithm 1 --------------------------------------------------------------------
@torch.no_grad()
def within_task_std(model: TDEModel, x_NMT: torch.Tensor) -> list[float]:
    """The pooled within-task standard deviation of ``v`` per dimension over the fit's own tasks
    (normalised transitions ``x_NMT``): how much one transition's ``v`` scatters around its task's."""
    n, m, _ = x_NMT.shape
    _, v = model.encoder(x_NMT.reshape(n * m, -1))
    v_NMV = v.reshape(n, m, -1).to(torch.float64)
    return v_NMV.var(dim=1).mean(dim=0).sqrt().tolist()


