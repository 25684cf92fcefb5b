"""The drone-in-wind env: API conformance, determinism, the hidden wind, episode ends, CLI smoke."""

import csv
import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from conftest import FAST, nsrl, rollout
from gymnasium.utils.env_checker import check_env

from nsrl.cli import main
from nsrl.envs import make_env
from nsrl.envs.drone import GRAVITY, DroneWindEnv, attitude
from nsrl.errors import UsageError

HOVER = np.zeros(3, dtype=np.float32)
DRONE = ["--env", "nsrl/DroneWind-v0"]




def fly_to(env: DroneWindEnv, target: np.ndarray, steps: int = 300) -> tuple[bool, bool, dict, float]:
    """Chase ``target`` (world coordinates) with a velocity-damped command until the episode ends."""
    total = 0.0
    for _ in range(steps):
        a = 0.8 * (target - env.pos) - 0.6 * env.vel
        _, reward, terminated, truncated, info = env.step(a.astype(np.float32))
        total += reward
        if terminated or truncated:
            return terminated, truncated, info, total
    raise AssertionError("the episode did not end")


def move_goal(env: DroneWindEnv, goal: np.ndarray) -> None:
    env.goal = np.asarray(goal, dtype=np.float64)
    env.dist = float(np.linalg.norm(env.goal - env.pos))  # the next reward counts from here


def test_check_env_on_the_bare_and_the_made_env():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test, except that an env
        warnings.filterwarnings("ignore", message=".*not having a spec")  # built bare has no spec
        check_env(DroneWindEnv())
        check_env(DroneWindEnv(render_mode="rgb_array", num_obstacles=3, num_moving=2, frame_size=64))
        check_env(DroneWindEnv(velocity="ground", num_obstacles=0))
        check_env(gym.make("nsrl/DroneWind-v0", num_obstacles=5).unwrapped)
        # The wrapper itself (what agents step): only the checker's "a wrapper is applied" note.
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        check_env(make_env("nsrl/DroneWind-v0", dynamics="high"), skip_render_check=True)


def test_spaces_and_layout():
    env = DroneWindEnv(num_rays=8)
    obs, _ = env.reset(seed=1)
    rays = 8 + 2 * 4 + 2
    assert obs.shape == env.observation_space.shape == (rays + 13,) and len(env.rays) == rays
    assert DroneWindEnv().observation_space.shape == (79,)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    assert env.action_space.shape == (3,)
    np.testing.assert_allclose(obs[rays + 3 : rays + 6], 0.0)  # at rest
    np.testing.assert_allclose(obs[rays + 6 : rays + 8], 0.0, atol=1e-7)  # level
    assert obs[rays + 8 : rays + 10] == pytest.approx([math.cos(env.yaw), math.sin(env.yaw)])
    np.testing.assert_allclose(obs[rays + 10 :], (env.goal - env.pos) / env.arena_size, rtol=1e-6)
    np.testing.assert_allclose(obs[:rays], env.lidar(), rtol=1e-6)


def test_same_seed_and_actions_give_identical_observations():
    actions = np.random.default_rng(0).uniform(-1, 1, size=(200, 3)).astype(np.float32)
    a, b = rollout(DroneWindEnv(), actions, seed=7), rollout(DroneWindEnv(), actions, seed=7)
    np.testing.assert_array_equal(a, b)
    c = rollout(DroneWindEnv(), actions, seed=8)
    assert a.shape != c.shape or not np.array_equal(a, c)
    env = DroneWindEnv(num_moving=6)  # one env, reused: a reset must not remember the last episode
    first, _, again = rollout(env, actions, 3), rollout(env, actions, 4), rollout(env, actions, 3)
    np.testing.assert_array_equal(first, again)


def test_made_env_is_deterministic_too():
    actions = np.random.default_rng(1).uniform(-1, 1, size=(150, 3)).astype(np.float32)
    runs = [rollout(make_env("nsrl/DroneWind-v0", dynamics="high", uncertainty="high"), actions, 3)
            for _ in range(2)]
    np.testing.assert_array_equal(*runs)


@pytest.mark.parametrize("velocity", ["air", "ground"])
def test_wind_is_not_observed_but_changes_the_trajectory(velocity):
    actions = np.tile(np.array([[0.3, -0.2, 0.05]], dtype=np.float32), (30, 1))

    def run(wx: float, wy: float) -> np.ndarray:
        env = DroneWindEnv(num_obstacles=4, velocity=velocity)
        env.set_hidden("wind_x", wx)
        env.set_hidden("wind_y", wy)
        return rollout(env, actions, seed=5)

    a, b, a2 = run(2.0, -1.0), run(-2.5, 0.5), run(2.0, -1.0)
    np.testing.assert_array_equal(a[0], b[0])  # a drone at rest, level: nothing shows the wind
    assert not np.allclose(a[1:], b[1:])  # but the wind moves the drone
    np.testing.assert_array_equal(a, a2)  # and the same wind gives the same trajectory


def test_hidden_value_is_read_at_every_step():
    env = DroneWindEnv(num_obstacles=0, velocity="ground")
    env.reset(seed=0)
    start = env.pos.copy()
    for _ in range(10):
        env.step(HOVER)
    np.testing.assert_allclose(env.pos, start)  # still air (the default middle), no command: hover
    env.set_hidden("wind_y", 2.0)
    for _ in range(10):
        env.step(HOVER)
    assert env.pos[1] > start[1] + 0.5 and env.pos[0] == pytest.approx(start[0])
    env.set_hidden("wind_z", -1.0)
    z = env.pos[2]
    env.step(HOVER)
    assert env.pos[2] < z


def test_airspeed_mode_drifts_with_the_air_and_senses_airspeed():
    env = DroneWindEnv(num_obstacles=0)
    env.set_hidden("wind_x", 1.5)
    obs, _ = env.reset(seed=0)
    n = len(env.rays)
    np.testing.assert_allclose(env.vel, [1.5, 0.0, 0.0])  # released drifting with the air
    x = env.pos[0]
    obs, *_ = env.step(HOVER)
    assert env.pos[0] == pytest.approx(x + 1.5 * env.dt)
    np.testing.assert_allclose(obs[n + 3 : n + 6], 0.0, atol=1e-7)  # the airspeed is zero
    env.set_hidden("wind_x", -1.5)  # a gust: the air now moves past the drone
    obs, *_ = env.step(HOVER)
    assert obs[n + 3] > 0  # it senses air rushing past, yet its ground velocity is still > 0
    assert env.vel[0] > 0


def test_attitude_follows_the_thrust():
    assert attitude(np.zeros(3), 0.3) == pytest.approx((0.0, 0.0))
    roll, pitch = attitude(np.array([2.0, 0.0, 0.0]), 0.0)  # forward: nose down, pitch > 0
    assert roll == pytest.approx(0.0) and pitch == pytest.approx(math.atan2(2.0, GRAVITY))
    roll, pitch = attitude(np.array([0.0, 2.0, 0.0]), 0.0)  # to the left: roll < 0
    assert roll == pytest.approx(-math.atan2(2.0, GRAVITY)) and pitch == pytest.approx(0.0)
    roll, pitch = attitude(np.array([0.0, 2.0, 0.0]), math.pi / 2)  # now forward
    assert roll == pytest.approx(0.0, abs=1e-12) and pitch == pytest.approx(math.atan2(2.0, GRAVITY))


def test_yaw_turns_to_face_the_travel():
    env = DroneWindEnv(num_obstacles=0)
    env.reset(seed=0)
    env.yaw = 0.0
    for _ in range(25):
        env.step(np.array([0.0, 1.0, 0.0], dtype=np.float32))
    assert env.yaw == pytest.approx(math.pi / 2, abs=0.05)


def test_rgb_array_frame():
    env = DroneWindEnv(render_mode="rgb_array", frame_size=128)
    env.reset(seed=0)
    env.step(HOVER)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[0] == 128 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5  # walls, pillars, goal, drone, gauge
    assert DroneWindEnv().render() is None


def test_truncation_at_max_steps_is_not_termination():
    env = DroneWindEnv(max_steps=5, num_obstacles=0)
    env.reset(seed=0)
    ends = [env.step(HOVER)[2:4] for _ in range(5)]
    assert ends[:-1] == [(False, False)] * 4
    assert ends[-1] == (False, True)


def test_reaching_the_goal_terminates_with_the_bonus():
    env = DroneWindEnv(num_obstacles=0, goal_bonus=1.5)
    env.reset(seed=0)
    d0 = env.dist
    terminated, truncated, info, total = fly_to(env, env.goal)
    assert terminated and not truncated and info["is_success"] and info["collision"] is None
    assert total == pytest.approx(d0 - info["distance"] + 1.5, abs=1e-6)  # telescoping + bonus


@pytest.mark.parametrize(("direction", "kind"), [((0, 0, -1), "floor"), ((0, 0, 1), "ceiling"),
                                                 ((1, 0, 0), "wall"), ((0, -1, 0), "wall")])
def test_hitting_the_room_terminates_with_the_penalty(direction, kind):
    env = DroneWindEnv(num_obstacles=0, collision_penalty=2.0)
    env.reset(seed=0)
    target = env.pos + 30.0 * np.array(direction)
    move_goal(env, env.pos - 3.0 * np.array(direction))  # behind the drone: it never arrives
    terminated, truncated, info, total = fly_to(env, target)
    assert terminated and not truncated and info["collision"] == kind and not info["is_success"]
    assert total < -2.0 + 1e-9  # moving away from the goal, then the penalty


def test_hitting_a_pillar_terminates():
    env = DroneWindEnv(num_obstacles=1, obstacle_height=(7.0, 7.0))
    env.reset(seed=0)
    target = np.array([*env.obs_xy[0], env.pos[2]])
    move_goal(env, 2 * env.pos - target)  # behind the drone
    terminated, truncated, info, _ = fly_to(env, target)
    assert terminated and not truncated and info["collision"] == "obstacle"
    gap = np.linalg.norm(env.pos[:2] - env.obs_xy[0]) - env._reach[0]
    assert gap < 0.25  # it ended on touching (sphere radius 0.2), not far away


def test_a_short_pillar_can_be_flown_over():
    env = DroneWindEnv(num_obstacles=1, obstacle_height=(1.0, 1.0), start_altitude=(3.0, 3.0))
    env.reset(seed=0)
    ahead = (env.obs_xy[0] - env.pos[:2]) / np.linalg.norm(env.obs_xy[0] - env.pos[:2])
    far_side = np.array([*(env.obs_xy[0] + 1.5 * ahead), 3.0])  # straight over the pillar
    move_goal(env, far_side)
    terminated, _, info, _ = fly_to(env, far_side)
    assert terminated and info["is_success"]


def test_lidar_sees_the_room_and_a_pillar():
    env = DroneWindEnv(num_obstacles=0, lidar_range=12.0, num_rays=4, start_altitude=(3.0, 3.0))
    env.reset(seed=0)
    scan = env.lidar()
    np.testing.assert_allclose(scan[:4], 10 / 12, rtol=1e-5)  # the walls, 10 m away
    np.testing.assert_allclose(scan[-2:], [5 / 12, 3 / 12], rtol=1e-5)  # ceiling (8 m), floor
    env = DroneWindEnv(num_obstacles=1, num_rays=64, obstacle_height=(8.0, 8.0))
    env.reset(seed=0)
    gap = np.linalg.norm(env.obs_xy[0] - env.pos[:2]) - env._half[0, 0]
    assert env.lidar()[:64].min() * env.lidar_range == pytest.approx(gap, abs=0.05) or gap > env.lidar_range


def test_moving_pillars_stay_in_the_room_and_in_sync_with_pybullet():
    env = DroneWindEnv(num_obstacles=6, num_moving=3, obstacle_speed=(1.0, 1.5), max_steps=1000)
    env.reset(seed=0)
    still = env.obs_xy[3:].copy()
    for _ in range(400):
        env.step(HOVER)  # hovering in still air is safe, centre clear
    client = env._course.client
    for i, body in enumerate(env._course.pillars):
        xyz, _ = pb.getBasePositionAndOrientation(body, physicsClientId=client)
        np.testing.assert_allclose(xyz[:2], env.obs_xy[i], atol=1e-9)
    np.testing.assert_array_equal(env.obs_xy[3:], still)
    assert np.all(env.obs_xy > 0) and np.all(env.obs_xy < env.arena_size)


def test_close_is_idempotent():
    env = DroneWindEnv()
    env.reset(seed=0)
    client = env._course.client
    env.close()
    env.close()
    assert not pb.isConnected(physicsClientId=client)


def test_usage_errors():
    with pytest.raises(UsageError, match="unknown hidden parameter 'gust'"):
        DroneWindEnv().set_hidden("gust", 1.0)
    with pytest.raises(UsageError, match="finite"):
        DroneWindEnv().set_hidden("wind_x", float("inf"))
    bad = [({"num_obstacles": -1}, "num_obstacles"), ({"max_steps": 0}, "max_steps"),
           ({"num_moving": 5, "num_obstacles": 2}, "num_moving"), ({"max_accel": 12.0}, "gravity"),
           ({"goal_distance": (5.0, 30.0)}, "goal_distance"), ({"goal_altitude": 3.0}, "goal_altitude"),
           ({"obstacle_height": (3, 9)}, "obstacle_height"), ({"drag": 0}, "drag"), ({"dt": "fast"}, "dt"),
           ({"velocity": "wind"}, "velocity"), ({"render_mode": "human"}, "render_mode")]
    for kwargs, message in bad:
        with pytest.raises(UsageError, match=message) as err:
            DroneWindEnv(**kwargs)
        assert "\n" not in str(err.value)
    with pytest.raises(UsageError, match="bad keyword"):
        make_env("nsrl/DroneWind-v0", env_kwargs={"no_such_option": 1})
    env = DroneWindEnv(num_obstacles=0)
    env.reset(seed=0)
    with pytest.raises(UsageError, match="action must be finite"):
        env.step(np.array([0.0, np.inf, 0.0], dtype=np.float32))


def test_bad_env_keyword_on_the_cli_is_one_line(tmp_runs):
    out = tmp_runs / "run"
    p = nsrl("train", *DRONE, "--env-kwarg", "drag=-1", "--out", out, check=False)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == ["nsrl: error: drag must be a number > 0, got -1"]
    assert not out.exists()  # and pybullet's import banner is kept off stderr


def test_envs_lists_the_drone(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "nsrl/DroneWind-v0" in out and "wind_x" in out and "wind_z" in out


@pytest.mark.parametrize("agent", ["sac", "oracle"])
def test_cli_smoke_run(tmp_runs, agent):
    out = tmp_runs / agent
    nsrl("train", *DRONE, "--agent", agent, "--steps", 300, "--out", out, "--dynamics", "high",
         "--eval-every", 100, "--eval-episodes", 1, *FAST)
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert any(r["phase"] == "train" for r in rows) and any(r["phase"] == "eval" for r in rows)
    summary = json.loads(nsrl("eval", out, "--episodes", 1).stdout)
    assert summary["agent"] == agent and summary["checkpoint_step"] == 300


def test_tde_ogd_smoke_run(tmp_runs):
    from test_tde_agents import FAST as TDE_FAST
    from test_tde_agents import TINY_TDE

    out = tmp_runs / "tde-ogd"
    nsrl("train", *DRONE, "--agent", "tde-ogd", "--steps", 300, "--out", out, *TINY_TDE, *TDE_FAST)
    assert (out / "tde.pt").is_file()
    assert json.loads((out / "tde_report.json").read_text())["env_steps"] == 300

