"""Drags in the ground plane: a transform gizmo on the selected object only (an obstacle,
the goal, the human or the robot's start; ``/drag/<target>``).

An object is selected by a click on it in the view, in the *Selected* list, or by
dragging it. Gizmos translate in x/y only (``active_axes=(True, True, False)``, no
rotations). Their callbacks only turn the gizmo's position into a scene edit (latest wins
in the state); the loop recomputes. The client sends at most 20 updates/s while dragging.
Gizmos of every object crossed the saddle and the labels: only the selected one has one,
none in presentation mode or during a close-up.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import viser

from app.sandbox import edits
from app.sandbox.layers.context import DrawContext, Layer
from app.sandbox.selection import Target, target_position, targets
from app.sandbox.state import SandboxState
from qhcore.scene import Scene
from qhcore.types import Point

__all__ = ["Gizmos", "GizmosLayer", "build_gizmos", "place_gizmos"]


@dataclass
class Gizmos:
    """The live transform controls, by target."""

    handles: dict[Target, viser.TransformControlsHandle] = field(default_factory=dict)


def build_gizmos(api: viser.SceneApi, gizmos: Gizmos, scene: Scene, state: SandboxState,
                 height: Callable[[Point], float], target: Target | None,
                 visible: bool = True) -> None:
    """The gizmo of ``target`` (none when ``visible`` is False or nothing is selected)."""
    for h in gizmos.handles.values():
        h.remove()
    gizmos.handles.clear()
    if target is None or not visible or not target.exists_in(scene):
        return
    x, y = target_position(scene, target)
    handle = api.add_transform_controls(
        f"/drag/{target.node_suffix}", scale=0.12 * scene.extent,
        active_axes=(True, True, False), disable_rotations=True, disable_axes=False,
        depth_test=False, position=(x, y, height((x, y))),
    )
    _attach(handle, target, state)
    gizmos.handles[target] = handle


def _attach(handle: viser.TransformControlsHandle, target: Target,
            state: SandboxState) -> None:
    @handle.on_update
    async def _(event: viser.TransformControlsEvent) -> None:
        # async: viser runs it on its event loop, in order, without a thread-pool hop per
        # update (up to 20 a second per dragging tab). It only records the latest pose
        # (it never awaits; the state lock is held briefly); the loop applies it (and
        # validates it) once per frame.
        x, y = float(event.target.position[0]), float(event.target.position[1])
        if event.phase == "start":
            state.set_dragging(True, target)  # dragging selects
        state.drag_edit(target, edits.move(target, (x, y)))
        if event.phase == "end":
            state.set_dragging(False)


def place_gizmos(gizmos: Gizmos, scene: Scene, height: Callable[[Point], float]) -> None:
    """Snap gizmos back to their objects (after a rejected drag, or new heights)."""
    for target, h in gizmos.handles.items():
        if not target.exists_in(scene):
            continue
        x, y = target_position(scene, target)
        h.position = (x, y, height((x, y)))


class GizmosLayer(Layer):
    """Rebuilt when asked (never under the mouse) or when the selection, presentation mode
    or the number of objects change; else snapped back to the objects after an edit."""

    def __init__(self) -> None:
        self.gizmos = Gizmos()
        self._key: tuple[object, ...] | None = None

    @property
    def handles(self) -> dict[Target, viser.TransformControlsHandle]:
        return self.gizmos.handles

    def draw(self, ctx: DrawContext) -> None:
        snap = ctx.snap
        key = (snap.target, snap.view.presentation, len(targets(snap.scene)))
        rebuild = "gizmos" in ctx.changed and not snap.dragging
        if rebuild or key != self._key:
            build_gizmos(ctx.api, self.gizmos, snap.scene, ctx.state, ctx.height_at,
                         snap.target, visible=not snap.view.presentation and not ctx.inspecting)
            self._key = key
        elif not snap.dragging and "objects" in ctx.changed:
            place_gizmos(self.gizmos, snap.scene, ctx.height_at)

    def close_up(self, ctx: DrawContext, on: bool) -> None:
        for gizmo in self.gizmos.handles.values():
            gizmo.visible = not on and not ctx.snap.view.presentation

