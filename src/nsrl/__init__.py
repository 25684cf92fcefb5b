"""nsrl: reinforcement learning in non-stationary environments.

Quick start::

    import nsrl
    run = nsrl.train("nsrl/Nav2D-v0", agent="oracle", steps=20_000, out="runs/nav",
                     env={"uncertainty": "high", "dynamics": "high"})
    print(nsrl.evaluate(run, episodes=10))
"""

from nsrl import envs  # noqa: F401  (registers the nsrl/ env ids with gymnasium)
from nsrl.api import evaluate, resume, train
from nsrl.envs import HiddenParam, NonStationary, make_env

__version__ = "0.1.0"
__all__ = ["HiddenParam", "NonStationary", "__version__", "evaluate", "make_env", "resume", "train"]
