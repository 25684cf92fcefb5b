"""Algorithm 1's data: transitions of N fixed tasks under a uniform random policy.

A transition is the vector ``tau = concat(s, a, r, s')`` (float32; observations flattened, a
discrete action one-hot). Tasks are drawn uniformly over the hidden-parameter bounds by
``env.sample_tasks`` and pinned with ``env.set_task``; within a task the env is reset whenever an
episode ends, so one task's M transitions may span many episodes. The env steps taken are counted
(``env_steps``) so that TDE's interaction cost can be reported next to the RL agent's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from nsrl.envs.nonstationary import NonStationary, find_nonstationary
from nsrl.errors import UsageError
from nsrl.rollout import RandomActor, Rollout, Transition

EnvSource = gym.Env | Callable[[], gym.Env]


@dataclass
class TaskData:
    """Per-task transition arrays and the true hidden values behind them.

    Attributes:
        tau_NMT: transitions, shape ``(tasks, transitions, tau_dim)``, float32.
        tasks_NH: the fixed hidden value of each task, shape ``(tasks, hidden_dim)``.
        hidden_names: names of the hidden parameters (columns of ``tasks_NH``).
        obs_dim, act_dim: sizes of ``s`` and ``a`` inside ``tau``.
        discrete: whether ``a`` is a one-hot discrete action.
        env_steps: env steps taken to collect the data.
    """

    tau_NMT: np.ndarray
    tasks_NH: np.ndarray
    hidden_names: tuple[str, ...]
    obs_dim: int
    act_dim: int
    discrete: bool
    env_steps: int

    @property
    def n_tasks(self) -> int:
        return self.tau_NMT.shape[0]


def as_nonstationary(env: EnvSource) -> NonStationary:
    """The env (or what the factory makes), or the nsrl :class:`NonStationary` it wraps.

    Outer wrappers (e.g. those ``gym.make("nsrl/Nav2D-v0")`` adds) are skipped: TDE's data are
    collected on the non-stationary env itself, whose tasks it pins.
    """
    made = env() if callable(env) and not isinstance(env, gym.Env) else env
    found = find_nonstationary(made)
    if found is None:
        raise UsageError(
            "TDE needs a non-stationary env with fixed tasks (nsrl.make_env(...) or NonStationary(...)),"
            f" got {type(made).__name__}"
        )
    return found


def space_dims(env: gym.Env) -> tuple[int, int, bool]:
    """``(obs_dim, act_dim, discrete)`` of an env TDE can handle: Box observations, Box/Discrete actions."""
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, gym.spaces.Box):
        raise UsageError(f"TDE needs a Box observation space, got {type(obs_space).__name__}")
    obs_dim = int(np.prod(obs_space.shape))
    if isinstance(act_space, gym.spaces.Box):
        return obs_dim, int(np.prod(act_space.shape)), False
    if isinstance(act_space, gym.spaces.Discrete):
        return obs_dim, int(act_space.n), True
    raise UsageError(f"TDE needs a Box or Discrete action space, got {type(act_space).__name__}")


def _action_vector(a: Any, act_dim: int, discrete: bool) -> np.ndarray:
    if discrete:
        one_hot = np.zeros(act_dim, dtype=np.float32)
        one_hot[int(a)] = 1.0
        return one_hot
    return np.asarray(a, dtype=np.float32).reshape(-1)


def random_transitions(
    env: NonStationary, transitions: int, seed: int, episode_steps: int | None = None,
    before_step: Callable[[], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``transitions`` random-policy transitions from ``reset(seed)``, resetting at episode ends.

    Returns ``tau_MT`` (float32), the hidden value each transition ran under ``hidden_MH``, and
    ``starts_M`` (where episodes begin). ``episode_steps`` cuts episodes short (a reset after that
    many steps), see ``TDEConfig``. Whether the task is pinned is the caller's choice;
    ``before_step()``, if given, is called before each step (e.g. a :class:`TaskSwitcher`).
    """
    obs_dim, act_dim, discrete = space_dims(env)
    env.action_space.seed(seed)
    out = np.empty((transitions, 2 * obs_dim + act_dim + 1), dtype=np.float32)
    hidden = np.empty((transitions, len(env.hidden_names)), dtype=np.float64)
    starts = np.zeros(transitions, dtype=bool)
    row = [0]

    def pin_then_read_hidden() -> None:
        if before_step is not None:
            before_step()
        hidden[row[0]] = env.process.value.astype(np.float32)  # info["hidden"]; also right after a switch

    roll = Rollout(RandomActor(env), env, explore=True, learn=False, before_step=pin_then_read_hidden)
    roll.reset(seed=seed)
    for m in range(transitions):
        row[0] = m
        starts[m] = roll.episode_length == 0
        t = roll.step()
        out[m] = transition_row(t, obs_dim, act_dim, discrete)
        if t.done or (episode_steps is not None and roll.episode_length >= episode_steps):
            roll.reset()
    return out, hidden, starts


def transition_row(t: Transition, obs_dim: int, act_dim: int, discrete: bool) -> np.ndarray:
    """``tau = (s, a, r, s')`` of one step as TDE reads it (float32; a Discrete action one-hot)."""
    row = np.empty(2 * obs_dim + act_dim + 1, dtype=np.float32)
    row[:obs_dim] = np.asarray(t.obs, dtype=np.float32).reshape(-1)
    row[obs_dim : obs_dim + act_dim] = _action_vector(t.action, act_dim, discrete)
    row[obs_dim + act_dim] = t.reward
    row[obs_dim + act_dim + 1 :] = np.asarray(t.next_obs, dtype=np.float32).reshape(-1)
    return row


def collect_task(
    env: NonStationary, task_H: np.ndarray, transitions: int, seed: int, episode_steps: int | None = None
) -> np.ndarray:
    """``transitions`` random-policy transitions under the fixed task ``task_H``, shape ``(M, T)``."""
    env.set_task(task_H)
    return random_transitions(env, transitions, seed, episode_steps)[0]


class TaskSwitcher:
    """Collects N fixed tasks in one stream that switches between them (not in the paper).

    Before each step, with probability ``switch_prob`` (and always once the current task has its
    ``per_task`` transitions) the env's task is pinned to another task, drawn uniformly from those
    still short of transitions. The step then runs under the new task while its ``s`` still shows
    the old one, as after a change of the env's own moving process; so the fit sees the states of
    a changing env, labelled by the simulator's fixed tasks as Algorithm 1 needs. Every task gets
    exactly ``per_task`` transitions (``N * per_task`` steps in all).
    """

    def __init__(self, env: NonStationary, tasks_NH: np.ndarray, per_task: int, switch_prob: float,
                 seed: int) -> None:
        if not 0 < switch_prob <= 1:
            raise UsageError(f"task_switch_prob must be in (0, 1], got {switch_prob!r}")
        self.env, self.tasks_NH = env, tasks_NH
        self.per_task, self.switch_prob = per_task, float(switch_prob)
        self.rng = np.random.default_rng([int(seed), 0x5717])
        self.counts = np.zeros(len(tasks_NH), dtype=np.int64)
        self.order: list[int] = []
        self.current = -1

    def before_step(self) -> None:
        """Maybe switch; then book the coming step to the current task."""
        full = self.current < 0 or self.counts[self.current] >= self.per_task
        if full or self.rng.random() < self.switch_prob:
            open_tasks = np.flatnonzero(self.counts < self.per_task)
            if len(open_tasks) == 0:
                raise RuntimeError("every task already has its transitions")
            new = int(self.rng.choice(open_tasks))
            if new != self.current:
                self.env.set_task(self.tasks_NH[new])
            self.current = new
        self.counts[self.current] += 1
        self.order.append(self.current)

    def start(self) -> None:
        """Pin a first task before the stream's reset (so the reset already runs under a task)."""
        self.current = int(self.rng.integers(len(self.tasks_NH)))
        self.env.set_task(self.tasks_NH[self.current])

    def bucket(self, tau_ST: np.ndarray) -> np.ndarray:
        """The stream's transitions sorted by task: shape ``(N, per_task, T)``."""
        order = np.asarray(self.order)
        if len(order) != len(tau_ST):
            raise RuntimeError(f"{len(tau_ST)} transitions but {len(order)} booked steps")
        return np.stack([tau_ST[order == i] for i in range(len(self.tasks_NH))])


TASK_SAMPLINGS = ("uniform", "stratified")


def draw_tasks(ns: NonStationary, n_tasks: int, rng: np.random.Generator, sampling: str = "uniform"
               ) -> np.ndarray:
    """``n_tasks`` fixed tasks over the hidden bounds, shape ``(n_tasks, dim)``: ``uniform`` (i.i.d.,
    Algorithm 1 as written) or ``stratified`` (a Latin hypercube, optimised for space filling: each
    task is still uniform over the bounds, but together they leave no large region of the hidden
    space without a task, where a fit's ``v`` would have to extrapolate)."""
    if sampling == "uniform":
        return np.asarray(ns.sample_tasks(n_tasks, rng), dtype=np.float64).reshape(n_tasks, -1)
    if sampling != "stratified":
        raise UsageError(f"task sampling must be one of {'|'.join(TASK_SAMPLINGS)}, got {sampling!r}")
    from scipy.stats import qmc

    lo, hi = ns.hidden_low.astype(np.float64), ns.hidden_high.astype(np.float64)
    unit = qmc.LatinHypercube(d=len(lo), optimization="random-cd", seed=rng).random(n_tasks)
    return lo + (hi - lo) * unit


def collect_task_data(
    env: EnvSource,
    n_tasks: int,
    transitions: int,
    seed: int,
    tasks_NH: np.ndarray | None = None,
    on_task: Callable[[int], None] | None = None,
    episode_steps: int | None = None,
    switch_prob: float = 0.0,
    sampling: str = "uniform",
) -> TaskData:
    """Algorithm 1's first loop: ``n_tasks`` tasks (drawn by :func:`draw_tasks` unless given), M
    transitions each.

    ``on_task(i)`` is called after task ``i`` is collected (progress). The env is left with its
    task pinned to the last one; call ``env.set_task(None)`` to free it. With ``switch_prob > 0``
    the tasks are collected in one stream that switches between them (:class:`TaskSwitcher`).
    """
    ns = as_nonstationary(env)
    if not ns.hidden_names:
        raise UsageError("TDE needs an env with a hidden parameter; name one with --hidden NAME=LOW:HIGH")
    if n_tasks < 2:
        raise UsageError(f"TDE needs at least 2 tasks to pair, got {n_tasks}")
    if transitions < 2:
        raise UsageError(f"TDE needs at least 2 transitions per task, got {transitions}")
    obs_dim, act_dim, discrete = space_dims(ns)
    rng = np.random.default_rng([int(seed), 0x7DE])
    if tasks_NH is None:
        tasks_NH = draw_tasks(ns, n_tasks, rng, sampling)
    seeds = rng.integers(0, 2**31 - 1, size=n_tasks)
    tasks_NH = np.asarray(tasks_NH, dtype=np.float64).reshape(n_tasks, -1)
    if switch_prob > 0:
        switcher = TaskSwitcher(ns, tasks_NH, transitions, switch_prob, int(seeds[0]))
        switcher.start()
        tau_ST, _, _ = random_transitions(ns, n_tasks * transitions, int(seeds[0]), episode_steps,
                                          switcher.before_step)
        tau_NMT = switcher.bucket(tau_ST)
        if on_task is not None:
            for i in range(n_tasks):
                on_task(i)
    else:
        per_task = []
        for i in range(n_tasks):
            per_task.append(collect_task(ns, tasks_NH[i], transitions, int(seeds[i]), episode_steps))
            if on_task is not None:
                on_task(i)
        tau_NMT = np.stack(per_task)
    return TaskData(
        tau_NMT=tau_NMT, tasks_NH=tasks_NH, hidden_names=ns.hidden_names,
        obs_dim=obs_dim, act_dim=act_dim, discrete=discrete, env_steps=n_tasks * transitions,
    )


#: ``policy(env, transitions, seed, before_step) -> tau_MT``: transitions of some policy in
#: ``env`` from ``env.reset(seed=seed)``, resetting at episode ends, calling ``before_step()``
#: (if given) before each step; the caller pins the tasks.
PolicyRollout = Callable[[gym.Env, int, int, Callable[[], None] | None], np.ndarray]


def collect_policy_task_data(
    make_env: Callable[[], gym.Env], n_tasks: int, transitions: int, seed: int, policy: PolicyRollout,
    switch_prob: float = 0.0, sampling: str = "uniform",
) -> TaskData:
    """Like :func:`collect_task_data`, but the transitions of each fixed task come from ``policy``
    (e.g. an agent's current policy) instead of uniform random actions.

    One fresh env from ``make_env`` serves every task; the policy steps it through its outer
    wrappers (so it sees the observations it was trained on), and the task is pinned on the
    :class:`NonStationary` inside. The env is closed afterwards.
    """
    env = make_env()
    try:
        ns = as_nonstationary(env)
        if not ns.hidden_names:
            raise UsageError("TDE needs an env with a hidden parameter; name one with --hidden NAME=LOW:HIGH")
        obs_dim, act_dim, discrete = space_dims(ns)
        rng = np.random.default_rng([int(seed), 0x7DE, 0x90])
        tasks_NH = draw_tasks(ns, n_tasks, rng, sampling)
        seeds = rng.integers(0, 2**31 - 1, size=n_tasks)
        if switch_prob > 0:
            switcher = TaskSwitcher(ns, tasks_NH, transitions, switch_prob, int(seeds[0]))
            switcher.start()
            tau_NMT = switcher.bucket(policy(env, n_tasks * transitions, int(seeds[0]), switcher.before_step))
        else:
            per_task = []
            for i in range(n_tasks):
                ns.set_task(tasks_NH[i])
                per_task.append(policy(env, transitions, int(seeds[i]), None))
            tau_NMT = np.stack(per_task)
        ns.set_task(None)
    finally:
        env.close()
    return TaskData(
        tau_NMT=tau_NMT, tasks_NH=tasks_NH, hidden_names=ns.hidden_names,
        obs_dim=obs_dim, act_dim=act_dim, discrete=discrete, env_steps=n_tasks * transitions,
    )
