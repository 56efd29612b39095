"""One sandbox's state: the current frozen scene, view settings, pending intents and the lock.

Callbacks only call the methods here, which record intent under the lock, mark layers
dirty and wake the loop; they run on several threads at once. In viser 1.1 the panel's
callbacks (plain ``def``: clicks, slider moves, uploads, clicks on objects) run on viser's
thread pool, the gizmos' drag callbacks (``async def``) on viser's event loop, one after
the other, and the inbound gate on the event loop too (see :mod:`app.sandbox.viser_compat`).
The loop takes a consistent snapshot with :meth:`SandboxState.take` and does all computing
and drawing. Latest wins: a drag that arrives before the loop picked up the previous one
replaces it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from app.sandbox import edits, messages
from app.sandbox.selection import Target, default_target
from qhcore.scene import (
    CameraPose,
    LessonStep,
    Scene,
    SceneError,
    list_static_scenes,
    load_scene,
)

Layer = Literal["field", "objects", "gizmos", "gui", "robot", "inspect", "camera", "labels",
                "probe"]
ALL_LAYERS: frozenset[Layer] = frozenset(
    ("field", "objects", "gizmos", "gui", "robot", "inspect", "camera", "labels", "probe"))
CameraRequest = Literal["overview", "top"] | CameraPose | None
"""A one-shot camera move the loop carries out."""


@dataclass(frozen=True)
class ViewParams:
    """Display settings that do not change the scene."""

    surface: Literal["phi", "log_speed", "robot"] = "phi"
    height_scale: float = 1.0
    """Multiplies the surface's display height (1: a quarter of the bounds' extent)."""
    streamline_density: int = 8
    """Streamline seeds per side of the bounds."""
    show_streamlines: bool = True
    show_arrows: bool = False
    obstacle_style: Literal["paper", "cylinder"] = "paper"
    n_vertices: int = 25600
    """Surface grid vertices (the grid adapts to the bounds' aspect)."""
    presentation: bool = False
    """Projector mode: bigger labels and lines, no gizmos."""
    tracers: bool = False
    """Tracer particles flowing with the field shown."""
    trace: bool = False
    """Trace k_t: the critical points' paths over the k_t slider's range."""


def shown_surface(view: ViewParams, scene: Scene) -> str:
    """The surface a view shows: its choice, but log speed for the robot's view of a
    scene without a robot."""
    return "log_speed" if view.surface == "robot" and scene.robot is None else view.surface


@dataclass
class SimControl:
    """What the user asked of the simulation; the loop owns the simulation state itself."""

    playing: bool = False
    step_requests: int = 0
    reset_requested: bool = True
    time_scale: float = 1.0


@dataclass
class Snapshot:
    """A consistent copy of the state taken by the loop (scene is frozen, so cheap)."""

    scene: Scene
    view: ViewParams
    dirty: frozenset[Layer]
    selected: int | None
    inspect_index: int | None
    dragging: bool
    scene_version: int
    sim: SimControl
    scene_key: str = ""
    target: Target | None = None
    """The selected object: its gizmo is shown."""
    camera_request: CameraRequest = None
    inspect_kind: str | None = None
    """Inspect the first critical point of this kind once the field is drawn (a lesson)."""
    probe: tuple[float, float] | None = None
    """Where the user last probed the surface, units."""
    lesson: tuple[LessonStep, ...] = ()
    lesson_step: int = -1
    message: str = ""
    message_seq: int = 0
    initial_scene: Scene | None = None
    """The sim's reset point (the scene as loaded)."""


@dataclass(frozen=True)
class Drawn:
    """What the view shows: the scene of the last pass that drew the field, and what was
    loaded with it (what :meth:`SandboxState.revert_to_drawn` restores)."""

    scene: Scene
    initial_scene: Scene
    scene_key: str
    lesson: tuple[LessonStep, ...]
    lesson_step: int
    selected: int | None
    target: Target | None


@dataclass
class SandboxState:
    """State of one sandbox (one tab, or every tab with ``--shared``)."""

    scene: Scene
    initial_scene: Scene
    view: ViewParams = field(default_factory=ViewParams)
    selected: int | None = None
    """Index of the obstacle the editor shows."""
    target: Target | None = None
    """The selected object, whose gizmo is shown."""
    inspect_index: int | None = None
    """Critical point being inspected (index in the last computed list)."""
    inspect_kind: str | None = None
    """A lesson step's inspect request, resolved once the field is drawn."""
    message: str = ""
    """Last user-facing message (a refusal, a load), shown in the panel and notified."""
    message_seq: int = 0
    """Bumped with every message (the loop notifies each new one)."""
    scene_key: str = ""
    """What the scene dropdown shows: a static scene's stem, or "upload: <file>"."""
    scene_version: int = 0
    """Bumped on every scene change; the loop compares to know the sim must re-read it."""
    camera_request: CameraRequest = None
    probe: tuple[float, float] | None = None
    lesson: tuple[LessonStep, ...] = ()
    """The open lesson's steps (kept while its steps open other scenes)."""
    lesson_step: int = -1
    dragging: bool = False
    closed: bool = False
    sim: SimControl = field(default_factory=SimControl)
    drawn: Drawn | None = None
    """The scene the view shows (None until the loop has drawn one)."""
    _dirty: set[Layer] = field(default_factory=lambda: set(ALL_LAYERS))
    _moves: dict[Target, edits.Edit] = field(default_factory=dict)
    """Each dragged target's latest move, applied when the loop takes its snapshot."""
    _on_stale: Callable[[], None] | None = None
    """Abandons the field compute in flight (see :meth:`watch_compute`)."""
    _edited_at: float = 0.0
    """When the scene last changed (monotonic s)."""
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _wake: threading.Condition = field(init=False)

    def __post_init__(self) -> None:
        self._wake = threading.Condition(self._lock)
        if self.target is None:
            self.target = default_target(self.scene, self.selected)
        if not self.lesson and self.scene.lesson:
            self.lesson = self.scene.lesson

    # -- intents (called from callbacks) -------------------------------------------------

    def mark(self, *layers: Layer) -> None:
        with self._wake:
            self._dirty.update(layers)
            self._wake.notify()

    def mark_later(self, delay_s: float) -> None:
        """Wake the loop after ``delay_s`` seconds (for work it has deferred)."""
        timer = threading.Timer(delay_s, lambda: self.mark("labels"))
        timer.daemon = True
        timer.start()

    def edit_scene(self, edit: edits.Edit, *layers: Layer) -> bool:
        """Apply an edit to the scene; a :class:`SceneError` becomes the GUI message.

        Returns True when the edit was applied. The scene stays as it was on error.
        """
        with self._wake:
            return self._edit_locked(edit, layers)

    def drag_edit(self, target: Target, edit: edits.Edit) -> None:
        """A drag's latest position of ``target`` (latest wins). It is applied (validated)
        once, when the loop takes its next snapshot, not once per update: the client sends
        up to 20 a second and the loop draws fewer when many tabs share the workers."""
        with self._wake:
            self._moves[target] = edit
            self._dirty.update(("field", "objects"))
            self._wake.notify()

    def edit_selected(self, edit: Callable[[Scene, int], Scene], *layers: Layer) -> bool:
        """``edit(scene, i)`` for the selected obstacle ``i``; the selection and the scene
        are read under one lock (another tab of a shared sandbox may remove the obstacle
        meanwhile). False, with a message, when no obstacle is selected."""
        with self._wake:
            i = self._selected_locked()
            return i is not None and self._edit_locked(lambda s: edit(s, i), layers)

    def remove_selected(self) -> bool:
        """Remove the selected obstacle and select its successor (or the new last one)."""
        with self._wake:
            i = self._selected_locked()
            if i is None or not self._edit_locked(edits.remove_obstacle(i), ("gizmos",)):
                return False
            n = len(self.scene.obstacles)
            self.selected = min(i, n - 1) if n else None
            self.target = default_target(self.scene, self.selected)
            return True

    def _selected_locked(self) -> int | None:
        i = self.selected
        if i is None or not 0 <= i < len(self.scene.obstacles):
            self._message_locked(messages.SELECT_AN_OBSTACLE)
            return None
        return i

    def _message_locked(self, text: str) -> None:
        self.message = text
        self.message_seq += 1
        self._dirty.add("gui")
        self._wake.notify()

    def _edit_locked(self, edit: edits.Edit, layers: tuple[Layer, ...],
                     gui: bool = True) -> bool:
        try:
            new = edit(self.scene)
        except (SceneError, ValueError) as err:  # (KeyPathError is a ValueError)
            self._message_locked(messages.refusal(err))
            self._dirty.update(("objects", "gizmos"))  # a refused drag: snap the gizmo back
            return False
        self.scene = new
        self._new_version_locked()
        self.message = ""  # the last refusal no longer holds
        self._dirty.update(("field", "objects", *layers))
        if gui:  # (during a drag the panel is synced when the mouse is released)
            self._dirty.add("gui")
        self._wake.notify()
        return True

    def _new_version_locked(self) -> None:
        self.scene_version += 1
        self._edited_at = time.monotonic()
        on_stale, self._on_stale = self._on_stale, None
        if on_stale is not None:
            on_stale()  # the frame in flight is of the last scene: abandon it

    def load_scene(self, scene: Scene, key: str = "", *, keep_lesson: bool = False) -> None:
        """Replace the whole scene (dropdown, upload or a lesson step): also the reset point
        of the sim. ``key`` is what the scene dropdown then shows. Nothing of the last
        scene stays (selection, close-up, probe, message); a scene with a lesson opens it."""
        with self._wake:
            self._load_locked(scene, key)
            if not keep_lesson:
                self.lesson = scene.lesson
                self.lesson_step = -1
            if self.lesson and self.lesson_step < 0:
                self._lesson_locked(0)

    def _load_locked(self, scene: Scene, key: str) -> None:
        self.scene = scene
        self.scene_key = key
        self.initial_scene = scene
        self._new_version_locked()
        self.selected = 0 if scene.obstacles else None
        self.target = default_target(scene, self.selected)
        self.inspect_index = None
        self.inspect_kind = None
        self.probe = None
        self.message = ""
        self.camera_request = "overview"
        self.sim = SimControl(playing=False, reset_requested=True,
                              time_scale=self.sim.time_scale)
        self._dirty.update(ALL_LAYERS)
        self._wake.notify()

    def set_message(self, text: str) -> None:
        with self._wake:
            self._message_locked(text)

    def set_view(self, **changes: object) -> None:
        with self._wake:
            self.view = replace(self.view, **changes)  # type: ignore[arg-type]
            self._dirty.update(("field", "objects", "robot", "gizmos", "labels"))
            self._wake.notify()

    def select(self, index: int | None) -> None:
        """Select obstacle ``index`` (its editor and its gizmo)."""
        with self._wake:
            self.selected = index
            self.target = None if index is None else Target.obstacle(index)
            self._dirty.update(("gui", "objects", "gizmos"))
            self._wake.notify()

    def select_target(self, target: Target | None) -> None:
        """Select an object (a click in the view, the *Selected* list)."""
        with self._wake:
            if target == self.target:
                return
            self.target = target
            if target is not None and target.index is not None:
                self.selected = target.index
            self._dirty.update(("gui", "objects", "gizmos"))
            self._wake.notify()

    def inspect(self, index: int | None) -> None:
        with self._wake:
            self.inspect_index = index
            self.inspect_kind = None
            self._dirty.update(("inspect", "camera"))
            self._wake.notify()

    def request_camera(self, request: CameraRequest) -> None:
        """Fly the camera: "overview", "top" or a pose (the close-up ends)."""
        with self._wake:
            self.camera_request = request
            self.inspect_index = None
            self._dirty.update(("camera", "inspect"))
            self._wake.notify()

    def set_probe(self, xy: tuple[float, float] | None) -> None:
        with self._wake:
            self.probe = xy
            self._dirty.add("probe")
            self._wake.notify()

    def set_dragging(self, dragging: bool, target: Target | None = None) -> None:
        with self._wake:
            self.dragging = dragging
            if dragging and target is not None and target != self.target:
                self.target = target  # dragging selects
                if target.index is not None:
                    self.selected = target.index
                self._dirty.update(("gui", "objects"))
            if not dragging:
                # a full-resolution redraw, gizmo heights and the panel once the mouse is
                # released
                self._dirty.update(("field", "objects", "gizmos", "gui"))
            self._wake.notify()

    def control_sim(self, *, playing: bool | None = None, step: bool = False,
                    reset: bool = False, time_scale: float | None = None) -> None:
        with self._wake:
            self._control_locked(playing=playing, step=step, reset=reset,
                                 time_scale=time_scale)

    def _control_locked(self, *, playing: bool | None = None, step: bool = False,
                        reset: bool = False, time_scale: float | None = None) -> None:
        if reset:
            self.sim.reset_requested = True
            self.sim.playing = False
        if playing is not None:
            self.sim.playing = playing
        if step:
            self.sim.step_requests += 1
            self.sim.playing = False
        if time_scale is not None:
            self.sim.time_scale = time_scale
        self._dirty.add("robot")
        self._wake.notify()

    # -- lessons ---------------------------------------------------------------------------

    def lesson_go(self, delta: int) -> None:
        """Open the next (+1) or previous (-1) step of the lesson."""
        with self._wake:
            if self.lesson:
                self._lesson_locked(self.lesson_step + delta)

    def _lesson_locked(self, index: int) -> None:
        """Open step ``index``: its scene, its settings, its camera and close-up."""
        index = min(max(index, 0), len(self.lesson) - 1)
        step = self.lesson[index]
        self.lesson_step = index
        if step.scene is not None:
            # only a shipped scene by its name: a lesson (maybe uploaded) names no paths
            path = {Path(p.name).stem: p for p in list_static_scenes()}.get(step.scene)
            scene = None
            try:
                scene = load_scene(path, f"static_scenes/{path.name}") \
                    if path is not None else None
            except SceneError as err:
                self._message_locked(messages.lesson_step(index, str(err)))
            if path is None:
                self._message_locked(messages.lesson_step(
                    index, f"no shipped scene is called {step.scene!r}."))
            if scene is not None:
                self._load_locked(scene, step.scene)
        if step.k_t is not None:
            self._edit_locked(edits.set_key("field.k_t", float(step.k_t)), ())
        changes: dict[str, object] = {}
        if step.surface is not None:
            changes["surface"] = step.surface
        if step.streamlines is not None:
            changes["show_streamlines"] = step.streamlines
        if step.tracers is not None:
            changes["tracers"] = step.tracers
        if step.trace is not None:
            changes["trace"] = step.trace
        if changes:
            self.view = replace(self.view, **changes)  # type: ignore[arg-type]
        if step.camera is not None:
            self.camera_request = step.camera
            self.inspect_index = None
        if step.inspect is not None:
            self.inspect_kind = step.inspect
        elif step.camera is not None or step.scene is not None:
            self.inspect_kind = None
        if step.reset or step.play is not None:
            self._control_locked(reset=step.reset, playing=step.play)
        self._dirty.update(ALL_LAYERS)
        self._wake.notify()

    # -- the loop side -------------------------------------------------------------------

    def wait(self, frame_s: float, idle_s: float = 1.0) -> None:
        """Sleep until something is dirty or closed; at most ``frame_s`` s while the
        simulation plays (its frame clock), else ``idle_s`` s."""
        with self._wake:
            if not self._dirty and not self.closed:
                self._wake.wait(frame_s if self.sim.playing or self.view.tracers
                                else idle_s)

    def take(self) -> Snapshot:
        """A snapshot and the dirty layers, clearing them and the one-shot requests."""
        with self._wake:
            moves, self._moves = self._moves, {}
            for edit in moves.values():
                self._edit_locked(edit, (), gui=not self.dragging)
            snap = Snapshot(
                scene=self.scene, view=self.view, dirty=frozenset(self._dirty),
                selected=self.selected, inspect_index=self.inspect_index,
                dragging=self.dragging, scene_version=self.scene_version,
                sim=replace(self.sim), scene_key=self.scene_key, target=self.target,
                camera_request=self.camera_request, inspect_kind=self.inspect_kind,
                probe=self.probe, lesson=self.lesson, lesson_step=self.lesson_step,
                message=self.message, message_seq=self.message_seq,
                initial_scene=self.initial_scene,
            )
            self._dirty.clear()
            self.sim.step_requests = 0
            self.sim.reset_requested = False
            self.camera_request = None
            return snap

    def mark_drawn(self, snap: Snapshot) -> None:
        """The loop drew the field (and the panel) of ``snap``: the view shows its scene."""
        with self._wake:
            self.drawn = Drawn(snap.scene, snap.initial_scene or snap.scene, snap.scene_key,
                               snap.lesson, snap.lesson_step, snap.selected, snap.target)

    def revert_to_drawn(self, why: str) -> bool:
        """Drawing the current scene failed: go back to the scene the view shows (with what
        was loaded with it) and say ``why``, so the panel and the view never show different
        scenes. False (nothing changed) when the current scene is the one drawn, or when
        nothing was drawn yet."""
        with self._wake:
            d = self.drawn
            if d is None or self.scene is d.scene:
                return False
            loaded = self.initial_scene is not d.initial_scene
            self.scene, self.initial_scene, self.scene_key = d.scene, d.initial_scene, d.scene_key
            self.lesson, self.lesson_step = d.lesson, d.lesson_step
            self.selected, self.target = d.selected, d.target
            self.scene_version += 1
            self._moves.clear()  # a drag's later moves were of the scene that failed
            self.inspect_index = None
            self.inspect_kind = None
            if loaded:  # the robot starts again in the scene it is drawn in
                self.sim = SimControl(playing=False, reset_requested=True,
                                      time_scale=self.sim.time_scale)
            self._message_locked(why)
            self._dirty.update(ALL_LAYERS)
            return True

    def settle(self, quiet_s: float, max_s: float) -> None:
        """Wait until the scene has not changed for ``quiet_s`` seconds, ``max_s`` at most
        (or the sandbox closes)."""
        deadline = time.monotonic() + max_s
        with self._wake:
            while not self.closed:
                now = time.monotonic()
                left = min(self._edited_at + quiet_s, deadline) - now
                if left <= 0:
                    return
                self._wake.wait(left)

    def requeue(self, layers: set[Layer], camera_request: CameraRequest = None) -> None:
        """A snapshot's work the loop did not do (its frame was abandoned): mark its layers
        again, and its camera move unless a newer one came."""
        with self._wake:
            self._dirty.update(layers)
            if self.camera_request is None:
                self.camera_request = camera_request
            self._wake.notify()

    def resolve_inspect(self, index: int | None) -> None:
        """The loop found the lesson's point to inspect (or none)."""
        with self._wake:
            self.inspect_kind = None
            self.inspect_index = index
            self._dirty.update(("inspect", "camera"))
            self._wake.notify()

    def close(self) -> None:
        with self._wake:
            self.closed = True
            self._wake.notify_all()

    def watch_compute(self, version: int, on_stale: Callable[[], None]) -> None:
        """Call ``on_stale`` once as soon as the scene is no longer version ``version`` (at
        once if it is not now): the loop's compute for it is then pointless. It runs under
        this state's lock, on whichever thread made the edit: it must not block. Drag moves
        are applied when the loop takes its snapshot, so a drag never abandons a frame."""
        with self._lock:
            if self.scene_version != version:
                self._on_stale = None
                on_stale()
            else:
                self._on_stale = on_stale

    def unwatch_compute(self) -> None:
        with self._lock:
            self._on_stale = None

    def field_dirty(self) -> bool:
        """True when the loop's next pass redraws the field (it then reserves a worker)."""
        with self._lock:
            return "field" in self._dirty or bool(self._moves)

    def has_dirty(self) -> bool:
        with self._lock:
            return bool(self._dirty) or bool(self._moves)

