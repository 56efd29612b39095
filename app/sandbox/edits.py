"""Every edit the sandbox makes to a scene, as a pure ``Scene -> Scene`` function.

Scenes are frozen: an edit returns a new, validated scene or raises
:class:`~qhcore.scene.SceneError` (or :class:`~qhcore.keys.KeyPathError`, a ValueError)
naming the key; the state applies edits under its lock and turns an error into the
panel's message (:func:`app.sandbox.messages.refusal`). A control that edits one number
names it by its key path (``field.k_t``, ``obstacles[1].q``: :mod:`qhcore.keys`).

>>> from qhcore.scene import resolve_scene
>>> s = resolve_scene("fig4_holonomic_go_round")
>>> set_key("obstacles[1].q", 0.5)(s).obstacles[1].q
0.5
>>> move(Target.obstacle(1), (0.3, 0.2))(s).obstacles[1].position
(0.3, 0.2)
"""

from __future__ import annotations

from collections.abc import Callable

from app.sandbox.selection import Target
from qhcore.keys import KeyPath, with_value
from qhcore.scene import MAX_OBSTACLES, Scene, SceneError
from qhcore.types import Point

__all__ = ["Edit", "add_obstacle", "move", "remove_obstacle", "set_key", "set_obstacle"]

Edit = Callable[[Scene], Scene]


def set_key(path: str, value: float) -> Edit:
    """Set the number at a key path (``field.k_t``, ``goal.k``, ``robot.max_speed``, ...).

    A section the scene does not have is said so by name (a scene without a human has
    no ``human.speed`` to set)."""
    key = KeyPath.parse(path)

    def edit(s: Scene) -> Scene:
        if key.section != "obstacles" and getattr(s, key.section, None) is None:
            raise SceneError(f"<edit>: {key}: this scene has no {key.section}")
        return with_value(s, key, float(value))
    return edit


def set_obstacle(index: int, key: str, value: float | str) -> Edit:
    """Set one key of obstacle ``index``: a number by its key path, its shape by name."""
    if key == "shape":
        return lambda s: s.replace_obstacle(index, shape=value)
    return set_key(f"obstacles[{index}].{key}", float(value))


def move(target: Target, xy: Point) -> Edit:
    """Put one draggable object at ``xy`` (a drag, or a typed position)."""
    x, y = float(xy[0]), float(xy[1])

    def edit(s: Scene) -> Scene:
        if target.kind == "obstacle":
            assert target.index is not None
            return s.replace_obstacle(target.index, position=(x, y))
        part = getattr(s, target.kind)
        if part is None:
            raise SceneError(f"<edit>: {target.kind}: this scene has no {target.kind}")
        data = part.model_dump(mode="python")
        data["position"] = (x, y)
        return s.with_updates(**{target.kind: data})
    return edit


def add_obstacle(s: Scene) -> Scene:
    """One more obstacle, like the last one (or a small square source), right of the
    middle of the bounds; refused past :data:`~qhcore.scene.MAX_OBSTACLES`."""
    if len(s.obstacles) >= MAX_OBSTACLES:  # said before validating 201 obstacles
        raise SceneError(f"obstacles: at most {MAX_OBSTACLES} are allowed")
    (x0, y0), (x1, y1) = s.bounds
    proto = s.obstacles[-1].model_dump() if s.obstacles else {
        "q": 0.2, "circulation": 1.0, "radius": 0.02 * s.extent, "shape": "square"}
    proto["position"] = (x0 + 0.7 * (x1 - x0), y0 + 0.5 * (y1 - y0))
    return s.with_updates(obstacles=[*s.obstacles, proto])


def remove_obstacle(index: int) -> Edit:
    return lambda s: s.with_updates(
        obstacles=[o for j, o in enumerate(s.obstacles) if j != index])
