"""A quadcopter flies to a goal among pillars in a hidden, time-varying wind (stands in for the
paper's AirSim case study, Fig. 6-8).

AirSim needs an Unreal Engine binary that cannot be obtained here, so this env keeps the paper's
interface on cheaper physics: the agent observes lidar, position, velocity and attitude, commands
a 3-D acceleration, is rewarded by the decrease of its goal distance, and never observes the wind.

Dynamics: a point mass under a hover-capable flight controller. The controller cancels gravity and
turns the commanded acceleration ``max_accel * a`` (``a`` clipped to the unit ball) into rotor
thrust with a first-order lag (``response_time``); aerodynamic drag pulls the airframe towards the
air's velocity, ``dv/dt = thrust - drag * (v - wind)``, integrated exactly over each step. In
still air the top speed is ``max_accel / drag`` (3 m/s); the default wind reaches 2/3 of it.

Which velocity is observed: by default the drone's airspeed, as an air-data sensor measures it
(``velocity="air"``), so, as with Nav2D's current, the wind carries it over ground while its own
velocity reading shows only its motion through the air: one observation does not give the ground
velocity, a transition ``(s, a, s')`` reveals the wind through the change of position. With
``velocity="ground"`` (what a GPS state estimator gives) the wind shows up as an acceleration the
next observation already reflects, velocity feedback absorbs most of it, and at steady state
``ground velocity - thrust / drag`` spells the wind out in one observation; a scripted planner then
gains little from knowing the wind (``studies/drone_gap.py``), which is why it is not the default.

Attitude: a quadcopter tilts its thrust vector to accelerate, so roll and pitch are those of the
body whose z axis points along ``thrust + g`` (the thrust the controller produces; drag acts on the
airframe and does not tilt it, so the attitude carries no wind). Yaw turns towards the direction of
travel (in the observed velocity's frame) at a bounded rate, as AirSim's forward-only drivetrain.

The obstacle course lives in a private DIRECT pybullet client, built once: the room (floor,
ceiling, four walls) and ``num_obstacles`` floor-standing pillars (16-sided prisms and boxes, their
footprints spread over ``obstacle_size``). Each episode moves them with
``resetBasePositionAndOrientation``: new positions, box headings and visible heights (a pillar
sinks into the floor to look shorter, so the drone can fly over short ones); ``num_moving`` of
them glide at a constant speed and bounce off the walls. The lidar is one ``rayTestBatch`` per
step; a contact is the step's swept segment hitting a pillar, or ``getClosestPoints`` of the
drone's sphere against a pillar near it; the room's bounds are checked directly.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from nsrl.envs.bullet import import_pybullet
from nsrl.envs.common import check_number, check_range, fill_circle
from nsrl.envs.hidden import checked_hidden_value
from nsrl.errors import UsageError

pb = import_pybullet()

GRAVITY = 9.81  # m/s^2, cancelled by the flight controller
DRONE_RADIUS = 0.2  # m, the airframe's collision sphere
VEL_CLIP = 3.0  # observed velocities are divided by the still-air top speed and clipped to +-VEL_CLIP
START_CLEARANCE = 2.0  # m of horizontal clearance between the start and any pillar
GOAL_CLEARANCE = 1.0  # m between the goal and a pillar, and between the goal and the walls
WALL = 0.5  # m, half thickness of the pybullet floor, ceiling and walls
ELEVATION = math.radians(30.0)  # the two tilted lidar rings look this far up and down
YAW_RATE = math.pi / 2  # rad/s, how fast the drone turns to face its travel
YAW_MIN_SPEED = 0.3  # m/s of horizontal ground speed below which the heading is held
PRISM_SIDES = 16  # a cylindrical pillar is a 16-sided prism in pybullet


def _lidar_directions(num_rays: int) -> np.ndarray:
    """Unit vectors: a horizontal ring, two half rings at +-ELEVATION (staggered), up, down."""
    ring = np.linspace(0.0, 2 * math.pi, num_rays, endpoint=False)
    half = max(num_rays // 2, 1)
    tilted = np.linspace(0.0, 2 * math.pi, half, endpoint=False) + math.pi / half
    rows = [np.stack([np.cos(ring), np.sin(ring), np.zeros(num_rays)], axis=1)]
    for sign in (1.0, -1.0):
        c, s = math.cos(ELEVATION), sign * math.sin(ELEVATION)
        rows.append(np.stack([c * np.cos(tilted), c * np.sin(tilted), np.full(half, s)], axis=1))
    rows.append(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    return np.concatenate(rows)


def attitude(thrust: np.ndarray, yaw: float) -> tuple[float, float]:
    """Roll and pitch (ZYX Euler, z up) of a body at heading ``yaw`` whose z axis is ``thrust + g``.

    Pitch > 0 tilts the thrust forward (along the heading), roll > 0 tilts it to the right.
    """
    fx, fy, fz = float(thrust[0]), float(thrust[1]), float(thrust[2]) + GRAVITY
    c, s = math.cos(yaw), math.sin(yaw)
    forward, left = c * fx + s * fy, -s * fx + c * fy
    return math.atan2(-left, math.hypot(forward, fz)), math.atan2(forward, fz)


def _footprint(half_x: float, half_y: float, cylinder: bool) -> list[tuple[float, float]]:
    """A pillar's outline, counter-clockwise: a PRISM_SIDES-gon of radius ``half_x``, or a box."""
    if cylinder:
        ang = np.linspace(0.0, 2 * math.pi, PRISM_SIDES, endpoint=False)
        return [(half_x * math.cos(a), half_x * math.sin(a)) for a in ang]
    return [(half_x, half_y), (-half_x, half_y), (-half_x, -half_y), (half_x, -half_y)]


def _extrude(outline: list[tuple[float, float]], bottom: float, top: float) -> tuple[list, list]:
    """Vertices and triangle indices of a closed prism over ``outline`` from ``bottom`` to ``top``."""
    k = len(outline)
    verts = [[x, y, z] for z in (bottom, top) for x, y in outline] + [[0, 0, bottom], [0, 0, top]]
    tris: list[int] = []
    for i in range(k):
        j = (i + 1) % k
        tris += [i, j, k + j, i, k + j, k + i, 2 * k, j, i, 2 * k + 1, k + i, k + j]
    return verts, tris


class _Course:
    """The obstacle course in a private DIRECT pybullet client (one per env, built once).

    Every shape is a static triangle mesh: Bullet casts a ray against a mesh's triangle tree about
    ten times faster than against a cylinder or box primitive (which goes through GJK), and the
    lidar is the largest single cost of a step. A mesh is hollow, so a sphere wholly inside a pillar touches
    nothing; the swept segment of every step catches the surface crossing before that can happen.
    """

    def __init__(self, arena: float, ceiling: float, half_xy: np.ndarray, boxes: np.ndarray) -> None:
        self.client: int | None = pb.connect(pb.DIRECT)
        self.height = ceiling  # every pillar is as tall as the room; sinking it shortens it
        room = [(0.0, 0.0), (arena, 0.0), (arena, arena), (0.0, arena)]
        self.room = self._static_mesh(*_extrude(room, 0.0, ceiling), (0.0, 0.0, 0.0))
        self.pillars = [
            self._static_mesh(*_extrude(_footprint(hx, hy, not box), -ceiling / 2, ceiling / 2),
                              (0.0, 0.0, -2 * ceiling))
            for (hx, hy), box in zip(half_xy, boxes, strict=True)
        ]
        self.probe = pb.createCollisionShape(pb.GEOM_SPHERE, radius=DRONE_RADIUS, physicsClientId=self.client)

    def _static_mesh(self, verts: list, tris: list, position: tuple[float, float, float]) -> int:
        shape = pb.createCollisionShape(pb.GEOM_MESH, vertices=verts, indices=tris,
                                        flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=self.client)
        return pb.createMultiBody(0, shape, basePosition=position, physicsClientId=self.client)

    def place(self, i: int, xy: np.ndarray, top: float, yaw: float) -> None:
        """Stand pillar ``i`` at ``xy`` with its top at height ``top`` and heading ``yaw``."""
        z = top - self.height / 2
        quat = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        pb.resetBasePositionAndOrientation(
            self.pillars[i], (float(xy[0]), float(xy[1]), z), quat, physicsClientId=self.client
        )

    def cast(self, starts: list[list[float]], ends: list[list[float]]) -> tuple[list[float], list[int]]:
        """Hit fractions (1 = no hit) and body ids (-1 = none) of the rays ``starts -> ends``."""
        hits = pb.rayTestBatch(starts, ends, numThreads=1, physicsClientId=self.client)
        return [h[2] for h in hits], [h[0] for h in hits]

    def touches(self, pos: np.ndarray, i: int) -> bool:
        """Whether the drone's sphere at ``pos`` overlaps pillar ``i``."""
        return bool(pb.getClosestPoints(
            -1, self.pillars[i], 0.0, collisionShapeA=self.probe,
            collisionShapePositionA=(float(pos[0]), float(pos[1]), float(pos[2])),
            physicsClientId=self.client,
        ))

    def close(self) -> None:
        if self.client is not None:
            if pb.isConnected(physicsClientId=self.client):
                pb.disconnect(physicsClientId=self.client)
            self.client = None


class DroneWindEnv(gym.Env):
    """Fly a quadcopter to a goal through pillars while an unobserved wind pushes it.

    Observation (float32), in order: ``num_rays + 2 * (num_rays // 2) + 2`` lidar distances /
    ``lidar_range`` (a horizontal ring of ``num_rays`` world directions, two staggered half rings
    30 degrees up and down, straight up and straight down; 1 = nothing in range; floor, ceiling
    and walls are seen too); position relative to the room's centre / half its size (3); the
    velocity (airspeed, or ground velocity with ``velocity="ground"``) / the still-air top speed
    (3, clipped to +-3); roll and pitch / the largest tilt the thrust allows, cos and sin of yaw
    (4); goal position relative to the drone / ``arena_size`` (3). Size ``2 * num_rays + 15`` for
    even ``num_rays`` (79 by default).

    Action: a commanded acceleration in [-1, 1]^3, clipped to the unit ball and scaled by
    ``max_accel`` (on top of the controller's gravity compensation).

    Reward: the per-step decrease of the (3-D) goal distance, plus ``goal_bonus`` when the step's
    flight passes within ``goal_radius`` of the goal, minus ``collision_penalty`` on touching a
    pillar, the floor, the ceiling or a wall. Both end the episode; ``max_steps`` truncates it.

    Hidden parameters, never observed, set by :meth:`set_hidden` and read at every step:
    ``wind_x``, ``wind_y`` (m/s; the default set) and ``wind_z`` (m/s, selectable).

    Example:
        >>> env = DroneWindEnv(num_obstacles=8)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape
        (79,)
        >>> env.close()
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    HIDDEN_PARAMS: ClassVar[dict[str, tuple[float, float]]] = {
        "wind_x": (-2.0, 2.0),
        "wind_y": (-2.0, 2.0),
        "wind_z": (-1.0, 1.0),
    }
    DEFAULT_HIDDEN: ClassVar[tuple[str, ...]] = ("wind_x", "wind_y")

    def __init__(
        self,
        render_mode: str | None = None,
        max_steps: int = 200,
        num_obstacles: int = 24,
        num_moving: int = 0,
        obstacle_size: tuple[float, float] = (0.3, 0.8),
        obstacle_height: tuple[float, float] = (2.0, 8.0),
        obstacle_speed: tuple[float, float] = (0.2, 0.6),
        arena_size: float = 20.0,
        ceiling: float = 8.0,
        start_altitude: tuple[float, float] = (2.0, 4.0),
        goal_distance: tuple[float, float] = (6.0, 9.0),
        goal_altitude: tuple[float, float] = (1.0, 6.0),
        goal_radius: float = 1.0,
        num_rays: int = 32,
        lidar_range: float = 5.0,
        max_accel: float = 3.0,
        drag: float = 1.0,
        response_time: float = 0.2,
        dt: float = 0.1,
        goal_bonus: float = 1.0,
        collision_penalty: float = 1.0,
        velocity: str = "air",
        frame_size: int = 400,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise UsageError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if velocity not in ("ground", "air"):
            raise UsageError(f"velocity must be 'ground' or 'air', got {velocity!r}")
        self.render_mode, self.velocity = render_mode, velocity
        self._check_args(locals())
        for name, (low, high) in self.HIDDEN_PARAMS.items():
            setattr(self, name, (low + high) / 2)  # the bare env flies in still air
        self.top_speed = self.max_accel / self.drag
        self.max_tilt = math.asin(self.max_accel / GRAVITY)
        self._decay = math.exp(-self.drag * self.dt)  # exact integration of the linear drag
        self._lag = 1.0 - math.exp(-self.dt / self.response_time) if self.response_time > 0 else 1.0
        self.rays = _lidar_directions(self.num_rays) * self.lidar_range
        self._build_course()
        self._low, self._high = self._obs_bounds()
        self.observation_space = gym.spaces.Box(
            self._low.astype(np.float32), self._high.astype(np.float32), dtype=np.float32
        )
        self._obs = np.zeros(len(self._low))  # the observation is assembled here, then clipped
        self._room_centre = np.array([self.arena_size / 2, self.arena_size / 2, self.ceiling / 2])
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)

    def _check_args(self, args: dict[str, Any]) -> None:
        """Validate and store the constructor's arguments (one-line UsageErrors)."""
        for name in ("max_steps", "num_rays", "frame_size"):
            setattr(self, name, check_number(name, args[name], integer=True))
        for name in ("num_obstacles", "num_moving"):
            setattr(self, name, check_number(name, args[name], integer=True, zero_ok=True))
        for name in ("arena_size", "ceiling", "goal_radius", "lidar_range", "max_accel", "drag", "dt"):
            setattr(self, name, check_number(name, args[name]))
        for name in ("response_time", "goal_bonus", "collision_penalty"):
            setattr(self, name, check_number(name, args[name], zero_ok=True))
        if self.num_moving > self.num_obstacles:
            raise UsageError(f"num_moving={self.num_moving} exceeds num_obstacles={self.num_obstacles}")
        if self.max_accel >= GRAVITY:
            raise UsageError(f"max_accel={self.max_accel:g} must be below gravity ({GRAVITY}) to hover")
        if self.arena_size <= 2 * (START_CLEARANCE + 1.0) or self.ceiling <= 4 * DRONE_RADIUS:
            raise UsageError(f"arena_size={self.arena_size:g} x ceiling={self.ceiling:g} is too small")
        s, c, r = self.arena_size, self.ceiling, DRONE_RADIUS
        self.obstacle_size = check_range("obstacle_size", args["obstacle_size"], 0.05, s / 4)
        self.obstacle_height = check_range("obstacle_height", args["obstacle_height"], 0.1, c)
        self.obstacle_speed = check_range("obstacle_speed", args["obstacle_speed"], 0.0, math.inf)
        self.start_altitude = check_range("start_altitude", args["start_altitude"], 2 * r, c - 2 * r)
        self.goal_altitude = check_range("goal_altitude", args["goal_altitude"], 2 * r, c - 2 * r)
        self.goal_distance = check_range("goal_distance", args["goal_distance"], 0.0, s / 2 - GOAL_CLEARANCE)

    def _build_course(self) -> None:
        """Pillar slots (alternating cylinders and boxes, sizes spread over the range) in pybullet."""
        n = self.num_obstacles
        lo, hi = self.obstacle_size
        size = np.linspace(lo, hi, n) if n > 1 else np.full(n, (lo + hi) / 2)
        self._boxes = np.arange(n) % 2 == 1
        aspect = np.where(self._boxes, np.linspace(0.4, 1.0, n), 1.0)  # box depth / width
        self._half = np.stack([size, size * aspect], axis=1)
        self._reach = np.hypot(self._half[:, 0], np.where(self._boxes, self._half[:, 1], 0.0))
        self._course = _Course(self.arena_size, self.ceiling, self._half, self._boxes)

    def _obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n, v = len(self.rays), VEL_CLIP
        low = np.concatenate([np.zeros(n), [-1] * 3, [-v] * 3, [-1] * 4, [-1] * 3])
        high = np.concatenate([np.ones(n), [1] * 3, [v] * 3, [1] * 4, [1] * 3])
        return low, high

    def set_hidden(self, name: str, value: float) -> None:
        """Set one hidden parameter; the next step uses it (nothing is cached at reset)."""
        value = checked_hidden_value(self.HIDDEN_PARAMS, name, value)
        setattr(self, name, value)

    @property
    def wind(self) -> np.ndarray:
        """The wind in force (m/s, world frame)."""
        return np.array([self.wind_x, self.wind_y, self.wind_z])

    # -- episode set-up -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng, centre = self.np_random, self.arena_size / 2
        self.t = 0
        # Released level and at rest in the observed frame, so nothing shows the wind yet: over
        # ground from a position hold, or (``velocity="air"``) drifting with the air.
        self.pos = np.array([centre, centre, rng.uniform(*self.start_altitude)])
        self.vel = self.wind if self.velocity == "air" else np.zeros(3)
        self.thrust = np.zeros(3)
        self.yaw = float(rng.uniform(-math.pi, math.pi))
        angle = rng.uniform(0, 2 * math.pi)
        reach = rng.uniform(*self.goal_distance)
        self.goal = np.array([centre + reach * math.cos(angle), centre + reach * math.sin(angle),
                              rng.uniform(*self.goal_altitude)])
        self._place_pillars(rng)
        self.dist = float(np.linalg.norm(self.goal - self.pos))
        self._lidar = self._cast(self.pos)[0]
        return self._observe(), {"distance": self.dist}

    def _place_pillars(self, rng: np.random.Generator) -> None:
        """Positions away from the start and the goal (rejection sampling), headings, heights."""
        n, s = self.num_obstacles, self.arena_size
        self.obs_xy, start = np.zeros((n, 2)), self.pos[:2]
        for i in range(n):
            margin = self._reach[i] + 0.1
            for _ in range(200):
                xy = rng.uniform(margin, s - margin, size=2)
                if (np.linalg.norm(xy - start) > START_CLEARANCE + self._reach[i]
                        and np.linalg.norm(xy - self.goal[:2]) > GOAL_CLEARANCE + self._reach[i]):
                    break
            else:
                raise UsageError(f"cannot place obstacle {i} of {n} in the arena")
            self.obs_xy[i] = xy
        self.obs_yaw = np.where(self._boxes, rng.uniform(0, math.pi, size=n), 0.0)
        self.obs_top = rng.uniform(*self.obstacle_height, size=n)
        speed = rng.uniform(*self.obstacle_speed, size=n)
        heading = rng.uniform(0, 2 * math.pi, size=n)
        self.obs_vel = speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        self.obs_vel[self.num_moving :] = 0.0
        for i in range(n):
            self._course.place(i, self.obs_xy[i], self.obs_top[i], self.obs_yaw[i])

    # -- dynamics -------------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ax, ay, az = (float(x) for x in np.asarray(action).reshape(3))
        if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
            raise UsageError(f"action must be finite, got {action!r}")
        ax, ay, az = (min(max(x, -1.0), 1.0) for x in (ax, ay, az))
        scale = self.max_accel / max(1.0, math.sqrt(ax * ax + ay * ay + az * az))  # the unit ball
        self.thrust = self.thrust + self._lag * (scale * np.array([ax, ay, az]) - self.thrust)
        old = self.pos
        self.pos, self.vel = self._fly(old, self.vel, self.thrust, self.wind)
        self._turn()
        self._move_pillars()
        self.t += 1

        self._lidar, swept = self._cast(old)
        collision = self._collision(swept)
        dist = math.dist(self.goal, self.pos)
        success = collision is None and self._passes_goal(old)
        reward, self.dist = self.dist - dist, dist
        reward += self.goal_bonus * success - self.collision_penalty * (collision is not None)
        terminated = success or collision is not None
        truncated = not terminated and self.t >= self.max_steps
        info = {"distance": dist, "is_success": success, "collision": collision}
        return self._observe(), float(reward), terminated, truncated, info

    def _fly(self, pos: np.ndarray, vel: np.ndarray, thrust: np.ndarray, wind: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """One step of ``dv/dt = thrust - drag (v - wind)``, solved exactly (thrust held)."""
        terminal = wind + thrust / self.drag  # the ground velocity the drone tends to
        gap = vel - terminal
        new_pos = pos + terminal * self.dt + gap * (1.0 - self._decay) / self.drag
        return new_pos, terminal + gap * self._decay

    def sensed_velocity(self) -> np.ndarray:
        """The velocity the drone observes: over ground, or through the air (``velocity="air"``)."""
        return self.vel - self.wind if self.velocity == "air" else self.vel

    def _turn(self) -> None:
        """Turn towards the direction of travel (in the sensed frame), at most YAW_RATE."""
        vx, vy, _ = self.sensed_velocity()
        if math.hypot(vx, vy) < YAW_MIN_SPEED:
            return
        err = (math.atan2(vy, vx) - self.yaw + math.pi) % (2 * math.pi) - math.pi
        limit = YAW_RATE * self.dt
        self.yaw = (self.yaw + min(max(err, -limit), limit) + math.pi) % (2 * math.pi) - math.pi

    def _move_pillars(self) -> None:
        """Glide the moving pillars at constant velocity, bouncing off the walls."""
        k = self.num_moving
        if not k:
            return
        self.obs_xy[:k] += self.obs_vel[:k] * self.dt
        lo, hi = self._reach[:k, None], self.arena_size - self._reach[:k, None]
        xy, v = self.obs_xy[:k], self.obs_vel[:k]
        out = ((xy < lo) & (v < 0)) | ((xy > hi) & (v > 0))
        v[out] *= -1.0
        for i in range(k):
            self._course.place(i, self.obs_xy[i], self.obs_top[i], self.obs_yaw[i])

    def _collision(self, swept: int) -> str | None:
        """``"floor"``, ``"ceiling"``, ``"wall"`` or ``"obstacle"`` if the drone touches one."""
        x, y, z = self.pos
        r, s = DRONE_RADIUS, self.arena_size
        if z < r:
            return "floor"
        if z > self.ceiling - r:
            return "ceiling"
        if not (r < x < s - r and r < y < s - r):
            return "wall"
        if swept >= 0:  # the step's path crossed something between the two positions
            return "wall" if swept == self._course.room else "obstacle"
        near = np.hypot(*(self.obs_xy - self.pos[:2]).T) < self._reach + r
        near &= z < self.obs_top + r
        for i in np.flatnonzero(near):
            if self._course.touches(self.pos, int(i)):
                return "obstacle"
        return None

    def _passes_goal(self, old: np.ndarray) -> bool:
        """Whether the straight flight ``old -> pos`` comes within ``goal_radius`` of the goal."""
        seg, rel = (self.pos - old).tolist(), (self.goal - old).tolist()
        length2 = seg[0] ** 2 + seg[1] ** 2 + seg[2] ** 2
        dot = seg[0] * rel[0] + seg[1] * rel[1] + seg[2] * rel[2]
        u = min(max(dot / length2, 0.0), 1.0) if length2 > 0 else 0.0
        return math.dist(rel, [u * x for x in seg]) <= self.goal_radius

    # -- sensing --------------------------------------------------------------------------------
    def _cast(self, old: np.ndarray) -> tuple[list[float], int]:
        """Lidar fractions at ``pos`` and the body id hit by the segment ``old -> pos`` (-1: none)."""
        here = self.pos.tolist()
        starts, ends = [here] * len(self.rays), (self.pos + self.rays).tolist()
        moved = old is not self.pos and float(np.abs(self.pos - old).max()) > 1e-9
        if moved:
            starts, ends = [*starts, old.tolist()], [*ends, here]
        fractions, bodies = self._course.cast(starts, ends)
        return fractions[: len(self.rays)], bodies[-1] if moved else -1

    def lidar(self) -> np.ndarray:
        """The last lidar scan: distances / ``lidar_range`` in [0, 1], one per row of ``rays``."""
        return np.array(self._lidar)

    def _observe(self) -> np.ndarray:
        n, obs = len(self.rays), self._obs
        obs[:n] = self._lidar
        obs[n : n + 3] = (self.pos - self._room_centre) / self._room_centre
        obs[n + 3 : n + 6] = self.sensed_velocity() / self.top_speed
        roll, pitch = attitude(self.thrust, self.yaw)
        obs[n + 6 : n + 8] = roll / self.max_tilt, pitch / self.max_tilt
        obs[n + 8 : n + 10] = math.cos(self.yaw), math.sin(self.yaw)
        obs[n + 10 :] = (self.goal - self.pos) / self.arena_size
        return np.clip(obs, self._low, self._high).astype(np.float32)

    # -- rendering ------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """An (H, W, 3) uint8 top view with an altitude gauge on the right.

        Pillars are grey, darker the taller; the goal is green, the drone blue (its disc grows
        with altitude), lidar hits are small dark dots; the gauge shows drone and goal heights.
        """
        if self.render_mode != "rgb_array":
            return None
        n, s = self.frame_size, self.arena_size
        gauge = max(n // 16, 6)
        img = np.full((n, n + gauge, 3), 245, dtype=np.uint8)
        scale = n / s
        for i in range(self.num_obstacles):
            shade = int(200 - 140 * self.obs_top[i] / self.ceiling)
            self._draw_pillar(img, i, scale, (shade, shade, shade + 15))
        gx, gy = self.goal[0] * scale, (s - self.goal[1]) * scale
        fill_circle(img, gx, gy, self.goal_radius * scale, (60, 170, 60))
        for frac, ray in zip(self._lidar, self.rays, strict=True):
            if frac < 1.0 and abs(ray[2]) < 1e-9:  # the horizontal ring
                hit = self.pos + frac * ray
                fill_circle(img, hit[0] * scale, (s - hit[1]) * scale, 1.5, (90, 90, 90))
        grow = 1.0 + self.pos[2] / self.ceiling
        fill_circle(img, self.pos[0] * scale, (s - self.pos[1]) * scale,
                     max(DRONE_RADIUS * scale * grow, 3.0), (40, 80, 200))
        img[[0, -1], :n] = 40
        img[:, [0, n - 1]] = 40
        img[:, n:] = 225
        for z, color in ((self.goal[2], (60, 170, 60)), (self.pos[2], (40, 80, 200))):
            row = int(np.clip((1 - z / self.ceiling) * (n - 1), 0, n - 1))
            img[max(row - 2, 0) : row + 3, n + 1 :] = color
        return img

    def _draw_pillar(self, img: np.ndarray, i: int, scale: float, color: tuple[int, int, int]) -> None:
        s = self.arena_size
        cx, cy = self.obs_xy[i, 0] * scale, (s - self.obs_xy[i, 1]) * scale
        if not self._boxes[i]:
            fill_circle(img, cx, cy, self._half[i, 0] * scale, color)
            return
        r, n = self._reach[i] * scale, img.shape[0]
        x0, x1 = max(int(cx - r), 0), min(int(cx + r) + 2, n)
        y0, y1 = max(int(cy - r), 0), min(int(cy + r) + 2, n)
        if x0 >= x1 or y0 >= y1:
            return
        yy, xx = np.ogrid[y0:y1, x0:x1]
        c, sn = math.cos(self.obs_yaw[i]), math.sin(self.obs_yaw[i])
        u, v = (xx - cx) * c - (yy - cy) * sn, (xx - cx) * sn + (yy - cy) * c  # image y points down
        hx, hy = self._half[i] * scale
        img[y0:y1, x0:x1][(np.abs(u) <= hx) & (np.abs(v) <= hy)] = color

    def close(self) -> None:
        """Disconnect the private pybullet client (safe to call more than once)."""
        course = getattr(self, "_course", None)
        if course is not None:
            course.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # at interpreter exit pybullet may be gone already
            self.close()
