"""SAC's parts, built in one place: the config, the actor, twin critics and their targets, the
entropy temperature and its target, the optimizers, and the step that ends every SAC update.

:class:`SACCore` is what every SAC-based learner is made of: ``sac`` and ``oracle``, the TDE
agents (through :class:`~nsrl.agents.sac.SACLearner`), and the baselines ``lilac``, ``slac`` and
``lstm-sac``, which build their own models first and hand the extra parameters that share the
actor's or the critic's optimizer (e.g. a recurrent encoder) to it. The fused update
(:mod:`nsrl.agents.sac_fused`) works on a core, not on any one learner.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from nsrl import hardware
from nsrl.agents.networks import TanhGaussianActor, TwinQ
from nsrl.agents.sac_losses import alpha_loss
from nsrl.errors import UsageError
from nsrl.optim.flat import FlatAdam

OptimizerFactory = Callable[[Iterable[nn.Parameter], float], torch.optim.Optimizer]


@dataclass
class SACConfig:
    """SAC hyperparameters (defaults follow Haarnoja et al. 2018 and SB3)."""

    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    """Widths of the inner layers of the actor and of each Q-network."""
    batch_size: int = 256
    """Transitions per gradient step."""
    lr: float = 3e-4
    """Adam learning rate for actor, critics and entropy temperature."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak factor of the target critics."""
    buffer_size: int = 1_000_000
    """Replay capacity (transitions); preallocated."""
    learning_starts: int = 1000
    """Env steps of uniform random actions before learning."""
    updates_per_step: int = 1
    """Gradient steps per env step."""
    init_alpha: float = 1.0
    """Initial entropy temperature."""
    target_entropy: float | None = None
    """Entropy target; None means -action_dim."""
    parallel_update: bool = False
    """Run the actor and critic halves of an update on two threads (two cores). The actor then
    steps against the critic from *before* this step's critic update instead of after it."""
    compile: bool = False
    """torch.compile the update (for other hardware; slower than eager on CPU: docs/performance.md)."""
    update: str = "fused"
    """``fused``: the gradient step with hand-written backward passes (:mod:`nsrl.agents.sac_fused`,
    the same gradients at a fraction of the per-op cost); ``autograd``: the losses of
    :mod:`nsrl.agents.sac_losses` through autograd. ``parallel_update`` and ``compile`` use
    ``autograd``."""
    matmul: str = "auto"
    """Precision of the hidden H x H matmuls in the update: ``bf16`` (bfloat16 inputs, float32
    accumulation and output; weights, gradients and all else stay float32), ``fp32``, or ``auto``
    = ``bf16`` where it runs and pays (AMX CPUs: :func:`nsrl.hardware.bf16_pays`), else ``fp32``.
    A forced ``bf16`` on a CPU where oneDNN would run it in fp32 is refused when training starts.
    The path taken is in the run's ``provenance.jsonl``. Acting is always float32."""

    ADDED_KEYS: ClassVar[dict[str, Any]] = {"update": "autograd", "matmul": "fp32"}
    """What runs saved before these keys existed were made with (read when they resume)."""

    def __post_init__(self) -> None:
        if self.update not in ("fused", "autograd"):
            raise UsageError(f"sac.update must be fused|autograd, got {self.update!r}")
        if self.matmul not in ("auto", "bf16", "fp32"):
            raise UsageError(f"sac.matmul must be auto|bf16|fp32, got {self.matmul!r}")
        if min(self.batch_size, self.buffer_size) <= 0 or min(self.learning_starts, self.updates_per_step) < 0:  # noqa: E501
            raise UsageError("sac: batch_size and buffer_size must be positive, learning_starts >= 0")
        if not (0 < self.gamma <= 1 and 0 < self.tau <= 1 and self.lr > 0 and self.init_alpha > 0):
            raise UsageError("sac: need 0 < gamma <= 1, 0 < tau <= 1, lr > 0, init_alpha > 0")

    def bf16(self) -> bool:
        """Whether the fused update asks for bfloat16 hidden matmuls (``matmul`` resolved)."""
        return self.matmul == "bf16" or (self.matmul == "auto" and hardware.bf16_pays())

    def check_trainable(self) -> None:
        """A one-line UsageError if training would silently not do what ``matmul`` asks."""
        if self.matmul == "bf16" and not hardware.bf16_matmuls_run():
            raise UsageError(
                f"sac.matmul = 'bf16': oneDNN runs bf16 matmuls only on AMX CPUs, and on this one "
                f"({hardware.cpu_model()}) they would run in fp32; use 'auto' or 'fp32'"
            )


def adam(params: Iterable[nn.Parameter], lr: float) -> torch.optim.Optimizer:
    """Adam on one flat parameter buffer (see :mod:`nsrl.optim.flat` for why)."""
    return FlatAdam(params, lr=lr)


def temperature_and_targets(
    log_alpha: nn.Parameter, alpha_opt: torch.optim.Optimizer, logp_B: torch.Tensor, target_entropy: float,
    target_params: list[torch.Tensor], online_params: list[torch.Tensor], tau: float,
) -> None:
    """The end of every SAC-style update: one step of the entropy temperature toward
    ``target_entropy``, then the Polyak step of the target critic(s)."""
    t_loss = alpha_loss(log_alpha, logp_B, target_entropy)
    alpha_opt.zero_grad(set_to_none=True)
    t_loss.backward()
    alpha_opt.step()
    with torch.no_grad():
        torch._foreach_lerp_(target_params, online_params, tau)


class SACCore:
    """The actor, the twin critics and their targets, ``log_alpha`` and the target entropy, and
    the three optimizers, built in this order (so a seed gives the same networks in every agent).

    ``seeds`` seeds are stacked on each parameter's first axis (a pack; one seed is a pack of
    one): the actor is ``seeds`` members, the critic ``2 * seeds``, ``log_alpha`` has ``seeds``
    entries. ``generators`` (one per seed) draw each seed's initial weights and its update noise,
    so that a seed's run does not depend on its pack; ``None`` (one seed only) uses torch's
    global generator. ``device``: where the networks and optimizers live (drawn on the CPU).

    ``actor_in`` and ``critic_in`` are the inputs the actor and the critics see besides the
    action; ``actor_also`` / ``critic_also`` are parameters that share the actor's / critic's
    optimizer (put first in it), ``target_also`` / ``critic_also`` the matching target and
    online parameters the Polyak step moves besides the critics'.
    """

    def __init__(
        self,
        actor_in: int,
        critic_in: int,
        act_dim: int,
        cfg: SACConfig,
        make_optimizer: OptimizerFactory = adam,
        *,
        actor_also: Iterable[nn.Parameter] = (),
        critic_also: Iterable[nn.Parameter] = (),
        target_also: Iterable[nn.Parameter] = (),
        seeds: int = 1,
        generators: Sequence[torch.Generator] | None = None,
        device: str = "cpu",
    ) -> None:
        if generators is not None and len(generators) != seeds:
            raise ValueError(f"a pack of {seeds} seeds needs {seeds} generators, got {len(generators)}")
        if generators is None and seeds != 1:
            raise ValueError("a pack of several seeds needs a generator per seed")
        critic_also, target_also = list(critic_also), list(target_also)
        self.seeds = seeds
        self.generators: list[torch.Generator | None] = list(generators) if generators else [None]
        self.actor = TanhGaussianActor(actor_in, act_dim, cfg.hidden_sizes, seeds, generators)
        self.critic = TwinQ(critic_in, act_dim, cfg.hidden_sizes, seeds, generators)
        self.critic_target = TwinQ(critic_in, act_dim, cfg.hidden_sizes, seeds, generators)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        # Drawn on the CPU (the same weights on every device), then moved, before any optimizer.
        self.device = torch.device(device)
        for net in (self.actor, self.critic, self.critic_target):
            net.to(self.device)
        # One seed: a 0-d tensor, as a seed's slice of a pack's (K,) and every older checkpoint.
        shape = () if seeds == 1 else (seeds,)
        self.log_alpha = nn.Parameter(torch.full(shape, float(np.log(cfg.init_alpha)), device=self.device))
        self.target_entropy = -float(act_dim) if cfg.target_entropy is None else float(cfg.target_entropy)
        self.actor_opt = make_optimizer([*actor_also, *self.actor.parameters()], cfg.lr)
        self.critic_opt = make_optimizer([*critic_also, *self.critic.parameters()], cfg.lr)
        self.alpha_opt = adam([self.log_alpha], cfg.lr)
        self.online_params = [*critic_also, *self.critic.parameters()]
        self.target_params = [*target_also, *self.critic_target.parameters()]

    def temperature_and_targets(self, logp_B: torch.Tensor, tau: float) -> None:
        """The end of an autograd SAC update: see :func:`temperature_and_targets`."""
        temperature_and_targets(self.log_alpha, self.alpha_opt, logp_B, self.target_entropy,
                                self.target_params, self.online_params, tau)
