"""Small geometry the layers draw: circles as line segments, the goal's diamond, turns
about z."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["circle_segments", "octahedron", "quat_z"]


def circle_segments(cx: float, cy: float, r: float, z: float, n: int = 64
                    ) -> NDArray[np.float32]:
    """A circle of radius ``r`` at height ``z`` as ``n`` segments, (n, 2, 3).

    >>> circle_segments(0.0, 0.0, 1.0, 0.5, n=4).shape
    (4, 2, 3)
    """
    a = np.linspace(0, 2 * np.pi, n + 1)
    p = np.c_[cx + r * np.cos(a), cy + r * np.sin(a), np.full(n + 1, z)]
    return np.stack([p[:-1], p[1:]], 1).astype(np.float32)


def octahedron(r: float, h: float) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """Vertices and faces of a diamond ``2 r`` wide and ``2 h`` high."""
    v = np.array([[r, 0, 0], [0, r, 0], [-r, 0, 0], [0, -r, 0], [0, 0, h], [0, 0, -h]],
                 dtype=np.float32)
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4],
                  [1, 0, 5], [2, 1, 5], [3, 2, 5], [0, 3, 5]], dtype=np.uint32)
    return v, f


def quat_z(angle: float) -> tuple[float, float, float, float]:
    """wxyz of a rotation by ``angle`` rad about +z.

    >>> quat_z(0.0)
    (1.0, 0.0, 0.0, 0.0)
    """
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))
