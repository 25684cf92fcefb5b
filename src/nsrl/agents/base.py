"""The agent interface the runner drives, and the context strategies that variants plug in.

An agent sees the env only through :class:`SpaceSpec` and the gymnasium step results. What an
agent conditions its policy on besides the observation (nothing for ``sac``, the true ``v`` for
``oracle``, an inferred ``v`` for the TDE agents) is a
:class:`Context`: the runner never needs to know which.
"""

from __future__ import annotations

import copy
import dataclasses
import types
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol

import gymnasium as gym
import numpy as np

from nsrl.errors import UsageError


@dataclass(frozen=True)
class SpaceSpec:
    """The spaces an agent is built for: observation and action sizes, action bounds, and the names
    and bounds of the env's hidden parameters (empty for a stationary env). Not gymnasium's
    ``EnvSpec``, which describes how an env is registered."""

    obs_dim: int
    act_dim: int
    act_low: np.ndarray
    act_high: np.ndarray
    hidden_names: tuple[str, ...]
    hidden_low: np.ndarray
    hidden_high: np.ndarray

    @classmethod
    def from_env(cls, env: gym.Env) -> SpaceSpec:
        obs_space, act_space = env.observation_space, env.action_space
        if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
            raise UsageError(f"nsrl agents need a flat Box observation space, got {obs_space}")
        if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1:
            raise UsageError(f"nsrl agents need a flat Box (continuous) action space, got {act_space}")
        if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
            raise UsageError("nsrl agents need a bounded action space")
        try:  # an env from elsewhere may have no (declared) hidden parameter
            names = tuple(env.get_wrapper_attr("hidden_names"))
            low = np.asarray(env.get_wrapper_attr("hidden_low"), dtype=np.float32)
            high = np.asarray(env.get_wrapper_attr("hidden_high"), dtype=np.float32)
        except AttributeError:
            names, low, high = (), np.zeros(0, np.float32), np.zeros(0, np.float32)
        return cls(
            obs_dim=int(obs_space.shape[0]),
            act_dim=int(act_space.shape[0]),
            act_low=act_space.low.astype(np.float32),
            act_high=act_space.high.astype(np.float32),
            hidden_names=names,
            hidden_low=low,
            hidden_high=high,
        )

    def to_env_action(self, act_A: np.ndarray) -> np.ndarray:
        """Map a squashed action in [-1, 1] to the env's bounds."""
        return self.act_low + 0.5 * (act_A + 1.0) * (self.act_high - self.act_low)


class Context(ABC):
    """What the policy sees besides the observation; updated once per transition."""

    dim: int = 0

    @abstractmethod
    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The context at the start of an episode."""

    @abstractmethod
    def step(
        self, obs: np.ndarray, act: np.ndarray, rew: float, next_obs: np.ndarray, info: dict[str, Any]
    ) -> np.ndarray:
        """The context after transition ``(obs, act, rew, next_obs)``."""

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        del state

    def fork(self) -> Context:
        """A context that reads transitions as this one does, with running state of its own (for an
        actor that acts beside the training agent, e.g. to collect data)."""
        return copy.deepcopy(self)


class NoContext(Context):
    """Plain SAC: the observation alone."""

    dim = 0
    _empty = np.zeros(0, dtype=np.float32)

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return self._empty

    def step(self, obs, act, rew, next_obs, info) -> np.ndarray:  # type: ignore[override]
        return self._empty


class OracleContext(Context):
    """The true hidden parameter ``info["hidden"]`` scaled to [-1, 1] (an upper bound)."""

    def __init__(self, spec: SpaceSpec) -> None:
        if not spec.hidden_names:
            raise UsageError(
                "agent oracle sees the hidden parameter, and this env has none; give it one"
                " (--hidden NAME=LOW:HIGH) or use sac"
            )
        self.dim = len(spec.hidden_names)
        self._mid = (spec.hidden_high + spec.hidden_low) / 2
        self._half = (spec.hidden_high - spec.hidden_low) / 2

    def _scaled(self, info: dict[str, Any]) -> np.ndarray:
        return ((np.asarray(info["hidden"], dtype=np.float32) - self._mid) / self._half).astype(
            np.float32
        )

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return self._scaled(info)

    def step(self, obs, act, rew, next_obs, info) -> np.ndarray:  # type: ignore[override]
        return self._scaled(info)


class Agent(ABC):
    """What the runner calls. One instance acts in one env at a time.

    Per episode: :meth:`begin_episode`, then per step :meth:`act`, ``env.step``, :meth:`observe`,
    :meth:`update`. ``act(explore=True)`` returns uniform random actions until the agent's
    ``learning_starts``; evaluation calls ``act(explore=False)``, which is deterministic.
    """

    name: ClassVar[str]

    @abstractmethod
    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None: ...

    @abstractmethod
    def act(self, explore: bool = True) -> np.ndarray: ...

    @abstractmethod
    def observe(
        self,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
        learn: bool = True,
    ) -> None: ...

    @abstractmethod
    def update(self) -> None:
        """Gradient steps due after the latest transition (none before learning starts)."""

    @abstractmethod
    def stats(self) -> dict[str, float]:
        """Latest training statistics, namespaced (``train/critic_loss``); may sync tensors."""

    @abstractmethod
    def state_dict(self) -> dict[str, Any]: ...

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def save_artifacts(self, run_dir: Path) -> None:
        """Write files a run folder should hold besides checkpoints (e.g. a fitted TDE)."""
        del run_dir

    def numerics(self) -> dict[str, Any]:
        """What the agent's update really computes in (e.g. ``{"sac.hidden_matmuls": "fp32"}``),
        for the run's provenance; empty where there is nothing to choose."""
        return {}


@dataclass(frozen=True)
class AgentBuild:
    """Everything an agent factory may need.

    ``config`` holds the agent's own config sections only (``config.sac``, ``config.lilac``: those
    it registered), ``total_steps`` the run's length, ``make_env`` makes a fresh env of the run's
    kind (e.g. for TDE's fixed-task data collection), ``run_dir`` is the run folder when there is
    one (artifacts such as a fitted TDE live there). :meth:`of` builds it from a run's config.
    """

    spec: SpaceSpec
    config: Any
    seed: int
    make_env: Callable[[], gym.Env] | None = None
    run_dir: Path | None = None
    total_steps: int | None = None
    device: str = "cpu"

    @classmethod
    def of(cls, agent: str, spec: SpaceSpec, run_config: Any, seed: int,
           make_env: Callable[[], gym.Env] | None = None, run_dir: Path | None = None) -> AgentBuild:
        """The build of ``agent`` from a run's config: its own sections, the run's total steps."""
        sections = types.SimpleNamespace(**{s: getattr(run_config, s) for s in AGENT_SECTIONS.get(agent, ())})
        return cls(spec, sections, seed, make_env, run_dir, total_steps=int(run_config.train.steps),
                   device=str(getattr(run_config.train, "device", "cpu")))


AgentFactory = Callable[[AgentBuild], Agent]
AGENTS: dict[str, AgentFactory] = {}
AGENT_SECTIONS: dict[str, tuple[str, ...]] = {}
"""The config sections each agent reads (what its run's ``config.toml`` holds besides env, train)."""
CONFIG_SECTIONS: dict[str, type] = {}
"""Every registered config section: name -> dataclass (``RunConfig`` is assembled from these)."""
RESERVED_SECTIONS = ("agent", "env", "train")


def register_config(section: str, cls: type) -> None:
    """Make ``[section]`` a table of the run config, read into dataclass ``cls``. Agents sharing a
    section (all SAC-based agents read ``sac``) register the same class; another one is an error."""
    if section in RESERVED_SECTIONS or not section.isidentifier():
        raise ValueError(f"config section name {section!r} is reserved or not an identifier")
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"config section {section!r} must be a dataclass, got {cls!r}")
    if CONFIG_SECTIONS.setdefault(section, cls) is not cls:
        raise ValueError(f"config section {section!r} is already registered as {CONFIG_SECTIONS[section]!r}")


def register_agent(name: str, factory: AgentFactory, config: dict[str, type] | None = None) -> None:
    """Make ``--agent NAME`` build an agent with ``factory(AgentBuild)``; the runner needs no change.

    ``config`` maps the config sections the agent reads to their dataclasses (e.g.
    ``{"sac": SACConfig, "lilac": LILACConfig}``); each is registered with :func:`register_config`,
    so ``[lilac]`` in a config file and ``build.config.lilac`` in the factory just work.
    """
    for section, cls in (config or {}).items():
        register_config(section, cls)
    AGENTS[name] = factory
    AGENT_SECTIONS[name] = tuple(config or {})


class Pack(Protocol):
    """Several seeds of one agent kind in one process: ``agents[k]`` is seed ``k``'s agent (it acts
    in its own env and keeps its own state, as a single run's agent does), and ``update()``, called
    once after every seed's step, takes all their due gradient steps together."""


    agents: list[Agent]

    def update(self) -> list[tuple[Agent, str]]:
        """All seeds' due gradient steps; returns the seeds that failed in them, and why."""
        ...

    def drop(self, agent: Agent) -> None:
        """End a seed; the others go on exactly as before."""
        ...


PackFactory = Callable[[AgentBuild, list[int]], Pack]
PACKS: dict[str, PackFactory] = {}
"""The agents that train several seeds as one pack (``nsrl train --seeds``)."""
PACK_MEMORY: dict[str, Callable[[AgentBuild], dict[str, int]]] = {}
"""Bytes one seed of a pack holds, by part (``{"replay buffer": ..., "networks": ...}``)."""


def register_pack(name: str, factory: PackFactory, memory: Callable[[AgentBuild], dict[str, int]]) -> None:
    """Make ``--agent NAME --seeds ...`` build ``factory(AgentBuild, seeds)`` (``build.seed`` is the
    first seed's); ``memory(build)`` tells what one seed holds, so that a pack too big for the
    machine is refused before it is built."""
    if name not in AGENTS:
        raise ValueError(f"register agent {name!r} before its pack")
    PACKS[name] = factory
    PACK_MEMORY[name] = memory


def make_pack(name: str, build: AgentBuild, seeds: list[int]) -> Pack:
    if name not in PACKS:
        raise UsageError(f"agent {name!r} does not train in packs yet ({', '.join(PACKS)} do); train its"
                         " seeds one run each (nsrl sweep does)")
    return PACKS[name](build, seeds)


def make_agent(name: str, build: AgentBuild) -> Agent:
    if name not in AGENTS:
        raise UsageError(f"unknown agent {name!r}; choose from {', '.join(sorted(AGENTS))}")
    return AGENTS[name](build)
