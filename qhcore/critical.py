"""Critical (stagnation) points of the field: find, refine and classify them.

A critical point is a point p* with v(p*) = 0 that is not a singular point (an obstacle
centre, a harmonic goal or the human). :func:`find_critical_points` reports every zero in
the bounds at least :data:`EXCLUSION` (1e-6) x extent from a singular point, in free space
and inside bodies, and none nearer. It seeds Newton's method

* on a grid over the bounds: every cell whose corner velocities change sign in both
  components, and every grid node where |v| is a local minimum;
* near every singular point (a small ring; a cell-sized one too round a cluster of
  centres) and around the midpoint of every close pair of singular points: the paper's
  k_t = 1 saddle sits 0.0025 from the axis between two obstacles 0.2 apart, far below
  any display grid's spacing;
* in closed form beside every singular point: near a pole a_n / (z - z_n) the balance
  with the rest of the field, a_n + W d + B d^2 = 0 (W, B the rest's w and w' there, d =
  z - z_n), puts a weak element's stagnation point at d = -a_n / W to second order (a
  source q = 3e-4 in unit flow stagnates 3e-4 from its centre, far inside any grid cell);
  beside the human, and where its band's edges meet a ray along which the rest of the
  field is radial, its source or attraction balances the rest (:func:`_human_seeds`);

then refines all seeds at once with damped Newton on the analytic Jacobian, keeps the
ones whose |v| falls below ``tol`` times the local field scale, drops points at a singular
point or outside the bounds, merges duplicates and classifies each point from the
eigenvalues of the Jacobian J = dv/dp. A double zero (a saddle and a node merging, or two
saddles) is reported once, as "degenerate" (see :func:`find_critical_points`).

Points inside an obstacle *body* are real stagnation points of the field (the field does
not know the bodies) and are reported, with ``inside_obstacle=True``; the sandbox greys
them out. Pass ``include_inside=False`` to drop them. The paper's k_t = 0 saddle
(0, -0.004988) lies between two bodies, outside both when their radius is below 0.095.

The harmonic part (sources, vortices, uniform flow, harmonic goal) is holomorphic in
z = x + i y: with w(z) = v_x - i v_y = conj(U) + sum_i (q_i - i k_t c_i) / (z - o_i),
J = [[Re w', -Im w'], [-Im w', -Re w']] is symmetric and traceless, so every critical point
of a purely harmonic field is a saddle (the paper's point). The quasi-harmonic goal adds
-k_g k I at the goal: a stable node. The goal and the human terms are radial,
v = -H(r) (p - c): J dz = alpha dz + beta conj(dz) with alpha real, which the complex
Newton step takes as it is (the human's J jumps on its circles D_r and D_a).

The human's term alone is zero on its whole band D_r <= r <= D_a: no isolated critical
points but a continuum, reported in the result's ``rest_annuli`` (and as the extra key
``"rest_annuli"`` of :func:`critical_points_to_json`).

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
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore import _newton as nw
from qhcore._seeds import grid_seeds, thin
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
from qhcore.types import Bounds

__all__ = [
    "EXCLUSION",
    "KINDS",
    "RTOL_DEGENERATE",
    "CriticalPoint",
    "CriticalPoints",
    "RestAnnulus",
    "classify",
    "classify_many",
    "critical_points_to_json",
    "find_critical_points",
    "inspect_grid",
    "rest_annuli",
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


@dataclass(frozen=True, eq=False)
class RestAnnulus:
    """A closed annulus of rest points (v = 0 on all of it): the human's band
    D_r <= r <= D_a when nothing but the human acts."""

    center: NDArray[np.float64]
    """(2,) the human, units."""
    inner_radius: float
    """D_r, units."""
    outer_radius: float
    """D_a, units."""

    def to_dict(self) -> dict[str, Any]:
        return {"center": [float(self.center[0]), float(self.center[1])],
                "inner_radius": float(self.inner_radius),
                "outer_radius": float(self.outer_radius)}


class CriticalPoints(list[CriticalPoint]):
    """What :func:`find_critical_points` returns: a list of :class:`CriticalPoint` with
    ``rest_annuli``, the continua of rest points (not isolated, so not in the list)."""

    def __init__(self, points: Iterable[CriticalPoint] = (),
                 rest_annuli: Iterable[RestAnnulus] = ()) -> None:
        super().__init__(points)
        self.rest_annuli: list[RestAnnulus] = list(rest_annuli)


def critical_points_to_json(
    points: list[CriticalPoint], rest_annuli: Iterable[RestAnnulus] | None = None
) -> dict[str, Any]:
    """``{"critical_points": [...]}`` as printed by ``qh-sandbox analyze --json``, plus
    ``"rest_annuli": [{"center": [x, y], "inner_radius": r0, "outer_radius": r1}, ...]``
    when there are any (``rest_annuli``, default the ``points``' own)."""
    annuli = list(getattr(points, "rest_annuli", []) if rest_annuli is None else rest_annuli)
    doc: dict[str, Any] = {"critical_points": [cp.to_dict() for cp in points]}
    if annuli:
        doc["rest_annuli"] = [a.to_dict() for a in annuli]
    return doc


# --------------------------------------------------------------------------- seeding


_RING3 = np.exp(2j * np.pi * np.arange(3) / 3)
"""Three seeds round a singular point (unit offsets)."""
_PAIR_PATTERN = np.array([0, 0.05j, -0.05j, 0.25j, -0.25j, 0.25, -0.25])
"""Seeds round the midpoint of a close pair, in units of the pair's axis (i: across it)."""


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
    crowded = nn < 0.1 * cell
    if crowded.any():
        # A cluster of centres inside one cell looks like one pole from a cell away: a
        # ring at the cell's scale too (its near zeros are the closed-form seeds').
        wide = (zs[crowded, None] + 0.35 * cell * _RING3[None, :] * 1j).reshape(-1)
        out.append(np.stack((wide.real, wide.imag), axis=-1))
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


def _centre_seeds(field: CompiledField, holo: nw.Holo, extent: float, cell: float
                  ) -> NDArray[np.complex128]:
    """Closed-form seeds beside every singular centre, however weak its element.

    Near a pole z_n (residue a_n) w = a_n / d + W + B d + ... with d = z - z_n, W and B
    the rest of the field's w = conj(v) and w' = conj(beta) at z_n (the radial terms'
    non-holomorphic alpha |d|^2 is left to Newton). d w = 0 is the quadratic
    a_n + W d + B d^2 = 0: its small root -2 a_n / (W + sqrt(W^2 - 4 a_n B)) is the
    Rankine-like stagnation point -a_n / W of a weak element (to second order), the other
    root a zero of the rest of the field that the element moves. Beside the human the
    exact balance of its source with the rest's velocity V at the human is
    q_h (1 / r - 1 / D_r) = |V| at the point -V / |V| r. Seeds far below any grid's
    spacing: the grid and the rings cannot see these points; those a ``cell`` or more
    from their centre are left to the grid."""
    out: list[NDArray[np.complex128]] = []
    m = holo.z.size
    if m:
        zp = holo.z
        d = zp[:, None] - zp[None, :]
        np.fill_diagonal(d, 1.0)
        with np.errstate(all="ignore"):  # coincident centres, a lone pole: inf, dropped
            inv = 1.0 / d
            t = holo.a[None, :] * inv
            np.fill_diagonal(t, 0.0)
            big_w = t.sum(axis=1)
            big_w += holo.w0
            t *= inv
            big_b = -t.sum(axis=1)
            if field.goal is not None and field.goal_model != "harmonic":
                gv, gb = nw.goal_v_beta(field, zp)
                big_w += np.conj(gv)
                big_b += np.conj(gb)
            if field.human is not None:
                hv, _, hb, _, _ = nw.human_terms(field, zp, False)
                big_w += np.conj(hv)
                big_b += np.conj(hb)
            a = holo.a
            disc = np.sqrt(big_w * big_w - 4.0 * a * big_b)
            plus = big_w + disc
            minus = big_w - disc
            den = np.where(np.abs(plus) >= np.abs(minus), plus, minus)
            d = np.stack((-2.0 * a / den, -den / (2.0 * big_b)))
            ad = np.abs(d)  # (NaN for coincident centres: dropped)
            keep = (ad < cell) & (ad > 0.5 * EXCLUSION * extent)
            out.append((zp + d)[keep])
        if m > 1:
            out.append(_pair_seeds(field, holo, extent, cell))
    if field.human is not None:
        out.append(_human_seeds(field))
    return np.concatenate(out) if out else np.zeros(0, dtype=np.complex128)


def _pair_seeds(field: CompiledField, holo: nw.Holo, extent: float, cell: float
                ) -> NDArray[np.complex128]:
    """Closed-form seeds where two close poles balance each other and the rest.

    Two poles z_i, z_j = c -+ h closer than a ``cell`` are one pole of residue a_i + a_j
    from afar, and the expansion round either (:func:`_centre_seeds`) holds only within
    2|h| of it. Their own zero lies beyond that: opposite vortices 1e-5 apart at k_t = 1.375
    cancel 2.75 separations away, out of sight of the grid. With W the rest of the field at
    the midpoint, a_i / (u + h) + a_j / (u - h) + W = 0 (u = z - c) is the quadratic
    W u^2 + (a_i + a_j) u + (a_j - a_i) h - W h^2 = 0: both roots are seeds."""
    zp, a = holo.z, holo.a
    m = zp.size
    dist = np.abs(zp[:, None] - zp[None, :])
    np.fill_diagonal(dist, np.inf)
    nearest = dist.argmin(axis=1)
    close = dist[np.arange(m), nearest] < cell
    if not close.any():
        return np.zeros(0, dtype=np.complex128)
    i = np.flatnonzero(close)
    j = nearest[close]
    key = np.unique(np.minimum(i, j) * m + np.maximum(i, j))
    i, j = key // m, key % m
    c = 0.5 * (zp[i] + zp[j])
    h = 0.5 * (zp[j] - zp[i])
    with np.errstate(all="ignore"):
        t = a[None, :] / (c[:, None] - zp[None, :])
        rows = np.arange(i.size)
        t[rows, i] = 0.0
        t[rows, j] = 0.0
        big_w = t.sum(axis=1) + holo.w0
        if field.goal is not None and field.goal_model != "harmonic":
            big_w += np.conj(nw.goal_v_beta(field, c)[0])
        if field.human is not None:
            big_w += np.conj(nw.human_terms(field, c, False)[0])
        big_a = a[i] + a[j]
        big_c = (a[j] - a[i]) * h - big_w * h * h
        disc = np.sqrt(big_a * big_a - 4.0 * big_w * big_c)
        plus, minus = big_a + disc, big_a - disc
        den = np.where(np.abs(plus) >= np.abs(minus), plus, minus)
        u = np.concatenate((-2.0 * big_c / den, -den / (2.0 * big_w)))
        z = np.concatenate((c, c)) + u
    near = np.minimum(np.abs(z - np.concatenate((zp[i], zp[i]))),
                      np.abs(z - np.concatenate((zp[j], zp[j]))))
    keep = np.isfinite(z) & (near > 0.5 * EXCLUSION * extent) & (np.abs(u) < 2 * cell)
    return z[keep].astype(np.complex128)


_HUMAN_ANGLES = 64
_HUMAN_TURNS = np.exp(2j * np.pi * np.arange(_HUMAN_ANGLES) / _HUMAN_ANGLES)


def _human_seeds(field: CompiledField) -> NDArray[np.complex128]:
    """Seeds where the human's radial term balances the rest of the field V: on a ray where
    V is radial (V_t = 0), q_h (1 / r - 1 / D_r) = -V_r inside D_r (V inwards; beside the
    centre V is V(h) and the point is -V / |V| r) and k_h k_a (r - D_a) = V_r just beyond
    D_a (V outwards: the attraction starts linearly there). A weak V puts these points
    next to the band's edges, where the human term is nearly zero and the band's flat
    J = J_rest sends Newton astray; the rays are where V_t changes sign on the circles
    D_r and D_a (64 angles)."""
    term = field.human
    assert term is not None
    hz = complex(*term.position)
    rest_field = field.with_(human=None)
    out = []
    at = velocity(rest_field, np.asarray(term.position, dtype=np.float64))
    big_v = complex(at[0], at[1])
    if abs(big_v) > 0:
        r = term.q / (term.q / term.inner + abs(big_v))
        out.append(np.array([hz - big_v / abs(big_v) * r]))
    radii = np.array([term.inner, term.outer])
    ring = hz + radii[:, None] * _HUMAN_TURNS[None, :]  # (2, A)
    rv = velocity(rest_field, np.stack((ring.real, ring.imag), axis=-1))
    vr = rv[..., 0] * _HUMAN_TURNS.real + rv[..., 1] * _HUMAN_TURNS.imag
    vt = rv[..., 1] * _HUMAN_TURNS.real - rv[..., 0] * _HUMAN_TURNS.imag
    nxt = np.roll(vt, -1, axis=1)
    row, col = np.nonzero((vt == 0) | (np.sign(vt) != np.sign(nxt)))
    if row.size:
        den = vt[row, col] - nxt[row, col]
        frac = np.where(den != 0, vt[row, col] / np.where(den != 0, den, 1.0), 0.0)
        turn = np.exp(2j * np.pi * (col + frac) / _HUMAN_ANGLES)
        v_r = vr[row, col] + frac * (np.roll(vr, -1, axis=1)[row, col] - vr[row, col])
        inner = (row == 0) & (v_r < 0)
        outer = (row == 1) & (v_r > 0)
        r_in = 1.0 / (1.0 / term.inner - v_r[inner] / term.q)
        r_out = term.outer + v_r[outer] / (term.gain * term.k)
        out.append(hz + r_in * turn[inner])
        out.append(hz + r_out * turn[outer])
    return np.concatenate(out) if out else np.zeros(0, dtype=np.complex128)


# --------------------------------------------------------------------------- public

EXCLUSION = 1e-6
"""Points closer than this times the bounds' extent to a singular point are not reported."""
RTOL_DEGENERATE = 1e-5
"""A critical point is "degenerate" when its partner zero (estimated from J and the second
derivative, see :func:`find_critical_points`) is within this times the local length S / K."""
_DEGENERATE_MERGE = 1e-3
"""Converged points within this times the local length S / K of a degenerate one are it."""
_SOFT = 0.1
"""Points whose smaller singular value of J is below this times K get the second
derivative along the soft direction: a partner zero may be close."""
_POLISH = 1e-3
"""Points whose partner is estimated within this times S / K are polished further (Newton
converges only linearly to a double root)."""
_POLISH_STEPS = 12
_PARTNER_RING = np.exp(1j * (0.3 + np.pi / 3 * np.arange(6)))
_STALL_START = 4
"""From this iteration on, a seed whose residual has not fallen by ..."""
_STALL_RATIO = 0.5
"""... this factor over two iterations is dropped (it is not near a root)."""


def classify_many(
    jac: ArrayLike, rtol: float = 1e-6, *, degenerate: ArrayLike | None = None,
) -> tuple[list[str], NDArray[np.complex128]]:
    """Kinds and eigenvalues (K, 2) of Jacobians (K, 2, 2), from trace and determinant.

    With n = |J| (Frobenius): |det| <= rtol n^2 is "degenerate"; det < 0 a "saddle";
    |tr| <= rtol n a "center"; otherwise a node when tr^2 - 4 det >= -rtol n^2 (real or
    repeated eigenvalues, returned real and ascending) and a focus when not (a conjugate
    pair, positive imaginary part first); stable when tr < 0. ``degenerate`` (K,) marks
    more points "degenerate": J alone cannot tell a double zero (|det| / n^2 is 1/2 at
    every simple zero of a harmonic field, whose J is symmetric and traceless, and stays
    1/2 as two saddles merge); :func:`find_critical_points` knows it from the field.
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
    deg = (n2 == 0) | (np.abs(det) <= rtol * n2)
    if degenerate is not None:
        deg |= np.asarray(degenerate, dtype=bool).reshape(-1)
    code = np.where(deg, 6, code)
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


def _no_obstacle_terms(field: CompiledField, coord: float = 1.0) -> bool:
    """True when the obstacles add nothing: every strength zero, or cancelled by an
    obstacle at the same centre (q and k_t c summed per centre, centres merged as in
    :func:`qhcore._newton.merged_poles`; ``coord`` the largest coordinate)."""
    a = (field.q - 1j * field.k_t * field.circulation).astype(np.complex128)
    if not np.any(a):
        return True
    z = (field.centres[:, 0] + 1j * field.centres[:, 1]).astype(np.complex128)
    _, net = nw.merged_poles(z, a, coord)
    return not np.any(np.abs(net) > 1e-12 * np.abs(a).max())


def _largest_coordinate(bounds: Bounds) -> float:
    """The largest |p| Newton visits: the corner of the bounds padded by 5 % of the extent."""
    (x0, y0), (x1, y1) = bounds
    pad = 0.05 * max(x1 - x0, y1 - y0)
    return float(np.hypot(max(abs(x0 - pad), abs(x1 + pad)), max(abs(y0 - pad), abs(y1 + pad))))


def _only_human(field: CompiledField, bounds: Bounds) -> bool:
    """True when the human's term is all there is (no flow, goal or obstacle strength)."""
    return (field.human is not None and field.goal is None and field.uniform == (0.0, 0.0)
            and _no_obstacle_terms(field, _largest_coordinate(bounds)))


def rest_annuli(field: CompiledField, bounds: Bounds) -> list[RestAnnulus]:
    """The continua of rest points: when nothing but the human acts, v = 0 on the whole
    closed band D_r <= r <= D_a round it (reported when it meets the bounds); else []."""
    if not _only_human(field, bounds):
        return []
    assert field.human is not None
    t = field.human
    (x0, y0), (x1, y1) = bounds
    cx, cy = t.position
    nearest = math.hypot(min(max(cx, x0), x1) - cx, min(max(cy, y0), y1) - cy)
    farthest = math.hypot(max(abs(cx - x0), abs(cx - x1)), max(abs(cy - y0), abs(cy - y1)))
    if nearest > t.outer or farthest < t.inner:
        return []
    return [RestAnnulus(center=np.array([cx, cy]), inner_radius=t.inner,
                        outer_radius=t.outer)]


def _refine(
    field: CompiledField, holo: nw.Holo, base: NDArray[np.complex128], lo: NDArray[np.float64],
    hi: NDArray[np.float64], extent: float, tol: float, max_iter: int,
    known: NDArray[np.complex128], known_radius: NDArray[np.float64],
) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
    """Damped Newton from seeds ``base`` (S,); returns the converged points and, for each,
    its capture radius: later seeds landing that close to it are dropped (they converge
    to it). ``known`` (K,) points with ``known_radius`` (K,) are found already.

    One evaluation per iteration, in complex numbers z = x + i y: each seed keeps its best
    point ``base`` and a step; a trial base + step that lowers |v| / scale becomes the new
    base (and gives the next Newton step, never more than half-way to the nearest
    singular point), one that does not halves the step. The cost is in the number of
    array operations, not their length: seeds are dropped as soon as they converge,
    stall, wander off or follow another seed."""
    max_step = 0.1 * extent
    step = np.zeros_like(base)
    best = np.full(base.shape[0], np.inf)
    best_prev = best
    found: list[NDArray[np.complex128]] = []
    radii: list[NDArray[np.float64]] = []
    for it in range(max_iter):
        if base.shape[0] == 0:
            break
        trial = base + step
        v, newton, scale, near, _ = nw.newton(field, holo, trial)
        rel = np.abs(v)
        rel /= scale
        conv = rel <= tol
        if conv.any():
            # One more Newton step polishes a converged point to machine precision.
            found.append(trial[conv] + newton[conv])
            # A weak element's stagnation point may have a neighbour as close to the same
            # centre: capture only a tenth of the way to the centre.
            radii.append(np.minimum(1e-4 * extent, 0.1 * near[conv]))
            known = np.concatenate((known, found[-1]))
            known_radius = np.concatenate((known_radius, radii[-1]))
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
            keep &= (np.abs(landing[:, None] - known[None, :]) > known_radius).all(axis=1)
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
        return np.zeros(0, dtype=np.complex128), np.zeros(0)
    return np.concatenate(found), np.concatenate(radii)


def _accept(
    field: CompiledField, holo: nw.Holo, zc: NDArray[np.complex128], bounds: Bounds,
    extent: float, tol: float,
) -> tuple[NDArray[np.complex128], NDArray[np.float64], NDArray[np.float64],
           NDArray[np.float64]]:
    """The converged points that are zeros inside the bounds, away from every singular
    point: ``(z, |v|, scale S, kscale K)``."""
    (x0, y0), (x1, y1) = bounds
    v, _, scale, near, kscale = nw.newton(field, holo, zc, with_k=True)
    assert kscale is not None
    res = np.abs(v)
    ok = np.isfinite(res) & (res <= 10 * tol * scale)
    ok &= (zc.real >= x0) & (zc.real <= x1) & (zc.imag >= y0) & (zc.imag <= y1)
    ok &= near >= max(EXCLUSION * extent, 10 * field.core_radius)
    return zc[ok], res[ok], scale[ok], kscale[ok]


def _small_singular_value(det: NDArray[np.float64], n2: NDArray[np.float64]
                          ) -> NDArray[np.float64]:
    """The smaller singular value of (2, 2) matrices from det and |J|_F^2 (s1 s2 = |det|,
    s1^2 + s2^2 = n2)."""
    big = np.sqrt(0.5 * (n2 + np.sqrt(np.maximum(n2 * n2 - 4 * det * det, 0.0))))
    return np.abs(det) / np.maximum(big, 1e-300)


def _small_sv(jacs: NDArray[np.float64]) -> NDArray[np.float64]:
    det = jacs[:, 0, 0] * jacs[:, 1, 1] - jacs[:, 0, 1] * jacs[:, 1, 0]
    return _small_singular_value(det, (jacs * jacs).sum(axis=(1, 2)))


def _polish(field: CompiledField, holo: nw.Holo, z: NDArray[np.complex128]
            ) -> NDArray[np.complex128]:
    """More damped Newton steps for points next to a double root, where Newton converges
    only linearly (the distance halves per step) and stops at ``tol`` about sqrt(tol) S / K
    away; each step kept only if it lowers |v| / scale."""
    v, delta, scale, _, _ = nw.newton(field, holo, z)
    rel = np.abs(v) / scale
    for _ in range(_POLISH_STEPS):
        trial = z + delta
        vt, dt, st, _, _ = nw.newton(field, holo, trial)
        rt = np.abs(vt) / st
        better = rt < rel
        z = np.where(better, trial, z)
        rel = np.where(better, rt, rel)
        delta = np.where(better, dt, 0.5 * delta)
    return z


def _partner_distance(
    field: CompiledField, z: NDArray[np.complex128], jacs: NDArray[np.float64],
    kscale: NDArray[np.float64], length: NDArray[np.float64], near: NDArray[np.float64],
) -> NDArray[np.float64]:
    """How far away the quadratic model v(p + d) = J d + v''(d, d) / 2 puts a second zero,
    units: 2 s_min / |m . v''(n, n)| along the soft direction n (s_min, n, m the smaller
    singular value of J and its right and left singular vectors: the reduced 1-d model
    s_min t + (m . v''(n, n)) t^2 / 2 of a fold), or 2 s_max / |v''(n, n)| when both
    singular values are small (two saddles merging: J -> 0, the partner in any
    direction). The second derivative is a central difference of the analytic Jacobian
    over 1e-4 of the local length (at most a tenth of the way to a singular point)."""
    u, sv, vt = np.linalg.svd(jacs)
    n = vt[:, 1, :]  # (P, 2) right singular vectors of the smaller singular values
    m = u[:, :, 1]  # (P, 2) left ones
    eps = np.minimum(1e-4 * length, 0.1 * near)
    p = np.stack((z.real, z.imag), axis=-1)
    step = n * eps[:, None]
    jp = jacobian(field, np.concatenate((p + step, p - step)))
    k = p.shape[0]
    hnn = np.einsum("pij,pj->pi", jp[:k] - jp[k:], n) / (2 * eps[:, None])
    fold = 2 * sv[:, 1] / np.maximum(np.abs((m * hnn).sum(axis=1)), 1e-300)
    flat = 2 * sv[:, 0] / np.maximum(np.hypot(hnn[:, 0], hnn[:, 1]), 1e-300)
    return np.where(sv[:, 0] < _SOFT * kscale, flat, fold)


def _evaluate(
    field: CompiledField, holo: nw.Holo, found: NDArray[np.complex128], bounds: Bounds,
    extent: float, tol: float,
) -> tuple[NDArray[np.complex128], NDArray[np.float64], NDArray[np.float64],
           NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Accepted points (see :func:`_accept`): ``(z, |v|, S, K, J (P, 2, 2), partner)``,
    ``partner`` the distance to a second zero close by (:func:`_partner_distance`) where
    J is nearly singular (s_min < 0.1 K), else inf. Points whose partner is within
    1e-3 S / K (next to a double root) are polished first."""
    zc, res, scale, kscale = _accept(field, holo, found, bounds, extent, tol)
    cand = np.stack((zc.real, zc.imag), axis=-1)
    jacs = jacobian(field, cand)
    partner = np.full(zc.shape[0], np.inf)
    soft = _small_sv(jacs) < _SOFT * kscale
    if soft.any():
        length = scale / kscale
        near = _nearest_singular(holo, zc)
        partner[soft] = _partner_distance(field, zc[soft], jacs[soft], kscale[soft],
                                          length[soft], near[soft])
        close = partner < _POLISH * length
        if close.any():
            zp = _polish(field, holo, zc[close])
            z2, r2, s2, k2 = _accept(field, holo, zp, bounds, extent, tol)
            if z2.size == zp.size:  # (a polished point stays accepted; else keep them all)
                j2 = jacobian(field, np.stack((z2.real, z2.imag), axis=-1))
                zc[close], res[close], scale[close], kscale[close] = z2, r2, s2, k2
                jacs[close] = j2
                partner[close] = _partner_distance(field, z2, j2, k2, s2 / k2,
                                                   _nearest_singular(holo, z2))
    return zc, res, scale, kscale, jacs, partner


def _nearest_singular(holo: nw.Holo, z: NDArray[np.complex128]) -> NDArray[np.float64]:
    if not holo.sing.size:
        return np.full(z.shape[0], np.inf)
    return np.abs(z[:, None] - holo.sing[None, :]).min(axis=1)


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
    rtol_degenerate: float = RTOL_DEGENERATE,
) -> CriticalPoints:
    """Every stagnation point (v = 0) inside the bounds, found, refined and classified.

    A point counts when |v| <= ``tol`` * S, S the local field scale (the sum of the sizes of
    the terms that cancel there). Every zero at least :data:`EXCLUSION` (1e-6) x extent (the
    bounds' larger side) from a singular point is reported, nearer ones never: next to a
    weak element (a source of q = 1e-5 in unit flow stagnates 1e-5 from its centre) the
    balance of the element with the rest of the field seeds Newton in closed form
    (:func:`_centre_seeds`).

    A double zero (a saddle and a node merging, or two saddles) is reported once, as
    "degenerate". The test is relative and made on the zero's partner, not on J alone
    (|det J| / |J|^2 is 1/2 at every simple zero of a harmonic field, merging or not):
    where J is nearly singular against K, the sum of the sizes of the terms of J
    (s_min < 0.1 K; K = sum |a_m| / |p - z_m|^2 plus the radial terms' |alpha| + |beta|),
    the quadratic model v(p + d) = J d + v''(d, d) / 2 along the soft direction gives the
    distance to a second zero (:func:`_partner_distance`). A point whose partner is within
    ``rtol_degenerate`` (1e-5) S / K, S / K the local length, is "degenerate", and the
    converged points within 1e-3 S / K of it are the same point: Newton converges only
    linearly to a double root and stops about sqrt(tol) S / K short (such points get more
    damped steps first, :func:`_polish`). Two zeros farther apart are both reported (a
    point whose partner is predicted within two grid cells gets a ring of seeds for it).

    A field that is zero everywhere has no isolated critical points and gives ``[]``;
    so does the human's term alone, which rests on the whole band D_r <= r <= D_a: that
    annulus is in the result's ``rest_annuli`` (:func:`rest_annuli`).

    Parameters
    ----------
    field
        The compiled field (:func:`qhcore.field.compile_field`).
    bounds
        ``((xmin, ymin), (xmax, ymax))``, units.
    grid
        Seeding grid nodes per side (ignored when ``sample`` is given).
    tol
        Convergence, relative to the local field scale S.
    max_iter
        Damped Newton iterations at most.
    sample
        A :class:`~qhcore.field.GridSample` already computed over the same bounds (the
        sandbox's display grid): its velocities seed instead of a new grid.
    include_inside
        Also report the zeros inside obstacle bodies (``inside_obstacle=True``).
    rtol_kind
        The relative tolerance of :func:`classify_many`.
    rtol_degenerate
        A point whose partner zero is within this x S / K is "degenerate".

    Returns
    -------
    CriticalPoints
        A list of :class:`CriticalPoint`, sorted by (y, x), with ``rest_annuli``.

    Examples
    --------
    The paper's two obstacles and harmonic goal (its eq. 3, 4; the goal here at (0, 1)):
    one saddle at (0, 1 - sqrt(1.01)).

    >>> from qhcore.scene import resolve_scene
    >>> from qhcore.field import compile_field
    >>> scene = resolve_scene("fig1_two_obstacles_kt0")
    >>> [(cp.kind, round(float(cp.position[1]), 12))
    ...  for cp in find_critical_points(compile_field(scene), scene.bounds)]
    [('saddle', -0.004987562112)]
    """
    annuli = rest_annuli(field, bounds)
    if annuli or (field.goal is None and field.uniform == (0.0, 0.0)
                  and _no_obstacle_terms(field, _largest_coordinate(bounds))):
        return CriticalPoints([], annuli)  # v = 0 everywhere (or on a band): none isolated
    (x0, y0), (x1, y1) = ((float(bounds[0][0]), float(bounds[0][1])),
                          (float(bounds[1][0]), float(bounds[1][1])))
    box = ((x0, y0), (x1, y1))
    extent = max(x1 - x0, y1 - y0)
    if sample is None:
        xs, ys, pts = grid_points(box, grid, grid, np.float64)
        vgrid = velocity(field, pts)
    else:
        # Seed from the display grid, thinned to about ``grid`` nodes per side (seeding
        # from every display cell saves a Newton pass but costs more than one).
        st = max(1, min(len(sample.xs), len(sample.ys)) // grid)
        ix, iy = thin(len(sample.xs), st), thin(len(sample.ys), st)
        xs, ys, vgrid = sample.xs[ix], sample.ys[iy], sample.velocity[np.ix_(iy, ix)]
    cell = max((x1 - x0) / max(len(xs) - 1, 1), (y1 - y0) / max(len(ys) - 1, 1))
    seeds = np.concatenate((grid_seeds(xs, ys, vgrid), _singular_seeds(field, cell)), axis=0)
    pad = 0.05 * extent
    lo, hi = np.array([x0 - pad, y0 - pad]), np.array([x1 + pad, y1 + pad])
    seeds = seeds[np.all((seeds >= lo) & (seeds <= hi), axis=1)]
    holo = nw.holo(field, _largest_coordinate(box))
    centre = _centre_seeds(field, holo, extent, cell)
    centre = centre[(centre.real >= lo[0]) & (centre.real <= hi[0]) & (centre.imag >= lo[1])
                    & (centre.imag <= hi[1])]
    # The closed-form seeds first: they converge in a pass or two, and the grid's seeds
    # that follow them there are dropped.
    base = np.concatenate((centre, seeds[:, 0] + 1j * seeds[:, 1]))
    none = np.zeros(0, dtype=np.complex128)
    found, _ = _refine(field, holo, base, lo, hi, extent, tol, max_iter, none,
                       np.zeros(0))
    if found.size == 0:
        return CriticalPoints()
    zc, res, scale, kscale, jacs, partner = _evaluate(field, holo, found, box, extent, tol)
    degenerate = partner <= rtol_degenerate * scale / kscale
    near_merge = (partner < 2 * cell) & ~degenerate
    if near_merge.any():  # (partner is inf where J is far from singular: the usual case)
        # A near merge: a second zero about ``partner`` away, in a direction the linear
        # model cannot give (two saddles merging leave J = 0): rings of seeds round it.
        rho = partner[near_merge]
        ring = (zc[near_merge][:, None, None] + rho[:, None, None]
                * np.array([1.0, 2.0])[None, :, None] * _PARTNER_RING[None, None, :])
        known_r = np.minimum(1e-4 * extent, 0.1 * scale / kscale)
        known_r[near_merge] = 0.1 * rho
        more, _ = _refine(field, holo, ring.reshape(-1), lo, hi, extent, tol, max_iter, zc,
                          known_r)
        if more.size:
            z2, r2, s2, k2, j2, p2 = _evaluate(field, holo, more, box, extent, tol)
            zc, res = np.concatenate((zc, z2)), np.concatenate((res, r2))
            scale, kscale = np.concatenate((scale, s2)), np.concatenate((kscale, k2))
            jacs, partner = np.concatenate((jacs, j2)), np.concatenate((partner, p2))
            degenerate = partner <= rtol_degenerate * scale / kscale
    if zc.shape[0] == 0:
        return CriticalPoints()
    # Deduplicate: degenerate points first (best residual first), each taking the points
    # within 1e-3 S / K of it; then every other point those within 1e-6 * extent.
    if degenerate.any():
        order = np.lexsort((res, ~degenerate))
        reach = np.full(zc.shape[0], 1e-6 * extent)
        reach[degenerate] = np.maximum(
            reach[degenerate], _DEGENERATE_MERGE * scale[degenerate] / kscale[degenerate])
        reach = reach[order]
        radius: NDArray[np.float64] | float = np.maximum(reach[:, None], reach[None, :])
    else:
        order = np.argsort(res)
        radius = 1e-6 * extent
    zc, res, jacs, degenerate = zc[order], res[order], jacs[order], degenerate[order]
    dup = np.triu(np.abs(zc[:, None] - zc[None, :]) < radius, 1).any(axis=0)
    keep = ~dup
    zc, res, jacs, degenerate = zc[keep], res[keep], jacs[keep], degenerate[keep]
    cand = np.stack((zc.real, zc.imag), axis=-1)
    inside = inside_obstacles(field, cand)
    if not include_inside:
        cand, res, jacs, degenerate, inside = (cand[~inside], res[~inside], jacs[~inside],
                                               degenerate[~inside], inside[~inside])
    kinds, eigs = classify_many(jacs, rtol_kind, degenerate=degenerate)
    # By y, then x; y rounded so that points on one axis keep their x order.
    order = np.lexsort((cand[:, 0], np.round(cand[:, 1] / (1e-9 * extent))))
    # One object per critical point (a handful), not a loop over grid points.
    return CriticalPoints([CriticalPoint(
        position=cand[i].copy(), kind=kinds[i], eigenvalues=eigs[i].copy(),
        jacobian=jacs[i].copy(), residual=float(res[i]), inside_obstacle=bool(inside[i]))
        for i in order])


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
