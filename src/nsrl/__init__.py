"""nsrl: reinforcement learning in non-stationary environments."""

from nsrl import envs  # noqa: F401  (registers the nsrl/ env ids with gymnasium)

__version__ = "0.1.0"
