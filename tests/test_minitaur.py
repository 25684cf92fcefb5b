"""The pybullet Minitaur env: API conformance, determinism, the hidden base mass, episode ends, CLI."""

import csv
import math
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import FAST, nsrl, rollout
from gymnasium.utils.env_checker import check_env

from nsrl.cli import main
from nsrl.envs import make_env
from nsrl.envs.minitaur import LEG_PHASE, SWING_SIGN, MinitaurEnv, leg_to_motor, pb
from nsrl.errors import UsageError
from nsrl.experiments.config import load_config

SHORT = ["--env", "nsrl/Minitaur-v0", "--env-kwarg", "max_steps=50"]




ACTIONS = np.random.default_rng(0).uniform(-1, 1, size=(60, 8)).astype(np.float32)


def test_check_env_on_the_bare_and_the_made_env():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test, except that an env
        warnings.filterwarnings("ignore", message=".*not having a spec")  # built bare has no spec
        check_env(MinitaurEnv(render_mode="rgb_array", frame_size=(48, 64)))
        check_env(gym.make("nsrl/Minitaur-v0", max_steps=50).unwrapped, skip_render_check=True)
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        check_env(make_env("nsrl/Minitaur-v0", dynamics="high"), skip_render_check=True)


def test_spaces_and_layout():
    env = MinitaurEnv()
    obs, _ = env.reset(seed=1)
    assert obs.shape == env.observation_space.shape == (30,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs) and np.all(np.isfinite(env.observation_space.high))
    assert env.action_space.shape == (8,)
    assert np.all((obs[:8] > 1.0) & (obs[:8] < math.pi / 2))  # standing, sagged under the load
    assert obs[-2:] == pytest.approx([math.sin(env.phase()), math.cos(env.phase())], abs=1e-6)
    for _ in range(20):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    assert np.any(obs[16:24] != 0)  # the motors push


def test_leg_model_maps_swing_and_extension_to_motor_pairs():
    m = leg_to_motor(np.array([0.1, 0.0, 0.1, 0.0]), np.full(4, 1.5))
    np.testing.assert_allclose(m, [1.4, 1.6, 1.5, 1.5, 1.6, 1.4, 1.5, 1.5])


def test_same_seed_and_actions_give_identical_observations_even_after_other_episodes():
    a = rollout(MinitaurEnv(), ACTIONS, seed=7)
    env = MinitaurEnv()
    rollout(env, ACTIONS[::-1], seed=3)  # the reset restores the saved state, whatever came before
    np.testing.assert_array_equal(a, rollout(env, ACTIONS, seed=7))
    assert not np.array_equal(a, rollout(env, ACTIONS, seed=8))


def test_made_env_is_deterministic_too():
    runs = [rollout(make_env("nsrl/Minitaur-v0", dynamics="high", uncertainty="high"), ACTIONS, 3)
            for _ in range(2)]
    np.testing.assert_array_equal(*runs)


def test_base_mass_is_not_observed_but_changes_the_trajectory():
    def run(mass: float) -> np.ndarray:
        env = MinitaurEnv()
        env.set_hidden("base_mass", mass)
        return rollout(env, ACTIONS, seed=5)

    a, b, a2 = run(2.0), run(7.0), run(2.0)
    np.testing.assert_array_equal(a[0], b[0])  # the first observation says nothing of the mass
    assert not np.allclose(a[1:10], b[1:10])  # but the mass moves the robot differently
    np.testing.assert_array_equal(a, a2)  # and the same mass gives the same trajectory


def test_mass_reaches_pybullet_at_once_and_through_the_wrapper():
    env = MinitaurEnv()
    env.set_hidden("base_mass", 2.5)  # before the first reset: kept and applied at connection
    env.reset(seed=0)

    def mass() -> float:
        return pb.getDynamicsInfo(env._robot, -1, physicsClientId=env._client)[0]

    assert mass() == pytest.approx(2.5)
    env.step(np.zeros(8, dtype=np.float32))
    env.set_hidden("base_mass", 6.0)  # mid-episode
    assert mass() == pytest.approx(6.0)
    made = make_env("nsrl/Minitaur-v0", dynamics=1.0, uncertainty="high")
    assert made.hidden_names == MinitaurEnv.DEFAULT_HIDDEN == ("base_mass",)
    _, info = made.reset(seed=0)
    base = made.unwrapped
    for _ in range(3):
        _, _, _, _, info = made.step(made.action_space.sample())
        got = pb.getDynamicsInfo(base._robot, -1, physicsClientId=base._client)[0]
        assert got == pytest.approx(info["hidden"][0], rel=1e-5)


def mean_speed(env: MinitaurEnv, mass: float, steps: int = 150) -> tuple[bool, float]:
    """(fell, mean forward speed) of the zero action, i.e. the reference gait alone."""
    env.set_hidden("base_mass", mass)
    env.reset(seed=0)
    for _ in range(steps):
        _, _, terminated, _, info = env.step(np.zeros(8, dtype=np.float32))
        if terminated:
            break
    return terminated, info["x"] / (env.t * env.control_dt)


def test_the_reference_trot_runs_forward_and_the_mass_changes_how_it_fares():
    env = MinitaurEnv()  # the default legs (kp 15): a heavy base walks at the target speed,
    heavy_fell, heavy_speed = mean_speed(env, 7.5)
    assert not heavy_fell and abs(heavy_speed - env.target_speed) < 0.1
    light_fell, _ = mean_speed(env, 1.5)
    assert light_fell  # while the same trot bounces a light one over
    soft = MinitaurEnv(kp=3.0, kd=0.03, reference_swing=0.35)  # configs/minitaur_soft.toml's legs:
    (light_fell, light_speed), (heavy_fell, heavy_speed) = mean_speed(soft, 1.5), mean_speed(soft, 7.5)
    assert not light_fell and light_speed > 0.3  # the stride that carries a light base
    assert heavy_fell or heavy_speed < 0.6 * light_speed  # stalls a heavy one


def test_the_reference_swing_is_what_moves_it_forward():
    stepping = MinitaurEnv(reference_swing=0.0)  # lifts the legs in turn but swings none
    fell, speed = mean_speed(stepping, 4.5)
    assert not fell and abs(speed) < 0.1
    # The swing action scales each leg's swing amplitude: on the stepping env a constant action
    # of reference_swing / swing_range gives the trotting env's motor targets at zero action.
    trotting = MinitaurEnv()
    for env in (stepping, trotting):
        env.reset(seed=2)  # the same gait phase
    action = np.concatenate([np.full(4, trotting.reference_swing / stepping.swing_range), np.zeros(4)])
    np.testing.assert_allclose(stepping.motor_targets(action), trotting.motor_targets(np.zeros(8)))
    assert not np.allclose(stepping.motor_targets(np.zeros(8)), trotting.motor_targets(np.zeros(8)))


def test_the_reference_follows_the_clock_at_every_physics_step():
    env = MinitaurEnv()
    env.reset(seed=6)
    env.step(np.zeros(8, dtype=np.float32))
    targets, physics_step = [], env._physics_step

    def recording(target: np.ndarray):
        targets.append(target)
        return physics_step(target)

    env._physics_step = recording
    a = np.linspace(-0.8, 0.8, 8).astype(np.float32)
    obs, *_ = env.step(a)
    assert len(targets) == env.action_repeat and env._tick == 2 * env.action_repeat
    for k, target in enumerate(targets):  # each substep's target is the action at that substep's clock
        env._tick = env.action_repeat + k
        np.testing.assert_allclose(target, env.motor_targets(a))
    env._tick = 2 * env.action_repeat
    assert not np.allclose(targets[0], targets[-1])
    assert obs[-2:] == pytest.approx([math.sin(env.phase()), math.cos(env.phase())], abs=1e-6)
    env.close()


def test_swing_action_modes():
    amplitude, offset = MinitaurEnv(), MinitaurEnv(swing_action="offset")
    for env in (amplitude, offset):
        env.reset(seed=4)
    sin = np.sin(amplitude.phase() + LEG_PHASE)
    a = np.array([0.5, -0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])

    def swing(motors: np.ndarray) -> np.ndarray:  # the inverse of leg_to_motor's swing
        return (motors[1::2] - motors[0::2]) / 2 * SWING_SIGN

    ref = swing(amplitude.motor_targets(np.zeros(8)))
    np.testing.assert_allclose(swing(amplitude.motor_targets(a)) - ref, 0.35 * a[:4] * sin, atol=1e-12)
    np.testing.assert_allclose(swing(offset.motor_targets(a)) - ref, 0.35 * a[:4], atol=1e-12)
    with pytest.raises(UsageError, match="swing_action must be 'amplitude' or 'offset'"):
        MinitaurEnv(swing_action="phase")


def test_reward_of_standing_still():
    env = MinitaurEnv(reference_swing=0.0, reference_stance=0.0, reference_lift=0.0)
    env.reset(seed=0)
    for _ in range(30):
        _, reward, *_ = env.step(np.zeros(8, dtype=np.float32))
    assert reward == pytest.approx(env.alive_bonus, abs=0.05)  # no speed, no tracking credit


def test_truncation_at_max_steps_is_not_termination():
    env = MinitaurEnv(max_steps=5)
    env.reset(seed=0)
    ends = [env.step(np.zeros(8, dtype=np.float32))[2:4] for _ in range(5)]
    assert ends == [(False, False)] * 4 + [(False, True)]


def test_a_fall_terminates():
    env = MinitaurEnv()
    env.reset(seed=0)
    tipped = pb.getQuaternionFromEuler([1.2, 0.0, 0.0])  # rolled onto its side
    pb.resetBasePositionAndOrientation(env._robot, [0, 0, 0.2], tipped, physicsClientId=env._client)
    _, _, terminated, truncated, info = env.step(np.zeros(8, dtype=np.float32))
    assert terminated and not truncated and info["fell"]


def test_rgb_array_frame():
    env = MinitaurEnv(render_mode="rgb_array", frame_size=(60, 80))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (60, 80, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # the robot on the plane, not a blank
    assert MinitaurEnv().render() is None


def test_close_is_idempotent_and_reset_reconnects():
    env = MinitaurEnv()
    env.reset(seed=0)
    client = env._client
    env.close()
    env.close()
    assert not pb.isConnected(physicsClientId=client)
    obs, _ = env.reset(seed=0)  # a fresh client
    assert env.observation_space.contains(obs)
    env.close()
    MinitaurEnv().close()  # never connected
    with pytest.raises(RuntimeError, match="reset"):
        MinitaurEnv().step(np.zeros(8, dtype=np.float32))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_steps": 0}, "max_steps"),
        ({"target_speed": -0.4}, "target_speed"),
        ({"kp": float("nan")}, "kp"),
        ({"physics_dt": 0.05}, "physics_dt"),
        ({"action_repeat": 2.5}, "action_repeat"),
        ({"alive_bonus": 1.0}, "alive_bonus"),
        ({"frame_size": 64}, "frame_size"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_constructor_argument_is_a_one_line_usage_error(kwargs, message):
    with pytest.raises(UsageError, match=message) as err:
        MinitaurEnv(**kwargs)
    assert "\n" not in str(err.value)


def test_bad_hidden_values_and_actions():
    with pytest.raises(UsageError, match="unknown hidden parameter 'wind'"):
        MinitaurEnv().set_hidden("wind", 1.0)
    with pytest.raises(UsageError, match="finite number > 0"):
        MinitaurEnv().set_hidden("base_mass", -1.0)
    env = MinitaurEnv()
    env.reset(seed=0)
    with pytest.raises(UsageError, match="8 finite numbers"):
        env.step(np.full(8, np.nan))
    with pytest.raises(UsageError, match="bad keyword"):
        make_env("nsrl/Minitaur-v0", env_kwargs={"no_such_option": 1})


def rows(run):
    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_envs_lists_minitaur(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "nsrl/Minitaur-v0" in out and "base_mass" in out


@pytest.mark.parametrize("agent", ["sac", "oracle"])
def test_cli_smoke_run(tmp_path, agent):
    out = tmp_path / agent
    nsrl("train", *SHORT, "--agent", agent, "--steps", 200, "--out", out, "--dynamics", "high", *FAST)
    train = [r for r in rows(out) if r["phase"] == "train"]
    assert len(train) >= 4 and all(int(r["length"]) <= 50 for r in train)


def test_cli_tiny_tde_ogd_run(tmp_path):
    from test_tde_agents import FAST as TDE_FAST
    from test_tde_agents import TINY_TDE

    out = tmp_path / "tde-ogd"
    nsrl("train", *SHORT, "--agent", "tde-ogd", "--steps", 200, "--out", out, *TINY_TDE, *TDE_FAST)
    assert (out / "tde.pt").is_file() and rows(out)


def test_cli_bad_env_keyword_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    p = nsrl("train", *SHORT, "--env-kwarg", "kp=-1", "--out", out, check=False)
    assert p.returncode == 2  # one line on stderr: pybullet's import banner is kept off it
    assert p.stderr.strip().splitlines() == ["nsrl: error: kp must be a number > 0, got -1"]
    assert not out.exists()


def test_the_configs_write_out_the_default_legs_and_the_soft_ones():
    configs = Path(__file__).resolve().parents[1] / "configs"
    default, soft = load_config(configs / "minitaur.toml"), load_config(configs / "minitaur_soft.toml")
    env = MinitaurEnv()
    assert default.env.kwargs == {"kp": env.kp, "kd": env.kd, "reference_swing": env.reference_swing}
    assert soft.env.kwargs == {"kp": 3.0, "kd": 0.03, "reference_swing": 0.35}
    for field in ("reset_each_episode", "dynamics", "id"):
        assert getattr(default.env, field) == getattr(soft.env, field)
