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
from typing import TYPE_CHECKING

import torch
from torch import nn

from nsrl.agents.buffers import Batch
from nsrl.agents.networks import LOG_STD_MAX, LOG_STD_MIN, EnsembleMLP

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

    def forward(self, x: torch.Tensor, save: bool = False) -> torch.Tensor:
        h = x.expand(self.n, *x.shape) if self.ensemble and x.dim() == 2 else x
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
        return g.sum(0) if self.ensemble and g.dim() == 3 and inputs[0].stride(0) == 0 else g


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


class FusedSACUpdate:
    """One SAC step on a :class:`~nsrl.agents.sac_core.SACCore` (the same losses, order and random
    draws as :class:`~nsrl.agents.sac.SACLearner`'s autograd path), gradients by hand."""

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
        L = self.learner
        B, A = batch.act_BA.shape
        log_alpha = L.log_alpha
        alpha = log_alpha.detach().exp()

        # Target (sac_losses.soft_target): a' ~ pi(s'), min_k Q'_k(s', a') - alpha log pi(a'|s').
        mean_n, raw_n = self.actor.forward(batch.next_obs_BO).chunk(2, dim=-1)
        next_act, next_logp, _, _ = _tanh_gaussian(mean_n, raw_n, torch.randn_like(mean_n))
        next_q = self.target.forward(torch.cat([batch.next_obs_BO, next_act], -1)).squeeze(-1).min(0).values
        target_B = batch.rew_B + self.gamma * (1.0 - batch.terminated_B) * (next_q - alpha * next_logp)

        # Critic (sac_losses.critic_loss): 0.5 * sum_k mean_b (Q_k - target)^2.
        sa_BI = torch.cat([batch.obs_BO, batch.act_BA], -1)
        q_KB = self.critic.forward(sa_BI, save=True).squeeze(-1)
        err_KB = q_KB - target_B
        c_loss = 0.5 * err_KB.pow(2).mean(1).sum()
        self.critic.backward((err_KB / B).unsqueeze(-1))
        L.critic_opt.step()

        # Actor (sac_losses.actor_loss): mean_b [alpha log pi(a|s) - min_k Q_k(s, a)], a = tanh(pre).
        mean_BA, raw_BA = self.actor.forward(batch.obs_BO, save=True).chunk(2, dim=-1)
        eps_BA = torch.randn_like(mean_BA)
        act_BA, logp_B, log_std_BA, t_BA = _tanh_gaussian(mean_BA, raw_BA, eps_BA)
        qa_KB = self.critic.forward(torch.cat([batch.obs_BO, act_BA], -1), save=True).squeeze(-1)
        qmin_B, k_B = qa_KB.min(0)
        a_loss = (alpha * logp_B - qmin_B).mean()
        # dL/dQ_k = -1/B on the minimising Q; through the (frozen) critic to its action input.
        g_q = torch.zeros_like(qa_KB).scatter_(0, k_B.unsqueeze(0), -1.0 / B)
        g_in = self.critic.backward(g_q.unsqueeze(-1), weight_grads=False, input_grad=True)
        assert g_in is not None
        g_act = g_in[:, -A:]
        # logp = sum(-eps^2/2 - log_std - log(2 pi)/2 - log(1 - tanh(pre)^2)); d/dpre of the last
        # term is 2 tanh(pre) = 2 a; pre = mean + exp(log_std) * eps with eps held fixed.
        g_logp = alpha / B
        g_pre = g_act * (1.0 - act_BA.pow(2)) + (2.0 * g_logp) * act_BA
        g_log_std = g_pre * (log_std_BA.exp() * eps_BA) - g_logp
        g_raw = g_log_std * (_LOG_STD_SCALE * (1.0 - t_BA.pow(2)))
        self.actor.backward(torch.cat([g_pre, g_raw], -1))
        L.actor_opt.step()

        # Temperature (sac_losses.alpha_loss): d/dlog_alpha of -mean(log_alpha (logp + H)).
        assert log_alpha.grad is not None
        log_alpha.grad.copy_(-(logp_B + L.target_entropy).mean())
        L.alpha_opt.step()
        torch._foreach_lerp_(L.target_params, L.online_params, self.tau)
        return torch.stack([c_loss, a_loss, alpha, q_KB.mean(), -logp_B.mean()])
