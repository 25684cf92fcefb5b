"""The Minitaur quadruped on pybullet, running at a target speed under a hidden base mass.

The paper's second env (Fig. 3): "an agent observes 8 joints information and conducts actions to
control the joint angle. The agent receives rewards for moving forward at a specific speed. We set
the weight of minitaur base to continuously vary". pybullet's own Minitaur env lives under
``pybullet_envs``, whose package ``__init__`` imports the old ``gym``; so the robot layer is
written here from ``pybullet_data``'s ``quadruped/minitaur.urdf``, in the spirit of pybullet's
``minitaur.py``: each leg is a closed five-bar chain (two motors, two lower legs joined at the
toe by a point-to-point constraint), driven by a PD motor model.

Why PD motors of 15 Nm/rad and not pybullet's stiff POSITION_CONTROL: the stiffness decides
both whether the base mass matters and whether one observation gives it away, and a hidden
parameter only separates the oracle from a learner where it does both. Stiff legs walk the same
stride whatever they carry; soft legs (``kp=3, kd=0.03, reference_swing=0.35``, kept as
``configs/minitaur_soft.toml``) sag under load, so the mass matters but the sag and the motor
torques show it. At 15 Nm/rad (kd 0.1) the mass shows less and still matters: the trot that walks
a heavy base at the target speed bounces a light one, which stumbles or falls. The speed tolerance
of the reward (full credit at the target, none 0.2 m/s away) makes a gait's miss cost.

Why a reference gait: a trot learnt from scratch takes far more samples than nsrl's runs of a few
10^5 steps. So the policy acts on a built-in open-loop trot: swing ``0.3 sin(phi)``, stance
extension up to ``0.15 max(0, cos phi)`` and swing lift up to ``0.5 max(0, -cos phi)`` per leg,
the best setting of ``studies/minitaur_gap.py``'s family for the nominal 4.5 kg robot (the
middle of the mass range): the trot an engineer would tune for the robot on the bench
(``studies/minitaur_gap.py --tune-mass 4.5`` repeats the search). The swing action scales each
leg's swing amplitude (as in PMTG, Iscen et al. 2018, the policy modulates a trajectory
generator), so the best mass-aware gait is a constant action per mass; the extension action is a
plain per-leg offset, free to react at any phase. All three ``reference_*`` at 0 leave a plain leg
pose around standing.

The measurements behind these choices, and the env's earlier versions, are in
``docs/envs/minitaur.md`` and ``docs/history/minitaur.md``.

One pybullet client per env instance (DIRECT mode, no GUI), created at the first ``reset`` and
released by ``close``; the URDF is loaded once per client and every reset restores a saved,
settled standing state.
"""

from __future__ import annotations

import contextlib
import math
import os
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pybullet_data

from nsrl.envs.bullet import import_pybullet
from nsrl.envs.common import check_number
from nsrl.envs.hidden import checked_hidden_value
from nsrl.errors import UsageError

pb = import_pybullet()  # without the build-time banner on stderr (one line per user error)

LEGS = ("front_left", "back_left", "front_right", "back_right")
MOTOR_NAMES = tuple(f"motor_{leg}{side}_joint" for leg in LEGS for side in "LR")
KNEE_NAMES = tuple(f"knee_{leg}{side}_link" for leg in LEGS for side in "LR")
#: Joint sign per motor, so that the same motor angle means the same leg pose on both sides.
MOTOR_SIGN = np.array([-1.0, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 1.0])
#: +1 for left legs, -1 for right: with it a positive swing moves every foot backwards.
SWING_SIGN = np.array([1.0, 1.0, -1.0, -1.0])
#: Trot: the diagonal pairs (front-left, back-right) and (back-left, front-right) alternate.
LEG_PHASE = np.array([0.0, math.pi, math.pi, 0.0])
STAND_EXTENSION = math.pi / 2  # motor angle of a standing leg (toe below the hip)
KNEE_ANGLE = -2.1834  # knee angle of the standing pose (the two lower legs meet at the toe)
TOE_RIGHT, TOE_LEFT = (0.0, 0.005, 0.2), (0.0, 0.01, 0.2)  # the toe in each lower-leg frame
URDF_BASE_MASS = 3.0  # kg, the chassis in minitaur.urdf (the whole robot weighs 6 kg)
START_HEIGHT = 0.18  # m, where the base is released before settling
SETTLE_STEPS = 100  # physics steps standing still before the reset state is saved
VEL_SCALE = 0.1  # observed joint and body rates are multiplied by this and clipped to +-RATE_CLIP
RATE_CLIP = 5.0
MAX_TILT_COS = 0.85  # fall: the base's up axis tilts below this cosine (about 32 degrees)


def leg_to_motor(swing_L: np.ndarray, extension_L: np.ndarray) -> np.ndarray:
    """Per-leg swing and extension (rad) -> the 8 motor angles, in MOTOR_NAMES order.

    The two motors of a leg turn together to extend it and apart to swing it.
    """
    motors = np.empty(8)
    motors[0::2] = extension_L - SWING_SIGN * swing_L
    motors[1::2] = extension_L + SWING_SIGN * swing_L
    return motors


class MinitaurEnv(gym.Env):
    """Run forward at ``target_speed`` with a base whose mass changes without being observed.

    Observation (float32, 30): the 8 motor angles (rad, MOTOR_NAMES order, signed so that equal
    angles mean mirrored poses); the 8 motor velocities (rad/s) x 0.1; the 8 motor torques /
    ``max_torque``; base roll and pitch (rad); roll and pitch rates (rad/s) x 0.1; sin and cos of
    the gait clock (``gait_frequency``). Rates are clipped to +-5 after scaling. The base's speed
    and height are not observed (a robot's IMU does not measure them).

    Action (8, in [-1, 1]), on top of the reference trot (:meth:`reference`: ``reference_swing``,
    ``reference_stance``, ``reference_lift`` rad): per leg (front-left, back-left, front-right,
    back-right) a swing, then per leg an extension. With ``swing_action="amplitude"`` (default) the
    swing action changes that leg's swing amplitude by up to ``swing_range`` rad (the swing is
    ``(reference_swing + swing_range * a) sin(phi)``, so a constant action is a steady gait); with
    ``"offset"`` it adds ``swing_range * a`` rad to the swing angle (positive moves the foot
    backwards). The extension action adds ``extension_range * a`` rad to the leg's extension
    (positive lengthens it). :func:`leg_to_motor` maps the result to 8 desired motor angles,
    which a PD motor model (``kp``, ``kd``, torque limit ``max_torque``) tracks at every physics
    step.

    Reward per control step: ``alive_bonus + (1 - alive_bonus) * max(0, 1 - |vx - v*| /
    speed_tolerance) - energy_weight * power - drift_weight * |vy|``, with ``v*`` the
    ``target_speed``, ``vx``, ``vy`` the base's mean world velocity over the step and ``power``
    the mean mechanical motor power (W); at most 1. Standing still earns the alive bonus (less a
    little energy), so ending the episode by a fall does not pay. The episode terminates on a fall (base below
    ``fall_height`` or tilted past about 32 degrees) and is truncated after ``max_steps`` control
    steps.

    Hidden parameter, never observed: ``base_mass`` in kg (the URDF's chassis weighs 3 kg of the
    robot's 6), set through ``changeDynamics`` with the chassis inertia scaled alike; read at every
    physics step from the moment :meth:`set_hidden` is called.

    Example:
        >>> env = MinitaurEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape
        (30,)
        >>> env.close()
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}
    HIDDEN_PARAMS: ClassVar[dict[str, tuple[float, float]]] = {"base_mass": (1.5, 7.5)}
    DEFAULT_HIDDEN: ClassVar[tuple[str, ...]] = ("base_mass",)

    def __init__(
        self,
        render_mode: str | None = None,
        max_steps: int = 500,
        target_speed: float = 0.4,
        speed_tolerance: float = 0.2,
        alive_bonus: float = 0.2,
        energy_weight: float = 0.001,
        drift_weight: float = 0.5,
        gait_frequency: float = 2.0,
        reference_swing: float = 0.3,
        reference_stance: float = 0.15,
        reference_lift: float = 0.5,
        swing_action: str = "amplitude",
        swing_range: float = 0.35,
        extension_range: float = 0.35,
        kp: float = 15.0,
        kd: float = 0.1,
        max_torque: float = 4.0,
        physics_dt: float = 0.005,
        action_repeat: int = 4,
        solver_iterations: int = 20,
        fall_height: float = 0.09,
        frame_size: tuple[int, int] = (240, 320),
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise UsageError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.max_steps = check_number("max_steps", max_steps, integer=True)
        self.target_speed = check_number("target_speed", target_speed)
        self.speed_tolerance = check_number("speed_tolerance", speed_tolerance)
        self.alive_bonus = check_number("alive_bonus", alive_bonus, zero_ok=True)
        if self.alive_bonus >= 1:
            raise UsageError(f"alive_bonus must be < 1, got {alive_bonus!r}")
        self.energy_weight = check_number("energy_weight", energy_weight, zero_ok=True)
        self.drift_weight = check_number("drift_weight", drift_weight, zero_ok=True)
        self.gait_frequency = check_number("gait_frequency", gait_frequency)
        self.reference_swing = check_number("reference_swing", reference_swing, zero_ok=True)
        self.reference_stance = check_number("reference_stance", reference_stance, zero_ok=True)
        self.reference_lift = check_number("reference_lift", reference_lift, zero_ok=True)
        if swing_action not in ("amplitude", "offset"):
            raise UsageError(f"swing_action must be 'amplitude' or 'offset', got {swing_action!r}")
        self.swing_action = swing_action
        self.swing_range = check_number("swing_range", swing_range, zero_ok=True)
        self.extension_range = check_number("extension_range", extension_range, zero_ok=True)
        self.kp = check_number("kp", kp)
        self.kd = check_number("kd", kd, zero_ok=True)
        self.max_torque = check_number("max_torque", max_torque)
        self.physics_dt = check_number("physics_dt", physics_dt)
        if self.physics_dt > 0.01:
            raise UsageError(f"physics_dt must be <= 0.01 s (the PD motors go unstable), got {physics_dt!r}")
        self.action_repeat = check_number("action_repeat", action_repeat, integer=True)
        self.solver_iterations = check_number("solver_iterations", solver_iterations, integer=True)
        self.fall_height = check_number("fall_height", fall_height, zero_ok=True)
        self.frame_size = self._check_frame(frame_size)
        self.control_dt = self.physics_dt * self.action_repeat
        self.base_mass = sum(self.HIDDEN_PARAMS["base_mass"]) / 2  # the bare env runs at the middle

        high = np.concatenate([np.full(8, 2 * math.pi), np.full(8, RATE_CLIP), np.ones(8),
                               np.full(2, math.pi), np.full(2, RATE_CLIP), np.ones(2)]).astype(np.float32)
        self.observation_space = gym.spaces.Box(-high, high)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(8,), dtype=np.float32)
        self._client: int | None = None
        self.t, self._tick, self.phase0 = 0, 0, 0.0

    @staticmethod
    def _check_frame(frame_size: Any) -> tuple[int, int]:
        try:
            h, w = frame_size
        except (TypeError, ValueError):
            raise UsageError(f"frame_size must be a pair (height, width), got {frame_size!r}") from None
        return check_number("frame height", h, integer=True), check_number("frame width", w, integer=True)

    # -- the simulation ---------------------------------------------------------------------------
    def _connect(self) -> int:
        """A private DIRECT client with the plane and the robot, settled and saved (once)."""
        c = self._client = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, -9.8, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.physics_dt,
                                     numSolverIterations=self.solver_iterations,
                                     deterministicOverlappingPairs=1, physicsClientId=c)
        data = pybullet_data.getDataPath()
        pb.loadURDF(os.path.join(data, "plane.urdf"), physicsClientId=c)
        self._robot = robot = pb.loadURDF(os.path.join(data, "quadruped", "minitaur.urdf"),
                                          [0, 0, START_HEIGHT], physicsClientId=c)
        ids = {pb.getJointInfo(robot, j, physicsClientId=c)[1].decode(): j
               for j in range(pb.getNumJoints(robot, physicsClientId=c))}
        self._motors, knees = [ids[n] for n in MOTOR_NAMES], [ids[n] for n in KNEE_NAMES]
        for k, (motor, knee) in enumerate(zip(self._motors, knees, strict=True)):
            pb.resetJointState(robot, motor, MOTOR_SIGN[k] * STAND_EXTENSION, 0.0, physicsClientId=c)
            pb.resetJointState(robot, knee, MOTOR_SIGN[k] * KNEE_ANGLE, 0.0, physicsClientId=c)
        for left, right in zip(knees[0::2], knees[1::2], strict=True):  # close each leg at the toe
            pb.createConstraint(robot, right, robot, left, pb.JOINT_POINT2POINT, [0, 0, 0],
                                TOE_RIGHT, TOE_LEFT, physicsClientId=c)
        # Free the default velocity motors: our PD model applies the motor torques itself.
        pb.setJointMotorControlArray(robot, self._motors + knees, pb.VELOCITY_CONTROL,
                                     targetVelocities=[0.0] * 16, forces=[0.0] * 16, physicsClientId=c)
        self._inertia = np.array(pb.getDynamicsInfo(robot, -1, physicsClientId=c)[2]) / URDF_BASE_MASS
        stand = leg_to_motor(np.zeros(4), np.full(4, STAND_EXTENSION))
        for _ in range(SETTLE_STEPS):
            self._physics_step(stand)
        self._saved = pb.saveState(physicsClientId=c)
        return c

    def _apply_mass(self) -> None:
        """The chassis' mass, and its inertia scaled alike (a denser chassis of the same shape)."""
        m = self.base_mass
        pb.changeDynamics(self._robot, -1, mass=m, localInertiaDiagonal=list(self._inertia * m),
                          physicsClientId=self._client)

    def _physics_step(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One PD motor update and one physics step; returns motor angles, velocities and torques."""
        c, sign = self._client, MOTOR_SIGN
        states = pb.getJointStates(self._robot, self._motors, physicsClientId=c)
        q = np.array([s[0] for s in states]) * sign
        dq = np.array([s[1] for s in states]) * sign
        tau = np.clip(self.kp * (target - q) - self.kd * dq, -self.max_torque, self.max_torque)
        pb.setJointMotorControlArray(self._robot, self._motors, pb.TORQUE_CONTROL, forces=list(tau * sign),
                                     physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)
        return q, dq, tau

    def _motor_states(self) -> tuple[np.ndarray, np.ndarray]:
        states = pb.getJointStates(self._robot, self._motors, physicsClientId=self._client)
        return np.array([s[0] for s in states]) * MOTOR_SIGN, np.array([s[1] for s in states]) * MOTOR_SIGN

    def _base(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World position, orientation quaternion and angular velocity of the base."""
        c = self._client
        pos, orn = pb.getBasePositionAndOrientation(self._robot, physicsClientId=c)
        return np.array(pos), np.array(orn), np.array(pb.getBaseVelocity(self._robot, physicsClientId=c)[1])

    # -- hidden parameter -------------------------------------------------------------------------
    def set_hidden(self, name: str, value: float) -> None:
        """Set ``base_mass`` (kg); it acts from the next physics step on."""
        value = checked_hidden_value(self.HIDDEN_PARAMS, name, value)
        if value <= 0:
            raise UsageError(f"hidden parameter {name} must be a finite number > 0 (kg), got {value}")
        self.base_mass = value
        if self._client is not None:
            self._apply_mass()

    # -- gymnasium API ----------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if self._client is None:
            self._connect()
        pb.restoreState(self._saved, physicsClientId=self._client)
        self._apply_mass()
        rng = self.np_random
        # Where in the stride it starts.
        self.t, self._tick, self.phase0 = 0, 0, float(rng.uniform(0, 2 * math.pi))
        push = rng.uniform(-0.05, 0.05, size=2)  # a small random shove, so starts differ
        pb.resetBaseVelocity(self._robot, [push[0], push[1], 0.0], [0, 0, 0], physicsClientId=self._client)
        q, dq = self._motor_states()
        self._tau = np.zeros(8)
        return self._observe(q, dq), {"x": 0.0, "speed": 0.0}

    def phase(self) -> float:
        """The gait clock (rad) now, after the physics steps taken since the reset."""
        elapsed = self._tick * self.physics_dt
        return self.phase0 + 2 * math.pi * self.gait_frequency * elapsed

    def reference(self, leg_phase: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The reference trot at the current gait phase: per-leg swing and extension offset (rad).

        Swing ``reference_swing * sin(phi)`` with ``phi`` the leg's phase (``leg_phase``, by default
        the clock's now); the extension is lengthened by ``reference_stance * max(0, cos phi)`` in
        the stance half-cycle and shortened by ``reference_lift * max(0, -cos phi)`` in the swing
        half (the toe clears the ground).
        """
        if leg_phase is None:
            leg_phase = self.phase() + LEG_PHASE
        cos = np.cos(leg_phase)
        swing = self.reference_swing * np.sin(leg_phase)
        extension = self.reference_stance * np.maximum(0.0, cos) - self.reference_lift * np.maximum(0.0, -cos)
        return swing, extension

    def motor_targets(self, action: np.ndarray) -> np.ndarray:
        """Desired motor angles for ``action`` at the current gait phase."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(8), -1.0, 1.0)
        leg_phase = self.phase() + LEG_PHASE
        swing, extension = self.reference(leg_phase)
        if self.swing_action == "amplitude":  # a changes the amplitude of each leg's swing
            swing = swing + self.swing_range * a[:4] * np.sin(leg_phase)
        else:  # "offset": a is added to the swing angle
            swing = swing + self.swing_range * a[:4]
        return leg_to_motor(swing, STAND_EXTENSION + extension + self.extension_range * a[4:])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._client is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (8,) or not np.all(np.isfinite(action)):
            raise UsageError(f"action must be 8 finite numbers, got {action!r}")
        start = self._base()[0]
        power = 0.0
        for _ in range(self.action_repeat):  # the reference follows the clock at every physics step
            q, dq, self._tau = self._physics_step(self.motor_targets(action))
            self._tick += 1
            power += float(np.abs(self._tau * dq).sum())
        pos, orn, _ = self._base()
        self.t += 1
        vx, vy = (pos[:2] - start[:2]) / self.control_dt
        power /= self.action_repeat
        track = max(0.0, 1.0 - abs(vx - self.target_speed) / self.speed_tolerance)
        reward = (self.alive_bonus + (1.0 - self.alive_bonus) * track
                  - self.energy_weight * power - self.drift_weight * abs(vy))
        up_z = 1.0 - 2.0 * (orn[0] ** 2 + orn[1] ** 2)  # z of the base's up axis in the world
        fell = bool(pos[2] < self.fall_height or up_z < MAX_TILT_COS)
        truncated = not fell and self.t >= self.max_steps
        q, dq = self._motor_states()
        info = {"x": float(pos[0]), "speed": float(vx), "power": power, "fell": fell}
        return self._observe(q, dq), float(reward), fell, truncated, info

    def _observe(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        _, orn, omega = self._base()
        roll, pitch, yaw = pb.getEulerFromQuaternion(orn)
        # Body rates in the base's heading frame, so the same motion reads the same at any yaw.
        cy, sy = math.cos(yaw), math.sin(yaw)
        rates = np.array([cy * omega[0] + sy * omega[1], -sy * omega[0] + cy * omega[1]])
        ph = self.phase()
        obs = np.concatenate([
            np.clip(q, -2 * math.pi, 2 * math.pi),
            np.clip(dq * VEL_SCALE, -RATE_CLIP, RATE_CLIP),
            self._tau / self.max_torque,
            [roll, pitch],
            np.clip(rates * VEL_SCALE, -RATE_CLIP, RATE_CLIP),
            [math.sin(ph), math.cos(ph)],
        ])
        return obs.astype(np.float32)

    def render(self) -> np.ndarray | None:
        """An (H, W, 3) uint8 frame from a camera that follows the base (pybullet's tiny renderer)."""
        if self.render_mode != "rgb_array":
            return None
        if self._client is None:
            raise RuntimeError("call reset() before render()")
        h, w = self.frame_size
        c = self._client
        target = self._base()[0]
        view = pb.computeViewMatrixFromYawPitchRoll(list(target), 1.0, 30.0, -25.0, 0.0, 2, physicsClientId=c)
        proj = pb.computeProjectionMatrixFOV(60.0, w / h, 0.1, 10.0, physicsClientId=c)
        img = pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=c)[2]
        return np.asarray(img, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()

    def close(self) -> None:
        """Release the pybullet client; safe to call twice, and from ``__del__``."""
        client, self._client = getattr(self, "_client", None), None
        if client is not None and pb is not None and pb.isConnected(physicsClientId=client):
            pb.disconnect(physicsClientId=client)

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # the interpreter may be shutting down
            self.close()
