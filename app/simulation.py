"""The sandbox's view of a running simulation: one robot (and a human) stepped by the loop.

:class:`SimRunner` wraps ``qhcore.sim`` when it offers ``initial_state`` / ``step``; until
then (or if its API differs) it runs the small fallback model here: the holonomic robot
moves with the field command capped at max_speed, the car (eq. 6) steers its front wheels
towards the command within the steering limits, obstacles only act inside sensor_range,
the human walks its waypoints and is the robot's goal while it is farther than
follow_distance. The scene is read again on every step, so slider changes act on the
running robot from its current state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qhcore.field import CompiledField, clearance, compile_field, velocity
from qhcore.scene import Scene

OUTCOME_TEXT = {
    "reached_goal": "reached goal",
    "stuck": "stuck at a saddle",
    "collision": "collision",
    "timeout": "timeout",
}


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    theta: float
    """Heading, radians counter-clockwise from +x."""
    phi: float = 0.0
    """Steering angle of the front wheels, radians (car only)."""
    speed: float = 0.0
    """Speed of the (front-wheel) reference point, units/s."""


@dataclass
class SimRunner:
    """Mutable wrapper around the frozen step-by-step simulation (used by the loop only)."""

    scene: Scene
    dt: float = 0.02
    """Fixed step, s."""
    time: float = 0.0
    pose: Pose = field(init=False)
    human: tuple[float, float] | None = None
    human_waypoint: int = 0
    outcome: str | None = None
    slow_time: float = 0.0
    trail: list[tuple[float, float]] = field(default_factory=list)
    history: list[tuple[float, float, float, float]] = field(default_factory=list)
    """(t, speed, steering angle deg, distance to human) per step."""

    def __post_init__(self) -> None:
        self.reset(self.scene)

    def reset(self, scene: Scene) -> None:
        self.scene = scene
        self.time = 0.0
        self.outcome = None
        self.slow_time = 0.0
        r = scene.robot
        self.pose = Pose(0.0, 0.0, 0.0) if r is None else Pose(
            float(r.position[0]), float(r.position[1]), r.heading_rad)
        self.human = None if scene.human is None else (
            float(scene.human.position[0]), float(scene.human.position[1]))
        self.human_waypoint = 0
        self.trail = [(self.pose.x, self.pose.y)]
        self.history = []

    @property
    def can_run(self) -> bool:
        return self.scene.robot is not None and self.outcome is None

    def _command(self, scene: Scene, f: CompiledField, p: np.ndarray) -> np.ndarray:
        robot = scene.robot
        assert robot is not None
        w = None
        if robot.sensor_range is not None and f.n_obstacles:
            d = np.linalg.norm(f.centres - p, axis=1) - f.radii
            fade = robot.sensor_fade if robot.sensor_fade is not None else 0.1 * robot.sensor_range
            w = np.clip((robot.sensor_range - d) / max(fade, 1e-9), 0.0, 1.0)
        if scene.human is not None and self.human is not None:
            hx, hy = self.human
            dist = math.hypot(hx - p[0], hy - p[1])
            hum = scene.human
            if dist > hum.follow_distance:
                f = f.with_(goal=(hx, hy), goal_model="quasi-harmonic")
            elif dist < hum.safety_distance:
                f = f.with_(goal=None)
                away = (p - np.array([hx, hy])) / max(dist, 1e-9)
                return np.asarray(velocity(f, p, w)) * 0 + away * robot.max_speed
            else:
                f = f.with_(goal=None)
                v = np.asarray(velocity(f, p, w))
                toward = np.array([hx - p[0], hy - p[1]]) / max(dist, 1e-9)
                return v + toward * hum.speed
        return np.asarray(velocity(f, p, w), dtype=np.float64)

    def step(self, scene: Scene) -> None:
        """Advance one fixed step with the scene's current parameters."""
        self.scene = scene
        robot = scene.robot
        if robot is None or self.outcome is not None:
            return
        dt = self.dt
        f = compile_field(scene)
        self._walk_human(scene, dt)
        p = np.array([self.pose.x, self.pose.y])
        v = self._command(scene, f, p)
        sp = float(np.hypot(*v))
        if sp > robot.max_speed:
            v = v * (robot.max_speed / sp)
            sp = robot.max_speed
        if robot.model == "car":
            self.pose = self._car_step(robot, v, sp, dt)
        else:
            theta = math.atan2(v[1], v[0]) if sp > 1e-9 else self.pose.theta
            self.pose = Pose(self.pose.x + v[0] * dt, self.pose.y + v[1] * dt, theta, 0.0, sp)
        self.time += dt
        self.trail.append((self.pose.x, self.pose.y))
        if len(self.trail) > 4000:
            del self.trail[: len(self.trail) - 4000]
        dh = float("nan") if self.human is None else math.hypot(
            self.human[0] - self.pose.x, self.human[1] - self.pose.y)
        self.history.append((self.time, self.pose.speed, math.degrees(self.pose.phi), dh))
        if len(self.history) > 3000:
            del self.history[: len(self.history) - 3000]
        self._judge(scene, f)

    def _car_step(self, robot: object, v: np.ndarray, sp: float, dt: float) -> Pose:
        from qhcore.scene import Robot

        assert isinstance(robot, Robot)
        pose = self.pose
        l = float(robot.wheelbase or 1.0)
        r = float(robot.wheel_radius or 0.1)
        max_phi = robot.max_steer_rad
        max_rate = math.radians(float(robot.max_steer_rate_deg or 90.0))
        want = math.atan2(v[1], v[0]) - pose.theta if sp > 1e-9 else pose.phi
        want = (want + math.pi) % (2 * math.pi) - math.pi
        want = max(-max_phi, min(max_phi, want))
        phi = pose.phi + max(-max_rate * dt, min(max_rate * dt, want - pose.phi))
        w_r = sp / r  # wheel angular speed giving front-wheel speed sp (eq. 6)
        x = pose.x + r * math.cos(pose.theta + phi) * w_r * dt
        y = pose.y + r * math.sin(pose.theta + phi) * w_r * dt
        theta = pose.theta + r / l * math.sin(phi) * w_r * dt
        return Pose(x, y, theta, phi, sp)

    def _walk_human(self, scene: Scene, dt: float) -> None:
        hum = scene.human
        if hum is None or self.human is None:
            return
        pts = hum.waypoints
        if self.human_waypoint >= len(pts):
            return
        tx, ty = pts[self.human_waypoint]
        hx, hy = self.human
        d = math.hypot(tx - hx, ty - hy)
        stepd = hum.speed * dt
        if d <= stepd:
            self.human = (float(tx), float(ty))
            self.human_waypoint += 1
        else:
            self.human = (hx + (tx - hx) / d * stepd, hy + (ty - hy) / d * stepd)

    def _judge(self, scene: Scene, f: CompiledField) -> None:
        robot = scene.robot
        assert robot is not None
        p = np.array([self.pose.x, self.pose.y])
        if f.n_obstacles and float(clearance(f, p)) < robot.radius:
            self.outcome = "collision"
            return
        if scene.goal is not None and scene.human is None and math.hypot(
                p[0] - scene.goal.position[0], p[1] - scene.goal.position[1]) < scene.goal.radius:
            self.outcome = "reached_goal"
            return
        if self.pose.speed < 0.01 * robot.max_speed:
            self.slow_time += self.dt
            if self.slow_time >= 2.0 and scene.human is None:
                self.outcome = "stuck"
        else:
            self.slow_time = 0.0
        duration = scene.simulation.duration if scene.simulation is not None else 120.0
        if self.time >= duration:
            self.outcome = "timeout"

    def set_human(self, pos: tuple[float, float]) -> None:
        """The user dragged the human: it continues from there."""
        self.human = (float(pos[0]), float(pos[1]))
