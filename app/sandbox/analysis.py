"""Thin adapters from qhcore's analysis to what the layers draw.

Both reuse the display grid (one :class:`~qhcore.field.GridSample` per update): the
critical-point search seeds from its velocities and the streamlines interpolate on it, so
a drag costs one field evaluation on the grid plus Newton and the line tracing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qhcore import critical as qcrit
from qhcore import streamlines as qstream
from qhcore.field import CompiledField, GridSample
from qhcore.sensed import SensedField
from qhcore.types import Bounds, Point


@dataclass(frozen=True)
class CriticalMarker:
    """A critical point as the sandbox draws and lists it (picklable: a worker process
    sends it to the loop); qhcore's own records carry the Jacobian and more."""

    position: Point
    """Scene units."""
    kind: str
    eigenvalues: tuple[complex, ...]
    inside_obstacle: bool = False
    """A real zero of the field but inside a body (drawn greyed out)."""
    trap: bool = False
    """In the robot's view: a stable point that is not the goal's (the robot halts there)."""


@dataclass(frozen=True)
class RestAnnulus:
    """A ring of rest points round a standing human with nothing else acting (units)."""

    center: Point
    inner_radius: float
    outer_radius: float


def _records(found: Sequence[qcrit.CriticalPoint]) -> list[CriticalMarker]:
    return [
        CriticalMarker((float(c.position[0]), float(c.position[1])), str(c.kind),
                      tuple(complex(e) for e in np.asarray(c.eigenvalues).ravel()),
                      bool(c.inside_obstacle), bool(getattr(c, "trap", False)))
        for c in found
    ]


def critical_points(field: CompiledField, bounds: Bounds, sample: GridSample | None = None
                    ) -> tuple[list[CriticalMarker], list[RestAnnulus]]:
    """Every stagnation point inside the bounds (``qhcore.critical``), and the rest
    annuli of a standing human."""
    found = qcrit.find_critical_points(field, bounds, sample=sample)
    rings = [RestAnnulus((float(r.center[0]), float(r.center[1])), float(r.inner_radius),
                         float(r.outer_radius)) for r in getattr(found, "rest_annuli", [])]
    return _records(found), rings


def sensed_critical_points(sensed: SensedField) -> list[CriticalMarker]:
    """Every zero of the robot's field, traps flagged (``qhcore.sensed``)."""
    return _records(sensed.critical_points())


def n_seeds(bounds: Bounds, per_side: int) -> int:
    """Seed count for a density of ``per_side`` seeds along the bounds' longer side...

    ...scaled by the aspect so the lines are as dense across the short side, and at least
    ``per_side`` (a 3 x 300 corridor still gets a row of seeds along it).

    >>> n_seeds(((0, 0), (2, 1)), 8), n_seeds(((0, 0), (300, 3)), 8)
    (32, 8)
    """
    (x0, y0), (x1, y1) = bounds
    w, h = x1 - x0, y1 - y0
    return max(4, per_side, round(per_side * per_side * min(w, h) / max(w, h)))


def line_steps(bounds: Bounds, max_steps: int = 100) -> tuple[float, int]:
    """``(step, steps)`` of a streamline: lines may run 1.2 times the longer side in
    ``max_steps`` steps, but a step is at most a sixth of the shorter side, so a
    corridor's lines take more, shorter steps instead of jumping across it (a step of
    1.2 % of 300 m crossed a 3 m corridor: 19 surface cells, more than its padding).

    >>> line_steps(((0, 0), (2, 1))), line_steps(((0, 0), (300, 3)))
    ((0.024, 100), (0.5, 720))
    """
    (x0, y0), (x1, y1) = bounds
    long, short = max(x1 - x0, y1 - y0), min(x1 - x0, y1 - y0)
    step = 1.2 * long / max_steps
    if step <= short / 6:
        return step, max_steps
    return short / 6, math.ceil(1.2 * long / (short / 6))


def streamline_segments(
    field: CompiledField, bounds: Bounds, per_side: int, sample: GridSample | None = None,
    goal_radius: float = 0.0, max_steps: int = 100,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Segment endpoints (M, 2, 2) in the plane and speeds (M, 2) at both ends, units."""
    seeds = qstream.even_seeds(bounds, n_seeds(bounds, per_side), field=field)
    step, steps = line_steps(bounds, max_steps)
    lines = qstream.trace_streamlines(field, seeds, bounds, step=step, max_steps=steps,
                                      sample=sample, goal_radius=goal_radius)
    seg, sp = qstream.line_segments(lines, z=None)
    return seg, sp
