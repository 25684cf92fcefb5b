"""Contrasts pair runs by seed: every agent's run at seed ``s`` lives through the same hidden-process
trajectory, because the process draws from a generator of its own (seeded by the run's seed at the
first reset), one value per env step whatever the actions, and the TDE agents fit and refit on
fresh envs of their own, never on the training env."""

import gymnasium as gym
import numpy as np

import nsrl
from nsrl.envs import make_env


class Recorder(gym.Wrapper):
    """Keeps ``info["hidden"]`` of every step."""

    def __init__(self, env: gym.Env, log: list) -> None:
        super().__init__(env)
        self.hidden: list[np.ndarray] = []
        log.append(self.hidden)

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self.hidden.append(np.array(info["hidden"]))
        return obs, r, term, trunc, info


def trajectory(agent: str, seed: int, tmp_path, steps: int = 600, **sections) -> np.ndarray:
    envs: list[list[np.ndarray]] = []

    def make():
        return Recorder(make_env("nsrl/Nav2D-v0", dynamics="high", uncertainty="mid"), envs)

    nsrl.train(make, agent=agent, steps=steps, seed=seed, out=tmp_path / f"{agent}-{seed}",
               train={"eval_every": 0, "checkpoint_every": 10**6},
               sac={"hidden_sizes": [32, 32], "batch_size": 32, "learning_starts": 100}, **sections)
    (train,) = [h for h in envs if len(h) == steps]  # the training env (fits and the smoke test step less)
    return np.stack(train)


def test_every_agent_at_a_seed_sees_the_same_hidden_trajectory(tmp_path):
    tiny_tde = {"fit": {"fits": 1, "tasks": 3, "transitions": 50, "gan_steps": 5, "ae_steps": 5},
                "refit_at": [300], "refit_tasks": 2, "refit_transitions": 40, "refit_ae_steps": 5}
    sac = trajectory("sac", 5, tmp_path)
    assert len(np.unique(sac, axis=0)) > 10  # it moves (dynamics high: about 60 changes)
    assert np.array_equal(trajectory("oracle", 5, tmp_path), sac)
    assert np.array_equal(trajectory("tde-ogd", 5, tmp_path, tde=tiny_tde), sac)  # a refit at step 300
    assert not np.array_equal(trajectory("sac", 6, tmp_path), sac)  # another seed, another trajectory
