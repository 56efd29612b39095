"""One thread per sandbox: take the latest intents, compute with qhcore, draw atomically.

Single-slot, latest-wins (like nerfview's render request): callbacks overwrite the scene
and mark layers dirty; each pass of the loop takes one snapshot, so a burst of drag events
costs one recompute. The field frame comes from the compute pool (a worker process)
before drawing starts; everything is then sent inside ``atomic()`` so the browser swaps
surface, streamlines and markers together. Latest wins across the compute as well: an
edit that arrives while a frame is computed abandons it there (its worker is free at
once) and the pass draws nothing of the stale snapshot; at most :data:`MAX_ABANDONED` in
a row, so that a stream of edits still shows frames. While the simulation plays, or tracer
particles flow, the loop also wakes at about 30 Hz.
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
from app.sandbox.camera import Pose as CameraPoseT
from app.sandbox.camera import (
    fit_clip,
    fly,
    interest_box,
    overview_pose,
    set_reset_pose,
    top_pose,
)
from app.sandbox.compute import (
    ComputePool,
    FieldFrame,
    FieldRequest,
    HumanNow,
    PoolClosed,
    Superseded,
    Ticket,
    Worker,
)
from app.sandbox.gui import (
    STEP_S,
    GuiHandles,
    legend_html,
    sync_gui,
    sync_lesson,
    sync_obstacle_editor,
    sync_targets,
    sync_view,
)
from app.sandbox.guides import AXIS_FONT, AxisNodes, axis_labels, draw_axes, key_html
from app.sandbox.interaction import Gizmos, build_gizmos, place_gizmos
from app.sandbox.labels import CameraView, declutter, font_scale, label_box
from app.sandbox.safe_text import plain_text
from app.sandbox.simulation import Pose, SimRunner
from app.sandbox.state import Layer, SandboxState, Snapshot
from app.sandbox.surface import HeightMap, local_surface
from app.sandbox.trace import (
    MAX_TRACE_OBSTACLES,
    TRACE_DRAG,
    TRACE_IDLE,
    too_many_html,
    trace_key,
    trace_plot_svg,
)
from app.sandbox.tracers import Tracers
from qhcore import robots as rb
from qhcore.field import inside_obstacles, potential
from qhcore.scene import CameraPose, Robot, Scene

FRAME_S = 1.0 / 30.0
"""Loop period while the simulation plays or tracers flow, s."""
HUMAN_REFRESH_S = 0.2
"""While the human walks, the field (its term is part of it) is redrawn this often."""
LABEL_REFRESH_S = 0.25
"""Labels are laid out again at most this often while the camera moves."""
PLOT_REFRESH_S = 0.25
"""The plots are redrawn at most this often while the simulation plays."""
PLOT_POINTS = 1500
"""The plots show the whole run, thinned to at most this many points."""
DRAG_VERTICES = 14400
"""Surface vertices while a drag is in progress (full resolution on release)."""
PROBE_HINT = "_Click the surface to probe Phi and v there._"
RESET_DELAY_S = 0.15
"""Reset View's target follows a camera move this much later (a send window of its own)."""
MAX_ABANDONED = 3
"""At most this many field frames in a row are abandoned for newer edits; the next one is
drawn even when an edit arrives while it is computed."""
SETTLE_S = 0.05
"""After a frame is abandoned, the next starts once the scene has not changed for this
long (a page sends a control's moves at most every 50 ms) ..."""
MAX_SETTLE_S = 0.25
"""... or after this long at most. Under a flood of edits a tab then starts about four
frames a second and draws one of them every second or so, instead of keeping a worker
busy with frames nobody sees."""
ERROR_RETRY_S = (0.2, 2.0)
"""A failing pass is retried after 0.2 s, doubling to 2 s while the same error repeats."""


@dataclass
class DrawTarget:
    """Where a sandbox draws: one client's scene and panel, or the shared server's."""

    scene: viser.SceneApi
    gui: viser.GuiApi
    atomic: Callable[[], AbstractContextManager[None]]
    clients: Callable[[], Sequence[viser.ClientHandle]]
    """The browser tabs that show this sandbox (one, or every tab with --shared)."""
    flush: Callable[[], None] = lambda: None
    """Send buffered messages now instead of at the end of viser's send window."""

    def cameras(self) -> list[viser.CameraHandle]:
        return [c.camera for c in self.clients()]


@dataclass
class LoopStats:
    """What the last passes drew (read by the benchmark and tests)."""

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
    font: float = 1.0
    """The labels' screen scale of the last layout."""
    label_visible: list[bool] = field(default_factory=list)
    label_boxes: list[tuple[float, float, float, float] | None] = field(default_factory=list)
    """Screen boxes (x0, y0, x1, y1 px) the last layout gave the critical points' labels."""
    blocked_boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    """Screen boxes the labels kept clear of: the key and the axes' labels."""
    camera: str = ""
    """The last camera move: "overview", "top", "inspect" or "lesson"."""
    camera_pose: CameraPoseT | None = None
    notified: list[str] = field(default_factory=list)
    """Messages sent as notifications, oldest first (the last 20)."""
    probe: dict[str, float] = field(default_factory=dict)
    plot_range: tuple[float, float] = (0.0, 0.0)
    """The time span the plots show, s."""
    tracers: int = 0
    """Tracer frames drawn."""
    label_texts: list[str] = field(default_factory=list)
    """The texts of :attr:`label_boxes` (the critical points', then the trace's events)."""
    trace_branches: int = 0
    """Paths the k_t trace drew (0: no trace shown)."""
    trace_events: list[tuple[str, float]] = field(default_factory=list)
    """The trace's events drawn: (kind, k_t)."""
    trace_ms: float = 0.0
    """What the last computed trace cost (0 when it came from a worker's cache)."""
    abandoned: int = 0
    """Field frames abandoned (or not drawn) because a newer edit made them stale."""
    drawn_version: int = -1
    """The scene version of the last field frame drawn."""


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
        self.trace_nodes = draw.TraceNodes()
        self.axis_nodes = AxisNodes()
        self.gizmos = Gizmos()
        self.runner = SimRunner(state.scene)
        self.result: FieldFrame | None = None
        self._gizmo_key: tuple[object, ...] | None = None
        self._robot_model: str | None = "?"
        self._last_tick = time.perf_counter()
        self._last_plot = 0.0
        self._last_labels = 0.0
        self._sim_scene: Scene = state.scene
        self._field_human: HumanNow | None = None
        """Where the human was in the field drawn last."""
        self._field_time = 0.0
        self._notified_seq = 0
        self._tracers: Tracers | None = None
        self._tracer_node: viser.PointCloudHandle | None = None
        self._probe_node: viser.FrameHandle | None = None
        self._reset_poses: list[tuple[viser.ClientHandle, CameraPoseT]] = []
        self._reset_due = 0.0
        self._reserved: Worker | None = None
        """The worker reserved for this pass's field frame (see :meth:`pass_once`)."""
        self._abandoned = 0
        """Frames abandoned in a row for a newer edit (see :meth:`_may_abandon`)."""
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
                what = " ".join(f"{type(exc).__name__}: {exc}".split())[:160]  # one line
                if what != last_error:  # one traceback per distinct error, not one a frame
                    traceback.print_exc()
                    last_error, backoff = what, ERROR_RETRY_S[0]
                else:
                    backoff = min(2.0 * backoff, ERROR_RETRY_S[1])
                # a scene that fails to draw is taken back, so the panel and the view never
                # show different scenes; the next pass redraws the one the view shows
                if self.state.revert_to_drawn(
                        f"Could not draw that scene ({what}); the last one is back. See the "
                        "server log."):
                    continue
                self.state.set_message(
                    f"Internal error while drawing ({what}); see the server log.")
                time.sleep(backoff)
            else:
                last_error = ""

    def camera_moved(self) -> None:
        """A client's camera moved (viser's camera callback): lay the labels out again."""
        if time.monotonic() - self._last_labels > LABEL_REFRESH_S:
            self.state.mark("labels")

    def pass_once(self) -> None:
        # A field redraw waits for a worker first and only then takes the snapshot: after
        # queueing behind other tabs' requests it still computes this tab's latest state.
        if self.result is None or self.state.field_dirty():
            self._reserved = self.pool.reserve()
        try:
            self._pass()
        finally:
            self.pool.release(self._reserved)  # not taken by a compute (nothing to draw)
            self._reserved = None

    def _pass(self) -> None:
        snap = self.state.take()
        now = time.perf_counter()
        wall = now - self._last_tick
        self._last_tick = now
        self._send_reset_poses(snap)
        sim_changed = self._advance_sim(snap, wall)
        tracing = snap.view.tracers and self.result is not None
        if not snap.dirty and not sim_changed and not tracing:
            return
        # compute outside atomic(): the frame comes from a worker process
        need = "field" in snap.dirty or self.result is None or self._human_walked(snap)
        frame = self._compute(snap) if need else None
        if self.state.closed:
            return
        if frame is not None and self.state.scene_version != snap.scene_version and \
                self._may_abandon():
            # the scene changed while the frame was computed (too late to abandon it):
            # never draw the last scene's streamlines over the new one
            self._abandoned += 1
            self.stats.abandoned += 1
            frame = None
        if need and frame is None:
            # abandoned for a newer edit: draw nothing of this stale snapshot (a flood of
            # edits would have the panel and the objects redrawn for each); the next pass
            # computes and draws the newest, with all this one had to draw
            again: set[Layer] = {*snap.dirty, "field"}
            if sim_changed:
                again.add("robot")
            self.state.requeue(again, snap.camera_request)
            # edits faster than a page sends them (a flood, a thousand clicks) would keep
            # a worker starting frames for nothing: wait for them to pause first
            self.state.settle(SETTLE_S, MAX_SETTLE_S)
            return
        with self.target.atomic():
            if frame is not None:
                self._draw_field(snap, frame)
            hm = self._height()
            assert self.result is not None
            if "gui" in snap.dirty:
                self._sync_gui(snap)
            self._notify(snap)
            gizmo_key = (snap.target, snap.view.presentation, _n_targets(snap.scene))
            rebuild = "gizmos" in snap.dirty and not snap.dragging  # never under the mouse
            if rebuild or gizmo_key != self._gizmo_key:
                build_gizmos(self.target.scene, self.gizmos, snap.scene, self.state,
                             self._height_fn(hm), snap.target,
                             visible=not snap.view.presentation and snap.inspect_index is None)
                self._gizmo_key = gizmo_key
            elif not snap.dragging and "objects" in snap.dirty:
                place_gizmos(self.gizmos, snap.scene, self._height_fn(hm))
            if "objects" in snap.dirty or frame is not None:
                draw.draw_objects(self.target.scene, self.object_nodes, snap.scene, hm,
                                  snap.view.obstacle_style, snap.target,
                                  on_pick=self.state.select_target)
            if frame is not None or "labels" in snap.dirty or "gui" in snap.dirty:
                self._draw_labels(snap)
            if "inspect" in snap.dirty or "camera" in snap.dirty or (
                    frame is not None and snap.inspect_index is not None):
                self._draw_inspect(snap)
            if "probe" in snap.dirty or frame is not None:
                self._draw_probe(snap)
            if tracing or (frame is not None and self._tracer_node is not None):
                self._draw_tracers(snap, wall)
            # while dragging (and not playing) the robot stands still: skip its layer, it is
            # redrawn on the surface when the drag ends
            idle_drag = snap.dragging and not snap.sim.playing and "robot" not in snap.dirty
            if not idle_drag and (sim_changed or "robot" in snap.dirty or frame is not None):
                self._draw_robot(snap)
        self.target.flush()
        if frame is not None:
            self.state.mark_drawn(snap)
            self.updated.set()

    def _send_reset_poses(self, snap: Snapshot) -> None:
        """Reset View's targets, once the move they belong to has gone out. viser's send
        buffer keeps only the newest unsent message of each kind, and the targets are the
        same message kinds as a move (marked initial): sent with the move they replaced it
        (the camera stayed in the last scene's place: an empty canvas) or were replaced."""
        if not self._reset_poses or snap.camera_request is not None or \
                time.monotonic() < self._reset_due:
            return
        for client, reset in self._reset_poses:
            set_reset_pose([client], reset)
        self._reset_poses = []
        self.target.flush()

    # -- layers ----------------------------------------------------------------------------

    def _compute(self, snap: Snapshot) -> FieldFrame | None:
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
        human = self.runner.human_now()
        spec, reuse = None, None
        if v.trace and len(snap.scene.obstacles) <= MAX_TRACE_OBSTACLES:
            busy = snap.dragging or (snap.sim.playing and snap.scene.human is not None)
            spec = TRACE_DRAG if busy else TRACE_IDLE
            last = self.result
            if last is not None and last.trace_for is not None and last.trace_for[1] == spec \
                    and last.trace_for[0] == trace_key(snap.scene, None if human is None
                                                       else human[0]):
                reuse = last.trace  # the same scene but for k_t: the trace holds
        req = FieldRequest(snap.scene, n_vertices, surface, v.height_scale, density,
                           human=human,
                           critical=not (snap.dragging and surface == "robot"),
                           arrows=v.show_arrows, trace=spec, trace_reuse=reuse)
        self._field_human = req.human
        self._field_time = time.monotonic()
        worker, self._reserved = self._reserved, None  # the pool gives it back
        ticket = Ticket()
        if self._may_abandon():
            # a newer edit abandons this compute where it is (see the drop in _pass)
            self.state.watch_compute(snap.scene_version, ticket.cancel)
        try:
            return self.pool.compute(req, self.tab, worker, ticket)
        except Superseded:
            self._abandoned += 1
            self.stats.abandoned += 1
            return None
        finally:
            self.state.unwatch_compute()

    def _may_abandon(self) -> bool:
        """A frame made stale by a newer edit is not drawn, unless nothing is drawn yet or
        the last :data:`MAX_ABANDONED` frames in a row were abandoned: a stream of edits
        (a slider held moving, the other tabs of a shared sandbox) still shows frames."""
        return self.result is not None and self._abandoned < MAX_ABANDONED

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
        self._abandoned = 0
        self.stats.drawn_version = snap.scene_version
        t0 = time.perf_counter()
        api = self.target.scene
        inspecting = snap.inspect_index is not None
        nbytes = draw.draw_surface(api, self.field_nodes, res.surface_glb, visible=not inspecting)
        surface = self.field_nodes.surface
        if surface is not None:
            surface.on_click(self._on_surface_click)
        nbytes += draw.draw_streamlines(api, self.field_nodes, res.line_points, res.line_colors,
                                        v.show_streamlines and not inspecting)
        draw.draw_arrows(api, self.field_nodes, res.arrow_points, res.arrow_colors,
                         snap.scene.extent, v.show_arrows and not inspecting)
        mode = v.surface if v.surface != "robot" or snap.scene.robot is not None \
            else "log_speed"
        _set_content(self.gui.legend, legend_html(mode, res.height.quantiles))
        _set_content(self.gui.critical_list,
                     draw.critical_markdown(res.critical, res.rest_annuli, res.critical_done,
                                            snap.scene.extent))
        opts = tuple(f"{i}: {draw.kind_text(c)}" for i, c in enumerate(res.critical)) or ("-",)
        if tuple(self.gui.critical_select.options) != opts:
            self.gui.critical_select.options = opts
        draw_axes(api, self.axis_nodes, snap.scene, self._font(snap), v.presentation)
        if snap.inspect_kind is not None and res.critical_done:
            kinds = [("trap" if c.trap else c.kind) for c in res.critical]
            want = snap.inspect_kind
            index = next((i for i, k in enumerate(kinds)
                          if k == want and not res.critical[i].inside_obstacle), None)
            self.state.resolve_inspect(index)
        self.stats.updates += 1
        self.stats.last_compute_ms = res.compute_ms
        self.stats.last_draw_ms = 1e3 * (time.perf_counter() - t0)
        self.stats.last_bytes = nbytes
        self.stats.critical = list(res.critical)
        self.stats.n_segments = len(res.line_points)
        self.stats.n_vertices = res.nx * res.ny

    def _font(self, snap: Snapshot) -> float:
        """The labels' screen scale for the tallest view that shows this sandbox."""
        heights = [c.camera.image_height for c in self.target.clients()
                   if c.camera.update_timestamp]
        return font_scale(max(heights, default=800), snap.view.presentation)

    def _draw_labels(self, snap: Snapshot) -> None:
        """Critical points with labels laid out so none overlaps another (for the first
        client's camera), at the size the viewport asks for; the key's text."""
        assert self.result is not None
        res = self.result
        font = self._font(snap)
        self._last_labels = time.monotonic()
        xy = np.array([c.position for c in res.critical], dtype=np.float64).reshape(-1, 2)
        z = res.height.z_at(xy) + 0.01 * snap.scene.extent if len(xy) else np.zeros(0)
        z = np.maximum(z, self._lift(snap, xy)) if len(xy) else z
        placements = None
        texts: list[str] = []
        trace = res.trace if snap.view.trace else None
        events = list(trace.events) if trace is not None else []
        ev_xy = np.array([e.position for e in events], dtype=np.float64).reshape(-1, 2)
        ev_xyz = np.c_[ev_xy, res.height.z_at(ev_xy) + 0.01 * snap.scene.extent] \
            if events else np.zeros((0, 3))
        cams = [c.camera for c in self.target.clients() if c.camera.update_timestamp]
        if cams and (len(xy) or events):
            cam = cams[0]
            view = CameraView(tuple(cam.position), tuple(cam.look_at),
                              tuple(cam.up_direction), float(cam.fov),
                              float(cam.image_width), float(cam.image_height))
            marker_px = 0.012 * snap.scene.extent  # lift the labels off their markers
            # keep clear of the key (bottom left) and of the axes' own labels
            blocked = [(0.0, view.height_px - 150.0 * font, view.width_px * 0.46,
                        view.height_px)]
            specs = axis_labels(snap.scene)
            ax_px, ax_front = view.project(np.array([a.position for a in specs]))
            blocked += [label_box(p, a.text, AXIS_FONT * font, a.anchor)
                        for a, p, f in zip(specs, ax_px, ax_front, strict=True) if f]
            texts = draw.label_texts(res.critical, snap.scene.extent)
            prio = draw.label_priority(res.critical)
            pts = np.c_[xy, z + marker_px].reshape(-1, 3)
            if events:
                # the trace's events take part: their labels never cover a point's
                pts = np.concatenate((pts, ev_xyz + np.array([0.0, 0.0, marker_px])))
                texts += [draw.event_text(e.kind, e.value) for e in events]
                prio += [1] * len(events)
            placements = declutter(pts, texts, prio, view, font, blocked=blocked)
            self.stats.blocked_boxes = blocked
        n_crit = len(res.critical)
        draw.draw_critical(self.target.scene, self.critical_nodes, res.critical, res.height,
                           snap.scene.extent, font=font,
                           placements=None if placements is None else placements[:n_crit],
                           lift=lambda p: self._lift(snap, p))
        draw.draw_trace(self.target.scene, self.trace_nodes, trace, res.height,
                        snap.scene.field.k_t, snap.scene.extent,
                        visible=trace is not None and snap.inspect_index is None, font=font,
                        lift=lambda p: self._lift(snap, p),
                        placements=None if placements is None else placements[n_crit:])
        self.gui.trace_plot.visible = snap.view.trace
        if snap.view.trace:
            n_obstacles = len(snap.scene.obstacles)
            _set_content(self.gui.trace_plot, too_many_html(n_obstacles)
                         if n_obstacles > MAX_TRACE_OBSTACLES else trace_plot_svg(
                             trace, snap.scene.field.k_t, busy=snap.dragging))
        self.stats.trace_events = [(e.kind, e.value) for e in events]
        self.stats.trace_branches = len(trace.branches) if trace is not None else 0
        self.stats.trace_ms = res.trace_ms
        if self.critical_nodes.frame is not None:
            self.critical_nodes.frame.visible = snap.inspect_index is None
        self.stats.font = font
        self.stats.label_visible = [lab.visible for lab in self.critical_nodes.labels]
        self.stats.label_boxes = [p.box if p.visible else None for p in placements] \
            if placements is not None else []
        self.stats.label_texts = texts if placements is not None else []
        mode = snap.view.surface if snap.view.surface != "robot" or \
            snap.scene.robot is not None else "log_speed"
        _set_content(self.gui.key, key_html(mode, res.height, res.line_speeds
                                            if snap.view.show_streamlines else None,
                                            snap.view.presentation))

    def _lift(self, snap: Snapshot, xy: np.ndarray) -> np.ndarray:
        """The lowest height a marker at ``xy`` may sit at: above the tops of the bodies it
        is on or next to (their boxes float above the surface), else nothing."""
        assert self.result is not None
        f = self.result.field
        if f.n_obstacles == 0:
            return np.zeros(len(xy))
        near = inside_obstacles(f, xy, margin=0.015 * snap.scene.extent)
        return np.where(near, draw.body_top(snap.scene, self.result.height), 0.0)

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
        sync_targets(g, snap.scene, snap.target)
        sync_view(g, snap.view, snap.sim.time_scale)
        sync_lesson(g, snap.lesson, snap.lesson_step)
        g.message.content = plain_text(snap.message)  # it may quote file names and keys
        g.message.visible = bool(snap.message)

    def _notify(self, snap: Snapshot) -> None:
        """Each new message as a notification in the tabs that show this sandbox."""
        if snap.message_seq == self._notified_seq:
            return
        self._notified_seq = snap.message_seq
        if not snap.message:
            return
        title = "Refused" if snap.message.startswith(("Upload rejected", "Ignored")) or \
            ": " in snap.message.split(" ")[0] else "qh-sandbox"
        for client in self.target.clients():
            client.add_notification(title, snap.message, auto_close_seconds=8.0,
                                    with_close_button=True)
        self.stats.notified = [*self.stats.notified[-19:], snap.message]

    # -- camera, close-ups, probe, tracers --------------------------------------------------

    def _camera_pose(self, snap: Snapshot, kind: str, cam: viser.CameraHandle | None
                     ) -> CameraPoseT:
        res = self.result
        pts = [c.position for c in res.critical if not c.inside_obstacle] if res else []
        robot = (self.runner.pose.x, self.runner.pose.y) if snap.scene.robot else None
        box = interest_box(snap.scene, pts, robot)
        fov, aspect = (cam.fov, cam.aspect) if cam is not None and cam.update_timestamp \
            else (math.radians(75.0), 1.0)
        relief = res.height.height_scale * res.height.z_extent if res else None
        if kind == "top":
            return top_pose(snap.scene, fov, aspect, box, relief)
        return overview_pose(snap.scene, fov, aspect, box, relief)

    def _fly(self, snap: Snapshot, request: object) -> None:
        clients = list(self.target.clients())
        for client in clients:
            if isinstance(request, CameraPose):
                pose = (request.position, request.look_at)
                kind = "lesson"
            else:
                kind = str(request)
                pose = self._camera_pose(snap, kind, client.camera)
            fit_clip(client.camera, snap.scene.extent)
            fly(client.camera, pose)
            self.stats.camera, self.stats.camera_pose = kind, pose
            # viser's own Reset View returns to this scene's overview; its target goes out
            # a little later, alone (see _send_reset_poses)
            self._reset_poses = [(c, p) for c, p in self._reset_poses if c is not client]
            self._reset_poses.append((client, self._camera_pose(snap, "overview",
                                                                client.camera)))
            self._reset_due = time.monotonic() + RESET_DELAY_S
            self.state.mark_later(RESET_DELAY_S)

    def _draw_inspect(self, snap: Snapshot) -> None:
        assert self.result is not None
        res = self.result
        api = self.target.scene
        idx = snap.inspect_index
        point = res.critical[idx] if idx is not None and 0 <= idx < len(res.critical) \
            else None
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
        # gizmos, bodies, axes and the robot would dwarf the close-up
        for gizmo in self.gizmos.handles.values():
            gizmo.visible = not inspecting and not snap.view.presentation
        for frame in (self.object_nodes.frame, self.axis_nodes.frame, self.robot_nodes.frame):
            if frame is not None and not frame._impl.removed:
                frame.visible = not inspecting
        for node in (self.robot_nodes.trail, self.robot_nodes.sensor):
            if node is not None and not node._impl.removed:
                node.visible = not inspecting
        if point is None:
            draw.draw_inspect(api, self.critical_nodes, None, None, 0.0, 0.0)
            if snap.camera_request is not None:
                self._fly(snap, snap.camera_request)
            elif "camera" in snap.dirty and self.stats.camera == "inspect":
                self._fly(snap, "overview")  # the close-up ended: back to the overview
            return
        sing = res.probe.singular_points()
        p = np.asarray(point.position)
        dist = float(np.min(np.linalg.norm(sing - p, axis=1))) if len(sing) else snap.scene.extent
        # at least 3e-5 of the point's distance from the origin: the close-up's 61 nodes
        # stay some float32 steps apart (the browser draws in float32)
        half = max(min(0.25 * dist, 0.05 * snap.scene.extent), 1e-6 * snap.scene.extent,
                   3e-5 * float(np.max(np.abs(p))))
        local = local_surface(res.probe.velocity,
                              lambda pts: inside_obstacles(res.field, pts), point.position, half)
        base = float(self._height_fn(self._height())(point.position))
        draw.draw_inspect(api, self.critical_nodes, local, point, base, half)
        if "camera" in snap.dirty or "inspect" in snap.dirty:
            zc = base + float(local.vertices[:, 2].mean())
            for cam in self.target.cameras():
                fit_clip(cam, snap.scene.extent, close=3.0 * half)  # a close-up may be tiny
                # position first: setting it keeps the orientation and drags look_at along
                cam.position = (p[0], p[1] - 3.0 * half, zc + 2.5 * half)
                cam.look_at = (p[0], p[1], zc)
            self.stats.camera = "inspect"

    def _on_surface_click(self, event: viser.SceneNodePointerEvent[viser.GlbHandle]) -> None:
        """A click on the surface: probe the field where the ray meets it."""
        res = self.result
        if res is None:
            return
        xy = _ray_surface(res.height, self.state.scene.bounds,
                          np.asarray(event.ray_origin, dtype=float),
                          np.asarray(event.ray_direction, dtype=float))
        if xy is not None:
            self.state.set_probe(xy)

    def _draw_probe(self, snap: Snapshot) -> None:
        """Phi, v and |v| of the field shown where the surface was clicked."""
        if self._probe_node is not None and not self._probe_node._impl.removed:
            self._probe_node.remove()
        self._probe_node = None
        if snap.probe is None or self.result is None:
            _set_content(self.gui.probe, PROBE_HINT)
            return
        res = self.result
        pt = np.array([snap.probe], dtype=np.float64)
        v = np.asarray(res.probe.velocity(pt), dtype=np.float64)[0]
        sp = float(np.hypot(*v))
        phi = None if res.probe.sensed is not None else float(potential(res.field, pt)[0])
        x, y = snap.probe
        z = float(res.height.z_at(pt)[0]) + 0.01 * snap.scene.extent
        d = draw.places(snap.scene.extent, 3)
        text = (f"({x:.{d}f}, {y:.{d}f}): " + (f"Phi = {phi:.4g}, " if phi is not None else "") +
                f"v = ({v[0]:.3g}, {v[1]:.3g}), |v| = {sp:.3g}")
        self.stats.probe = {"x": x, "y": y, "vx": float(v[0]), "vy": float(v[1]), "speed": sp,
                            **({"phi": phi} if phi is not None else {})}
        api = self.target.scene
        self._probe_node = api.add_frame("/probe", show_axes=False, position=(x, y, z))
        api.add_icosphere("/probe/dot", radius=0.008 * snap.scene.extent, color=(255, 255, 255))
        api.add_label("/probe/label", text, anchor="bottom-left",
                      font_screen_scale=self._font(snap), position=(0.0, 0.0, 0.0))
        which = "robot's field" if phi is None else "field"
        self.gui.probe.content = f"**Probe** ({which}) at {plain_text(text)}"

    def _draw_tracers(self, snap: Snapshot, wall_s: float) -> None:
        """Advance and draw the tracer particles (or remove them when switched off)."""
        assert self.result is not None
        if not snap.view.tracers or snap.inspect_index is not None:
            if self._tracer_node is not None and not self._tracer_node._impl.removed:
                self._tracer_node.remove()
            self._tracer_node = None
            self._tracers = None
            return
        res = self.result
        if self._tracers is None or self._tracers.bounds != snap.scene.bounds:
            self._tracers = Tracers.spawn(snap.scene.bounds, seed=self.tab & 0xFFFF)
        f = res.field
        self._tracers = self._tracers.advance(
            res.probe.velocity, lambda p: inside_obstacles(f, p), min(wall_s, 0.1),
            snap.scene.extent)
        xy = self._tracers.xy
        z = res.height.z_at(xy) + 0.006 * snap.scene.extent
        pts = np.c_[xy, z].astype(np.float32)
        size = 0.006 * snap.scene.extent * (1.6 if snap.view.presentation else 1.0)
        self._tracer_node = self.target.scene.add_point_cloud(
            "/field/tracers", pts, colors=(255, 255, 255), point_size=size,
            point_shape="circle")
        self.stats.tracers += 1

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
        # Step: a stride of STEP_S simulated seconds (one fixed step was invisible)
        n = snap.sim.step_requests * max(1, round(STEP_S / self.runner.dt))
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
                        scene.extent, self.object_nodes.handles.get("/objects/human"),
                        presentation=snap.view.presentation)
        self.stats.robot_xy = (r.pose.x, r.pose.y)
        self.stats.sim_time = r.time
        self.stats.outcome = r.shown
        self.stats.stuck_kind = r.stuck_kind
        g = self.gui
        if scene.robot is None:
            banner = "_This scene has no robot._"
        else:
            what = r.banner if r.banner is not None else (
                "running" if snap.sim.playing else "paused")
            banner = f"**t = {r.time:.2f} s** · {what}"
        _set_content(g.banner, banner)
        _set_content(g.sim_status, f"t = {r.time:.2f} s, status {r.status}, position "
                                   f"({r.pose.x:.3f}, {r.pose.y:.3f}), speed {r.pose.speed:.3f}")
        now = time.perf_counter()
        if r.history and (now - self._last_plot > PLOT_REFRESH_S or not snap.sim.playing
                          or "robot" in snap.dirty):
            self._last_plot = now
            self._draw_plots()

    def _draw_plots(self) -> None:
        """The whole run so far (thinned to :data:`PLOT_POINTS`), on an x axis from 0 to
        the present: the plots once showed the first 2 s of an 11 s run."""
        t, sp, steer, dist = self.runner.plot_arrays()
        if len(t) > PLOT_POINTS:
            keep = np.unique(np.r_[np.linspace(0, len(t) - 1, PLOT_POINTS).astype(int)])
            t, sp, steer, dist = t[keep], sp[keep], steer[keep], dist[keep]
        t_end = max(float(t[-1]) if len(t) else 0.0, 1e-3)
        g = self.gui.plots
        x_scale = viser.uplot.Scale(time=False, auto=False, range=(0.0, t_end))
        for handle, y in ((g.speed, sp), (g.steer, steer), (g.distance, dist)):
            handle.data = (t, y)
            handle.scales = {"x": x_scale, "y": viser.uplot.Scale(auto=True)}
        self.stats.plot_range = (0.0, t_end)


def _ray_surface(hm: HeightMap, bounds: tuple[tuple[float, float], tuple[float, float]],
                 origin: np.ndarray, direction: np.ndarray) -> tuple[float, float] | None:
    """Where a view ray first meets the drawn surface, (x, y) units, or None.

    >>> from app.sandbox.surface import HeightMap
    >>> flat = HeightMap("phi", 0.0, 1.0, 1.0, 1.0, values=np.zeros((3, 3), np.float32),
    ...                  origin=(0.0, 0.0), spacing=(0.5, 0.5))
    >>> _ray_surface(flat, ((0, 0), (1, 1)), np.array([0.5, 0.5, 2.0]), np.array([0, 0, -1.0]))
    (0.5, 0.5)
    """
    d = direction / max(float(np.linalg.norm(direction)), 1e-12)
    (x0, y0), (x1, y1) = bounds
    top = float(hm.z(np.array([hm.hi]))[0]) + 1e-6
    # march from where the ray enters the slab below the surface's top to where it leaves z=0
    t_lo = 0.0 if origin[2] <= top or d[2] >= 0 else (top - origin[2]) / d[2]
    t_hi = (-origin[2] / d[2]) if d[2] < 0 else t_lo + 4.0 * max(x1 - x0, y1 - y0)
    ts = np.linspace(t_lo, t_hi, 600)
    p = origin[None, :] + ts[:, None] * d[None, :]
    inside = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
    below = (p[:, 2] - hm.z_at(p[:, :2])) <= 0
    hit = np.flatnonzero(below & inside)
    if hit.size == 0:
        return None
    k = int(hit[0])
    a, b = (ts[k - 1], ts[k]) if k > 0 else (ts[0], ts[0])
    for _ in range(30):  # bisect the crossing
        m = 0.5 * (a + b)
        q = origin + m * d
        if q[2] - float(hm.z_at(q[None, :2])[0]) > 0:
            a = m
        else:
            b = m
    q = origin + b * d
    return float(q[0]), float(q[1])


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
