"""Agents: the interface, SAC and its variants, and the registry ``--agent NAME`` looks up.

Every agent nsrl ships is registered here, explicitly; a new one registers itself with
:func:`register_agent` and the runner needs no change.
"""

from collections.abc import Callable
from dataclasses import replace

from nsrl.agents.base import (
    AGENT_SECTIONS,
    AGENTS,
    CONFIG_SECTIONS,
    PACK_MEMORY,
    PACKS,
    Agent,
    AgentBuild,
    Context,
    NoContext,
    OracleContext,
    SpaceSpec,
    make_agent,
    make_pack,
    register_agent,
    register_config,
    register_pack,
)
from nsrl.agents.baselines.lilac import LILACAgent, LILACConfig
from nsrl.agents.baselines.recurrent import RecurrentConfig, RecurrentSACAgent
from nsrl.agents.baselines.slac import SLACAgent, SLACConfig
from nsrl.agents.sac import OracleAgent, SACAgent, SACConfig, SACPack, memory_per_seed, weights_per_seed
from nsrl.agents.tde_ogd import OGDConfig, TDEAgent, TDEAgentConfig, ogd_optimizer

_SAC = {"sac": SACConfig}
_TDE = {"sac": SACConfig, "tde": TDEAgentConfig}
_TDE_OGD = {**_TDE, "ogd": OGDConfig}
register_agent("sac", lambda b: SACAgent(b.spec, b.config.sac, b.seed, total_steps=b.total_steps,
                                         device=b.device), _SAC)
register_agent("oracle", lambda b: OracleAgent(b.spec, b.config.sac, b.seed, total_steps=b.total_steps,
                                               device=b.device), _SAC)


def _sac_memory(extra: Callable[[SpaceSpec], int]) -> Callable[[AgentBuild], dict[str, int]]:
    """What a seed of a SAC pack holds, ``extra(spec)`` the size of its context."""
    def memory(b: AgentBuild) -> dict[str, int]:
        return memory_per_seed(b.spec.obs_dim + extra(b.spec), b.spec.act_dim, b.config.sac, b.total_steps)
    return memory


def _oracle_pack(b: AgentBuild, seeds: list[int]) -> SACPack:
    return SACPack(b.spec, b.config.sac, seeds, lambda: OracleContext(b.spec), b.total_steps, b.device)


def _sac_pack(b: AgentBuild, seeds: list[int]) -> SACPack:
    return SACPack(b.spec, b.config.sac, seeds, NoContext, b.total_steps, b.device)


register_pack("sac", _sac_pack, _sac_memory(lambda spec: 0))
register_pack("oracle", _oracle_pack, _sac_memory(lambda spec: len(spec.hidden_names)))
register_agent("tde-ogd", lambda b: TDEAgent(b, "tde-ogd", cyclegan=True, ogd=True), _TDE_OGD)
register_agent("tde", lambda b: TDEAgent(b, "tde", cyclegan=True, ogd=False), _TDE)
register_agent("te-ogd", lambda b: TDEAgent(b, "te-ogd", cyclegan=False, ogd=True), _TDE_OGD)


def _tde_pack(name: str, cyclegan: bool, ogd: bool) -> Callable[[AgentBuild, list[int]], SACPack]:
    """A pack of TDE agents: each seed fits (or loads) its own TDE, one after another, then the
    seeds learn in one learner, with OGD's window per seed (PackOGD)."""
    def factory(b: AgentBuild, seeds: list[int]) -> SACPack:
        opt = (lambda n: ogd_optimizer(b.config.ogd, n)) if ogd else None
        return SACPack(b.spec, b.config.sac, seeds, device=b.device, make_optimizer=opt,
                       member=lambda seed, pack: TDEAgent(replace(b, seed=seed), name, cyclegan, ogd, pack))
    return factory


def _tde_memory(ogd: bool) -> Callable[[AgentBuild], dict[str, int]]:
    """A TDE seed's bytes: SAC's on (s, v), and OGD's windows (actor's and critic's)."""
    def memory(b: AgentBuild) -> dict[str, int]:
        in_dim = b.spec.obs_dim + (b.config.tde.effective().fit.v_dim or len(b.spec.hidden_names))
        sac = memory_per_seed(in_dim, b.spec.act_dim, b.config.sac, b.total_steps)
        if not ogd:
            return sac
        width = 8 if b.config.ogd.dtype == "float64" else 4  # window rows, a scratch row, [g; pending]
        rows = b.config.ogd.window + 3
        weights = sum(weights_per_seed(in_dim, b.spec.act_dim, b.config.sac))
        return {**sac, "ogd windows": rows * weights * width}
    return memory


for _name, _gan, _ogd in (("tde-ogd", True, True), ("tde", True, False), ("te-ogd", False, True)):
    register_pack(_name, _tde_pack(_name, _gan, _ogd), _tde_memory(_ogd))
register_agent("lilac", lambda b: LILACAgent(b.spec, b.config.sac, b.config.lilac, b.seed),
               {"sac": SACConfig, "lilac": LILACConfig})
def _run_steps(b: AgentBuild) -> int:
    if b.total_steps is None:
        raise ValueError("slac needs the run's total steps: build its AgentBuild with AgentBuild.of(...)")
    return b.total_steps


register_agent("slac", lambda b: SLACAgent(b.spec, b.config.sac, b.config.slac, b.seed, _run_steps(b)),
               {"sac": SACConfig, "slac": SLACConfig})
register_agent("lstm-sac", lambda b: RecurrentSACAgent(b.spec, b.config.sac, b.config.recurrent, b.seed),
               {"sac": SACConfig, "recurrent": RecurrentConfig})

__all__ = [
    "AGENTS",
    "AGENT_SECTIONS",
    "CONFIG_SECTIONS",
    "PACKS",
    "PACK_MEMORY",
    "Agent",
    "AgentBuild",
    "Context",
    "LILACAgent",
    "LILACConfig",
    "OGDConfig",
    "OracleAgent",
    "RecurrentConfig",
    "RecurrentSACAgent",
    "SACAgent",
    "SACConfig",
    "SACPack",
    "SLACAgent",
    "SLACConfig",
    "SpaceSpec",
    "TDEAgent",
    "TDEAgentConfig",
    "make_agent",
    "make_pack",
    "register_agent",
    "register_config",
    "register_pack",
]
