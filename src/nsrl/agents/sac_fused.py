"""SAC's gradient step with hand-written backward passes: the same losses as :mod:`sac_losses`,
the same gradients, a fraction of the per-op cost.

On a CPU a 256-unit SAC update is as much per-op overhead (autograd's graph, ``AccumulateGrad``,
``Optimizer.step`` machinery) as arithmetic. Here the forward passes keep exactly the activations
the backward needs, the backward is written out layer by layer (``dW = x^T g``, ``db = sum g``,
``dx = g W^T``, ReLU masks), and weight gradients are written straight into the optimizers' flat
gradient buffers. The derivations of the SAC-specific parts (clipped double-Q, tanh-Gaussian
log-likelihood, the temperature) are in ``docs/performance.md``; ``tests/test_sac_fused.py``
checks every gradient against autograd.

``bf16=True`` asks oneDNN to run the hidden ``H x H`` matmuls (all but the first and last layer
of each MLP) with bfloat16 inputs and float32 accumulation and output (``fp32_precision =
"bf16"``); weights, gradients, optimizer state and every other op stay float32. oneDNN honours
the request on AMX CPUs only; elsewhere the same ops run in fp32 (:mod:`nsrl.hardware` probes
which, and ``SACConfig`` refuses a forced bf16 that would not run).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch import nn

from nsrl.agents.buffers import Batch
from nsrl.agents.networks import LOG_STD_MAX, LOG_STD_MIN, EnsembleMLP, twin_inputs

if TYPE_CHECKING:
    from nsrl.agents.sac_core import SACCore

_MKLDNN = torch.backends.mkldnn.matmul
_threshold_backward = torch.ops.aten.threshold_backward
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
_LOG_STD_SCALE = 0.5 * (LOG_STD_MAX - LOG_STD_MIN)


class _Precision:
    """Sets oneDNN's fp32 matmul precision per layer (plain attribute writes: a context manager per
    matmul cost ~0.3 ms per update) and restores the caller's setting however the pass ends."""

    def __init__(self) -> None:
        self.before = _MKLDNN.fp32_precision

    def set(self, bf16: bool) -> None:
        _MKLDNN.fp32_precision = "bf16" if bf16 else self.before

    def __enter__(self) -> _Precision:
        return self

    def __exit__(self, *exc: object) -> None:
        _MKLDNN.fp32_precision = self.before


class MLPPass:
    """Forward and hand-written backward of a ReLU MLP (``nn.Sequential`` of ``nn.Linear`` from
    :func:`nsrl.nn.mlp`, or an :class:`EnsembleMLP`), writing weight gradients into ``.grad``.

    ``forward(x, save=True)`` keeps each layer's input; ``backward(g)`` then takes ``dL/d(output)``
    and returns ``dL/dx`` (summed over the ensemble for a shared 2-D input) if asked.
    """

    def __init__(self, net: nn.Module, bf16: bool) -> None:
        if isinstance(net, EnsembleMLP):
            self.ensemble, self.n = True, net.n
            self.layers = [(lin.weight, lin.bias) for lin in net.layers]
        elif isinstance(net, nn.Sequential):
            self.ensemble, self.n = False, 1
            self.layers = [(m.weight, m.bias) for m in net if isinstance(m, nn.Linear)]
        else:
            raise TypeError(f"MLPPass takes an nn.Sequential MLP or an EnsembleMLP, not {type(net).__name__}")
        last = len(self.layers) - 1
        # Only the inner H x H layers: the first and last are thin, and oneDNN's bf16 path costs
        # more than it saves there.
        self.low = [bf16 and 0 < i < last for i in range(len(self.layers))]
        self._inputs: list[torch.Tensor] = []
        self._shared = False

    def forward(self, x: torch.Tensor, save: bool = False) -> torch.Tensor:
        self._shared = self.ensemble and x.dim() == 2  # one input for every member
        h = x.expand(self.n, *x.shape) if self._shared else x
        inputs = []
        last = len(self.layers) - 1
        with _Precision() as prec:
            for i, (w, b) in enumerate(self.layers):
                inputs.append(h)
                prec.set(self.low[i])
                z = torch.baddbmm(b, h, w) if self.ensemble else torch.addmm(b, h, w.t())
                h = z.clamp_min_(0.0) if i < last else z
        self._inputs = inputs if save else []
        return h

    def backward(
        self, g: torch.Tensor, weight_grads: bool = True, input_grad: bool = False
    ) -> torch.Tensor | None:
        """``g = dL/d(output)``; fills the weights' ``.grad`` (overwriting) when ``weight_grads``."""
        inputs = self._inputs
        assert inputs, "forward(save=True) first"
        with _Precision() as prec:
            for i in range(len(self.layers) - 1, -1, -1):
                w, b = self.layers[i]
                x = inputs[i]
                prec.set(self.low[i])
                if weight_grads:
                    assert w.grad is not None and b.grad is not None
                    if self.ensemble:
                        torch.bmm(x.transpose(1, 2), g, out=w.grad)
                        torch.sum(g, 1, keepdim=True, out=b.grad)
                    else:
                        torch.mm(g.t(), x, out=w.grad)
                        torch.sum(g, 0, out=b.grad)
                if i == 0 and not input_grad:
                    break
                g = torch.bmm(g, w.transpose(1, 2)) if self.ensemble else torch.mm(g, w)
                if i > 0:
                    g = _threshold_backward(g, x, 0.0)  # x = ReLU output of layer i-1
        self._inputs = []
        if not input_grad:
            return None
        return g.sum(0) if self._shared else g


def _tanh_gaussian(
    mean_BA: torch.Tensor, raw_BA: torch.Tensor, eps_BA: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``TanhGaussianActor.sample``'s arithmetic: ``(act, logp_B, log_std, tanh(raw))``."""
    t_BA = torch.tanh(raw_BA)
    log_std_BA = LOG_STD_MIN + _LOG_STD_SCALE * (t_BA + 1)
    pre_BA = mean_BA + log_std_BA.exp() * eps_BA
    act_BA = torch.tanh(pre_BA)
    logp_BA = (
        -0.5 * eps_BA.pow(2) - log_std_BA - _HALF_LOG_2PI
        - 2.0 * (math.log(2.0) - pre_BA - nn.functional.softplus(-2.0 * pre_BA))
    )
    return act_BA, logp_BA.sum(-1), log_std_BA, t_BA


def seed_noise(generators: Sequence[torch.Generator | None], b: int, a: int,
               device: torch.device | None = None) -> torch.Tensor:
    """Standard-normal noise ``(K, b, a)``, seed ``k``'s rows drawn by ``generators[k]`` (``None``:
    torch's global generator), so a seed's draws do not depend on the seeds packed beside it.
    Drawn on the CPU and moved to ``device``: the same numbers on every device."""
    if len(generators) == 1:
        noise = torch.randn(1, b, a, generator=generators[0])
    else:
        noise = torch.stack([torch.randn(b, a, generator=g) for g in generators])
    return noise if device is None or device.type == "cpu" else noise.to(device, non_blocking=True)


class FusedSACUpdate:
    """One SAC step on a :class:`~nsrl.agents.sac_core.SACCore` of ``K`` seeds (the same losses,
    order and random draws as :class:`~nsrl.agents.sac.SACLearner`'s autograd path), gradients by
    hand. Every tensor has the seeds on its first axis; a seed's numbers never mix with another's
    (each matmul of ``bmm`` is one seed's, reductions run over the batch within a seed)."""

    def __init__(self, learner: SACCore, gamma: float, tau: float, bf16: bool) -> None:
        self.learner = learner
        self.gamma, self.tau = gamma, tau
        self.bf16 = bf16
        self.actor = MLPPass(learner.actor.trunk, bf16)
        self.critic = MLPPass(learner.critic.net, bf16)
        self.target = MLPPass(learner.critic_target.net, bf16)
        self.act_dim = learner.actor.act_dim

    @torch.no_grad()
    def __call__(self, batch: Batch) -> torch.Tensor:
        """``batch`` holds ``(K, B, .)`` tensors; returns the stats ``(K, 5)``."""
        L = self.learner
        K, B, A = batch.act_BA.shape
        gens = L.generators
        log_alpha = L.log_alpha
        alpha_K1 = log_alpha.detach().exp().view(K, 1)

        # Target (sac_losses.soft_target): a' ~ pi(s'), min_j Q'_j(s', a') - alpha log pi(a'|s').
        mean_n, raw_n = self.actor.forward(batch.next_obs_BO).chunk(2, dim=-1)
        next_act, next_logp, _, _ = _tanh_gaussian(mean_n, raw_n, seed_noise(gens, B, A, L.device))
        next_in = twin_inputs(torch.cat([batch.next_obs_BO, next_act], -1))
        next_q = self.target.forward(next_in).view(K, 2, B).min(1).values
        target_KB = batch.rew_B + self.gamma * (1.0 - batch.terminated_B) * (next_q - alpha_K1 * next_logp)

        # Critic (sac_losses.critic_loss): 0.5 * sum_j mean_b (Q_j - target)^2, per seed.
        sa = twin_inputs(torch.cat([batch.obs_BO, batch.act_BA], -1))
        q_K2B = self.critic.forward(sa, save=True).view(K, 2, B)
        err_K2B = q_K2B - target_KB.unsqueeze(1)
        c_loss_K = 0.5 * err_K2B.pow(2).mean(2).sum(1)
        self.critic.backward((err_K2B / B).view(2 * K, B, 1))
        L.critic_opt.step()

        # Actor (sac_losses.actor_loss): mean_b [alpha log pi(a|s) - min_j Q_j(s, a)], a = tanh(pre).
        mean_BA, raw_BA = self.actor.forward(batch.obs_BO, save=True).chunk(2, dim=-1)
        eps_BA = seed_noise(gens, B, A, L.device)
        act_BA, logp_B, log_std_BA, t_BA = _tanh_gaussian(mean_BA, raw_BA, eps_BA)
        sa_pi = twin_inputs(torch.cat([batch.obs_BO, act_BA], -1))
        qa_K2B = self.critic.forward(sa_pi, save=True).view(K, 2, B)
        qmin_KB, j_KB = qa_K2B.min(1)
        a_loss_K = (alpha_K1 * logp_B - qmin_KB).mean(1)
        # dL/dQ_j = -1/B on the minimising Q; through the (frozen) critic to its action input.
        g_q = torch.zeros_like(qa_K2B).scatter_(1, j_KB.unsqueeze(1), -1.0 / B)
        g_in = self.critic.backward(g_q.view(2 * K, B, 1), weight_grads=False, input_grad=True)
        assert g_in is not None
        g_act = g_in.view(K, 2, B, -1).sum(1)[..., -A:]
        # logp = sum(-eps^2/2 - log_std - log(2 pi)/2 - log(1 - tanh(pre)^2)); d/dpre of the last
        # term is 2 tanh(pre) = 2 a; pre = mean + exp(log_std) * eps with eps held fixed.
        g_logp = (alpha_K1 / B).unsqueeze(-1)
        g_pre = g_act * (1.0 - act_BA.pow(2)) + (2.0 * g_logp) * act_BA
        g_log_std = g_pre * (log_std_BA.exp() * eps_BA) - g_logp
        g_raw = g_log_std * (_LOG_STD_SCALE * (1.0 - t_BA.pow(2)))
        self.actor.backward(torch.cat([g_pre, g_raw], -1))
        L.actor_opt.step()

        # Temperature (sac_losses.alpha_loss): d/dlog_alpha of -mean(log_alpha (logp + H)), per seed.
        assert log_alpha.grad is not None
        log_alpha.grad.copy_(-(logp_B + L.target_entropy).mean(1).view_as(log_alpha))
        L.alpha_opt.step()
        torch._foreach_lerp_(L.target_params, L.online_params, self.tau)
        return torch.stack([c_loss_K, a_loss_K, alpha_K1[:, 0], q_K2B.mean((1, 2)), -logp_B.mean(1)], 1)
