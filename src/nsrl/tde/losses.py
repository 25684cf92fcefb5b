"""TDE's losses (paper, eq. 7-11), each a small function of tensors and networks.

Conventions. All inputs are *normalised* transitions. The paper's ``||x - y||_2`` (eq. 7-9) is
the per-sample Euclidean norm averaged over the batch; we divide it by ``sqrt(D)`` (a per-sample
RMS) so that loss weights do not depend on the size of ``tau`` or of ``u``. It is the norm, not
its square, as the paper writes (its gradient does not vanish as two codes meet, so eq. 8 pulls
paired codes all the way together). Eq. 10's L1 is the mean absolute error over all elements
(as in CycleGAN's implementation, where ``lambda_con = 10`` is the usual weight).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from nsrl.tde.networks import Decoder, Encoder

EPS = 1e-8  # inside the square root: keeps the norm's gradient finite where x == y

GAN_LOSSES = ("lsgan", "bce")
SIM_ON = ("u", "decoded")


def rms_norm(x_BD: torch.Tensor, y_BD: torch.Tensor) -> torch.Tensor:
    """``mean_b ||x_b - y_b||_2 / sqrt(D)``: the paper's ``||.||_2`` (eq. 7-9), size-independent."""
    return (x_BD - y_BD).pow(2).mean(dim=-1).add(EPS).sqrt().mean()


# -- CycleGAN (eq. 10, 11) ------------------------------------------------------------------------
def cycle_loss(g_ij: nn.Module, g_ji: nn.Module, x_i: torch.Tensor, x_j: torch.Tensor) -> torch.Tensor:
    """Eq. 10: ``E_i |G_ji(G_ij(x)) - x|_1 + E_j |G_ij(G_ji(y)) - y|_1`` (element-mean L1).

    The CycleGAN's losses reduce over a batch's own axes only (eq. 10 over the last two, of
    transitions ``(B, T)``; eq. 11 over the last, of scores ``(B,)``), so stacked networks on
    ``(K, B, T)`` get one loss per pair ``(K,)``; on one batch they are bit for bit ``F.l1_loss``,
    a plain mean and BCE's own reduction (``tests/test_tde.py``)."""
    return _l1(g_ji(g_ij(x_i)), x_i) + _l1(g_ij(g_ji(x_j)), x_j)


def _l1(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return (x - y).abs().mean(dim=(-2, -1))


def gan_d_loss(
    d: nn.Module, real_BT: torch.Tensor, fake_BT: torch.Tensor, kind: str = "lsgan"
) -> torch.Tensor:
    """Eq. 11, the discriminator's side (minimised): real transitions high, generated ones low.

    ``bce``: ``-log D(y) - log(1 - D(G(x)))`` with ``D = sigmoid(score)`` -- eq. 11 itself.
    ``lsgan`` (Mao et al. 2017, CycleGAN's choice): ``((D(y) - 1)^2 + D(G(x))^2) / 2``; it gives
    the generator gradients even where the discriminator is confident, which eq. 11's log loss
    does not, and is the default. ``fake_BT`` is detached here: this loss never reaches G.
    """
    s_real, s_fake = d(real_BT), d(fake_BT.detach())
    if kind == "lsgan":
        return 0.5 * ((s_real - 1).pow(2).mean(-1) + s_fake.pow(2).mean(-1))
    if kind == "bce":
        return _bce(s_real, torch.ones_like(s_real)) + _bce(s_fake, torch.zeros_like(s_fake))
    raise ValueError(f"gan loss must be one of {GAN_LOSSES}, got {kind!r}")


def _bce(score: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return F.binary_cross_entropy_with_logits(score, target, reduction="none").mean(-1)


def gan_g_loss(d: nn.Module, fake_BT: torch.Tensor, kind: str = "lsgan") -> torch.Tensor:
    """Eq. 11, the generator's side: make ``D(G(x))`` look real.

    ``bce`` uses the non-saturating form ``-log D(G(x))`` (Goodfellow et al. 2014) rather than
    minimising ``log(1 - D(G(x)))``, whose gradient vanishes early in training; ``lsgan`` is
    ``(D(G(x)) - 1)^2 / 2``. The gradient reaches D's parameters too; only G's optimiser steps.
    """
    s_fake = d(fake_BT)
    if kind == "lsgan":
        return 0.5 * (s_fake - 1).pow(2).mean(-1)
    if kind == "bce":
        return _bce(s_fake, torch.ones_like(s_fake))
    raise ValueError(f"gan loss must be one of {GAN_LOSSES}, got {kind!r}")


# -- auto-encoder (eq. 7-9) -----------------------------------------------------------------------
def ae_loss(dec: Decoder, u_BU: torch.Tensor, v_BV: torch.Tensor, x_BT: torch.Tensor) -> torch.Tensor:
    """Eq. 9: ``||tau - dec(enc(tau))||_2``."""
    return rms_norm(dec(u_BU, v_BV), x_BT)


def recon_loss(dec: Decoder, u_BU: torch.Tensor, x_BT: torch.Tensor) -> torch.Tensor:
    """Eq. 7: ``||tau - dec(u, 0)||_2``: ``u`` alone must rebuild the transition, as far as it can."""
    return rms_norm(dec.invariant(u_BU), x_BT)


def sim_loss(u_BU: torch.Tensor, u2_BU: torch.Tensor) -> torch.Tensor:
    """Eq. 8: ``||enc(tau)|_U - enc(G(tau))|_U||_2``: paired transitions share one ``u``."""
    return rms_norm(u_BU, u2_BU)


def sim_loss_decoded(dec: Decoder, u_BU: torch.Tensor, u2_BU: torch.Tensor) -> torch.Tensor:
    """Eq. 8 measured after the decoder: ``||dec(u, 0) - dec(u', 0)||_2`` (option ``sim_on="decoded"``).

    Unlike eq. 8 on ``u`` it cannot be lowered by shrinking ``u`` (the decoder would have to
    shrink its output too, which eq. 7 forbids). It reaches the decoder as well as the encoder.
    """
    return rms_norm(dec.invariant(u_BU), dec.invariant(u2_BU))


def variance_floor(u_BU: torch.Tensor, target: float = 1.0) -> torch.Tensor:
    """``mean_d relu(target - std_b(u_d))``: a hinge on each ``u`` dimension's batch spread.

    Not in the paper (VICReg's variance term, Bardes et al. 2022). Eq. 8 on ``u`` is scale
    dependent: shrinking ``u`` by ``c`` shrinks it by ``c`` while the decoder can undo the scale,
    so ``u`` may drift towards 0 without losing information. A floor on the spread fixes the
    scale so that eq. 8 measures real disagreement. (``AEWeights`` defaults to off; ``TDEConfig``
    turns it on, ``w_var = 1``.)
    """
    if u_BU.shape[0] < 2:
        return u_BU.new_zeros(())
    return torch.relu(target - u_BU.std(dim=0)).mean()


@dataclass(frozen=True)
class AEWeights:
    """Weights of the auto-encoder's loss terms. These defaults are the paper's losses alone (the
    additions off); :class:`nsrl.tde.config.TDEConfig` holds the defaults :func:`fit_tde` uses."""

    w_ae: float = 1.0
    w_sim: float = 1.0
    w_recon: float = 1.0
    w_var: float = 0.0
    var_target: float = 1.0
    sim_on: str = "u"
    w_swap: float = 0.0


def swap_loss(
    dec: Decoder, u_BU: torch.Tensor, v_other_BV: torch.Tensor, x_BT: torch.Tensor
) -> torch.Tensor:
    """``||tau - dec(u(tau), v(tau'))||_2`` for ``tau'`` another transition of the SAME task.

    Not in the paper. Eq. 7-9 let ``v`` hold anything that rebuilds ``tau`` together with ``u``,
    e.g. ``s'`` itself rather than the task (``s'`` and ``(s, a, v)`` are equally good codes once
    ``u`` knows ``(s, a)``). Borrowing ``v`` from another transition of the same fixed task (the
    data are per-task buffers, Algorithm 1) makes ``v`` useful only in so far as it describes the
    task. It reaches ``u``'s trunk through ``u(tau)`` and ``v``'s through ``v(tau')``.
    """
    return rms_norm(dec(u_BU, v_other_BV), x_BT)


def autoencoder_losses(
    enc: Encoder, dec: Decoder, x_BT: torch.Tensor, paired_BT: torch.Tensor, w: AEWeights,
    same_task_BT: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Algorithm 1 step (3): ``w_ae L_ae + w_sim L_sim + w_recon L_recon (+ w_var floor + w_swap swap)``.

    ``x_BT`` are real transitions, ``paired_BT = G(x_BT)`` their CycleGAN partners in another task
    (fixed tensors, produced without gradient in step 2) and ``same_task_BT`` other real
    transitions of each row's own task (for the swap loss). Eq. 7 and 9 are applied to the real
    transitions only: generated ones can be off the data distribution. A term whose weight is 0
    (eq. 8, the floor, the swap) is not computed. Returns the total and each term's value.
    """
    u_BU, v_BV = enc(x_BT)
    terms = {"ae": ae_loss(dec, u_BU, v_BV, x_BT), "recon": recon_loss(dec, u_BU, x_BT)}
    total = w.w_ae * terms["ae"] + w.w_recon * terms["recon"]
    if w.w_sim > 0:
        u2_BU = enc.u(paired_BT)  # the trunk whose output is unused is not evaluated: the same bits
        terms["sim"] = sim_loss(u_BU, u2_BU) if w.sim_on == "u" else sim_loss_decoded(dec, u_BU, u2_BU)
        total = total + w.w_sim * terms["sim"]
    if w.w_var > 0:
        terms["var"] = variance_floor(u_BU, w.var_target)
        total = total + w.w_var * terms["var"]
    if w.w_swap > 0:
        assert same_task_BT is not None, "the swap loss needs same-task partners"
        terms["swap"] = swap_loss(dec, u_BU, enc.v(same_task_BT), x_BT)
        total = total + w.w_swap * terms["swap"]
    return total, {k: float(v.detach()) for k, v in terms.items()}
