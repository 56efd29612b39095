"""Follow every critical point of a scene as one scalar parameter varies (k_t first).

:func:`trace_critical_points` walks the parameter t over a grid of values; between grid
values each branch (one critical point followed in t) takes predictor-corrector steps:
a secant predictor through the branch's last two points, then Newton at the new t on the
analytic Jacobian (the complex Newton step of :mod:`qhcore._newton`). A step is kept when Newton
contracts from the prediction (first correction under a tenth of the local length, each
next one under half the last) to |v| <= ``tol`` x the local field scale, and the point
keeps the branch's kind (the sign of det J); otherwise the step halves. A fresh
:func:`~qhcore.critical.find_critical_points` at every grid value catches the points that
are born (or that enter the bounds); each new one is followed back in t to where it came
from.

A branch ends with the reason:

* ``"event"``: it meets another branch and both vanish (a saddle-node fold: no step,
  however small, continues it). The event is located by Newton on the three equations
  v(p, t) = 0, det J(p, t) = 0 in (x, y, t), to about 1e-12 in t;
* ``"bounds"``: it leaves the scene's bounds (the crossing is bisected to 1e-9 of the
  range);
* ``"singular"``: it comes within :data:`~qhcore.critical.EXCLUSION` (1e-6) x extent of a
  singular centre (a source weakening to q = 0 takes its stagnation point into its centre);
* ``"lost"``: a step fails without a fold or a singular point nearby (reported rather
  than hidden; not seen in the shipped scenes over k_t). A saddle and a node lost at one
  point and value met where J jumps (the human's band edges: det J changes sign there
  without passing 0): that is an event with ``exact=False``, located to the smallest step;
* ``"range"``: it reaches the end of the parameter range.

A branch's start has the same vocabulary (``"range"`` at the first value). Every
critical point of these fields has a symmetric Jacobian (the harmonic part's J is
symmetric and traceless, the goal and human terms are radial), so kinds change only
through det J = 0: a branch keeps its kind, and a fold always joins a saddle to a node.

The parameter is any scalar key of the scene's field by its key path (:mod:`qhcore.keys`:
``field.k_t``, ``obstacles[0].q`` or ``obstacles.0.q``, ``obstacles[1].position[0]``,
``obstacles.q`` for every obstacle's at once, ``goal.k``, ``human.position[1]``), written
back in the bracketed spelling (:attr:`Trace.parameter`); ``field.k_t`` is varied on the
compiled arrays, other keys through a validated scene.

>>> from qhcore.scene import resolve_scene
>>> tr = trace_critical_points(resolve_scene("fig4_holonomic_go_round"), "field.k_t",
...                            (0.0, 1.0), steps=50)
>>> [(e.kind, round(e.value, 4)) for e in tr.events]
[('saddle-node', 0.6275)]
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore import _newton as nw
from qhcore import critical as qc
from qhcore.field import CompiledField, compile_field, jacobian, velocity
from qhcore.keys import KeyPath, KeyPathError, scene_value, with_value
from qhcore.scene import Scene, SceneError
from qhcore.types import Bounds

__all__ = [
    "END_REASONS",
    "Branch",
    "ParameterFamily",
    "Trace",
    "TraceEvent",
    "locate_fold",
    "locate_merge",
    "trace_critical_points",
    "trace_to_json",
]

Reason = Literal["range", "event", "bounds", "singular", "lost"]
END_REASONS: tuple[Reason, ...] = ("range", "event", "bounds", "singular", "lost")
"""Every value :attr:`Branch.starts` and :attr:`Branch.ends` can take."""

_FIELD_ROOTS = ("field", "goal", "obstacles", "human")
"""The scene tables whose keys change the field."""


# --------------------------------------------------------------------------- parameter


class ParameterFamily:
    """The compiled fields of ``scene`` as the scalar key ``path`` takes values.

    ``path`` is a scene key path (:mod:`qhcore.keys`: ``obstacles[0].q`` or
    ``obstacles.0.q``; ``obstacles.q`` is every obstacle's q at once); the attribute
    ``path`` is its canonical spelling. Raises :class:`~qhcore.scene.SceneError` (one
    line naming the key) when it names nothing, something that is not a number, or a key
    that does not change the field.
    """

    def __init__(self, scene: Scene, path: str) -> None:
        self.scene = scene
        self._key = _parameter_key(scene, path)
        self.path = str(self._key)
        """The key path, as :mod:`qhcore.keys` writes it (``obstacles[0].q``)."""
        self._base = compile_field(scene)
        self._cache: dict[float, CompiledField] = {}

    @property
    def base_value(self) -> float:
        """The key's value in the scene itself (the first item's, for every item)."""
        return scene_value(self.scene, self._key)

    def field(self, value: float) -> CompiledField:
        """The compiled field with the key at ``value``; a SceneError names a value the
        scene refuses (``goal.k = 0``, say)."""
        value = float(value)
        if self.path == "field.k_t":
            return self._base.with_(k_t=value)
        hit = self._cache.get(value)
        if hit is not None:
            return hit
        scene = with_value(self.scene, self._key, value,
                           f"--range ({self.path} = {value:.10g})")
        out = compile_field(scene)
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[value] = out
        return out


_FIELDLESS = {"goal": ("radius",), "obstacles": ("radius", "shape")}
"""Keys of those tables that do not change the field (the field does not know the bodies)."""
_HUMAN_FIELD_KEYS = ("position", "follow_distance", "safety_distance", "attraction_gain",
                     "attraction_k", "repulsion")
"""The human's keys that change the field."""


def _parameter_key(scene: Scene, path: str) -> KeyPath:
    try:
        key = KeyPath.parse(path)
    except KeyPathError:
        raise SceneError(f"--param: {str(path)[:80]!r}: expected a dotted key such as "
                         "field.k_t or obstacles[0].q") from None
    if key.section not in _FIELD_ROOTS:
        raise SceneError(f"--param: {key}: not a key of the field (one of "
                         f"{', '.join(r + '.*' for r in _FIELD_ROOTS)})")
    try:
        scene_value(scene, key)
    except KeyPathError as err:
        raise SceneError(f"--param: {err}") from None
    name = next((p for p in key.parts[1:] if isinstance(p, str)), None)
    if key.section == "human" and name not in _HUMAN_FIELD_KEYS:
        raise SceneError(f"--param: {key}: does not change the field")
    if name in _FIELDLESS.get(key.section, ()):
        raise SceneError(f"--param: {key}: does not change the field"
                         + (" (the field does not know the bodies)"
                            if key.section == "obstacles" else ""))
    return key


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class Branch:
    """One critical point followed in the parameter."""

    kind: str
    """Its kind (one of :data:`qhcore.critical.KINDS`; it does not change along a branch)."""
    values: NDArray[np.float64]
    """(n,) parameter values, in the trace's direction."""
    positions: NDArray[np.float64]
    """(n, 2) the point at each value, units."""
    starts: Reason
    ends: Reason

    def at(self, value: float) -> NDArray[np.float64] | None:
        """The point at ``value`` (2,), interpolated between steps; None outside the branch."""
        v = self.values
        lo, hi = (v[0], v[-1]) if v[0] <= v[-1] else (v[-1], v[0])
        if not lo <= value <= hi:
            return None
        order = np.argsort(v, kind="stable")
        vs = v[order]
        return np.array([np.interp(value, vs, self.positions[order, 0]),
                         np.interp(value, vs, self.positions[order, 1])])

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "points": [{"value": float(t), "position": [float(x), float(y)]}
                       for t, (x, y) in zip(self.values, self.positions, strict=True)],
            "starts": self.starts,
            "ends": self.ends,
        }


@dataclass(frozen=True, eq=False)
class TraceEvent:
    """Branches meeting where det J = 0."""

    kind: str
    """``"saddle-node"`` (a saddle and a node meet and vanish, or appear) or
    ``"saddle-saddle"`` (two saddles meet in a monkey saddle, J = 0, and leave in new
    directions)."""
    value: float
    """The parameter at the event."""
    position: NDArray[np.float64]
    """(2,) where the two points meet, units."""
    change: Literal["vanish", "appear", "cross"]
    """What the branches do as the parameter increases through ``value``: ``"cross"``
    when as many leave the event as come in."""
    branches: tuple[int, ...]
    """Indices into :attr:`Trace.branches` of the branches that meet."""
    exact: bool = True
    """Located by solving for it (v = 0 with det J = 0, or J = 0); False: where the two
    branches' steps stopped (J jumps there, on the human's band), to the smallest step."""

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "value": float(self.value),
                "position": [float(self.position[0]), float(self.position[1])],
                "change": self.change, "branches": list(self.branches), "exact": self.exact}


@dataclass(frozen=True, eq=False)
class Trace:
    """Every critical point's path over a parameter range."""

    parameter: str
    """The key path varied, bracketed (``obstacles[0].q``: :mod:`qhcore.keys`)."""
    range: tuple[float, float]
    branches: tuple[Branch, ...]
    events: tuple[TraceEvent, ...]
    steps: int
    """Grid values - 1 (each branch may take smaller steps between them)."""
    searches: int = 0
    """Full critical-point searches made."""

    def at(self, value: float) -> list[tuple[int, NDArray[np.float64]]]:
        """``(branch index, position (2,))`` of every branch alive at ``value``."""
        out = []
        for i, b in enumerate(self.branches):
            p = b.at(value)
            if p is not None:
                out.append((i, p))
        return out

    def to_dict(self) -> dict[str, Any]:
        return trace_to_json(self)


def trace_to_json(trace: Trace) -> dict[str, Any]:
    """The ``qh-sandbox trace --json`` document of a trace.

    Parameters
    ----------
    trace
        The trace.

    Returns
    -------
    dict
        ``{"parameter", "range", "steps", "branches": [{"kind", "points": [{"value",
        "position"}], "starts", "ends"}], "events": [{"kind", "value", "position", "change",
        "branches", "exact"}]}``.
    """
    return {"parameter": trace.parameter, "range": [float(trace.range[0]), float(trace.range[1])],
            "steps": trace.steps,
            "branches": [b.to_dict() for b in trace.branches],
            "events": [e.to_dict() for e in trace.events]}


# --------------------------------------------------------------------------- tracing


@dataclass
class _Open:
    """A branch being built: values and points (complex) in the order they were found."""

    values: list[float]
    points: list[complex]
    sign: float
    """sign(det J) of its kind: -1 saddle, +1 node."""
    kind: str
    starts: Reason = "range"
    ends: Reason | None = None
    event: tuple[float, complex, str] | None = None
    start_event: tuple[float, complex, str] | None = None
    tangent: complex | None = None
    """dz/dt at the first point (the predictor until there are two)."""

    @property
    def z(self) -> complex:
        return self.points[-1]

    @property
    def t(self) -> float:
        return self.values[-1]


@dataclass
class _Ctx:
    family: ParameterFamily
    bounds: Bounds
    extent: float
    tol: float
    t_span: float
    include_inside: bool
    holos: dict[float, tuple[CompiledField, nw.Holo]] = field(default_factory=dict)
    holo0: nw.Holo | None = None
    distinct: bool = True
    events: list[tuple[float, complex, bool]] = field(default_factory=list)
    """Events located so far, (t, z, flat): the second branch meeting there finds it."""
    stepped: list[tuple[float, complex]] = field(default_factory=list)
    """Events located by the steps only (where J jumps): see :func:`_pair_lost`."""

    def at(self, t: float) -> tuple[CompiledField, nw.Holo]:
        hit = self.holos.get(t)
        if hit is None:
            f = self.family.field(t)
            (x0, y0), (x1, y1) = self.bounds
            coord = 1.05 * math.hypot(max(abs(x0), abs(x1)), max(abs(y0), abs(y1)))
            hit = (f, self._holo_kt(f, coord) if self.family.path == "field.k_t"
                   else nw.holo(f, coord))
            if len(self.holos) > 256:
                self.holos.clear()
            self.holos[t] = hit
        return hit

    def _holo_kt(self, f: CompiledField, coord: float) -> nw.Holo:
        """:func:`qhcore._newton.holo` for another k_t of the same scene, without its
        merging pass (distinct centres: the usual case)."""
        if self.holo0 is None:
            self.holo0 = nw.holo(f, coord)
            self.distinct = f.n_obstacles == np.unique(f.centres, axis=0).shape[0] if \
                f.n_obstacles else True
        h0 = self.holo0
        if not self.distinct or h0.z.size != f.n_obstacles + (
                f.goal is not None and f.goal_model == "harmonic"):
            return nw.holo(f, coord)
        return nw.holo_at_k_t(h0, f, coord)

    def inside_bounds(self, z: complex) -> bool:
        (x0, y0), (x1, y1) = self.bounds
        return x0 <= z.real <= x1 and y0 <= z.imag <= y1


_MAX_CORRECTIONS = 12
_PREDICTOR = 2.0
"""A corrector may move the predicted point at most this x the predicted step."""
_FIRST_CORRECTION = 0.1
"""The first Newton correction may be at most this x the local length S / K."""
_CONTRACTION = 0.5
_MIN_STEP = 1e-9
"""Smallest parameter step, x the range: a branch that cannot go on with it has folded."""


def _det(jac: NDArray[np.float64]) -> NDArray[np.float64]:
    return jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]


def _correct(ctx: _Ctx, t: float, z0: NDArray[np.complex128], sign: NDArray[np.float64],
             prev: NDArray[np.complex128] | None = None
             ) -> tuple[NDArray[np.complex128], NDArray[np.bool_], NDArray[np.float64]]:
    """Newton at parameter t from predictions z0 (B,): ``(z, ok, near)``, ``near`` the
    distance to the nearest singular point. With ``prev`` (B,), the branches' last points,
    a point is kept only if the corrector moved it at most :data:`_PREDICTOR` x the
    predicted step (plus 1e-4 x the local length): a bigger correction means the step was
    too long for the path's curve, and Newton may have landed on another branch."""
    f, holo = ctx.at(t)
    z = z0.copy()
    n = z.shape[0]
    ok = np.zeros(n, dtype=bool)
    active = np.ones(n, dtype=bool)
    last = np.full(n, np.inf)
    near = np.full(n, np.inf)
    lengths = np.full(n, np.inf)
    for it in range(_MAX_CORRECTIONS):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        v, delta, scale, nr, kscale = nw.newton(f, holo, z[idx], with_k=True)
        assert kscale is not None
        near[idx] = nr
        conv = np.abs(v) <= ctx.tol * scale
        size = np.abs(delta)
        length = scale / np.maximum(kscale, 1e-300)
        lengths[idx] = length
        if it:
            # Quadratic convergence: after a correction of 1e-6 L that contracted, the
            # step leaves about 1e-12 L (a tenth of what tol allows).
            conv |= (size <= 1e-6 * length) & (size <= _CONTRACTION * last[idx])
        bad = ~np.isfinite(size) | (size > (_FIRST_CORRECTION * length if it == 0
                                            else _CONTRACTION * last[idx]))
        bad &= ~conv
        # The converged ones take the polishing step too (a tenth of tol's error left).
        z[idx[~bad]] += np.where(np.isfinite(delta[~bad]), delta[~bad], 0)
        last[idx] = size
        ok[idx[conv]] = True
        active[idx[conv | bad]] = False
    if prev is not None:
        # (the first step of a branch predicts along the tangent: the same test holds)
        ok &= np.abs(z - z0) <= _PREDICTOR * np.abs(z0 - prev) + 1e-4 * lengths
    if ok.any():
        i = np.flatnonzero(ok)
        pts = np.stack((z[i].real, z[i].imag), axis=-1)
        same = np.sign(_det(jacobian(f, pts))) == sign[i]
        ok[i[~same]] = False
    return z, ok, near


def _too_near(ctx: _Ctx, near: float) -> bool:
    return near < qc.EXCLUSION * ctx.extent


def _predict(ctx: _Ctx, br: _Open, t: float) -> complex:
    """The secant through the branch's last two points; from a single point the tangent
    dz/dt = -J^{-1} dv/dt (dv/dt by a central difference in t)."""
    if len(br.values) >= 2 and br.values[-1] != br.values[-2]:
        slope = (br.points[-1] - br.points[-2]) / (br.values[-1] - br.values[-2])
        return br.z + slope * (t - br.t)
    if br.tangent is None:
        p = np.array([[br.z.real, br.z.imag]])
        h = 1e-6 * max(ctx.t_span, 1e-12)
        try:
            vt = (velocity(ctx.at(br.t + h)[0], p) - velocity(ctx.at(br.t - h)[0], p))[0] / (
                2 * h)
            d = np.linalg.solve(jacobian(ctx.at(br.t)[0], p)[0], -vt)
            br.tangent = complex(d[0], d[1]) if np.all(np.isfinite(d)) else 0j
        except (SceneError, np.linalg.LinAlgError):
            br.tangent = 0j
    return br.z + br.tangent * (t - br.t)


def _advance(ctx: _Ctx, br: _Open, t_to: float, max_move: float = math.inf) -> Reason | None:
    """Take ``br`` from its last value to ``t_to`` with step control; the end reason
    (the branch is closed then) or None when it got there. No substep moves the point
    more than ``max_move`` (a fraction of the way to the nearest other critical point:
    a longer step may land on a neighbour of the same kind)."""
    h = t_to - br.t
    h_min = _MIN_STEP * ctx.t_span
    halvings = 0
    fold: list[tuple[float, complex] | None] = []  # a fold located already, ahead of br
    while br.t != t_to:
        t_try = t_to if abs(t_to - br.t) <= abs(h) * (1 + 1e-12) else br.t + h
        z, ok, near = _correct(ctx, t_try, np.array([_predict(ctx, br, t_try)]),
                               np.array([br.sign]), np.array([br.z]))
        if ok[0] and abs(complex(z[0]) - br.z) > max_move:
            ok[0] = False
        if ok[0]:
            zn = complex(z[0])
            if _too_near(ctx, float(near[0])):
                _bisect_exit(ctx, br, t_try, lambda z, nr: not _too_near(ctx, nr))
                return _close(ctx, br, "singular")
            if not ctx.inside_bounds(zn):
                _bisect_exit(ctx, br, t_try, lambda z, nr: ctx.inside_bounds(z))
                return _close(ctx, br, "bounds")
            br.values.append(t_try)
            br.points.append(zn)
            h = 2 * h if abs(2 * h) <= abs(t_to - br.t) else t_to - br.t
            continue
        h *= 0.5
        halvings += 1
        if abs(h) < h_min:
            return _fail(ctx, br, t_try)
        if halvings in _FOLD_TRIES and _soft(ctx, br):
            # Steps keep failing next to a nearly singular J: look for the fold at once
            # rather than creep up on it (z - z* ~ sqrt(t* - t) there).
            reason = _fail(ctx, br, t_try, final=False, fold=fold)
            if reason is not None:
                return reason
    return None


def _soft(ctx: _Ctx, br: _Open) -> bool:
    """J at the branch's last point has one singular value much smaller than the other."""
    f, _ = ctx.at(br.t)
    sv = np.linalg.svd(jacobian(f, np.array([[br.z.real, br.z.imag]]))[0], compute_uv=False)
    return bool(sv[1] < _SOFT_FOLD * sv[0])


_SOFT_FOLD = 0.2
_FOLD_TRIES = (3, 6, 10, 15)
"""After this many halvings of a step, try to locate a fold ahead."""


def _step_all(ctx: _Ctx, alive: list[_Open], t_new: float) -> None:
    """One grid step for every branch: a single joint Newton at ``t_new`` (the usual
    case, one array pass per iteration for all of them), then step control for the
    branches it did not carry."""
    if not alive:
        return
    here = np.array([br.z for br in alive])
    move = _max_moves(here)
    pred = np.array([_predict(ctx, br, t_new) for br in alive])
    z, ok, near = _correct(ctx, t_new, pred, np.array([br.sign for br in alive]), here)
    ok &= np.abs(z - here) <= move
    for i, br in enumerate(alive):
        zi = complex(z[i])
        if ok[i] and ctx.inside_bounds(zi) and not _too_near(ctx, float(near[i])):
            br.values.append(t_new)
            br.points.append(zi)
        else:
            _advance(ctx, br, t_new, float(move[i]))


_MOVE = 0.3
"""A step may move a point at most this x the distance to its nearest neighbour."""


def _max_moves(z: NDArray[np.complex128]) -> NDArray[np.float64]:
    """How far each of the points z (B,) may move in one step: :data:`_MOVE` x the
    distance to the nearest other one (inf when alone)."""
    if z.shape[0] < 2:
        return np.full(z.shape[0], np.inf)
    d = np.abs(z[:, None] - z[None, :])
    np.fill_diagonal(d, np.inf)
    return _MOVE * d.min(axis=1)


def _bisect_exit(ctx: _Ctx, br: _Open, t_out: float, keeps: Callable[[complex, float], bool]
                 ) -> None:
    """Append the branch's last point for which ``keeps(z, near)`` holds (inside the
    bounds, away from the singular points), the crossing bisected in t to 1e-9 of the
    range."""
    t_in = br.t
    for _ in range(60):
        if abs(t_out - t_in) <= 1e-9 * ctx.t_span:
            break
        t_mid = 0.5 * (t_in + t_out)
        z, ok, near = _correct(ctx, t_mid, np.array([_predict(ctx, br, t_mid)]),
                               np.array([br.sign]), np.array([br.z]))
        if ok[0] and keeps(complex(z[0]), float(near[0])):
            br.values.append(t_mid)
            br.points.append(complex(z[0]))
            t_in = t_mid
        elif ok[0]:
            t_out = t_mid
        else:
            break


def _close(ctx: _Ctx, br: _Open, reason: Reason) -> Reason:
    br.ends = reason
    return reason


def _fail(ctx: _Ctx, br: _Open, t_fail: float, *, final: bool = True,
          fold: list[tuple[float, complex] | None] | None = None) -> Reason | None:
    """No step from the branch's last value towards ``t_fail`` continues ``br``: locate
    the event it ran into (a fold between the two values, or, with ``final``, two saddles
    meeting), and end the branch on the event's point; or say why not. Not ``final``: None
    when no fold lies within the step (the caller goes on halving it); ``fold`` keeps the
    fold located on an earlier try of the same step."""
    f, holo = ctx.at(br.t)
    _, _, _, near, kscale = nw.newton(f, holo, np.array([br.z]), with_k=True)
    assert kscale is not None
    if final and _too_near(ctx, 0.5 * float(near[0])):
        return _close(ctx, br, "singular")
    jac = jacobian(f, np.array([[br.z.real, br.z.imag]]))[0]
    s_max = float(np.linalg.svd(jac, compute_uv=False)[0])
    # Two saddles meeting (J -> 0 altogether: a harmonic field's det J = -|w'|^2 touches 0
    # without crossing it) or a fold (one singular value -> 0).
    flat = s_max < _FLAT * kscale[0]
    if flat and not final:
        return None
    step = t_fail - br.t
    window = max(4 * abs(step), 1e-6 * ctx.t_span)
    seen = [(t, z) for t, z, fl in ctx.events if fl == flat and abs(t - br.t) <= window
            and abs(z - br.z) <= 1e-2 * ctx.extent]
    if seen:
        hit: tuple[float, complex] | None = seen[0]
    elif fold:
        hit = fold[0]
    else:
        hit = (locate_merge if flat else locate_fold)(ctx.family, br.z, br.t, tol=ctx.tol)
        if fold is not None:
            fold.append(hit)
        if hit is not None:
            ctx.events.append((hit[0], hit[1], flat))
    if final:
        ok = hit is not None and abs(hit[0] - br.t) <= window
    else:  # the fold must lie within the failed step, ahead of the branch
        ok = hit is not None and -1e-9 * ctx.t_span <= (hit[0] - br.t) * math.copysign(
            1.0, step) <= abs(step) * (1 + 1e-9)
    if hit is not None and ok and abs(hit[1] - br.z) <= 1e-2 * ctx.extent:
        br.event = (hit[0], hit[1], "saddle-saddle" if flat else "saddle-node")
        if (hit[0] - br.t) * math.copysign(1.0, step) > 0:  # (not when it crept up to it)
            br.values.append(hit[0])
            br.points.append(hit[1])
        return _close(ctx, br, "event")
    return _close(ctx, br, "lost") if final else None


_FLAT = 1e-2
"""J's larger singular value under this x K (the size of J's terms): both are small."""


def _local(family: ParameterFamily, x3: NDArray[np.float64]) -> tuple[float, float, float]:
    """(|v| / S, S / K the local length, the distance to the nearest singular point) at
    (x, y, t)."""
    f = family.field(float(x3[2]))
    v, _, scale, near, kscale = nw.newton(f, nw.holo(f), np.array([complex(x3[0], x3[1])]),
                                           with_k=True)
    assert kscale is not None
    return (float(abs(v[0]) / scale[0]), float(scale[0] / max(kscale[0], 1e-300)),
            float(near[0]))


def _damped(dx: NDArray[np.float64], length: float, near: float
            ) -> NDArray[np.float64] | None:
    """A Newton step in (x, y, t) moving the point at most a tenth of the local length
    (or of the way to a singular point); None when it is not finite."""
    sz = math.hypot(dx[0], dx[1])
    if not (math.isfinite(sz) and math.isfinite(dx[2])):
        return None
    lim = 0.1 * min(length, near)
    return dx * (lim / sz) if sz > lim else dx


def _converged(dx: NDArray[np.float64], span: float, extent: float) -> bool:
    return abs(dx[2]) <= 1e-14 * span and math.hypot(dx[0], dx[1]) <= 1e-13 * extent


def locate_merge(family: ParameterFamily, z: complex, t: float, *, tol: float = 1e-10,
                 max_iter: int = 40) -> tuple[float, complex] | None:
    """Two saddles meeting near ``(z, t)``: v(p, t) = 0 and J(p, t) = 0 together (a
    monkey saddle; in a harmonic field w and w' vanish), by Gauss-Newton on the five
    equations in (x, y, t) (they have an exact solution: the fit converges
    quadratically). Returns ``(t*, p*)`` or None."""
    x = np.array([z.real, z.imag, t], dtype=np.float64)
    span = max(abs(t), 1.0)
    extent = family.scene.extent
    _, length0, _ = _local(family, x)

    def r(x3: NDArray[np.float64]) -> NDArray[np.float64]:
        f = family.field(float(x3[2]))
        p = x3[:2].reshape(1, 2)
        return np.concatenate((velocity(f, p)[0], length0 * jacobian(f, p)[0].ravel()))

    try:
        for _ in range(max_iter):
            r0 = r(x)
            _, length, near = _local(family, x)
            hx = 1e-6 * min(length, near, extent)
            ht = 1e-7 * span
            m = np.empty((6, 3))
            for j, hj in enumerate((hx, hx, ht)):
                e = np.zeros(3)
                e[j] = hj
                m[:, j] = (r(x + e) - r(x - e)) / (2 * hj)
            step = _damped(np.asarray(np.linalg.lstsq(m, -r0, rcond=None)[0], np.float64),
                           length, near)
            if step is None:
                return None
            x = x + step
            if _converged(step, span, extent):
                break
        rel, length, _ = _local(family, x)
        f = family.field(float(x[2]))
        jac = jacobian(f, x[:2].reshape(1, 2))[0]
    except (SceneError, np.linalg.LinAlgError):
        return None
    _, _, _, _, kscale = nw.newton(f, nw.holo(f), np.array([complex(x[0], x[1])]),
                                    with_k=True)
    assert kscale is not None
    if not rel <= 10 * tol or not float(np.abs(jac).max()) <= 1e-6 * float(kscale[0]):
        return None
    return float(x[2]), complex(x[0], x[1])


def locate_fold(family: ParameterFamily, z: complex, t: float, *, tol: float = 1e-10,
                max_iter: int = 40) -> tuple[float, complex] | None:
    """A fold (saddle-node) near ``(z, t)``: Newton on v(p, t) = 0, det J(p, t) / |J|^2 = 0
    in (x, y, t); the derivatives are central differences of v and of the analytic
    Jacobian. Returns ``(t*, p*)`` with |v| <= ``tol`` x the local field scale there, or
    None when Newton does not converge."""
    x = np.array([z.real, z.imag, t], dtype=np.float64)
    span = max(abs(t), 1.0)
    extent = family.scene.extent

    def g(t3: float, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """(v_x, v_y, det J / |J|^2) at points p (P, 2), parameter t3: (P, 3)."""
        f = family.field(t3)
        v = velocity(f, p)
        jac = jacobian(f, p)
        det = _det(jac) / np.maximum((jac * jac).sum(axis=(-2, -1)), 1e-300)
        return np.c_[v, det]

    try:
        _, length, near = _local(family, x)
        hx = 1e-6 * min(length, near, extent)
        ht = 1e-7 * span
        steps = np.array([[0.0, 0.0], [hx, 0.0], [-hx, 0.0], [0.0, hx], [0.0, -hx]])
        for it in range(max_iter):
            here = g(float(x[2]), x[:2] + steps)  # the point and its x, y neighbours
            g0 = here[0]
            m = np.empty((3, 3))
            m[:, 0] = (here[1] - here[2]) / (2 * hx)
            m[:, 1] = (here[3] - here[4]) / (2 * hx)
            p = x[:2].reshape(1, 2)
            m[:, 2] = (g(float(x[2] + ht), p)[0] - g(float(x[2] - ht), p)[0]) / (2 * ht)
            dx = _damped(np.linalg.solve(m, -g0), length, near)
            if dx is None:
                return None
            x = x + dx
            if _converged(dx, span, extent):
                break
            if it >= 12 and abs(dx[2]) > 1e-6 * span:
                return None  # not converging: Newton from a good start takes ~5 steps
        rel, _, _ = _local(family, x)
    except (SceneError, np.linalg.LinAlgError):
        return None
    if not rel <= 10 * tol or not abs(g(float(x[2]), x[:2].reshape(1, 2))[0, 2]) <= 1e-6:
        return None
    return float(x[2]), complex(x[0], x[1])


def trace_critical_points(
    scene: Scene, parameter: str = "field.k_t", value_range: tuple[float, float] = (0.0, 2.0),
    steps: int = 200, *, search_every: int = 1, tol: float = 1e-10, grid: int = 48,
    include_inside: bool = True, progress: Callable[[int, int], None] | None = None,
    known: Sequence[tuple[float, ArrayLike, str]] = (),
) -> Trace:
    """Every critical point's path as one scene key runs over a range (the module docstring
    says how branches are followed and why they end).

    A fresh search (seeding grid ``grid`` per side) runs at the first and last value and
    every ``search_every`` grid steps; a point it finds is followed back, so a larger
    ``search_every`` (the sandbox's while dragging) only misses pairs that are born and
    vanish again between two searches.

    Parameters
    ----------
    scene
        The scene.
    parameter
        The key path varied (:class:`ParameterFamily`: ``field.k_t``, ``obstacles[0].q`` or
        ``obstacles.0.q``, ...).
    value_range
        The key's first and last value (either order).
    steps
        Grid steps over the range (branches take smaller steps where they need to).
    search_every
        A full critical-point search every this many steps.
    tol
        Convergence of every point, relative to the local field scale.
    grid
        Seeding grid per side of the searches.
    include_inside
        Also follow points inside obstacle bodies.
    progress
        Called as ``progress(k, steps)`` after each step.
    known
        Critical points found elsewhere, as ``(value, position (2,), kind)`` (the sandbox
        passes the ones on screen): each is on the trace, followed both ways if no branch
        passes through it.

    Returns
    -------
    Trace
        The branches (:class:`Branch`) and the events where they meet (:class:`TraceEvent`);
        :func:`trace_to_json` is ``qh-sandbox trace --json``.

    Raises
    ------
    SceneError
        For a parameter the scene does not have or a range end the scene refuses.

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> tr = trace_critical_points(resolve_scene("fig4_holonomic_go_round"), "field.k_t",
    ...                            (0.0, 1.0), steps=50)
    >>> [(e.kind, e.change, round(e.value, 4)) for e in tr.events]
    [('saddle-node', 'vanish', 0.6275)]
    """
    if steps < 1 or search_every < 1:
        raise ValueError("steps and search_every must be at least 1")
    lo, hi = float(value_range[0]), float(value_range[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo == hi:
        raise SceneError(f"--range: {lo:g} {hi:g}: expected two different finite values")
    family = ParameterFamily(scene, parameter)
    family.field(lo)
    family.field(hi)
    bounds: Bounds = (tuple(scene.bounds[0]), tuple(scene.bounds[1]))  # type: ignore[assignment]
    ctx = _Ctx(family, bounds, scene.extent, tol, abs(hi - lo), include_inside)
    values = np.linspace(lo, hi, steps + 1)
    match_r = 1e-6 * scene.extent

    def search(t: float) -> list[tuple[complex, str]]:
        f, _ = ctx.at(t)
        found = qc.find_critical_points(f, bounds, grid=grid, tol=tol,
                                        include_inside=include_inside)
        return [(complex(c.position[0], c.position[1]), str(c.kind)) for c in found]

    branches: list[_Open] = []
    searches = 1
    for z, kind in search(lo):
        if kind != "degenerate":
            branches.append(_Open([lo], [z], -1.0 if kind == "saddle" else 1.0, kind))
    for k in range(1, steps + 1):
        t_prev, t_new = float(values[k - 1]), float(values[k])
        _step_all(ctx, [br for br in branches if br.ends is None and br.t == t_prev], t_new)
        if k % search_every and k != steps:
            if progress is not None:
                progress(k, steps)
            continue
        found = search(t_new)
        searches += 1
        here = [br.z for br in branches if br.ends is None and br.t == t_new]
        for z, kind in found:
            if kind == "degenerate" or any(abs(z - h) <= match_r for h in here):
                continue
            nb = _Open([t_new], [z], -1.0 if kind == "saddle" else 1.0, kind)
            if _follow_back(ctx, nb, values[:k][::-1], branches, match_r):
                branches.append(nb)
                here.append(z)
        if progress is not None:
            progress(k, steps)
    for br in branches:
        if br.ends is None:
            br.ends = "range"
    _add_known(ctx, known, values, branches, match_r)
    return _finish(ctx, branches, family.path, (lo, hi), steps, searches)


def _follow(ctx: _Ctx, t0: float, z0: complex, sign: float, kind: str,
            values: Sequence[float], branches: list[_Open], match_r: float) -> _Open | None:
    """A point followed from ``(t0, z0)`` over ``values`` (in the order given) until it
    ends; None when it runs into a branch that is known already."""
    o = _Open([t0], [z0], sign, kind)
    for t in values:
        t = float(t)
        others = [br.points[br.values.index(o.t)] for br in branches if o.t in br.values]
        move = _MOVE * min((abs(p - o.z) for p in others), default=math.inf)
        if _advance(ctx, o, t, move if move > 0 else math.inf) is not None:
            break
        for br in branches:
            if br.t == t or t in br.values:
                j = br.values.index(t) if br.t != t else len(br.values) - 1
                if abs(br.points[j] - o.z) <= match_r:
                    return None
    if o.ends is None:
        o.ends = "range"
    return o


def _follow_back(ctx: _Ctx, nb: _Open, back: NDArray[np.float64], branches: list[_Open],
                 match_r: float) -> bool:
    """Follow a newly found point back over the grid values ``back`` (descending away from
    where it was found) to where it came from; False when it turns out to be a branch
    that is known already."""
    rev = _follow(ctx, nb.t, nb.z, nb.sign, nb.kind, list(back), branches, match_r)
    if rev is None:
        return False
    nb.values = rev.values[::-1]
    nb.points = rev.points[::-1]
    nb.starts = rev.ends if rev.ends is not None else "range"
    nb.start_event = rev.event
    return True


def _add_known(ctx: _Ctx, known: Sequence[tuple[float, ArrayLike, str]],
               values: NDArray[np.float64], branches: list[_Open], match_r: float) -> None:
    """Make sure every known critical point is on a branch: one that no branch passes
    through (born and gone between two searches) is followed both ways."""
    direction = 1.0 if values[-1] > values[0] else -1.0
    for t_k, p, kind in known:
        t_k = float(t_k)
        z = complex(*np.asarray(p, dtype=np.float64).reshape(2))
        if kind == "degenerate" or not ctx.inside_bounds(z):
            continue
        sign = -1.0 if kind == "saddle" else 1.0
        # The branches alive at t_k, corrected there from their interpolated positions.
        cand = []
        for br in branches:
            lo, hi = min(br.values[0], br.values[-1]), max(br.values[0], br.values[-1])
            if lo <= t_k <= hi and br.sign == sign:
                vs = np.array(br.values)
                order = np.argsort(vs)
                pts = np.array(br.points)[order]
                cand.append(complex(np.interp(t_k, vs[order], pts.real),
                                    np.interp(t_k, vs[order], pts.imag)))
        if cand:
            zc, ok, _ = _correct(ctx, t_k, np.array(cand), np.full(len(cand), sign))
            if np.any(ok & (np.abs(zc - z) <= match_r)):
                continue
        after = [float(v) for v in values if (v - t_k) * direction > 0]
        before = [float(v) for v in values if (v - t_k) * direction < 0][::-1]
        fwd = _follow(ctx, t_k, z, sign, kind, after, branches, match_r)
        back = _follow(ctx, t_k, z, sign, kind, before, branches, match_r)
        if fwd is None or back is None:
            continue
        nb = _Open(back.values[::-1] + fwd.values[1:], back.points[::-1] + fwd.points[1:],
                   sign, kind, starts=back.ends or "range", ends=fwd.ends or "range",
                   event=fwd.event, start_event=back.event)
        branches.append(nb)


def _pair_lost(ctx: _Ctx, opened: list[_Open]) -> None:
    """A saddle and a node that both stop, lost, at one point and value met there and
    vanished where J jumps (on a circle of the human's band, det J changes sign without
    passing 0, so no fold is there to solve for): an event located by the steps, to the
    smallest step."""
    ends = [(i, True) for i, br in enumerate(opened) if br.ends == "lost"]
    ends += [(i, False) for i, br in enumerate(opened) if br.starts == "lost"]

    def where(i: int, at_end: bool) -> tuple[float, complex]:
        br = opened[i]
        return (br.values[-1], br.points[-1]) if at_end else (br.values[0], br.points[0])

    used: set[tuple[int, bool]] = set()
    for a in ends:
        for b in ends:
            if a in used or b in used or a >= b or a[1] != b[1]:
                continue
            (ta, za), (tb, zb) = where(*a), where(*b)
            if opened[a[0]].sign == opened[b[0]].sign or abs(ta - tb) > 1e-6 * ctx.t_span \
                    or abs(za - zb) > 1e-4 * ctx.extent:
                continue
            used.update((a, b))
            ev = (0.5 * (ta + tb), 0.5 * (za + zb), "saddle-node")
            for i, at_end in (a, b):
                if at_end:
                    opened[i].ends, opened[i].event = "event", ev
                else:
                    opened[i].starts, opened[i].start_event = "event", ev
            ctx.stepped.append((ev[0], ev[1]))


def _finish(ctx: _Ctx, opened: list[_Open], parameter: str, rng: tuple[float, float],
            steps: int, searches: int) -> Trace:
    _pair_lost(ctx, opened)
    branches = []
    for br in opened:
        pts = np.array([[z.real, z.imag] for z in br.points], dtype=np.float64)
        branches.append(Branch(kind=br.kind, values=np.array(br.values, dtype=np.float64),
                               positions=pts, starts=br.starts,
                               ends=br.ends if br.ends is not None else "range"))
    # One event per meeting: every branch that meets there located it.
    raw: list[tuple[float, complex, str, int, bool]] = []
    for i, br in enumerate(opened):
        if br.event is not None:
            raw.append((*br.event, i, True))
        if br.start_event is not None:
            raw.append((*br.start_event, i, False))
    events: list[TraceEvent] = []
    used = [False] * len(raw)
    increasing = rng[1] > rng[0]
    for a, (t, z, kind, i, at_end) in enumerate(raw):
        if used[a]:
            continue
        members, ending = [i], {at_end == increasing}
        for b in range(a + 1, len(raw)):
            tb, zb, _, j, end_b = raw[b]
            close = abs(tb - t) <= 1e-7 * ctx.t_span and abs(zb - z) <= 1e-4 * ctx.extent
            if not used[b] and close:
                used[b] = True
                members.append(j)
                ending.add(end_b == increasing)
        # Branches that end at the event as the value increases vanish there.
        change: Literal["vanish", "appear", "cross"] = (
            "cross" if len(ending) == 2 else "vanish" if True in ending else "appear")
        exact = not any(abs(t - ts) <= 1e-12 * ctx.t_span and abs(z - zs) <= 1e-12 * ctx.extent
                        for ts, zs in ctx.stepped)
        events.append(TraceEvent(kind, t, np.array([z.real, z.imag]), change,
                                 tuple(sorted(set(members))), exact))
    events.sort(key=lambda e: e.value if increasing else -e.value)
    return Trace(parameter, rng, tuple(branches), tuple(events), steps, searches)


def iter_points(trace: Trace) -> Iterator[tuple[int, float, NDArray[np.float64]]]:
    """``(branch, value, position)`` for every point of every branch."""
    for i, b in enumerate(trace.branches):
        for t, p in zip(b.values, b.positions, strict=True):
            yield i, float(t), p
