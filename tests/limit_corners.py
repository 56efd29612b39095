"""Scenes at the corners of the bounds' limits (``qhcore.scene``): shared by the tests that
check every scene inside the limits draws (sandbox frame, ``analyze``, ``simulate``).

The corners: the smallest and the largest sides, the aspect ratio at its limit both ways
(wide and tall), centred on the origin or with a corner as far from it as allowed (both
signs). Each has a goal, two obstacles (a square and a circle), a robot with a sensor range
and, in the car variants, a car following a walking human: every layer has something to
draw. Sizes scale with the shorter side.
"""

from __future__ import annotations

from typing import Any

from qhcore.scene import MAX_ASPECT, MAX_OFFSET, MAX_SIDE, MIN_SIDE, Scene, parse_scene

Bounds = tuple[tuple[float, float], tuple[float, float]]


def corner_bounds(size: str, aspect: int, offset: int) -> Bounds:
    """``size`` "min" (the shorter side is MIN_SIDE) or "max" (the longer is MAX_SIDE);
    ``aspect`` 1, +1 (wide, at MAX_ASPECT) or -1 (tall); ``offset`` 0 (centred), +1 (the
    upper corner MAX_OFFSET longer sides from the origin) or -1 (the lower corner)."""
    a = MAX_ASPECT if aspect else 1.0
    short, long = (MIN_SIDE, MIN_SIDE * a) if size == "min" else (MAX_SIDE / a, MAX_SIDE)
    w, h = (long, short) if aspect >= 0 else (short, long)
    if offset == 0:
        x0, y0 = -w / 2, -h / 2
    elif offset > 0:
        far = MAX_OFFSET * long
        x0, y0 = far - w, far - h
    else:
        x0 = y0 = -MAX_OFFSET * long
    return (x0, y0), (x0 + w, y0 + h)


def corner_scene(bounds: Bounds, car: bool = False) -> Scene:
    """A scene filling ``bounds`` (see the module docstring)."""
    (x0, y0), (x1, y1) = bounds
    w, h = x1 - x0, y1 - y0
    wide, s = w >= h, min(w, h)

    def at(u: float, v: float) -> list[float]:  # u along the longer side, v across
        return [x0 + (u if wide else v) * w, y0 + (v if wide else u) * h]

    robot: dict[str, Any] = {"position": at(0.2, 0.5), "heading_deg": 0.0 if wide else 90.0,
                             "max_speed": 0.3 * s, "sensor_range": 0.3 * s,
                             "sensor_fade": 0.05 * s, "radius": 0.01 * s}
    data: dict[str, Any] = {
        "name": "corner", "bounds": [list(bounds[0]), list(bounds[1])], "field": {"k_t": 0.5},
        "goal": {"position": at(0.8, 0.5), "k": 4 / s**2, "radius": 0.05 * s},
        "obstacles": [{"position": at(0.5, 0.45), "q": 0.2, "radius": 0.03 * s,
                       "shape": "square"},
                      {"position": at(0.5, 0.55), "q": 0.2, "radius": 0.03 * s}],
        "robot": robot, "simulation": {"duration": 0.5, "dt": 0.01}}
    if car:
        robot.update(model="car", wheelbase=0.04 * s, track=0.02 * s, wheel_radius=0.005 * s,
                     max_steer_deg=30.0, max_steer_rate_deg=60.0)
        data["human"] = {"position": at(0.4, 0.5), "speed": 0.1 * s,
                         "waypoints": [at(0.9, 0.5)], "follow_distance": 0.2 * s,
                         "safety_distance": 0.1 * s, "radius": 0.02 * s}
    return parse_scene(data, "corner")


CORNERS = [(size, aspect, offset) for size in ("min", "max") for aspect in (0, 1, -1)
           for offset in (0, 1, -1)]
"""Every corner: (size, aspect, offset) for :func:`corner_bounds`."""


_ASPECT = {0: "square", 1: "wide", -1: "tall"}
_OFFSET = {0: "centred", 1: "far+", -1: "far-"}


def corner_id(corner: tuple[str, int, int]) -> str:
    size, aspect, offset = corner
    return f"{size}-{_ASPECT[aspect]}-{_OFFSET[offset]}"
