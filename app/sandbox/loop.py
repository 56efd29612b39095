"""One thread per sandbox: take the latest intents, compute with qhcore, draw atomically.

Single-slot, latest-wins (like nerfview's render request): callbacks overwrite the scene
and mark layers dirty; each pass of the loop takes one snapshot, so a burst of drag events
costs one recompute. Everything is sent inside ``atomic()`` so the browser swaps surface,
streamlines and markers together. While the simulation plays the loop also wakes at about
30 Hz to advance it by wall-clock time times the time scale.
"""

from __future__ import annotations

import math
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field

import numpy as np
import viser

from app.sandbox import draw
from app.sandbox.analysis import CriticalPoint
from app.sandbox.compute import ComputePool, FieldFrame, FieldRequest, HumanNow, PoolClosed
from app.sandbox.gui import (
    GuiHandles,
    legend_html,
    sync_gui,
    sync_obstacle_editor,
    sync_view,
)
from app.sandbox.interaction import Gizmos, build_gizmos, place_gizmos
from app.sandbox.safe_text import plain_text
from app.sandbox.simulation import Pose, SimRunner
from app.sandbox.state import SandboxState, Snapshot
from app.sandbox.surface import HeightMap, local_surface
from qhcore import robots as rb
from qhcore.field import inside_obstacles
from qhcore.scene import Robot, Scene

FRAME_S = 1.0 / 30.0
"""Loop period while the simulation plays, s."""
HUMAN_REFRESH_S = 0.2
"""While the human walks, the field (its term is part of it) is redrawn this often."""
DRAG_VERTICES = 14400
"""Surface vertices while a drag is in progress (full resolution on release)."""


@dataclass
class DrawTarget:
    """Where a sandbox draws: one client's scene and panel, or the shared server's."""

    scene: viser.SceneApi
    gui: viser.GuiApi
    atomic: Callable[[], AbstractContextManager[None]]
    cameras: Callable[[], Sequence[viser.CameraHandle]]
    flush: Callable[[], None] = lambda: None
    """Send buffered messages now instead of at the end of viser's send window."""


@dataclass
class LoopStats:
    """Timings of the last field update (read by the benchmark and tests)."""

    updates: int = 0
    last_compute_ms: float = 0.0
    last_draw_ms: float = 0.0
    last_bytes: int = 0
    critical: list[CriticalPoint] = field(default_factory=list)
    n_segments: int = 0
    n_vertices: int = 0
    """Surface vertices of the last update (lower while many tabs drag)."""
    robot_xy: tuple[float, float] = (math.nan, math.nan)
    sim_time: float = 0.0
    outcome: str | None = None
    """What the banner shows (the live outcome, see :attr:`SimRunner.shown`)."""
    stuck_kind: str | None = None


ERROR_RETRY_S = (0.2, 2.0)
"""A failing pass is retried after 0.2 s, doubling to 2 s while the same error repeats."""


class SandboxLoop(threading.Thread):
    """Computes and draws for one :class:`SandboxState`; stop with ``state.close()``."""

    def __init__(self, state: SandboxState, target: DrawTarget, gui: GuiHandles,
                 scene_key: str | None, pool: ComputePool | None = None, tab: int = 0) -> None:
        super().__init__(daemon=True, name=f"qh-sandbox-loop-{tab}")
        self.state = state
        self.pool = ComputePool(workers=0) if pool is None else pool
        """Where the field layers are computed (shared by the server's sandboxes)."""
        self.tab = tab
        self.target = target
        self.gui = gui
        self.scene_key = scene_key
        self.stats = LoopStats()
        self.field_nodes = draw.FieldNodes()
        self.robot_nodes = draw.RobotNodes()
        self.object_nodes = draw.ObjectNodes()
        self.critical_nodes = draw.CriticalNodes()
        self.gizmos = Gizmos()
        self.runner = SimRunner(state.scene)
        self.result: FieldFrame | None = None
        self._gizmo_count = -1
        self._robot_model: str | None = "?"
        self._last_tick = time.perf_counter()
        self._last_plot = 0.0
        self._sim_scene: Scene = state.scene
        self._field_human: HumanNow | None = None
        """Where the human was in the field drawn last."""
        self._field_time = 0.0
        self.updated = threading.Event()
        """Set after every pass that drew the field (tests wait on it)."""

    # -- thread ----------------------------------------------------------------------------

    def run(self) -> None:
        last_error, backoff = "", 0.0
        while not self.state.closed:
            self.state.wait(FRAME_S)
            if self.state.closed:
                break
            try:
                self.pass_once()
            except PoolClosed:
                break  # the server is stopping
            except Exception as exc:  # keep the sandbox alive; show the problem in the panel
                if self.state.closed:
                    break
                what = f"{type(exc).__name__}: {exc}"[:160]
                if what != last_error:  # one traceback per distinct error, not one a frame
                    traceback.print_exc()
                    last_error, backoff = what, ERROR_RETRY_S[0]
                else:
                    backoff = min(2.0 * backoff, ERROR_RETRY_S[1])
                self.state.set_message(
                    f"Internal error while drawing ({what}); see the server log.")
                time.sleep(backoff)
            else:
                last_error = ""

    def pass_once(self) -> None:
        snap = self.state.take()
        now = time.perf_counter()
        wall = now - self._last_tick
        self._last_tick = now
        sim_changed = self._advance_sim(snap, wall)
        if not snap.dirty and not sim_changed:
            return
        # compute outside atomic(): the frame comes from a worker process
        need = "field" in snap.dirty or self.result is None or self._human_walked(snap)
        frame = self._compute(snap) if need else None
        if self.state.closed:
            return
        with self.target.atomic():
            if frame is not None:
                self._draw_field(snap, frame)
            hm = self._height()
            assert self.result is not None
            if "gui" in snap.dirty:
                self._sync_gui(snap)
            if "gizmos" in snap.dirty or self._gizmo_count != _n_targets(snap.scene):
                build_gizmos(self.target.scene, self.gizmos, snap.scene, self.state,
                             self._height_fn(hm))
                self._gizmo_count = _n_targets(snap.scene)
            elif not snap.dragging and "objects" in snap.dirty:
                place_gizmos(self.gizmos, snap.scene, self._height_fn(hm))
            if "objects" in snap.dirty or "field" in snap.dirty:
                draw.draw_objects(self.target.scene, self.object_nodes, snap.scene,
                                  self.result.field, hm, snap.view.obstacle_style,
                                  snap.selected)
            if "inspect" in snap.dirty or ("field" in snap.dirty and
                                           snap.inspect_index is not None):
                self._draw_inspect(snap)
            # while dragging (and not playing) the robot stands still: skip its layer, it is
            # redrawn on the surface when the drag ends
            idle_drag = snap.dragging and not snap.sim.playing and "robot" not in snap.dirty
            if not idle_drag and (sim_changed or "robot" in snap.dirty or "field" in snap.dirty):
                self._draw_robot(snap)
        self.target.flush()
        if frame is not None:
            self.updated.set()

    # -- layers ----------------------------------------------------------------------------

    def _compute(self, snap: Snapshot) -> FieldFrame:
        """The field frame for a snapshot; while dragging at the drag resolution, lowered
        further when many tabs share the workers (see :meth:`ComputePool.budget`). The
        robot's view computes its critical points once the drag ends (they cost tens of
        milliseconds); until then none are drawn rather than stale ones."""
        v = snap.view
        density = v.streamline_density if v.show_streamlines else 0
        n_vertices = v.n_vertices
        if snap.dragging:
            n_vertices, density = self.pool.budget(DRAG_VERTICES, density,
                                                   self.pool.busy_tabs())
        surface = v.surface if v.surface != "robot" or snap.scene.robot is not None \
            else "log_speed"
        req = FieldRequest(snap.scene, n_vertices, surface, v.height_scale, density,
                           human=self.runner.human_now(),
                           critical=not (snap.dragging and surface == "robot"),
                           arrows=v.show_arrows)
        self._field_human = req.human
        self._field_time = time.monotonic()
        return self.pool.compute(req, self.tab)

    def _human_walked(self, snap: Snapshot) -> bool:
        """The human's term is part of the field shown: redraw the field while it walks
        (at most :data:`HUMAN_REFRESH_S` apart, once it has moved a visible bit)."""
        now = self.runner.human_now()
        if now is None or self.result is None or snap.scene.human is None:
            return False
        if time.monotonic() - self._field_time < HUMAN_REFRESH_S:
            return False
        before = self._field_human
        if before is None:
            return True
        moved = math.hypot(now[0][0] - before[0][0], now[0][1] - before[0][1])
        return moved > 0.004 * snap.scene.extent

    def _draw_field(self, snap: Snapshot, res: FieldFrame) -> None:
        v = snap.view
        self.result = res
        t0 = time.perf_counter()
        api = self.target.scene
        inspecting = snap.inspect_index is not None
        nbytes = draw.draw_surface(api, self.field_nodes, res.surface_glb, visible=not inspecting)
        nbytes += draw.draw_streamlines(api, self.field_nodes, res.line_points, res.line_colors,
                                        v.show_streamlines and not inspecting)
        draw.draw_arrows(api, self.field_nodes, res.arrow_points, res.arrow_colors,
                         snap.scene.extent, v.show_arrows and not inspecting)
        draw.draw_critical(api, self.critical_nodes, res.critical, res.height,
                           snap.scene.extent)
        if self.critical_nodes.frame is not None and inspecting:
            self.critical_nodes.frame.visible = False
        _set_content(self.gui.legend, legend_html(v.surface, res.height.quantiles))
        _set_content(self.gui.critical_list,
                     draw.critical_markdown(res.critical, res.rest_annuli, res.critical_done))
        opts = tuple(f"{i}: {c.kind}" for i, c in enumerate(res.critical)) or ("-",)
        if tuple(self.gui.critical_select.options) != opts:
            self.gui.critical_select.options = opts
        self.stats.updates += 1
        self.stats.last_compute_ms = res.compute_ms
        self.stats.last_draw_ms = 1e3 * (time.perf_counter() - t0)
        self.stats.last_bytes = nbytes
        self.stats.critical = list(res.critical)
        self.stats.n_segments = len(res.line_points)
        self.stats.n_vertices = res.nx * res.ny

    def _height(self) -> HeightMap:
        assert self.result is not None
        return self.result.height

    def _height_fn(self, hm: HeightMap) -> Callable[[tuple[float, float]], float]:
        def h(xy: tuple[float, float]) -> float:
            return float(hm.z_at(np.array([xy], dtype=np.float64))[0])
        return h

    def _sync_gui(self, snap: Snapshot) -> None:
        g = self.gui
        sync_gui(g, snap.scene, snap.scene_key or None)
        sync_obstacle_editor(g, snap.scene, snap.selected)
        sync_view(g, snap.view, snap.sim.time_scale)
        msg = self.state.message
        g.message.content = plain_text(msg)  # it may quote file names and keys
        g.message.visible = bool(msg)

    def _draw_inspect(self, snap: Snapshot) -> None:
        assert self.result is not None
        res = self.result
        api = self.target.scene
        idx = snap.inspect_index
        point = res.critical[idx] if idx is not None and idx < len(res.critical) else None
        inspecting = point is not None
        if self.field_nodes.surface is not None:
            self.field_nodes.surface.visible = not inspecting
        if self.field_nodes.streamlines is not None:
            self.field_nodes.streamlines.visible = (not inspecting
                                                    and snap.view.show_streamlines)
        if self.field_nodes.arrows is not None:
            self.field_nodes.arrows.visible = not inspecting and snap.view.show_arrows
        if self.critical_nodes.frame is not None:
            self.critical_nodes.frame.visible = not inspecting
        for gizmo in self.gizmos.handles.values():  # they would dwarf the close-up
            gizmo.visible = not inspecting
        if point is None:
            draw.draw_inspect(api, self.critical_nodes, None, None, 0.0, 0.0)
            if "camera" in snap.dirty:
                self._camera_overview(snap.scene)
            return
        sing = res.probe.singular_points()
        p = np.asarray(point.position)
        dist = float(np.min(np.linalg.norm(sing - p, axis=1))) if len(sing) else snap.scene.extent
        half = max(min(0.25 * dist, 0.05 * snap.scene.extent), 1e-6)
        local = local_surface(res.probe.velocity,
                              lambda pts: inside_obstacles(res.field, pts), point.position, half)
        base = float(self._height_fn(self._height())(point.position))
        draw.draw_inspect(api, self.critical_nodes, local, point, base, half)
        if "camera" in snap.dirty:
            zc = base + float(local.vertices[:, 2].mean())
            for cam in self.target.cameras():
                # position first: setting it keeps the orientation and drags look_at along
                cam.position = (p[0], p[1] - 3.0 * half, zc + 2.5 * half)
                cam.look_at = (p[0], p[1], zc)

    def _camera_overview(self, scene: Scene) -> None:
        for cam in self.target.cameras():
            set_overview_camera(cam, scene)

    # -- simulation ------------------------------------------------------------------------

    def _advance_sim(self, snap: Snapshot, wall_s: float) -> bool:
        """Step the robot; True when it moved or was reset (the robot layer must redraw)."""
        changed = False
        scene = snap.scene
        if snap.sim.reset_requested:
            self.runner.reset(scene)
            self._sim_scene = scene
            self._robot_model = "?"
            changed = True
        elif scene is not self._sim_scene:
            # a live edit: keep the running robot's state (sliders act mid-run)
            self.runner.update_scene(scene, self._sim_scene)
            self._sim_scene = scene
            changed = True
        n = snap.sim.step_requests
        if snap.sim.playing and self.runner.can_run:
            n += max(1, min(400, round(min(wall_s, 0.25) * snap.sim.time_scale
                                       / self.runner.dt)))
        before = self.runner.events
        for _ in range(n):
            if not self.runner.can_run:
                break
            self.runner.step()
            changed = True
            if self.runner.events != before:
                break
        if snap.sim.playing and (not self.runner.can_run or self.runner.events != before):
            # pause on each new outcome; Play goes on (the physics goes on: a stuck robot
            # leaves its saddle when k_t is raised, and the banner then says what is next)
            self.state.control_sim(playing=False)
        return changed

    def _draw_robot(self, snap: Snapshot) -> None:
        assert self.result is not None
        scene = snap.scene
        api = self.target.scene
        model = None if scene.robot is None else scene.robot.model
        if model != self._robot_model:
            draw.build_robot(api, self.robot_nodes, scene.robot, scene.extent)
            self._robot_model = model
        r = self.runner
        hm = self._height()
        trail = np.asarray(r.trail[-2000:], dtype=np.float64).reshape(-1, 2)
        trail_z = hm.z_at(trail) + 0.004 * scene.extent if len(trail) else np.zeros(0)
        # the body is level: stand it on the highest surface point under its footprint,
        # else on a slope the car's rear wheels and half its body sink into the surface
        z = float(np.max(hm.z_at(_footprint(r.pose, scene.robot, scene.extent))))
        hz = 0.0 if r.human is None else float(hm.z_at(np.array([r.human]))[0])
        draw.draw_robot(api, self.robot_nodes, r.pose, z, scene.robot, trail,
                        trail_z.astype(np.float32), r.human if r.time > 0 else None, hz,
                        scene.extent, self.object_nodes.handles.get("/objects/human"))
        self.stats.robot_xy = (r.pose.x, r.pose.y)
        self.stats.sim_time = r.time
        self.stats.outcome = r.shown
        self.stats.stuck_kind = r.stuck_kind
        g = self.gui
        if r.banner is not None:
            g.banner.content = f"## {r.banner}"
        elif scene.robot is None:
            g.banner.content = "_This scene has no robot._"
        else:
            g.banner.content = "_running_" if snap.sim.playing else "_paused_"
        g.sim_status.content = (f"t = {r.time:.2f} s, status {r.status}, position "
                                f"({r.pose.x:.3f}, {r.pose.y:.3f}), speed {r.pose.speed:.3f}")
        now = time.perf_counter()
        if r.history and (now - self._last_plot > 0.2 or not snap.sim.playing):
            self._last_plot = now
            t, sp, steer, dist = r.plot_arrays()
            g.plots.speed.data = (t, sp)
            g.plots.steer.data = (t, steer)
            g.plots.distance.data = (t, dist)


def _footprint(pose: Pose, robot: Robot | None, extent: float) -> np.ndarray:
    """Ground points under the drawn robot (its reference point, wheels, disc rim), (N, 2).

    >>> from app.sandbox.simulation import Pose
    >>> _footprint(Pose(0.0, 0.0, 0.0), None, 1.0).shape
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


def _set_content(handle: viser.GuiMarkdownHandle | viser.GuiHtmlHandle, text: str) -> None:
    """Only send changed text (every GUI write is a message)."""
    if handle.content != text:
        handle.content = text


def _n_targets(scene: Scene) -> int:
    return len(scene.obstacles) + sum(
        getattr(scene, t) is not None for t in ("goal", "human", "robot"))


OVERVIEW_ELEVATION_DEG = 67.0
"""The overview looks at the scene from the -y side, this far above the horizon."""
OVERVIEW_FILL = 0.8
"""Share of the view's limiting side the scene's box takes in the overview."""


def overview_pose(
    scene: Scene, fov_rad: float = math.radians(75.0), aspect: float = 1.0,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``(position, look_at)`` of the overview camera, world units: from the -y side at
    :data:`OVERVIEW_ELEVATION_DEG`, so the layout reads like the paper's plan view and the
    surface's relief still shows, at the distance where the scene's box (the bounds,
    surface heights up to a quarter of the extent) reaches :data:`OVERVIEW_FILL` of the
    view's half-size on its tightest side (vertical field of view ``fov_rad``, width /
    height ``aspect``), found by bisection on the pinhole projection of its corners."""
    (x0, y0), (x1, y1) = scene.bounds
    relief = 0.25 * scene.extent
    look_at = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * relief])
    el = math.radians(OVERVIEW_ELEVATION_DEG)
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

    lo, hi = 0.0, scene.extent
    while reach(hi) > OVERVIEW_FILL:
        lo, hi = hi, 2.0 * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reach(mid) > OVERVIEW_FILL else (lo, mid)
    position = look_at + hi * back
    return ((float(position[0]), float(position[1]), float(position[2])),
            (float(look_at[0]), float(look_at[1]), float(look_at[2])))


def set_overview_camera(cam: viser.CameraHandle, scene: Scene) -> None:
    """Fly a client's camera to :func:`overview_pose`, framed for its field of view and
    aspect once the client has reported them (viser's defaults before)."""
    if cam.update_timestamp:
        position, look_at = overview_pose(scene, cam.fov, cam.aspect)
    else:
        position, look_at = overview_pose(scene)
    cam.up_direction = (0.0, 0.0, 1.0)
    # position first: setting it keeps the orientation and drags look_at along
    cam.position = position
    cam.look_at = look_at
