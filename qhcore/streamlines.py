"""Streamlines: many seeds traced at once through the field's direction.

Lines follow the unit direction u = v / |v| (normalised-speed steps: each step is
``step`` units long whatever the speed), integrated with the second-order Adams-Bashforth
rule (one field evaluation per step) on a precomputed grid: u is bilinear inside each cell
of a :class:`FlowGrid` built from the field (or from the display grid the sandbox has
already computed), so one step costs a few numpy operations on arrays of one value per
line, with no Python loop over lines or points. Bilinear interpolation of the analytic
field is exact for a uniform flow and accurate to O(cell^2) where the field is smooth.

A line stops (per line, independently) when it reaches

* an obstacle body (a cell with at least two corners inside a body: within about half a
  cell of the surface),
* the goal (a cell whose centre lies within ``goal_radius``, or the cell holding the goal),
* the bounds (a cell not wholly inside them),
* stagnation: a cell whose four corner speeds are all at or below ``min_speed`` (units/s,
  default 0), or whose corner directions disagree (|mean of the four unit vectors| < 0.5):
  a critical point or a singular point is within about a cell,
* or after ``max_steps`` steps.

The point that triggers the stop is not part of the line, so lines never enter bodies or
leave the bounds (to within the cell size). Both directions from each seed are traced by
default: lines ``0..n-1`` go downstream (along v), lines ``n..2n-1`` upstream.

Cost: about 20 numpy calls per step on arrays of one entry per line, whatever the number
of obstacles (200 seeds, both directions, 200 steps: a few ms), plus one pass over the
grid to build the :class:`FlowGrid` (reuse it when only the seeds change).

>>> from qhcore.scene import parse_scene
>>> from qhcore.field import compile_field
>>> f = compile_field(parse_scene({"name": "u", "bounds": [[0, 0], [1, 1]],
...                                "field": {"uniform_speed": 1.0}}))
>>> lines = trace_streamlines(f, [[0.45, 0.5]], ((0, 0), (1, 1)), step=0.1,
...                           direction="forward")
>>> [round(float(x), 3) for x in lines.points[0, :lines.lengths[0], 0]]
[0.45, 0.55, 0.65, 0.75, 0.85, 0.95]
>>> STOP_REASONS[lines.reason[0]]
'bounds'
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore.field import CompiledField, GridSample, grid_points, inside_obstacles, velocity

__all__ = [
    "STOP_REASONS",
    "FlowGrid",
    "Streamlines",
    "even_seeds",
    "flow_grid",
    "line_segments",
    "trace_streamlines",
]

Bounds = tuple[tuple[float, float], tuple[float, float]]

STOP_REASONS = ("free", "obstacle", "goal", "bounds", "stagnation", "max_steps")
"""Names of the codes in :attr:`Streamlines.reason` (``STOP_REASONS[code]``)."""
_FREE, _OBSTACLE, _GOAL, _BOUNDS, _STAGNATION, _MAX_STEPS = range(6)


@dataclass(frozen=True, eq=False)
class FlowGrid:
    """The direction field on a padded grid, ready for :func:`trace_streamlines`.

    Index coordinates: a point (x, y) in units sits at ``((x - x0) / dx, (y - y0) / dy)``;
    cell ``k = iy * ncols + ix`` spans padded nodes (ix, iy) to (ix + 1, iy + 1). Directions
    are complex numbers u_x / dx + i u_y / dy (index units per unit of length).
    """

    x0: float
    """x of padded node (0, 0), units."""
    y0: float
    dx: float
    """Cell width, units."""
    dy: float
    ncols: int
    """Padded cells per row."""
    nrows: int
    coef: tuple[NDArray[np.complex64], NDArray[np.complex64], NDArray[np.complex64],
                NDArray[np.complex64]]
    """4 x (ncells,): per cell, u = c0 + fx c1 + fy c2 + fx fy c3 (fx, fy in [0, 1))."""
    ok: NDArray[np.bool_]
    """(ncells,) True where a line may continue."""
    reason: NDArray[np.uint8]
    """(ncells,) why a line stops in the cell (index into :data:`STOP_REASONS`)."""
    cell_speed: NDArray[np.float32]
    """(ncells,) mean |v| of the cell's corners, units/s (for colouring)."""
    bounds: Bounds
    pad: int
    """Ring of padding cells around the bounds."""


def _pad_edge(a: NDArray[Any], p: int) -> NDArray[Any]:
    """``a`` (ny, nx) padded by ``p`` nodes on every side, replicating the edge."""
    ny, nx = a.shape
    out = np.empty((ny + 2 * p, nx + 2 * p), dtype=a.dtype)
    out[p:p + ny, p:p + nx] = a
    out[:p, p:p + nx] = a[:1]
    out[p + ny:, p:p + nx] = a[-1:]
    out[:, :p] = out[:, p:p + 1]
    out[:, p + nx:] = out[:, p + nx - 1:p + nx]
    return out


def flow_grid(
    field: CompiledField,
    bounds: Bounds,
    *,
    resolution: int = 200,
    sample: GridSample | None = None,
    goal_radius: float = 0.0,
    min_speed: float = 0.0,
    pad: int = 3,
) -> FlowGrid:
    """A :class:`FlowGrid` over ``bounds``: from ``sample`` (reused, no new field
    evaluation; it must cover ``bounds``) or from ``resolution`` x ``resolution`` nodes.

    ``goal_radius`` (units) is the arrival disc; cells whose corners all have a speed
    at or below ``min_speed`` (units/s) are stagnation cells, as are cells whose corner
    directions disagree; ``pad`` is the padding ring in cells (lines move at most 2 steps
    per step, so keep ``pad`` above 2 step / cell).
    """
    if sample is None:
        xs, ys, pts = grid_points(bounds, resolution, resolution, np.float32)
        vel = velocity(field, pts)
        inside = inside_obstacles(field, pts)
    else:
        xs, ys, vel, inside = sample.xs, sample.ys, sample.velocity, sample.inside
    nx, ny = len(xs), len(ys)
    dx = float(xs[1] - xs[0])
    dy = float(ys[1] - ys[0])
    w = (vel[..., 0] + 1j * vel[..., 1]).astype(np.complex64)
    spd = np.abs(w)
    with np.errstate(invalid="ignore", divide="ignore"):
        un = w / spd  # unit directions
    un[~np.isfinite(un)] = 0.0
    spd[~np.isfinite(spd)] = np.float32(np.finfo(np.float32).max)
    P = int(pad)
    # Padded nodes: (ny + 2P + 1) x (nx + 2P + 1), so cells are (ny + 2P) x (nx + 2P).
    u = _pad_edge((un.real / np.float32(dx) + 1j * (un.imag / np.float32(dy))).astype(
        np.complex64), P)
    u = np.concatenate((u, u[:, -1:]), axis=1)
    u = np.concatenate((u, u[-1:]), axis=0)
    a, b, c, d = u[:-1, :-1], u[:-1, 1:], u[1:, :-1], u[1:, 1:]
    rows, cols = a.shape
    coef = (np.ascontiguousarray(a).reshape(-1), (b - a).reshape(-1), (c - a).reshape(-1),
            (d - c - b + a).reshape(-1))

    reason = np.full((rows, cols), _BOUNDS, dtype=np.uint8)
    inner = reason[P:P + ny - 1, P:P + nx - 1]
    inner[...] = _FREE
    s00, s01, s10, s11 = spd[:-1, :-1], spd[:-1, 1:], spd[1:, :-1], spd[1:, 1:]
    slow = np.maximum(np.maximum(s00, s01), np.maximum(s10, s11)) <= min_speed
    mean = 0.25 * (un[:-1, :-1] + un[:-1, 1:] + un[1:, :-1] + un[1:, 1:])
    unresolved = (mean.real * mean.real + mean.imag * mean.imag) < 0.25
    inner[slow | unresolved] = _STAGNATION
    if field.goal is not None:
        gx, gy = field.goal
        cx = 0.5 * (xs[:-1] + xs[1:]).astype(np.float64) - gx
        cy = 0.5 * (ys[:-1] + ys[1:]).astype(np.float64) - gy
        near = (cx * cx)[None, :] + (cy * cy)[:, None] <= goal_radius**2
        gi = math.floor((gx - float(xs[0])) / dx)
        gj = math.floor((gy - float(ys[0])) / dy)
        if 0 <= gi < nx - 1 and 0 <= gj < ny - 1:
            near[gj, gi] = True
        inner[near] = _GOAL
    ins = inside.view(np.int8) if inside.dtype == np.bool_ else inside.astype(np.int8)
    corners = ins[:-1, :-1] + ins[:-1, 1:] + ins[1:, :-1] + ins[1:, 1:]
    inner[corners >= 2] = _OBSTACLE
    cs = _pad_edge(0.25 * ((s00 + s01) + (s10 + s11)), P)
    cs = np.concatenate((cs, cs[:, -1:]), axis=1)
    cs = np.concatenate((cs, cs[-1:]), axis=0)
    return FlowGrid(
        x0=float(xs[0]) - P * dx, y0=float(ys[0]) - P * dy, dx=dx, dy=dy, ncols=cols,
        nrows=rows, coef=coef, ok=(reason == _FREE).reshape(-1), reason=reason.reshape(-1),
        cell_speed=np.ascontiguousarray(cs, dtype=np.float32).reshape(-1),
        bounds=((float(xs[0]), float(ys[0])), (float(xs[-1]), float(ys[-1]))), pad=P,
    )


@dataclass(frozen=True, eq=False)
class Streamlines:
    """Traced lines. L = number of lines, S = ``max_steps``.

    Line ``i`` is ``points[i, :lengths[i]]``; entries past ``lengths[i]`` are NaN.
    """

    points: NDArray[np.float32]
    """(L, S + 1, 2) positions, units; point 0 is the seed."""
    speed: NDArray[np.float32]
    """(L, S + 1) |v| at each point (mean of its grid cell), units/s; NaN past the end."""
    lengths: NDArray[np.int64]
    """(L,) number of valid points (0 when the seed itself is in a stop cell)."""
    seed_index: NDArray[np.int64]
    """(L,) which seed each line starts from."""
    direction: NDArray[np.int8]
    """(L,) +1 downstream (along v), -1 upstream."""
    reason: NDArray[np.uint8]
    """(L,) why each line stopped: ``STOP_REASONS[reason[i]]``."""
    step: float
    """Step length, units."""

    @property
    def valid(self) -> NDArray[np.bool_]:
        """(L, S + 1) True for the points that belong to a line."""
        return np.arange(self.points.shape[1])[None, :] < self.lengths[:, None]


def _cells(grid: FlowGrid, z: NDArray[np.complex64]) -> NDArray[np.intp]:
    """Flat cell indices (...) of index-coordinate points z (...).

    Off-grid points give an arbitrary index, to be used with ``take(..., mode="clip")``:
    a line always meets the padding ring (stop cells) before it can leave the grid, and
    only where a line first stops matters.
    """
    zz = z.view(np.float32).reshape(*z.shape, 2)
    fl = np.floor(zz)
    kf = fl[..., 1] * np.float32(grid.ncols)
    kf += fl[..., 0]
    return np.maximum(kf, -1.0, out=kf).astype(np.intp)


def _all_stopped(grid: FlowGrid, block: NDArray[np.complex64], alive: NDArray[np.bool_]) -> bool:
    """Update ``alive`` (L,) with a block (B, L) of history; True once no line is alive."""
    alive &= grid.ok.take(_cells(grid, block), mode="clip").all(axis=0)
    return not alive.any()


def _run_bilinear(
    grid: FlowGrid, hist: NDArray[np.complex64], hd: NDArray[np.complex64],
    hd15: NDArray[np.complex64], hd05: NDArray[np.complex64], max_steps: int,
) -> tuple[NDArray[np.complex64], int]:
    """The AB2 loop on the bilinear direction; fills ``hist`` (S + 1, L) from row 0."""
    # One Adams-Bashforth-2 step per pass: z += h (3/2 u_n - 1/2 u_{n-1}) (Euler first).
    # Lines are not frozen when they stop: where each one stopped is read afterwards from
    # the whole history at once, which keeps the loop to a few array operations.
    c0, c1, c2, c3 = grid.coef
    ncols = np.float32(grid.ncols)
    alive = np.ones(hist.shape[1], dtype=bool)
    z = hist[0]
    u_prev: NDArray[np.complex64] | None = None
    for it in range(max_steps):
        zz = z.view(np.float32)
        fl = np.floor(zz)
        fc = (zz - fl).astype(np.complex64)
        fx = fc[0::2]
        fy = fc[1::2]
        kf = fl[1::2] * ncols
        kf += fl[0::2]
        k = kf.astype(np.intp)
        u = c3.take(k, mode="clip")
        u *= fy
        u += c1.take(k, mode="clip")
        u *= fx
        u += c0.take(k, mode="clip")
        t = c2.take(k, mode="clip")
        t *= fy
        u += t
        if u_prev is None:
            du = u * hd
        else:
            du = u * hd15
            du -= u_prev * hd05
        z = np.add(z, du, out=hist[it + 1])
        u_prev = u
        if it % 32 == 31 and _all_stopped(grid, hist[it - 31: it + 2], alive):
            return hist[: it + 2], it + 1
    return hist, max_steps


def _run_nearest(
    grid: FlowGrid, hist: NDArray[np.complex64], hd15: NDArray[np.complex64],
    hd05: NDArray[np.complex64], max_steps: int,
) -> tuple[NDArray[np.complex64], int]:
    """The AB2 loop on the nearest node of a 2x finer grid; ``hist`` as in bilinear."""
    c0, c1, c2, c3 = (c.reshape(grid.nrows, grid.ncols) for c in grid.coef)
    fine = np.empty((2 * grid.nrows, 2 * grid.ncols), dtype=np.complex64)
    fine[0::2, 0::2] = c0
    fine[0::2, 1::2] = c0 + 0.5 * c1
    fine[1::2, 0::2] = c0 + 0.5 * c2
    fine[1::2, 1::2] = fine[0::2, 1::2] + 0.5 * c2 + 0.25 * c3
    tab = fine.reshape(-1)
    ncf = np.float32(2 * grid.ncols)
    # Fine coordinates w = 2 z + (1 + i) / 2: floor(w) is the nearest fine node.
    off = np.complex64(0.5 + 0.5j)
    hist[0] = hist[0] * np.float32(2.0) + off
    a15, a05 = hd15 * np.float32(2.0), hd05 * np.float32(2.0)
    alive = np.ones(hist.shape[1], dtype=bool)
    w = hist[0]
    u_prev = np.zeros(hist.shape[1], dtype=np.complex64)  # set at step 0 (Euler start)
    done = max_steps
    for it in range(max_steps):
        fl = np.floor(w.view(np.float32))
        kf = fl[1::2] * ncf
        kf += fl[0::2]
        u = tab.take(kf.astype(np.intp), mode="clip")
        if it == 0:
            u_prev = u
        du = u * a15
        du -= u_prev * a05
        w = np.add(w, du, out=hist[it + 1])
        u_prev = u
        if it % 32 == 31:
            block = (hist[it - 31: it + 2] - off) * np.float32(0.5)
            if _all_stopped(grid, block, alive):
                done = it + 1
                break
    hist = hist[: done + 1]
    hist -= off
    hist *= np.float32(0.5)
    return hist, done


def trace_streamlines(
    field: CompiledField,
    seeds: ArrayLike,
    bounds: Bounds,
    *,
    step: float | None = None,
    max_steps: int = 200,
    direction: Literal["both", "forward", "backward"] = "both",
    grid: FlowGrid | None = None,
    sample: GridSample | None = None,
    resolution: int = 200,
    goal_radius: float = 0.0,
    min_speed: float = 0.0,
    interpolation: Literal["bilinear", "nearest"] = "bilinear",
) -> Streamlines:
    """Trace streamlines from ``seeds`` (n, 2) units through the field over ``bounds``.

    ``step`` (units, default one grid cell) is the length of each step; ``grid`` reuses a
    :func:`flow_grid` (else one is built from ``sample`` or at ``resolution``; see
    :func:`flow_grid` for ``goal_radius`` and ``min_speed``). ``direction="both"`` gives 2n
    lines (downstream then upstream), otherwise n.

    ``interpolation="bilinear"`` (default) interpolates the direction inside each cell
    (second order). ``"nearest"`` takes the direction at the nearest node of a grid twice
    as fine (the bilinear values at half-cell spacing, built once per call): about half
    the operations per step, first order (lines typically within 0.1-0.3 cell of the
    bilinear ones; exact for a uniform flow), for previews while dragging. Stop rules are
    the same.
    """
    s = np.asarray(seeds, dtype=np.float64).reshape(-1, 2)
    if grid is None:
        (bx0, by0), (bx1, by1) = bounds
        if sample is not None:
            cell = max(float(sample.xs[1] - sample.xs[0]), float(sample.ys[1] - sample.ys[0]))
        else:
            cell = max((bx1 - bx0), (by1 - by0)) / max(resolution - 1, 1)
        h0 = cell if step is None else float(step)
        pad = max(3, math.ceil(2 * h0 / cell) + 2)
        grid = flow_grid(field, bounds, resolution=resolution, sample=sample,
                         goal_radius=goal_radius, min_speed=min_speed, pad=pad)
    h = float(step) if step is not None else max(grid.dx, grid.dy)
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"step must be positive and finite, got {step}")
    if grid.pad < 2 * h / min(grid.dx, grid.dy) + 1:
        raise ValueError(f"step {h} is too long for the grid's padding of {grid.pad} cells")
    n = s.shape[0]
    dirs = {"both": (1, -1), "forward": (1,), "backward": (-1,)}[direction]
    nl = n * len(dirs)
    sign = np.repeat(np.array(dirs, dtype=np.int8), n)
    seed_index = np.tile(np.arange(n, dtype=np.int64), len(dirs))
    px = np.clip((s[seed_index, 0] - grid.x0) / grid.dx, 0.0, grid.ncols - 1)
    py = np.clip((s[seed_index, 1] - grid.y0) / grid.dy, 0.0, grid.nrows - 1)
    z = (px + 1j * py).astype(np.complex64)
    hd = (h * sign).astype(np.complex64)
    hd15 = (1.5 * h * sign).astype(np.complex64)
    hd05 = (0.5 * h * sign).astype(np.complex64)
    hist = np.empty((max_steps + 1, nl), dtype=np.complex64)
    hist[0] = z
    done: int
    if interpolation == "nearest":
        hist, done = _run_nearest(grid, hist, hd15, hd05, max_steps)
    elif interpolation == "bilinear":
        hist, done = _run_bilinear(grid, hist, hd, hd15, hd05, max_steps)
    else:
        raise ValueError(f"interpolation must be 'bilinear' or 'nearest', got {interpolation!r}")
    nt = done + 1
    ht = np.ascontiguousarray(hist.T)  # (L, T): one transpose, then contiguous passes
    kh = _cells(grid, ht)
    okh = grid.ok.take(kh, mode="clip")
    first_bad = np.argmin(okh, axis=1)
    stopped = ~okh[np.arange(nl), first_bad]
    lengths = np.where(stopped, first_bad, nt).astype(np.int64)
    kend = kh[np.arange(nl), np.minimum(lengths, done)]
    reason = np.where(stopped, grid.reason.take(kend, mode="clip"), _MAX_STEPS).astype(np.uint8)
    invalid = np.arange(nt)[None, :] >= lengths[:, None]  # (L, T)
    points = np.empty((nl, max_steps + 1, 2), dtype=np.float32)
    body = points[:, :nt]
    np.multiply(ht.view(np.float32).reshape(nl, nt, 2),
                np.array([grid.dx, grid.dy], dtype=np.float32), out=body)
    body += np.array([grid.x0, grid.y0], dtype=np.float32)
    body[invalid] = np.nan
    points[:, nt:] = np.nan
    speed = np.empty((nl, max_steps + 1), dtype=np.float32)
    spd = grid.cell_speed.take(kh, mode="clip")
    spd[invalid] = np.nan
    speed[:, :nt] = spd
    speed[:, nt:] = np.nan
    return Streamlines(points=points, speed=speed, lengths=lengths, seed_index=seed_index,
                       direction=sign, reason=reason, step=h)


def even_seeds(
    bounds: Bounds, n: int, *, field: CompiledField | None = None, margin: float = 0.0
) -> NDArray[np.float64]:
    """Up to ``n`` seeds (n, 2) spread evenly over the bounds (a Halton sequence, bases 2
    and 3: deterministic, no clumps). With ``field``, seeds inside an obstacle body grown
    by ``margin`` units are dropped, so fewer than ``n`` may come back.

    >>> even_seeds(((0, 0), (1, 1)), 3).round(4).tolist()
    [[0.5, 0.3333], [0.25, 0.6667], [0.75, 0.1111]]
    """
    i = np.arange(1, n + 1)
    (x0, y0), (x1, y1) = bounds
    pts = np.stack((x0 + (x1 - x0) * _radical_inverse(i, 2),
                    y0 + (y1 - y0) * _radical_inverse(i, 3)), axis=-1)
    if field is not None and field.n_obstacles:
        pts = pts[~inside_obstacles(field, pts, margin)]
    return pts


def _radical_inverse(i: NDArray[np.int64], base: int) -> NDArray[np.float64]:
    """Van der Corput radical inverse of the integers ``i`` in ``base``."""
    out = np.zeros(i.shape)
    f = 1.0 / base
    rest = i.copy()
    while np.any(rest > 0):  # one pass per digit (log_base n passes), vectorised over i
        out += f * (rest % base)
        rest //= base
        f /= base
    return out


def line_segments(
    lines: Streamlines, z: float | None = 0.0
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """All consecutive point pairs of all lines, for viser's ``add_line_segments``.

    Returns ``(segments, speeds)``: segments (M, 2, 3) float32 with the given ``z`` (or
    (M, 2, 2) when ``z`` is None), units; speeds (M, 2) float32, |v| at both ends, units/s.
    M = sum(max(lengths - 1, 0)).
    """
    t = lines.speed.shape[1]
    pair = np.arange(t - 1)[None, :] < (lines.lengths[:, None] - 1)  # (L, S)
    idx = np.flatnonzero(pair)
    a = idx + idx // (t - 1)  # flat index of a segment's first point in (L, S + 1)
    pts = lines.points.reshape(-1, 2)
    spd = lines.speed.reshape(-1)
    dim = 2 if z is None else 3
    seg = np.empty((idx.shape[0], 2, dim), dtype=np.float32)
    seg[:, 0, :2] = pts.take(a, axis=0)
    seg[:, 1, :2] = pts.take(a + 1, axis=0)
    if z is not None:
        seg[:, :, 2] = z
    sp = np.empty((idx.shape[0], 2), dtype=np.float32)
    sp[:, 0] = spd.take(a)
    sp[:, 1] = spd.take(a + 1)
    return seg, sp
