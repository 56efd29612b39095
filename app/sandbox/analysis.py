"""Thin adapters from qhcore's analysis to what the layers draw.

Both reuse the display grid (one :class:`~qhcore.field.GridSample` per update): the
critical-point search seeds from its velocities and the streamlines interpolate on it, so
a drag costs one field evaluation on the grid plus Newton and the line tracing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qhcore import critical as qcrit
from qhcore import streamlines as qstream
from qhcore.field import CompiledField, GridSample
from qhcore.sensed import SensedField

Bounds = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class CriticalPoint:
    position: tuple[float, float]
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

    center: tuple[float, float]
    inner_radius: float
    outer_radius: float


def _records(found: Sequence[qcrit.CriticalPoint]) -> list[CriticalPoint]:
    return [
        CriticalPoint((float(c.position[0]), float(c.position[1])), str(c.kind),
                      tuple(complex(e) for e in np.asarray(c.eigenvalues).ravel()),
                      bool(c.inside_obstacle), bool(getattr(c, "trap", False)))
        for c in found
    ]


def critical_points(field: CompiledField, bounds: Bounds, sample: GridSample | None = None
                    ) -> tuple[list[CriticalPoint], list[RestAnnulus]]:
    """Every stagnation point inside the bounds (``qhcore.critical``), and the rest
    annuli of a standing human."""
    found = qcrit.find_critical_points(field, bounds, sample=sample)
    rings = [RestAnnulus((float(r.center[0]), float(r.center[1])), float(r.inner_radius),
                         float(r.outer_radius)) for r in getattr(found, "rest_annuli", [])]
    return _records(found), rings


def sensed_critical_points(sensed: SensedField) -> list[CriticalPoint]:
    """Every zero of the robot's field, traps flagged (``qhcore.sensed``)."""
    return _records(sensed.critical_points())


def n_seeds(bounds: Bounds, per_side: int) -> int:
    """Seed count for a density of ``per_side`` seeds along the bounds' longer side...

    ...scaled by the aspect so the lines are as dense across the short side.
    """
    (x0, y0), (x1, y1) = bounds
    w, h = x1 - x0, y1 - y0
    return max(4, round(per_side * per_side * min(w, h) / max(w, h)))


def streamline_segments(
    field: CompiledField, bounds: Bounds, per_side: int, sample: GridSample | None = None,
    goal_radius: float = 0.0, max_steps: int = 100,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Segment endpoints (M, 2, 2) in the plane and speeds (M, 2) at both ends, units."""
    seeds = qstream.even_seeds(bounds, n_seeds(bounds, per_side), field=field)
    (x0, y0), (x1, y1) = bounds
    step = 1.2 * max(x1 - x0, y1 - y0) / max_steps
    lines = qstream.trace_streamlines(field, seeds, bounds, step=step, max_steps=max_steps,
                                      sample=sample, goal_radius=goal_radius)
    seg, sp = qstream.line_segments(lines, z=None)
    return seg, sp
