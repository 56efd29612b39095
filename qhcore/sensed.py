"""The robot's field: the command a scene's robot follows, as a field over the plane.

The scene's field (:mod:`qhcore.field`) sees every obstacle everywhere; the robot does
not. At a point p its command (before the speed cap) is what :func:`qhcore.sim.step`
computes for a robot standing at p:

* each obstacle's source and vortex terms weighted by the sensor weight of its surface
  distance from p (:func:`qhcore.robots.sensor_weight`: range R, fade f), the goal term and
  the uniform flow (:func:`qhcore.sim.sensed_velocity`);
* in human runs, the human's terms (:func:`qhcore.human.human_command`) for a human at
  its current position, walking with its current velocity, when p is inside the range
  (``|p - h| <= R``). Out of range the robot drives to where it last saw the human; over
  the plane we take that to be the human's current position (a robot that just lost it),
  so beyond R the command is :func:`qhcore.human.goto_command` towards the human. (Before
  the human is first seen a robot patrols instead: that depends on its history, not on p.)

A car in reverse takes its obstacle terms at its rear bumper, which depends on its
heading: the plane field is the forward-gear one (the command at the front-wheel centre).

Where the robot stops is where *this* field vanishes, not the scene's. A sensor range
makes zeros at the edge of the range (the obstacle terms grow in across the fade band
until they cancel the goal's pull): stable ones are traps. Obstacles in range of the goal
move the goal's own stable node: when it leaves the goal radius the robot stops short.
In human runs the human is the goal: a walking human's own node is the point ahead of it
where its pull balances its velocity (the matching term), found the same way.

Critical points (:meth:`SensedField.critical_points`): seeded from the sign changes and the
local minima of |v| on a grid, rings round the singular centres (obstacles, the human,
a harmonic goal), the goal, and points along the edge of the range of each obstacle;
refined by damped Newton on a central-difference Jacobian, all seeds at once; merged;
classified by :func:`qhcore.critical.classify_many`. Stable nodes and stable foci other
than the goal's own node (the human's, in human runs) are flagged ``trap``.

The goal's own node (:meth:`SensedField.goal_node`) is found by continuation: the zero of
the goal-only field (the goal, and the uniform flow if any) is followed by Newton steps
as the obstacle terms are scaled from 0 to 1 (``obstacle_weight = s * w``). If it
survives to s = 1 the point it reaches is the goal's node, shifted by the obstacles; if
it is lost on the way (it meets a saddle and both vanish: the fold DESIGN.md describes
near k_t = 0.63 with every obstacle sensed) the goal has no node and every stable point is
a trap. A harmonic goal is a singular sink, never shifted: it has no node to continue.

A hard cut-off (``sensor_fade = 0``) makes the field jump at the range, and a robot there
chatters: the command points inwards on one side and outwards on the other. For the
analysis such a field is taken as the limit of a very thin fade, ``THIN_FADE_FRACTION *
R``: a chattering equilibrium becomes a zero inside that thin band and is reported, with
its kind, like any other (a stable one is a trap). :meth:`SensedField.velocity` itself is
the field the robot follows (a hard cut-off stays hard); only the analysis uses the thin
fade. The human's range is always a hard cut-off in the simulation and is analysed the
same way.

A standing human makes every point of the middle of its follow band (``D_r <= r <= D_a``,
see :mod:`qhcore.human`) a rest point: a ring of zeros, not isolated critical points. When
no obstacle acts there it is left out of the critical points.

>>> from qhcore.scene import resolve_scene
>>> from qhcore import sim
>>> sf = SensedField.from_world(sim.build_world(resolve_scene("fig4_holonomic_go_round")))
>>> [(cp.kind, cp.trap) for cp in sf.critical_points() if cp.kind == "stable node"]
[('stable node', False)]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from qhcore import human as hm
from qhcore import robots as rb
from qhcore.critical import KINDS, CriticalPoint, classify_many
from qhcore.field import grid_points, inside_obstacles, velocity
from qhcore.sim import World

__all__ = [
    "THIN_FADE_FRACTION",
    "SensedCriticalPoint",
    "SensedField",
    "SensedGrid",
]

THIN_FADE_FRACTION = 1e-3
"""A hard cut-off is analysed as a fade of this fraction of the range."""
FloatArray = NDArray[np.float64]
_STABLE = (KINDS.index("stable node"), KINDS.index("stable focus"))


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


@dataclass(frozen=True, eq=False)
class SensedGrid:
    """The robot's field on an ``ny x nx`` grid over the bounds, indexed [iy, ix]."""

    xs: NDArray[np.floating]
    ys: NDArray[np.floating]
    velocity: NDArray[np.floating]
    """(ny, nx, 2) units/s."""
    speed: NDArray[np.floating]
    """(ny, nx) |v|, units/s."""
    inside: NDArray[np.bool_]
    """(ny, nx) True inside an obstacle body."""


@dataclass(frozen=True, eq=False)
class SensedField:
    """The command field of a :class:`qhcore.sim.World`'s robot (see the module docstring).

    Build with :meth:`from_world`; ``fade`` is the obstacle fade width used (the world's,
    units) and ``human_fade`` the width over which the human's terms switch at the range
    (0: the simulation's hard cut-off). :meth:`analysed` gives the copy the critical points
    are computed on (hard cut-offs made thin fades).
    """

    world: World
    human: hm.HumanState | None = None
    """The human now (human runs), or None."""
    fade: float = 0.0
    human_fade: float = 0.0

    @classmethod
    def from_world(cls, world: World, human: hm.HumanState | None = None) -> SensedField:
        """The field for ``world``'s robot; ``human`` (human runs) defaults to the human at
        its start."""
        if world.human is not None and human is None and world.human_start is not None:
            human = hm.human_start(world.human, world.human_start)
        if world.human is None:
            human = None
        return cls(world=world, human=human, fade=world.sensor_fade)

    # ------------------------------------------------------------------ evaluation

    @property
    def sensor_range(self) -> float:
        return self.world.sensor_range

    def analysed(self) -> SensedField:
        """The copy used for critical points: a hard cut-off becomes a thin fade."""
        r = self.sensor_range
        if not math.isfinite(r):
            return self
        thin = THIN_FADE_FRACTION * r
        return replace(self, fade=max(self.fade, thin),
                       human_fade=thin if self.human is not None else 0.0)

    def obstacle_weight(self, p: ArrayLike, scale: float = 1.0) -> NDArray[np.floating]:
        """(..., N) sensor weights of the obstacles at points p (..., 2), times ``scale``."""
        pts = np.asarray(p)
        f = self.world.field
        d = rb.surface_distance(f.centres, f.radii, f.square, pts)
        w = rb.sensor_weight(d, self.sensor_range, self.fade)
        if scale != 1.0:
            w = w * scale
        return w.astype(pts.dtype, copy=False) if pts.dtype == np.float32 else w

    def velocity(self, p: ArrayLike, *, obstacle_scale: float = 1.0) -> NDArray[np.floating]:
        """The command (..., 2) at points p (..., 2), units/s, uncapped; float32 points are
        computed in float32 (the display grid), others in float64. ``obstacle_scale``
        multiplies every obstacle term (the continuation of :meth:`goal_node`)."""
        pts = np.asarray(p)
        if pts.dtype != np.float32:
            pts = pts.astype(np.float64, copy=False)
        f = self.world.field
        if f.n_obstacles and (obstacle_scale != 0.0):
            v = velocity(f, pts, obstacle_weight=self.obstacle_weight(pts, obstacle_scale))
        else:
            v = velocity(self.world.goal_field if f.n_obstacles else f, pts)
        if self.human is not None:
            v = v + self._human(pts).astype(v.dtype, copy=False)
        return v

    def _human(self, pts: NDArray[np.floating]) -> FloatArray:
        """The human's terms (..., 2) at points (..., 2), float64."""
        hp, hs = self.world.human, self.human
        assert hp is not None and hs is not None
        flat = pts.reshape(-1, 2).astype(np.float64)
        follow = hm.human_command(hp, flat, hs.position, hs.velocity)
        goto = hm.goto_command(hp, flat, np.broadcast_to(hs.position, flat.shape))
        r = np.hypot(flat[:, 0] - hs.position[0], flat[:, 1] - hs.position[1])
        if self.human_fade > 0:
            w = rb.sensor_weight(r, self.sensor_range, self.human_fade)[:, None]
            out = w * follow + (1.0 - w) * goto
        else:
            out = np.where((r <= self.sensor_range)[:, None], follow, goto)
        return out.reshape(*pts.shape[:-1], 2)

    def jacobian(self, p: ArrayLike, h: float | None = None) -> FloatArray:
        """Central-difference Jacobian dv/dp (..., 2, 2) at points p (..., 2); step ``h``
        (default :attr:`fd_step`), units."""
        pts = np.asarray(p, dtype=np.float64)
        h = self.fd_step if h is None else h
        e = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
        v = self.velocity(pts[..., None, :] + e)  # (..., 4, 2)
        jac = np.empty((*pts.shape[:-1], 2, 2))
        jac[..., :, 0] = (v[..., 0, :] - v[..., 1, :]) / (2 * h)
        jac[..., :, 1] = (v[..., 2, :] - v[..., 3, :]) / (2 * h)
        return jac

    @cached_property
    def extent(self) -> float:
        (x0, y0), (x1, y1) = self.world.bounds
        return max(x1 - x0, y1 - y0)

    @cached_property
    def fd_step(self) -> float:
        """Finite-difference step, units: far below the grid and any fade band."""
        h = 1e-7 * self.extent
        for band in (self.fade, self.human_fade):
            if band > 0:
                h = min(h, 1e-3 * band)
        return h

    def singular_points(self) -> FloatArray:
        """(K, 2) points where the field is singular: obstacle centres, the human, a
        harmonic goal."""
        f = self.world.field
        pts = [f.centres]
        if f.goal is not None and f.goal_model == "harmonic":
            pts.append(np.asarray(f.goal, dtype=np.float64)[None])
        if self.human is not None:
            pts.append(self.human.position[None])
        return np.concatenate(pts, axis=0)

    # ------------------------------------------------------------------ display grid

    def sample(self, nx: int = 158, ny: int = 158,
               dtype: type[np.floating] = np.float32) -> SensedGrid:
        """The field on an ``ny x nx`` grid over the bounds (float32 by default): the
        sandbox's "robot's view" (log10 |v|). The default is about 25 000 points."""
        xs, ys, pts = grid_points(self.world.bounds, nx, ny, dtype)
        v = self.velocity(pts)
        sp = np.hypot(v[..., 0], v[..., 1])
        return SensedGrid(xs=xs, ys=ys, velocity=v, speed=sp,
                          inside=inside_obstacles(self.world.field, pts))

    # ------------------------------------------------------------------ analysis

    @cached_property
    def speed_scale(self) -> float:
        """A typical |v| over the bounds (the median on a 32 x 32 grid), units/s."""
        _, _, pts = grid_points(self.world.bounds, 32, 32, np.float64)
        sp = np.hypot(*np.moveaxis(self.velocity(pts), -1, 0))
        med = float(np.median(sp[np.isfinite(sp)])) if np.isfinite(sp).any() else 1.0
        return med if med > 0 else 1.0

    def refine(self, seeds: ArrayLike, max_iter: int = 60,
               tol: float = 1e-11) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
        """Damped Newton from every seed (S, 2) at once: ``(points (S, 2), converged (S,),
        |v| (S,))``. A step is cut to 0.1 x extent and to half the distance to the
        nearest singular point; a step that does not lower |v| is halved. Converged means
        |v| <= ``tol`` x :attr:`speed_scale`."""
        base = np.array(seeds, dtype=np.float64).reshape(-1, 2)
        n = base.shape[0]
        conv = np.zeros(n, bool)
        res = np.full(n, np.inf)
        if n == 0:
            return base, conv, res
        sing = self.singular_points()
        target = tol * self.speed_scale
        max_step = 0.1 * self.extent
        step = np.zeros_like(base)
        best = np.full(n, np.inf)
        stall = np.zeros(n, np.int64)
        live = np.arange(n)
        for _ in range(max_iter):
            if live.size == 0:
                break
            trial = base[live] + step[live]
            v = self.velocity(trial)
            r = np.hypot(v[:, 0], v[:, 1])
            better = r < best[live]  # False for NaN
            idx = live[better]
            base[idx] = trial[better]
            best[idx] = r[better]
            stall[idx] = 0
            stall[live[~better]] += 1
            step[live[~better]] *= 0.5
            done = best[live] <= target
            conv[live[done]] = True
            if better.any():
                # A new Newton step where the point improved.
                p = base[idx]
                jac = self.jacobian(p)
                det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
                vb = v[better]
                ok = np.abs(det) > 1e-300
                sdet = np.where(ok, det, 1.0)
                dx = -(jac[:, 1, 1] * vb[:, 0] - jac[:, 0, 1] * vb[:, 1]) / sdet
                dy = -(-jac[:, 1, 0] * vb[:, 0] + jac[:, 0, 0] * vb[:, 1]) / sdet
                d = np.stack((dx, dy), -1)
                d[~ok] = 0.0
                length = np.hypot(d[:, 0], d[:, 1])
                lim = np.full(length.shape, max_step)
                if sing.shape[0]:
                    near = np.hypot(*(p[:, None, :] - sing[None]).transpose(2, 0, 1)).min(1)
                    lim = np.minimum(lim, 0.5 * near)
                d *= np.minimum(1.0, lim / np.maximum(length, 1e-300))[:, None]
                step[idx] = d
            keep = ~done & (stall[live] < 8) & np.isfinite(best[live])
            keep &= np.abs(step[live]).max(axis=1) > 1e-15 * self.extent
            live = live[keep]
        res[:] = best
        return base, conv, res

    def _seeds(self, grid: int) -> FloatArray:
        (x0, y0), (x1, y1) = self.world.bounds
        xs, ys, pts = grid_points(self.world.bounds, grid, grid, np.float64)
        v = self.velocity(pts)
        vx, vy = v[..., 0], v[..., 1]

        def steady(pos: NDArray[np.bool_]) -> NDArray[np.bool_]:
            return pos[:-1, :-1] & pos[:-1, 1:] & pos[1:, :-1] & pos[1:, 1:]

        change = ~(steady(vx > 0) | steady(vx < 0) | steady(vy > 0) | steady(vy < 0))
        iy, ix = np.nonzero(change)
        out = [np.stack((0.5 * (xs[ix] + xs[ix + 1]), 0.5 * (ys[iy] + ys[iy + 1])), -1)]
        sp2 = vx * vx + vy * vy
        ring = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], bool)
        is_min = sp2 < ndimage.minimum_filter(sp2, footprint=ring, mode="nearest")
        jy, jx = np.nonzero(is_min)
        out.append(np.stack((xs[jx], ys[jy]), -1))
        cell = max((x1 - x0), (y1 - y0)) / (grid - 1)
        ang = 2 * np.pi * np.arange(6) / 6
        unit = np.stack((np.cos(ang), np.sin(ang)), -1)
        sing = self.singular_points()
        if sing.shape[0]:
            out.append((sing[:, None, :] + 0.3 * cell * unit).reshape(-1, 2))
        f = self.world.field
        if f.goal is not None:
            out.append(np.asarray(f.goal, dtype=np.float64)[None])
        rng = self.sensor_range
        if math.isfinite(rng) and f.n_obstacles:
            # Along the edge of each obstacle's range (the middle of its fade band).
            k = 96
            t = 2 * np.pi * np.arange(k) / k
            u = np.stack((np.cos(t), np.sin(t)), -1)
            for off in (rng - 0.5 * self.fade, rng - 0.05 * self.fade, rng - 0.95 * self.fade):
                sq = u / np.abs(u).max(-1, keepdims=True)
                for c, rad, is_sq in zip(f.centres, f.radii, f.square, strict=True):
                    shape = rad * sq + off * u if is_sq else (rad + off) * u
                    out.append(c + shape)
        if self.human is not None and math.isfinite(rng):
            k = 96
            t = 2 * np.pi * np.arange(k) / k
            out.append(self.human.position + (rng - 0.5 * self.human_fade) * np.stack(
                (np.cos(t), np.sin(t)), -1))
        seeds = np.concatenate(out, axis=0)
        pad = 0.05 * self.extent
        lo, hi = np.array([x0 - pad, y0 - pad]), np.array([x1 + pad, y1 + pad])
        return seeds[np.all((seeds >= lo) & (seeds <= hi), axis=1)]

    def _rest_ring(self, p: FloatArray) -> NDArray[np.bool_]:
        """(P,) points in the middle of a standing human's follow band (a ring of rest
        points, where the human's terms vanish identically)."""
        hp, hs = self.world.human, self.human
        if hp is None or hs is None or np.any(hs.velocity != 0):
            return np.zeros(p.shape[0], bool)
        width = hp.follow_distance - hp.safety_distance
        d_r = hp.safety_distance + hm.SETTLE_FRACTION * width
        d_a = hp.follow_distance - hm.SETTLE_FRACTION * width
        r = np.hypot(p[:, 0] - hs.position[0], p[:, 1] - hs.position[1])
        return (r >= d_r * (1 - 1e-9)) & (r <= d_a * (1 + 1e-9))

    def critical_points(self, grid: int = 64) -> list[SensedCriticalPoint]:
        """Every isolated zero of the field inside the bounds (analysed with thin fades for
        hard cut-offs), sorted by (y, x), stable ones other than the goal's node flagged
        ``trap``. Zeros at a singular centre are never reported."""
        sf = self.analysed()
        seeds = sf._seeds(grid)
        pts, conv, res = sf.refine(seeds)
        pts, res = pts[conv], res[conv]
        (x0, y0), (x1, y1) = self.world.bounds
        ok = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
        sing = sf.singular_points()
        if sing.shape[0] and pts.shape[0]:
            near = np.hypot(*(pts[:, None, :] - sing[None]).transpose(2, 0, 1)).min(1)
            ok &= near > 1e-7 * self.extent
        ok &= ~sf._rest_ring(pts)
        pts, res = pts[ok], res[ok]
        if pts.shape[0] == 0:
            return []
        order = np.argsort(res)
        pts, res = pts[order], res[order]
        close = np.hypot(*(pts[:, None, :] - pts[None]).transpose(2, 0, 1)) < 1e-6 * self.extent
        dup = np.triu(close, 1).any(axis=0)
        pts, res = pts[~dup], res[~dup]
        jacs = sf.jacobian(pts)
        kinds, eigs = classify_many(jacs)
        inside = inside_obstacles(self.world.field, pts)
        node = sf.goal_node()
        trap = np.array([k in ("stable node", "stable focus") for k in kinds])
        if node is not None:
            trap &= np.hypot(pts[:, 0] - node[0], pts[:, 1] - node[1]) > 1e-6 * self.extent
        order = np.lexsort((pts[:, 0], np.round(pts[:, 1] / (1e-9 * self.extent))))
        return [SensedCriticalPoint(position=pts[i].copy(), kind=kinds[i],
                                    eigenvalues=eigs[i].copy(), jacobian=jacs[i].copy(),
                                    residual=float(res[i]), inside_obstacle=bool(inside[i]),
                                    trap=bool(trap[i])) for i in order]

    def goal_node(self, steps: int = 64) -> FloatArray | None:
        """The goal's own stable node (2,), followed from the goal-only field's zero as the
        obstacle terms are scaled from 0 to 1 (see the module docstring). In human runs
        the human is the goal: the node of the human's terms alone (a walking human's
        resting point ahead of it). None for a harmonic goal or none, a standing human (a
        ring of rest points) and when the node is lost on the way."""
        sf = self.analysed()
        target = 1e-12 * sf.speed_scale
        p = sf._goal_only_zero(target)
        if p is None:
            return None
        for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
            p = sf._newton_at(p, float(s), target)
            if p is None:
                return None
        return p

    def _goal_only_zero(self, target: float) -> FloatArray | None:
        """The stable zero of the field without obstacles, or None."""
        f = self.world.field
        hp, hs = self.world.human, self.human
        if hp is not None and hs is not None:
            speed = float(np.hypot(*hs.velocity))
            if speed == 0.0:
                return None
            width = hp.follow_distance - hp.safety_distance
            d_a = hp.follow_distance - hm.SETTLE_FRACTION * width
            start = hs.position + hs.velocity * ((d_a + 1e-3 * width) / speed)
            return self._newton_at(start, 0.0, target)
        if f.goal is None or f.goal_model == "harmonic":
            return None
        goal = np.asarray(f.goal, dtype=np.float64)
        if f.uniform == (0.0, 0.0):
            return goal
        return self._newton_at(goal, 0.0, target)

    def _scaled_jacobian(self, p: FloatArray, s: float) -> FloatArray:
        h = self.fd_step
        e = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
        v = self.velocity(p + e, obstacle_scale=s)
        return np.stack(((v[0] - v[1]) / (2 * h), (v[2] - v[3]) / (2 * h)), axis=-1)

    def _newton_at(self, p: FloatArray, s: float, target: float) -> FloatArray | None:
        """Newton on the field with obstacle terms scaled by s, from p; None when it does
        not converge to a stable point within 0.1 x extent."""
        start = p
        for _ in range(30):
            v = self.velocity(p, obstacle_scale=s)
            if float(np.hypot(*v)) <= target:
                jac = self._scaled_jacobian(p, s)
                tr, det = np.trace(jac), np.linalg.det(jac)
                return p if (tr < 0 and det > 0) else None
            jac = self._scaled_jacobian(p, s)
            try:
                d = -np.linalg.solve(jac, v)
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(d)):
                return None
            p = p + d
            if float(np.hypot(*(p - start))) > 0.1 * self.extent:
                return None
        return None

    def equilibria_near(self, points: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_],
                                                          NDArray[np.int8]]:
        """Newton from each point (P, 2) at once (where robots have stopped): the zero each
        converges to (P, 2), whether it did (P,), and its kind as an index into
        :data:`qhcore.critical.KINDS` (P,) (-1 where none)."""
        sf = self.analysed()
        pts, conv, _ = sf.refine(points)
        code = np.full(pts.shape[0], -1, np.int8)
        if conv.any():
            kinds, _ = classify_many(sf.jacobian(pts[conv]))
            code[conv] = [KINDS.index(k) for k in kinds]
        return pts, conv, code
