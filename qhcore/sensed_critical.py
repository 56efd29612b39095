"""The robot's field analysed: its critical points, which of them are traps, and the
goal's own node (:class:`qhcore.sensed.SensedField` evaluates the field).

Where the robot stops is where its field vanishes, not the scene's. A sensor range
makes zeros at the edge of the range (the obstacle terms grow in across the fade band
until they cancel the goal's pull): stable ones are traps. Obstacles in range of the goal
move the goal's own stable node: when it leaves the goal radius the robot stops short.
In human runs the human is the goal: a walking human's own node is the point ahead of it
where its pull balances its velocity (the matching term), found the same way.

Critical points (:func:`critical_points`): seeded from the sign changes and the local
minima of |v| on a grid (:mod:`qhcore._seeds`), rings round the singular centres
(obstacles, the human, a harmonic goal), the goal, and points along the edge of the range
of each obstacle; refined by damped Newton, all seeds at once; merged; classified by
:func:`qhcore.critical.classify_many` on the central-difference Jacobian
(:meth:`qhcore.sensed.SensedField.jacobian`). Stable nodes and stable foci other than the
goal's own node (the human's, in human runs) are flagged ``trap``.

Newton (:func:`refine`) takes the complex step of :mod:`qhcore._newton` on the field and
its analytic Jacobian evaluated together (:meth:`qhcore.sensed.SensedField.evaluate`).
Fields with a hard cut-off are analysed as a thin fade
(:meth:`qhcore.sensed.SensedField.analysed`).

The goal's own node (:func:`goal_node`) is found by continuation: the zero of
the goal-only field (the goal, and the uniform flow if any) is followed as the obstacle
terms are scaled from 0 to 1 (``obstacle_weight = s * w``), by predictor-corrector steps
(a tangent step, then Newton) whose length adapts: halved where Newton does not contract,
doubled after easy steps. If it survives to s = 1 the point it reaches is the goal's
node, shifted by the obstacles; if it is lost on the way (it meets a saddle and both
vanish: the fold docs/design.md describes near k_t = 0.63 with every obstacle sensed; or it
turns unstable) the goal has no node and every stable point is a trap. A harmonic goal is
a singular sink, never shifted: it has no node to continue.

A standing human makes every point of the middle of its follow band (``D_r <= r <= D_a``,
see :mod:`qhcore.human`) a rest point: a ring of zeros, not isolated critical points. When
no obstacle acts there it is left out of the critical points.

>>> from qhcore.scene import resolve_scene
>>> from qhcore.sensed import SensedField
>>> from qhcore.world import build_world
>>> sf = SensedField.from_world(build_world(resolve_scene("fig4_holonomic_go_round")))
>>> [(cp.kind, cp.trap) for cp in critical_points(sf) if cp.kind == "stable node"]
[('stable node', False)]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore import human as hm
from qhcore._newton import is_stable, newton_step
from qhcore._seeds import grid_seeds
from qhcore.critical import KINDS, CriticalPoint, classify_many
from qhcore.field import grid_points, inside_obstacles
from qhcore.types import ComplexArray, FloatArray

if TYPE_CHECKING:  # (qhcore.sensed imports this module: its methods call these functions)
    from qhcore.sensed import SensedField

__all__ = ["SensedCriticalPoint", "critical_points", "equilibria_near", "goal_node", "refine"]

_CORRECTOR_ITERATIONS = 10
"""Newton iterations of one continuation step of :func:`goal_node`."""
_MIN_SCALE_STEP = 2.0**-20
"""The smallest continuation step of :func:`goal_node` (in the obstacle scale): the node is
lost when a step this small fails."""


@dataclass(frozen=True, eq=False)
class SensedCriticalPoint(CriticalPoint):
    """A critical point of the robot's field; ``trap``: a stable node (or focus) that is not
    the goal's own node, where a robot can come to rest away from the goal."""

    trap: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The records of ``critical_points`` (:meth:`CriticalPoint.to_dict`) plus ``trap``."""
        out = super().to_dict()
        out["trap"] = bool(self.trap)
        return out


def refine(sensed: SensedField, seeds: ArrayLike, max_iter: int = 60,
           tol: float = 1e-11) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """Damped Newton from every seed (S, 2) at once: ``(points (S, 2), converged (S,),
    |v| (S,))``. A step is cut to 0.1 x extent and to half the distance to the
    nearest singular point; a step that does not lower |v| is halved. Converged means
    |v| <= ``tol`` x :attr:`~qhcore.sensed.SensedField.speed_scale`.

    One evaluation per iteration (:meth:`~qhcore.sensed.SensedField.evaluate`: the field
    and its analytic Jacobian at every live trial point); a seed leaves the loop as soon as
    it converges, stalls (8 halvings in a row), or runs off farther than
    :attr:`~qhcore.sensed.SensedField.far_margin` beyond the circle through the corners of
    the bounds."""
    base = np.array(seeds, dtype=np.float64).reshape(-1, 2)
    n = base.shape[0]
    conv = np.zeros(n, bool)
    res = np.full(n, np.inf)
    if n == 0:
        return base, conv, res
    target = tol * sensed.speed_scale
    max_step = 0.1 * sensed.extent
    min_step = 1e-15 * sensed.extent
    (x0, y0), (x1, y1) = sensed.world.bounds
    centre = complex(0.5 * (x0 + x1), 0.5 * (y0 + y1))
    far = 0.5 * math.hypot(x1 - x0, y1 - y0) + sensed.far_margin
    out = base[:, 0] + 1j * base[:, 1]
    z = out.copy()
    ids = np.arange(n)
    step = np.zeros(n, dtype=np.complex128)
    best = np.full(n, np.inf)
    stall = np.zeros(n, np.int64)
    for _ in range(max_iter):
        if ids.size == 0:
            break
        trial = z + step
        w, al, be, near, _ = sensed.evaluate(trial)
        r = np.abs(w)
        better = r < best  # False for NaN
        np.copyto(z, trial, where=better)
        np.copyto(best, r, where=better)
        stall += 1
        np.copyto(stall, 0, where=better)
        # The Newton step from the trial, cut to the limits; kept where it improved.
        d = newton_step(w, al, be)
        lim = near
        lim *= 0.5
        np.minimum(lim, max_step, out=lim)
        size = np.abs(d)
        np.maximum(size, 1e-300, out=size)
        lim /= size
        np.minimum(lim, 1.0, out=lim)
        d *= lim
        step *= 0.5
        np.copyto(step, d, where=better)
        keep = best > target
        keep &= stall < 8
        keep &= np.isfinite(best)
        keep &= np.abs(step) > min_step
        keep &= np.abs(z - centre) <= far
        if not keep.all():
            gone = ~keep
            out[ids[gone]] = z[gone]
            res[ids[gone]] = best[gone]
            conv[ids[gone]] = best[gone] <= target
            ids, z, step, best, stall = ids[keep], z[keep], step[keep], best[keep], stall[keep]
    out[ids] = z
    res[ids] = best
    return np.stack((out.real, out.imag), axis=-1), conv, res


def _seeds(sensed: SensedField, grid: int) -> FloatArray:
    """Newton's seeds: the grid's (:func:`qhcore._seeds.grid_seeds`), rings round the
    singular centres, the goal, and points along the edge of each obstacle's range and of
    the human's (in the bounds padded by 5 %)."""
    (x0, y0), (x1, y1) = sensed.world.bounds
    xs, ys, pts = grid_points(sensed.world.bounds, grid, grid, np.float64)
    out = [grid_seeds(xs, ys, sensed.velocity(pts))]
    cell = max((x1 - x0), (y1 - y0)) / (grid - 1)
    ang = 2 * np.pi * np.arange(6) / 6
    unit = np.stack((np.cos(ang), np.sin(ang)), -1)
    sing = sensed.singular_points()
    if sing.shape[0]:
        out.append((sing[:, None, :] + 0.3 * cell * unit).reshape(-1, 2))
    f = sensed.world.field
    if f.goal is not None:
        out.append(np.asarray(f.goal, dtype=np.float64)[None])
    rng = sensed.sensor_range
    if math.isfinite(rng) and f.n_obstacles:
        # Along the edge of each obstacle's range (the middle of its fade band).
        k = 96
        t = 2 * np.pi * np.arange(k) / k
        u = np.stack((np.cos(t), np.sin(t)), -1)
        for off in (rng - 0.5 * sensed.fade, rng - 0.05 * sensed.fade, rng - 0.95 * sensed.fade):
            sq = u / np.abs(u).max(-1, keepdims=True)
            for c, rad, is_sq in zip(f.centres, f.radii, f.square, strict=True):
                shape = rad * sq + off * u if is_sq else (rad + off) * u
                out.append(c + shape)
    if sensed.human is not None and math.isfinite(rng):
        k = 96
        t = 2 * np.pi * np.arange(k) / k
        out.append(sensed.human.position + (rng - 0.5 * sensed.human_fade) * np.stack(
            (np.cos(t), np.sin(t)), -1))
    seeds = np.concatenate(out, axis=0)
    pad = 0.05 * sensed.extent
    lo, hi = np.array([x0 - pad, y0 - pad]), np.array([x1 + pad, y1 + pad])
    return seeds[np.all((seeds >= lo) & (seeds <= hi), axis=1)]


def _rest_ring(sensed: SensedField, p: FloatArray) -> NDArray[np.bool_]:
    """(P,) points in the middle of a standing human's follow band (a ring of rest
    points, where the human's terms vanish identically)."""
    hp, hs = sensed.world.human, sensed.human
    if hp is None or hs is None or np.any(hs.velocity != 0):
        return np.zeros(p.shape[0], bool)
    width = hp.follow_distance - hp.safety_distance
    d_r = hp.safety_distance + hm.SETTLE_FRACTION * width
    d_a = hp.follow_distance - hm.SETTLE_FRACTION * width
    r = np.hypot(p[:, 0] - hs.position[0], p[:, 1] - hs.position[1])
    return (r >= d_r * (1 - 1e-9)) & (r <= d_a * (1 + 1e-9))


def critical_points(sensed: SensedField, grid: int = 64) -> list[SensedCriticalPoint]:
    """Every isolated zero of the field inside the bounds (analysed with thin fades for
    hard cut-offs), sorted by (y, x), stable ones other than the goal's node flagged
    ``trap``. Zeros at a singular centre are never reported."""
    sf = sensed.analysed()
    seeds = _seeds(sf, grid)
    pts, conv, res = refine(sf, seeds)
    pts, res = pts[conv], res[conv]
    (x0, y0), (x1, y1) = sensed.world.bounds
    ok = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
    sing = sf.singular_points()
    if sing.shape[0] and pts.shape[0]:
        near = np.hypot(*(pts[:, None, :] - sing[None]).transpose(2, 0, 1)).min(1)
        ok &= near > 1e-7 * sensed.extent
    ok &= ~_rest_ring(sf, pts)
    pts, res = pts[ok], res[ok]
    if pts.shape[0] == 0:
        return []
    order = np.argsort(res)
    pts, res = pts[order], res[order]
    # Merge: each point, best residual first, takes every later one within 1e-6 x extent
    # (one pass per distinct point).
    keep: list[int] = []
    rest = np.arange(pts.shape[0])
    zc = pts[:, 0] + 1j * pts[:, 1]
    while rest.size:
        i = int(rest[0])
        keep.append(i)
        rest = rest[np.abs(zc[rest] - zc[i]) >= 1e-6 * sensed.extent]
    pts, res = pts[keep], res[keep]
    jacs = sf.jacobian(pts)
    kinds, eigs = classify_many(jacs)
    inside = inside_obstacles(sensed.world.field, pts)
    node = goal_node(sf)
    trap = np.array([k in ("stable node", "stable focus") for k in kinds])
    if node is not None:
        trap &= np.hypot(pts[:, 0] - node[0], pts[:, 1] - node[1]) > 1e-6 * sensed.extent
    order = np.lexsort((pts[:, 0], np.round(pts[:, 1] / (1e-9 * sensed.extent))))
    return [SensedCriticalPoint(position=pts[i].copy(), kind=kinds[i],
                                eigenvalues=eigs[i].copy(), jacobian=jacs[i].copy(),
                                residual=float(res[i]), inside_obstacle=bool(inside[i]),
                                trap=bool(trap[i])) for i in order]


def goal_node(sensed: SensedField, steps: int = 64) -> FloatArray | None:
    """The goal's own stable node (2,), followed from the goal-only field's zero as the
    obstacle terms are scaled from 0 to 1 (see the module docstring). In human runs
    the human is the goal: the node of the human's terms alone (a walking human's
    resting point ahead of it). None for a harmonic goal or none, a standing human (a
    ring of rest points) and when the node is lost on the way.

    Predictor-corrector continuation in the scale s: a tangent step dp/ds = -J^-1
    dv/ds (dv/ds: the obstacle terms), then Newton at the new s. A step whose Newton
    does not contract (a step not below half the last, above 1e-10 x extent), does not
    converge in ``_CORRECTOR_ITERATIONS``, converges to an unstable point or moves more
    than 0.1 x extent is halved; the node is lost when even a step of
    ``_MIN_SCALE_STEP`` fails. Steps start at ``8 / steps`` (1/8) and double, up to
    that, after corrections of at most two Newton iterations."""
    sf = sensed.analysed()
    target = 1e-12 * sf.speed_scale
    p = _goal_only_zero(sf, target)
    if p is None:
        return None
    z = np.array([complex(p[0], p[1])])
    _, al, be, _, w_obs = sf.evaluate(z, 0.0, obstacles=True)
    ds_max = min(1.0, 8.0 / steps)
    ds, s = ds_max, 0.0
    while s < 1.0:
        h = min(ds, 1.0 - s)
        step = _continue(sf, z, al, be, w_obs, s + h, h, target)
        if step is None:
            ds = 0.5 * h
            if ds < _MIN_SCALE_STEP:
                return None
            continue
        z, al, be, w_obs, iters = step
        s += h
        if iters <= 2:
            ds = min(2.0 * h, ds_max)
    return np.array([z[0].real, z[0].imag])


def _continue(sensed: SensedField, z: ComplexArray, al: ComplexArray, be: ComplexArray,
              w_obs: ComplexArray, s: float, h: float, target: float
              ) -> tuple[ComplexArray, ComplexArray, ComplexArray, ComplexArray,
                         int] | None:
    """One continuation step to scale s (h after the point z (1,), whose Jacobian and
    obstacle terms are al, be and w_obs): the converged point with its own, and the
    Newton iterations it took; None when the step fails."""
    zk = z + h * newton_step(w_obs, al, be)  # the tangent predictor: J dz = -dv/ds ds
    last = math.inf
    floor = 1e-10 * sensed.extent
    for k in range(_CORRECTOR_ITERATIONS + 1):
        w, al_k, be_k, _, wo = sensed.evaluate(zk, s, obstacles=True)
        if float(np.abs(w[0])) <= target:
            if is_stable(al_k[0], be_k[0]):
                return zk, al_k, be_k, wo, k
            return None
        if k == _CORRECTOR_ITERATIONS:
            return None
        d = newton_step(w, al_k, be_k)
        size = float(np.abs(d[0]))
        if not math.isfinite(size) or size == 0 or (size > 0.5 * last and size > floor):
            return None  # no Newton step (J singular), or not contracting
        last = size
        zk = zk + d
        if float(np.abs(zk[0] - z[0])) > 0.1 * sensed.extent:
            return None
    return None


def _goal_only_zero(sensed: SensedField, target: float) -> FloatArray | None:
    """The stable zero of the field without obstacles, or None."""
    f = sensed.world.field
    hp, hs = sensed.world.human, sensed.human
    if hp is not None and hs is not None:
        speed = float(np.hypot(*hs.velocity))
        if speed == 0.0:
            return None
        width = hp.follow_distance - hp.safety_distance
        d_a = hp.follow_distance - hm.SETTLE_FRACTION * width
        start = hs.position + hs.velocity * ((d_a + 1e-3 * width) / speed)
        return _newton_at(sensed, start, 0.0, target)
    if f.goal is None or f.goal_model == "harmonic":
        return None
    goal = np.asarray(f.goal, dtype=np.float64)
    if f.uniform == (0.0, 0.0):
        return goal
    return _newton_at(sensed, goal, 0.0, target)


def _newton_at(sensed: SensedField, p: FloatArray, s: float, target: float) -> FloatArray | None:
    """Newton on the field with obstacle terms scaled by s, from p; None when it does
    not converge to a stable point within 0.1 x extent."""
    start = complex(p[0], p[1])
    z = np.array([start])
    for _ in range(30):
        w, al, be, _, _ = sensed.evaluate(z, s)
        if float(np.abs(w[0])) <= target:
            return np.array([z[0].real, z[0].imag]) if is_stable(al[0], be[0]) else None
        d = newton_step(w, al, be)
        if not np.isfinite(d[0]) or d[0] == 0:
            return None
        z = z + d
        if abs(z[0] - start) > 0.1 * sensed.extent:
            return None
    return None


def equilibria_near(sensed: SensedField, points: ArrayLike
                    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.int8]]:
    """Newton from each point (P, 2) at once (where robots have stopped): the zero each
    converges to (P, 2), whether it did (P,), and its kind as an index into
    :data:`qhcore.critical.KINDS` (P,) (-1 where none)."""
    sf = sensed.analysed()
    pts, conv, _ = refine(sf, points)
    code = np.full(pts.shape[0], -1, np.int8)
    if conv.any():
        kinds, _ = classify_many(sf.jacobian(pts[conv]))
        code[conv] = [KINDS.index(k) for k in kinds]
    return pts, conv, code
