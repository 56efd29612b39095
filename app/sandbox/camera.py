"""Camera poses: the overview (from the -y side, the relief visible) and the top view
(straight down, +y up the screen), both framing what matters in a scene.

What matters (:func:`interest_box`): the obstacles, the critical points outside bodies,
the goal with its arrival circle, the robot's start and where it is now with its sensor
circle, the human and its path. The overview frames that box (and the surface's relief)
for the client's field of view and aspect; a scene of 160 m whose block fills a corner is
framed on the block, not on empty bounds.

Poses are pure functions; :func:`fly` moves a viser camera and :func:`set_reset_pose`
makes a pose what viser's own *Reset View* returns to. (The robot's pose is another
thing: :class:`app.sandbox.simulation.RobotPose`.)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import viser

from app.sandbox import viser_compat as compat
from qhcore.scene import Scene
from qhcore.types import Bounds, Point

__all__ = ["ViewPose", "fit_clip", "fly", "interest_box", "overview_pose", "set_reset_pose",
           "top_pose", "view_range"]

ViewPose = tuple[tuple[float, float, float], tuple[float, float, float]]
"""A camera's ``(position, look_at)``, world units (z up)."""

OVERVIEW_ELEVATION_DEG = 67.0
"""The overview looks at the scene from the -y side, this far above the horizon."""
TOP_ELEVATION_DEG = 89.5
"""The top view: straight down but for a hair (straight down has no 'up' on screen)."""
MIN_BOX = 0.35
"""The framed box is at least this share of the scene's extent on each side."""
FILL = 0.85
"""Share of the view's tightest half-size the framed box takes."""
NEAR = 3e-3
"""Near clipping plane and closest orbit, times the scene's extent (viser's fixed 0.01 and
1000 hid a 1 mm scene in front of the near plane and a 100 km one beyond the far one)."""
FAR = 1000.0
"""Far clipping plane, times the extent (the orbit may go out to a third of it)."""


def interest_box(scene: Scene, points: Iterable[Point] = (),
                 robot_xy: Point | None = None, margin: float = 0.12) -> Bounds:
    """The box round what matters in a scene (see the module docstring), grown by
    ``margin`` of its size, cut at the bounds (or at what reaches past them: a sensor
    circle); ``points`` are extra points to include (critical points), ``robot_xy`` where
    the robot is now.

    >>> from qhcore.scene import resolve_scene
    >>> (x0, y0), (x1, y1) = interest_box(resolve_scene("fig6_car_follows_human"))
    >>> (round(x0), round(y0)), (round(x1), round(y1))  # bounds: (-80, -60), (80, 60)
    ((-80, -52), (40, 42))
    """
    xs: list[float] = []
    ys: list[float] = []

    def disc(x: float, y: float, r: float = 0.0) -> None:
        xs.extend((x - r, x + r))
        ys.extend((y - r, y + r))

    for ob in scene.obstacles:
        disc(ob.position[0], ob.position[1], ob.radius)
    if scene.goal is not None:
        disc(*scene.goal.position, scene.goal.radius)
    if scene.robot is not None:
        reach = scene.robot.sensor_range or 0.0
        disc(*scene.robot.position, reach)
        if robot_xy is not None and all(math.isfinite(c) for c in robot_xy):
            disc(*robot_xy, reach)
    if scene.human is not None:
        disc(*scene.human.position, scene.human.follow_distance)
        for w in scene.human.waypoints:
            disc(*w)
    for p in points:
        disc(*p)
    (bx0, by0), (bx1, by1) = scene.bounds
    if not xs:
        return scene.bounds
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    least = MIN_BOX * scene.extent  # a lone body still shows the flow round it
    size = max(x1 - x0, y1 - y0, least)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    half_x = 0.5 * max(x1 - x0, least) + margin * size
    half_y = 0.5 * max(y1 - y0, least) + margin * size
    # the bounds' edges cut the box (the surface ends there), but a sensor circle that
    # reaches past them stays in view
    x0 = max(min(bx0, min(xs)), cx - half_x)
    x1 = min(max(bx1, max(xs)), cx + half_x)
    y0 = max(min(by0, min(ys)), cy - half_y)
    y1 = min(max(by1, max(ys)), cy + half_y)
    return (x0, y0), (x1, y1)


def _frame(box: Bounds, relief: float, elevation_deg: float, fov_rad: float,
           aspect: float) -> ViewPose:
    """The camera at ``elevation_deg`` on the -y side of ``box`` (and heights up to
    ``relief``) at the distance where the box fills :data:`FILL` of the view's half-size
    on its tightest side (bisection on the pinhole projection of the box's corners)."""
    (x0, y0), (x1, y1) = box
    look_at = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * relief])
    el = math.radians(elevation_deg)
    back = np.array([0.0, -math.cos(el), math.sin(el)])  # from look_at towards the camera
    right = np.array([1.0, 0.0, 0.0])
    up = np.cross(right, -back)
    corners = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (0.0, relief)])
    rel = corners - look_at
    t = math.tan(0.5 * fov_rad)
    a = max(aspect, 1e-3)

    def reach(dist: float) -> float:
        depth = dist - rel @ back  # along the line of sight, from the camera
        if depth.min() <= 0:
            return math.inf
        return float(max(np.abs(rel @ right / (depth * t * a)).max(),
                         np.abs(rel @ up / (depth * t)).max()))

    lo, hi = 0.0, max(x1 - x0, y1 - y0, 1e-9)
    while reach(hi) > FILL:
        lo, hi = hi, 2.0 * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reach(mid) > FILL else (lo, mid)
    position = look_at + hi * back
    return ((float(position[0]), float(position[1]), float(position[2])),
            (float(look_at[0]), float(look_at[1]), float(look_at[2])))


def overview_pose(scene: Scene, fov_rad: float = math.radians(75.0), aspect: float = 1.0,
                  box: Bounds | None = None, relief: float | None = None) -> ViewPose:
    """The overview: from the -y side at :data:`OVERVIEW_ELEVATION_DEG`, framing ``box``
    (default :func:`interest_box`) and the surface's relief (default a quarter of the
    extent) for a vertical field of view ``fov_rad`` and width/height ``aspect``."""
    return _frame(interest_box(scene) if box is None else box,
                  0.25 * scene.extent if relief is None else relief,
                  OVERVIEW_ELEVATION_DEG, fov_rad, aspect)


def top_pose(scene: Scene, fov_rad: float = math.radians(75.0), aspect: float = 1.0,
             box: Bounds | None = None, relief: float | None = None) -> ViewPose:
    """Straight down on ``box`` (default :func:`interest_box`), +y up the screen."""
    return _frame(interest_box(scene) if box is None else box,
                  0.25 * scene.extent if relief is None else relief,
                  TOP_ELEVATION_DEG, fov_rad, aspect)


def view_range(extent: float, close: float | None = None
               ) -> tuple[float, float, float, float]:
    """``(near, far, min_orbit, max_orbit)`` distances for a scene of ``extent`` units:
    scaled with it, so every extent the scene limits allow is in view; ``close`` (units)
    is how far a close-up's camera stands from its point (near plane and orbit come in).

    >>> [round(v, 4) for v in view_range(3.5)]
    [0.0105, 3500.0, 0.0105, 1166.6667]
    """
    near = NEAR * extent
    if close is not None:
        near = min(near, 0.05 * close)
    return near, FAR * extent, near, FAR * extent / 3.0


def fit_clip(cam: viser.CameraHandle, extent: float, close: float | None = None) -> None:
    """Set a client's clipping planes and orbit range for :func:`view_range`."""
    near, far, lo, hi = view_range(extent, close)
    cam.near = near
    cam.far = far
    try:
        cam.min_orbit_distance = lo
    except ValueError:  # above the current max (a larger scene than the last): widen first
        cam.max_orbit_distance = hi
        cam.min_orbit_distance = lo
    cam.max_orbit_distance = hi


def fly(cam: viser.CameraHandle, pose: ViewPose) -> None:
    """Move a client's camera to ``pose`` (z up)."""
    position, look_at = pose
    cam.up_direction = (0.0, 0.0, 1.0)
    # position first: setting it keeps the orientation and drags look_at along
    cam.position = position
    cam.look_at = look_at


def set_reset_pose(clients: Sequence[viser.ClientHandle], pose: ViewPose) -> None:
    """Make ``pose`` what viser's *Reset View* returns to, for these clients only (it
    returned to the server's initial camera: after a scene switch, an empty canvas).
    viser has no API for it (:func:`app.sandbox.viser_compat.send_initial_camera`): send it
    in a send window of its own (flush between), never with a move."""
    position, look_at = pose
    for client in clients:
        compat.send_initial_camera(client, position, look_at)
