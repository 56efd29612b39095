"""One sandbox's state: the current frozen scene, view settings, pending intents and the lock.

GUI and drag callbacks run on viser's thread pool; they only call the methods here, which
record intent under the lock, mark layers dirty and wake the loop. The loop takes a
consistent snapshot with :meth:`SandboxState.take` and does all computing and drawing.
Latest wins: a drag that arrives before the loop picked up the previous one replaces it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

from qhcore.scene import Scene, SceneError

Layer = Literal["field", "objects", "gizmos", "gui", "robot", "inspect", "camera"]
ALL_LAYERS: frozenset[Layer] = frozenset(
    ("field", "objects", "gizmos", "gui", "robot", "inspect", "camera"))
DragTarget = str
""""goal", "human", "robot" or "obstacle:<index>"."""


@dataclass(frozen=True)
class ViewParams:
    """Display settings that do not change the scene."""

    surface: Literal["phi", "log_speed"] = "phi"
    height_scale: float = 1.0
    """Multiplies the surface's display height (1: a quarter of the bounds' extent)."""
    streamline_density: int = 8
    """Streamline seeds per side of the bounds."""
    show_streamlines: bool = True
    show_arrows: bool = False
    obstacle_style: Literal["paper", "cylinder"] = "paper"
    n_vertices: int = 25600
    """Surface grid vertices (the grid adapts to the bounds' aspect)."""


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


@dataclass
class SandboxState:
    """State of one sandbox (one tab, or every tab with ``--shared``)."""

    scene: Scene
    initial_scene: Scene
    view: ViewParams = field(default_factory=ViewParams)
    selected: int | None = None
    """Index of the obstacle the editor shows."""
    inspect_index: int | None = None
    """Critical point being inspected (index in the last computed list)."""
    message: str = ""
    """Last user-facing error, shown in the GUI."""
    scene_key: str = ""
    """What the scene dropdown shows: a static scene's name, or "upload: <file>"."""
    scene_version: int = 0
    """Bumped on every scene change; the loop compares to know the sim must re-read it."""
    dragging: bool = False
    closed: bool = False
    sim: SimControl = field(default_factory=SimControl)
    _dirty: set[Layer] = field(default_factory=lambda: set(ALL_LAYERS))
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _wake: threading.Condition = field(init=False)

    def __post_init__(self) -> None:
        self._wake = threading.Condition(self._lock)

    # -- intents (called from callbacks) -------------------------------------------------

    def mark(self, *layers: Layer) -> None:
        with self._wake:
            self._dirty.update(layers)
            self._wake.notify()

    def edit_scene(self, edit: Callable[[Scene], Scene], *layers: Layer) -> bool:
        """Apply an edit to the scene; a :class:`SceneError` becomes the GUI message.

        Returns True when the edit was applied. The scene stays as it was on error.
        """
        with self._wake:
            return self._edit_locked(edit, layers)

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
            if i is None or not self._edit_locked(lambda s: s.with_updates(
                    obstacles=[o for j, o in enumerate(s.obstacles) if j != i]), ("gizmos",)):
                return False
            n = len(self.scene.obstacles)
            self.selected = min(i, n - 1) if n else None
            return True

    def _selected_locked(self) -> int | None:
        i = self.selected
        if i is None or not 0 <= i < len(self.scene.obstacles):
            self.message = "Select an obstacle first."
            self._dirty.add("gui")
            self._wake.notify()
            return None
        return i

    def _edit_locked(self, edit: Callable[[Scene], Scene], layers: tuple[Layer, ...]) -> bool:
        try:
            new = edit(self.scene)
        except (SceneError, ValueError) as err:
            self.message = str(err).splitlines()[0] if str(err) else type(err).__name__
            self._dirty.add("gui")
            self._wake.notify()
            return False
        self.scene = new
        self.scene_version += 1
        self.message = ""
        self._dirty.update(("field", "objects", "gui", *layers))
        self._wake.notify()
        return True

    def load_scene(self, scene: Scene, key: str = "") -> None:
        """Replace the whole scene (dropdown or upload): also the reset point of the sim.
        ``key`` is what the scene dropdown then shows."""
        with self._wake:
            self.scene = scene
            self.scene_key = key
            self.initial_scene = scene
            self.scene_version += 1
            self.selected = 0 if scene.obstacles else None
            self.inspect_index = None
            self.message = ""
            self.sim = SimControl(playing=False, reset_requested=True,
                                  time_scale=self.sim.time_scale)
            self._dirty.update(ALL_LAYERS)
            self._wake.notify()

    def set_message(self, text: str) -> None:
        with self._wake:
            self.message = text
            self._dirty.add("gui")
            self._wake.notify()

    def set_view(self, **changes: object) -> None:
        with self._wake:
            self.view = replace(self.view, **changes)  # type: ignore[arg-type]
            self._dirty.update(("field", "objects", "robot"))
            self._wake.notify()

    def select(self, index: int | None) -> None:
        with self._wake:
            self.selected = index
            self._dirty.update(("gui", "objects"))
            self._wake.notify()

    def inspect(self, index: int | None) -> None:
        with self._wake:
            self.inspect_index = index
            self._dirty.update(("inspect", "camera"))
            self._wake.notify()

    def set_dragging(self, dragging: bool) -> None:
        with self._wake:
            self.dragging = dragging
            if not dragging:
                # a full-resolution redraw and gizmo heights once the mouse is released
                self._dirty.update(("field", "objects", "gizmos"))
            self._wake.notify()

    def control_sim(self, *, playing: bool | None = None, step: bool = False,
                    reset: bool = False, time_scale: float | None = None) -> None:
        with self._wake:
            if playing is not None:
                self.sim.playing = playing
            if step:
                self.sim.step_requests += 1
                self.sim.playing = False
            if reset:
                self.sim.reset_requested = True
                self.sim.playing = False
            if time_scale is not None:
                self.sim.time_scale = time_scale
            self._dirty.add("robot")
            self._wake.notify()

    def close(self) -> None:
        with self._wake:
            self.closed = True
            self._wake.notify_all()

    # -- the loop side -------------------------------------------------------------------

    def wait(self, frame_s: float, idle_s: float = 1.0) -> None:
        """Sleep until something is dirty or closed; at most ``frame_s`` s while the
        simulation plays (its frame clock), else ``idle_s`` s."""
        with self._wake:
            if not self._dirty and not self.closed:
                self._wake.wait(frame_s if self.sim.playing else idle_s)

    def take(self) -> Snapshot:
        """A snapshot and the dirty layers, clearing them and the one-shot sim requests."""
        with self._wake:
            snap = Snapshot(
                scene=self.scene, view=self.view, dirty=frozenset(self._dirty),
                selected=self.selected, inspect_index=self.inspect_index,
                dragging=self.dragging, scene_version=self.scene_version,
                sim=replace(self.sim), scene_key=self.scene_key,
            )
            self._dirty.clear()
            self.sim.step_requests = 0
            self.sim.reset_requested = False
            return snap

    def has_dirty(self) -> bool:
        with self._lock:
            return bool(self._dirty)
