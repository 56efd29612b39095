"""Seeds for Newton from a field sampled on a grid (shared by :mod:`qhcore.critical` and
:mod:`qhcore.sensed_critical`).

A zero of the field v shows on a grid in one of two ways: in a cell where both components
change sign (:func:`sign_change_seeds`), or, when two zeros share a cell or one is a near
miss, as a node where |v| is lower than at all eight neighbours (:func:`local_min_seeds`).
Only interior nodes can be such minima: a node on the grid's edge lacks neighbours outside
it, and a zero beyond the edge is outside the bounds, where no critical point is reported.
(The two copies this replaces differed in writing: one dropped edge nodes explicitly, the
other relied on ``minimum_filter(mode="nearest")``, whose mirrored neighbour of an edge
node is the node itself, so no edge node was ever a strict minimum there either.)

Arrays are indexed [iy, ix]: ``xs`` (nx,), ``ys`` (ny,), ``v`` (ny, nx, 2); float32 grids
(the display's) are read as they are and give float64 seeds.

>>> import numpy as np
>>> xs = ys = np.linspace(-1.0, 1.0, 5)
>>> gx, gy = np.meshgrid(xs, ys)
>>> v = np.stack((gx - 0.1, gy + 0.3), axis=-1)  # one zero, at (0.1, -0.3)
>>> grid_seeds(xs, ys, v).tolist()
[[0.25, -0.25], [0.0, -0.5]]
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from qhcore.types import FloatArray

__all__ = ["grid_seeds", "local_min_seeds", "sign_change_seeds", "thin"]

_RING = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], dtype=bool)
"""The 8 neighbours of a node."""


def sign_change_seeds(xs: NDArray[Any], ys: NDArray[Any], v: NDArray[Any]) -> FloatArray:
    """(K, 2) centres of the cells where both velocity components change sign (neither
    keeps one strict sign at all four corners: a corner at exactly 0 counts as a change)."""
    vx, vy = v[..., 0], v[..., 1]

    def same_sign(pos: NDArray[np.bool_]) -> NDArray[np.bool_]:
        out = pos[:-1, :-1] & pos[:-1, 1:]
        out &= pos[1:, :-1]
        out &= pos[1:, 1:]
        return out

    steady = same_sign(vx > 0) | same_sign(vx < 0) | same_sign(vy > 0) | same_sign(vy < 0)
    iy, ix = np.nonzero(~steady)
    xs64, ys64 = xs.astype(np.float64), ys.astype(np.float64)
    return np.stack((0.5 * (xs64[ix] + xs64[ix + 1]), 0.5 * (ys64[iy] + ys64[iy + 1])), axis=-1)


def local_min_seeds(xs: NDArray[Any], ys: NDArray[Any], v: NDArray[Any]) -> FloatArray:
    """(K, 2) interior nodes where |v| is a strict minimum over their 8 neighbours."""
    sp2 = v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]
    lowest_neighbour = ndimage.minimum_filter(sp2, footprint=_RING, mode="nearest")
    is_min = sp2 < lowest_neighbour
    is_min[[0, -1], :] = False
    is_min[:, [0, -1]] = False
    jy, jx = np.nonzero(is_min)
    return np.stack((xs[jx].astype(np.float64), ys[jy].astype(np.float64)), axis=-1)


def grid_seeds(xs: NDArray[Any], ys: NDArray[Any], v: NDArray[Any]) -> FloatArray:
    """(K, 2) both kinds of seed: the sign-change cells, then the local minima."""
    return np.concatenate((sign_change_seeds(xs, ys, v), local_min_seeds(xs, ys, v)), axis=0)


def thin(n: int, step: int) -> NDArray[np.intp]:
    """Every ``step``-th index of ``range(n)``, always with the last one (a grid thinned
    for seeding keeps its edges)."""
    idx = np.arange(0, n, step)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)
