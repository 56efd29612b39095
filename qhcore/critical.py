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

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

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


def _vj(
    field: CompiledField, holo: _Holo, z: NDArray[np.complex128]
) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.float64],
           NDArray[np.float64], NDArray[np.float64]]:
    """Velocity, Jacobian and scales at the points z = x + i y (S,), all float64.

    Returns ``(v, w1, gs, scale, near)``: v = v_x + i v_y (S,); the Jacobian is
    J = [[Re w1, -Im w1], [-Im w1, -Re w1]] + gs[0] I + gs[1] e e^T with e = p - goal
    (``gs`` (2, S), zero without a quasi-harmonic goal); ``scale`` (S,) is |U| +
    sum_m |a_m| / |p - z_m| + the goal's speed scale (the size of the terms that cancel at a
    stagnation point: convergence is relative to it); ``near`` (S,) is the distance to the
    nearest singular point.
    """
    n = z.shape[0]
    w = np.full(n, holo.w0, dtype=np.complex128)
    w1 = np.zeros(n, dtype=np.complex128)
    gs = np.zeros((2, n))
    near = np.full(n, np.inf)
    scale = np.full(n, abs(holo.w0))
    if holo.z.size:
        d = z[:, None] - holo.z
        ad = np.abs(d)
        tiny = ad < field.core_radius
        if tiny.any():
            d[tiny] = field.core_radius
            ad[tiny] = field.core_radius
        inv = 1.0 / d
        t = holo.a * inv
        w += t.sum(axis=1)
        w1 = -(t * inv).sum(axis=1)
        scale += (holo.abs_a / ad).sum(axis=1)
        near = ad.min(axis=1)
    v = w.conj()
    if field.goal is not None and field.goal_model != "harmonic":
        e = z - complex(field.goal[0], field.goal[1])
        r2 = e.real * e.real + e.imag * e.imag
        k, kg = field.k, field.k_g
        s = k * r2
        small = s < 1e-3
        r2s = np.where(small, 1.0, r2)
        em1 = np.expm1(-s)
        h = np.where(small, k * (1 - s / 2 + s * s / 6), -em1 / r2s)
        hr = np.where(small, k * k * (-1 + 2 * s / 3 - s * s / 4),
                      (2 * k * (em1 + 1) + 2 * em1 / r2s) / r2s)
        v -= kg * h * e
        scale += kg * (h * np.sqrt(r2) + np.sqrt(k))
        gs[0] = -kg * h
        gs[1] = -kg * hr
    return v, w1, gs, scale, near


def _newton_step(
    field: CompiledField, z: NDArray[np.complex128], v: NDArray[np.complex128],
    w1: NDArray[np.complex128], gs: NDArray[np.float64],
) -> NDArray[np.complex128]:
    """The Newton step -J^{-1} v as a complex number (zero where J is singular)."""
    a, b = w1.real + gs[0], -w1.imag
    c, d = -w1.imag, -w1.real + gs[0]
    if field.goal is not None and field.goal_model != "harmonic":
        e = z - complex(field.goal[0], field.goal[1])
        a = a + gs[1] * e.real * e.real
        b = b + gs[1] * e.real * e.imag
        c = c + gs[1] * e.real * e.imag
        d = d + gs[1] * e.imag * e.imag
    det = a * d - b * c
    ok = np.abs(det) > 1e-300
    det = np.where(ok, det, np.inf)
    return ((b * v.imag - d * v.real) + 1j * (c * v.real - a * v.imag)) / det
# --------------------------------------------------------------------------- seeding


def _grid_seeds(xs: NDArray[Any], ys: NDArray[Any], v: NDArray[Any]) -> NDArray[np.float64]:
    """Cell centres where both components change sign, and nodes where |v| is a local min."""
    vx, vy = v[..., 0].astype(np.float64), v[..., 1].astype(np.float64)

    def changes(c: NDArray[np.float64]) -> NDArray[np.bool_]:
        corners = np.stack((c[:-1, :-1], c[:-1, 1:], c[1:, :-1], c[1:, 1:]))
        return (corners.min(axis=0) <= 0.0) & (corners.max(axis=0) >= 0.0)

    iy, ix = np.nonzero(changes(vx) & changes(vy))
    xs64, ys64 = xs.astype(np.float64), ys.astype(np.float64)
    cells = np.stack((0.5 * (xs64[ix] + xs64[ix + 1]), 0.5 * (ys64[iy] + ys64[iy + 1])), axis=-1)
    sp = np.hypot(vx, vy)
    sp = np.where(np.isfinite(sp), sp, np.inf)
    c = sp[1:-1, 1:-1]
    is_min = np.ones(c.shape, dtype=bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                is_min &= c < sp[1 + dy: sp.shape[0] - 1 + dy, 1 + dx: sp.shape[1] - 1 + dx]
    jy, jx = np.nonzero(is_min)
    nodes = np.stack((xs64[jx + 1], ys64[jy + 1]), axis=-1)
    return np.concatenate((cells, nodes), axis=0)


def _singular_seeds(field: CompiledField, cell: float) -> NDArray[np.float64]:
    """Rings around singular points and patterns around the midpoints of close pairs."""
    sing = singular_points(field)
    out = []
    if field.goal is not None:
        out.append(np.asarray(field.goal, dtype=np.float64)[None])
    m = sing.shape[0]
    if m == 0:
        return np.concatenate(out) if out else np.zeros((0, 2))
    diff = sing[:, None, :] - sing[None, :, :]
    dist = np.sqrt((diff * diff).sum(-1))
    np.fill_diagonal(dist, np.inf)
    nn = dist.min(axis=1)
    ang = np.linspace(0.0, 2 * np.pi, 3, endpoint=False)
    ring = np.stack((np.cos(ang), np.sin(ang)), axis=-1)
    rad = 0.35 * np.minimum(cell, np.where(np.isfinite(nn), nn, cell))
    out.append((sing[:, None, :] + rad[:, None, None] * ring[None]).reshape(-1, 2))
    if m > 1:
        # Each point's 3 nearest neighbours give a pair; close pairs get a finer pattern.
        k = min(3, m - 1)
        nbr = np.argsort(dist, axis=1)[:, :k]
        i = np.repeat(np.arange(m), k)
        j = nbr.reshape(-1)
        pairs = np.unique(np.stack((np.minimum(i, j), np.maximum(i, j)), axis=-1), axis=0)
        a, b = sing[pairs[:, 0]], sing[pairs[:, 1]]
        mid = 0.5 * (a + b)
        axis = b - a
        perp = np.stack((-axis[:, 1], axis[:, 0]), axis=-1)
        offsets = np.array([[0, 0], [0, 0.05], [0, -0.05], [0, 0.25], [0, -0.25],
                            [0.25, 0], [-0.25, 0]])
        pts = mid[:, None, :] + offsets[None, :, :1] * axis[:, None] + offsets[
            None, :, 1:] * perp[:, None]
        close = dist[pairs[:, 0], pairs[:, 1]] < 3 * cell
        out.append(pts[close].reshape(-1, 2))
        out.append(mid[~close])
    return np.concatenate(out, axis=0)


# --------------------------------------------------------------------------- public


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
    side = np.where(tr < 0, "stable", "unstable")
    kinds = np.where(real, np.char.add(side, " node"), np.char.add(side, " focus"))
    kinds = np.where(np.abs(tr) <= rtol * np.sqrt(n2), "center", kinds)
    kinds = np.where(det < 0, "saddle", kinds)
    kinds = np.where((n2 == 0) | (np.abs(det) <= rtol * n2), "degenerate", kinds)
    return [str(k) for k in kinds], eig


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
        # Seed from the display grid, thinned to about ``grid`` nodes per side.
        st = max(1, min(len(sample.xs), len(sample.ys)) // grid)
        ix = np.unique(np.r_[0:len(sample.xs):st, len(sample.xs) - 1])
        iy = np.unique(np.r_[0:len(sample.ys):st, len(sample.ys) - 1])
        xs, ys, vgrid = sample.xs[ix], sample.ys[iy], sample.velocity[np.ix_(iy, ix)]
    cell = max((x1 - x0) / max(len(xs) - 1, 1), (y1 - y0) / max(len(ys) - 1, 1))
    seeds = np.concatenate((_grid_seeds(xs, ys, vgrid), _singular_seeds(field, cell)), axis=0)
    pad = 0.05 * extent
    lo, hi = np.array([x0 - pad, y0 - pad]), np.array([x1 + pad, y1 + pad])
    seeds = seeds[np.all((seeds >= lo) & (seeds <= hi), axis=1)]
    holo = _holo(field)
    max_step = 0.1 * extent

    # Damped Newton, one evaluation per iteration, in complex numbers z = x + i y: each
    # seed keeps its best point ``base`` and a step; a trial base + step that lowers
    # |v| / scale becomes the new base (and gives the next Newton step, never more than
    # half-way to the nearest singular point), one that does not halves the step.
    base = seeds[:, 0] + 1j * seeds[:, 1]
    step = np.zeros_like(base)
    best = np.full(base.shape[0], np.inf)
    found: list[NDArray[np.complex128]] = []
    for it in range(max_iter):
        if base.shape[0] == 0:
            break
        trial = base + step
        v, w1, gs, scale, near = _vj(field, holo, trial)
        res = np.abs(v)
        rel = res / scale
        conv = res <= tol * scale
        if conv.any():
            # One more Newton step polishes a converged point to machine precision.
            found.append(trial[conv] + _newton_step(field, trial[conv], v[conv], w1[conv],
                                                    gs[:, conv]))
        better = rel < best  # False for NaN
        newton = _newton_step(field, trial, v, w1, gs)
        limit = np.minimum(0.5 * near, max_step)
        newton *= np.minimum(1.0, limit / np.maximum(np.abs(newton), 1e-300))
        base = np.where(better, trial, base)
        best = np.where(better, rel, best)
        step = np.where(better, newton, 0.5 * step)
        keep = ~conv & (base.real >= lo[0]) & (base.real <= hi[0]) & (
            base.imag >= lo[1]) & (base.imag <= hi[1])
        # Newton converges quadratically near a root: a seed still far off after a few
        # damped steps is wandering (or heading for a non-zero minimum of |v|).
        if it >= 8:
            keep &= best < (0.1 if it < 14 else 1e-3)
        if found and it % 2:
            # Seeds that reached an already found point converge to it: drop them.
            known = np.concatenate(found)
            keep &= np.abs(base[:, None] - known[None, :]).min(axis=1) > 1e-5 * extent
        if it % 4 == 3:
            # Seeds that have met another seed follow the same path: keep one of each.
            q = np.round(base / (1e-6 * extent))
            _, first = np.unique(q.real + 1j * q.imag, return_index=True)
            uniq = np.zeros(base.shape[0], dtype=bool)
            uniq[first] = True
            keep &= uniq
        base, step, best = base[keep], step[keep], best[keep]

    if not found:
        return []
    zc = np.concatenate(found)
    v, _, _, scale, near = _vj(field, holo, zc)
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
    order = np.lexsort((cand[:, 0], cand[:, 1]))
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
