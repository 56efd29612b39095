"""Thin adapters from qhcore's analysis to what the layers draw.

Both reuse the display grid (one :class:`~qhcore.field.GridSample` per update): the
critical-point search seeds from its velocities and the streamlines interpolate on it, so
a drag costs one field evaluation on the grid plus Newton and the line tracing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qhcore import critical as qcrit
from qhcore import streamlines as qstream
from qhcore.field import CompiledField, GridSample

Bounds = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class CriticalPoint:
    position: tuple[float, float]
    """Scene units."""
    kind: str
    eigenvalues: tuple[complex, ...]
    inside_obstacle: bool = False
    """A real zero of the field but inside a body (drawn greyed out)."""


def critical_points(field: CompiledField, bounds: Bounds,
                    sample: GridSample | None = None) -> list[CriticalPoint]:
    """Every stagnation point inside the bounds (``qhcore.critical``)."""
    found = qcrit.find_critical_points(field, bounds, sample=sample)
    return [
        CriticalPoint((float(c.position[0]), float(c.position[1])), str(c.kind),
                      tuple(complex(e) for e in np.asarray(c.eigenvalues).ravel()),
                      bool(c.inside_obstacle))
        for c in found
    ]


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
