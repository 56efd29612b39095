"""Critical (stagnation) points of the field: find, refine and classify them.

A critical point is a point p* with v(p*) = 0 that is not a singular point (an obstacle
centre or a harmonic goal). :func:`find_critical_points` seeds Newton's method

* on a grid over the bounds: every cell whose corner velocities change sign in both
  components, and every grid node where |v| is a local minimum;
* near every singular point (a small ring) and around the midpoint of every close pair of
  singular points: the paper's k_t = 1 saddle sits 0.0025 from the axis between two
  obstacles 0.2 apart, far below any display grid's spacing;

then refines all seeds at once with damped Newton on the analytic Jacobian, keeps the
ones whose |v| falls below ``tol`` times the local field scale, drops points at a singular
point or outside the bounds, merges duplicates and classifies each point from the
eigenvalues of the Jacobian J = dv/dp.

Points inside an obstacle *body* are real stagnation points of the field (the field does
not know the bodies) and are reported, with ``inside_obstacle=True``; the sandbox greys
them out. Pass ``include_inside=False`` to drop them. The paper's k_t = 0 saddle
(0, -0.004988) lies between two bodies, outside both when their radius is below 0.095.

The harmonic part (sources, vortices, uniform flow, harmonic goal) is holomorphic in
z = x + i y: with w(z) = v_x - i v_y = conj(U) + sum_i (q_i - i k_t c_i) / (z - o_i),
J = [[Re w', -Im w'], [-Im w', -Re w']] is symmetric and traceless, so every critical point
of a purely harmonic field is a saddle (the paper's point). The quasi-harmonic goal adds
-k_g k I at the goal: a stable node.

>>> from qhcore.scene import parse_scene
>>> from qhcore.field import compile_field
>>> scene = parse_scene({"name": "fig1", "bounds": [[-1, -1], [1, 1.5]],
...     "goal": {"position": [0, 1], "model": "harmonic"},
...     "obstacles": [{"position": [-0.1, 0], "radius": 0.02},
...                   {"position": [0.1, 0], "radius": 0.02}]})
>>> [cp.kind for cp in find_critical_points(compile_field(scene), scene.bounds)]
['saddle']
>>> round(float(find_critical_points(compile_field(scene), scene.bounds)[0].position[1]), 9)
-0.004987562
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from qhcore.field import (
    CompiledField,
    GridSample,
    grid_points,
    inside_obstacles,
    jacobian,
    sample_grid,
    singular_points,
    velocity,
)

__all__ = [
    "KINDS",
    "CriticalPoint",
    "classify",
    "classify_many",
    "critical_points_to_json",
    "find_critical_points",
    "inspect_grid",
]

KINDS = (
    "saddle",
    "stable node",
    "unstable node",
    "stable focus",
    "unstable focus",
    "center",
    "degenerate",
)
"""Every value :attr:`CriticalPoint.kind` can take."""

Bounds = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True, eq=False)
class CriticalPoint:
    """One stagnation point of the field."""

    position: NDArray[np.float64]
    """(2,) position, units."""
    kind: str
    """One of :data:`KINDS`."""
    eigenvalues: NDArray[np.complex128]
    """(2,) eigenvalues of J = dv/dp, 1/s: real ascending, or a conjugate pair (+imag first)."""
    jacobian: NDArray[np.float64]
    """(2, 2) J[i, j] = d v_i / d p_j at the point, 1/s."""
    residual: float
    """|v| at the point after refinement, units/s."""
    inside_obstacle: bool = False
    """True when the point lies inside an obstacle body."""

    def eigenvalues_json(self) -> list[float] | list[list[float]]:
        """JSON-safe eigenvalues: ``[l1, l2]`` floats when real, else ``[[re, im], [re, -im]]``."""
        if np.all(self.eigenvalues.imag == 0.0):
            return [float(e) for e in self.eigenvalues.real]
        return [[float(e.real), float(e.imag)] for e in self.eigenvalues]

    def to_dict(self) -> dict[str, Any]:
        """The contract's ``{"position", "kind", "eigenvalues"}`` plus extra keys."""
        return {
            "position": [float(self.position[0]), float(self.position[1])],
            "kind": self.kind,
            "eigenvalues": self.eigenvalues_json(),
            "residual_speed": float(self.residual),
            "inside_obstacle": bool(self.inside_obstacle),
        }


def critical_points_to_json(points: list[CriticalPoint]) -> dict[str, Any]:
    """``{"critical_points": [...]}`` as printed by ``qh-sandbox analyze --json``."""
    return {"critical_points": [cp.to_dict() for cp in points]}


# --------------------------------------------------------------------------- evaluation


@dataclass(frozen=True, eq=False)
class _Holo:
    """The holomorphic terms as complex arrays: w(z) = w0 + sum_m a_m / (z - z_m)."""

    z: NDArray[np.complex128]  # (M,) centres (obstacles, then a harmonic goal)
    a: NDArray[np.complex128]  # (M,) q_i - i k_t c_i, or -k_g for a harmonic goal
    w0: complex  # conj(U)
    abs_a: NDArray[np.float64]  # (M,) |a_m|


def _holo(field: CompiledField) -> _Holo:
    z = field.centres[:, 0] + 1j * field.centres[:, 1]
    a = field.q - 1j * field.k_t * field.circulation
    if field.goal is not None and field.goal_model == "harmonic":
        z = np.append(z, field.goal[0] + 1j * field.goal[1])
        a = np.append(a, -field.k_g + 0j)
    a = a.astype(np.complex128)
    return _Holo(z=z.astype(np.complex128), a=a, w0=complex(field.uniform[0], -field.uniform[1]),
                 abs_a=np.abs(a))


def _newton(
    field: CompiledField, holo: _Holo, z: NDArray[np.complex128]
) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.float64],
           NDArray[np.float64]]:
    """Velocity, Newton step, scale and nearest singular distance at z = x + i y (S,).

    Returns ``(v, delta, scale, near)``: v = v_x + i v_y (S,); delta = -J^{-1} v (S,), zero
    where J is singular; ``scale`` (S,) is |U| + sum_m |a_m| / |p - z_m| + the goal's speed
    scale (the size of the terms that cancel at a stagnation point: convergence is
    relative to it); ``near`` (S,) is the distance to the nearest singular point.

    J acts on a displacement as J dz = alpha dz + beta conj(dz) (alpha real): the
    holomorphic part gives beta = conj(w'), the quasi-harmonic goal's
    -k_g (h I + 2 h' e e^T) gives alpha = -k_g (h + h' r^2) and adds -k_g h' e^2 to beta
    (e = p - goal, h' = dh / d(r^2)). Then det J = alpha^2 - |beta|^2 and
    delta = (alpha v - beta conj(v)) / (|beta|^2 - alpha^2).
    """
    n = z.shape[0]
    alpha: NDArray[np.float64] | float = 0.0
    if holo.z.size:
        d = z[:, None] - holo.z
        ad = np.abs(d)
        if ad.min() < field.core_radius:
            tiny = ad < field.core_radius
            d[tiny] = field.core_radius
            ad[tiny] = field.core_radius
        idx = ad.argmin(axis=1)
        rows = np.arange(n)
        near = ad[rows, idx]
        nearest: NDArray[np.complex128] | None = d[rows, idx]
        inv = 1.0 / d
        t = holo.a * inv
        w = t.sum(axis=1)
        w += holo.w0
        t *= inv
        beta = -np.conj(t.sum(axis=1))  # conj(w'), w' = -sum a / (z - z_m)^2
        np.divide(holo.abs_a, ad, out=ad)
        scale = ad.sum(axis=1)
        scale += abs(holo.w0)
    else:
        nearest = None
        w = np.full(n, holo.w0, dtype=np.complex128)
        beta = np.zeros(n, dtype=np.complex128)
        near = np.full(n, np.inf)
        scale = np.full(n, abs(holo.w0))
    v = np.conj(w)
    if field.goal is not None and field.goal_model != "harmonic":
        e = z - complex(field.goal[0], field.goal[1])
        r2 = e.real * e.real
        r2 += e.imag * e.imag
        k, kg = field.k, field.k_g
        s = k * r2
        em1 = np.expm1(-s)
        small = s < 1e-3
        if small.any():
            r2s = np.where(small, 1.0, r2)
            h = np.where(small, k * (1 - s / 2 + s * s / 6), -em1 / r2s)
            hr = np.where(small, k * k * (-1 + 2 * s / 3 - s * s / 4),
                          (2 * k * (em1 + 1) + 2 * em1 / r2s) / r2s)
        else:
            h = -em1 / r2
            hr = em1 / r2
            hr += k * (em1 + 1)
            hr *= 2.0 / r2
        h *= kg  # k_g h
        v -= h * e
        scale += h * np.sqrt(r2)
        scale += kg * math.sqrt(k)
        hr *= -0.5 * kg  # -k_g h'
        alpha = hr * r2
        alpha -= h
        beta += hr * e * e
    if nearest is None:
        det = np.abs(beta)
        det *= det
        det -= alpha * alpha  # |beta|^2 - alpha^2 = -det J
        delta = alpha * v
        delta -= beta * np.conj(v)
    else:
        # Newton on G = conj(p - z_n) v, z_n the nearest singular point: G has the same
        # zeros but no pole at z_n, so seeds near a body converge quadratically instead of
        # creeping up on it. dG = a dz + b conj(dz) with a = conj(p - z_n) alpha and
        # b = v + conj(p - z_n) beta; delta = (conj(a) G - b conj(G)) / (|b|^2 - |a|^2).
        cn = np.conj(nearest)
        g = cn * v
        a = cn * alpha
        b = cn * beta
        b += v
        det = np.abs(b)
        det *= det
        det -= np.abs(a) ** 2
        delta = np.conj(a) * g
        delta -= b * np.conj(g)
    ok = np.abs(det) > 1e-300
    if not ok.all():
        det = np.where(ok, det, np.inf)
    delta /= det
    return v, delta, scale, near


# --------------------------------------------------------------------------- seeding


def _sign_change_seeds(xs: NDArray[Any], ys: NDArray[Any], v: NDArray[Any]) -> NDArray[np.float64]:
    """Centres of the cells where both velocity components change sign."""
    vx, vy = v[..., 0], v[..., 1]

    def same_sign(pos: NDArray[np.bool_]) -> NDArray[np.bool_]:
        out = pos[:-1, :-1] & pos[:-1, 1:]
        out &= pos[1:, :-1]
        out &= pos[1:, 1:]
        return out

    # A corner at exactly 0 counts as a change (it is neither > 0 nor < 0).
    steady = same_sign(vx > 0) | same_sign(vx < 0) | same_sign(vy > 0) | same_sign(vy < 0)
    iy, ix = np.nonzero(~steady)
    xs64, ys64 = xs.astype(np.float64), ys.astype(np.float64)
    return np.stack((0.5 * (xs64[ix] + xs64[ix + 1]), 0.5 * (ys64[iy] + ys64[iy + 1])), axis=-1)


def _local_min_seeds(xs: NDArray[Any], ys: NDArray[Any], v: NDArray[Any]) -> NDArray[np.float64]:
    """Interior nodes where |v| is a strict minimum over their 8 neighbours (two roots in
    one cell, or a near miss, show no sign change)."""
    sp2 = v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]
    lowest_neighbour = ndimage.minimum_filter(sp2, footprint=_RING, mode="nearest")
    is_min = sp2 < lowest_neighbour
    is_min[[0, -1], :] = False
    is_min[:, [0, -1]] = False
    jy, jx = np.nonzero(is_min)
    return np.stack((xs[jx].astype(np.float64), ys[jy].astype(np.float64)), axis=-1)


_RING = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], dtype=bool)
"""The 8 neighbours of a node."""
_RING3 = np.exp(2j * np.pi * np.arange(3) / 3)
"""Three seeds round a singular point (unit offsets)."""
_PAIR_PATTERN = np.array([0, 0.05j, -0.05j, 0.25j, -0.25j, 0.25, -0.25])
"""Seeds round the midpoint of a close pair, in units of the pair's axis (i: across it)."""


def _thin(n: int, step: int) -> NDArray[np.intp]:
    """Every ``step``-th index of ``range(n)``, always with the last one."""
    idx = np.arange(0, n, step)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def _singular_seeds(field: CompiledField, cell: float) -> NDArray[np.float64]:
    """Rings around singular points and patterns around the midpoints of close pairs."""
    sing = singular_points(field)
    out = []
    if field.goal is not None:
        out.append(np.asarray(field.goal, dtype=np.float64)[None])
    m = sing.shape[0]
    if m == 0:
        return np.concatenate(out) if out else np.zeros((0, 2))
    zs = sing[:, 0] + 1j * sing[:, 1]
    dist = np.abs(zs[:, None] - zs[None, :])
    np.fill_diagonal(dist, np.inf)
    nn = dist.min(axis=1)
    rad = 0.35 * np.minimum(cell, np.where(np.isfinite(nn), nn, cell))
    ring = (zs[:, None] + rad[:, None] * _RING3[None, :]).reshape(-1)
    out.append(np.stack((ring.real, ring.imag), axis=-1))
    if m > 1:
        # Each point's 3 nearest neighbours give a pair; close pairs get a finer pattern.
        k = min(3, m - 1)
        nbr = np.argpartition(dist, k - 1, axis=1)[:, :k] if k < m - 1 else np.argsort(
            dist, axis=1)[:, :k]
        i = np.repeat(np.arange(m), k)
        j = nbr.reshape(-1)
        key = np.unique(np.minimum(i, j) * m + np.maximum(i, j))
        pa, pb = key // m, key % m
        mid = 0.5 * (zs[pa] + zs[pb])
        axis = zs[pb] - zs[pa]
        close = dist[pa, pb] < 3 * cell
        # Along the pair's axis and across it (i axis), round the midpoint.
        pts = (mid[close, None] + axis[close, None] * _PAIR_PATTERN[None, :]).reshape(-1)
        far = mid[~close]
        out.append(np.stack((pts.real, pts.imag), axis=-1))
        out.append(np.stack((far.real, far.imag), axis=-1))
    return np.concatenate(out, axis=0)


# --------------------------------------------------------------------------- public

_STALL_START = 4
"""From this iteration on, a seed whose residual has not fallen by ..."""
_STALL_RATIO = 0.5
"""... this factor over two iterations is dropped (it is not near a root)."""



def classify_many(
    jac: ArrayLike, rtol: float = 1e-6
) -> tuple[list[str], NDArray[np.complex128]]:
    """Kinds and eigenvalues (K, 2) of Jacobians (K, 2, 2), from trace and determinant.

    With n = |J| (Frobenius): |det| <= rtol n^2 is "degenerate"; det < 0 a "saddle";
    |tr| <= rtol n a "center"; otherwise a node when tr^2 - 4 det >= -rtol n^2 (real or
    repeated eigenvalues, returned real and ascending) and a focus when not (a conjugate
    pair, positive imaginary part first); stable when tr < 0.
    """
    j = np.asarray(jac, dtype=np.float64).reshape(-1, 2, 2)
    tr = j[:, 0, 0] + j[:, 1, 1]
    det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
    n2 = (j * j).sum(axis=(1, 2))
    disc = tr * tr - 4.0 * det
    real = disc >= -rtol * n2
    root = np.sqrt(np.abs(disc))
    eig = np.empty((j.shape[0], 2), dtype=np.complex128)
    eig[:, 0] = np.where(real, 0.5 * (tr - root), 0.5 * tr + 0.5j * root)
    eig[:, 1] = np.where(real, 0.5 * (tr + root), 0.5 * tr - 0.5j * root)
    # Codes into KINDS, later rules overriding earlier ones.
    code = np.where(real, np.where(tr < 0, 1, 2), np.where(tr < 0, 3, 4))
    code = np.where(np.abs(tr) <= rtol * np.sqrt(n2), 5, code)
    code = np.where(det < 0, 0, code)
    code = np.where((n2 == 0) | (np.abs(det) <= rtol * n2), 6, code)
    return [KINDS[c] for c in code.tolist()], eig


def classify(jac: ArrayLike, rtol: float = 1e-6) -> tuple[str, NDArray[np.complex128]]:
    """Kind and eigenvalues (2,) of one (2, 2) Jacobian (see :func:`classify_many`).

    >>> classify([[-1.0, 0.0], [0.0, -1.0]])[0], classify([[1.0, 0.0], [0.0, -1.0]])[0]
    ('stable node', 'saddle')
    >>> classify([[0.1, -1.0], [1.0, 0.1]])[0], classify([[0.0, -1.0], [1.0, 0.0]])[0]
    ('unstable focus', 'center')
    >>> classify([[0.0, 1.0], [0.0, 0.0]])[0]
    'degenerate'
    """
    kinds, eig = classify_many(np.asarray(jac, dtype=np.float64)[None], rtol)
    return kinds[0], eig[0]


def find_critical_points(
    field: CompiledField,
    bounds: Bounds,
    *,
    grid: int = 48,
    tol: float = 1e-10,
    max_iter: int = 40,
    sample: GridSample | None = None,
    include_inside: bool = True,
    rtol_kind: float = 1e-6,
) -> list[CriticalPoint]:
    """Every stagnation point inside ``bounds`` ``((xmin, ymin), (xmax, ymax))``, sorted by (y, x).

    ``grid`` is the seeding grid per side (ignored when ``sample``, a :class:`GridSample`
    already computed over the same bounds, is given: its velocities seed instead). A point
    counts when |v| <= ``tol`` * (local field scale); points within 1e-7 * extent of a
    singular point are never reported. ``rtol_kind`` is the relative tolerance of
    :func:`classify_many`. A field that is zero everywhere has no isolated critical points
    and gives ``[]``.
    """
    if (field.goal is None and field.uniform == (0.0, 0.0)
            and not np.any(np.abs(field.q) + np.abs(field.k_t * field.circulation))):
        return []  # v = 0 everywhere: no isolated critical points
    (x0, y0), (x1, y1) = ((float(bounds[0][0]), float(bounds[0][1])),
                          (float(bounds[1][0]), float(bounds[1][1])))
    extent = max(x1 - x0, y1 - y0)
    if sample is None:
        xs, ys, pts = grid_points(((x0, y0), (x1, y1)), grid, grid, np.float64)
        vgrid = velocity(field, pts)
    else:
        # Seed from the display grid, thinned to about ``grid`` nodes per side (seeding
        # from every display cell saves a Newton pass but costs more than one).
        st = max(1, min(len(sample.xs), len(sample.ys)) // grid)
        ix, iy = _thin(len(sample.xs), st), _thin(len(sample.ys), st)
        xs, ys, vgrid = sample.xs[ix], sample.ys[iy], sample.velocity[np.ix_(iy, ix)]
    changes = _sign_change_seeds(xs, ys, vgrid)
    cell = max((x1 - x0) / max(len(xs) - 1, 1), (y1 - y0) / max(len(ys) - 1, 1))
    seeds = np.concatenate((changes, _local_min_seeds(xs, ys, vgrid),
                            _singular_seeds(field, cell)), axis=0)
    pad = 0.05 * extent
    lo, hi = np.array([x0 - pad, y0 - pad]), np.array([x1 + pad, y1 + pad])
    seeds = seeds[np.all((seeds >= lo) & (seeds <= hi), axis=1)]
    holo = _holo(field)
    max_step = 0.1 * extent

    # Damped Newton, one evaluation per iteration, in complex numbers z = x + i y: each
    # seed keeps its best point ``base`` and a step; a trial base + step that lowers
    # |v| / scale becomes the new base (and gives the next Newton step, never more than
    # half-way to the nearest singular point), one that does not halves the step. The
    # cost is in the number of array operations, not their length: seeds are dropped as
    # soon as they converge, stall, wander off or follow another seed.
    base = seeds[:, 0] + 1j * seeds[:, 1]
    step = np.zeros_like(base)
    best = np.full(base.shape[0], np.inf)
    best_prev = best
    found: list[NDArray[np.complex128]] = []
    known = np.zeros(0, dtype=np.complex128)
    for it in range(max_iter):
        if base.shape[0] == 0:
            break
        trial = base + step
        v, newton, scale, near = _newton(field, holo, trial)
        rel = np.abs(v)
        rel /= scale
        conv = rel <= tol
        if conv.any():
            # One more Newton step polishes a converged point to machine precision.
            found.append(trial[conv] + newton[conv])
            known = np.concatenate(found)
        better = rel < best  # False for NaN
        limit = np.minimum(0.5 * near, max_step)
        limit /= np.maximum(np.abs(newton), 1e-300)
        newton *= np.minimum(limit, 1.0)
        base = np.where(better, trial, base)
        best_before = best_prev
        best_prev = best
        best = np.where(better, rel, best)
        step *= 0.5
        step = np.where(better, newton, step)
        keep = ~conv
        if it % 2:
            keep &= (base.real >= lo[0]) & (base.real <= hi[0]) & (
                base.imag >= lo[1]) & (base.imag <= hi[1])
        # Newton converges quadratically near a root: a seed still far off after a few
        # damped steps is wandering (or heading for a non-zero minimum of |v|).
        if it >= 8:
            keep &= best < (0.1 if it < 14 else 1e-3)
        if it >= _STALL_START:
            # ... and one that has not halved its residual in two iterations has stalled.
            keep &= best < _STALL_RATIO * best_before
        if known.size:
            # Seeds that reached an already found point converge to it: drop them.
            landing = base + step  # where the next pass goes
            keep &= np.abs(landing[:, None] - known[None, :]).min(axis=1) > 1e-4 * extent
        if it % 4 == 3:
            # Seeds that have met another seed follow the same path: keep one of each.
            q = np.round(base / (1e-6 * extent))
            _, first = np.unique(q.real + 1j * q.imag, return_index=True)
            uniq = np.zeros(base.shape[0], dtype=bool)
            uniq[first] = True
            keep &= uniq
        if not keep.all():
            base, step, best, best_prev = base[keep], step[keep], best[keep], best_prev[keep]

    if not found:
        return []
    zc = np.concatenate(found)
    v, _, scale, near = _newton(field, holo, zc)
    res = np.abs(v)
    ok = np.isfinite(res) & (res <= 10 * tol * scale)
    ok &= (zc.real >= x0) & (zc.real <= x1) & (zc.imag >= y0) & (zc.imag <= y1)
    ok &= near > max(1e-7 * extent, 1e3 * field.core_radius)
    zc, res = zc[ok], res[ok]
    if zc.shape[0] == 0:
        return []
    # Deduplicate: keep the best residual of each cluster within 1e-6 * extent.
    order = np.argsort(res)
    zc, res = zc[order], res[order]
    near_pairs = np.abs(zc[:, None] - zc[None, :]) < 1e-6 * extent
    dup = np.triu(near_pairs, 1).any(axis=0)
    zc, res = zc[~dup], res[~dup]
    cand = np.stack((zc.real, zc.imag), axis=-1)
    inside = inside_obstacles(field, cand)
    if not include_inside:
        cand, res, inside = cand[~inside], res[~inside], inside[~inside]
    jacs = jacobian(field, cand)
    kinds, eigs = classify_many(jacs, rtol_kind)
    # By y, then x; y rounded so that points on one axis keep their x order.
    order = np.lexsort((cand[:, 0], np.round(cand[:, 1] / (1e-9 * extent))))
    # One object per critical point (a handful), not a loop over grid points.
    return [CriticalPoint(position=cand[i].copy(), kind=kinds[i], eigenvalues=eigs[i].copy(),
                          jacobian=jacs[i].copy(), residual=float(res[i]),
                          inside_obstacle=bool(inside[i])) for i in order]


def inspect_grid(
    field: CompiledField, center: ArrayLike, half_width: float, n: int = 101
) -> GridSample:
    """A fine float64 ``n x n`` grid of side 2 * ``half_width`` (units) around ``center`` (2,).

    Returns a :class:`GridSample`: ``xs`` (n,), ``ys`` (n,), ``velocity`` (n, n, 2),
    ``speed`` (n, n), ``potential`` (n, n), ``inside`` (n, n), indexed [iy, ix].

    >>> from qhcore.scene import parse_scene
    >>> from qhcore.field import compile_field
    >>> f = compile_field(parse_scene({"name": "u", "bounds": [[-1, -1], [1, 1]],
    ...                                "field": {"uniform_speed": 2.0}}))
    >>> g = inspect_grid(f, (0.0, 0.0), 0.01, 5)
    >>> g.velocity.shape, float(g.speed.max())
    ((5, 5, 2), 2.0)
    """
    c = np.asarray(center, dtype=np.float64).reshape(2)
    h = float(half_width)
    bounds = ((float(c[0] - h), float(c[1] - h)), (float(c[0] + h), float(c[1] + h)))
    return sample_grid(field, bounds, n, n, np.float64)
