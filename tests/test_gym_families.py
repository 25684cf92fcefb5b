"""gymnasium's Box2D and MuJoCo families: they make, and nsrl makes them non-stationary.

Box2D (pygame-ce + Box2D) is a core dependency; MuJoCo comes with the ``nsrl[mujoco]`` extra, which
``dev`` includes, so the MuJoCo tests run in CI and skip only where the package is not installed.
"""

import gymnasium as gym
import numpy as np
import pytest
from conftest import check_makes_resets_and_steps, rollout

from nsrl.envs import HiddenParam, NonStationary, make_env

try:
    import mujoco  # noqa: F401
except ModuleNotFoundError as e:  # a broken install (e.g. mismatched mujoco-core) still fails loudly
    if e.name != "mujoco":
        raise
    HAVE_MUJOCO = False
else:
    HAVE_MUJOCO = True

requires_mujoco = pytest.mark.skipif(
    not HAVE_MUJOCO, reason="mujoco is not installed (pip install 'nsrl[mujoco]')"
)




def same_length(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = min(len(a), len(b))
    return a[:n], b[:n]


# -- Box2D --------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", ["LunarLanderContinuous-v3", "BipedalWalker-v3", "CarRacing-v3"])
def test_box2d_env_makes_resets_and_steps(env_id):
    check_makes_resets_and_steps(env_id)


# -- MuJoCo ---------------------------------------------------------------------------------------


@requires_mujoco
@pytest.mark.parametrize("env_id", ["InvertedPendulum-v5", "HalfCheetah-v5"])
def test_mujoco_env_makes_resets_and_steps(env_id):
    check_makes_resets_and_steps(env_id)


# MuJoCo envs keep their physics in ``env.unwrapped.model`` (arrays), not in plain float attributes
# (``frame_skip`` is an int and ``dt`` a read-only property), so a physical hidden parameter needs a
# setter. The model survives reset (only ``data`` is reset), so a value holds until changed.


def set_gravity(env: gym.Env, name: str, value: float) -> None:
    env.unwrapped.model.opt.gravity[2] = -value


def set_pole_mass(env: gym.Env, name: str, value: float) -> None:
    env.unwrapped.model.body_mass[env.unwrapped.model.body("pole").id] = value


PENDULUM_ACTIONS = np.zeros((20, 1), dtype=np.float32)


@requires_mujoco
@pytest.mark.parametrize(
    ("setter", "param", "values"),
    [(set_gravity, HiddenParam("g", 5.0, 25.0), (9.81, 20.0)),
     (set_pole_mass, HiddenParam("pole_mass", 1.0, 25.0), (5.0, 20.0))],
)
def test_inverted_pendulum_physics_hidden_parameter_through_a_setter(setter, param, values):
    def env_for(v):
        return NonStationary(gym.make("InvertedPendulum-v5"), [param], change_prob=0.0,
                             autocorrelation=0.0, setter=setter, task=[v])

    base, base_again, other = (rollout(env_for(v), PENDULUM_ACTIONS) for v in (*values[:1], *values))
    assert np.array_equal(base, base_again)
    a, b = same_length(base, other)
    assert len(a) > 5
    assert not np.allclose(a[1:], b[1:])


@requires_mujoco
def test_inverted_pendulum_gravity_follows_the_hidden_process():
    env = NonStationary(gym.make("InvertedPendulum-v5"), [HiddenParam("g", 5.0, 25.0)],
                        change_prob=1.0, autocorrelation=0.5, setter=set_gravity)
    _, info = env.reset(seed=0)
    for _ in range(10):
        assert env.unwrapped.model.opt.gravity[2] == pytest.approx(-info["hidden"][0], rel=1e-6)
        _, _, terminated, truncated, info = env.step(PENDULUM_ACTIONS[0])
        if terminated or truncated:
            env.reset()


@requires_mujoco
def test_half_cheetah_reward_weight_is_a_hidden_parameter_by_name():
    # A plain float attribute that make_env can vary by name: it changes the reward, not the physics.
    def run(w):
        env = make_env("HalfCheetah-v5", hidden=["_forward_reward_weight=0.5:2"], change_prob=0.0, task=[w])
        env.reset(seed=0)
        steps = [env.step(np.full(6, 0.5, dtype=np.float32)) for _ in range(5)]
        return np.array([s[0] for s in steps]), np.array([s[4]["reward_forward"] for s in steps])

    (obs_lo, fwd_lo), (obs_hi, fwd_hi) = run(0.5), run(2.0)
    assert np.array_equal(obs_lo, obs_hi)  # same physics
    assert np.allclose(fwd_hi, 4.0 * fwd_lo) and not np.allclose(fwd_lo, 0.0)
