"""The complex Newton step of qhcore's root finders, and the scene's field in the complex
form it iterates on (shared by :mod:`qhcore.critical`, :mod:`qhcore.continuation` and
:mod:`qhcore.sensed_critical`).

Points and velocities are complex numbers z = x + i y, v = v_x + i v_y. The Jacobian
J = dv/dp of every field here acts on a displacement as the real-linear map
J dz = alpha dz + beta conj(dz) (Wirtinger derivatives: det J = |alpha|^2 - |beta|^2,
tr J = 2 Re alpha), and :func:`newton_step` solves J d = -v in those terms.

The scene's field (:class:`qhcore.field.CompiledField`) splits into a holomorphic part and
radial terms. The holomorphic part (sources, vortices, uniform flow, a harmonic goal) is
w(z) = v_x - i v_y = conj(U) + sum_m a_m / (z - z_m) (:class:`Holo`; beta = conj(w'),
alpha = 0); the quasi-harmonic goal and the human are radial, v = -H(r) (p - c) (real
alpha). :func:`newton` evaluates both, with the scale convergence is measured against.

>>> import numpy as np
>>> d = newton_step(np.array([1 + 2j]), np.array([2.0 + 0j]), np.array([0j]))
>>> d  # J = 2 I: the step is -v / 2
array([-0.5-1.j])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.sparse.csgraph import connected_components

from qhcore.field import CompiledField
from qhcore.types import ComplexArray, FloatArray

__all__ = ["ROUNDING", "SAME_CENTRE", "Holo", "goal_v_beta", "holo", "holo_at_k_t",
           "human_terms", "is_stable", "jacobian_matrix", "merged_poles", "newton",
           "newton_step"]


def newton_step(v: ComplexArray, alpha: ComplexArray | FloatArray | float,
                beta: ComplexArray) -> ComplexArray:
    """The Newton step d with J d = -v, J the real-linear map dz -> alpha dz + beta conj(dz).

    Parameters
    ----------
    v
        (S,) the field's value, v_x + i v_y (or any function with that Jacobian).
    alpha, beta
        (S,) the Jacobian's Wirtinger derivatives (alpha may be real, or a scalar).

    Returns
    -------
    ComplexArray
        (S,) d = (beta conj(v) - conj(alpha) v) / det J, det J = |alpha|^2 - |beta|^2;
        zero where det J is 0.
    """
    det = np.abs(alpha)
    det *= det
    b2 = np.abs(beta)
    b2 *= b2
    det -= b2
    d = beta * np.conj(v)
    d -= np.conj(alpha) * v
    d /= np.where(np.abs(det) > 1e-300, det, np.inf)
    return d


def jacobian_matrix(alpha: ComplexArray, beta: ComplexArray) -> FloatArray:
    """(..., 2, 2) real Jacobians J[i, j] = dv_i / dp_j of dz -> alpha dz + beta conj(dz).

    >>> jacobian_matrix(np.array([1.0 + 0j]), np.array([0.5 + 0j])).tolist()
    [[[1.5, -0.0], [0.0, 0.5]]]
    """
    jac = np.empty((*np.shape(alpha), 2, 2))
    s, t = alpha + beta, alpha - beta
    jac[..., 0, 0] = s.real
    jac[..., 1, 0] = s.imag
    jac[..., 0, 1] = -t.imag
    jac[..., 1, 1] = t.real
    return jac


def is_stable(alpha: complex, beta: complex) -> bool:
    """tr J < 0 and det J > 0 for dz -> alpha dz + beta conj(dz): a stable node or focus."""
    return bool(alpha.real < 0 and abs(alpha) ** 2 - abs(beta) ** 2 > 0)


# --------------------------------------------------------------------------- the scene's field


@dataclass(frozen=True, eq=False)
class Holo:
    """The holomorphic terms as complex arrays: w(z) = w0 + sum_m a_m / (z - z_m)."""

    z: ComplexArray  # (M,) poles (obstacles, then a harmonic goal)
    a: ComplexArray  # (M,) q_i - i k_t c_i, or -k_g for a harmonic goal
    w0: complex  # conj(U)
    abs_a: FloatArray  # (M,) |a_m|
    sing: ComplexArray  # (M + 1 with a human,) every singular centre: z, the human
    rounding: FloatArray  # (M [+ 1],) ROUNDING |residue| |p|max: |a_m|, then q_h


def holo(field: CompiledField, coord: float = 1.0) -> Holo:
    """The holomorphic terms of ``field``; ``coord``: the largest |p| Newton visits (the
    padded bounds' corner), units."""
    z = field.centres[:, 0] + 1j * field.centres[:, 1]
    a = field.q - 1j * field.k_t * field.circulation
    if field.goal is not None and field.goal_model == "harmonic":
        z = np.append(z, field.goal[0] + 1j * field.goal[1])
        a = np.append(a, -field.k_g + 0j)
    a = a.astype(np.complex128)
    z = z.astype(np.complex128)
    z, a = merged_poles(z, a, coord)
    sing = z if field.human is None else np.append(z, complex(*field.human.position))
    abs_a = np.abs(a)
    abs_sing = abs_a if field.human is None else np.append(abs_a, field.human.q)
    return Holo(z=z, a=a, w0=complex(field.uniform[0], -field.uniform[1]), abs_a=abs_a,
                 sing=sing, rounding=ROUNDING * coord * abs_sing)


def holo_at_k_t(base: Holo, field: CompiledField, coord: float) -> Holo:
    """:func:`holo` of ``field``, a field that differs from the one ``base`` was made from
    only in k_t and whose centres are distinct (none merged): only the residues
    q - i k_t c change, so the merging pass is skipped."""
    a = (field.q - 1j * field.k_t * field.circulation).astype(np.complex128)
    if base.z.size > field.n_obstacles:
        a = np.append(a, -field.k_g + 0j)
    abs_a = np.abs(a)
    abs_sing = abs_a if field.human is None else np.append(abs_a, field.human.q)
    return replace(base, a=a, abs_a=abs_a, rounding=ROUNDING * coord * abs_sing)


def merged_poles(z: ComplexArray, a: ComplexArray, coord: float
                  ) -> tuple[ComplexArray, ComplexArray]:
    """Poles ``z`` (M,) with residues ``a`` (M,), those closer than :data:`SAME_CENTRE`
    x ``coord`` to each other made one pole with the summed residue, and poles whose
    residues cancel dropped.

    a/0 would poison the closed-form seeds, and two poles a few ulps of ``coord`` apart are
    one pole to every point Newton visits: their difference from one pole is a dipole,
    below the tolerance everywhere a point is reported. Left apart, two opposite sources
    1e-38 apart in no other flow made the whole plane |v| <= tol S."""
    if z.size < 2:
        return z, a
    close = np.abs(z[:, None] - z[None, :]) <= SAME_CENTRE * coord
    if np.count_nonzero(close) == z.size:  # only the diagonal: the usual case
        return z, a
    n, which = connected_components(close, directed=False)
    count = np.bincount(which, minlength=n)
    zm = (np.bincount(which, z.real, n) + 1j * np.bincount(which, z.imag, n)) / count
    am = np.bincount(which, a.real, n) + 1j * np.bincount(which, a.imag, n)
    keep = am != 0
    return zm[keep].astype(np.complex128), am[keep].astype(np.complex128)


SAME_CENTRE = 1e-15
"""Centres closer than this times the largest coordinate are one centre (a few ulps)."""

ROUNDING = 1e-4
"""The scale S gets this times |J| |p|max of the nearest singular term (and |J| |p| of the
human term): v is known only to about |J| eps |p| (the position's rounding), and a zero a
few 1e-6 x extent from a centre, or just beyond the human's D_a, must still pass
|v| <= tol S."""


_Terms = tuple[ComplexArray, FloatArray, ComplexArray,
               FloatArray, FloatArray | None]


def _radial(field: CompiledField, z: ComplexArray, with_k: bool = False
            ) -> _Terms | None:
    """The radial terms (quasi-harmonic goal, human) at z (S,): ``(v, alpha, beta, scale,
    kscale)`` or None without any. Each is v = -H(r) e round its centre c (e = z - c), with
    J dz = alpha dz + beta conj(dz): alpha = -(H + r^2 H_s), beta = -H_s e^2 (H_s =
    dH/d(r^2)), so alpha = -(f / r + f') / 2 and beta = (f / r - f') e^2 / (2 r^2) for the
    human's v = -f(r) e / r. ``scale`` is the size of the term(s) (|v| parts), ``kscale``
    (with ``with_k``) the size of their Jacobians, |alpha| + |beta|."""
    goal = _goal_terms(field, z, with_k) if (
        field.goal is not None and field.goal_model != "harmonic") else None
    if field.human is None:
        return goal
    human = human_terms(field, z, with_k)
    if goal is None:
        return human
    v, alpha, beta, scale, kscale = goal
    v += human[0]
    alpha += human[1]
    beta += human[2]
    scale += human[3]
    if kscale is not None and human[4] is not None:
        kscale += human[4]
    return v, alpha, beta, scale, kscale


def _goal_terms(field: CompiledField, z: ComplexArray, with_k: bool) -> _Terms:
    """The quasi-harmonic goal's -k_g h(r) e, h = (1 - exp(-k r^2)) / r^2 (see _radial)."""
    assert field.goal is not None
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
    v = h * e
    np.negative(v, out=v)
    scale = h * np.sqrt(r2)
    scale += kg * math.sqrt(k)
    hr *= -0.5 * kg  # -k_g h'
    alpha = hr * r2
    alpha -= h
    beta = hr * e
    beta *= e
    kscale = None
    if with_k:
        kscale = np.abs(alpha)
        kscale += np.abs(hr) * r2
    return v, alpha, beta, scale, kscale


def goal_v_beta(field: CompiledField, z: ComplexArray
                 ) -> tuple[ComplexArray, ComplexArray]:
    """The quasi-harmonic goal's v and beta only (:func:`_goal_terms`), for a few points."""
    assert field.goal is not None
    e = z - complex(field.goal[0], field.goal[1])
    r2 = np.maximum(e.real * e.real + e.imag * e.imag, 1e-300)
    k, kg = field.k, field.k_g
    s = k * r2
    em1 = np.expm1(-s)
    h = -em1 / r2
    hr = (2 * k * (em1 + 1) + 2 * em1 / r2) / r2
    small = s < 1e-3
    if small.any():
        h = np.where(small, k * (1 - s / 2 + s * s / 6), h)
        hr = np.where(small, k * k * (-1 + 2 * s / 3 - s * s / 4), hr)
    return (-kg * h) * e, ((-0.5 * kg) * hr) * (e * e)


def human_terms(field: CompiledField, z: ComplexArray, with_k: bool) -> _Terms:
    """The human's -(f(r) / r) e (see _radial and :func:`qhcore.field.human_speed`)."""
    t = field.human
    assert t is not None
    e = z - complex(*t.position)
    r = np.maximum(np.abs(e), field.core_radius)
    # f and f' (:func:`qhcore.field.human_speed_and_slope`) without masks: with
    # rho = max(r - D_a, 0), s = k_a rho^2 and g = (1 - e^-s) / s, the attraction is
    # k_h k_a rho g and its slope k_h k_a (2 e^-s - g) (for rho > 0); the source
    # -q_h max(D_r - r, 0) / (r D_r) and its slope q_h / r^2 (for r < D_r).
    rho = np.maximum(r - t.outer, 0.0)
    s = np.maximum(t.k * rho * rho, 1e-300)
    em1 = np.expm1(-s)
    g = -em1 / s
    f = (t.gain * t.k) * rho * g
    df = (t.gain * t.k) * (2.0 * (em1 + 1.0) - g) * (rho > 0)
    f -= (t.q / t.inner) * np.maximum(t.inner - r, 0.0) / r
    df += (t.q / (r * r)) * (r < t.inner)
    hh = f / r
    v = -hh * e
    alpha = -0.5 * (hh + df)
    beta = (0.5 * (hh - df) / (r * r)) * e * e
    scale = np.where(r < t.inner, t.q * (1.0 / r + 1.0 / t.inner), np.abs(f))
    kscale = np.abs(alpha) + np.abs(beta)
    # Just beyond D_a the attraction is k_h k_a (r - D_a): r - D_a has cancelled digits.
    scale += ROUNDING * kscale * (np.abs(z) + abs(complex(*t.position)))
    if not with_k:
        kscale = None
    return v, alpha, beta, scale, kscale


def newton(
    field: CompiledField, holo: Holo, z: ComplexArray, with_k: bool = False
) -> tuple[ComplexArray, ComplexArray, FloatArray,
           FloatArray, FloatArray | None]:
    """Velocity, Newton step, scale and nearest singular distance at z = x + i y (S,).

    Returns ``(v, delta, scale, near, kscale)``: v = v_x + i v_y (S,); delta = -J^{-1} v
    (S,), zero where J is singular; ``scale`` (S,) is |U| + sum_m |a_m| / |p - z_m| + the
    radial terms' speeds (the size of the terms that cancel at a stagnation point:
    convergence is relative to it); ``near`` (S,) is the distance to the nearest singular
    point; ``kscale`` (S,) (None unless ``with_k``) is sum_m |a_m| / |p - z_m|^2 + the
    radial terms' |alpha| + |beta|: the size of the terms of J (degeneracy is relative to it).

    J acts on a displacement as J dz = alpha dz + beta conj(dz) (alpha real): the
    holomorphic part gives beta = conj(w'), each radial term adds its alpha and beta
    (:func:`_radial`); delta is :func:`newton_step`'s.
    """
    n = z.shape[0]
    alpha: FloatArray | float = 0.0
    kscale: FloatArray | None = None
    nearest: ComplexArray | None = None
    m = holo.z.size
    if holo.sing.size:
        ds = z[:, None] - holo.sing
        ad = np.abs(ds)
        if ad.min() < field.core_radius:
            tiny = ad < field.core_radius
            ds[tiny] = field.core_radius
            ad[tiny] = field.core_radius
        idx = ad.argmin(axis=1)
        rows = np.arange(n)
        near = ad[rows, idx]
        nearest = ds[rows, idx]
        rounding = near * near
        np.divide(holo.rounding[idx], rounding, out=rounding)
    else:
        near = np.full(n, np.inf)
        rounding = None
    if m:
        d = ds if m == holo.sing.size else ds[:, :m]
        adp = ad if m == holo.sing.size else ad[:, :m]
        inv = 1.0 / d
        t = holo.a * inv
        w = t.sum(axis=1)
        w += holo.w0
        t *= inv
        beta = -np.conj(t.sum(axis=1))  # conj(w'), w' = -sum a / (z - z_m)^2
        if with_k:
            kscale = (holo.abs_a / (adp * adp)).sum(axis=1)
        np.divide(holo.abs_a, adp, out=adp)
        scale = adp.sum(axis=1)
        scale += abs(holo.w0)
    else:
        w = np.full(n, holo.w0, dtype=np.complex128)
        beta = np.zeros(n, dtype=np.complex128)
        scale = np.full(n, abs(holo.w0))
        if with_k:
            kscale = np.zeros(n)
    if rounding is not None:
        scale += rounding
    v = np.conj(w)
    rad = _radial(field, z, with_k)
    if rad is not None:
        v += rad[0]
        alpha = rad[1]
        beta += rad[2]
        scale += rad[3]
        if kscale is not None and rad[4] is not None:
            kscale += rad[4]
    if nearest is None:
        delta = newton_step(v, alpha, beta)
    else:
        # Newton on G = conj(p - z_n) v, z_n the nearest singular point: G has the same
        # zeros but no pole at z_n, so seeds near a body converge quadratically instead of
        # creeping up on it. dG = a dz + b conj(dz) with a = conj(p - z_n) alpha and
        # b = v + conj(p - z_n) beta.
        cn = np.conj(nearest)
        b = cn * beta
        b += v
        delta = newton_step(cn * v, cn * alpha, b)
    return v, delta, scale, near, kscale
