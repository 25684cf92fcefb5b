"""Soft Actor-Critic (Haarnoja et al. 2018) with twin Q, target networks and automatic entropy.

Split as the anchors do: :class:`SACLearner` owns networks, optimizers and the update;
:class:`SACAgent` owns acting, the replay buffer and the context strategy (what the policy sees
besides the observation). ``sac`` and ``oracle`` differ only in their context.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import torch

from nsrl import hardware
from nsrl.agents.base import Agent, Context, NoContext, OracleContext, SpaceSpec
from nsrl.agents.buffers import Batch, ReplayBuffer
from nsrl.agents.networks import TwinQ
from nsrl.agents.sac_core import (  # noqa: F401  (SACConfig, adam, OptimizerFactory: imported from here too)
    OptimizerFactory,
    SACConfig,
    SACCore,
    adam,
    temperature_and_targets,
)
from nsrl.agents.sac_fused import FusedSACUpdate
from nsrl.agents.sac_losses import actor_loss, critic_loss, soft_target
from nsrl.errors import SeedFailed, UsageError


class SACLearner(SACCore):
    """SAC's parts (:class:`SACCore`) and one gradient step. ``make_optimizer`` picks the update
    rule (e.g. Adam through OGD). ``seeds``/``generators``: a pack (:class:`SACCore`), which takes
    the fused update."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        cfg: SACConfig,
        make_optimizer: OptimizerFactory = adam,
        seeds: int = 1,
        generators: Sequence[torch.Generator] | None = None,
        device: str = "cpu",
    ) -> None:
        self.cfg = cfg
        if seeds > 1 and (cfg.update != "fused" or cfg.parallel_update or cfg.compile):
            raise UsageError("a pack of seeds trains with sac.update = 'fused'"
                             " (no parallel_update, no compile)")
        super().__init__(obs_dim, obs_dim, act_dim, cfg, make_optimizer, seeds=seeds, generators=generators,
                         device=device)
        self._pool: ThreadPoolExecutor | None = None
        if cfg.parallel_update:
            self._snapshot = TwinQ(obs_dim, act_dim, cfg.hidden_sizes).requires_grad_(False)
            self._snapshot_params = list(self._snapshot.parameters())
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="sac-actor")
        if cfg.compile:
            self._step = torch.compile(self._update)
        elif cfg.update == "fused" and not cfg.parallel_update:
            for p in [*self.actor.parameters(), *self.critic.parameters(), self.log_alpha]:
                if p.grad is None:  # the fused step writes gradients in place
                    p.grad = torch.zeros_like(p)
            self._step = FusedSACUpdate(self, cfg.gamma, cfg.tau, cfg.bf16())
        else:
            self._step = self._update

    def hidden_matmuls(self) -> str:
        """What the update's hidden ``H x H`` matmuls really run in: ``bf16`` or ``fp32`` for the
        fused update; ``autograd`` for the autograd update (torch's ``matmul_precision`` then)."""
        if not isinstance(self._step, FusedSACUpdate):
            return "autograd"
        asked = any(self._step.critic.low) or torch.backends.mkldnn.matmul.fp32_precision == "bf16"
        return "bf16" if asked and hardware.bf16_matmuls_run() else "fp32"

    def update(self, batch: Batch) -> torch.Tensor:
        """One SAC step; returns stats ``[critic_loss, actor_loss, alpha, q_mean, entropy]``, per
        seed (``(K, 5)``) for a batch of ``(K, B, .)`` tensors, ``(5,)`` for a one-seed ``(B, .)``."""
        if not isinstance(self._step, FusedSACUpdate) or batch.obs_BO.dim() == 3:
            return self._step(batch)
        return self._step(batch.map(lambda t: t.unsqueeze(0)))[0]

    def _update(self, batch: Batch) -> torch.Tensor:
        alpha = self.log_alpha.detach().exp()
        target_B = soft_target(batch, self.actor, self.critic_target, alpha, self.cfg.gamma)
        if self._pool is None:
            c_loss, q_mean = self._critic_step(batch, target_B)
            # Freeze the critic so the actor's backward computes no critic weight gradients.
            self.critic.requires_grad_(False)
            a_loss, logp_B = self._actor_step(batch.obs_BO, self.critic, alpha, None)
            self.critic.requires_grad_(True)
        else:
            # The actor half runs on a second core against a frozen copy of the critic taken
            # before this step's critic update; the noise is drawn here so runs stay deterministic.
            with torch.no_grad():
                torch._foreach_copy_(self._snapshot_params, self.online_params)
            eps_BA = torch.randn(batch.obs_BO.shape[0], self.actor.act_dim)
            future = self._pool.submit(self._actor_step, batch.obs_BO, self._snapshot, alpha, eps_BA)
            c_loss, q_mean = self._critic_step(batch, target_B)
            a_loss, logp_B = future.result()

        self.temperature_and_targets(logp_B, self.cfg.tau)
        return torch.stack([c_loss.detach(), a_loss.detach(), alpha, q_mean, -logp_B.detach().mean()])

    def _critic_step(self, batch: Batch, target_B: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c_loss, q_mean = critic_loss(batch, self.critic, target_B)
        self.critic_opt.zero_grad(set_to_none=True)
        c_loss.backward()
        self.critic_opt.step()
        return c_loss, q_mean

    def _actor_step(
        self, obs_BO: torch.Tensor, critic: TwinQ, alpha: torch.Tensor, eps_BA: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        a_loss, logp_B = actor_loss(obs_BO, self.actor, critic, alpha, eps_BA)
        self.actor_opt.zero_grad(set_to_none=True)
        a_loss.backward()
        self.actor_opt.step()
        return a_loss, logp_B

    STAT_NAMES = ("critic_loss", "actor_loss", "alpha", "q_mean", "entropy")

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            **self._generator_state(0),
        }

    def _generator_state(self, k: int) -> dict[str, Any]:
        g = self.generators[k]  # None: torch's global generator, which the run saves
        return {} if g is None else {"generator": g.get_state()}

    MODULES = ("actor", "critic", "critic_target")
    OPTIMIZERS = ("actor_opt", "critic_opt", "alpha_opt")

    def seed_state(self, k: int) -> dict[str, Any]:
        """Seed ``k``'s part of a pack's :meth:`state_dict`: exactly what a pack of one of that
        seed would hold (its checkpoint is a single run's)."""
        n = self.seeds
        state: dict[str, Any] = {
            name: {key: _seed_rows(t, k, n).clone() for key, t in getattr(self, name).state_dict().items()}
            for name in self.MODULES
        }
        state["log_alpha"] = self.log_alpha.detach().reshape(-1)[k].clone()
        for name in self.OPTIMIZERS:
            state[name] = getattr(self, name).seed_state_dict(k, n)
        return {**state, **self._generator_state(k)}

    def load_seed_state(self, k: int, state: dict[str, Any]) -> None:
        """Put seed ``k``'s state (:meth:`seed_state`, or a pack of one's :meth:`state_dict`)."""
        n = self.seeds
        with torch.no_grad():
            for name in self.MODULES:
                for key, t in getattr(self, name).state_dict().items():
                    _seed_rows(t, k, n).copy_(state[name][key])
            self.log_alpha.view(-1)[k] = state["log_alpha"]
        for name in self.OPTIMIZERS:
            getattr(self, name).load_seed_state_dict(k, n, state[name])
        self._load_generator(k, state)

    def _load_generator(self, k: int, state: dict[str, Any]) -> None:
        g = self.generators[k]
        if (g is None) != ("generator" not in state):
            raise ValueError("a seed's state and its learner disagree on whether it has its own generator")
        if g is not None:
            g.set_state(state["generator"])

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self._load_generator(0, state)


def _seed_rows(t: torch.Tensor, k: int, seeds: int) -> torch.Tensor:
    """Seed ``k``'s rows of a pack's tensor (the seeds on its first axis): a view."""
    per = t.shape[0] // seeds
    return t[k * per:(k + 1) * per]


class SACAgent(Agent):
    """SAC acting on ``concat(obs, context)``; ``context`` decides what else the policy sees."""

    name = "sac"

    def __init__(
        self,
        spec: SpaceSpec,
        cfg: SACConfig,
        seed: int,
        context: Context | None = None,
        make_optimizer: OptimizerFactory = adam,
        pack: SACPack | None = None,
        total_steps: int | None = None,
        device: str = "cpu",
    ) -> None:
        self.spec, self.cfg = spec, cfg
        self.context = context if context is not None else NoContext()
        in_dim = spec.obs_dim + self.context.dim
        # One seed is a pack of one: its own learner, its weights and noise from its own generator.
        # In a pack of several the learner is the pack's and this agent is its seed ``member``.
        self.pack = pack
        self.member = 0 if pack is None else len(pack.agents)
        if pack is None:
            self.learner = SACLearner(in_dim, spec.act_dim, cfg, make_optimizer, seeds=1,
                                      generators=[torch.Generator().manual_seed(seed)], device=device)
        else:
            self.learner = pack.learner or pack.first_learner(in_dim, spec.act_dim)
        # A run stores at most one transition per step: a buffer one longer than the run never
        # wraps (not even its write position), so holding no more changes nothing but the memory.
        self.buffer = ReplayBuffer(buffer_capacity(cfg, total_steps), in_dim, spec.act_dim, seed,
                                   device=str(self.learner.device))
        self.rng = np.random.default_rng([seed, 0xAC7])
        self.env_steps = 0
        self.updates = 0
        self._obs: np.ndarray | None = None
        self._ctx = np.zeros(0, dtype=np.float32)
        self._act = np.zeros(spec.act_dim, dtype=np.float32)
        self._aug: np.ndarray | None = None
        self._stats: torch.Tensor | None = None

    def _augment(self, obs: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(obs, dtype=np.float32).reshape(-1), ctx]).astype(
            np.float32, copy=False
        )

    @property
    def generator(self) -> torch.Generator | None:
        """This seed's generator of acting and update noise (its learner's, for its place in it)."""
        return self.learner.generators[self.member]

    def acting_copy(self) -> SACAgent:
        """An actor that acts exactly as this agent would now (the same networks, a fork of its
        context) with acting state of its own, so that data collected with it (``learn=False``)
        leaves this agent's episode, context, buffer and learner as they were."""
        twin = copy.copy(self)
        twin.context = self.context.fork()
        return twin

    def numerics(self) -> dict[str, Any]:
        return {"sac.update": self.cfg.update, "sac.matmul": self.cfg.matmul,
                "sac.hidden_matmuls": self.learner.hidden_matmuls()}

    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self._obs = obs
        self._ctx = self.context.reset(obs, info)
        self._aug = self._augment(obs, self._ctx)

    def act(self, explore: bool = True) -> np.ndarray:
        assert self._aug is not None, "begin_episode() first"
        if explore and self.env_steps < self.cfg.learning_starts:
            a = self.rng.uniform(-1.0, 1.0, self.spec.act_dim).astype(np.float32)
        else:
            with torch.inference_mode():
                device = self.learner.device
                obs_1O = torch.from_numpy(self._aug).unsqueeze(0).to(device)
                actor = self.learner.actor
                if explore:
                    eps_1A = torch.randn(1, self.spec.act_dim, generator=self.generator).to(device)
                    a_t = actor.sample(obs_1O, eps_1A, self.member)[0]
                else:
                    a_t = actor.deterministic(obs_1O, self.member)
                a = a_t[0].cpu().numpy()
        self._act = a
        return self.spec.to_env_action(a)

    def observe(
        self,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
        learn: bool = True,
    ) -> None:
        # The context sees the env's action (as a transition (s, a, r, s') records it); the
        # critic learns on the squashed action from act().
        next_ctx = self.context.step(self._obs, action, reward, next_obs, info)
        next_aug = self._augment(next_obs, next_ctx)
        if learn:
            self.buffer.add(self._aug, self._act, reward, next_aug, terminated)
            self.env_steps += 1
        self._obs, self._ctx, self._aug = next_obs, next_ctx, next_aug

    def due(self) -> bool:
        """Whether gradient steps are due after the latest transition."""
        return self.env_steps >= self.cfg.learning_starts and len(self.buffer) >= self.cfg.batch_size

    def update(self) -> None:
        if self.pack is not None:
            return  # the pack steps all its seeds at once, after each of them has stepped its env
        if self.due():
            for _ in range(self.cfg.updates_per_step):
                self._stats = self.learner.update(self.buffer.sample(self.cfg.batch_size))
                self.updates += 1
                if not bool(torch.isfinite(self._stats).all()):
                    raise SeedFailed(not_finite(self._stats))
        self.after_update()

    def after_update(self) -> None:
        """What the agent does once the step's gradient steps are taken (alone, or by its pack)."""

    def stats(self) -> dict[str, float]:
        if self._stats is None:
            return {}
        values = self._stats.tolist()
        return {f"train/{k}": v for k, v in zip(SACLearner.STAT_NAMES, values, strict=True)}

    def state_dict(self) -> dict[str, Any]:
        """This seed's state: in a pack, what the same seed alone would hold."""
        return {
            "learner": (self.learner.state_dict() if self.pack is None
                        else self.learner.seed_state(self.member)),
            "buffer": self.buffer.state_dict(),
            "context": self.context.state_dict(),
            "rng": self.rng.bit_generator.state,
            "env_steps": self.env_steps,
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if self.pack is None:
            self.learner.load_state_dict(state["learner"])
        else:
            self.learner.load_seed_state(self.member, state["learner"])
        self.buffer.load_state_dict(state["buffer"])
        self.context.load_state_dict(state["context"])
        self.rng.bit_generator.state = state["rng"]
        self.env_steps = int(state["env_steps"])
        self.updates = int(state["updates"])


class OracleAgent(SACAgent):
    """SAC that also sees the true hidden parameter: the upper bound for inference methods."""

    name = "oracle"

    def __init__(self, spec: SpaceSpec, cfg: SACConfig, seed: int, total_steps: int | None = None,
                 device: str = "cpu") -> None:
        super().__init__(spec, cfg, seed, context=OracleContext(spec), total_steps=total_steps, device=device)


def buffer_capacity(cfg: SACConfig, total_steps: int | None) -> int:
    """The replay buffer's length: ``cfg.buffer_size``, or the run's steps and one where that is
    less (the write position after the last step then still follows the data, as in a longer
    buffer, so the run can be extended)."""
    return cfg.buffer_size if total_steps is None else min(cfg.buffer_size, total_steps + 1)


def weights_per_seed(in_dim: int, act_dim: int, cfg: SACConfig) -> tuple[int, int]:
    """``(actor, twin critics)`` parameters of one seed."""
    dims = [in_dim, *cfg.hidden_sizes]
    actor = sum(a * b + b for a, b in zip(dims, [*cfg.hidden_sizes, 2 * act_dim], strict=True))
    critic_dims = [in_dim + act_dim, *cfg.hidden_sizes]
    critic = 2 * sum(a * b + b for a, b in zip(critic_dims, [*cfg.hidden_sizes, 1], strict=True))
    return actor, critic


def memory_per_seed(in_dim: int, act_dim: int, cfg: SACConfig, total_steps: int | None) -> dict[str, int]:
    """Bytes a seed of ``sac``/``oracle`` holds: its replay buffer (preallocated), and its networks
    with their gradients, Adam moments and target critics."""
    floats_per_transition = 2 * in_dim + act_dim + 2
    actor, critic = weights_per_seed(in_dim, act_dim, cfg)
    return {"replay buffer": 4 * floats_per_transition * buffer_capacity(cfg, total_steps),
            "networks": 4 * (4 * actor + 5 * critic)}  # actor: p, g, m, v; critic: those and a target


class SACPack:
    """Several seeds of one SAC-based agent kind, learning in one batched learner.

    Each seed has an agent of its own (:attr:`agents`: acting state, context, replay buffer,
    random streams), which acts in its own env as a single run's agent does; :meth:`update` then
    takes every seed's due gradient steps as one update of the pack's learner, whose seed ``k`` is
    ``agents[k]``. A seed's numbers are its own: the same as it would have alone.
    """

    def __init__(self, spec: SpaceSpec, cfg: SACConfig, seeds: list[int],
                 context: Callable[[], Context] = NoContext, total_steps: int | None = None,
                 device: str = "cpu", member: Callable[[int, SACPack], SACAgent] | None = None,
                 make_optimizer: Callable[[int], OptimizerFactory] | None = None) -> None:
        """``member(seed, pack)`` builds a seed's agent (default: :class:`SACAgent` with a fresh
        ``context()``); the first one built makes the pack's learner, its optimizers from
        ``make_optimizer(seeds)`` (default Adam)."""
        if len(set(seeds)) != len(seeds):
            raise UsageError(f"a pack's seeds must differ, got {seeds}")
        self.seeds, self.cfg, self.device = list(seeds), cfg, device
        self.optimizer_for: Callable[[int], OptimizerFactory] = make_optimizer or (lambda n: adam)
        self.learner: SACLearner | None = None
        self.agents: list[SACAgent] = []
        build = member or (lambda seed, pack: SACAgent(spec, cfg, seed, context(), pack=pack,
                                                       total_steps=total_steps))
        for seed in self.seeds:
            self.agents.append(build(seed, self))

    def first_learner(self, in_dim: int, act_dim: int) -> SACLearner:
        """The pack's learner, made when its first seed's agent tells the input size."""
        self.in_dim, self.act_dim = in_dim, act_dim
        self.learner = self._learner([torch.Generator().manual_seed(s) for s in self.seeds])
        return self.learner

    def _learner(self, generators: list[torch.Generator]) -> SACLearner:
        return SACLearner(self.in_dim, self.act_dim, self.cfg, self.optimizer_for(len(generators)),
                          seeds=len(generators), generators=generators, device=self.device)

    def update(self) -> list[tuple[Agent, str]]:
        """Every seed's gradient steps after its latest transition (the seeds step in lockstep,
        so they are due together); returns the seeds whose losses stopped being finite, and why
        (:meth:`drop` them: their numbers are lost, the others' are untouched)."""
        due = [a.due() for a in self.agents]
        if not any(due):
            return []
        if not all(due):
            raise RuntimeError("a pack's seeds fell out of step")
        B = self.cfg.batch_size
        failed: list[tuple[Agent, str]] = []
        for _ in range(self.cfg.updates_per_step):
            stats = self.learner.update(Batch.stack([a.buffer.sample(B) for a in self.agents]))
            for a, row in zip(self.agents, stats, strict=True):
                a._stats = row
                a.updates += 1
            finite = torch.isfinite(stats).all(1).tolist()
            failed = [(a, not_finite(a._stats)) for a, ok in zip(self.agents, finite, strict=True) if not ok]
            if failed:
                break
        gone = {id(a) for a, _ in failed}
        for a in self.agents:
            if id(a) not in gone:
                a.after_update()
        return failed

    def drop(self, agent: Agent) -> None:
        """End ``agent``'s seed: the pack goes on with the others, each exactly as before (their
        states move to a learner of one seed fewer)."""
        keep = [a for a in self.agents if a is not agent]
        if len(keep) == len(self.agents):
            raise ValueError("not a seed of this pack")
        if not keep:
            self.agents = []
            return
        states = [a.learner.seed_state(a.member) for a in keep]
        self.seeds = [s for s, a in zip(self.seeds, self.agents, strict=True) if a is not agent]
        self.learner = self._learner([torch.Generator() for _ in keep])  # their states follow
        for k, (a, state) in enumerate(zip(keep, states, strict=True)):
            self.learner.load_seed_state(k, state)
            a.learner, a.member = self.learner, k
        self.agents = keep


def not_finite(stats: torch.Tensor) -> str:
    """Why a seed's update failed: its statistics that are not finite."""
    bad = [f"{name} {value}" for name, value in zip(SACLearner.STAT_NAMES, stats.tolist(), strict=True)
           if not math.isfinite(value)]
    return "the SAC update's " + ", ".join(bad) + " (not finite)"

