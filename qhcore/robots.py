"""Robot models: sensing range, footprints, the holonomic robot and the car (eq. 6, 7).

Everything here is a pure, vectorised function over ``M`` robots (leading axis); nothing
keeps state. Poses are ``(M, 4)`` arrays ``(x, y, theta, phi)`` in scene units and radians:
for the car (eq. 6) ``(x, y)`` is the centre of the front wheels, ``theta`` the body heading
and ``phi`` the steering angle; for the holonomic robot ``theta`` is the direction of motion
and ``phi`` stays 0.

Sensing (the paper's detection range, sec. 2.2 and 3)
------------------------------------------------------
Obstacle i acts on the robot with weight ``w_i = S((R - d_i) / f)`` where ``d_i`` is the
distance from the robot's reference point to the obstacle's *surface* (negative inside),
``R`` the sensor range, ``f`` the fade width and ``S(s) = 3 s^2 - 2 s^3`` on [0, 1] (a C1
smoothstep, 0 below, 1 above). So an obstacle closer than ``R - f`` counts fully, one beyond
``R`` not at all, and in between its source and vortex terms fade in smoothly. We chose a
fade rather than a hard cut-off: a hard cut-off makes the command jump when an obstacle
crosses the range and the robot chatters on the edge. A fade can in principle make a new
equilibrium in the band (where the growing obstacle terms cancel the goal's pull); the
default scenes are checked for that in ``tests/test_robots.py`` (the only stable
equilibrium of the sensed field is at the goal). ``f = 0`` gives the hard cut-off;
``sensor_fade = None`` in a scene uses ``DEFAULT_FADE_FRACTION * R``.

>>> import numpy as np
>>> sensor_weight(np.array([0.0, 0.85, 0.9, 1.5]), sensor_range=1.0, fade=0.2).round(3).tolist()
[1.0, 0.844, 0.5, 0.0]
>>> round(r_min(5.0, 2.0, np.arcsin(5.0 / 17.5)), 9)
18.5
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore.field import surface_distance
from qhcore.scene import Robot

__all__ = [
    "DEFAULT_FADE_FRACTION",
    "REVERSE_OFF_COS",
    "REVERSE_ON_COS",
    "CarParams",
    "cap_speed",
    "car_advance",
    "car_controller",
    "car_footprint",
    "car_kinematics",
    "full_lock_radius",
    "r_min",
    "sensor_weight",
    "surface_distance",
    "wrap_angle",
]

DEFAULT_FADE_FRACTION = 0.2
"""Default fade width as a fraction of the sensor range."""
REVERSE_ON_COS = -0.25
"""The car engages reverse when cos(command - heading) drops below this (about 105 deg)."""
REVERSE_OFF_COS = -0.05
"""... and drives forward again once it rises above this (about 93 deg): hysteresis."""

FloatArray = NDArray[np.float64]


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Angles wrapped to [-pi, pi), radians."""
    return np.mod(np.asarray(a, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi


def sensor_weight(distance: ArrayLike, sensor_range: float, fade: float) -> FloatArray:
    """Weight in [0, 1] of a term at ``distance`` (any shape): 1 inside ``R - fade``, a C1
    smoothstep ``3 s^2 - 2 s^3`` with ``s = (R - d) / fade`` in the band, 0 beyond ``R``.
    ``fade = 0`` is a hard cut-off (``d <= R``); ``R = inf`` sees everything."""
    d = np.asarray(distance, dtype=np.float64)
    if not math.isfinite(sensor_range):
        return np.ones_like(d)
    if fade <= 0:
        return (d <= sensor_range).astype(np.float64)
    s = np.clip((sensor_range - d) / fade, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def cap_speed(v: ArrayLike, max_speed: float | ArrayLike) -> FloatArray:
    """The command ``v (..., 2)`` scaled down to at most ``max_speed`` (units/s)."""
    v = np.asarray(v, dtype=np.float64)
    s = np.hypot(v[..., 0], v[..., 1])
    scale = np.minimum(1.0, np.asarray(max_speed) / np.maximum(s, 1e-300))
    return v * scale[..., None]


def full_lock_radius(wheelbase: float, max_steer_rad: float) -> float:
    """R_0 = l / sin(theta_max): radius of the front-wheel centre's circle at full lock."""
    return wheelbase / math.sin(max_steer_rad)


def r_min(wheelbase: float, track: float, max_steer_rad: float) -> float:
    """Minimum turning radius, eq. 7: R_min = l / sin(theta_max) + d / 2 (outer wheel), units."""
    return full_lock_radius(wheelbase, max_steer_rad) + track / 2.0


@dataclass(frozen=True)
class CarParams:
    """Car geometry and limits (eq. 6, 7); lengths in units, angles in radians."""

    wheelbase: float
    """l, front to rear axle."""
    track: float
    """d, distance between the front wheels."""
    wheel_radius: float
    """r, wheel radius (w_r = v / r)."""
    max_steer_rad: float
    max_steer_rate_rad: float
    """Limit on |w| = |dphi/dt|, rad/s."""
    max_speed: float
    """Limit on the front-wheel centre's speed |r w_r|, units/s."""
    steer_gain: float = 4.0
    """Steering servo gain, 1/s."""

    @classmethod
    def from_robot(cls, robot: Robot) -> CarParams:
        assert robot.wheelbase is not None and robot.track is not None
        assert robot.wheel_radius is not None and robot.max_steer_rate_deg is not None
        return cls(
            wheelbase=robot.wheelbase, track=robot.track, wheel_radius=robot.wheel_radius,
            max_steer_rad=robot.max_steer_rad,
            max_steer_rate_rad=math.radians(robot.max_steer_rate_deg),
            max_speed=robot.max_speed, steer_gain=robot.steer_gain,
        )

    @property
    def r_min(self) -> float:
        """Eq. 7, units."""
        return r_min(self.wheelbase, self.track, self.max_steer_rad)

    @property
    def footprint_radius(self) -> float:
        """Radius of the circles covering the body (half the track), units."""
        return self.track / 2.0


def car_kinematics(pose: FloatArray, w_r: FloatArray, w: FloatArray,
                   params: CarParams) -> FloatArray:
    """Eq. 6: d/dt (x, y, theta, phi) = (r cos(theta+phi), r sin(theta+phi), r sin(phi)/l, 0)
    w_r + (0, 0, 0, 1) w, for poses (M, 4), wheel speeds w_r (M,) rad/s, steering rates
    w (M,) rad/s. Returns (M, 4)."""
    theta, phi = pose[:, 2], pose[:, 3]
    v = params.wheel_radius * w_r
    return np.stack((v * np.cos(theta + phi), v * np.sin(theta + phi),
                     v * np.sin(phi) / params.wheelbase, w), axis=-1)


def car_advance(pose: FloatArray, w_r: FloatArray, w: FloatArray, params: CarParams,
                dt: float) -> FloatArray:
    """One step of eq. 6: steer first (phi += w dt, clipped to +-max_steer), then drive
    along the exact arc with that phi (constant over the step), so a car at full lock moves
    on the circle of radius l / sin(max_steer) whatever dt is. Returns new poses (M, 4)."""
    phi = np.clip(pose[:, 3] + w * dt, -params.max_steer_rad, params.max_steer_rad)
    theta = pose[:, 2]
    ds = params.wheel_radius * w_r * dt  # signed arc length of the front-wheel centre
    dtheta = ds * np.sin(phi) / params.wheelbase
    mid = theta + phi + 0.5 * dtheta
    chord = ds * np.sinc(0.5 * dtheta / np.pi)  # np.sinc(x) = sin(pi x) / (pi x)
    return np.stack((pose[:, 0] + chord * np.cos(mid), pose[:, 1] + chord * np.sin(mid),
                     wrap_angle(theta + dtheta), phi), axis=-1)


def car_controller(
    pose: FloatArray, gear: FloatArray, command: FloatArray, params: CarParams, dt: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Turn the field command at the front wheel into the inputs ``(w_r, w)`` of eq. 6.

    With ``u = command`` (M, 2) (already capped at max_speed), ``s = |u|``,
    ``psi = atan2(u_y, u_x)`` and the heading error ``e = wrap(psi - theta)``:

    - gear: reverse (-1) when ``cos e < REVERSE_ON_COS`` (the command points behind the car:
      the human walks towards a car already inside its safety distance, or a dead end);
      forward (+1) again when ``cos e > REVERSE_OFF_COS``; in between the gear is kept.
    - forward: ``phi_ref = clip(e, +-max_steer)`` (the front wheels point along the command)
      and ``v = s max(cos(psi - theta - phi), 0)`` (slow while the wheels point elsewhere).
    - reverse: ``e_r = wrap(psi - theta - pi)``, ``phi_ref = clip(-e_r, +-max_steer)`` (the
      rear leads; steering the other way is what makes backing up stable) and
      ``v = -s max(cos e_r, 0)``.
    - steering rate ``w = clip(min(k_s, 1/dt) (phi_ref - phi), +-max_steer_rate)``; wheel
      speed ``w_r = v / r``. With ``s = 0`` the wheels hold and the car stands.

    Returns ``(w_r (M,), w (M,), gear (M,))``; |r w_r| <= max_speed, |w| <= max rate.
    """
    theta, phi = pose[:, 2], pose[:, 3]
    s = np.minimum(np.hypot(command[:, 0], command[:, 1]), params.max_speed)
    psi = np.arctan2(command[:, 1], command[:, 0])
    e = wrap_angle(psi - theta)
    c = np.cos(e)
    gear = np.where(c < REVERSE_ON_COS, -1.0, np.where(c > REVERSE_OFF_COS, 1.0, gear))
    lim = params.max_steer_rad
    forward = gear > 0
    e_r = wrap_angle(psi - theta - np.pi)
    phi_ref = np.where(forward, np.clip(e, -lim, lim), np.clip(-e_r, -lim, lim))
    v = np.where(forward, s * np.maximum(np.cos(psi - theta - phi), 0.0),
                 -s * np.maximum(np.cos(e_r), 0.0))
    moving = s > 1e-12
    phi_ref = np.where(moving, phi_ref, phi)
    v = np.where(moving, v, 0.0)
    gain = min(params.steer_gain, 1.0 / dt)
    w = np.clip(gain * (phi_ref - phi), -params.max_steer_rate_rad, params.max_steer_rate_rad)
    return v / params.wheel_radius, w, gear


def car_footprint(pose: FloatArray, params: CarParams) -> FloatArray:
    """Centres ``(M, K, 2)`` of K circles of radius ``track / 2`` covering the body from the
    front axle (the state's point) back to the rear axle, spaced at most a radius apart."""
    k = max(2, math.ceil(params.wheelbase / params.footprint_radius) + 1)
    offsets = params.wheelbase * np.linspace(0.0, 1.0, k)  # (K,) distance behind the front
    out = np.empty((pose.shape[0], k, 2))
    out[..., 0] = pose[:, 0, None] - offsets * np.cos(pose[:, 2])[:, None]
    out[..., 1] = pose[:, 1, None] - offsets * np.sin(pose[:, 2])[:, None]
    return out
