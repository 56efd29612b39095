"""The robot layer: the simulated robot on the surface (``/robot``: a disc with an
arrowhead, or a car whose front wheels steer), its trail and sensor circle, the walking
human moved along, and in the panel the banner, the status line and the plots of the
whole run."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import viser
import viser.uplot
from numpy.typing import NDArray

from app.sandbox.layers.context import DrawContext, Layer, drop, live, set_content
from app.sandbox.layers.objects import ObjectsLayer
from app.sandbox.layers.shapes import circle_segments, quat_z
from app.sandbox.simulation import RobotPose, SimRunner
from qhcore import robots as rb
from qhcore.scene import Robot

if TYPE_CHECKING:
    from app.sandbox.panel import GuiHandles

__all__ = ["PLOT_POINTS", "PLOT_REFRESH_S", "RobotLayer", "RobotNodes", "build_robot",
           "draw_robot", "footprint"]

PLOT_REFRESH_S = 0.25
"""The plots are redrawn at most this often while the simulation plays."""
PLOT_POINTS = 1500
"""The plots show the whole run, thinned to at most this many points."""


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
        drop(old)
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


def draw_robot(api: viser.SceneApi, nodes: RobotNodes, pose: RobotPose, z: float,
               robot: Robot | None, trail: NDArray[np.float64], trail_z: NDArray[np.float32],
               human: tuple[float, float] | None, human_z: float, extent: float,
               human_node: viser.SceneNodeHandle | None = None,
               presentation: bool = False) -> None:
    """Move the robot, turn its front wheels by phi, redraw trail and sensor circle."""
    if robot is None or nodes.frame is None:
        return
    nodes.frame.position = (pose.x, pose.y, z)
    nodes.frame.wxyz = quat_z(pose.theta)
    if nodes.front_left is not None and nodes.front_right is not None:
        nodes.front_left.wxyz = nodes.front_right.wxyz = quat_z(pose.phi)
    if len(trail) < 2:  # just reset: no trail of the previous run
        drop(nodes.trail)
        nodes.trail = None
    else:
        p = np.c_[trail, trail_z].astype(np.float32)
        nodes.trail = api.add_line_segments(
            "/robot_trail", np.stack([p[:-1], p[1:]], 1), (60, 90, 255),
            thickness=4.0 if presentation else 2.5, thickness_units="screen")
    if robot.sensor_range is not None:
        rng = robot.sensor_range
        circ = circle_segments(pose.x, pose.y, rng, z + 0.003 * extent, 96)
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


def footprint(pose: RobotPose, robot: Robot | None, extent: float) -> np.ndarray:
    """Ground points under the drawn robot (its reference point, wheels, disc rim), (N, 2).

    >>> footprint(RobotPose(0.0, 0.0, 0.0), None, 1.0).shape
    (1, 2)
    """
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    if robot is None:
        local = np.zeros((1, 2))
    elif robot.model == "car":
        # The corners of the car's body and wheels (the simulation's footprint).
        rects = rb.car_footprint(np.array([[pose.x, pose.y, pose.theta, pose.phi]]),
                                 rb.CarParams.from_robot(robot))
        return np.r_[[[pose.x, pose.y]], rects.corners.reshape(-1, 2)]
    else:
        r = max(robot.radius, 0.03 * extent)
        a = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        local = np.r_[[[0.0, 0.0]], np.c_[r * np.cos(a), r * np.sin(a)]]
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(local, dtype=np.float64) @ rot.T + np.array([pose.x, pose.y])


class RobotLayer(Layer):
    """Rebuilt when the robot's model changes or its run is reset; ``objects`` has the
    human's node."""

    def __init__(self, objects: ObjectsLayer) -> None:
        self.nodes = RobotNodes()
        self.objects = objects
        self._built: tuple[str | None, int] | None = None
        """(model, resets) the robot's body was built for."""
        self._last_plot = 0.0

    def draw(self, ctx: DrawContext) -> None:
        scene, snap, r = ctx.scene, ctx.snap, ctx.runner
        model = None if scene.robot is None else scene.robot.model
        if (model, r.resets) != self._built:
            build_robot(ctx.api, self.nodes, scene.robot, scene.extent)
            self._built = (model, r.resets)
        hm = ctx.frame.height
        trail = np.asarray(r.trail[-2000:], dtype=np.float64).reshape(-1, 2)
        trail_z = hm.z_at(trail) + 0.004 * scene.extent if len(trail) else np.zeros(0)
        # the body is level: stand it on the highest surface point under its footprint,
        # else on a slope the car's rear wheels and half its body sink into the surface
        z = float(np.max(hm.z_at(footprint(r.pose, scene.robot, scene.extent))))
        hz = 0.0 if r.human is None else float(hm.z_at(np.array([r.human]))[0])
        draw_robot(ctx.api, self.nodes, r.pose, z, scene.robot, trail,
                   trail_z.astype(np.float32), r.human if r.time > 0 else None, hz,
                   scene.extent, self.objects.human_node(),
                   presentation=snap.view.presentation)
        st = ctx.stats
        st.robot_xy = (r.pose.x, r.pose.y)
        st.sim_time = r.time
        st.outcome = r.shown
        st.stuck_kind = r.stuck_kind
        g = ctx.gui
        if scene.robot is None:
            banner = "_This scene has no robot._"
        else:
            what = r.banner if r.banner is not None else (
                "running" if snap.sim.playing else "paused")
            banner = f"**t = {r.time:.2f} s** · {what}"
        set_content(g.banner, banner)
        set_content(g.sim_status, f"t = {r.time:.2f} s, status {r.status}, position "
                                  f"({r.pose.x:.3f}, {r.pose.y:.3f}), speed {r.pose.speed:.3f}")
        now = time.perf_counter()
        if r.history and (now - self._last_plot > PLOT_REFRESH_S or not snap.sim.playing
                          or "robot" in ctx.changed):
            self._last_plot = now
            st.plot_range = draw_plots(ctx.gui, r)

    def close_up(self, ctx: DrawContext, on: bool) -> None:
        for node in (self.nodes.frame, self.nodes.trail, self.nodes.sensor):
            if live(node):
                assert node is not None
                node.visible = not on


def draw_plots(gui: GuiHandles, runner: SimRunner) -> tuple[float, float]:
    """The whole run so far (thinned to :data:`PLOT_POINTS`), on an x axis from 0 to the
    present (the plots once showed the first 2 s of an 11 s run); returns that span, s."""
    t, sp, steer, dist = runner.plot_arrays()
    if len(t) > PLOT_POINTS:
        keep = np.unique(np.r_[np.linspace(0, len(t) - 1, PLOT_POINTS).astype(int)])
        t, sp, steer, dist = t[keep], sp[keep], steer[keep], dist[keep]
    t_end = max(float(t[-1]) if len(t) else 0.0, 1e-3)
    x_scale = viser.uplot.Scale(time=False, auto=False, range=(0.0, t_end))
    for handle, y in ((gui.speed_plot, sp), (gui.steer_plot, steer),
                      (gui.distance_plot, dist)):
        handle.data = (t, y)
        handle.scales = {"x": x_scale, "y": viser.uplot.Scale(auto=True)}
    return 0.0, t_end
