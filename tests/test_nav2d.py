"""The Box2D navigation env: API conformance, determinism, hidden parameters, episode ends."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from conftest import rollout
from gymnasium.utils.env_checker import check_env

from nsrl.envs import make_env
from nsrl.envs.nav2d import Nav2DEnv
from nsrl.errors import UsageError


def steer(env: Nav2DEnv, target: np.ndarray, steps: int = 400) -> tuple[bool, bool, dict]:
    """Thrust straight at ``target`` (world coordinates) until the episode ends."""
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step((target - env.pos).astype(np.float32))
        if terminated or truncated:
            return terminated, truncated, info
    raise AssertionError("the episode did not end")


def test_check_env_on_the_bare_and_the_made_env():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test, except that an env
        warnings.filterwarnings("ignore", message=".*not having a spec")  # built bare has no spec
        check_env(Nav2DEnv())
        check_env(Nav2DEnv(render_mode="rgb_array", num_obstacles=0, num_nearest=0))
        check_env(gym.make("nsrl/Nav2D-v0", num_obstacles=5).unwrapped)
        # The wrapper itself (what agents step): only the checker's "a wrapper is applied" note.
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        check_env(make_env("nsrl/Nav2D-v0", dynamics="high"), skip_render_check=True)


def test_spaces_and_layout():
    env = Nav2DEnv(num_nearest=3, num_rays=8)
    obs, _ = env.reset(seed=1)
    assert obs.shape == env.observation_space.shape == (8 + 6 + 5 * 3,)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    assert env.action_space.shape == (2,)
    assert obs[-1] == 1.0  # full energy at the start
    _, _, _, _, _ = env.step(np.zeros(2, dtype=np.float32))
    assert env._observe()[-1] == pytest.approx(1 - 1 / env.max_steps)


def test_same_seed_and_actions_give_identical_observations():
    actions = np.random.default_rng(0).uniform(-1, 1, size=(300, 2)).astype(np.float32)
    a, b = rollout(Nav2DEnv(), actions, seed=7), rollout(Nav2DEnv(), actions, seed=7)
    np.testing.assert_array_equal(a, b)
    c = rollout(Nav2DEnv(), actions, seed=8)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_made_env_is_deterministic_too():
    actions = np.random.default_rng(1).uniform(-1, 1, size=(200, 2)).astype(np.float32)
    runs = [rollout(make_env("nsrl/Nav2D-v0", dynamics="high", uncertainty="high"), actions, 3)
            for _ in range(2)]
    np.testing.assert_array_equal(*runs)


def test_rgb_array_frame():
    env = Nav2DEnv(render_mode="rgb_array", frame_size=128)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # walls, obstacles, goal, agent drawn
    assert Nav2DEnv().render() is None


def test_current_is_not_observed_but_changes_the_trajectory():
    actions = np.tile(np.array([[0.6, 0.2]], dtype=np.float32), (40, 1))

    def run(cx: float, cy: float) -> np.ndarray:
        env = Nav2DEnv(num_obstacles=3)
        env.set_hidden("current_x", cx)
        env.set_hidden("current_y", cy)
        return rollout(env, actions, seed=5)

    a, b, a2 = run(0.8, -0.5), run(-1.0, 0.3), run(0.8, -0.5)
    np.testing.assert_array_equal(a[0], b[0])  # the first observation says nothing of the current
    assert not np.allclose(a[1:], b[1:])  # but the current moves the agent
    np.testing.assert_array_equal(a, a2)  # and the same current gives the same trajectory


def test_hidden_value_is_read_at_every_step():
    env = Nav2DEnv(num_obstacles=0)
    env.reset(seed=0)
    start = env.pos.copy()
    for _ in range(10):
        env.step(np.zeros(2, dtype=np.float32))
    assert np.allclose(env.pos, start)  # no current (the default middle) and no thrust: no motion
    env.set_hidden("current_y", 1.0)
    for _ in range(10):
        env.step(np.zeros(2, dtype=np.float32))
    assert env.pos[1] > start[1] + 0.2 and env.pos[0] == pytest.approx(start[0])


def test_other_hidden_parameters_act():
    env = Nav2DEnv(num_obstacles=0)
    env.reset(seed=0)
    goal = env.goal.copy()
    env.set_hidden("goal_drift_x", 0.2)
    env.step(np.zeros(2, dtype=np.float32))
    assert env.goal[0] == pytest.approx(min(goal[0] + 0.02, env.arena_size - 1.0))
    speeds = []
    for friction in (0.5, 1.0):
        env.reset(seed=0)
        env.set_hidden("friction", friction)
        for _ in range(100):
            env.step(np.array([1.0, 0.0], dtype=np.float32))
        speeds.append(env.vel[0])
    assert speeds[0] > speeds[1] > 0  # less drag, higher top speed


def test_defaults_and_the_wrapper_use_the_hidden_ranges():
    env = Nav2DEnv()
    for name, (low, high) in Nav2DEnv.HIDDEN_PARAMS.items():
        assert getattr(env, name) == pytest.approx((low + high) / 2)
    made = make_env("nsrl/Nav2D-v0", dynamics=1.0, uncertainty="high")
    assert made.hidden_names == Nav2DEnv.DEFAULT_HIDDEN == ("current_x", "current_y")
    _, info = made.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = made.step(made.action_space.sample())
        assert made.unwrapped.current_x == pytest.approx(info["hidden"][0])


def test_truncation_at_max_steps_is_not_termination():
    env = Nav2DEnv(max_steps=5, num_obstacles=0)
    env.reset(seed=0)
    ends = [env.step(np.zeros(2, dtype=np.float32))[2:4] for _ in range(5)]
    assert ends[:-1] == [(False, False)] * 4
    assert ends[-1] == (False, True)


def test_reaching_the_goal_terminates_with_the_bonus():
    env = Nav2DEnv(num_obstacles=0)
    env.reset(seed=0)
    d0, total = env.dist, 0.0
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step((env.goal - env.pos).astype(np.float32))
        total += reward
        if terminated or truncated:
            break
    assert terminated and not truncated and info["is_success"] and info["collision"] is None
    assert total == pytest.approx(d0 - info["distance"] + 1.0, abs=1e-6)  # telescoping + bonus


def test_hitting_the_wall_terminates():
    env = Nav2DEnv(num_obstacles=0)
    env.reset(seed=0)
    env.goal = np.array([env.arena_size / 2, 1.0])  # out of the way
    terminated, truncated, info = steer(env, np.array([env.arena_size + 5.0, env.arena_size / 2]))
    assert terminated and not truncated
    assert info["collision"] == "wall" and not info["is_success"]


def test_hitting_an_obstacle_terminates():
    env = Nav2DEnv(num_obstacles=1, obstacle_speed=(0.0, 0.0), collision_penalty=2.0)
    env.reset(seed=0)
    target = env.obs_pos[0].copy()
    env.goal = 2 * env.pos - target  # behind the agent
    terminated, truncated, info = steer(env, target)
    assert terminated and not truncated and info["collision"] == "obstacle"


def test_obstacles_bounce_and_box2d_stays_in_sync():
    env = Nav2DEnv(num_obstacles=10, obstacle_speed=(1.0, 1.5), max_steps=2000)
    env.reset(seed=0)
    for _ in range(600):  # far enough to bounce off the walls many times
        env.step(np.zeros(2, dtype=np.float32))
    bodies = np.array([tuple(b.position) for b in env._obstacles])
    np.testing.assert_allclose(bodies, env.obs_pos, atol=1e-3)
    r = env.obstacle_radius
    assert np.all(env.obs_pos > r - 0.2) and np.all(env.obs_pos < env.arena_size - r + 0.2)


def test_lidar_sees_walls_and_obstacles():
    env = Nav2DEnv(num_obstacles=0, lidar_range=12.0, num_rays=4)
    env.reset(seed=0)
    np.testing.assert_allclose(env.lidar(), [10 / 12] * 4, rtol=1e-5)  # centre of a 20 m box
    env = Nav2DEnv(num_obstacles=1, obstacle_speed=(0.0, 0.0), num_rays=64)
    env.reset(seed=0)
    gap = np.linalg.norm(env.obs_pos[0] - env.pos) - env.obstacle_radius
    assert min(env.lidar()) * env.lidar_range == pytest.approx(gap, abs=0.05) or gap > env.lidar_range


def test_usage_errors():
    with pytest.raises(UsageError, match="unknown hidden parameter 'wind'"):
        Nav2DEnv().set_hidden("wind", 1.0)
    with pytest.raises(UsageError, match="finite"):
        Nav2DEnv().set_hidden("current_x", float("nan"))
    with pytest.raises(UsageError, match="num_obstacles"):
        Nav2DEnv(num_obstacles=-1)
    with pytest.raises(UsageError, match="max_steps"):
        Nav2DEnv(max_steps=0)
    with pytest.raises(UsageError, match="goal_distance"):
        Nav2DEnv(goal_distance=(5.0, 30.0))
    with pytest.raises(UsageError, match="obstacle_speed"):
        Nav2DEnv(obstacle_speed=(0.5, 0.1))
    with pytest.raises(UsageError, match="render_mode"):
        Nav2DEnv(render_mode="human")
    with pytest.raises(UsageError, match="bad keyword"):
        make_env("nsrl/Nav2D-v0", env_kwargs={"no_such_option": 1})
