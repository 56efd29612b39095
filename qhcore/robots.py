"""Robot models: sensing range and noise, the car's body, the holonomic robot and the car
(eq. 6, 7).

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

The car's body (:func:`car_footprint`)
--------------------------------------
Five oriented rectangles: the body, from ``front_overhang`` ahead of the front axle to
``rear_overhang`` behind the rear axle and ``body_width`` wide, and four wheels ``2 r``
long and ``wheel_width`` wide centred at ``(0, +-d/2)`` and ``(-l, +-d/2)`` in the car frame
(x forward, origin the front-wheel centre), the front pair turned by ``phi``. Defaults
(None in a scene) are the sandbox's drawing: overhangs ``0.15 l``, body ``0.8 d``, tyres
``0.4 r``. The sandbox draws it, collisions and the clearance are measured from it with
exact signed distances (:func:`footprint_distance`: circles and axis-aligned squares), and
distances to the human are measured from it.

Which end leads: the command is the field at one point. Driving forward that is the
front-wheel centre (eq. 6's point, just behind the front bumper). In reverse the rear
leads, so the simulation takes the *obstacle* terms of a reversing car's command (and
their sensor weights) at the rear bumper, the centre of the body's rear edge; the goal
and human terms stay at the front-wheel centre, which is what the follow distances are
measured for. The gear itself is chosen from the command at the front-wheel centre (with
the hysteresis of :func:`car_gear`): were it chosen from the rear command too, an obstacle
behind a car backing away from a human would flip it forward, the front command would flip
it back, and the car would chatter between gears. Now such a car stops (in reverse the
speed is ``-s max(cos e_r, 0)``, zero when the rear command points ahead).

Acceleration: ``max_accel`` (units/s^2, optional) keeps each step's change of the signed
speed ``r w_r`` within ``max_accel dt``; None is eq. 6 as the paper has it (the speed
follows the command at once).

Sensor noise (:func:`sensor_noise`): counter-based Gaussian offsets of the sensed
positions, keyed by ``(seed, robot id)`` with the step as counter.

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
from qhcore.types import FloatArray

__all__ = [
    "BODY_WIDTH_FRACTION",
    "CAR_PARTS",
    "DEFAULT_FADE_FRACTION",
    "OVERHANG_FRACTION",
    "REVERSE_OFF_COS",
    "REVERSE_ON_COS",
    "WHEEL_WIDTH_FRACTION",
    "CarParams",
    "Rects",
    "cap_speed",
    "car_advance",
    "car_controller",
    "car_footprint",
    "car_gear",
    "car_kinematics",
    "car_local_rects",
    "footprint_distance",
    "full_lock_radius",
    "philox4x64",
    "r_min",
    "rect_point_distance",
    "rect_square_distance",
    "sensor_noise",
    "sensor_weight",
    "surface_distance",
    "wrap_angle",
]

DEFAULT_FADE_FRACTION = 0.2
"""Default fade width as a fraction of the sensor range."""
OVERHANG_FRACTION = 0.15
"""Default car overhang (body beyond each axle) as a fraction of the wheelbase."""
BODY_WIDTH_FRACTION = 0.8
"""Default car body width as a fraction of the track."""
WHEEL_WIDTH_FRACTION = 0.4
"""Default tyre width as a fraction of the wheel radius."""
REVERSE_ON_COS = -0.25
"""The car engages reverse when cos(command - heading) drops below this (about 105 deg)."""
REVERSE_OFF_COS = -0.05
"""... and drives forward again once it rises above this (about 93 deg): hysteresis."""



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


_PHILOX_M = (np.uint64(0xD2E7470EE14C6C93), np.uint64(0xCA5A826395121157))
_PHILOX_W = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBB67AE8584CAA73B))
_LO32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)


def _mulhilo64(a: np.uint64, b: NDArray[np.uint64]) -> tuple[NDArray[np.uint64],
                                                               NDArray[np.uint64]]:
    """High and low 64 bits of the 128-bit product a * b (b an array)."""
    lo = b * a
    a0, a1 = a & _LO32, a >> _S32
    b0, b1 = b & _LO32, b >> _S32
    p01, p10 = b1 * a0, b0 * a1
    mid = ((b0 * a0) >> _S32) + (p01 & _LO32) + (p10 & _LO32)
    hi = b1 * a1 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32)
    return hi, lo


def philox4x64(counter: ArrayLike, key: ArrayLike) -> NDArray[np.uint64]:
    """The Philox4x64-10 block cipher (Salmon et al. 2011), vectorised: random ``uint64``
    blocks ``(..., 4)`` for counters ``(..., 4)`` and keys ``(..., 2)`` (broadcast).

    The same function as numpy's ``Philox`` bit generator, which returns the block of
    ``counter + 1`` (it increments before it encrypts):

    >>> g = np.random.Philox(key=np.array([7, 3], np.uint64), counter=np.zeros(4, np.uint64))
    >>> bool((philox4x64([1, 0, 0, 0], [7, 3]) == g.random_raw(4)).all())
    True
    """
    ctr = np.asarray(counter, dtype=np.uint64)
    k = np.asarray(key, dtype=np.uint64)
    shape = np.broadcast_shapes(ctr.shape[:-1], k.shape[:-1])
    c0, c1, c2, c3 = (np.broadcast_to(ctr[..., i], shape).copy() for i in range(4))
    k0, k1 = (np.broadcast_to(k[..., i], shape).copy() for i in range(2))
    with np.errstate(over="ignore"):  # uint64 arithmetic wraps on purpose (0-d warns)
        for r in range(10):
            hi0, lo0 = _mulhilo64(_PHILOX_M[0], c0)
            hi1, lo1 = _mulhilo64(_PHILOX_M[1], c2)
            c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
            if r < 9:
                k0 = k0 + _PHILOX_W[0]
                k1 = k1 + _PHILOX_W[1]
    return np.stack((c0, c1, c2, c3), axis=-1)


def sensor_noise(seed: int, robot_ids: ArrayLike, step: int, n_points: int,
                 sigma: float) -> FloatArray:
    """Gaussian offsets ``(M, n_points, 2)`` (standard deviation ``sigma`` per coordinate,
    units) of the positions robots ``robot_ids (M,)`` sense at step ``step``.

    Counter-based: robot i's offsets come from Philox4x64-10 keyed by ``(seed, robot id)``
    with counter ``(step, block, 0, 0)`` (4 uniforms a block, Box-Muller pairs), so they do
    not depend on which other robots are stepped with it, nor on how a run is chunked.

    >>> a = sensor_noise(1, [0, 5], 3, 2, 0.1)
    >>> bool(np.array_equal(a[1:], sensor_noise(1, [5], 3, 2, 0.1))), a.shape
    (True, (2, 2, 2))
    """
    ids = np.asarray(robot_ids, dtype=np.uint64).reshape(-1)
    n_blocks = (n_points + 1) // 2  # 4 normals a block, 2 per point
    ctr = np.zeros((1, n_blocks, 4), dtype=np.uint64)
    ctr[..., 0] = np.uint64(step)
    ctr[..., 1] = np.arange(n_blocks, dtype=np.uint64)
    key = np.empty((ids.shape[0], 1, 2), dtype=np.uint64)
    key[..., 0] = np.uint64(seed)
    key[..., 1] = ids[:, None]
    bits = philox4x64(ctr, key).reshape(ids.shape[0], n_blocks, 2, 2)  # 2 pairs a block
    u = (bits >> np.uint64(11)).astype(np.float64) * 2.0**-53  # [0, 1)
    rad = sigma * np.sqrt(-2.0 * np.log1p(-u[..., 0]))  # 1 - u in (0, 1]
    ang = 2.0 * np.pi * u[..., 1]
    out = np.stack((rad * np.cos(ang), rad * np.sin(ang)), axis=-1)  # (M, blocks, 2, 2)
    return out.reshape(ids.shape[0], 2 * n_blocks, 2)[:, :n_points]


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
    front_overhang: float | None = None
    """Body length in front of the front axle, units; None: ``OVERHANG_FRACTION * l``."""
    rear_overhang: float | None = None
    """Body length behind the rear axle, units; None: ``OVERHANG_FRACTION * l``."""
    body_width: float | None = None
    """Body width, units; None: ``BODY_WIDTH_FRACTION * d``."""
    wheel_width: float | None = None
    """Tyre width, units; None: ``WHEEL_WIDTH_FRACTION * r``. A wheel is ``2 r`` long."""
    max_accel: float | None = None
    """Limit on |d(r w_r)/dt|, units/s^2; None: no limit (eq. 6)."""

    @classmethod
    def from_robot(cls, robot: Robot) -> CarParams:
        assert robot.wheelbase is not None and robot.track is not None
        assert robot.wheel_radius is not None and robot.max_steer_rate_deg is not None
        return cls(
            wheelbase=robot.wheelbase, track=robot.track, wheel_radius=robot.wheel_radius,
            max_steer_rad=robot.max_steer_rad,
            max_steer_rate_rad=math.radians(robot.max_steer_rate_deg),
            max_speed=robot.max_speed, steer_gain=robot.steer_gain,
            front_overhang=robot.front_overhang, rear_overhang=robot.rear_overhang,
            body_width=robot.body_width, wheel_width=robot.wheel_width,
            max_accel=robot.max_accel,
        )

    @property
    def front(self) -> float:
        """Front overhang, units (front bumper ahead of the front-wheel centre)."""
        return (OVERHANG_FRACTION * self.wheelbase if self.front_overhang is None
                else self.front_overhang)

    @property
    def rear(self) -> float:
        """Rear overhang, units (rear bumper behind the rear axle)."""
        return (OVERHANG_FRACTION * self.wheelbase if self.rear_overhang is None
                else self.rear_overhang)

    @property
    def width(self) -> float:
        """Body width, units."""
        return BODY_WIDTH_FRACTION * self.track if self.body_width is None else self.body_width

    @property
    def tyre_width(self) -> float:
        """Wheel (tyre) width, units."""
        return (WHEEL_WIDTH_FRACTION * self.wheel_radius if self.wheel_width is None
                else self.wheel_width)

    @property
    def rear_bumper(self) -> float:
        """Distance from the front-wheel centre back to the rear bumper, units."""
        return self.wheelbase + self.rear

    @property
    def r_min(self) -> float:
        """Eq. 7, units."""
        return r_min(self.wheelbase, self.track, self.max_steer_rad)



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


def car_gear(pose: FloatArray, gear: FloatArray, command: FloatArray) -> FloatArray:
    """(M,) the gear (+1 forward, -1 reverse) for the command (M, 2), with hysteresis: reverse
    when ``cos(psi - theta) < REVERSE_ON_COS``, forward when it is above ``REVERSE_OFF_COS``,
    else the current ``gear``."""
    c = np.cos(np.arctan2(command[:, 1], command[:, 0]) - pose[:, 2])
    return np.where(c < REVERSE_ON_COS, -1.0, np.where(c > REVERSE_OFF_COS, 1.0, gear))


def car_controller(
    pose: FloatArray, gear: FloatArray, command: FloatArray, params: CarParams, dt: float,
    speed: FloatArray | None = None, gear_command: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Turn the field command at the front wheel into the inputs ``(w_r, w)`` of eq. 6.

    With ``u = command`` (M, 2) (already capped at max_speed), ``s = |u|``,
    ``psi = atan2(u_y, u_x)`` and the heading error ``e = wrap(psi - theta)``:

    - gear: reverse (-1) when ``cos e < REVERSE_ON_COS`` (the command points behind the car:
      the human walks towards a car already inside its safety distance, or a dead end);
      forward (+1) again when ``cos e > REVERSE_OFF_COS``; in between the gear is kept
      (:func:`car_gear`; from ``gear_command`` instead of ``command`` when given: the
      simulation chooses the gear from the command at the front-wheel centre and drives a
      reversing car with the command whose obstacle terms are taken at its rear bumper).
    - forward: ``phi_ref = clip(e, +-max_steer)`` (the front wheels point along the command)
      and ``v = s max(cos(psi - theta - phi), 0)`` (slow while the wheels point elsewhere).
    - reverse: ``e_r = wrap(psi - theta - pi)``, ``phi_ref = clip(-e_r, +-max_steer)`` (the
      rear leads; steering the other way is what makes backing up stable) and
      ``v = -s max(cos e_r, 0)``.
    - steering rate ``w = clip(min(k_s, 1/dt) (phi_ref - phi), +-max_steer_rate)``; wheel
      speed ``w_r = v / r``. With ``s = 0`` the wheels hold and the car stands.
    - with ``params.max_accel`` set and the previous signed speed ``speed (M,)`` (``r w_r``
      of the last step) given, ``v`` is kept within ``speed +- max_accel dt``.

    Returns ``(w_r (M,), w (M,), gear (M,))``; |r w_r| <= max_speed, |w| <= max rate.
    """
    theta, phi = pose[:, 2], pose[:, 3]
    s = np.minimum(np.hypot(command[:, 0], command[:, 1]), params.max_speed)
    psi = np.arctan2(command[:, 1], command[:, 0])
    e = wrap_angle(psi - theta)
    gear = car_gear(pose, gear, command if gear_command is None else gear_command)
    lim = params.max_steer_rad
    forward = gear > 0
    e_r = wrap_angle(psi - theta - np.pi)
    phi_ref = np.where(forward, np.clip(e, -lim, lim), np.clip(-e_r, -lim, lim))
    v = np.where(forward, s * np.maximum(np.cos(psi - theta - phi), 0.0),
                 -s * np.maximum(np.cos(e_r), 0.0))
    moving = s > 1e-12
    phi_ref = np.where(moving, phi_ref, phi)
    v = np.where(moving, v, 0.0)
    if params.max_accel is not None and speed is not None:
        dv = params.max_accel * dt
        v = np.clip(v, speed - dv, speed + dv)
    gain = min(params.steer_gain, 1.0 / dt)
    w = np.clip(gain * (phi_ref - phi), -params.max_steer_rate_rad, params.max_steer_rate_rad)
    return v / params.wheel_radius, w, gear


@dataclass(frozen=True, eq=False)
class Rects:
    """Oriented rectangles ``(M, K)``: M robots with K rectangles each, scene units.

    Rectangle (m, k) is ``centre[m, k] + a axis[m, k] + b perp(axis[m, k])`` for
    ``|a| <= half[k, 0]`` (half length, along ``axis``) and ``|b| <= half[k, 1]`` (half width).
    """

    centre: FloatArray
    """(M, K, 2)."""
    axis: FloatArray
    """(M, K, 2) unit vectors (cos, sin) of the length direction."""
    half: FloatArray
    """(K, 2) half length and half width."""

    @property
    def corners(self) -> FloatArray:
        """(M, K, 4, 2) corners, counter-clockwise from (+length, +width)."""
        u = self.axis
        v = np.stack((-u[..., 1], u[..., 0]), axis=-1)
        sa = np.array([1.0, -1.0, -1.0, 1.0])[:, None] * self.half[:, None, 0, None]  # (K,4,1)
        sb = np.array([1.0, 1.0, -1.0, -1.0])[:, None] * self.half[:, None, 1, None]
        return self.centre[..., None, :] + sa * u[..., None, :] + sb * v[..., None, :]


CAR_PARTS = ("body", "front_left", "front_right", "rear_left", "rear_right")
"""The rectangles of :func:`car_footprint`, in order."""


def car_local_rects(params: CarParams) -> tuple[FloatArray, FloatArray]:
    """Centres ``(5, 2)`` and sizes ``(5, 2)`` (length, width) of the car's rectangles in
    the car frame (x forward, origin the front-wheel centre), steering straight; order
    :data:`CAR_PARTS`. The body runs from ``front`` ahead of the front axle to ``rear``
    behind the rear axle; wheels are ``2 r`` long and ``tyre_width`` wide, centred at
    ``(0, +-d/2)`` and ``(-l, +-d/2)``.

    >>> c, size = car_local_rects(CarParams(5.0, 2.0, 0.4, 0.3, 0.5, 3.0))
    >>> c[0].tolist(), size[0].round(9).tolist(), size[1].round(9).tolist()
    ([-2.5, 0.0], [6.5, 1.6], [0.8, 0.16])
    """
    l, d = params.wheelbase, params.track
    centres = np.array([[0.5 * (params.front - l - params.rear), 0.0],
                        [0.0, 0.5 * d], [0.0, -0.5 * d], [-l, 0.5 * d], [-l, -0.5 * d]])
    wheel = (2.0 * params.wheel_radius, params.tyre_width)
    sizes = np.array([[l + params.front + params.rear, params.width], wheel, wheel, wheel,
                      wheel])
    return centres, sizes


def car_footprint(pose: FloatArray, params: CarParams) -> Rects:
    """The car's body and four wheels as oriented rectangles (:class:`Rects`, K = 5, order
    :data:`CAR_PARTS`) for poses ``(M, 4)``: the front wheels turned by ``phi``. What the
    sandbox draws, what collides and what the clearance is measured from."""
    local, sizes = car_local_rects(params)
    pose = np.asarray(pose, dtype=np.float64).reshape(-1, 4)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    centre = np.empty((pose.shape[0], 5, 2))
    centre[..., 0] = pose[:, 0, None] + c[:, None] * local[:, 0] - s[:, None] * local[:, 1]
    centre[..., 1] = pose[:, 1, None] + s[:, None] * local[:, 0] + c[:, None] * local[:, 1]
    ang = np.repeat(pose[:, 2, None], 5, axis=1)
    ang[:, 1:3] += pose[:, 3, None]
    axis = np.stack((np.cos(ang), np.sin(ang)), axis=-1)
    return Rects(centre=centre, axis=axis, half=0.5 * sizes)


def rect_point_distance(rects: Rects, points: ArrayLike) -> FloatArray:
    """Exact signed distance ``(M, K, P)`` from each rectangle to points ``(P, 2)``
    (negative inside: minus the depth to the nearest side).

    >>> r = Rects(np.zeros((1, 1, 2)), np.array([[[1.0, 0.0]]]), np.array([[1.0, 0.5]]))
    >>> rect_point_distance(r, [[3.0, 0.0], [2.0, 1.5], [0.0, 0.25]]).round(6).tolist()
    [[[2.0, 1.414214, -0.25]]]
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    dx = p[:, 0] - rects.centre[..., 0, None]  # (M, K, P)
    dy = p[:, 1] - rects.centre[..., 1, None]
    ux, uy = rects.axis[..., 0, None], rects.axis[..., 1, None]
    a = np.abs(dx * ux + dy * uy) - rects.half[:, 0, None]
    b = np.abs(dy * ux - dx * uy) - rects.half[:, 1, None]
    return _box_sdf(a, b)


def _box_sdf(a: FloatArray, b: FloatArray) -> FloatArray:
    """Signed distance to a box from (|local coordinate| - half size) per axis."""
    out = np.hypot(np.maximum(a, 0.0), np.maximum(b, 0.0))
    out += np.minimum(np.maximum(a, b), 0.0)
    return out


def rect_square_distance(rects: Rects, centres: ArrayLike, half: ArrayLike) -> FloatArray:
    """Exact signed distance ``(M, K, N)`` between rectangles and axis-aligned squares
    (centres ``(N, 2)``, half sides ``(N,)``): the gap when apart, minus the penetration
    depth (the shortest translation that separates them) when they overlap.

    Separating axes (the two normals of each) give the overlap; when apart, the gap between
    two convex polygons is reached at a corner of one of them, so it is the smallest
    distance from the corners of each to the other.

    >>> r = Rects(np.array([[[3.0, 0.0]]]), np.array([[[1.0, 0.0]]]), np.array([[1.0, 0.5]]))
    >>> float(rect_square_distance(r, [[0.0, 0.0]], [1.0])[0, 0, 0])
    1.0
    """
    cen = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    hs = np.asarray(half, dtype=np.float64).reshape(-1)
    ux, uy = rects.axis[..., 0, None], rects.axis[..., 1, None]  # (M, K, 1)
    ha, hb = rects.half[:, 0, None], rects.half[:, 1, None]  # (K, 1)
    ex = cen[:, 0] - rects.centre[..., 0, None]  # (M, K, N): square centre from rect centre
    ey = cen[:, 1] - rects.centre[..., 1, None]
    acx, acy = np.abs(ux), np.abs(uy)
    spread = hs * (acx + acy)  # the square's half extent along either rect axis
    overlap = np.minimum(
        np.minimum(ha + spread - np.abs(ex * ux + ey * uy),
                   hb + spread - np.abs(ey * ux - ex * uy)),
        np.minimum(ha * acx + hb * acy + hs - np.abs(ex),
                   ha * acy + hb * acx + hs - np.abs(ey)))
    # Apart: corners of the rectangle against the square ...
    corners = rects.corners  # (M, K, 4, 2)
    qx = np.abs(corners[..., 0, None] - cen[:, 0]) - hs  # (M, K, 4, N)
    qy = np.abs(corners[..., 1, None] - cen[:, 1]) - hs
    gap = _box_sdf(qx, qy).min(axis=-2)
    # ... and corners of the square against the rectangle (in its frame: (a, b) of the
    # square's centre plus each corner's offset hs (+-1, +-1) turned into that frame).
    a0, b0 = ex * ux + ey * uy, ey * ux - ex * uy  # (M, K, N)
    hs_u, hs_v = hs * (ux + uy), hs * (ux - uy)  # corner (1, 1) and (1, -1), frame coords
    da = np.stack((hs_u, -hs_v, -hs_u, hs_v), axis=-1)  # corners (1,1), (-1,1), (-1,-1), (1,-1)
    db = np.stack((hs_v, hs_u, -hs_v, -hs_u), axis=-1)
    a = np.abs(a0[..., None] + da) - ha[..., None]
    b = np.abs(b0[..., None] + db) - hb[..., None]
    np.minimum(gap, _box_sdf(a, b).min(axis=-1), out=gap)
    return np.where(overlap > 0, -overlap, gap)


def footprint_distance(rects: Rects, centres: ArrayLike, radii: ArrayLike,
                       square: ArrayLike) -> FloatArray:
    """Exact signed distance ``(M, K, N)`` from each rectangle to each obstacle body
    (circles of ``radii``, or axis-aligned squares of half side ``radii`` where ``square``);
    negative when they overlap. Vectorised over robots, rectangles and obstacles.

    >>> r = Rects(np.zeros((1, 1, 2)), np.array([[[1.0, 0.0]]]), np.array([[1.0, 0.5]]))
    >>> footprint_distance(r, [[3.0, 0.0], [0.0, -2.0]], [0.5, 0.5], [False, True]).tolist()
    [[[1.5, 1.0]]]
    """
    cen = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    rad = np.asarray(radii, dtype=np.float64).reshape(-1)
    sq = np.asarray(square, dtype=bool).reshape(-1)
    m, k = rects.centre.shape[:2]
    out = np.empty((m, k, cen.shape[0]))
    if (~sq).any():
        out[..., ~sq] = rect_point_distance(rects, cen[~sq]) - rad[~sq]
    if sq.any():
        out[..., sq] = rect_square_distance(rects, cen[sq], rad[sq])
    return out
