"""The world a simulation runs in, and what the robot senses in it.

A :class:`World` is everything constant during a step of :mod:`qhcore.sim`: the compiled
field (obstacles and, in goal runs, the goal; in human runs the goal term is left out: the
human is the goal), the robot's and the human's models, the sensor range and its fade.
:func:`build_world` makes it from a scene, once per scene or slider change.

What the robot senses (:func:`sensed_velocity`, :func:`sensed_obstacle_terms`): each
obstacle's source and vortex terms (eq. 2) weighted by the sensor weight of the distance
from the robot to the obstacle's surface (:func:`qhcore.robots.sensor_weight`: 1 within
the range minus the fade, 0 beyond the range), plus the goal term and the uniform flow.
The simulation steps robots with it (:mod:`qhcore.sim`); the robot's field over the plane
(:mod:`qhcore.sensed`) is the same command at every point.

>>> from qhcore.scene import resolve_scene
>>> w = build_world(resolve_scene("fig4_holonomic_go_round"))
>>> w.model, w.sensor_range, round(w.sensor_fade, 6)
('holonomic', 0.9, 0.2)
>>> import numpy as np
>>> far = np.array([0.0, -1.5])  # beyond the 0.9 m range of both obstacles: the goal alone
>>> bool(np.array_equal(sensed_velocity(w, far), velocity(w.goal_field, far)))
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from qhcore import human as hm
from qhcore import robots as rb
from qhcore.field import CompiledField, compile_field, velocity
from qhcore.scene import Scene
from qhcore.types import Bounds, FloatArray

__all__ = ["World", "build_world", "sensed_obstacle_terms", "sensed_velocity"]


@dataclass(frozen=True, eq=False)
class World:
    """Everything constant during a step: the field, the robot's and the human's models.

    Rebuild (``build_world``) or copy (``with_``) it when a slider or a drag changes the
    scene; a :class:`~qhcore.sim.SimState` stays valid across such changes.
    """

    field: CompiledField
    """Obstacles and (for goal runs) the goal; in human runs the goal term is left out."""
    bounds: Bounds
    model: Literal["holonomic", "car"] = "holonomic"
    max_speed: float = 1.0
    """units/s."""
    sensor_range: float = math.inf
    """units (inf: sees everything)."""
    sensor_fade: float = 0.0
    """Fade width inside the range, units (0: hard cut-off)."""
    robot_radius: float = 0.0
    """Holonomic footprint radius, units."""
    heading_rad: float = math.pi / 2
    start: tuple[float, float] = (0.0, 0.0)
    car: rb.CarParams | None = None
    human: hm.HumanParams | None = None
    human_start: tuple[float, float] | None = None
    goal_radius: float | None = None
    search_point: tuple[float, float] = (0.0, 0.0)
    """Centre of the patrol circle before the human is first seen, units."""
    search_radius: float = 1.0
    """Radius of that circle, units."""
    max_accel: float | None = None
    """Holonomic robot: limit on |dv/dt|, units/s^2 (None: none; the car's is in ``car``)."""
    sensor_noise: float = 0.0
    """Standard deviation of the noise on sensed obstacle and human positions, units."""
    seed: int = 0
    """Seed of the sensor noise (:func:`qhcore.robots.sensor_noise`)."""

    def with_(self, **changes: Any) -> World:
        """A copy with some attributes changed; ``k_t=`` changes the field's vortex gain."""
        k_t = changes.pop("k_t", None)
        out = replace(self, **changes)
        if k_t is not None:
            out = replace(out, field=out.field.with_(k_t=float(k_t)))
        return out

    @cached_property
    def goal_field(self) -> CompiledField:
        """The field without its obstacles (goal and uniform flow only)."""
        return self.field.with_(centres=np.zeros((0, 2)), q=np.zeros(0),
                                circulation=np.zeros(0), radii=np.zeros(0),
                                square=np.zeros(0, bool))

    @cached_property
    def obstacle_field(self) -> CompiledField:
        """The field of the obstacles alone (no goal, no uniform flow)."""
        return self.field.with_(goal=None, uniform=(0.0, 0.0))

    @property
    def goal(self) -> tuple[float, float] | None:
        return self.field.goal

    @property
    def r_min(self) -> float | None:
        """Eq. 7 for a car, units; None for a holonomic robot."""
        return None if self.car is None else self.car.r_min


def build_world(scene: Scene, *, k_t: float | None = None, seed: int | None = None) -> World:
    """The :class:`World` a scene's robot runs in.

    Parameters
    ----------
    scene
        A scene with a [robot].
    k_t
        Overrides ``scene.field.k_t``.
    seed
        Overrides the scene's ``simulation.seed`` (the sensor noise's).

    Returns
    -------
    World
        Compiled once per scene or slider change; ``world.with_(k_t=0.5)`` is cheap.

    Raises
    ------
    ValueError
        For a scene without a [robot].

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> w = build_world(resolve_scene("fig6_car_follows_human"))
    >>> w.model, round(w.r_min, 2)  # eq. 7: the minimum turning radius = the sensor range
    ('car', 18.5)
    """
    robot = scene.robot
    if robot is None:
        raise ValueError("robot: the scene has no [robot] to simulate")
    fld = compile_field(scene, k_t=k_t, include_human=False)
    human = None if scene.human is None else hm.HumanParams.from_human(scene.human)
    if human is not None:
        fld = fld.with_(goal=None)
    rng = math.inf if robot.sensor_range is None else robot.sensor_range
    fade = (rb.DEFAULT_FADE_FRACTION * rng if robot.sensor_fade is None else robot.sensor_fade)
    fade = 0.0 if not math.isfinite(fade) else min(fade, rng)
    (x0, y0), (x1, y1) = scene.bounds
    search = robot.search_point or (0.5 * (x0 + x1), 0.5 * (y0 + y1))
    return World(
        field=fld, bounds=scene.bounds, model=robot.model, max_speed=robot.max_speed,
        sensor_range=rng, sensor_fade=fade, robot_radius=robot.radius,
        heading_rad=robot.heading_rad, start=robot.position,
        car=rb.CarParams.from_robot(robot) if robot.model == "car" else None,
        human=human, human_start=None if scene.human is None else scene.human.position,
        goal_radius=None if scene.goal is None or human is not None else scene.goal.radius,
        search_point=(float(search[0]), float(search[1])),
        search_radius=(1.5 * rb.full_lock_radius(robot.wheelbase or 1.0, robot.max_steer_rad)
                       if robot.model == "car" else 0.5 * rng if math.isfinite(rng)
                       else 0.1 * scene.extent),
        max_accel=robot.max_accel, sensor_noise=robot.sensor_noise,
        seed=int(seed if seed is not None else scene.simulation.seed if scene.simulation
                 else 0),
    )


def sensed_obstacle_terms(world: World, p: FloatArray, offsets: FloatArray | None) -> FloatArray:
    """(M, 2) the sensed obstacle terms at points p (M, 2), each robot seeing obstacle i at
    ``centre_i + offsets[m, i]`` (offsets (M, N, 2) or None): sensor weights from the surface
    distance to the sensed body, then eq. 2. With no offsets this equals
    ``velocity(world.obstacle_field, p, obstacle_weight=w)``."""
    f = world.field
    rel = p[:, None, :] - f.centres  # (M, N, 2)
    if offsets is not None:
        rel = rel - offsets
    ax, ay = np.abs(rel[..., 0]), np.abs(rel[..., 1])
    circ = np.sqrt(ax * ax + ay * ay) - f.radii
    if f.square.any():
        ox, oy = np.maximum(ax - f.radii, 0.0), np.maximum(ay - f.radii, 0.0)
        sq = np.sqrt(ox * ox + oy * oy) + np.minimum(np.maximum(ax, ay) - f.radii, 0.0)
        circ = np.where(f.square, sq, circ)
    w = rb.sensor_weight(circ, world.sensor_range, world.sensor_fade)
    dx, dy = rel[..., 0], rel[..., 1]
    inv = w / np.maximum(dx * dx + dy * dy, f.core_radius**2)
    c = f.k_t * f.circulation
    return np.stack((((f.q * dx - c * dy) * inv).sum(-1), ((f.q * dy + c * dx) * inv).sum(-1)),
                    axis=-1)


def sensed_velocity(world: World, p: ArrayLike) -> FloatArray:
    """The obstacle + goal command (..., 2) the robot sees at points p (..., 2): each
    obstacle's terms weighted by the sensor weight of its surface distance (no human, no
    speed cap). Its zeros are where a goal-seeking robot can stop. Equals
    ``field.velocity(world.field, p, obstacle_weight=w)``."""
    pts = np.asarray(p, dtype=np.float64)
    f = world.field
    if f.n_obstacles == 0:
        return velocity(f, pts).astype(np.float64, copy=False)
    d = rb.surface_distance(f.centres, f.radii, f.square, pts)
    return velocity(f, pts, obstacle_weight=rb.sensor_weight(d, world.sensor_range,
                                                             world.sensor_fade)
                    ).astype(np.float64, copy=False)
