"""The velocity potential field: velocity, potential Phi, speed and the analytic Jacobian.

Conventions (``docs/design.md``): for a point p, obstacle centres o_i, goal g and
perp(x, y) = (-y, x),

    v(p) = U (cos a, sin a)                                 uniform flow, eq. 1
         + sum_i q_i (p - o_i) / |p - o_i|^2                source (V_n), eq. 2
         + k_t sum_i c_i perp(p - o_i) / |p - o_i|^2        vortex (V_t), eq. 2
         + k_g (g - p) / r^2                                harmonic goal, eq. 3/4
           or k_g (1 - exp(-k r^2)) / r * (g - p) / r       quasi-harmonic goal, eq. 5

         + human term (scenes with a [human]; see below)

and v = -grad(Phi) for the vortex-free part. Every function takes points of shape
``(..., 2)`` and is vectorised over the leading axes; a float32 input is computed in
float32 (the display grid), anything else in float64.

The human term (:class:`HumanTerm`, the robot's command relative to the human, as
:func:`qhcore.human.human_command` defines it but *without* its ``+ v_human``): for the
human at h, r = |p - h|, e_h = (h - p) / r, follow distance D_f, safety distance D_s and
the band radii D_a = D_f - SETTLE_FRACTION (D_f - D_s), D_r = D_s + SETTLE_FRACTION (D_f - D_s)
(:func:`human_band`),

    v_h(p) = f(r) e_h,   f(r) = k_h (1 - exp(-k_a rho^2)) / rho,  rho = r - D_a   (r > D_a)
                              = 0                                    (D_r <= r <= D_a)
                              = -q_h (1 / r - 1 / D_r)                (r < D_r, a source)

(:func:`human_speed`; f > 0 attracts). Phi_h(r) = integral of f dr, zero in the band:
(k_h / 2) Ein(k_a rho^2) beyond D_a, -q_h (ln(r / D_r) - r / D_r + 1) inside D_r (a hill
at the human). v_h is continuous; its Jacobian jumps on the circles D_a and D_r. In a
human scene the goal is only the human's destination: :func:`compile_field` leaves the
goal term out and puts the human term in (``include_human=False`` gives the scene's goal
and no human, as :func:`qhcore.world.build_world` wants it: the simulation adds the human's
terms itself).

Singular points: within ``core_radius`` of an obstacle centre (or of a harmonic goal, or
of the human) the distance is clipped to ``core_radius``, so values there are finite but
not the field's; use :func:`inside_obstacles` to mask bodies.

>>> import numpy as np
>>> from qhcore.scene import parse_scene
>>> f = compile_field(parse_scene({"name": "sink", "bounds": [[-1, -1], [1, 1]],
...                                "goal": {"position": [0, 0], "model": "harmonic"}}))
>>> velocity(f, np.array([0.5, 0.0])).round(6).tolist()
[-2.0, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from qhcore.scene import Human, Scene
from qhcore.types import Bounds

__all__ = [
    "SETTLE_FRACTION",
    "CompiledField",
    "GridSample",
    "HumanTerm",
    "clearance",
    "compile_field",
    "ein",
    "grid_points",
    "human_band",
    "human_potential",
    "human_speed",
    "human_speed_and_slope",
    "inside_obstacles",
    "jacobian",
    "potential",
    "sample_grid",
    "singular_points",
    "speed",
    "surface_distance",
    "velocity",
]

EULER_GAMMA = 0.5772156649015329
_EIN_SERIES_MAX = 1e-2
_EIN_LUT_N = 16384
"""Intervals of the float32 look-up table of Ein(s) - ln(1 + s) over u = s / (1 + s)."""
SETTLE_FRACTION = 0.25
"""How far inside the human's follow band (a fraction of its width) the attraction and the
source end (see :func:`human_band` and :mod:`qhcore.human`)."""


def human_band(follow_distance: float, safety_distance: float) -> tuple[float, float]:
    """``(D_r, D_a)``: the source acts inside D_r, the attraction beyond D_a, units.

    >>> human_band(10.0, 5.0)
    (6.25, 8.75)
    """
    d_a = follow_distance - SETTLE_FRACTION * (follow_distance - safety_distance)
    d_r = safety_distance + SETTLE_FRACTION * (follow_distance - safety_distance)
    return d_r, d_a


def attraction_speed(rho: ArrayLike, gain: float, k: float) -> NDArray[np.float64]:
    """k_h (1 - exp(-k rho^2)) / rho for rho > 0 and 0 for rho <= 0, units/s: the
    quasi-harmonic attraction of eq. 5 (speed towards its centre at distance rho)."""
    rho = np.asarray(rho, dtype=np.float64)
    safe = np.maximum(rho, 1e-12)
    out = gain * -np.expm1(-k * safe * safe) / safe
    return np.where(rho > 0, out, 0.0)


def human_speed(r: ArrayLike, inner: float, outer: float, gain: float, k: float,
                q: float) -> NDArray[np.float64]:
    """f(r), the human term's speed *towards* the human at distance ``r`` > 0 (units/s):
    the attraction beyond ``outer`` = D_a, zero in the band, -q (1/r - 1/D_r) inside
    ``inner`` = D_r (a source). float64."""
    r = np.asarray(r, dtype=np.float64)
    attract = attraction_speed(r - outer, gain, k)
    repel = np.where(r < inner, q * (1.0 / r - 1.0 / inner), 0.0)
    return attract - repel


@dataclass(frozen=True)
class HumanTerm:
    """The human's term of the field (see the module docstring): a radial field round
    ``position`` with the band radii ``inner`` = D_r < ``outer`` = D_a."""

    position: tuple[float, float]
    """The human, units."""
    inner: float
    """D_r, units: the source acts inside it."""
    outer: float
    """D_a, units: the attraction acts beyond it."""
    gain: float = 1.0
    """k_h, units^2/s."""
    k: float = 1.0
    """k_a, 1/units^2."""
    q: float = 1.0
    """q_h, units^2/s."""

    @classmethod
    def from_human(cls, human: Human, position: ArrayLike | None = None) -> HumanTerm:
        """The term of a scene's [human], at ``position`` (default: ``human.position``)."""
        pos = human.position if position is None else np.asarray(position, float).reshape(2)
        inner, outer = human_band(human.follow_distance, human.safety_distance)
        return cls(position=(float(pos[0]), float(pos[1])), inner=inner, outer=outer,
                   gain=float(human.attraction_gain), k=float(human.attraction_k),
                   q=float(human.repulsion))

    def at(self, position: ArrayLike) -> HumanTerm:
        """The same term with the human at ``position`` (2,)."""
        pos = np.asarray(position, dtype=np.float64).reshape(2)
        return replace(self, position=(float(pos[0]), float(pos[1])))

    def speed(self, r: ArrayLike) -> NDArray[np.float64]:
        """f(r) (:func:`human_speed`), units/s towards the human."""
        return human_speed(r, self.inner, self.outer, self.gain, self.k, self.q)


def human_speed_and_slope(
    term: HumanTerm, r: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(f(r), f'(r))`` of the human term at distances ``r`` > 0, float64. f' jumps on
    the circles D_r (from q_h / D_r^2 to 0) and D_a (from 0 to k_h k_a); exactly on
    them it is the band's, 0."""
    r = np.asarray(r, dtype=np.float64)
    rho = r - term.outer
    pos = rho > 0
    safe = np.where(pos, rho, 1.0)
    s = term.k * safe * safe
    em1 = np.expm1(-s)
    f = np.where(pos, -term.gain * em1 / safe, 0.0)
    # f' = k_h (2 k e^-s - (1 - e^-s) / rho^2) = k_h k (1 - 3 s / 2 + ...) for small s.
    df = np.where(s < 1e-8, term.gain * term.k * (1.0 - 1.5 * s),
                  term.gain * (2.0 * term.k * (em1 + 1.0) + em1 / (safe * safe)))
    df = np.where(pos, df, 0.0)
    inside = r < term.inner
    if inside.any():
        ri = np.where(inside, r, 1.0)
        f = np.where(inside, -term.q * (1.0 / ri - 1.0 / term.inner), f)
        df = np.where(inside, term.q / (ri * ri), df)
    return f, df


def human_potential(term: HumanTerm, r: ArrayLike) -> NDArray[np.float64]:
    """Phi_h(r) = integral of f dr (so v_h = -grad Phi_h), zero in the band, float64:
    (k_h / 2) Ein(k_a rho^2) beyond D_a, -q_h (ln(r / D_r) - r / D_r + 1) inside D_r."""
    r = np.asarray(r, dtype=np.float64)
    rho = np.maximum(r - term.outer, 0.0)
    phi = 0.5 * term.gain * np.asarray(ein(term.k * rho * rho), dtype=np.float64)
    t = np.minimum(r, term.inner) / term.inner
    phi -= term.q * (np.log(t) - t + 1.0)
    return phi


@dataclass(frozen=True, eq=False)
class CompiledField:
    """A scene's field as arrays. Build with :func:`compile_field`; vary with ``with_``."""

    centres: NDArray[np.float64]
    """(N, 2) obstacle centres, units."""
    q: NDArray[np.float64]
    """(N,) source strengths."""
    circulation: NDArray[np.float64]
    """(N,) vortex senses c_i (multiplied by k_t)."""
    radii: NDArray[np.float64]
    """(N,) body radii (half side for squares), units."""
    square: NDArray[np.bool_]
    """(N,) True where the body is a square."""
    k_t: float = 0.0
    uniform: tuple[float, float] = (0.0, 0.0)
    """U (cos a, sin a), units/s."""
    goal: tuple[float, float] | None = None
    goal_model: Literal["quasi-harmonic", "harmonic"] = "quasi-harmonic"
    k_g: float = 1.0
    k: float = 1.0
    core_radius: float = 1e-9
    """Distances to a singular centre are clipped to this, units."""
    human: HumanTerm | None = None
    """The human's term (human scenes; see the module docstring), or None."""

    @property
    def n_obstacles(self) -> int:
        return int(self.q.shape[0])

    def with_(self, **changes: object) -> CompiledField:
        """A copy with some attributes changed (``f.with_(k_t=0.5)``)."""
        return replace(self, **changes)  # type: ignore[arg-type]


def compile_field(
    scene: Scene, *, k_t: float | None = None, include_human: bool = True,
    human_position: ArrayLike | None = None,
) -> CompiledField:
    """A scene's field as arrays, for :func:`velocity` and the rest.

    Parameters
    ----------
    scene
        The scene.
    k_t
        Overrides ``scene.field.k_t``.
    include_human
        A scene with a [human] gives uniform flow + obstacles + the human term and no goal
        term (the goal is the human's destination, not the robot's). False gives the scene's
        goal term and no human term (what :func:`qhcore.world.build_world` compiles: the
        simulation adds the human's terms).
    human_position
        Where the human term is (default ``scene.human.position``; the sandbox passes the
        walking human's position).

    Returns
    -------
    CompiledField
        Frozen; vary it with :meth:`CompiledField.with_` (``f.with_(k_t=0.5)``).

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> f = compile_field(resolve_scene("fig1_two_obstacles_kt0"))
    >>> f.n_obstacles, f.goal, f.goal_model
    (2, (0.0, 1.0), 'harmonic')
    """
    if human_position is not None and scene.human is None:
        raise ValueError("human_position: the scene has no [human]")
    n = len(scene.obstacles)
    centres = np.array([o.position for o in scene.obstacles], dtype=np.float64).reshape(n, 2)
    a = math.radians(scene.field.uniform_angle_deg)
    u = scene.field.uniform_speed
    human = None
    goal = scene.goal
    if scene.human is not None and include_human:
        human = HumanTerm.from_human(scene.human, human_position)
        goal = None
    return CompiledField(
        centres=centres,
        q=np.array([o.q for o in scene.obstacles], dtype=np.float64),
        circulation=np.array([o.circulation for o in scene.obstacles], dtype=np.float64),
        radii=np.array([o.radius for o in scene.obstacles], dtype=np.float64),
        square=np.array([o.shape == "square" for o in scene.obstacles], dtype=bool),
        k_t=scene.field.k_t if k_t is None else float(k_t),
        uniform=(u * math.cos(a), u * math.sin(a)),
        goal=None if goal is None else (float(goal.position[0]), float(goal.position[1])),
        goal_model="quasi-harmonic" if goal is None else goal.model,
        k_g=1.0 if goal is None else goal.k_g,
        k=1.0 if goal is None else goal.k,
        core_radius=1e-9 * max(scene.extent, 1e-12),
        human=human,
    )


def _as_points(p: ArrayLike) -> NDArray[np.floating]:
    arr = np.asarray(p)
    if arr.dtype != np.float32:
        arr = arr.astype(np.float64, copy=False)
    if arr.shape[-1:] != (2,):
        raise ValueError(f"points must have shape (..., 2), got {arr.shape}")
    return arr


def _quasi_h(s: NDArray[np.floating], r2: NDArray[np.floating], k: float) -> NDArray[np.floating]:
    """h(r) = (1 - exp(-k r^2)) / r^2, finite (= k) at r = 0."""
    h = -np.expm1(-s)
    small = s < 1e-6
    np.divide(h, r2, out=h, where=~small)
    if small.any():
        h[small] = k * (1.0 - 0.5 * s[small])
    return h


def velocity(
    field: CompiledField, p: ArrayLike, obstacle_weight: ArrayLike | None = None
) -> NDArray[np.floating]:
    """The velocity command v(p) (eq. 1, 2, 3/4 or 5: the module docstring).

    Parameters
    ----------
    field
        The compiled field.
    p
        Points, shape (..., 2), units; float32 points are computed in float32.
    obstacle_weight
        Broadcastable to (..., N): scales obstacle i's source and vortex terms at each
        point (the robots' detection range).

    Returns
    -------
    ndarray
        (..., 2), units/s.

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> f = compile_field(resolve_scene("fig1_two_obstacles_kt0"))
    >>> bool(np.hypot(*velocity(f, [0.0, 1 - np.sqrt(1.01)])) < 1e-12)  # the saddle
    True
    """
    pts = _as_points(p)
    dtype = pts.dtype
    shape = pts.shape[:-1]
    flat = pts.reshape(-1, 2)  # 0-d inputs would turn the in-place temporaries into scalars
    # Contiguous coordinates: every per-obstacle pass below reads them again.
    x, y = np.ascontiguousarray(flat[:, 0]), np.ascontiguousarray(flat[:, 1])
    vx = np.full(x.shape, field.uniform[0], dtype=dtype)
    vy = np.full(x.shape, field.uniform[1], dtype=dtype)
    if field.n_obstacles:
        w = None if obstacle_weight is None else np.broadcast_to(
            np.asarray(obstacle_weight, dtype=dtype), (*shape, field.n_obstacles)
        ).reshape(-1, field.n_obstacles)
        if x.size * field.n_obstacles <= _BROADCAST_MAX:
            _add_obstacles_broadcast(field, x, y, w, vx, vy)
        else:
            _add_obstacles_inplace(field, x, y, w, vx, vy)
    if field.goal is not None:
        ex = x - dtype.type(field.goal[0])
        ey = y - dtype.type(field.goal[1])
        r2 = ex * ex + ey * ey
        if field.goal_model == "harmonic":
            np.maximum(r2, field.core_radius**2, out=r2)
            h = np.reciprocal(r2)
        else:
            h = _quasi_h(field.k * r2, r2, field.k)
        h *= dtype.type(field.k_g)
        vx -= h * ex
        vy -= h * ey
    if field.human is not None:
        hx = x - dtype.type(field.human.position[0])
        hy = y - dtype.type(field.human.position[1])
        r = hx * hx
        r += hy * hy
        np.sqrt(r, out=r)
        h = _human_h(field.human, r, field.core_radius)
        vx -= h * hx
        vy -= h * hy
    return np.stack((vx, vy), axis=-1).reshape(*shape, 2)


def _human_h(term: HumanTerm, r: NDArray[np.floating], core: float) -> NDArray[np.floating]:
    """H = f(r) / r of the human term (v_h = -H (p - h)) in r's dtype, without masks:
    f = k_h k_a rho g(k_a rho^2) with rho = max(r - D_a, 0), g(s) = (1 - e^-s) / s (s
    floored at a tiny value, where expm1 is exact), minus q_h max(D_r - r, 0) / (r D_r).
    ``r`` (distances to the human) is overwritten: clipped to ``core``."""
    f = r.dtype.type
    np.maximum(r, f(core), out=r)
    rho = r - f(term.outer)
    np.maximum(rho, f(0.0), out=rho)
    s = rho * rho
    s *= f(term.k)
    np.maximum(s, f(1e-30), out=s)
    g = np.negative(s)
    np.expm1(g, out=g)  # e^-s - 1 = -s g(s)
    g /= s
    g *= rho
    g *= f(term.gain * term.k)  # -f_attraction
    rep = np.subtract(f(term.inner), r)
    np.maximum(rep, f(0.0), out=rep)
    rep /= r
    rep *= f(term.q / term.inner)  # f_source = -rep
    g += rep  # -f
    g /= r
    np.negative(g, out=g)
    return g


_BROADCAST_MAX = 1 << 14
"""Points x obstacles below which one broadcast (P, N) pass beats N in-place passes (a few
robots among many obstacles); above it the per-obstacle loop keeps memory at O(P)."""


def _add_obstacles_broadcast(
    field: CompiledField, x: NDArray[np.floating], y: NDArray[np.floating],
    w: NDArray[np.floating] | None, vx: NDArray[np.floating], vy: NDArray[np.floating],
) -> None:
    """Add the source and vortex terms (eq. 2) of all obstacles at once, over (P, N)."""
    dtype = x.dtype
    dx = x[:, None] - field.centres[:, 0].astype(dtype)
    dy = y[:, None] - field.centres[:, 1].astype(dtype)
    inv = 1.0 / np.maximum(dx * dx + dy * dy, dtype.type(field.core_radius**2))
    if w is not None:
        inv *= w
    q = field.q.astype(dtype)
    c = (field.k_t * field.circulation).astype(dtype)
    vx += ((q * dx - c * dy) * inv).sum(-1)
    vy += ((q * dy + c * dx) * inv).sum(-1)


def _add_obstacles_inplace(
    field: CompiledField, x: NDArray[np.floating], y: NDArray[np.floating],
    w: NDArray[np.floating] | None, vx: NDArray[np.floating], vy: NDArray[np.floating],
) -> None:
    """Add the source and vortex terms (eq. 2) one obstacle at a time, in place, O(P) memory."""
    dtype = x.dtype
    dx = np.empty_like(x)
    dy = np.empty_like(x)
    r2 = np.empty_like(x)
    tmp = np.empty_like(x)
    core2 = field.core_radius**2
    for i in range(field.n_obstacles):
        np.subtract(x, dtype.type(field.centres[i, 0]), out=dx)
        np.subtract(y, dtype.type(field.centres[i, 1]), out=dy)
        np.multiply(dx, dx, out=r2)
        np.multiply(dy, dy, out=tmp)
        r2 += tmp
        np.maximum(r2, core2, out=r2)
        np.reciprocal(r2, out=r2)  # r2 now holds 1 / |d|^2
        if w is not None:
            r2 *= w[:, i]
        _add_source_vortex(dx, dy, r2, dtype.type(field.q[i]),
                           dtype.type(field.k_t * field.circulation[i]), tmp, vx, vy)


def _add_source_vortex(
    dx: NDArray[np.floating], dy: NDArray[np.floating], inv_r2: NDArray[np.floating],
    q: np.floating, c: np.floating, tmp: NDArray[np.floating],
    vx: NDArray[np.floating], vy: NDArray[np.floating],
) -> None:
    """vx, vy += q d / |d|^2 + c perp(d) / |d|^2 (eq. 2), perp(d) = (-dy, dx), in place;
    ``inv_r2`` holds 1 / |d|^2 (times any sensor weight), ``tmp`` is scratch."""
    np.multiply(dx, q, out=tmp)
    if c:
        tmp -= c * dy
    tmp *= inv_r2
    vx += tmp
    np.multiply(dy, q, out=tmp)
    if c:
        tmp += c * dx
    tmp *= inv_r2
    vy += tmp


def speed(field: CompiledField, p: ArrayLike) -> NDArray[np.floating]:
    """The speed |v(p)|.

    Parameters
    ----------
    field
        The compiled field.
    p
        Points, shape (..., 2), units.

    Returns
    -------
    ndarray
        (...,), units/s.
    """
    v = velocity(field, p)
    return np.hypot(v[..., 0], v[..., 1])


def ein(s: ArrayLike) -> NDArray[np.floating]:
    """Ein(s) = ln s + E1(s) + gamma = integral_0^s (1 - e^-t) / t dt, finite at s = 0.

    >>> float(ein(0.0)), round(float(ein(1.0)), 12)
    (0.0, 0.796599599297)
    """
    s_arr = np.asarray(s)
    out_dtype = np.float32 if s_arr.dtype == np.float32 else np.float64
    s64 = s_arr.astype(np.float64)
    out = np.empty_like(s64)
    small = s64 < _EIN_SERIES_MAX
    big = ~small
    if big.any():
        sb = s64[big]
        out[big] = np.log(sb) + special.exp1(sb) + EULER_GAMMA
    if small.any():
        ss = s64[small]
        # Alternating series sum (-1)^(n+1) s^n / (n n!); five terms reach 1e-16 at s = 0.01.
        out[small] = ss * (1 - ss * (1 / 4 - ss * (1 / 18 - ss * (1 / 96 - ss / 600))))
    return out.astype(out_dtype, copy=False)


def _ein_table() -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Values and slopes (per table step) of c(u) = Ein(s) - ln(1 + s) at u = s / (1 + s)
    = 0, 1/N, ..., 1: c is smooth on [0, 1] (s^2 / 4 near 0, gamma + ln u + E1(s) near 1),
    so one table covers every s >= 0."""
    u = np.linspace(0.0, 1.0, _EIN_LUT_N + 1)
    c = np.full(u.shape, EULER_GAMMA)  # the limit at u = 1 (s = inf)
    s = u[:-1] / (1.0 - u[:-1])
    c[:-1] = np.asarray(ein(s), dtype=np.float64) - np.log1p(s)
    value = np.append(c, c[-1])  # guard entry: the index may reach N
    slope = np.append(np.diff(value), 0.0)
    tabs = (value.astype(np.float32), slope.astype(np.float32))
    for t in tabs:
        t.flags.writeable = False
    return tabs


def _ein_fast32(s: NDArray[np.float32]) -> NDArray[np.float32]:
    """Ein(s) for float32 display grids (s >= 0, not modified): ln(1 + s) plus a linear
    look-up table in u = s / (1 + s); no masks, no branches. Measured against :func:`ein`:
    absolute error below 1e-7 for s <= 1, relative error below 2e-7 beyond (float32)."""
    out = np.log1p(s)
    u = s + np.float32(1.0)
    np.divide(s, u, out=u)
    u *= np.float32(_EIN_LUT_N)
    i = u.astype(np.intp)
    u -= i
    value, slope = _EIN_TABLE32
    frac = slope.take(i)
    frac *= u
    frac += value.take(i)
    out += frac
    return out


def potential(field: CompiledField, p: ArrayLike) -> NDArray[np.floating]:
    """The potential Phi(p), with v = -grad Phi for the vortex-free terms.

    Phi = -U (x cos a + y sin a) - sum_i q_i ln|p - o_i| + Phi_goal, where Phi_goal is
    k_g ln r (harmonic) or (k_g / 2) Ein(k r^2) (quasi-harmonic, eq. 5, finite at the goal).
    The vortex potential -k_t c theta is multi-valued and left out.

    Parameters
    ----------
    field
        The compiled field.
    p
        Points, shape (..., 2), units.

    Returns
    -------
    ndarray
        (...,): obstacles are hills, the goal is the valley.
    """
    pts = _as_points(p)
    dtype = pts.dtype
    shape = pts.shape[:-1]
    flat = pts.reshape(-1, 2)
    x, y = flat[:, 0], flat[:, 1]
    phi = x * dtype.type(-field.uniform[0])
    phi -= dtype.type(field.uniform[1]) * y
    core2 = dtype.type(field.core_radius**2)
    dx = np.empty_like(x)
    r2 = np.empty_like(x)
    for i in range(field.n_obstacles):
        np.subtract(x, dtype.type(field.centres[i, 0]), out=dx)
        np.multiply(dx, dx, out=r2)
        np.subtract(y, dtype.type(field.centres[i, 1]), out=dx)
        dx *= dx
        r2 += dx
        np.maximum(r2, core2, out=r2)
        np.log(r2, out=r2)
        r2 *= dtype.type(0.5 * field.q[i])
        phi -= r2
    if field.goal is not None:
        np.subtract(x, dtype.type(field.goal[0]), out=dx)
        np.multiply(dx, dx, out=r2)
        np.subtract(y, dtype.type(field.goal[1]), out=dx)
        dx *= dx
        r2 += dx
        if field.goal_model == "harmonic":
            np.maximum(r2, core2, out=r2)
            np.log(r2, out=r2)
            r2 *= dtype.type(0.5 * field.k_g)
            phi += r2
        else:
            r2 *= dtype.type(field.k)
            e = _ein_fast32(r2) if dtype == np.float32 else ein(r2)
            phi += dtype.type(0.5 * field.k_g) * e.astype(dtype, copy=False)
    if field.human is not None:
        np.subtract(x, dtype.type(field.human.position[0]), out=dx)
        np.multiply(dx, dx, out=r2)
        np.subtract(y, dtype.type(field.human.position[1]), out=dx)
        dx *= dx
        r2 += dx
        np.sqrt(r2, out=r2)
        phi += _human_phi(field.human, r2, field.core_radius)
    return phi.reshape(shape)


def _human_phi(term: HumanTerm, r: NDArray[np.floating], core: float) -> NDArray[np.floating]:
    """Phi_h(r) in r's dtype without masks (float32: Ein from the look-up table); ``r`` is
    not modified. (k_h / 2) Ein(k_a rho^2), rho = max(r - D_a, 0), minus
    q_h (ln t - t + 1), t = min(max(r, core), D_r) / D_r."""
    f = r.dtype.type
    rho = r - f(term.outer)
    np.maximum(rho, f(0.0), out=rho)
    rho *= rho
    rho *= f(term.k)
    e = _ein_fast32(rho) if r.dtype == np.float32 else ein(rho)
    e = e.astype(r.dtype, copy=False)
    e *= f(0.5 * term.gain)
    t = np.clip(r, f(core), f(term.inner))
    t *= f(1.0 / term.inner)
    lt = np.log(t)
    lt -= t
    lt += f(1.0)
    lt *= f(term.q)
    e -= lt
    return e


def jacobian(field: CompiledField, p: ArrayLike) -> NDArray[np.float64]:
    """The analytic Jacobian dv/dp.

    Parameters
    ----------
    field
        The compiled field.
    p
        Points, shape (..., 2), units.

    Returns
    -------
    ndarray
        (..., 2, 2) float64, J[..., i, j] = d v_i / d p_j, 1/s. Away from the singular points
        the harmonic part's J is symmetric and traceless (every critical point of a purely
        harmonic field is a saddle).

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> j = jacobian(compile_field(resolve_scene("fig1_two_obstacles_kt0")), [0.3, 0.2])
    >>> bool(abs(j[0, 0] + j[1, 1]) < 1e-9 and abs(j[0, 1] - j[1, 0]) < 1e-9)
    True
    """
    pts = _as_points(p).astype(np.float64, copy=False)
    shape = pts.shape[:-1]
    jac = np.zeros((*shape, 2, 2))
    core2 = field.core_radius**2
    if field.n_obstacles:
        d = pts[..., None, :] - field.centres  # (..., N, 2)
        dx, dy = d[..., 0], d[..., 1]
        r2 = np.maximum(dx * dx + dy * dy, core2)
        inv4 = 1.0 / (r2 * r2)
        q = field.q
        c = field.k_t * field.circulation
        # source q d/|d|^2: q (|d|^2 I - 2 d d^T) / |d|^4
        jxx = q * (r2 - 2 * dx * dx)
        jxy = q * (-2 * dx * dy)
        jyy = q * (r2 - 2 * dy * dy)
        # vortex c perp(d)/|d|^2, perp = (-dy, dx): c (|d|^2 R - 2 perp(d) d^T) / |d|^4
        vxx = c * (2 * dy * dx)
        vxy = c * (-r2 + 2 * dy * dy)
        vyx = c * (r2 - 2 * dx * dx)
        vyy = c * (-2 * dx * dy)
        jac[..., 0, 0] = ((jxx + vxx) * inv4).sum(-1)
        jac[..., 0, 1] = ((jxy + vxy) * inv4).sum(-1)
        jac[..., 1, 0] = ((jxy + vyx) * inv4).sum(-1)
        jac[..., 1, 1] = ((jyy + vyy) * inv4).sum(-1)
    if field.goal is not None:
        e = pts - np.asarray(field.goal)
        ex, ey = e[..., 0], e[..., 1]
        r2 = ex * ex + ey * ey
        if field.goal_model == "harmonic":
            r2 = np.maximum(r2, core2)
            # v = -k_g e / |e|^2
            a = -field.k_g / r2
            b = 2 * field.k_g / (r2 * r2)
        else:
            # v = -k_g h(r) e with h = (1 - exp(-s)) / r^2, s = k r^2;
            # J = -k_g (h I + (h'(r) / r) e e^T), h'/r = 2 k e^-s / r^2 - 2 (1 - e^-s) / r^4.
            k = field.k
            s = k * r2
            small = s < 1e-3
            r2s = np.where(small, 1.0, r2)
            em = np.exp(-s)
            h = np.where(small, k * (1 - s / 2 + s * s / 6), -np.expm1(-s) / r2s)
            hr = np.where(
                small,
                k * k * (-1 + 2 * s / 3 - s * s / 4),
                2 * k * em / r2s + 2 * np.expm1(-s) / (r2s * r2s),
            )
            a = -field.k_g * h
            b = -field.k_g * hr
        jac[..., 0, 0] += a + b * ex * ex
        jac[..., 0, 1] += b * ex * ey
        jac[..., 1, 0] += b * ex * ey
        jac[..., 1, 1] += a + b * ey * ey
    if field.human is not None:
        # v = -(f / r) e, e = p - h: J = -(f / r) I - ((f' - f / r) / r^2) e e^T.
        e = pts - np.asarray(field.human.position)
        ex, ey = e[..., 0], e[..., 1]
        r = np.maximum(np.sqrt(ex * ex + ey * ey), field.core_radius)
        fr, df = human_speed_and_slope(field.human, r)
        a = -fr / r
        b = -(a + df) / (r * r)
        jac[..., 0, 0] += a + b * ex * ex
        jac[..., 0, 1] += b * ex * ey
        jac[..., 1, 0] += b * ex * ey
        jac[..., 1, 1] += a + b * ey * ey
    return jac


def singular_points(field: CompiledField) -> NDArray[np.float64]:
    """(M, 2) points where the field is singular: obstacle centres, a harmonic goal and
    the human (its source), in that order."""
    pts = [field.centres]
    if field.goal is not None and field.goal_model == "harmonic":
        pts.append(np.asarray(field.goal, dtype=np.float64)[None])
    if field.human is not None:
        pts.append(np.asarray(field.human.position, dtype=np.float64)[None])
    return np.concatenate(pts, axis=0) if pts else np.zeros((0, 2))


_EIN_TABLE32 = _ein_table()


def inside_obstacles(field: CompiledField, p: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
    """True where p (..., 2) lies inside an obstacle body grown by ``margin`` units.

    Squares are axis-aligned with half side ``radius``; growing a square rounds its corners.
    Computed in float32 for float32 points (the display grid), else in float64.
    """
    pts = _as_points(p)
    dtype = pts.dtype
    shape = pts.shape[:-1]
    flat = pts.reshape(-1, 2)
    if flat.shape[0] * field.n_obstacles <= _BROADCAST_MAX:
        # A few points (robots, critical points): one broadcast pass over (P, N).
        dist = surface_distance(field.centres, field.radii, field.square, flat)
        return np.asarray((dist < margin).any(axis=-1)).reshape(shape)
    x, y = flat[:, 0], flat[:, 1]
    inside = np.zeros(x.shape, dtype=bool)
    ax = np.empty_like(x)
    ay = np.empty_like(x)
    t = np.empty_like(x)
    hit = np.empty(x.shape, dtype=bool)
    m = dtype.type(margin)
    for i in range(field.n_obstacles):
        r = dtype.type(field.radii[i])
        np.subtract(x, dtype.type(field.centres[i, 0]), out=ax)
        np.subtract(y, dtype.type(field.centres[i, 1]), out=ay)
        if field.square[i]:
            np.abs(ax, out=ax)
            np.abs(ay, out=ay)
            np.less(ax, r, out=hit)
            hit &= ay < r
            inside |= hit
            if margin > 0:
                ax -= r
                ay -= r
                np.maximum(ax, 0, out=ax)
                np.maximum(ay, 0, out=ay)
                ax *= ax
                ay *= ay
                ax += ay
                np.less(ax, m * m, out=hit)
                inside |= hit
        else:
            np.multiply(ax, ax, out=t)
            ay *= ay
            t += ay
            rm = r + m
            np.less(t, rm * rm, out=hit)
            inside |= hit
    return inside.reshape(shape)


def surface_distance(
    centres: NDArray[np.float64], radii: NDArray[np.float64], square: NDArray[np.bool_],
    p: ArrayLike,
) -> NDArray[np.float64]:
    """Distance ``(..., N)`` from points ``p (..., 2)`` to each obstacle's surface, units.

    Circles have radius ``radii``; squares are axis-aligned with half side ``radii``.
    Negative inside a body. Broadcasts over the points; no Python loop.
    """
    pts = np.asarray(p, dtype=np.float64)
    dx = np.abs(pts[..., 0, None] - centres[:, 0])  # (..., N)
    dy = np.abs(pts[..., 1, None] - centres[:, 1])
    if not square.any():
        return np.sqrt(dx * dx + dy * dy) - radii
    ox = np.maximum(dx - radii, 0.0)
    oy = np.maximum(dy - radii, 0.0)
    sq = np.sqrt(ox * ox + oy * oy) + np.minimum(np.maximum(dx, dy) - radii, 0.0)
    if square.all():
        return sq
    return np.where(square, sq, np.sqrt(dx * dx + dy * dy) - radii)


def clearance(field: CompiledField, p: ArrayLike) -> NDArray[np.float64]:
    """Distance (...) from p to the nearest obstacle surface, units (negative inside; +inf
    with no obstacle)."""
    pts = _as_points(p).astype(np.float64, copy=False)
    if field.n_obstacles == 0:
        return np.full(pts.shape[:-1], np.inf)
    return surface_distance(field.centres, field.radii, field.square, pts).min(axis=-1)


def grid_points(
    bounds: Bounds, nx: int, ny: int,
    dtype: type[np.floating] = np.float32,
) -> tuple[NDArray[np.floating], NDArray[np.floating], NDArray[np.floating]]:
    """``(xs (nx,), ys (ny,), points (ny, nx, 2))`` of a regular grid over the bounds (the
    points in ``dtype``, the axes float64)."""
    xs, ys = _grid_axes(bounds, nx, ny)
    pts = np.empty((ny, nx, 2), dtype=dtype)
    pts[..., 0] = xs[None, :]
    pts[..., 1] = ys[:, None]
    return xs, ys, pts


@dataclass(frozen=True, eq=False)
class GridSample:
    """The field on a regular grid; arrays are (ny, nx[, 2]) and indexed [iy, ix]."""

    xs: NDArray[np.floating]
    ys: NDArray[np.floating]
    velocity: NDArray[np.floating]
    speed: NDArray[np.floating]
    potential: NDArray[np.floating]
    inside: NDArray[np.bool_]
    """True inside an obstacle body (values there are not meaningful)."""


def sample_grid(
    field: CompiledField,
    bounds: Bounds,
    nx: int = 200,
    ny: int = 200,
    dtype: type[np.floating] = np.float32,
) -> GridSample:
    """Velocity, speed and Phi on an ``ny x nx`` grid over the bounds, in one pass.

    Same values as :func:`velocity`, :func:`potential` and :func:`inside_obstacles` on
    :func:`grid_points`, computed in one pass over the obstacles that shares the distances.
    Positions are taken from the bounds' centre, so a float32 grid far from the origin keeps
    float32's precision of the distances, not of the coordinates (at 1e8 a float32
    coordinate is 8 units coarse).

    Parameters
    ----------
    field
        The compiled field.
    bounds
        ``((xmin, ymin), (xmax, ymax))``, units.
    nx, ny
        Nodes per side.
    dtype
        float32 (the display's, the default) or float64.

    Returns
    -------
    GridSample
        ``xs`` (nx,) and ``ys`` (ny,) float64 axes; ``velocity`` (ny, nx, 2), ``speed``,
        ``potential`` and ``inside`` (ny, nx), indexed [iy, ix].
    """
    xs, ys = _grid_axes(bounds, nx, ny)
    (bx0, by0), (bx1, by1) = bounds
    ox, oy = 0.5 * (bx0 + bx1), 0.5 * (by0 + by1)
    dt = np.dtype(dtype)
    f = dt.type
    ct = np.result_type(dt, np.complex64)
    c = ct.type
    # Complex arithmetic: position z = x + i y (from the centre) and velocity w = v_x + i v_y.
    # Obstacle i adds (q_i + i k_t c_i) d / |d|^2 with d = z - o_i (eq. 2): three complex
    # passes.
    z = np.empty((ny, nx), dtype=ct)
    z.real = (xs - ox)[None, :]
    z.imag = (ys - oy)[:, None]
    w = np.full((ny, nx), c(complex(*field.uniform)), dtype=ct)
    phi = np.multiply(z.real, f(-field.uniform[0]))
    phi -= f(field.uniform[1]) * z.imag
    phi += f(-(field.uniform[0] * ox + field.uniform[1] * oy))  # the centre's -U.p
    inside = np.zeros((ny, nx), dtype=bool)
    d = np.empty_like(z)
    r = np.empty((ny, nx), dtype=dt)
    tmp = np.empty_like(r)
    core = f(field.core_radius)
    for i in range(field.n_obstacles):
        cx, cy = field.centres[i]
        np.subtract(z, c(complex(cx - ox, cy - oy)), out=d)
        np.abs(d, out=r)
        _mark_inside(inside, xs, ys, r, cx, cy, field.radii[i], bool(field.square[i]))
        if r.min() < core:
            np.maximum(r, core, out=r)
        np.log(r, out=tmp)
        tmp *= f(field.q[i])
        phi -= tmp  # - q ln r
        np.multiply(r, r, out=r)
        np.reciprocal(r, out=r)
        np.multiply(d, c(complex(field.q[i], field.k_t * field.circulation[i])), out=d)
        np.multiply(d, r, out=d)
        w += d
    if field.goal is not None:
        np.subtract(z, c(complex(field.goal[0] - ox, field.goal[1] - oy)), out=d)
        np.abs(d, out=r)
        r *= r  # r^2
        if field.goal_model == "harmonic":
            np.maximum(r, f(field.core_radius**2), out=r)
            np.log(r, out=tmp)
            tmp *= f(0.5 * field.k_g)
            phi += tmp
            h = np.reciprocal(r)
            h *= f(-field.k_g)
        else:
            # v = -k_g k g(s) e with g(s) = (1 - e^-s) / s, s = k r^2 (g(0) = 1: s is
            # floored at a tiny value, where expm1 is exact, instead of masked).
            s = r * f(field.k)
            np.maximum(s, f(1e-30), out=s)
            h = np.negative(s)
            np.expm1(h, out=h)
            h /= s
            h *= f(field.k_g * field.k)
            e = _ein_fast32(s) if dt == np.float32 else ein(s)
            e *= f(0.5 * field.k_g)
            phi += e
        d *= h
        w += d
    if field.human is not None:
        _grid_human(field.human, xs, ys, z, w, phi, d, r, field.core_radius, (ox, oy))
    return GridSample(
        xs=xs, ys=ys, velocity=w.view(dt).reshape(ny, nx, 2), speed=np.abs(w),
        potential=phi, inside=inside,
    )


def _grid_human(
    term: HumanTerm, xs: NDArray[np.floating], ys: NDArray[np.floating],
    z: NDArray[np.complexfloating], w: NDArray[np.complexfloating],
    phi: NDArray[np.floating], d: NDArray[np.complexfloating], r: NDArray[np.floating],
    core: float, origin: tuple[float, float] = (0.0, 0.0),
) -> None:
    """Add the human term to the display grid's w = v_x + i v_y and Phi in place (``d``
    and ``r`` are scratch; ``z`` is from ``origin``, the axes absolute): the attraction
    over the whole grid (zero inside D_a, no masks), the source only in the window of
    nodes round the disc r < D_r."""
    f = r.dtype.type
    c = z.dtype.type
    h = c(complex(term.position[0] - origin[0], term.position[1] - origin[1]))
    np.subtract(z, h, out=d)
    np.abs(d, out=r)
    r -= f(term.outer)
    np.maximum(r, f(0.0), out=r)  # rho
    s = np.multiply(r, r)
    s *= f(term.k)
    np.maximum(s, f(1e-30), out=s)
    e = _ein_fast32(s) if r.dtype == np.float32 else ein(s)
    e *= f(0.5 * term.gain)
    phi += e  # (k_h / 2) Ein(k_a rho^2)
    # w += -(f / r) d with f = k_h k_a rho g(s), g(s) = (1 - e^-s) / s = -expm1(-s) / s.
    np.negative(s, out=e)
    np.expm1(e, out=e)
    e /= s
    e *= r
    e *= f(term.gain * term.k)  # -f
    np.abs(d, out=r)
    np.maximum(r, f(core), out=r)
    e /= r
    d *= e
    w += d
    hx, hy = term.position
    i0, i1 = np.searchsorted(xs, [hx - term.inner, hx + term.inner])
    j0, j1 = np.searchsorted(ys, [hy - term.inner, hy + term.inner])
    if i0 >= i1 or j0 >= j1:
        return
    win = (slice(j0, j1), slice(i0, i1))
    rw = r[win]
    # w += q (1 / r - 1 / D_r)+ d / r and Phi -= q (ln t - t + 1), t = min(r, D_r) / D_r.
    t = np.minimum(rw, f(term.inner))
    t *= f(1.0 / term.inner)
    src = np.reciprocal(t)
    src -= f(1.0)
    src *= f(term.q / term.inner)
    src /= rw
    w[win] += (z[win] - h) * src
    lt = np.log(t)
    lt -= t
    lt += f(1.0)
    lt *= f(term.q)
    phi[win] -= lt


def _grid_axes(
    bounds: Bounds, nx: int, ny: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    # float64 whatever the points' dtype: far from the origin float32 axes round the grid's
    # spacing (64 instead of 62.5 at 1e8), and everything placed on the grid drifts by it
    (x0, y0), (x1, y1) = bounds
    return np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)


def _mark_inside(
    inside: NDArray[np.bool_], xs: NDArray[np.floating], ys: NDArray[np.floating],
    r: NDArray[np.floating], cx: float, cy: float, radius: float, square: bool,
) -> None:
    """Set ``inside`` (ny, nx) where a grid node lies in one body; only the window of
    nodes round the body is visited. ``r`` (ny, nx) holds the distances to its centre."""
    i0, i1 = np.searchsorted(xs, [cx - radius, cx + radius])
    j0, j1 = np.searchsorted(ys, [cy - radius, cy + radius])
    if i0 >= i1 or j0 >= j1:
        return
    f = xs.dtype.type
    if square:
        ax = np.abs(xs[i0:i1] - f(cx)) < f(radius)
        ay = np.abs(ys[j0:j1] - f(cy)) < f(radius)
        inside[j0:j1, i0:i1] |= ay[:, None] & ax[None, :]
    else:
        inside[j0:j1, i0:i1] |= r[j0:j1, i0:i1] < f(radius)
