"""How a critical point is shown: its marker's colour by kind, its label, its row in the
panel's table, which label wins a contested spot; the trace's events likewise.

>>> from app.sandbox.analysis import CriticalMarker
>>> c = CriticalMarker((0.0, -0.00499), "saddle", ())
>>> trap = CriticalMarker((0.0, 0.0), "stable node", (), trap=True)
>>> label_texts([c], 3.5), marker_rgb(c), kind_text(trap)
(['0: saddle (0.00000, -0.00499)'], (230, 60, 60), 'trap (stable node)')
"""

from __future__ import annotations

from collections.abc import Sequence

from app.sandbox.analysis import CriticalMarker, RestAnnulus
from app.sandbox.coords import places, xy_text

__all__ = ["EVENT_RGB", "KIND_RGB", "TRAP_RGB", "critical_markdown", "event_text",
           "kind_rgb", "kind_text", "label_priority", "label_texts", "marker_rgb"]

KIND_RGB: dict[str, tuple[int, int, int]] = {
    "saddle": (230, 60, 60),
    "stable node": (40, 160, 255),
    "unstable node": (255, 150, 0),
    "stable focus": (40, 200, 200),
    "unstable focus": (255, 100, 200),
    "center": (255, 255, 255),
    "degenerate": (160, 160, 160),
}
TRAP_RGB = (230, 0, 230)
"""Traps (stable points of the robot's field that are not the goal's) are magenta."""
INSIDE_RGB = (150, 150, 150)
"""A zero inside a body is grey."""
EVENT_RGB = (230, 0, 230)
"""Events of the trace (a saddle and a node meeting, two saddles meeting) are magenta."""


def kind_rgb(kind: str) -> tuple[int, int, int]:
    return KIND_RGB.get(kind, (200, 200, 200))


def kind_text(c: CriticalMarker) -> str:
    """The point's kind in words: ``saddle``, ``trap (stable node)``, ...
    (inside a body)."""
    kind = f"trap ({c.kind})" if c.trap else c.kind
    return kind + (" (inside a body)" if c.inside_obstacle else "")


def marker_rgb(c: CriticalMarker) -> tuple[int, int, int]:
    if c.inside_obstacle:
        return INSIDE_RGB
    if c.trap:
        return TRAP_RGB
    return kind_rgb(c.kind)


def critical_text(i: int, c: CriticalMarker, extent: float = 1.0) -> str:
    """Point ``i``'s label: ``"0: saddle (0.00000, -0.00499)"``."""
    return f"{i}: {kind_text(c)} {xy_text(c.position, places(extent, 5))}"


def label_texts(points: Sequence[CriticalMarker], extent: float = 1.0) -> list[str]:
    return [critical_text(i, c, extent) for i, c in enumerate(points)]


def label_priority(points: Sequence[CriticalMarker]) -> list[int]:
    """Which labels win a contested spot: traps, then saddles, then the others."""
    return [0 if c.trap else 1 if c.kind == "saddle" else 3 if c.inside_obstacle else 2
            for c in points]


def event_text(kind: str, value: float) -> str:
    """A trace event's label: ``"fold: k_t = 0.627"``."""
    return f"{kind}: k_t = {value:.3f}"


def critical_markdown(points: Sequence[CriticalMarker], rings: Sequence[RestAnnulus] = (),
                      done: bool = True, extent: float = 1.0) -> str:
    """The panel's table of critical points (and rest rings round a standing human)."""
    if not done:
        return "_Critical points of the robot's field: computed when the drag ends._"
    lines = []
    if points:
        lines = ["| # | kind | x | y |", "|---|---|---|---|"]
        d = places(extent, 6)
        lines += [f"| {i} | {kind_text(c)} | {c.position[0]:.{d}f} | {c.position[1]:.{d}f} |"
                  for i, c in enumerate(points)]
    else:
        lines = ["_No critical point inside the bounds._"]
    for r in rings:
        lines.append(f"\nEvery point between {r.inner_radius:.3g} and {r.outer_radius:.3g} "
                     f"from ({r.center[0]:.3g}, {r.center[1]:.3g}) is a rest point (the "
                     "standing human's follow band).")
    return "\n".join(lines)


def point_options(points: Sequence[CriticalMarker]) -> tuple[str, ...]:
    """The *Point* list's entries (``"0: saddle"``), or ``("-",)`` when there are none."""
    return tuple(f"{i}: {kind_text(c)}" for i, c in enumerate(points)) or ("-",)
