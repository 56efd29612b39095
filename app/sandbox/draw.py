"""Drawing: one function per layer, each replacing its own scene nodes.

Callers (the loop) pass already-computed arrays; nothing here computes the field except
cheap heights of single objects. Node names: ``/field/*`` surface, streamlines, arrows;
``/critical`` markers and labels; ``/trace`` the critical points' paths over k_t;
``/inspect`` the close-up; ``/objects`` obstacles, goal,
human, robot start; ``/robot`` the simulated robot, trail and sensor circle.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.sandbox.analysis import CriticalPoint, RestAnnulus
from app.sandbox.labels import Placement
from app.sandbox.simulation import Pose
from app.sandbox.surface import HeightMap, SurfaceMesh, surface_glb
from qhcore import robots as rb
from qhcore.continuation import Trace
from qhcore.scene import Robot, Scene

KIND_RGB: dict[str, tuple[int, int, int]] = {
    "saddle": (230, 60, 60),
    "stable node": (40, 160, 255),
    "unstable node": (255, 150, 0),
    "stable focus": (40, 200, 200),
    "unstable focus": (255, 100, 200),
    "center": (255, 255, 255),
    "degenerate": (160, 160, 160),
}


@dataclass
class FieldNodes:
    """Handles of the field layer; the bytes sent for the last update (for the benchmark)."""

    surface: viser.GlbHandle | None = None
    streamlines: viser.LineSegmentsHandle | None = None
    arrows: viser.SceneNodeHandle | None = None
    bytes_last: int = 0


def _drop(handle: viser.SceneNodeHandle | None) -> None:
    """Remove a node and its children. Re-adding a parent under the same name keeps the
    old children in viser, so a layer rebuilt with fewer parts must remove the old tree."""
    if handle is not None and not handle._impl.removed:
        handle.remove()


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    """wxyz of a rotation by ``angle`` rad about +z."""
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def draw_surface(api: viser.SceneApi, nodes: FieldNodes, glb: bytes, visible: bool) -> int:
    """Replace the height surface (GLB bytes from the compute pool); returns their size."""
    nodes.surface = api.add_glb("/field/surface", glb, visible=visible,
                                cast_shadow=False, receive_shadow=False)
    return len(glb)


def draw_streamlines(api: viser.SceneApi, nodes: FieldNodes, points: NDArray[np.float32],
                     colors: NDArray[np.uint8], visible: bool) -> int:
    """One line-segments node for every streamline: ``points`` (M, 2, 3) already on the
    surface, ``colors`` (M, 2, 3) RGB. Returns the payload size, bytes."""
    if len(points) == 0 or not visible:
        if nodes.streamlines is not None:
            nodes.streamlines.visible = False
        return 0
    nodes.streamlines = api.add_line_segments(
        "/field/streamlines", points, colors, thickness=1.5, thickness_units="screen")
    return points.nbytes + colors.nbytes


def draw_arrows(api: viser.SceneApi, nodes: FieldNodes, points: NDArray[np.float32],
                colors: NDArray[np.uint8], extent: float, visible: bool) -> None:
    """Arrows of the shown command field (computed with the frame) on a coarse grid."""
    if not visible or len(points) == 0:
        if nodes.arrows is not None:
            nodes.arrows.visible = False
        return
    nodes.arrows = api.add_arrows("/field/arrows", points, colors,
                                  shaft_radius=0.002 * extent, head_radius=0.006 * extent,
                                  head_length=0.012 * extent)


@dataclass
class CriticalNodes:
    """Marker and label handles, reused while the list of kinds is unchanged (a drag)."""

    frame: viser.FrameHandle | None = None
    key: tuple[object, ...] | None = None
    inspect: viser.FrameHandle | None = None
    """The close-up's frame (see :func:`draw_inspect`)."""
    markers: list[viser.IcosphereHandle] = field(default_factory=list)
    labels: list[viser.LabelHandle] = field(default_factory=list)


TRAP_RGB = (230, 0, 230)
"""Traps (stable points of the robot's field that are not the goal's) are magenta."""


def kind_text(c: CriticalPoint) -> str:
    """The point's kind in words: ``saddle``, ``trap (stable node)``, ...
    (inside a body)."""
    kind = f"trap ({c.kind})" if c.trap else c.kind
    return kind + (" (inside a body)" if c.inside_obstacle else "")


def places(extent: float, base: int) -> int:
    """Decimals for coordinates in a scene of ``extent`` units: ``base`` for a scene of a
    few units, more for a smaller one (a 1 mm scene's saddle was "(-0.00000, -0.00000)").

    >>> places(3.5, 5), places(160.0, 5), places(1e-3, 5)
    (5, 5, 8)
    """
    return base + max(0, -math.floor(math.log10(extent)))


def _critical_text(i: int, c: CriticalPoint, extent: float = 1.0) -> str:
    d = places(extent, 5)
    return f"{i}: {kind_text(c)} ({c.position[0]:.{d}f}, {c.position[1]:.{d}f})"


def marker_rgb(c: CriticalPoint) -> tuple[int, int, int]:
    if c.inside_obstacle:
        return (150, 150, 150)
    if c.trap:
        return TRAP_RGB
    return KIND_RGB.get(c.kind, (200, 200, 200))


def draw_critical(api: viser.SceneApi, nodes: CriticalNodes, points: list[CriticalPoint],
                  hm: HeightMap, extent: float, font: float = 1.0,
                  placements: Sequence[Placement] | None = None,
                  lift: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None
                  ) -> None:
    """A marker (coloured by kind, grey inside a body) and a label (kind and coordinates)
    per critical point outside the bodies. ``font`` is the labels' screen scale,
    ``placements`` their anchors and visibility (:func:`app.sandbox.labels.declutter`);
    ``lift`` gives the lowest height each marker may sit at (above the bodies' drawn
    tops, so a point on a body's edge is not hidden under it)."""
    xy = np.array([c.position for c in points], dtype=np.float64).reshape(-1, 2)
    z = hm.z_at(xy) + 0.01 * extent
    if lift is not None and len(xy):
        z = np.maximum(z, lift(xy))
    anchors = tuple(p.anchor for p in placements) if placements is not None else None
    key = (tuple((c.kind, c.inside_obstacle, c.trap) for c in points), extent, round(font, 2),
           anchors)
    if nodes.frame is not None and key == nodes.key:
        for i, (c, zi) in enumerate(zip(points, z, strict=True)):
            nodes.markers[i].position = (c.position[0], c.position[1], float(zi))
            nodes.labels[i].text = _critical_text(i, c, extent)
            nodes.labels[i].visible = _label_visible(c, placements, i)
        return
    nodes.key = key
    _drop(nodes.frame)  # else markers of a longer previous list stay on screen
    nodes.frame = api.add_frame("/critical", show_axes=False)
    nodes.markers, nodes.labels = [], []
    for i, (c, zi) in enumerate(zip(points, z, strict=True)):
        colour = marker_rgb(c)
        nodes.markers.append(api.add_icosphere(
            f"/critical/p{i}", radius=0.012 * extent, color=colour,
            position=(c.position[0], c.position[1], float(zi)), subdivisions=2))
        anchor = placements[i].anchor if placements is not None else "bottom-center"
        nodes.labels.append(api.add_label(
            f"/critical/p{i}/label", _critical_text(i, c, extent), position=(0.0, 0.0, 0.0),
            font_screen_scale=font, anchor=anchor,  # type: ignore[arg-type]
            visible=_label_visible(c, placements, i)))


def _label_visible(c: CriticalPoint, placements: Sequence[Placement] | None, i: int) -> bool:
    # Stagnation points inside a body are listed in the panel but not labelled: the robot
    # never gets there, and in block scenes their labels bury the rest.
    if c.inside_obstacle:
        return False
    return placements is None or placements[i].visible


def label_texts(points: Sequence[CriticalPoint], extent: float = 1.0) -> list[str]:
    return [_critical_text(i, c, extent) for i, c in enumerate(points)]


def label_priority(points: Sequence[CriticalPoint]) -> list[int]:
    """Which labels win a contested spot: traps, then saddles, then the others."""
    return [0 if c.trap else 1 if c.kind == "saddle" else 3 if c.inside_obstacle else 2
            for c in points]


def critical_markdown(points: list[CriticalPoint], rings: Sequence[RestAnnulus] = (),
                      done: bool = True, extent: float = 1.0) -> str:
    """The panel's table of critical points (and rest rings round a standing human)."""
    if not done:
        return "_Critical points of the robot's field: computed when the drag ends._"
    lines = []
    if points:
        lines = ["| # | kind | x | y |", "|---|---|---|---|"]
        d = places(extent, 6)
        lines += [f"| {i} | {kind_text(c)} | {c.position[0]:.{d}f} | {c.position[1]:.{d}f} |"
                  for i, c in enumerate(points)]
    else:
        lines = ["_No critical point inside the bounds._"]
    for r in rings:
        lines.append(f"\nEvery point between {r.inner_radius:.3g} and {r.outer_radius:.3g} "
                     f"from ({r.center[0]:.3g}, {r.center[1]:.3g}) is a rest point (the "
                     "standing human's follow band).")
    return "\n".join(lines)


def draw_inspect(api: viser.SceneApi, nodes: CriticalNodes, local: SurfaceMesh | None,
                 point: CriticalPoint | None, base_z: float, half_width: float) -> None:
    """The close-up: a fine log-speed surface around the point, or nothing."""
    _drop(nodes.inspect)  # e.g. the axis line of a previous close-up
    nodes.inspect = None
    if local is None or point is None:
        return
    nodes.inspect = api.add_frame("/inspect", show_axes=False, position=(0.0, 0.0, base_z))
    api.add_glb("/inspect/surface", surface_glb(local),
                cast_shadow=False, receive_shadow=False)
    top = float(local.vertices[:, 2].max()) if len(local.vertices) else 0.0
    zmin = float(local.vertices[:, 2].min()) if len(local.vertices) else 0.0
    api.add_icosphere("/inspect/point", radius=0.03 * half_width,
                      color=KIND_RGB.get(point.kind, (200, 200, 200)),
                      position=(point.position[0], point.position[1], zmin))
    d = max(6, places(half_width, 3))
    api.add_label("/inspect/label", f"{point.kind} at ({point.position[0]:.{d}f}, "
                  f"{point.position[1]:.{d}f}); close-up of log10 |v|, +-{half_width:.3g}",
                  position=(point.position[0], point.position[1], top + 0.1 * half_width),
                  anchor="bottom-center")
    # a stick from the point up through the surface, and the symmetry axis x = 0 drawn
    # across the top of the close-up (the paper's Fig. 3 saddle sits 0.0025 off it); under
    # the surface, at its lowest height, the axis was hidden by the surface itself
    px, py = point.position
    api.add_line_segments("/inspect/stick", np.array([[[px, py, zmin], [px, py, top]]],
                          dtype=np.float32), KIND_RGB.get(point.kind, (200, 200, 200)),
                          thickness=3.0, thickness_units="screen")
    y0, y1 = py - half_width, py + half_width
    if abs(px) < half_width:
        api.add_line_segments("/inspect/axis", np.array([[[0, y0, top], [0, y1, top]]],
                              dtype=np.float32), (255, 255, 255), thickness=2.0,
                              thickness_units="screen")
        api.add_label("/inspect/axis_label", "x = 0", position=(0.0, y1, top),
                      anchor="bottom-center", font_screen_scale=0.7)


def _circle(cx: float, cy: float, r: float, z: float, n: int = 64) -> NDArray[np.float32]:
    a = np.linspace(0, 2 * np.pi, n + 1)
    p = np.c_[cx + r * np.cos(a), cy + r * np.sin(a), np.full(n + 1, z)]
    return np.stack([p[:-1], p[1:]], 1).astype(np.float32)


def _octahedron(r: float, h: float) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    v = np.array([[r, 0, 0], [0, r, 0], [-r, 0, 0], [0, -r, 0], [0, 0, h], [0, 0, -h]],
                 dtype=np.float32)
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4],
                  [1, 0, 5], [2, 1, 5], [3, 2, 5], [0, 3, 5]], dtype=np.uint32)
    return v, f


@dataclass
class ObjectNodes:
    """Scene-object handles; moved in place while their structure (count, sizes, style,
    selection) is unchanged, since creating viser nodes costs about a millisecond each."""

    key: tuple[object, ...] | None = None
    handles: dict[str, viser.SceneNodeHandle] = field(default_factory=dict)
    frame: viser.FrameHandle | None = None
    positions: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Where each node was last put (nobody else moves them)."""


def _object_positions(scene: Scene, hm: HeightMap) -> dict[str, tuple[float, float, float]]:
    """Where each object node sits (x, y on the plane, z on the surface), units."""
    ext = scene.extent
    top = float(hm.z(np.array([hm.hi], dtype=np.float32))[0])
    out: dict[str, tuple[float, float, float]] = {}
    for i, ob in enumerate(scene.obstacles):
        out[f"/objects/obstacle_{i}"] = (ob.position[0], ob.position[1], top + 0.015 * ext)
    named = [("goal", scene.goal), ("human", scene.human), ("robot_start", scene.robot)]
    pts = [(n, o.position) for n, o in named if o is not None]
    if pts:
        z = hm.z_at(np.array([p for _, p in pts], dtype=np.float64))
        for (name, p), zi in zip(pts, z, strict=True):
            out[f"/objects/{name}"] = (float(p[0]), float(p[1]), float(zi))
    return out


def _objects_key(scene: Scene, style: str, target: str | None) -> tuple[object, ...]:
    return (style, target, tuple((o.shape, o.radius) for o in scene.obstacles),
            None if scene.goal is None else scene.goal.radius,
            None if scene.human is None else (scene.human.follow_distance,
                                              scene.human.safety_distance,
                                              scene.human.position, scene.human.waypoints),
            scene.robot is None, scene.extent)


SELECTED_RGB = (230, 130, 0)
"""The selected object is drawn orange."""


def body_top(scene: Scene, hm: HeightMap) -> float:
    """Height of the drawn bodies' tops (they sit above the whole surface), display units."""
    top = float(hm.z(np.array([hm.hi], dtype=np.float32))[0])
    return top + 0.045 * scene.extent


def draw_objects(api: viser.SceneApi, nodes: ObjectNodes, scene: Scene, hm: HeightMap,
                 style: str, target: str | None,
                 on_pick: Callable[[str], None] | None = None) -> None:
    """Obstacles (black squares as in the paper, or cylinders), goal with its arrival
    circle, human with its path and follow/safety circles, robot start. The selected
    object (``target``) is orange; clicking an object calls ``on_pick(target)``."""
    ext = scene.extent
    pos = _object_positions(scene, hm)
    key = _objects_key(scene, style, target)
    if key == nodes.key and all(name in nodes.handles for name in pos):
        for name, p in pos.items():  # only positions changed: move the nodes that moved
            if nodes.positions.get(name) != p:  # (viser's own check costs 20x more)
                nodes.handles[name].position = p
        nodes.positions = pos
        return
    nodes.key = key
    _drop(nodes.frame)  # a removed obstacle, or the human of the previous scene
    nodes.frame = api.add_frame("/objects", show_axes=False)
    h: dict[str, viser.SceneNodeHandle] = {}

    def pickable(handle: Any, name: str) -> None:  # the handles that take clicks
        if on_pick is not None:
            handle.on_click(lambda _event: on_pick(name))

    for i, ob in enumerate(scene.obstacles):
        name = f"/objects/obstacle_{i}"
        r = max(ob.radius, 0.005 * ext)
        colour = SELECTED_RGB if target == f"obstacle:{i}" else (15, 15, 15)
        if style == "cylinder" or ob.shape == "circle":
            h[name] = api.add_cylinder(name, radius=r, height=0.03 * ext, color=colour,
                                       position=pos[name])
        else:
            h[name] = api.add_box(name, color=colour, dimensions=(2 * r, 2 * r, 0.03 * ext),
                                  position=pos[name])
        pickable(h[name], f"obstacle:{i}")
    if scene.goal is not None:
        v, f = _octahedron(0.025 * ext, 0.035 * ext)
        h["/objects/goal"] = api.add_frame("/objects/goal", show_axes=False,
                                           position=pos["/objects/goal"])
        diamond = api.add_mesh_simple(
            "/objects/goal/diamond", v, f, flat_shading=True, position=(0.0, 0.0, 0.035 * ext),
            color=SELECTED_RGB if target == "goal" else (255, 215, 0))
        pickable(diamond, "goal")
        api.add_line_segments("/objects/goal/circle",
                              _circle(0.0, 0.0, scene.goal.radius, 0.005 * ext),
                              (255, 215, 0), thickness=2.0, thickness_units="screen")
    if scene.human is not None:
        hum = scene.human
        h["/objects/human"] = api.add_frame("/objects/human", show_axes=False,
                                            position=pos["/objects/human"])
        body_r = max(getattr(hum, "radius", 0.0) or 0.0, 0.006 * ext)
        body = api.add_cylinder("/objects/human/body", radius=body_r, height=0.025 * ext,
                                color=SELECTED_RGB if target == "human" else (30, 200, 80),
                                position=(0.0, 0.0, 0.0125 * ext))
        pickable(body, "human")
        api.add_line_segments("/objects/human/follow", _circle(
            0.0, 0.0, hum.follow_distance, 0.004 * ext), (30, 200, 80),
            thickness=1.0, thickness_units="screen")
        api.add_line_segments("/objects/human/safety", _circle(
            0.0, 0.0, hum.safety_distance, 0.004 * ext), (230, 60, 60),
            thickness=1.0, thickness_units="screen")
        way = np.array([hum.position, *hum.waypoints], dtype=np.float64)
        if len(way) > 1:
            wz = hm.z_at(way) + 0.006 * ext
            p = np.c_[way, wz].astype(np.float32)
            api.add_line_segments("/objects/human_path", np.stack([p[:-1], p[1:]], 1),
                                  (30, 200, 80), thickness=2.0, thickness_units="screen")
    if scene.robot is not None:
        h["/objects/robot_start"] = api.add_icosphere(
            "/objects/robot_start", radius=0.012 * ext, position=pos["/objects/robot_start"],
            color=SELECTED_RGB if target == "robot" else (120, 120, 255), opacity=0.7)
        pickable(h["/objects/robot_start"], "robot")
    nodes.handles = h
    nodes.positions = pos


@dataclass
class RobotNodes:
    frame: viser.FrameHandle | None = None
    front_left: viser.SceneNodeHandle | None = None
    front_right: viser.SceneNodeHandle | None = None
    model: str = ""
    extras: list[viser.SceneNodeHandle] = field(default_factory=list)
    trail: viser.LineSegmentsHandle | None = None
    sensor: viser.LineSegmentsHandle | None = None


def build_robot(api: viser.SceneApi, nodes: RobotNodes, robot: Robot | None,
                extent: float) -> None:
    """(Re)create the robot's body: a disc with an arrowhead, or a car with four wheels."""
    for old in (nodes.frame, nodes.trail, nodes.sensor):  # the previous scene's robot
        _drop(old)
    nodes.frame = nodes.trail = nodes.sensor = None
    if robot is None:
        return
    nodes.frame = api.add_frame("/robot", show_axes=False)
    nodes.model = robot.model
    if robot.model == "holonomic":
        r = max(robot.radius, 0.03 * extent)
        api.add_cylinder("/robot/body", radius=r, height=0.2 * r, color=(60, 90, 255),
                         position=(0.0, 0.0, 0.1 * r))
        tri = np.array([[1.9 * r, 0, 0.25 * r], [0.6 * r, 0.7 * r, 0.25 * r],
                        [0.6 * r, -0.7 * r, 0.25 * r]], dtype=np.float32)
        api.add_mesh_simple("/robot/arrow", tri, np.array([[0, 1, 2]], dtype=np.uint32),
                            color=(255, 255, 255), side="double")
        nodes.front_left = nodes.front_right = None
        return
    # car: reference point (x, y) is the front-wheel centre (eq. 6); body extends backwards.
    # The rectangles are the simulation's own footprint (qhcore.robots.car_local_rects).
    params = rb.CarParams.from_robot(robot)
    l, d, wr = params.wheelbase, params.track, params.wheel_radius
    centres, sizes = rb.car_local_rects(params)
    boxes = dict(zip(rb.CAR_PARTS, zip(centres.tolist(), sizes.tolist(), strict=True),
                     strict=True))
    (bx, by), (blen, bwid) = boxes["body"]
    api.add_box("/robot/body", color=(60, 90, 255), dimensions=(blen, bwid, 0.3 * wr),
                position=(bx, by, 1.2 * wr))
    for name in ("rear_left", "rear_right"):
        (x, y), (wl, ww) = boxes[name]
        api.add_box(f"/robot/{name}", color=(20, 20, 20), dimensions=(wl, ww, 2 * wr),
                    position=(x, y, wr))
    (x, y), (wl, ww) = boxes["front_left"]
    nodes.front_left = api.add_box("/robot/front_left", color=(20, 20, 20),
                                   dimensions=(wl, ww, 2 * wr), position=(x, y, wr))
    (x, y), (wl, ww) = boxes["front_right"]
    nodes.front_right = api.add_box("/robot/front_right", color=(20, 20, 20),
                                    dimensions=(wl, ww, 2 * wr), position=(x, y, wr))
    tri = np.array([[0.6 * l, 0, 1.5 * wr], [0.2 * l, 0.25 * d, 1.5 * wr],
                    [0.2 * l, -0.25 * d, 1.5 * wr]], dtype=np.float32)
    api.add_mesh_simple("/robot/arrow", tri, np.array([[0, 1, 2]], dtype=np.uint32),
                        color=(255, 255, 255), side="double")


def draw_robot(api: viser.SceneApi, nodes: RobotNodes, pose: Pose, z: float,
               robot: Robot | None, trail: NDArray[np.float64], trail_z: NDArray[np.float32],
               human: tuple[float, float] | None, human_z: float, extent: float,
               human_node: viser.SceneNodeHandle | None = None,
               presentation: bool = False) -> None:
    """Move the robot, turn its front wheels by phi, redraw trail and sensor circle."""
    if robot is None or nodes.frame is None:
        return
    nodes.frame.position = (pose.x, pose.y, z)
    nodes.frame.wxyz = _quat_z(pose.theta)
    if nodes.front_left is not None and nodes.front_right is not None:
        nodes.front_left.wxyz = nodes.front_right.wxyz = _quat_z(pose.phi)
    if len(trail) < 2:  # just reset: no trail of the previous run
        _drop(nodes.trail)
        nodes.trail = None
    else:
        p = np.c_[trail, trail_z].astype(np.float32)
        nodes.trail = api.add_line_segments(
            "/robot_trail", np.stack([p[:-1], p[1:]], 1), (60, 90, 255),
            thickness=4.0 if presentation else 2.5, thickness_units="screen")
    if robot.sensor_range is not None:
        rng = robot.sensor_range
        circ = _circle(pose.x, pose.y, rng, z + 0.003 * extent, 96)
        a = np.linspace(0, 2 * np.pi, 12, endpoint=False) + pose.theta
        c = np.array([pose.x, pose.y, z + 0.003 * extent], dtype=np.float32)
        rad = np.stack([np.broadcast_to(c, (12, 3)), np.c_[
            pose.x + rng * np.cos(a), pose.y + rng * np.sin(a),
            np.full(12, c[2])]], 1).astype(np.float32)
        nodes.sensor = api.add_line_segments(
            "/robot_sensor", np.concatenate([circ, rad]), (120, 140, 255),
            thickness=2.0 if presentation else 1.0, thickness_units="screen")
    if human is not None and human_node is not None:
        human_node.position = (human[0], human[1], human_z)


@dataclass
class TraceNodes:
    """The k_t trace's handles: its paths, the points at the current k_t, the events."""

    frame: viser.FrameHandle | None = None
    paths: viser.LineSegmentsHandle | None = None
    now: viser.PointCloudHandle | None = None
    events: list[viser.IcosphereHandle] = field(default_factory=list)
    event_labels: list[viser.LabelHandle] = field(default_factory=list)
    key: object = None
    n_segments: int = 0


EVENT_RGB = (230, 0, 230)
"""Events of the trace (a saddle and a node meeting, two saddles meeting) are magenta."""


def event_text(kind: str, value: float) -> str:
    return f"{kind}: k_t = {value:.3f}"


def trace_segments(trace: Trace, hm: HeightMap, extent: float,
                   lift: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None
                   ) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Every branch's path as segments on the surface (a hair above it and above the
    bodies' tops): (M, 2, 3) points and (M, 2, 3) RGB by the branch's kind."""
    segs, cols = [], []
    for b in trace.branches:
        if len(b.values) < 2:
            continue
        p = b.positions
        z = hm.z_at(p) + 0.006 * extent
        if lift is not None:
            z = np.maximum(z, lift(p))
        xyz = np.c_[p, z]
        segs.append(np.stack((xyz[:-1], xyz[1:]), axis=1))
        cols.append(np.broadcast_to(np.array(KIND_RGB.get(b.kind, (200, 200, 200)),
                                             dtype=np.uint8), (len(p) - 1, 2, 3)))
    if not segs:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    return (np.concatenate(segs).astype(np.float32), np.concatenate(cols).astype(np.uint8))


def draw_trace(api: viser.SceneApi, nodes: TraceNodes, trace: Trace | None, hm: HeightMap,
               k_t: float, extent: float, visible: bool, *, font: float = 1.0,
               lift: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
               placements: Sequence[Placement] | None = None) -> None:
    """The trace over the surface: paths coloured by kind, a white dot on each path at the
    current k_t, each event a magenta marker with its label (``placements``: the labels'
    anchors and visibility from :func:`app.sandbox.labels.declutter`, else all shown)."""
    if trace is None or not visible:
        if nodes.frame is not None:
            nodes.frame.visible = False
        return
    key = (id(trace), id(hm), round(font, 2),
           None if placements is None else tuple((p.anchor, p.visible) for p in placements))
    if nodes.frame is None or key != nodes.key:
        nodes.key = key
        _drop(nodes.frame)
        nodes.frame = api.add_frame("/trace", show_axes=False)
        seg, rgb = trace_segments(trace, hm, extent, lift)
        nodes.n_segments = len(seg)
        nodes.paths = api.add_line_segments("/trace/paths", seg, rgb, thickness=3.0,
                                            thickness_units="screen") if len(seg) else None
        nodes.events, nodes.event_labels = [], []
        for i, e in enumerate(trace.events):
            xy = e.position.reshape(1, 2)
            z = hm.z_at(xy) + 0.01 * extent
            if lift is not None:
                z = np.maximum(z, lift(xy))
            nodes.events.append(api.add_icosphere(
                f"/trace/e{i}", radius=0.011 * extent, color=EVENT_RGB,
                position=(float(e.position[0]), float(e.position[1]), float(z[0])),
                subdivisions=1))
            shown = placements is None or (i < len(placements) and placements[i].visible)
            anchor = placements[i].anchor if placements is not None and i < len(placements) \
                else "bottom-center"
            nodes.event_labels.append(api.add_label(
                f"/trace/e{i}/label", event_text(e.kind, e.value), position=(0.0, 0.0, 0.0),
                font_screen_scale=font, anchor=anchor,  # type: ignore[arg-type]
                visible=shown))
        nodes.now = None
    nodes.frame.visible = True
    now = trace.at(k_t)
    if now:
        p = np.array([q for _, q in now], dtype=np.float64)
        z = hm.z_at(p) + 0.014 * extent
        if lift is not None:
            z = np.maximum(z, lift(p) + 0.004 * extent)
        pts = np.c_[p, z].astype(np.float32)
        nodes.now = api.add_point_cloud("/trace/now", pts, np.full((len(p), 3), 255, np.uint8),
                                        point_size=0.022 * extent, point_shape="circle")
    elif nodes.now is not None:
        nodes.now.visible = False
