"""The robot's field: the command a scene's robot follows, as a field over the plane.

The scene's field (:mod:`qhcore.field`) sees every obstacle everywhere; the robot does
not. At a point p its command (before the speed cap) is what :func:`qhcore.sim.step`
computes for a robot standing at p:

* each obstacle's source and vortex terms weighted by the sensor weight of its surface
  distance from p (:func:`qhcore.robots.sensor_weight`: range R, fade f), the goal term and
  the uniform flow (:func:`qhcore.world.sensed_velocity`);
* in human runs, the human's terms (:func:`qhcore.human.human_command`) for a human at
  its current position, walking with its current velocity, when p is inside the range
  (``|p - h| <= R``). Out of range the robot drives to where it last saw the human; over
  the plane we take that to be the human's current position (a robot that just lost it),
  so beyond R the command is :func:`qhcore.human.goto_command` towards the human. (Before
  the human is first seen a robot patrols instead: that depends on its history, not on p.)

A car in reverse takes its obstacle terms at its rear bumper, which depends on its
heading: the plane field is the forward-gear one (the command at the front-wheel centre).

Where the robot stops is where *this* field vanishes, not the scene's. Its analysis (the
critical points with their traps, and the goal's own node) is :mod:`qhcore.sensed_critical`;
:meth:`SensedField.critical_points` and :meth:`SensedField.goal_node` call it. This module
evaluates the field: its velocity (:meth:`SensedField.velocity`, what the robot follows),
its analytic Jacobian in the same pass (:meth:`SensedField.evaluate`,
:meth:`SensedField.velocity_jacobian`) and the display grid (:meth:`SensedField.sample`).

The analysis's Newton iterates on the field and its analytic Jacobian evaluated together
(:meth:`SensedField.evaluate`): in complex numbers z = x + i y each term is a
real-linear map dz -> alpha dz + beta conj(dz) of the step, and the sensor weights are C1
in p, so obstacle i's term a_i W_i / conj(z - o_i) (a_i = q_i + i k_t c_i) contributes
a_i W_i d(1 / conj(z - o_i)) plus a_i / conj(z - o_i) times W_i's gradient, which is
non-zero only in its fade band. The cost of the analysis is in the number of array
operations, not their length, so an iteration is one evaluation of every live seed, and a
seed leaves as soon as it converges, stalls or runs off far outside the bounds.

A hard cut-off (``sensor_fade = 0``) makes the field jump at the range, and a robot there
chatters: the command points inwards on one side and outwards on the other. For the
analysis such a field is taken as the limit of a very thin fade, ``THIN_FADE_FRACTION *
R``: a chattering equilibrium becomes a zero inside that thin band and is reported, with
its kind, like any other (a stable one is a trap). :meth:`SensedField.velocity` itself is
the field the robot follows (a hard cut-off stays hard); only the analysis uses the thin
fade. The human's range is always a hard cut-off in the simulation and is analysed the
same way.

>>> from qhcore.scene import resolve_scene
>>> from qhcore.world import build_world
>>> sf = SensedField.from_world(build_world(resolve_scene("fig4_holonomic_go_round")))
>>> from qhcore.world import sensed_velocity
>>> p = [[0.0, 0.5], [0.3, -1.0]]
>>> bool((sf.velocity(p) == sensed_velocity(sf.world, p)).all()), sf.sensor_range
(True, 0.9)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore import human as hm
from qhcore import robots as rb
from qhcore import sensed_critical as _analysis
from qhcore._newton import jacobian_matrix
from qhcore.field import grid_points, human_band, inside_obstacles, velocity
from qhcore.sensed_critical import SensedCriticalPoint
from qhcore.types import ComplexArray, FloatArray
from qhcore.world import World

__all__ = [
    "THIN_FADE_FRACTION",
    "SensedCriticalPoint",
    "SensedField",
    "SensedGrid",
]

THIN_FADE_FRACTION = 1e-3
"""A hard cut-off is analysed as a fade of this fraction of the range."""
_DENSE_PAIRS = 2048
"""Obstacle-point pairs up to which the sensor weights are worked out for every pair."""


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
class _HumanTerms:
    """The human's constants for :meth:`SensedField.evaluate` (complex positions)."""

    position: complex
    velocity: complex
    inner: float
    """D_r, units."""
    outer: float
    """D_a, units."""
    gain: float
    k: float
    q: float


@dataclass(frozen=True, eq=False)
class _Terms:
    """A :class:`SensedField`'s constants for :meth:`SensedField.evaluate`, in complex
    numbers z = x + i y; (N, 1) columns broadcast against (N, P) obstacle-by-point arrays."""

    n: int
    centres: ComplexArray
    """(N, 1) obstacle centres."""
    a: ComplexArray
    """(N,) q_i + i k_t c_i: obstacle i adds a_i W_i / conj(z - o_i)."""
    radii: FloatArray
    square: NDArray[np.bool_]
    n_square: int
    inner: FloatArray
    """(N, 1) centre distances up to which the sensor weight is surely 1 (R - fade + radius:
    the surface is at most ``radius`` from the centre)."""
    outer: FloatArray
    """(N, 1) centre distances from which it is surely 0 (R + radius, times sqrt 2 for a
    square's corners)."""
    core: float
    core2: float
    rng: float
    fade: float
    human_fade: float
    uniform: complex
    goal: complex | None
    harmonic: bool
    k_g: float
    k: float
    human: _HumanTerms | None

    @classmethod
    def of(cls, sf: SensedField) -> _Terms:
        f = sf.world.field
        hp, hs = sf.world.human, sf.human
        human = None
        if hp is not None and hs is not None:
            d_r, d_a = human_band(hp.follow_distance, hp.safety_distance)
            human = _HumanTerms(
                position=complex(hs.position[0], hs.position[1]),
                velocity=complex(hs.velocity[0], hs.velocity[1]), inner=d_r, outer=d_a,
                gain=hp.attraction_gain, k=hp.attraction_k, q=hp.repulsion)
        rng, fade = sf.sensor_range, sf.fade
        reach = np.where(f.square, math.sqrt(2.0), 1.0) * f.radii
        return cls(
            n=f.n_obstacles, centres=(f.centres[:, 0] + 1j * f.centres[:, 1])[:, None],
            a=f.q + 1j * (f.k_t * f.circulation), radii=f.radii, square=f.square,
            n_square=int(np.count_nonzero(f.square)),
            inner=(rng - max(fade, 0.0) + f.radii)[:, None], outer=(rng + reach)[:, None],
            core=f.core_radius, core2=f.core_radius**2, rng=rng, fade=fade,
            human_fade=sf.human_fade, uniform=complex(*f.uniform),
            goal=None if f.goal is None else complex(*f.goal),
            harmonic=f.goal_model == "harmonic", k_g=f.k_g, k=f.k, human=human)


EVAL_PAIRS = 1 << 17
"""(point, obstacle) pairs :meth:`SensedField.evaluate` works on at once (about 4 MB per
complex (N, P) array)."""


@dataclass(frozen=True, eq=False)
class SensedField:
    """The command field of a :class:`qhcore.world.World`'s robot (see the module docstring).

    Build with :meth:`from_world`; ``fade`` is the obstacle fade width used (the world's,
    units) and ``human_fade`` the width over which the human's terms switch at the range
    (0: the simulation's hard cut-off). :meth:`analysed` gives the copy the critical points
    are computed on (hard cut-offs made thin fades).

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> from qhcore.world import build_world
    >>> sf = SensedField.from_world(build_world(resolve_scene("fig4_holonomic_go_round")))
    >>> [(cp.kind, cp.trap) for cp in sf.critical_points() if cp.kind != "saddle"]
    [('stable node', False)]
    >>> sf.sample().speed.shape  # the sandbox's "robot's view"
    (158, 158)
    """

    world: World
    human: hm.HumanState | None = None
    """The human now (human runs), or None."""
    fade: float = 0.0
    human_fade: float = 0.0

    @classmethod
    def from_world(cls, world: World, human: hm.HumanState | None = None) -> SensedField:
        """The field ``world``'s robot follows.

        Parameters
        ----------
        world
            The world (:func:`qhcore.world.build_world`).
        human
            The human now (human runs; default: the human at its start).

        Returns
        -------
        SensedField
        """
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
        return self._analysed

    @cached_property
    def _analysed(self) -> SensedField:
        r = self.sensor_range
        if not math.isfinite(r):
            return self
        thin = THIN_FADE_FRACTION * r
        fade = max(self.fade, thin)
        human_fade = thin if self.human is not None else 0.0
        if fade == self.fade and human_fade == self.human_fade:
            return self
        return replace(self, fade=fade, human_fade=human_fade)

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
        # (N, P) weights in blocks of points: 8 x EVAL_PAIRS (8 MB of float64 each). With a
        # scene of 200 obstacles the robot's view then peaks at 230 MB (354 MB unblocked).
        # Blocks of EVAL_PAIRS made the later evaluate 1.1-2.3x slower with glibc's default
        # allocator (its trim threshold follows the largest block freed: smaller blocks,
        # more of the heap handed back and page-faulted in again; the sandbox's workers
        # keep freed memory, app/sandbox/allocator.py).
        block = max(1, (EVAL_PAIRS << 3) // max(f.n_obstacles, 1))
        if f.n_obstacles and pts.size > 2 * block:
            flat = pts.reshape(-1, 2)
            return np.concatenate([self.velocity(flat[i:i + block],
                                                 obstacle_scale=obstacle_scale)
                                   for i in range(0, flat.shape[0], block)]).reshape(pts.shape)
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
    def far_margin(self) -> float:
        """How far beyond the circle through the corners of the bounds (units)
        :meth:`refine` follows a seed: 1 x extent. (Newton on a field that decays far away
        runs off for ever, 0.1 x extent a step; over 138 shipped and random scenes, the
        farthest a seed that converged inside the bounds had been outside them was
        0.57 x extent.)"""
        return self.extent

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

    # ------------------------------------------------------------------ one-pass evaluation

    @cached_property
    def _terms(self) -> _Terms:
        return _Terms.of(self)

    def evaluate(self, z: ComplexArray, scale: float = 1.0, *, obstacles: bool | None = None
              ) -> tuple[ComplexArray, ComplexArray, ComplexArray, FloatArray, ComplexArray]:
        """:meth:`_eval_block` over blocks of at most :data:`EVAL_PAIRS` (point, obstacle)
        pairs: the same values, with memory bounded (57,600 seeds in a scene of 200
        obstacles made (N, P) arrays of 184 MB each, 650 MB at the peak)."""
        n = z.shape[0]
        block = max(1, EVAL_PAIRS // max(self._terms.n, 1))
        if n <= block:
            return self._eval_block(z, scale, obstacles=obstacles)
        parts = [self._eval_block(z[i:i + block], scale, obstacles=obstacles)
                 for i in range(0, n, block)]
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]), np.concatenate([p[3] for p in parts]),
                np.concatenate([p[4] for p in parts]))

    def _eval_block(self, z: ComplexArray, scale: float = 1.0, *,
                    obstacles: bool | None = None
                    ) -> tuple[ComplexArray, ComplexArray, ComplexArray, FloatArray,
                               ComplexArray]:
        """The field and its Jacobian at points z (P,) (x + i y) in one pass, float64:
        ``(w, alpha, beta, near, w_obs)``. w = v_x + i v_y; the Jacobian is the real-linear
        map dz -> alpha dz + beta conj(dz) (Wirtinger derivatives: det J = |alpha|^2 -
        |beta|^2, tr J = 2 Re alpha); ``near`` (P,): the distance to the nearest singular
        point (obstacle centres only when obstacles are evaluated); ``w_obs`` (P,): the
        obstacle terms at full scale (d w / d scale; zeros when not evaluated).
        ``obstacles`` (default: scale != 0) evaluates the obstacle terms even at scale 0.

        Obstacle i adds a_i W_i u_i with a_i = q_i + i k_t c_i, u_i = 1 / conj(d_i), d_i = z -
        o_i and W_i the sensor weight of its surface distance (gradient G_i, complex): its
        alpha is a_i u_i conj(G_i) / 2 and its beta a_i u_i (G_i / 2 - W_i u_i). The goal and
        the human's terms are radial, -H(r) e: alpha = -H - H' r / 2, beta = -H' e^2 / 2 r.
        Obstacle arrays are (N, P), so that the sums over the obstacles add rows; G is non-zero
        only in the fade bands, and only those pairs are worked on.
        """
        t = self._terms
        n = z.shape[0]
        w = np.full(n, t.uniform, dtype=np.complex128)
        al = np.zeros(n, dtype=np.complex128)
        be = np.zeros(n, dtype=np.complex128)
        near = np.full(n, np.inf)
        w_obs = np.zeros(n, dtype=np.complex128)
        if obstacles is None:
            obstacles = scale != 0.0
        if t.n and obstacles:
            d = z - t.centres  # (N, P)
            r = np.abs(d)
            near = np.minimum.reduce(r, axis=0)
            wgt, band = self._sensor(d, r) if math.isfinite(t.rng) else (None, None)
            # In place (the big arrays): r becomes 1 / |d|^2, d becomes u = 1 / conj(d).
            r *= r
            np.maximum(r, t.core2, out=r)
            np.reciprocal(r, out=r)
            d *= r
            term = d * t.a[:, None]
            a_obs = None
            if band is not None:
                # a_i u_i conj(G_i) / 2 and a_i u_i G_i / 2, summed over i.
                idx, grad = band
                if idx is None:
                    y = np.conj(grad)
                    y *= term
                    a_obs = 0.5 * np.add.reduce(y, axis=0)
                    grad *= term
                    b_band = 0.5 * np.add.reduce(grad, axis=0)
                else:  # over the band pairs (i, j) only
                    col = idx % n
                    ta = term.ravel()[idx]
                    y = ta * np.conj(grad)
                    ta *= grad
                    a_obs = 0.5 * (np.bincount(col, y.real, n) + 1j * np.bincount(col, y.imag, n))
                    b_band = 0.5 * (np.bincount(col, ta.real, n)
                                    + 1j * np.bincount(col, ta.imag, n))
            # sum a_i W_i u_i and -sum a_i W_i u_i^2 (reductions over the obstacles, not
            # BLAS products, which would start threads).
            if wgt is not None:
                term *= wgt
            w_obs = np.add.reduce(term, axis=0)
            term *= d
            b_obs = np.add.reduce(term, axis=0)
            np.negative(b_obs, out=b_obs)
            if band is not None:
                b_obs += b_band
            if scale != 1.0:
                b_obs *= scale
                if a_obs is not None:
                    a_obs *= scale
            if scale != 0.0:
                w += w_obs if scale == 1.0 else scale * w_obs
                if a_obs is not None:
                    al += a_obs
                be += b_obs
        if t.goal is not None:
            e = z - t.goal
            r2 = np.abs(e)
            if t.harmonic:
                near = np.minimum(near, r2)
                r2 *= r2
                np.maximum(r2, t.core2, out=r2)
                q = e / r2
                w -= t.k_g * q
                q *= q
                q *= t.k_g
                be += q
            else:
                r2 *= r2
                _add_quasi(e, r2, t.k, t.k_g, w, al, be)
        if t.human is not None:
            near = np.minimum(near, self._add_human(z, w, al, be))
        return w, al, be, near, w_obs

    def _sensor(self, d: ComplexArray, r: FloatArray
                ) -> tuple[FloatArray, tuple[NDArray[np.intp] | None, ComplexArray] | None]:
        """Sensor weights W (N, P) of the obstacles at offsets d = z - o_i (N, P), |d| = r,
        and their gradients where not zero: ``(W, (flat indices, G) or None)``; the indices
        are None when G is given for every pair (N, P).

        Few pairs (up to ``_DENSE_PAIRS``) are worked on all together (fewer operations);
        of many, only those whose centre distance does not put them surely inside the range
        minus the fade (W = 1) or surely out of range (W = 0)."""
        t = self._terms
        idx = None
        if r.size <= _DENSE_PAIRS:
            sd, grad = self._surface(d, r, t.radii[:, None], t.square[:, None])
            wgt = None
        else:
            wgt = (r <= t.inner).astype(np.float64)
            idx = np.flatnonzero((r > t.inner) & (r < t.outer))
            if idx.size == 0:
                return wgt, None
            obs = idx // r.shape[1]
            sd, grad = self._surface(d.ravel()[idx], r.ravel()[idx], t.radii[obs],
                                     t.square[obs])
        if t.fade <= 0:  # a hard cut-off: piecewise constant
            inside = (sd <= t.rng).astype(np.float64)
            if wgt is None:
                return inside, None
            wgt.ravel()[idx] = inside
            return wgt, None
        wb, dw = _smoothstep(sd, t.rng, t.fade)
        grad *= dw
        if wgt is None:
            return wb, (None, grad)
        wgt.ravel()[idx] = wb
        return wgt, (idx, grad)

    def _surface(self, d: ComplexArray, r: FloatArray, radii: FloatArray,
                 square: NDArray[np.bool_]) -> tuple[FloatArray, ComplexArray]:
        """Surface distances (:func:`qhcore.field.surface_distance`) at offsets d (|d| = r)
        from the centres of bodies with ``radii`` and ``square`` (broadcast), and their
        gradients (complex, valid outside the bodies, where the fade band lies)."""
        t = self._terms
        if not t.n_square:
            return _circle_surface(d, r, radii, t.core)
        if t.n_square == t.n:
            return _square_surface(d, radii, t.fade <= t.rng)
        sd, grad = _circle_surface(d, r, radii, t.core)
        sd2, grad2 = _square_surface(d, radii, t.fade <= t.rng)
        return np.where(square, sd2, sd), np.where(square, grad2, grad)

    def _add_human(self, z: ComplexArray, w: ComplexArray, al: ComplexArray,
                   be: ComplexArray) -> FloatArray:
        """Add the human's terms (:meth:`_human`) at z (P,) and their Wirtinger derivatives
        to w, al and be in place; returns the distances to the human.

        In range the robot follows, -(f / r) e + v_h with f = A(r - D_a) - q_h (1 / r -
        1 / D_r)+ and A(rho) = k_h k_a rho g(k_a rho^2); out of range it drives to where the
        human was seen, -k_h k_a g(k_a r^2) e (g(s) = (1 - e^-s) / s; both arguments in one
        pass). With the range's weight W(r) the command is -H(r) e + W v_h, H = H_g + W (H_f
        - H_g): one radial term, plus v_h times W's gradient."""
        t = self._terms
        hm_ = t.human
        assert hm_ is not None
        n = z.shape[0]
        e = z - hm_.position
        r = np.abs(e)
        rf = np.maximum(r, 1e-9)
        rho = rf - hm_.outer
        np.maximum(rho, 0.0, out=rho)
        s = np.empty(2 * n)
        sf, sg = s[:n], s[n:]
        np.multiply(rho, rho, out=sf)
        np.multiply(r, r, out=sg)
        s *= hm_.k
        g, gp = _g_and_slope(s)
        gf, gpf, gg, gpg = g[:n], gp[:n], g[n:], gp[n:]
        c = hm_.gain * hm_.k
        # Following: H_f = f / r; f' = A' + q_h / r^2 inside D_r, A' = c (g + 2 s g').
        inv = np.reciprocal(rf)
        hf = rho * gf
        hf *= c
        src = inv - 1.0 / hm_.inner
        np.maximum(src, 0.0, out=src)
        hf -= hm_.q * src
        hf *= inv
        df = sf * gpf
        df *= 2.0
        df += gf
        df *= c
        df[rho <= 0] = 0.0
        inv2 = inv * inv
        df += np.where(rf < hm_.inner, hm_.q * inv2, 0.0)
        df -= hf
        df *= inv  # H_f'
        wv = None
        if not math.isfinite(t.rng):
            hh, dh = hf, df
            wgt: FloatArray | None = None
        else:
            # Driving to it: H_g = c g(k r^2), H_g' = 2 c k r g'.
            hg = c * gg
            dg = gpg * r
            dg *= 2.0 * c * hm_.k
            if t.human_fade > 0:
                wgt, dw = _smoothstep(r.copy(), t.rng, t.human_fade)
                jump = hf - hg
                hh = wgt * jump
                hh += hg
                dh = df - dg
                dh *= wgt
                dh += dg
                dh += dw * jump
                if hm_.velocity != 0:
                    wv = np.flatnonzero(dw)
                    dwv = dw[wv]
            else:
                seen = r <= t.rng
                hh, dh = np.where(seen, hf, hg), np.where(seen, df, dg)
                wgt = seen.astype(np.float64)
        # The radial term -H e: alpha = -H - H' r / 2, beta = -H' e^2 / 2 r.
        w -= hh * e
        if hm_.velocity != 0:
            w += hm_.velocity if wgt is None else hm_.velocity * wgt
        a_h = dh * rf
        a_h *= 0.5
        a_h += hh
        al -= a_h
        dh *= 0.5 * inv
        e2 = e * e
        e2 *= dh
        be -= e2
        if wv is not None and wv.size:
            # v_h W(r): its gradient v_h W' e / r goes half into alpha (conjugated), half
            # into beta.
            gphi = (dwv * inv[wv]) * e[wv]
            al[wv] += (0.5 * hm_.velocity) * np.conj(gphi)
            be[wv] += (0.5 * hm_.velocity) * gphi
        return r

    def velocity_jacobian(self, p: ArrayLike, *, obstacle_scale: float = 1.0
                          ) -> tuple[FloatArray, FloatArray]:
        """The command (..., 2) and its analytic Jacobian dv/dp (..., 2, 2) at points p
        (..., 2), float64, in one pass (what the analysis iterates on; :meth:`jacobian` is
        the central-difference one). The sensor weights are C1 in p, so this is exact
        except on the edges of a fade band (and at a hard cut-off, where it leaves out the
        jump)."""
        pts = np.asarray(p, dtype=np.float64)
        flat = pts.reshape(-1, 2)
        w, al, be, _, _ = self.evaluate(flat[:, 0] + 1j * flat[:, 1], obstacle_scale)
        v = np.stack((w.real, w.imag), axis=-1).reshape(pts.shape)
        return v, jacobian_matrix(al, be).reshape(*pts.shape[:-1], 2, 2)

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

    # ------------------------------------------------------------------ scales

    @cached_property
    def speed_scale(self) -> float:
        """A typical |v| over the bounds (the median on a 32 x 32 grid), units/s."""
        _, _, pts = grid_points(self.world.bounds, 32, 32, np.float64)
        sp = np.hypot(*np.moveaxis(self.velocity(pts), -1, 0))
        med = float(np.median(sp[np.isfinite(sp)])) if np.isfinite(sp).any() else 1.0
        return med if med > 0 else 1.0

    # ------------------------------------------------------------------ analysis

    def critical_points(self, grid: int = 64) -> list[SensedCriticalPoint]:
        """Every isolated zero of the field inside the bounds, traps flagged: see
        :func:`qhcore.sensed_critical.critical_points`."""
        return _analysis.critical_points(self, grid)

    def goal_node(self, steps: int = 64) -> FloatArray | None:
        """The goal's own stable node (2,) or None: see
        :func:`qhcore.sensed_critical.goal_node`."""
        return _analysis.goal_node(self, steps)

    def equilibria_near(self, points: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_],
                                                          NDArray[np.int8]]:
        """Newton from each point (P, 2): see :func:`qhcore.sensed_critical.equilibria_near`."""
        return _analysis.equilibria_near(self, points)

    def refine(self, seeds: ArrayLike, max_iter: int = 60,
               tol: float = 1e-11) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
        """Damped Newton from every seed (S, 2): see :func:`qhcore.sensed_critical.refine`."""
        return _analysis.refine(self, seeds, max_iter, tol)



def _g_and_slope(s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """g(s) = (1 - e^-s) / s (g(0) = 1) and g'(s) for s >= 0 (floored in place at a tiny
    value, where expm1 is exact); g' = (e^-s - g) / s, = -1/2 + s/3 - s^2/8 for small s
    (no cancellation)."""
    np.maximum(s, 1e-300, out=s)
    em1 = np.negative(s)
    np.expm1(em1, out=em1)
    g = em1 / s
    np.negative(g, out=g)
    gp = em1
    gp += 1.0
    gp -= g
    gp /= s
    if s.size and np.minimum.reduce(s, axis=None) < 1e-4:
        small = s < 1e-4
        ss = s[small]
        gp[small] = -0.5 + ss * (1.0 / 3.0 - 0.125 * ss)
    return g, gp


def _add_quasi(e: ComplexArray, r2: FloatArray, k: float, gain: float, w: ComplexArray,
               al: ComplexArray, be: ComplexArray) -> None:
    """Add the quasi-harmonic pull -gain h(r^2) e, h = (1 - exp(-k r^2)) / r^2 = k g(s),
    s = k r^2 (:func:`_g_and_slope`), towards the centre at e = 0 (e = z - centre, r2 =
    |e|^2, overwritten), and its Wirtinger derivatives alpha = -gain k (g + s g') and
    beta = -gain k^2 g' e^2, to w, al and be in place."""
    s = r2
    s *= k
    g, gp = _g_and_slope(s)
    c = -gain * k
    g *= c
    w += g * e
    s *= gp
    s *= c
    s += g
    al += s
    gp *= c * k
    e2 = e * e
    e2 *= gp
    be += e2


def _smoothstep(d: FloatArray, rng: float, fade: float) -> tuple[FloatArray, FloatArray]:
    """:func:`qhcore.robots.sensor_weight` of distances d (fade > 0; d is overwritten) and
    its derivative d w / d d (zero outside the fade band: s (1 - s) vanishes where s is
    clipped). w = 3 s^2 - 2 s^3 = s^2 + 2 s (s - s^2)."""
    s = np.subtract(rng, d, out=d)
    s /= fade
    np.maximum(s, 0.0, out=s)
    np.minimum(s, 1.0, out=s)
    s2 = s * s
    t = s - s2
    w = s * t
    w *= 2.0
    w += s2
    t *= -6.0 / fade
    return w, t


def _circle_surface(d: ComplexArray, r: FloatArray, radii: FloatArray, core: float
                    ) -> tuple[FloatArray, ComplexArray]:
    """Surface distances r - radius of circles at offsets d (|d| = r) and their gradients."""
    inv = np.maximum(r, core)
    np.reciprocal(inv, out=inv)
    return r - radii, d * inv


def _square_surface(d: ComplexArray, radii: FloatArray, outside_only: bool
                    ) -> tuple[FloatArray, ComplexArray]:
    """Surface distances of axis-aligned squares (half sides ``radii``, broadcast) at
    offsets d (C-contiguous) from their centres, and their gradients outside the bodies
    (zero inside). The real and imaginary parts are worked on together, as the
    interleaved float view of d. ``outside_only``: distances inside a body are returned as
    0 instead of negative (for weights that are 1 from the range minus the fade inwards,
    which then includes the body)."""
    dv = d.view(np.float64)  # x, y interleaved
    if radii.ndim and radii.shape[-1] == d.shape[-1] != 1:
        rv = np.repeat(radii, 2, axis=-1)
    else:
        rv = radii
    ad = np.abs(dv)
    o = ad - rv
    np.maximum(o, 0.0, out=o)
    np.copysign(o, dv, out=o)
    grad = o.view(np.complex128)  # (+-ox) + i (+-oy): the outward direction
    dist = np.abs(grad)
    inv = np.maximum(dist, 1e-300)
    np.reciprocal(inv, out=inv)
    grad *= inv
    if outside_only:
        return dist, grad
    sd = np.maximum(ad[..., 0::2], ad[..., 1::2])
    sd -= radii
    np.minimum(sd, 0.0, out=sd)
    sd += dist
    return sd, grad
