"""Drags in the ground plane: a transform gizmo on the selected object (an obstacle, the
goal, the human or the robot's start).

An object is selected by a click on it in the view, in the *Selected* list, or by
dragging it. Gizmos translate in x/y only (``active_axes=(True, True, False)``, no
rotations). Their callbacks only turn the gizmo's position into a scene edit (latest wins
in the state); the loop recomputes. The client sends at most 20 updates/s while dragging.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import viser

from app.sandbox.state import SandboxState
from qhcore.scene import Scene


def move_target(scene: Scene, target: str, xy: tuple[float, float]) -> Scene:
    """The scene with one draggable object at ``xy`` (validated: SceneError if invalid).

    >>> from qhcore.scene import resolve_scene
    >>> s = move_target(resolve_scene("fig4_holonomic_go_round"), "obstacle:1", (0.3, 0.2))
    >>> s.obstacles[1].position
    (0.3, 0.2)
    """
    x, y = float(xy[0]), float(xy[1])
    if target.startswith("obstacle:"):
        return scene.replace_obstacle(int(target.split(":")[1]), position=(x, y))
    part = getattr(scene, target)
    data = part.model_dump(mode="python")
    data["position"] = (x, y)
    return scene.with_updates(**{target: data})


def targets(scene: Scene) -> list[str]:
    out = [f"obstacle:{i}" for i in range(len(scene.obstacles))]
    out += [t for t in ("goal", "human", "robot") if getattr(scene, t) is not None]
    return out


def target_position(scene: Scene, target: str) -> tuple[float, float]:
    if target.startswith("obstacle:"):
        p = scene.obstacles[int(target.split(":")[1])].position
    else:
        p = getattr(scene, target).position
    return float(p[0]), float(p[1])


@dataclass
class Gizmos:
    """The live transform controls, keyed by target."""

    handles: dict[str, viser.TransformControlsHandle] = field(default_factory=dict)


def build_gizmos(api: viser.SceneApi, gizmos: Gizmos, scene: Scene, state: SandboxState,
                 height: Callable[[tuple[float, float]], float], target: str | None,
                 visible: bool = True) -> None:
    """The gizmo of the selected object only (``target``; none in presentation mode or
    with nothing selected): gizmos of every object crossed the saddle and the labels."""
    for h in gizmos.handles.values():
        h.remove()
    gizmos.handles.clear()
    if target is None or not visible or target not in targets(scene):
        return
    x, y = target_position(scene, target)
    handle = api.add_transform_controls(
        f"/drag/{target.replace(':', '_')}", scale=0.12 * scene.extent,
        active_axes=(True, True, False), disable_rotations=True, disable_axes=False,
        depth_test=False, position=(x, y, height((x, y))),
    )
    _attach(handle, target, state)
    gizmos.handles[target] = handle


def _attach(handle: viser.TransformControlsHandle, target: str, state: SandboxState) -> None:
    @handle.on_update
    async def _(event: viser.TransformControlsEvent) -> None:
        # async: viser runs it on its event loop, in order, without a thread-pool hop per
        # update (up to 20 a second per dragging tab). It only records the latest pose
        # (it never awaits; the state lock is held briefly); the loop applies it (and
        # validates it) once per frame.
        x, y = float(event.target.position[0]), float(event.target.position[1])
        if event.phase == "start":
            state.set_dragging(True, target)  # dragging selects
        state.drag_edit(target, lambda s: move_target(s, target, (x, y)))
        if event.phase == "end":
            state.set_dragging(False)


def place_gizmos(gizmos: Gizmos, scene: Scene,
                 height: Callable[[tuple[float, float]], float]) -> None:
    """Snap gizmos back to their objects (after a rejected drag, or new heights)."""
    for target, h in gizmos.handles.items():
        try:
            x, y = target_position(scene, target)
        except (IndexError, AttributeError):
            continue
        h.position = (x, y, height((x, y)))
