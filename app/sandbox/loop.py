"""One thread per sandbox, a small scheduler: take the latest intents, decide what is
dirty, compute, draw atomically.

Single-slot, latest-wins (like nerfview's render request): callbacks overwrite the scene
and mark layers dirty; each pass of the loop takes one snapshot, so a burst of drag events
costs one recompute. The field frame comes from the compute pool (a worker process)
before drawing starts; then the layers that :data:`REDRAWS` names for what changed are
drawn inside ``atomic()``, so the browser swaps surface, streamlines and markers
together. Latest wins across the compute as well: an edit that arrives while a frame is
computed abandons it there (its worker is free at once) and the pass draws nothing of the
stale snapshot; at most :data:`MAX_ABANDONED` in a row, so that a stream of edits still
shows frames. While the simulation plays, or tracer particles flow, the loop also wakes
at about 30 Hz. The layers are in :mod:`app.sandbox.layers`.
"""

from __future__ import annotations

import math
import threading
import time
import traceback
from dataclasses import dataclass

from app.sandbox import messages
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
from app.sandbox.layers.axes import AxesLayer
from app.sandbox.layers.camera import CameraLayer
from app.sandbox.layers.context import DrawContext, DrawTarget, Layer, LoopStats
from app.sandbox.layers.field import FieldLayer
from app.sandbox.layers.gizmos import GizmosLayer
from app.sandbox.layers.labels import LabelsLayer
from app.sandbox.layers.objects import ObjectsLayer
from app.sandbox.layers.panel import NoticesLayer, PanelLayer
from app.sandbox.layers.probe import ProbeLayer
from app.sandbox.layers.robot import RobotLayer
from app.sandbox.layers.tracers import TracersLayer
from app.sandbox.panel import GuiHandles
from app.sandbox.simulation import SimRunner
from app.sandbox.state import SandboxState, Snapshot, shown_surface
from app.sandbox.trace import MAX_TRACE_OBSTACLES, TRACE_DRAG, TRACE_IDLE, trace_key

__all__ = ["DRAG_VERTICES", "ERROR_RETRY_S", "REDRAWS", "DrawTarget", "Layers", "LoopStats",
           "SandboxLoop", "what_changed"]

FRAME_S = 1.0 / 30.0
"""Loop period while the simulation plays or tracers flow, s."""
HUMAN_REFRESH_S = 0.2
"""While the human walks, the field (its term is part of it) is redrawn this often."""
DRAG_VERTICES = 14400
"""Surface vertices while a drag is in progress (full resolution on release)."""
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


REDRAWS: dict[str, frozenset[str]] = {
    # what changed       the layers redrawn
    "frame":             frozenset({"field", "axes", "objects", "labels", "probe", "tracers"}),
    "frame in close-up": frozenset({"camera"}),
    "robot moved":       frozenset({"robot"}),
    "tick":              frozenset({"tracers"}),
    "gui":               frozenset({"panel", "notices", "gizmos", "labels"}),
    "objects":           frozenset({"gizmos", "objects"}),
    "gizmos":            frozenset({"gizmos"}),
    "labels":            frozenset({"labels"}),
    "inspect":           frozenset({"camera"}),
    "camera":            frozenset({"camera"}),
    "probe":             frozenset({"probe"}),
    "robot":             frozenset({"robot"}),
}
"""What is redrawn after what changed. The keys are the state's dirty layers (a "field"
edit is computed first and becomes "frame" once drawn) and what the loop itself sees:

- ``frame``: a new field frame is drawn (objects, markers, probe and tracers stand on it);
- ``frame in close-up``: ... while a close-up is open (it is made again on the new field);
- ``robot moved``: the simulation stepped or was reset, or the ground under the robot
  changed; not while a drag lasts and the simulation is paused (the robot stands still
  and is redrawn on the new surface when the drag ends);
- ``tick``: a frame of the clock while tracer particles flow.
"""
ORDER = ("axes", "field", "panel", "notices", "gizmos", "objects", "labels", "camera",
         "probe", "tracers", "robot")
"""The order the layers draw in, within one ``atomic()`` block (the close-up hides what
the layers before it drew; the robot moves the human the objects drew)."""


def what_changed(snap: Snapshot, new_frame: bool, sim_moved: bool, tracing: bool
                 ) -> frozenset[str]:
    """The changes (:data:`REDRAWS`' keys) of one pass.

    >>> from qhcore.scene import resolve_scene
    >>> from app.sandbox.state import SandboxState
    >>> snap = SandboxState(resolve_scene("rankine_oval"), resolve_scene("rankine_oval")).take()
    >>> sorted(what_changed(snap, True, True, False) - snap.dirty)
    ['frame', 'robot moved']
    """
    changed = {str(d) for d in snap.dirty if d != "field"}
    if new_frame:
        changed.add("frame")
        if snap.inspect_index is not None:
            changed.add("frame in close-up")
    if (sim_moved or new_frame) and not (snap.dragging and not snap.sim.playing):
        changed.add("robot moved")
    if tracing:
        changed.add("tick")
    return frozenset(changed)


def redraws(changed: frozenset[str]) -> list[str]:
    """The layers to draw for these changes, in :data:`ORDER`."""
    todo = set().union(*(REDRAWS[c] for c in changed))
    return [name for name in ORDER if name in todo]


@dataclass
class Layers:
    """A sandbox's layers by name (the names of :data:`ORDER`)."""

    field: FieldLayer
    axes: AxesLayer
    panel: PanelLayer
    notices: NoticesLayer
    gizmos: GizmosLayer
    objects: ObjectsLayer
    labels: LabelsLayer
    camera: CameraLayer
    probe: ProbeLayer
    tracers: TracersLayer
    robot: RobotLayer

    @classmethod
    def make(cls, state: SandboxState, tab: int) -> Layers:
        probe = ProbeLayer(state)
        field, axes, objects = FieldLayer(on_click=probe.on_surface_click), AxesLayer(), \
            ObjectsLayer()
        gizmos, labels, robot = GizmosLayer(), LabelsLayer(), RobotLayer(objects)
        hidden: list[Layer] = [field, labels, gizmos, objects, axes, robot]  # in a close-up
        return cls(field=field, axes=axes, panel=PanelLayer(), notices=NoticesLayer(),
                   gizmos=gizmos, objects=objects, labels=labels, camera=CameraLayer(hidden),
                   probe=probe, tracers=TracersLayer(seed=tab & 0xFFFF), robot=robot)

    def named(self, name: str) -> Layer:
        layer: Layer = getattr(self, name)
        return layer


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
        self.layers = Layers.make(state, tab)
        self.runner = SimRunner(state.scene)
        self.result: FieldFrame | None = None
        """The field frame shown (None until the first is drawn)."""
        self._last_tick = time.perf_counter()
        self._field_human: HumanNow | None = None
        """Where the human was in the field drawn last."""
        self._field_time = 0.0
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
                what = messages.error_line(exc)
                if what != last_error:  # one traceback per distinct error, not one a frame
                    traceback.print_exc()
                    last_error, backoff = what, ERROR_RETRY_S[0]
                else:
                    backoff = min(2.0 * backoff, ERROR_RETRY_S[1])
                # a scene that fails to draw is taken back, so the panel and the view never
                # show different scenes; the next pass redraws the one the view shows
                if self.state.revert_to_drawn(messages.could_not_draw(what)):
                    continue
                self.state.set_message(messages.internal_error(what))
                time.sleep(backoff)
            else:
                last_error = ""

    def camera_moved(self) -> None:
        """A client's camera moved (viser's camera callback): lay the labels out again."""
        if self.layers.labels.due():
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
        """Take the intents, decide what changed, compute, draw atomically."""
        snap = self.state.take()
        now = time.perf_counter()
        wall, self._last_tick = now - self._last_tick, now
        self.layers.camera.send_reset_poses(snap, self.target.flush)
        sim_moved, pause = self.runner.advance(snap.scene, snap.sim, wall)
        if pause:
            self.state.control_sim(playing=False)
        tracing = snap.view.tracers and self.result is not None
        if not snap.dirty and not sim_moved and not tracing:
            return
        need = "field" in snap.dirty or self.result is None or self._human_walked(snap)
        frame = self._fresh_frame(snap) if need else None  # outside atomic(): from a worker
        if self.state.closed:
            return
        if need and frame is None:
            # abandoned for a newer edit: draw nothing of this stale snapshot (a flood of
            # edits would have the panel and the objects redrawn for each); the next pass
            # computes and draws the newest, with all this one had to draw
            self.state.requeue({*snap.dirty, "field", *(("robot",) if sim_moved else ())},
                               snap.camera_request)
            # edits faster than a page sends them (a flood, a thousand clicks) would keep
            # a worker starting frames for nothing: wait for them to pause first
            self.state.settle(SETTLE_S, MAX_SETTLE_S)
            return
        if frame is not None:
            self._take_frame(snap, frame)
        assert self.result is not None
        changed = what_changed(snap, frame is not None, sim_moved, tracing)
        ctx = DrawContext(snap, self.result, changed, self.target, self.gui, self.state,
                          self.stats, self.runner, wall)
        with self.target.atomic():
            for name in redraws(changed):
                self.layers.named(name).draw(ctx)
        self.target.flush()
        if frame is not None:
            self._resolve_lesson_inspect(snap, frame)
            self.state.mark_drawn(snap)
            self.updated.set()

    def _fresh_frame(self, snap: Snapshot) -> FieldFrame | None:
        """The snapshot's field frame, or None when a newer edit made it stale (abandoned
        in the worker, or finished too late to abandon: never draw the last scene's
        streamlines over the new one)."""
        frame = self._compute(snap)
        if frame is not None and self.state.scene_version != snap.scene_version and \
                self._may_abandon():
            self._abandoned += 1
            self.stats.abandoned += 1
            return None
        return frame

    def _take_frame(self, snap: Snapshot, frame: FieldFrame) -> None:
        self.result = frame
        self._abandoned = 0
        self.stats.drawn_version = snap.scene_version

    def _resolve_lesson_inspect(self, snap: Snapshot, frame: FieldFrame) -> None:
        """A lesson step's close-up names a kind: the first such point outside the bodies
        (once the frame has its critical points)."""
        if snap.inspect_kind is None or not frame.critical_done:
            return
        kinds = [("trap" if c.trap else c.kind) for c in frame.critical]
        index = next((i for i, k in enumerate(kinds)
                      if k == snap.inspect_kind and not frame.critical[i].inside_obstacle), None)
        self.state.resolve_inspect(index)

    # -- compute ---------------------------------------------------------------------------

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
        surface = shown_surface(v, snap.scene)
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
