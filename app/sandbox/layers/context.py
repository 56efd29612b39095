"""What every layer draws from: where to draw (:class:`DrawTarget`), one pass's inputs
(:class:`DrawContext`) and what the passes drew (:class:`LoopStats`, read by tests and
benchmarks)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import viser

from app.sandbox import viser_compat as compat
from app.sandbox.analysis import CriticalMarker
from app.sandbox.camera import ViewPose
from app.sandbox.compute import FieldFrame
from app.sandbox.label_layout import font_scale
from app.sandbox.simulation import SimRunner
from app.sandbox.state import SandboxState, Snapshot, shown_surface
from app.sandbox.surface import HeightMap
from qhcore.field import inside_obstacles
from qhcore.scene import Scene
from qhcore.types import FloatArray, Point

if TYPE_CHECKING:
    from app.sandbox.panel import GuiHandles

__all__ = ["DrawContext", "DrawTarget", "Layer", "LoopStats", "body_top", "drop", "live",
           "set_content"]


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
    critical: list[CriticalMarker] = field(default_factory=list)
    n_segments: int = 0
    n_vertices: int = 0
    """Surface vertices of the last update (lower while many tabs drag)."""
    robot_xy: Point = (math.nan, math.nan)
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
    camera_pose: ViewPose | None = None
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


def body_top(scene: Scene, hm: HeightMap) -> float:
    """Height of the drawn bodies' tops (they sit above the whole surface), display units."""
    top = float(hm.z(np.array([hm.hi], dtype=np.float32))[0])
    return top + 0.045 * scene.extent


@dataclass
class DrawContext:
    """One pass of the loop, as the layers see it."""

    snap: Snapshot
    """The state's snapshot this pass draws."""
    frame: FieldFrame
    """The field frame shown (this pass's new one, or the last one drawn)."""
    changed: frozenset[str]
    """What changed (the keys of :data:`app.sandbox.loop.REDRAWS`)."""
    target: DrawTarget
    gui: GuiHandles
    state: SandboxState
    """For the layers' own callbacks (a click on an object or on the surface)."""
    stats: LoopStats
    runner: SimRunner
    wall_s: float = 0.0
    """Wall time since the last pass, s (tracers flow by it)."""

    @property
    def scene(self) -> Scene:
        return self.snap.scene

    @property
    def api(self) -> viser.SceneApi:
        return self.target.scene

    @property
    def inspecting(self) -> bool:
        """A close-up was asked for (its point may not exist in this frame)."""
        return self.snap.inspect_index is not None

    @property
    def surface(self) -> str:
        """The surface shown: ``phi``, ``log_speed`` or ``robot``."""
        return shown_surface(self.snap.view, self.snap.scene)

    @cached_property
    def font(self) -> float:
        """The labels' screen scale for the tallest view that shows this sandbox."""
        heights = [c.camera.image_height for c in self.target.clients()
                   if c.camera.update_timestamp]
        return font_scale(max(heights, default=800), self.snap.view.presentation)

    def z_at(self, xy: FloatArray) -> np.ndarray:
        """The surface's height under points ``xy`` (N, 2), display units."""
        return self.frame.height.z_at(xy)

    def height_at(self, xy: Point) -> float:
        return float(self.frame.height.z_at(np.array([xy], dtype=np.float64))[0])

    def lift(self, xy: FloatArray) -> FloatArray:
        """The lowest height a marker at ``xy`` may sit at: above the tops of the bodies it
        is on or next to (their boxes float above the surface), else nothing."""
        f = self.frame.field
        if f.n_obstacles == 0:
            return np.zeros(len(xy))
        near = inside_obstacles(f, xy, margin=0.015 * self.scene.extent)
        return np.where(near, body_top(self.scene, self.frame.height), 0.0)


class Layer:
    """A drawing layer: :meth:`draw` redraws it for a pass; :meth:`close_up` hides (or
    shows again) what would dwarf a close-up of a critical point."""

    def draw(self, ctx: DrawContext) -> None:
        raise NotImplementedError

    def close_up(self, ctx: DrawContext, on: bool) -> None:
        """A close-up starts (``on``) or ends; most layers stay as they are."""


def set_content(handle: viser.GuiMarkdownHandle | viser.GuiHtmlHandle, text: str) -> None:
    """Only send changed text (every GUI write is a message)."""
    if handle.content != text:
        handle.content = text


def live(handle: viser.SceneNodeHandle | None) -> bool:
    """The handle's node is there (not None, not removed)."""
    return handle is not None and not compat.is_removed(handle)


def drop(handle: viser.SceneNodeHandle | None) -> None:
    """Remove a node and its children. Re-adding a parent under the same name keeps the
    old children in viser, so a layer rebuilt with fewer parts must remove the old tree."""
    if handle is not None and not compat.is_removed(handle):
        handle.remove()
