"""Task decomposition embedding (TDE; paper, "Structure Learning for Task Decomposition", Algorithm 1).

A CycleGAN per task pair makes paired transitions (same ``(s, a)``, another task's ``(r, s')``);
an auto-encoder trained on them splits a transition ``tau = (s, a, r, s')`` into a
time-invariant ``u`` and a time-variant ``v``, the task embedding an agent consumes.

Example:
    >>> from nsrl import make_env
    >>> from nsrl.tde import TDEConfig, fit_tde, probe
    >>> env = make_env("Pendulum-v1", hidden=["g=5:15"])
    >>> model, report = fit_tde(env, TDEConfig(tasks=8, transitions=500), seed=0)  # doctest: +SKIP
    >>> model.infer_v(s, a, r, s2)  # doctest: +SKIP
"""

from nsrl.tde.config import TDEConfig
from nsrl.tde.data import TaskData, collect_task_data
from nsrl.tde.fit import fit_tde
from nsrl.tde.networks import TDEModel
from nsrl.tde.probe import probe

__all__ = ["TDEConfig", "TDEModel", "TaskData", "collect_task_data", "fit_tde", "probe"]
