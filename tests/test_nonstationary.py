"""The non-stationary wrapper and make_env on a plain gymnasium env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from nsrl.envs import make_env
from nsrl.errors import UsageError


def pendulum(**kw):
    return make_env("Pendulum-v1", hidden=["m=0.5:2.0", "g=8:12"], **kw)


def test_wrapped_gymnasium_env_passes_check_env():
    check_env(pendulum(dynamics="high").unwrapped, skip_render_check=True)  # the base env
    check_env(pendulum(dynamics="high"), skip_render_check=True)


def test_hidden_value_is_applied_and_reported():
    env = pendulum(dynamics=1.0, uncertainty="high")
    _, info = env.reset(seed=3)
    assert info["hidden"].shape == (2,)
    for _ in range(20):
        _, _, _, _, info = env.step(env.action_space.sample())
        # the value in info is the one now in force in the base env
        assert env.unwrapped.m == pytest.approx(info["hidden"][0])
        assert env.unwrapped.g == pytest.approx(info["hidden"][1])
        assert 0.5 <= info["hidden"][0] <= 2.0 and 8 <= info["hidden"][1] <= 12


def test_hidden_value_changes_dynamics():
    def rollout(task):
        env = pendulum(task=task)
        env.reset(seed=0)
        return np.array([env.step(np.array([0.5]))[0] for _ in range(30)])

    assert np.allclose(rollout([1.0, 10.0]), rollout([1.0, 10.0]))
    assert not np.allclose(rollout([1.0, 10.0]), rollout([2.0, 8.0]))


def test_lifelong_by_default_and_reset_each_episode_option():
    env = pendulum(dynamics=0.0)
    v0 = env.reset(seed=1)[1]["hidden"]
    assert np.array_equal(env.reset()[1]["hidden"], v0)  # runs on across episodes
    env = pendulum(dynamics=0.0, reset_each_episode=True)
    v0 = env.reset(seed=1)[1]["hidden"]
    assert not np.array_equal(env.reset()[1]["hidden"], v0)


def test_different_seeds_give_different_tasks_and_fixed_task_stays():
    tasks = {tuple(pendulum(dynamics=0.0).reset(seed=s)[1]["hidden"]) for s in range(4)}
    assert len(tasks) == 4
    env = pendulum(dynamics=1.0, task=[1.5, 9.0])
    env.reset(seed=0)
    for _ in range(50):
        info = env.step(env.action_space.sample())[4]
    assert info["hidden"].tolist() == pytest.approx([1.5, 9.0])


def test_set_task_and_sample_tasks():
    env = pendulum(dynamics=1.0)
    env.reset(seed=0)
    tasks = env.sample_tasks(8, np.random.default_rng(0))
    assert tasks.shape == (8, 2)
    env.set_task(tasks[3])
    for _ in range(10):
        info = env.step(env.action_space.sample())[4]
    assert np.allclose(info["hidden"], tasks[3])
    env.set_task(None)
    changed = [env.step(env.action_space.sample())[4]["task_changed"] for _ in range(10)]
    assert any(changed)


def test_state_dict_round_trip_continues_identically():
    a = pendulum(dynamics="high", uncertainty="high")
    a.reset(seed=5)
    for _ in range(7):
        a.step(np.zeros(1))
    state = a.state_dict()
    b = pendulum(dynamics="high", uncertainty="high")
    b.reset(seed=99)
    b.load_state_dict(state)
    va = [a.step(np.zeros(1))[4]["hidden"] for _ in range(50)]
    vb = [b.step(np.zeros(1))[4]["hidden"] for _ in range(50)]
    assert np.array_equal(np.array(va), np.array(vb))


@pytest.mark.parametrize(
    ("hidden", "match"),
    [
        (["nosuch=0:1"], "no attribute 'nosuch'"),
        (["m=2:1"], "empty range"),
        (["m"], "NAME=LOW:HIGH"),
        (["render_mode=0:1"], "not a number"),
        (["max_speed=1:9"], "is an integer"),
    ],
)
def test_bad_hidden_for_gymnasium_env(hidden, match):
    with pytest.raises(UsageError, match=match):
        make_env("Pendulum-v1", hidden=hidden)


def test_unknown_env_and_bad_kwarg():
    with pytest.raises(UsageError, match="unknown env"):
        make_env("NoSuchEnv-v9", hidden=["m=0:1"])
    with pytest.raises(UsageError, match="bad keyword"):
        make_env("Pendulum-v1", hidden=["m=0.5:2"], env_kwargs={"bogus": 1})


def test_gym_make_of_an_nsrl_id_passes_process_kwargs():
    env = gym.make("nsrl/Nav2D-v0", uncertainty="high", dynamics=0.25)
    proc = env.get_wrapper_attr("process")
    assert proc.rho == 0.0 and proc.change_prob == 0.25


def test_gymnasium_env_without_hidden_is_stationary():
    env = make_env("Pendulum-v1", uncertainty="high", dynamics="high")
    plain = gym.make("Pendulum-v1")
    obs, info = env.reset(seed=3)
    ref, _ = plain.reset(seed=3)
    assert env.hidden_names == () and info["hidden"].shape == (0,)
    np.testing.assert_array_equal(obs, ref)
    for _ in range(30):  # the same trajectory as the plain env, and never a task change
        a = np.array([0.7], dtype=np.float32)
        obs, _, _, _, info = env.step(a)
        ref, *_ = plain.step(a)
        np.testing.assert_array_equal(obs, ref)
        assert not info["task_changed"] and info["hidden"].shape == (0,)


def test_change_at_episode_moves_the_hidden_value_only_at_resets():
    env = pendulum(dynamics=0.5, change_at="episode")
    _, info = env.reset(seed=3)
    assert not info["task_changed"]
    per_episode, changes = [], 0
    for _ in range(200):
        values = {tuple(info["hidden"])}
        for _ in range(5):
            _, _, _, _, step_info = env.step(env.action_space.sample())
            assert not step_info["task_changed"]
            values.add(tuple(step_info["hidden"]))
        assert len(values) == 1  # constant within the episode
        per_episode.append(values.pop())
        _, info = env.reset()
        changes += bool(info["task_changed"])
        assert info["task_changed"] == (tuple(info["hidden"]) != per_episode[-1])
    assert 70 < changes < 130  # about change_prob (0.5) of the 200 resets
    stepwise = pendulum(dynamics=0.5)
    stepwise.reset(seed=3)
    assert sum(stepwise.step(stepwise.action_space.sample())[4]["task_changed"] for _ in range(100)) > 30


def test_change_at_is_checked_and_reaches_gym_make():
    with pytest.raises(UsageError, match=r"change_at must be one of step\|episode"):
        pendulum(change_at="sometimes")
    with pytest.raises(UsageError, match="reset_each_episode already redraws"):
        pendulum(change_at="episode", reset_each_episode=True)
    env = gym.make("nsrl/Nav2D-v0", change_at="episode", dynamics="high")
    env.reset(seed=0)
    hidden = set()
    for _ in range(30):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        hidden.add(tuple(info["hidden"]))
        if terminated or truncated:
            break
    assert len(hidden) == 1
