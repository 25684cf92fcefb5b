"""Agents: the interface, SAC and its variants, and the registry ``--agent NAME`` looks up.

Every agent nsrl ships is registered here, explicitly; a new one registers itself with
:func:`register_agent` and the runner needs no change.
"""

from nsrl.agents.base import AGENTS, Agent, AgentBuild, Context, SpaceSpec, make_agent, register_agent
from nsrl.agents.sac import OracleAgent, SACAgent, SACConfig
from nsrl.agents.tde_ogd import OGDConfig, TDEAgent, TDEAgentConfig

register_agent("sac", lambda b: SACAgent(b.spec, b.config.sac, b.seed))
register_agent("oracle", lambda b: OracleAgent(b.spec, b.config.sac, b.seed))
register_agent("tde-ogd", lambda b: TDEAgent(b, "tde-ogd", cyclegan=True, ogd=True))
register_agent("tde", lambda b: TDEAgent(b, "tde", cyclegan=True, ogd=False))
register_agent("te-ogd", lambda b: TDEAgent(b, "te-ogd", cyclegan=False, ogd=True))

__all__ = [
    "AGENTS",
    "Agent",
    "AgentBuild",
    "Context",
    "OGDConfig",
    "OracleAgent",
    "SACAgent",
    "SACConfig",
    "SpaceSpec",
    "TDEAgent",
    "TDEAgentConfig",
    "make_agent",
    "register_agent",
]
