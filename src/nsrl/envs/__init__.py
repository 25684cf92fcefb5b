"""Non-stationary environments: the hidden process, the wrapper, and nsrl's own envs."""

from nsrl.envs.hidden import (
    DYNAMICS_PRESETS,
    UNCERTAINTY_PRESETS,
    HiddenParam,
    HiddenProcess,
    parse_hidden_spec,
)
from nsrl.envs.nonstationary import NonStationary
from nsrl.envs.registration import NSRL_ENVS, make_env, register_envs

register_envs()

__all__ = [
    "DYNAMICS_PRESETS",
    "NSRL_ENVS",
    "UNCERTAINTY_PRESETS",
    "HiddenParam",
    "HiddenProcess",
    "NonStationary",
    "make_env",
    "parse_hidden_spec",
    "register_envs",
]
