"""The walking human (sec. 3): its walk along waypoints and its role in the robot's field.

The human walks at ``speed`` (units/s) straight from waypoint to waypoint and stops at the
last one; :func:`place_human` repositions it at any time (the sandbox's drag) and it walks on
from there to its next waypoint. Its velocity is the walking velocity (zero once it stops).

Its role in the command at a robot point ``p`` at distance ``r = |h - p|`` from the human
``h`` (``e = (h - p) / r``, ``D_f`` = follow_distance, ``D_s`` = safety_distance):

    attraction  r > D_a:   k_h (1 - exp(-k_a rho^2)) / rho * e,   rho = r - D_a
                           (the quasi-harmonic goal of eq. 5 put on the circle D_a:
                           harmonic k_h / rho far away, fading linearly to 0 at D_a)
    repulsion   r < D_r:   q_h (1 / r - 1 / D_r) * (-e)            (a source, zero at D_r)
    matching    always:    + v_human                                 (the "same speed")

with ``D_a = D_f - SETTLE_FRACTION (D_f - D_s)`` and ``D_r = D_s + SETTLE_FRACTION
(D_f - D_s)``. So the attraction acts everywhere beyond the follow distance and the source
everywhere inside the safety distance, and both end a quarter of the band inside it: in
the middle of the band, ``D_r <= r <= D_a``, the command is exactly the human's velocity and
the robot walks with it. Ending the terms exactly on the band's edges would put the robot's
resting distance *on* the edge (a robot trailing a walking human would hover at D_f, one
backing away from a human walking at it at D_s, in and out of the band half the time).
A human walking towards a robot inside D_s pushes it back at the human's own speed plus
the source, until it is back in the band.

Sensing (in :mod:`qhcore.sim`): the human counts only inside the sensor range (a hard
cut-off, which cannot chatter because the robot then drives to the *last
seen* position, where the human just was, with the attraction alone: :func:`goto_command`).
Before the human is first seen, the robot *searches* (:func:`search_command`): it drives at
full speed to a circle round the robot's ``search_point`` (default: the centre of the
bounds) and patrols that circle counter-clockwise until the human comes into range (a car
patrols at 1.5 x its full-lock radius, a holonomic robot at half its sensor range).

>>> import numpy as np
>>> hp = HumanParams(speed=1.0, waypoints=np.array([[1.0, 0.0], [1.0, 1.0]]))
>>> hs = walk(hp, human_start(hp, (0.0, 0.0)), 1.5)
>>> hs.position.round(6).tolist(), hs.target
([1.0, 0.5], 1)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from qhcore.field import SETTLE_FRACTION, attraction_speed, human_band, human_speed
from qhcore.scene import Human
from qhcore.types import FloatArray

__all__ = [
    "SETTLE_FRACTION",
    "HumanParams",
    "HumanState",
    "goto_command",
    "human_command",
    "human_start",
    "place_human",
    "search_command",
    "walk",
]

# SETTLE_FRACTION (how far inside the band, a fraction of its width, the attraction and the
# source end) and the radial speed f(r) are :mod:`qhcore.field`'s: the displayed field's
# human term (without + v_human) is the same function.


@dataclass(frozen=True)
class HumanParams:
    """The human's constants (see :class:`qhcore.scene.Human` for units)."""

    speed: float = 1.0
    waypoints: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    """(K, 2) waypoints, units."""
    follow_distance: float = 2.0
    safety_distance: float = 1.0
    attraction_gain: float = 1.0
    """k_h, units^2/s."""
    attraction_k: float = 1.0
    """k_a, 1/units^2."""
    repulsion: float = 1.0
    """q_h, units^2/s."""
    radius: float = 0.3
    """Body radius for collisions, units."""

    @classmethod
    def from_human(cls, h: Human) -> HumanParams:
        return cls(
            speed=h.speed, waypoints=np.array(h.waypoints, dtype=np.float64).reshape(-1, 2),
            follow_distance=h.follow_distance, safety_distance=h.safety_distance,
            attraction_gain=h.attraction_gain, attraction_k=h.attraction_k,
            repulsion=h.repulsion, radius=h.radius,
        )


@dataclass(frozen=True)
class HumanState:
    """Where the human is: ``position (2,)`` units, ``velocity (2,)`` units/s, and the index
    ``target`` of the waypoint it walks to (``len(waypoints)`` once it has arrived)."""

    position: FloatArray
    velocity: FloatArray
    target: int

    def finished(self, params: HumanParams) -> bool:
        """True once the human stands at its last waypoint (or has none)."""
        return self.target >= len(params.waypoints)


def _velocity_to(params: HumanParams, position: FloatArray, target: int) -> FloatArray:
    if target >= len(params.waypoints):
        return np.zeros(2)
    d = params.waypoints[target] - position
    n = float(np.hypot(d[0], d[1]))
    return d * (params.speed / n) if n > 1e-12 else np.zeros(2)


def human_start(params: HumanParams, position: ArrayLike) -> HumanState:
    """The human at ``position`` (2,), about to walk to its first waypoint."""
    p = np.asarray(position, dtype=np.float64).reshape(2)
    return HumanState(position=p, velocity=_velocity_to(params, p, 0), target=0)


def place_human(params: HumanParams, state: HumanState, position: ArrayLike) -> HumanState:
    """The human moved to ``position`` (a drag); it walks on to the same next waypoint."""
    p = np.asarray(position, dtype=np.float64).reshape(2)
    return HumanState(position=p, velocity=_velocity_to(params, p, state.target),
                      target=state.target)


def walk(params: HumanParams, state: HumanState, dt: float) -> HumanState:
    """The human after ``dt`` s of walking at its speed along the waypoints (exact: it can
    pass several waypoints in one step and stops at the last)."""
    p = state.position.copy()
    target = state.target
    budget = params.speed * dt
    while target < len(params.waypoints) and budget > 0:
        d = params.waypoints[target] - p
        n = float(np.hypot(d[0], d[1]))
        if n <= budget:
            p = params.waypoints[target].copy()
            budget -= n
            target += 1
        else:
            p = p + d * (budget / n)
            budget = 0.0
    return HumanState(position=p, velocity=_velocity_to(params, p, target), target=target)


def human_command(params: HumanParams, p: FloatArray, h: FloatArray,
                  h_velocity: FloatArray) -> FloatArray:
    """The human's terms of the command at robot points ``p (M, 2)`` for a human at
    ``h (2,)`` or ``(M, 2)`` walking with ``h_velocity``; returns (M, 2) units/s.

    The attraction and the source are :func:`qhcore.field.human_speed` (the displayed
    field's human term); the matching adds ``h_velocity``."""
    d = h - p
    r = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
    e = d / r[:, None]
    d_r, d_a = human_band(params.follow_distance, params.safety_distance)
    f = human_speed(r, d_r, d_a, params.attraction_gain, params.attraction_k,
                    params.repulsion)
    return f[:, None] * e + h_velocity


def goto_command(params: HumanParams, p: FloatArray, target: FloatArray) -> FloatArray:
    """Drive to ``target (M, 2)`` (last seen position, or the search point) with the same
    quasi-harmonic attraction, stopping smoothly on it; returns (M, 2) units/s."""
    d = target - p
    r = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    return (attraction_speed(r, params.attraction_gain, params.attraction_k) / r)[:, None] * d


def search_command(p: FloatArray, centre: ArrayLike, radius: float, speed: float) -> FloatArray:
    """Patrol field (M, 2), units/s: ``speed * unit(perp(e) + (R - r) / R * e)`` with
    ``e = (p - c) / r``: from afar it heads for the circle of radius ``R`` round ``c``, on the
    circle it runs counter-clockwise along it (a stable limit cycle)."""
    d = p - np.asarray(centre, dtype=np.float64)
    r = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    e = d / r[:, None]
    perp = np.stack((-e[:, 1], e[:, 0]), axis=-1)
    u = perp + ((radius - r) / radius)[:, None] * e
    n = np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-12)
    return u * (speed / n)[:, None]
