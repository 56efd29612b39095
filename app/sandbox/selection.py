"""Which object is selected: :class:`Target`, an obstacle by index or the goal, the human
or the robot's start. The selected object is drawn orange and has the gizmo.

>>> t = Target.parse("obstacle:1")
>>> t, str(t), t.node_suffix
(Target(kind='obstacle', index=1), 'obstacle:1', 'obstacle_1')
>>> Target.parse("goal") == Target("goal")
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from qhcore.scene import Scene
from qhcore.types import Point

__all__ = ["NAMED", "Target", "default_target", "target_position", "targets"]

Kind = Literal["obstacle", "goal", "human", "robot"]
NAMED: tuple[Kind, ...] = ("goal", "human", "robot")
"""The objects a scene has at most one of (the robot: its start)."""


@dataclass(frozen=True)
class Target:
    """A draggable object of a scene: ``Target("obstacle", 1)``, ``Target("goal")``."""

    kind: Kind
    index: int | None = None
    """The obstacle's index (obstacles only)."""

    def __post_init__(self) -> None:
        if (self.kind == "obstacle") != (self.index is not None):
            raise ValueError(f"a target is an obstacle with an index or one of {NAMED}, "
                             f"not {self.kind!r} with index {self.index!r}")

    @classmethod
    def obstacle(cls, index: int) -> Target:
        return cls("obstacle", int(index))

    @classmethod
    def parse(cls, text: str) -> Target:
        """``"obstacle:<i>"``, ``"goal"``, ``"human"`` or ``"robot"``; ValueError else."""
        kind, _, index = str(text).partition(":")
        if kind == "obstacle" and index.isdigit():
            return cls.obstacle(int(index))
        if kind in NAMED and not index:
            return cls(kind)
        raise ValueError(f"not a target: {str(text)[:40]!r}")

    def __str__(self) -> str:
        return f"obstacle:{self.index}" if self.kind == "obstacle" else self.kind

    @property
    def node_suffix(self) -> str:
        """The target in a scene node's name (``/drag/obstacle_1``)."""
        return str(self).replace(":", "_")

    def exists_in(self, scene: Scene) -> bool:
        if self.kind == "obstacle":
            return self.index is not None and 0 <= self.index < len(scene.obstacles)
        return getattr(scene, self.kind) is not None


def targets(scene: Scene) -> list[Target]:
    """Every draggable object of a scene: its obstacles, then goal, human, robot start."""
    out = [Target.obstacle(i) for i in range(len(scene.obstacles))]
    return out + [Target(k) for k in NAMED if getattr(scene, k) is not None]


def target_position(scene: Scene, target: Target) -> Point:
    """Where a target is, scene units (IndexError/AttributeError when it is not there)."""
    if target.kind == "obstacle":
        assert target.index is not None
        p = scene.obstacles[target.index].position
    else:
        p = getattr(scene, target.kind).position
    return float(p[0]), float(p[1])


def default_target(scene: Scene, selected: int | None) -> Target | None:
    """The object selected when a scene opens: the selected obstacle, else the goal (or
    the human, or the robot's start)."""
    if selected is not None and 0 <= selected < len(scene.obstacles):
        return Target.obstacle(selected)
    return next((Target(k) for k in NAMED if getattr(scene, k) is not None), None)
