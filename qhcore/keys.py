"""Scene key paths: one spelling of a scene key, read wherever a key is named.

A key path names a value of a scene file by its keys from the top, joined by dots, with
list items by their index. Both spellings of an index are read, and the bracketed one is
how a path is written back (:meth:`KeyPath.__str__`)::

    field.k_t                  the vortex gain
    obstacles[1].q             obstacle 1's source strength (also ``obstacles.1.q``)
    goal.position[0]           the goal's x (also ``goal.position.0``)
    obstacles.q                every obstacle's q at once (a study's parameter)

``trace --param``, a study's ``[parameters]`` and the sandbox's panel all name keys this
way. :func:`with_value` returns the edited scene, validated again (scenes are frozen).

>>> str(KeyPath.parse("obstacles.0.q")), str(KeyPath.parse("goal.position[1]"))
('obstacles[0].q', 'goal.position[1]')
>>> from qhcore.scene import parse_scene
>>> s = parse_scene({"name": "t", "bounds": [[-1, -1], [1, 1]],
...                  "obstacles": [{"position": [0.5, 0]}, {"position": [-0.5, 0]}]})
>>> scene_value(s, "obstacles[1].position.0")
-0.5
>>> [o.q for o in with_value(s, "obstacles.q", 0.2).obstacles]
[0.2, 0.2]
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from qhcore.scene import Scene, parse_scene

__all__ = ["KeyPath", "KeyPathError", "scene_value", "set_in", "with_value"]

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_TOKEN = re.compile(r"\.([A-Za-z_][A-Za-z0-9_]*)|\.(\d+)|\[(\d+)\]")


class KeyPathError(ValueError):
    """A key path that cannot be read, or that names nothing in a scene; ``str(err)`` is
    the problem alone (the caller says which option or file named the path)."""


Part = str | int
"""A key or a list index."""


@dataclass(frozen=True)
class KeyPath:
    """A parsed key path: keys (str) and list indices (int). A key right after a list
    (``obstacles.q``) names that key of every item."""

    parts: tuple[Part, ...]

    @classmethod
    def parse(cls, text: str) -> KeyPath:
        """Read ``obstacles[0].q`` or ``obstacles.0.q``; raise :class:`KeyPathError`.

        >>> KeyPath.parse("field..k_t")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        qhcore.keys.KeyPathError: 'field..k_t': expected keys joined by dots, such as ...
        """
        text = str(text)
        first = _NAME.match(text)
        parts: list[Part] = []
        pos = 0
        if first is not None:
            parts.append(first.group(0))
            pos = first.end()
        while first is not None and pos < len(text):
            m = _TOKEN.match(text, pos)
            if m is None:
                break
            name, dotted, bracketed = m.groups()
            parts.append(name if name is not None else int(dotted or bracketed))
            pos = m.end()
        if first is None or pos != len(text):
            raise KeyPathError(f"{text[:80]!r}: expected keys joined by dots, such as "
                               "field.k_t or obstacles[0].q")
        return cls(tuple(parts))

    def __str__(self) -> str:
        out = ""
        for p in self.parts:
            if isinstance(p, int):
                out += f"[{p}]"
            else:
                out += ("." if out else "") + p
        return out

    @property
    def section(self) -> str:
        """The top-level key (``field``, ``obstacles``, ...)."""
        return str(self.parts[0])

    def expand(self, data: Any) -> list[tuple[Part, ...]]:
        """The concrete paths (indices only) this path names in ``data`` (a scene as
        ``model_dump()`` gives it): one, or one per list item where a list is followed by
        a key name. Raises :class:`KeyPathError` naming the first part that is missing."""
        paths: list[tuple[Part, ...]] = [()]
        nodes: list[Any] = [data]
        for depth, part in enumerate(self.parts):
            new_paths: list[tuple[Part, ...]] = []
            new_nodes: list[Any] = []
            for path, node in zip(paths, nodes, strict=True):
                if isinstance(node, list | tuple):
                    if isinstance(part, int):
                        if part >= len(node):
                            raise KeyPathError(f"{self}: {_where(self, depth)} has "
                                               f"{len(node)} items (index {part})")
                        new_paths.append((*path, part))
                        new_nodes.append(node[part])
                        continue
                    if not node:
                        raise KeyPathError(f"{self}: the scene has no "
                                           f"{_where(self, depth)}")
                    for i, item in enumerate(node):  # a key after a list: every item
                        if not isinstance(item, dict) or part not in item:
                            raise KeyPathError(f"{self}: no key {part!r} in "
                                               f"{_where(self, depth)}")
                        new_paths.append((*path, i, part))
                        new_nodes.append(item[part])
                    continue
                if not isinstance(node, dict):
                    raise KeyPathError(f"{self}: {_where(self, depth)} is a number, "
                                       "not a table")
                if isinstance(part, int) or part not in node:
                    what = f"index {part}" if isinstance(part, int) else f"key {part!r}"
                    there = f" in {_where(self, depth)}" if depth else ""
                    raise KeyPathError(f"{self}: the scene has no {what}{there}")
                if node[part] is None:
                    raise KeyPathError(f"{self}: the scene has no [{_where(self, depth + 1)}]")
                new_paths.append((*path, part))
                new_nodes.append(node[part])
            paths, nodes = new_paths, new_nodes
        return paths


def _where(path: KeyPath, depth: int) -> str:
    return str(KeyPath(path.parts[:depth])) or "scene"


def _scalar_paths(scene_data: dict[str, Any], path: KeyPath) -> list[tuple[Part, ...]]:
    concrete = path.expand(scene_data)
    for p in concrete:
        node: Any = scene_data
        for k in p:
            node = node[k]
        if isinstance(node, bool) or not isinstance(node, int | float):
            raise KeyPathError(f"{path}: not a number (a {type(node).__name__})")
    return concrete


def scene_value(scene: Scene, path: str | KeyPath) -> float:
    """The number a key path names (the first item's, for a path over every item).

    Raises :class:`KeyPathError` when the path names nothing or no number."""
    kp = path if isinstance(path, KeyPath) else KeyPath.parse(path)
    data = scene.model_dump(mode="python")
    node: Any = data
    for k in _scalar_paths(data, kp)[0]:
        node = node[k]
    return float(node)


def set_in(data: dict[str, Any], path: str | KeyPath, value: Any) -> None:
    """Set the number(s) a path names in a scene dict (``Scene.model_dump()``), in place
    (its tuples become lists). Raises :class:`KeyPathError`."""
    kp = path if isinstance(path, KeyPath) else KeyPath.parse(path)
    _tuples_to_lists(data)
    for concrete in _scalar_paths(data, kp):
        node: Any = data
        for k in concrete[:-1]:
            node = node[k]
        node[concrete[-1]] = value


def with_value(scene: Scene, path: str | KeyPath, value: float,
               source: str = "<edit>") -> Scene:
    """A new scene with the number(s) a path names at ``value``, validated again.

    Raises :class:`KeyPathError` for a path that names nothing and
    :class:`~qhcore.scene.SceneError` (naming the key) for a value the scene refuses."""
    data = scene.model_dump(mode="python")
    set_in(data, path, value)
    return parse_scene(data, source)


def _tuples_to_lists(node: Any) -> Any:
    if isinstance(node, dict):
        for k, v in node.items():
            node[k] = _tuples_to_lists(v)
        return node
    if isinstance(node, list | tuple):
        return [_tuples_to_lists(v) for v in node]
    return node
