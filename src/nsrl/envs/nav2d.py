"""2-D navigation among moving obstacles on Box2D, with a hidden water current (paper, Fig. 3-5).

A point agent starts at the centre of a walled 20 x 20 arena and must reach a goal while circular
obstacles cross its way. It senses lidar ray casts, the goal's distance and direction, its own
velocity *through the water* (as a boat's log measures it), the positions and velocities of the
nearest obstacles, and its remaining energy (time).

Why a flow field and not a force: the hidden current must be invisible in one observation yet
matter. Drag pulls the agent towards the water's velocity (``F = thrust * a - friction * (v -
current)``), so the current carries it over ground while its log reads only ``v - current``. A
memoryless policy therefore does not know its ground velocity -- where it will be in a second,
how fast it closes on an obstacle -- while a transition ``(s, a, s')`` reveals the current through
the change of the goal- and obstacle-relative positions, which is what the paper's task embedding
needs. Obstacles run on fixed ground tracks and do not drift. The defaults (current up to 1.5x the
top speed, a 1.3 s response time, 35 obstacles) are where planning with the true current clearly
beats planning without it (``studies/nav2d_gap.py``).

Reward is the paper's: the per-step decrease of the goal distance, plus ``goal_bonus`` on arrival.
It telescopes (a slow success earns what a fast one does), so success, collisions and the time
limit separate policies. Touching an obstacle or the wall ends the episode.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import Box2D
import gymnasium as gym
import numpy as np
from Box2D import b2

from nsrl.envs.common import check_number, check_range, fill_circle
from nsrl.envs.hidden import checked_hidden_value
from nsrl.errors import UsageError

VEL_CLIP = 3.0  # observed velocities are divided by the top speed and clipped to +-VEL_CLIP
AGENT_RADIUS = 0.1  # the "point" agent's sensor circle, so Box2D can report its contacts (m)
START_CLEARANCE = 2.0  # no obstacle starts closer than this to the agent (m)
GOAL_CLEARANCE = 1.0  # the goal keeps this far from the wall; obstacles start this far from it


class _ClosestHit(Box2D.b2RayCastCallback):
    """Keeps the fraction of the closest fixture along a ray (Box2D reports hits in any order)."""

    def __init__(self) -> None:
        super().__init__()
        self.buf = [1.0]  # written through a list: attribute writes on SWIG objects are slow

    def ReportFixture(self, fixture: Any, point: Any, normal: Any, fraction: float) -> float:
        self.buf[0] = fraction
        return fraction  # clip the ray here, so any later report is closer


class Nav2DEnv(gym.Env):
    """Reach the goal through moving obstacles while an unobserved current carries the agent.

    Observation (float32), in order: ``num_rays`` lidar distances / ``lidar_range`` (rays in world
    directions, cast against obstacles and walls; 1 = nothing in range); goal distance / arena
    diagonal, cos and sin of the goal direction; the agent's velocity through the water /
    ``max_speed``; for each of the ``num_nearest`` nearest obstacles ``(dx, dy) / arena_size``, its
    ground velocity / ``max_speed`` and a presence flag (absent slots are zeros); remaining energy
    ``1 - t / max_steps``. Size ``num_rays + 6 + 5 * num_nearest`` (42 by default).

    Action: thrust in [-1, 1]^2, clipped to the unit disc so the top speed is the same in every
    direction; at the default friction that top speed through the water is ``max_speed``.

    Hidden parameters, never observed, set by :meth:`set_hidden` and read at every step:
    ``current_x``/``current_y`` (m/s; the default set), ``friction`` (1/s, how fast drag pulls the
    agent to the water's velocity) and ``goal_drift_x``/``goal_drift_y`` (m/s, the goal's motion).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    HIDDEN_PARAMS: ClassVar[dict[str, tuple[float, float]]] = {
        "current_x": (-1.5, 1.5),
        "current_y": (-1.5, 1.5),
        "friction": (0.5, 1.0),
        "goal_drift_x": (-0.2, 0.2),
        "goal_drift_y": (-0.2, 0.2),
    }
    DEFAULT_HIDDEN: ClassVar[tuple[str, ...]] = ("current_x", "current_y")

    def __init__(
        self,
        render_mode: str | None = None,
        max_steps: int = 1000,
        num_obstacles: int = 35,
        obstacle_speed: tuple[float, float] = (0.1, 0.5),
        obstacle_radius: float = 0.3,
        goal_distance: tuple[float, float] = (5.0, 9.0),
        goal_radius: float = 0.5,
        num_nearest: int = 4,
        num_rays: int = 16,
        lidar_range: float = 3.0,
        arena_size: float = 20.0,
        max_speed: float = 1.0,
        dt: float = 0.1,
        goal_bonus: float = 1.0,
        collision_penalty: float = 0.0,
        frame_size: int = 400,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise UsageError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.max_steps = check_number("max_steps", max_steps, integer=True)
        self.num_obstacles = check_number("num_obstacles", num_obstacles, integer=True, zero_ok=True)
        self.num_nearest = check_number("num_nearest", num_nearest, integer=True, zero_ok=True)
        self.num_rays = check_number("num_rays", num_rays, integer=True)
        self.frame_size = check_number("frame_size", frame_size, integer=True)
        self.arena_size = check_number("arena_size", arena_size)
        self.obstacle_radius = check_number("obstacle_radius", obstacle_radius)
        self.goal_radius = check_number("goal_radius", goal_radius)
        self.lidar_range = check_number("lidar_range", lidar_range)
        self.max_speed = check_number("max_speed", max_speed)
        self.dt = check_number("dt", dt)
        self.goal_bonus = check_number("goal_bonus", goal_bonus, zero_ok=True)
        self.collision_penalty = check_number("collision_penalty", collision_penalty, zero_ok=True)
        self.obstacle_speed = check_range("obstacle_speed", obstacle_speed, 0.0, math.inf)
        reach = self.arena_size / 2 - GOAL_CLEARANCE  # a goal in any direction stays in the arena
        self.goal_distance = check_range("goal_distance", goal_distance, 0.0, reach)
        if self.obstacle_radius + 0.5 >= self.arena_size / 2:
            raise UsageError(f"obstacle_radius={obstacle_radius} does not fit the arena")
        for name, (low, high) in self.HIDDEN_PARAMS.items():
            setattr(self, name, (low + high) / 2)  # the bare env runs at the middle of each range
        self.thrust = self.max_speed * self.nominal_friction()  # m/s^2 at |action| = 1

        self._low, self._high = self._obs_bounds()
        self.observation_space = gym.spaces.Box(self._low.astype(np.float32), self._high.astype(np.float32))
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        angles = np.linspace(0.0, 2 * math.pi, self.num_rays, endpoint=False)
        self.rays = [(self.lidar_range * math.cos(a), self.lidar_range * math.sin(a)) for a in angles]
        self._hit = _ClosestHit()

    @classmethod
    def nominal_friction(cls) -> float:
        """The friction the thrust is sized for (the middle of its range): top speed = max_speed."""
        return sum(cls.HIDDEN_PARAMS["friction"]) / 2

    def _obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        v, k, r = VEL_CLIP, self.num_nearest, self.num_rays
        low = np.concatenate([np.zeros(r), [0, -1, -1, -v, -v], np.tile([-1, -1, -v, -v, 0], k), [0]])
        high = np.concatenate([np.ones(r), [1, 1, 1, v, v], np.tile([1, 1, v, v, 1], k), [1]])
        return low, high

    def set_hidden(self, name: str, value: float) -> None:
        """Set one hidden parameter; the next step uses it (nothing is cached at reset)."""
        value = checked_hidden_value(self.HIDDEN_PARAMS, name, value)
        if name == "friction" and value < 0:
            raise UsageError(f"hidden parameter {name} must be a finite number (friction >= 0), got {value}")
        setattr(self, name, value)

    # -- episode set-up -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng, centre = self.np_random, self.arena_size / 2
        self.t = 0
        # Released at rest in the water: starting at rest over ground would make the first log
        # reading -current, giving the hidden value away.
        self.pos, self.vel = np.array([centre, centre]), np.array([self.current_x, self.current_y])
        angle = rng.uniform(0, 2 * math.pi)
        direction = np.array([math.cos(angle), math.sin(angle)])
        self.goal = self.pos + rng.uniform(*self.goal_distance) * direction
        self.obs_pos = self._place_obstacles(rng)
        speed = rng.uniform(*self.obstacle_speed, size=self.num_obstacles)
        heading = rng.uniform(0, 2 * math.pi, size=self.num_obstacles)
        self.obs_vel = speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        self._build_world()
        self.dist = float(np.linalg.norm(self.goal - self.pos))
        return self._observe(), {"distance": self.dist}

    def _place_obstacles(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform positions away from the start and the goal (rejection sampling)."""
        lo, hi = self.obstacle_radius + 0.5, self.arena_size - self.obstacle_radius - 0.5
        chosen = np.zeros((0, 2))
        for _ in range(100):
            if len(chosen) >= self.num_obstacles:
                return chosen[: self.num_obstacles]
            cand = rng.uniform(lo, hi, size=(2 * self.num_obstacles + 8, 2))
            far = np.linalg.norm(cand - self.pos, axis=1) > START_CLEARANCE + self.obstacle_radius
            far &= np.linalg.norm(cand - self.goal, axis=1) > GOAL_CLEARANCE + self.obstacle_radius
            chosen = np.concatenate([chosen, cand[far]])
        raise UsageError(f"cannot place {self.num_obstacles} obstacles in the arena")

    def _build_world(self) -> None:
        """A fresh Box2D world (so resets are deterministic): walls, obstacles, the agent."""
        s = self.arena_size
        self._world = world = b2.world(gravity=(0, 0), doSleep=False)
        loop = b2.chainShape(vertices_loop=[(0, 0), (s, 0), (s, s), (0, s)])
        self._walls = world.CreateStaticBody(shapes=loop)
        self._obstacles = []
        for p, v in zip(self.obs_pos, self.obs_vel, strict=True):
            body = world.CreateKinematicBody(position=tuple(p), linearVelocity=tuple(v))
            body.CreateCircleFixture(radius=self.obstacle_radius)
            self._obstacles.append(body)
        self._agent = world.CreateDynamicBody(
            position=tuple(self.pos), linearVelocity=tuple(self.vel), fixedRotation=True
        )
        # A sensor: Box2D reports the touch but does not push back, so the step stays physical.
        self._agent.CreateCircleFixture(radius=AGENT_RADIUS, isSensor=True, density=1.0)
        self._mass = float(self._agent.mass)

    # -- dynamics -------------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ax, ay = (float(x) for x in np.asarray(action).reshape(2))
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise UsageError(f"action must be finite, got {action!r}")
        ax, ay = min(max(ax, -1.0), 1.0), min(max(ay, -1.0), 1.0)
        norm = math.hypot(ax, ay)
        if norm > 1.0:
            ax, ay = ax / norm, ay / norm
        # Drag acts on the velocity relative to the water: this is how the current moves the agent.
        m, k, (vx, vy) = self._mass, self.friction, self.vel
        fx = m * (self.thrust * ax - k * (vx - self.current_x))
        fy = m * (self.thrust * ay - k * (vy - self.current_y))
        self._agent.ApplyForceToCenter((fx, fy), True)
        self._world.Step(self.dt, 6, 2)
        self._world.contactManager.Collide()  # "touching" for the post-step positions, not the old
        self._move_obstacles()
        p, v = self._agent.position, self._agent.linearVelocity
        self.pos, self.vel = np.array([p.x, p.y]), np.array([v.x, v.y])
        lo, hi = GOAL_CLEARANCE, self.arena_size - GOAL_CLEARANCE  # the goal drifts, in bounds
        gx = min(max(self.goal[0] + self.goal_drift_x * self.dt, lo), hi)
        gy = min(max(self.goal[1] + self.goal_drift_y * self.dt, lo), hi)
        self.goal = np.array([gx, gy])
        self.t += 1

        dist = math.hypot(gx - p.x, gy - p.y)
        reward, self.dist = self.dist - dist, dist
        collision = self._collision()
        success = collision is None and dist <= self.goal_radius
        reward += self.goal_bonus * success - self.collision_penalty * (collision is not None)
        terminated = success or collision is not None
        truncated = not terminated and self.t >= self.max_steps
        info = {"distance": dist, "is_success": success, "collision": collision}
        return self._observe(), float(reward), terminated, truncated, info

    def _move_obstacles(self) -> None:
        """Mirror Box2D's constant-velocity motion in numpy and bounce obstacles off the walls.

        Reading a body's position back through SWIG costs about 1 us, so a float64 mirror of the
        same motion feeds the observation (the two agree to float32 rounding); each bounce writes
        position and velocity back to Box2D, which re-syncs them.
        """
        self.obs_pos = self.obs_pos + self.obs_vel * self.dt
        lo, hi = self.obstacle_radius, self.arena_size - self.obstacle_radius
        out = ((self.obs_pos < lo) & (self.obs_vel < 0)) | ((self.obs_pos > hi) & (self.obs_vel > 0))
        if not out.any():
            return
        for i in np.flatnonzero(out.any(axis=1)):
            self.obs_vel[i][out[i]] *= -1.0
            body = self._obstacles[i]
            body.position = (float(self.obs_pos[i, 0]), float(self.obs_pos[i, 1]))
            body.linearVelocity = (float(self.obs_vel[i, 0]), float(self.obs_vel[i, 1]))

    def _collision(self) -> str | None:
        """``"obstacle"`` or ``"wall"`` if the agent's sensor touches one, else ``None``."""
        for edge in self._agent.contacts:
            if edge.contact.touching:
                return "wall" if edge.other == self._walls else "obstacle"
        lo, hi = AGENT_RADIUS, self.arena_size - AGENT_RADIUS  # a step clean over the wall edge
        return None if lo < self.pos[0] < hi and lo < self.pos[1] < hi else "wall"

    # -- sensing --------------------------------------------------------------------------------
    def lidar(self) -> list[float]:
        """Ray-cast distances / ``lidar_range`` in [0, 1], one per world direction in ``rays``.

        Rays start inside the agent's own circle, which Box2D's circle ray cast does not report.
        """
        px, py = float(self.pos[0]), float(self.pos[1])
        buf, cast, hit, out = self._hit.buf, self._world.RayCast, self._hit, []
        for dx, dy in self.rays:
            buf[0] = 1.0
            cast(hit, (px, py), (px + dx, py + dy))
            out.append(buf[0])
        return out

    def _observe(self) -> np.ndarray:
        r, k = self.num_rays, self.num_nearest
        obs = np.zeros(len(self._low))
        obs[:r] = self.lidar()
        gx, gy = self.goal[0] - self.pos[0], self.goal[1] - self.pos[1]
        d = math.hypot(gx, gy)
        obs[r] = d / (self.arena_size * math.sqrt(2))
        if d > 1e-9:
            obs[r + 1], obs[r + 2] = gx / d, gy / d
        obs[r + 3] = (self.vel[0] - self.current_x) / self.max_speed  # the log: speed through water
        obs[r + 4] = (self.vel[1] - self.current_y) / self.max_speed
        if k and self.num_obstacles:
            rel = self.obs_pos - self.pos
            near = np.argsort(np.einsum("ij,ij->i", rel, rel))[:k]
            feats = obs[r + 5 : r + 5 + 5 * len(near)].reshape(-1, 5)
            feats[:, :2] = rel[near] / self.arena_size
            feats[:, 2:4] = self.obs_vel[near] / self.max_speed
            feats[:, 4] = 1.0
        obs[-1] = 1.0 - self.t / self.max_steps
        np.maximum(obs, self._low, out=obs)
        return np.minimum(obs, self._high, out=obs).astype(np.float32)

    # -- rendering ------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """An (H, W, 3) uint8 top view: obstacles red, goal green, agent blue, lidar hits grey."""
        if self.render_mode != "rgb_array":
            return None
        n, s = self.frame_size, self.arena_size
        img = np.full((n, n, 3), 245, dtype=np.uint8)
        img[[0, -1], :] = 40  # the walls
        img[:, [0, -1]] = 40
        scale = n / s

        def px(p: np.ndarray) -> tuple[float, float]:
            return p[0] * scale, (s - p[1]) * scale

        fill_circle(img, *px(self.goal), self.goal_radius * scale, (60, 170, 60))
        for p in self.obs_pos:
            fill_circle(img, *px(p), self.obstacle_radius * scale, (200, 60, 50))
        for frac, ray in zip(self.lidar(), self.rays, strict=True):
            if frac < 1.0:
                fill_circle(img, *px(self.pos + frac * np.array(ray)), 1.5, (110, 110, 110))
        fill_circle(img, *px(self.pos), max(AGENT_RADIUS * scale, 3.0), (40, 80, 200))
        return img
