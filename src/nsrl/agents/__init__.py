"""Agents: the interface, SAC and its variants. Importing registers the agent names."""

from nsrl.agents.base import AGENTS, Agent, AgentBuild, Context, EnvSpec, make_agent, register_agent
from nsrl.agents.sac import OracleAgent, SACAgent, SACConfig

__all__ = [
    "AGENTS",
    "Agent",
    "AgentBuild",
    "Context",
    "EnvSpec",
    "OracleAgent",
    "SACAgent",
    "SACConfig",
    "make_agent",
    "register_agent",
]
