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

Cost: 15 numpy calls per step on buffers of one entry per line, allocated once, whatever
the number of obstacles (200 seeds, both directions, 200 steps: 3-5 ms), plus one pass
over the grid to build the :class:`FlowGrid` (reuse it when only the seeds change).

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

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore.field import CompiledField, GridSample, grid_points, inside_obstacles, velocity
from qhcore.types import Bounds

__all__ = [
    "STOP_REASONS",
    "FlowGrid",
    "Streamlines",
    "even_seeds",
    "flow_grid",
    "line_segments",
    "trace_streamlines",
]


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
    coef: NDArray[np.complex64]
    """(ncells, 4): per cell, u = c0 + fx c1 + fy c2 + fx fy c3 (fx, fy in [0, 1))."""
    ok: NDArray[np.bool_]
    """(ncells,) True where a line may continue."""
    reason: NDArray[np.uint8]
    """(ncells,) why a line stops in the cell (index into :data:`STOP_REASONS`)."""
    cell_speed: NDArray[np.float32]
    """(ncells,) mean |v| of the cell's corners, units/s (for colouring)."""
    bounds: Bounds
    pad: int
    """Ring of padding cells around the bounds."""


def _pad_edge(a: NDArray[Any], lo: int, hi: int) -> NDArray[Any]:
    """``a`` (ny, nx) padded by ``lo`` nodes before and ``hi`` after on both axes, edges
    replicated."""
    ny, nx = a.shape
    out = np.empty((ny + lo + hi, nx + lo + hi), dtype=a.dtype)
    out[lo:lo + ny, lo:lo + nx] = a
    out[:lo, lo:lo + nx] = a[:1]
    out[lo + ny:, lo:lo + nx] = a[-1:]
    out[:, :lo] = out[:, lo:lo + 1]
    out[:, lo + nx:] = out[:, lo + nx - 1:lo + nx]
    return out


def _as_complex(vel: NDArray[Any]) -> NDArray[np.complex64]:
    """(ny, nx, 2) velocities as (ny, nx) complex64 v_x + i v_y (a view when possible)."""
    v = np.ascontiguousarray(vel, dtype=np.float32)
    return v.view(np.complex64)[..., 0]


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
        w = _as_complex(velocity(field, pts))
        inside = inside_obstacles(field, pts)
        spd = np.abs(w)
    else:
        xs, ys, inside = sample.xs, sample.ys, sample.inside
        w = _as_complex(sample.velocity)
        spd = np.asarray(sample.speed, dtype=np.float32)
    nx, ny = len(xs), len(ys)
    dx = float(xs[1] - xs[0])
    dy = float(ys[1] - ys[0])
    # Unit directions; where |v| is 0 (or NaN) there is no direction: 0 (1 / inf is 0).
    inv = np.zeros(spd.shape, dtype=np.float32)
    np.divide(np.float32(1.0), spd, out=inv, where=spd > 0)
    un = w * inv
    P = int(pad)
    # Padded nodes: (ny + 2P + 1) x (nx + 2P + 1), so cells are (ny + 2P) x (nx + 2P).
    if dx == dy:
        un *= np.float32(1.0 / dx)  # index units; |un| = 1 / dx
        u = _pad_edge(un, P, P + 1)
        unit_sum_min = 2.0 / dx
    else:
        u = un.copy()
        u.real *= np.float32(1.0 / dx)
        u.imag *= np.float32(1.0 / dy)
        u = _pad_edge(u, P, P + 1)
        unit_sum_min = 2.0
    rows, cols = u.shape[0] - 1, u.shape[1] - 1
    coef = np.empty((rows, cols, 4), dtype=np.complex64)
    a, b, c, d = u[:-1, :-1], u[:-1, 1:], u[1:, :-1], u[1:, 1:]
    coef[..., 0] = a
    np.subtract(b, a, out=coef[..., 1])
    np.subtract(c, a, out=coef[..., 2])
    np.subtract(d, c, out=coef[..., 3])
    coef[..., 3] -= coef[..., 1]  # d - c - b + a

    reason = np.full((rows, cols), _BOUNDS, dtype=np.uint8)
    inner = reason[P:P + ny - 1, P:P + nx - 1]
    inner[...] = _FREE
    s00, s01, s10, s11 = spd[:-1, :-1], spd[:-1, 1:], spd[1:, :-1], spd[1:, 1:]
    if not spd.min() > min_speed:
        slow = np.maximum(np.maximum(s00, s01), np.maximum(s10, s11)) <= min_speed
        inner[slow] = _STAGNATION
    # |mean of the four unit vectors| < 0.5, i.e. |their sum| < 2.
    total = un[:-1, :-1] + un[:-1, 1:]
    total += un[1:, :-1]
    total += un[1:, 1:]
    np.copyto(inner, np.uint8(_STAGNATION), where=np.abs(total) < unit_sum_min)
    if field.goal is not None:
        gx, gy = field.goal
        x_lo, y_lo = float(xs[0]), float(ys[0])
        # Cells near the goal only: a window round its disc.
        i0 = max(0, math.floor((gx - goal_radius - x_lo) / dx) - 1)
        i1 = min(nx - 1, math.ceil((gx + goal_radius - x_lo) / dx) + 1)
        j0 = max(0, math.floor((gy - goal_radius - y_lo) / dy) - 1)
        j1 = min(ny - 1, math.ceil((gy + goal_radius - y_lo) / dy) + 1)
        if i0 < i1 and j0 < j1:
            cx = 0.5 * (xs[i0:i1] + xs[i0 + 1:i1 + 1]).astype(np.float64) - gx
            cy = 0.5 * (ys[j0:j1] + ys[j0 + 1:j1 + 1]).astype(np.float64) - gy
            near = (cx * cx)[None, :] + (cy * cy)[:, None] <= goal_radius**2
            inner[j0:j1, i0:i1][near] = _GOAL
        gi = math.floor((gx - x_lo) / dx)
        gj = math.floor((gy - y_lo) / dy)
        if 0 <= gi < nx - 1 and 0 <= gj < ny - 1:
            inner[gj, gi] = _GOAL
    ins = inside.view(np.int8) if inside.dtype == np.bool_ else inside.astype(np.int8)
    corners = ins[:-1, :-1] + ins[:-1, 1:]
    corners += ins[1:, :-1]
    corners += ins[1:, 1:]
    np.copyto(inner, np.uint8(_OBSTACLE), where=corners >= 2)
    mean_speed = s00 + s01
    mean_speed += s10
    mean_speed += s11
    mean_speed *= np.float32(0.25)
    cs = _pad_edge(mean_speed, P, P + 1)
    return FlowGrid(
        x0=float(xs[0]) - P * dx, y0=float(ys[0]) - P * dy, dx=dx, dy=dy, ncols=cols,
        nrows=rows, coef=coef.reshape(-1, 4), ok=(reason == _FREE).reshape(-1),
        reason=reason.reshape(-1), cell_speed=cs.reshape(-1),
        bounds=((float(xs[0]), float(ys[0])), (float(xs[-1]), float(ys[-1]))), pad=P,
    )


@dataclass(frozen=True, eq=False)
class Streamlines:
    """Traced lines. L = number of lines, S = ``max_steps``.

    Line ``i`` is ``points[i, :lengths[i]]``; entries past ``lengths[i]`` are NaN.
    ``points`` and ``speed`` are built on first use from the compact history the tracer
    keeps (:func:`line_segments` reads that history directly).
    """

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
    max_steps: int
    z_index: NDArray[np.complex64] = dataclasses.field(repr=False)
    """(T, L) positions in the grid's index coordinates, T <= S + 1 (steps actually run)."""
    cells: NDArray[np.intp] = dataclasses.field(repr=False)
    """(T, L) flat grid cell of each position (may be out of range past a line's end)."""
    grid: FlowGrid = dataclasses.field(repr=False)

    @property
    def valid(self) -> NDArray[np.bool_]:
        """(L, S + 1) True for the points that belong to a line."""
        return np.arange(self.max_steps + 1)[None, :] < self.lengths[:, None]

    @cached_property
    def points(self) -> NDArray[np.float32]:
        """(L, S + 1, 2) positions, units; point 0 is the seed; NaN past each line's end."""
        nt, nl = self.z_index.shape
        out = np.full((nl, self.max_steps + 1, 2), np.nan, dtype=np.float32)
        zt = np.ascontiguousarray(self.z_index.T).view(np.float32).reshape(nl, nt, 2)
        body = out[:, :nt]
        np.multiply(zt, np.array([self.grid.dx, self.grid.dy], dtype=np.float32), out=body)
        body += np.array([self.grid.x0, self.grid.y0], dtype=np.float32)
        body[~self.valid[:, :nt]] = np.nan
        return out

    @cached_property
    def speed(self) -> NDArray[np.float32]:
        """(L, S + 1) |v| at each point (mean of its grid cell), units/s; NaN past the end."""
        nt, nl = self.z_index.shape
        out = np.full((nl, self.max_steps + 1), np.nan, dtype=np.float32)
        spd = self.grid.cell_speed.take(self.cells.T, mode="clip")
        spd[~self.valid[:, :nt]] = np.nan
        out[:, :nt] = spd
        return out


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


def _run_bilinear(
    grid: FlowGrid, hist: NDArray[np.complex64], khist: NDArray[np.intp],
    h15: NDArray[np.complex64], max_steps: int,
) -> int:
    """The AB2 loop on the bilinear direction: fills ``hist`` (S + 1, L) from row 0 and
    ``khist`` with the cell of each row but the last; returns the steps run."""
    # One Adams-Bashforth-2 step per pass, v = 1.5 h u: z' = z + v - v_prev / 3 (at the
    # first step v_prev = v: Euler). Lines are not frozen when they stop: where each one
    # stopped is read afterwards from the cells, which keeps the loop to 15 array
    # operations, on buffers allocated once (every view below is made outside the loop).
    nl = hist.shape[1]
    take = grid.coef.take
    floor, mul, add, sub = np.floor, np.multiply, np.add, np.subtract
    hist_f = hist.view(np.float32)  # (S + 1, 2 L): x, y interleaved
    fl = np.empty(2 * nl, dtype=np.float32)
    fl_z = fl.view(np.complex64)
    kz = np.empty(nl, dtype=np.complex64)
    kz_re = kz.real
    frac = np.zeros(2 * nl, dtype=np.complex64)
    frac_re = frac.real
    fx, fy = frac[0::2], frac[1::2]
    # Constants as arrays: a ufunc converts a scalar operand anew on every call.
    to_cell = np.full(nl, 1.0 - 1j * grid.ncols, dtype=np.complex64)  # Re(z (1 - i n)) = x + n y
    third = np.full(nl, 1.0 / 3.0, dtype=np.complex64)
    u = np.empty(nl, dtype=np.complex64)
    t = np.empty(nl, dtype=np.complex64)
    v = np.empty(nl, dtype=np.complex64)
    v_prev = np.empty(nl, dtype=np.complex64)
    alive = np.ones(nl, dtype=bool)
    ok = grid.ok
    for it in range(max_steps):
        z = hist[it]
        zz = hist_f[it]
        floor(zz, fl)
        k = khist[it]
        mul(fl_z, to_cell, kz)
        k[...] = kz_re
        sub(zz, fl, frac_re)
        c = take(k, 0, None, "clip")
        mul(c[:, 3], fy, u)
        add(u, c[:, 1], u)
        mul(u, fx, u)
        add(u, c[:, 0], u)
        mul(c[:, 2], fy, t)
        add(u, t, u)
        mul(u, h15, v)
        z_next = add(z, v, hist[it + 1])
        mul(v_prev if it else v, third, t)
        sub(z_next, t, z_next)
        v, v_prev = v_prev, v
        if it % 32 == 31:
            alive &= ok.take(khist[it - 31: it + 1], mode="clip").all(axis=0)
            if not alive.any():
                return it + 1
    return max_steps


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
) -> Streamlines:
    """Trace streamlines from ``seeds`` (n, 2) units through the field over ``bounds``.

    ``step`` (units, default one grid cell) is the length of each step; ``grid`` reuses a
    :func:`flow_grid` (else one is built from ``sample`` or at ``resolution``; see
    :func:`flow_grid` for ``goal_radius`` and ``min_speed``). ``direction="both"`` gives 2n
    lines (downstream then upstream), otherwise n.
    """
    s = np.asarray(seeds, dtype=np.float64).reshape(-1, 2)
    if grid is None:
        (bx0, by0), (bx1, by1) = bounds
        if sample is not None:
            cells = (float(sample.xs[1] - sample.xs[0]), float(sample.ys[1] - sample.ys[0]))
        else:
            cells = ((bx1 - bx0) / max(resolution - 1, 1), (by1 - by0) / max(resolution - 1, 1))
        if not min(cells) > 0:
            raise ValueError(f"the grid's spacing {cells} is not positive")
        h0 = max(cells) if step is None else float(step)
        # the padding must hold two steps along the finer axis (the check below)
        pad = max(3, math.ceil(2 * h0 / min(cells)) + 2)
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
    hist = np.empty((max_steps + 1, nl), dtype=np.complex64)
    hist[0] = px + 1j * py
    khist = np.empty((max_steps + 1, nl), dtype=np.intp)
    h15 = (1.5 * h * sign).astype(np.complex64)
    done = _run_bilinear(grid, hist, khist, h15, max_steps)
    nt = done + 1
    khist[done] = _cells(grid, hist[done])
    zh, kh = hist[:nt], khist[:nt]
    okh = grid.ok.take(kh, mode="clip")  # (T, L)
    first_bad = np.argmin(okh, axis=0)
    cols = np.arange(nl)
    stopped = ~okh[first_bad, cols]
    lengths = np.where(stopped, first_bad, nt).astype(np.int64)
    kend = kh[np.minimum(lengths, done), cols]
    reason = np.where(stopped, grid.reason.take(kend, mode="clip"), _MAX_STEPS).astype(np.uint8)
    return Streamlines(lengths=lengths, seed_index=seed_index, direction=sign, reason=reason,
                       step=h, max_steps=max_steps, z_index=zh, cells=kh, grid=grid)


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
    M = sum(max(lengths - 1, 0)); line 0's segments come first, in order, then line 1's.
    """
    nl = lines.z_index.shape[1]
    g = lines.grid
    # Flat (T, L) history index of every segment's first point, line-major: segment j of
    # a line whose segments start at ``start`` in the output begins at step j - start.
    # Its second point is the same index one row on (the history shifted by a row).
    n_seg = np.maximum(lines.lengths - 1, 0)
    m = int(n_seg.sum())
    start = np.cumsum(n_seg) - n_seg
    first = np.arange(m, dtype=np.intp)
    first *= nl
    first += np.repeat(np.arange(nl, dtype=np.intp) - start * nl, n_seg)
    zf = lines.z_index.reshape(-1)
    kf = lines.cells.reshape(-1)
    dim = 2 if z is None else 3
    seg = np.empty((m, 2, dim), dtype=np.float32)
    sp = np.empty((m, 2), dtype=np.float32)
    zi = np.empty(m, dtype=np.complex64)
    ki = np.empty(m, dtype=np.intp)
    for end in (0, 1):
        np.take(zf[end * nl:], first, out=zi)  # end 1: the same index one history row on
        # One 1-D pass per coordinate, straight into the output (an (M, 2) pass would
        # loop over pairs).
        for axis, part, scale, origin in ((0, zi.real, g.dx, g.x0), (1, zi.imag, g.dy, g.y0)):
            out = seg[:, end, axis]
            np.multiply(part, np.float32(scale), out=out)
            out += np.float32(origin)
        np.take(kf[end * nl:], first, out=ki)
        np.take(g.cell_speed, ki, mode="clip", out=sp[:, end])
    if z is not None:
        seg[:, :, 2] = z
    return seg, sp
