"""Critical points: the paper's saddles, closed-form stagnation points, the goal's node."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from qhcore.critical import (
    EXCLUSION,
    KINDS,
    CriticalPoint,
    CriticalPoints,
    classify,
    classify_many,
    critical_points_to_json,
    find_critical_points,
    inspect_grid,
    rest_annuli,
)
from qhcore.field import (
    compile_field,
    grid_points,
    human_speed,
    human_speed_and_slope,
    jacobian,
    sample_grid,
    singular_points,
    velocity,
)
from qhcore.scene import parse_scene, resolve_scene

PAPER_BOUNDS = ((-1.5, -1.5), (1.5, 1.5))


def paper(k_t: float, c1: float = 1.0, c2: float = 1.0, radius: float = 0.02) -> Any:
    """The paper's eq. 3/4: obstacles (+-0.1, 0), q = 1, harmonic goal k_g = 1 at (0, 1)."""
    return compile_field(parse_scene({
        "name": "paper", "bounds": PAPER_BOUNDS, "field": {"k_t": k_t},
        "goal": {"position": [0, 1], "model": "harmonic", "k_g": 1.0},
        "obstacles": [{"position": [-0.1, 0], "q": 1.0, "circulation": c1, "radius": radius},
                      {"position": [0.1, 0], "q": 1.0, "circulation": c2, "radius": radius}],
    }))


def near(points: list[Any], xy: tuple[float, float], tol: float) -> list[Any]:
    return [cp for cp in points if np.hypot(*(cp.position - np.asarray(xy))) < tol]


def test_paper_kt0_saddle() -> None:
    cps = find_critical_points(paper(0.0), PAPER_BOUNDS)
    assert len(cps) == 1
    (cp,) = cps
    assert cp.kind == "saddle"
    assert abs(cp.position[0]) < 1e-12
    assert cp.position[1] == pytest.approx(1 - math.sqrt(1.01), abs=1e-9)
    assert cp.position[1] == pytest.approx(-0.004987562112, abs=1e-11)
    lo, hi = cp.eigenvalues.real
    assert lo < 0 < hi and lo == pytest.approx(-hi, rel=1e-9)  # harmonic: traceless J
    assert not cp.inside_obstacle


def test_paper_kt1_saddle_moves_off_axis() -> None:
    cps = find_critical_points(paper(1.0), PAPER_BOUNDS)
    (cp,) = near(cps, (0.0025, -0.0025), 1e-3)
    assert cp.kind == "saddle"
    # The paper: (0.00249, 0.00249) with the goal below; ours is mirrored in y.
    assert cp.position == pytest.approx([0.00249, -0.00249], abs=1e-5)
    assert cp.position == pytest.approx([0.00249068, -0.00249687], abs=1e-8)
    assert np.linalg.norm(velocity(paper(1.0), cp.position)) < 1e-9
    assert all(c.kind == "saddle" for c in cps)  # a harmonic field has saddles only


def test_clockwise_vortices_mirror_x() -> None:
    ccw = near(find_critical_points(paper(1.0), PAPER_BOUNDS), (0.0025, -0.0025), 1e-3)[0]
    cw = near(find_critical_points(paper(1.0, -1.0, -1.0), PAPER_BOUNDS), (-0.0025, -0.0025),
              1e-3)[0]
    assert cw.kind == "saddle"
    assert cw.position == pytest.approx([-ccw.position[0], ccw.position[1]], abs=1e-12)


def test_opposite_senses_keep_the_saddle_on_the_axis() -> None:
    cps = find_critical_points(paper(1.0, 1.0, -1.0), PAPER_BOUNDS)
    assert cps and all(abs(cp.position[0]) < 1e-10 for cp in cps)
    assert all(cp.kind == "saddle" for cp in cps)


def test_saddle_found_from_the_display_grid_too() -> None:
    f = paper(1.0)
    g = sample_grid(f, PAPER_BOUNDS, 200, 200)
    a = find_critical_points(f, PAPER_BOUNDS)
    b = find_critical_points(f, PAPER_BOUNDS, sample=g)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.position == pytest.approx(y.position, abs=1e-10)


def test_point_inside_a_body_is_flagged() -> None:
    f = paper(0.0, radius=0.095 + 0.01)  # bodies now cover (0, -0.005)
    (cp,) = find_critical_points(f, PAPER_BOUNDS)
    assert cp.inside_obstacle
    assert find_critical_points(f, PAPER_BOUNDS, include_inside=False) == []


@pytest.mark.parametrize(("q", "dist"), [(0.05, 0.1), (0.02, 0.3), (0.2, 0.05)])
@pytest.mark.parametrize("use_sample", [False, True])
def test_saddle_hugging_a_source_next_to_a_sink(q: float, dist: float, use_sample: bool) -> None:
    # Source q at 0, harmonic sink k_g = 1 at (dist, 0): on the far side of the source
    # q / s = 1 / (dist + s), so a saddle sits at s = q dist / (1 - q), far below the
    # seeding grid's spacing (0.005 for the first case), inside the source's body.
    bounds = ((-1.0, -1.0), (1.0, 1.0))
    f = compile_field(parse_scene({
        "name": "hug", "bounds": bounds,
        "goal": {"position": [dist, 0.0], "model": "harmonic", "k_g": 1.0},
        "obstacles": [{"position": [0.0, 0.0], "q": q, "radius": 0.02}],
    }))
    sample = sample_grid(f, bounds, 200, 200) if use_sample else None
    (cp,) = find_critical_points(f, bounds, sample=sample)
    np.testing.assert_allclose(cp.position, [-q * dist / (1 - q), 0.0], atol=1e-12)
    assert cp.kind == "saddle"
    assert cp.inside_obstacle == (q * dist / (1 - q) < 0.02)


def flow(obstacles: list[dict[str, Any]], u: float, angle: float = 0.0,
         bounds: tuple[tuple[float, float], tuple[float, float]] = ((-3, -2), (3, 2)),
         **goal: Any) -> Any:
    data: dict[str, Any] = {"name": "flow", "bounds": bounds, "obstacles": obstacles,
                            "field": {"uniform_speed": u, "uniform_angle_deg": angle}}
    if goal:
        data["goal"] = goal
    return compile_field(parse_scene(data))


@pytest.mark.parametrize(("q", "u"), [(0.25, 1.0), (0.5, 2.0), (1.0, 0.8)])
def test_rankine_half_body_stagnation_point(q: float, u: float) -> None:
    f = flow([{"position": [0, 0], "q": q, "circulation": 0, "radius": 0.01}], u)
    (cp,) = find_critical_points(f, ((-3, -2), (3, 2)))
    assert cp.kind == "saddle"
    assert cp.position == pytest.approx([-q / u, 0.0], abs=1e-10)
    # J = diag(-U^2/q, U^2/q) there: sign and factor of the source term.
    assert cp.eigenvalues.real == pytest.approx([-u * u / q, u * u / q], rel=1e-9)


def test_rankine_half_body_rotated_flow() -> None:
    a = math.radians(30.0)
    f = flow([{"position": [0.2, -0.1], "q": 0.5, "circulation": 0, "radius": 0.01}], 1.0, 30.0)
    (cp,) = find_critical_points(f, ((-3, -2), (3, 2)))
    assert cp.position == pytest.approx([0.2 - 0.5 * math.cos(a), -0.1 - 0.5 * math.sin(a)],
                                        abs=1e-10)


@pytest.mark.parametrize(("q", "u", "a"), [(0.5, 1.0, 0.5), (0.2, 1.5, 0.3)])
def test_rankine_oval_stagnation_points(q: float, u: float, a: float) -> None:
    # On the axis U + q/(x + a) - q/(x - a) = 0  =>  x = +-a sqrt(1 + 2 q / (U a)).
    f = flow([{"position": [-a, 0], "q": q, "circulation": 0, "radius": 0.01},
              {"position": [a, 0], "q": -q, "circulation": 0, "radius": 0.01}], u)
    cps = find_critical_points(f, ((-3, -2), (3, 2)))
    x = a * math.sqrt(1 + 2 * q / (u * a))
    assert [cp.kind for cp in cps] == ["saddle", "saddle"]
    xs = sorted(cp.position[0] for cp in cps)
    assert xs == pytest.approx([-x, x], abs=1e-10)
    assert all(abs(cp.position[1]) < 1e-12 for cp in cps)


@pytest.mark.parametrize(("k_g", "k"), [(1.0, 1.0), (2.0, 4.0), (0.5, 25.0)])
def test_quasi_harmonic_goal_is_a_stable_node(k_g: float, k: float) -> None:
    f = flow([], 0.0, bounds=((-2, -2), (2, 2)), position=[0.3, -0.4],
             model="quasi-harmonic", k_g=k_g, k=k)
    (cp,) = find_critical_points(f, ((-2, -2), (2, 2)))
    assert cp.kind == "stable node"
    assert cp.position == pytest.approx([0.3, -0.4], abs=1e-12)
    assert cp.eigenvalues.real == pytest.approx([-k_g * k, -k_g * k], rel=1e-9)
    assert np.all(cp.eigenvalues.imag == 0)
    assert cp.eigenvalues_json() == pytest.approx([-k_g * k, -k_g * k], rel=1e-9)


def test_far_obstacle_barely_moves_the_goal_node() -> None:
    f = flow([{"position": [1.8, 1.8], "q": 0.05, "circulation": 1, "radius": 0.02}], 0.0,
             bounds=((-2, -2), (2, 2)), position=[0, 0], k_g=1.0, k=4.0)
    nodes = [cp for cp in find_critical_points(f, ((-2, -2), (2, 2))) if "node" in cp.kind]
    assert len(nodes) == 1 and nodes[0].kind == "stable node"
    assert np.hypot(*nodes[0].position) < 0.01


def test_harmonic_goal_is_never_reported() -> None:
    f = flow([], 1.25, bounds=((-2, -2), (2, 2)), position=[0, 0], model="harmonic", k_g=1.0)
    cps = find_critical_points(f, ((-2, -2), (2, 2)))
    assert all(np.hypot(*cp.position) > 1e-3 for cp in cps)
    (cp,) = cps  # uniform flow + sink: one saddle downstream at x = k_g / U
    assert cp.kind == "saddle"
    assert cp.position == pytest.approx([1 / 1.25, 0.0], abs=1e-10)


@pytest.mark.parametrize(("jac", "kind"), [
    ([[1.0, 0.0], [0.0, -2.0]], "saddle"),
    ([[-1.0, 0.0], [0.0, -2.0]], "stable node"),
    ([[1.0, 0.3], [0.0, 2.0]], "unstable node"),
    ([[-1.0, 0.0], [0.0, -1.0]], "stable node"),
    ([[-0.2, -1.0], [1.0, -0.2]], "stable focus"),
    ([[0.2, 1.0], [-1.0, 0.2]], "unstable focus"),
    ([[0.0, -3.0], [3.0, 0.0]], "center"),
    ([[0.0, 1.0], [0.0, 0.0]], "degenerate"),
    ([[0.0, 0.0], [0.0, 0.0]], "degenerate"),
])
def test_classify(jac: list[list[float]], kind: str) -> None:
    k, eig = classify(jac)
    assert k == kind
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.linalg.eigvals(jac)),
                               atol=1e-12)
    kinds, eigs = classify_many(np.array([jac, jac]))
    assert kinds == [kind, kind] and eigs.shape == (2, 2)


def test_focus_eigenvalues_json_pairs() -> None:
    _, eig = classify([[-0.2, -1.0], [1.0, -0.2]])
    assert eig.tolist() == [complex(-0.2, 1.0), complex(-0.2, -1.0)]


def test_inspect_grid() -> None:
    f = paper(1.0)
    g = inspect_grid(f, (0.00249, -0.00249), 0.001, 21)
    assert g.velocity.shape == (21, 21, 2) and g.speed.shape == (21, 21)
    assert g.potential.shape == (21, 21) and g.velocity.dtype == np.float64
    assert g.xs[10] == pytest.approx(0.00249) and g.ys[0] == pytest.approx(-0.00349)
    iy, ix = np.unravel_index(np.argmin(g.speed), g.speed.shape)
    assert abs(g.xs[ix] - 0.00249068) <= 1e-4 and abs(g.ys[iy] + 0.00249687) <= 1e-4


def test_json_document_is_json_safe() -> None:
    doc = critical_points_to_json(find_critical_points(compile_field(parse_scene({
        "name": "j", "bounds": [[-2, -2], [2, 2]], "field": {"k_t": 0.5},
        "goal": {"position": [-1, 0.5]},
        "obstacles": [{"position": [0.5, 0], "q": 0.3, "radius": 0.01}]})), ((-2, -2), (2, 2))))
    text = json.dumps(doc, allow_nan=False)
    again = json.loads(text)
    assert again == doc
    # Every term is locally a gradient (curl-free), so J is symmetric: nodes, never foci.
    assert sorted(cp["kind"] for cp in doc["critical_points"]) == ["saddle", "stable node"]
    for cp in again["critical_points"]:
        assert set(cp) >= {"position", "kind", "eigenvalues"} and cp["kind"] in KINDS
        assert all(isinstance(e, float) for e in cp["eigenvalues"])


def test_complex_eigenvalues_in_json_are_re_im_pairs() -> None:
    kind, eig = classify([[-0.2, -1.0], [1.0, -0.2]])
    cp = CriticalPoint(position=np.zeros(2), kind=kind, eigenvalues=eig,
                       jacobian=np.zeros((2, 2)), residual=0.0)
    assert cp.to_dict()["eigenvalues"] == [[-0.2, 1.0], [-0.2, -1.0]]
    assert json.loads(json.dumps(cp.to_dict()))["kind"] == "stable focus"


# ----------------------------------------------------------------------------- properties

coord = st.floats(-1.2, 1.2, allow_nan=False)
obstacle = st.fixed_dictionaries({
    "position": st.tuples(coord, coord),
    "q": st.floats(-1, 1, allow_nan=False),
    "circulation": st.floats(-1, 1, allow_nan=False),
    "radius": st.floats(0, 0.05, allow_nan=False),
})


@settings(max_examples=30, deadline=None)
@given(obs=st.lists(obstacle, max_size=6), k_t=st.floats(-2, 2, allow_nan=False),
       u=st.floats(0, 1, allow_nan=False), angle=st.floats(0, 360, allow_nan=False),
       goal=st.sampled_from([None, "harmonic", "quasi-harmonic"]))
def test_every_reported_point_is_a_stagnation_point(
        obs: list[dict[str, Any]], k_t: float, u: float, angle: float, goal: str | None) -> None:
    bounds = ((-1.5, -1.5), (1.5, 1.5))
    data: dict[str, Any] = {"name": "h", "bounds": bounds, "obstacles": obs,
                            "field": {"k_t": k_t, "uniform_speed": u, "uniform_angle_deg": angle}}
    if goal:
        data["goal"] = {"position": [0.0, 1.4], "model": goal, "k": 3.0}
    try:
        f = compile_field(parse_scene(data))
    except ValueError:  # the goal fell inside a generated body
        return
    sing = singular_points(f)
    for cp in find_critical_points(f, bounds):
        assert cp.kind in KINDS
        x, y = cp.position
        assert -1.5 <= x <= 1.5 and -1.5 <= y <= 1.5
        if sing.size:
            d = np.hypot(*(sing - cp.position).T)
            assert d.min() > 1e-7 * 3
        else:
            d = np.array([np.inf])
        # |v| small compared with the terms that cancel there.
        terms = abs(u) + float(np.sum((np.abs(f.q) + np.abs(k_t * f.circulation)) /
                                      np.hypot(*(f.centres - cp.position).T)))
        if goal:
            terms += 1.0 + 1.0 / max(float(np.hypot(x, y - 1.4)), 1e-9)
        assert np.linalg.norm(velocity(f, cp.position)) <= 1e-8 * terms
        json.dumps(cp.to_dict(), allow_nan=False)


# ----------------------------------------------------------------------------- weak elements

WIDE = ((-3.0, -2.0), (3.0, 2.0))  # extent 6: q = 1e-5 stagnates 1.7e-6 x extent away


@pytest.mark.parametrize("q", np.logspace(-5, 0, 11).tolist())
@pytest.mark.parametrize("centre", [(0.0, 0.0), (1.1, -0.7)])
def test_rankine_stagnation_point_beside_a_weak_source(q: float, centre: tuple[float, float]
                                                       ) -> None:
    # Unit flow past a source q: the half body's stagnation point x = -q / U, however weak.
    f = flow([{"position": list(centre), "q": q, "circulation": 0, "radius": 0.0}], 1.0,
             bounds=WIDE)
    for sample in (None, sample_grid(f, WIDE, 200, 200)):
        (cp,) = find_critical_points(f, WIDE, sample=sample)
        assert cp.kind == "saddle"
        assert cp.position[0] - centre[0] == pytest.approx(-q, rel=1e-9)
        assert abs(cp.position[1] - centre[1]) <= 1e-9 * q
        assert cp.eigenvalues.real == pytest.approx([-1 / q, 1 / q], rel=1e-6)


@pytest.mark.parametrize(("q", "c", "angle"), [(2e-5, 3e-5, 30.0), (-4e-4, 1e-4, 200.0),
                                               (0.0, 7e-4, -75.0), (0.02, -0.01, 120.0)])
def test_weak_source_vortex_in_rotated_flow(q: float, c: float, angle: float) -> None:
    # w = conj(U) + (q - i c) / (z - o) = 0  =>  z = o - (q - i c) / conj(U).
    f = flow([{"position": [0.4, 0.3], "q": q, "circulation": c, "radius": 0.0}], 0.8, angle,
             bounds=WIDE, )
    f = f.with_(k_t=1.0)
    u = 0.8 * complex(math.cos(math.radians(angle)), math.sin(math.radians(angle)))
    z = complex(0.4, 0.3) - complex(q, -c) / u.conjugate()
    (cp,) = find_critical_points(f, WIDE)
    assert cp.kind == "saddle"
    d = complex(*cp.position) - complex(0.4, 0.3)
    assert abs(d - (z - complex(0.4, 0.3))) <= 1e-9 * abs(z - complex(0.4, 0.3))


@pytest.mark.parametrize(("fraction", "reported"), [(0.9, False), (1.1, True)])
def test_exclusion_radius_is_1e_6_extent(fraction: float, reported: bool) -> None:
    assert EXCLUSION == 1e-6 and "1e-6" in (find_critical_points.__doc__ or "")
    q = fraction * EXCLUSION * 6.0  # the stagnation point is q from the centre
    f = flow([{"position": [0.0, 0.0], "q": q, "circulation": 0, "radius": 0.0}], 1.0,
             bounds=WIDE)
    cps = find_critical_points(f, WIDE)
    assert len(cps) == int(reported)
    if reported:
        assert cps[0].position[0] == pytest.approx(-q, rel=1e-9)


def rational_zeros(f: Any, bounds: tuple[tuple[float, float], tuple[float, float]]
                   ) -> tuple[np.ndarray, bool]:
    """An independent reference for goal-less or harmonic-goal fields: conj(v) = w(z) =
    conj(U) + sum a_m / (z - z_m) is rational, so its zeros are the roots of the numerator
    P(z) = conj(U) prod (z - z_j) + sum_m a_m prod_{j != m} (z - z_j) (numpy.roots, then
    Newton on (z - z_n) w to polish). Returns the zeros in the bounds at least 1e-6 x
    extent from every pole, and whether the case is ambiguous (a zero within 0.5..2 x that
    radius or on the bounds' edge, or two zeros closer than 1e-3 x their pole distance)."""
    zm = f.centres[:, 0] + 1j * f.centres[:, 1]
    a = f.q - 1j * f.k_t * f.circulation
    if f.goal is not None:
        zm = np.append(zm, complex(*f.goal))
        a = np.append(a, -f.k_g)
    zm, which = np.unique(zm, return_inverse=True)  # coincident poles are one pole
    a = np.bincount(which.reshape(-1), a.real, zm.size) + 1j * np.bincount(
        which.reshape(-1), a.imag, zm.size)
    zm = zm[a != 0]
    a = a[a != 0]
    if zm.size == 0:  # a constant: no zeros (or zero everywhere: none isolated)
        return np.zeros(0, dtype=complex), False
    w0 = complex(f.uniform[0], -f.uniform[1])
    p = w0 * np.atleast_1d(np.poly(zm)).astype(complex)
    for m in range(zm.size):
        p = p + np.concatenate(([0.0], a[m] * np.atleast_1d(np.poly(np.delete(zm, m)))))
    roots = np.roots(p)
    roots = roots[np.abs(roots[:, None] - zm[None, :]).min(axis=1, initial=np.inf) > 0]
    rows = np.arange(roots.size)
    with np.errstate(all="ignore"):  # (a root on top of a pole: dropped below)
        for _ in range(8):
            d = roots[:, None] - zm[None, :]
            n = np.abs(d).argmin(axis=1)
            t = a[None, :] / d
            t[rows, n] = 0
            rest, rest1 = w0 + t.sum(axis=1), -(t / d).sum(axis=1)
            dn = d[rows, n]
            g, gp = a[n] + dn * rest, rest + dn * rest1
            roots = roots - np.where(gp != 0, g / np.where(gp != 0, gp, 1), 0)
    roots = roots[np.isfinite(roots)]
    (x0, y0), (x1, y1) = bounds
    ext = max(x1 - x0, y1 - y0)
    near = np.abs(roots[:, None] - zm[None, :]).min(axis=1) / ext
    inside = (roots.real >= x0) & (roots.real <= x1) & (roots.imag >= y0) & (roots.imag <= y1)
    edge = np.minimum.reduce([np.abs(roots.real - x0), np.abs(roots.real - x1),
                              np.abs(roots.imag - y0), np.abs(roots.imag - y1)]) < 1e-9
    ambiguous = bool(np.any((near > 0.5e-6) & (near < 2e-6)) or np.any(edge))
    ok = inside & (near >= 1e-6)
    r = roots[ok]
    if r.size > 1:
        sep = np.abs(r[:, None] - r[None, :]) + np.eye(r.size) * 1e9
        ambiguous |= bool(np.any(sep.min(axis=1) < 1e-3 * near[ok] * ext))
    return r, ambiguous


def test_rational_reference_is_right() -> None:
    # The reference itself, on the paper's k_t = 0 scene and on a Rankine oval.
    ref, amb = rational_zeros(paper(0.0), PAPER_BOUNDS)
    assert not amb and ref.tolist() == pytest.approx([complex(0, 1 - math.sqrt(1.01))])
    oval = flow([{"position": [-0.5, 0], "q": 0.5, "circulation": 0, "radius": 0.01},
                 {"position": [0.5, 0], "q": -0.5, "circulation": 0, "radius": 0.01}], 1.0)
    ref, _ = rational_zeros(oval, ((-3, -2), (3, 2)))
    assert sorted(ref.real) == pytest.approx([-0.5 * math.sqrt(3), 0.5 * math.sqrt(3)])


weak_magnitude = st.floats(-4.0, math.log10(3e-2)).map(lambda e: 10.0**e)
weak_obstacle = st.fixed_dictionaries({
    "position": st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)),
    "q": st.tuples(weak_magnitude, st.sampled_from([-1.0, 1.0])).map(lambda t: t[0] * t[1]),
    "circulation": st.one_of(st.just(0.0), st.tuples(weak_magnitude, st.sampled_from(
        [-1.0, 1.0])).map(lambda t: t[0] * t[1])),
    "radius": st.just(0.0),
})
strong_obstacle = st.fixed_dictionaries({
    "position": st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)),
    "q": st.floats(0.05, 1.0) | st.floats(-1.0, -0.05),
    "circulation": st.floats(-1.0, 1.0),
    "radius": st.just(0.0),
})


@settings(max_examples=60, deadline=None)
@given(obs=st.lists(weak_obstacle | weak_obstacle | strong_obstacle, min_size=1, max_size=6),
       u=st.just(0.0) | st.floats(1e-3, 1), angle=st.floats(0, 360),
       goal=st.none() | st.tuples(st.floats(-1.4, 1.4), st.floats(-1.4, 1.4)),
       k_g=st.floats(0.2, 1.5), use_sample=st.booleans())
def test_every_zero_beside_weak_elements_is_found(
        obs: list[dict[str, Any]], u: float, angle: float,
        goal: tuple[float, float] | None, k_g: float, use_sample: bool) -> None:
    bounds = ((-1.5, -1.5), (1.5, 1.5))
    data: dict[str, Any] = {"name": "weak", "bounds": bounds, "obstacles": obs,
                            "field": {"k_t": 1.0, "uniform_speed": u, "uniform_angle_deg": angle}}
    if goal is not None:
        data["goal"] = {"position": list(goal), "model": "harmonic", "k_g": k_g}
    f = compile_field(parse_scene(data))
    ref, ambiguous = rational_zeros(f, bounds)
    assume(not ambiguous)
    sample = sample_grid(f, bounds, 200, 200) if use_sample else None
    got = np.array([complex(*cp.position) for cp in find_critical_points(f, bounds,
                                                                         sample=sample)])
    assert got.size == ref.size
    if ref.size:
        dist = np.abs(got[:, None] - ref[None, :])
        poles = np.abs(ref[:, None] - singular_points(f) @ [1, 1j]).min(axis=1)
        # Each reference zero has its own reported point, to 1e-6 of its distance to a pole.
        assert np.all(dist.min(axis=0) <= 1e-6 * poles + 1e-12)
        assert sorted(dist.argmin(axis=0).tolist()) == list(range(ref.size))


@pytest.mark.parametrize("gap", [1.2e-38, 1e-300, 1e-17])
def test_opposite_poles_a_few_ulps_apart_cancel(gap: float) -> None:
    """Two opposite sources ``gap`` apart are a dipole far below the tolerance: with nothing
    else the field is zero to working precision and has no isolated zeros (the search had
    reported 2211 points for the hypothesis example of four such sources), and beside a
    Rankine half-body it changes nothing: its one saddle is where the source alone puts it."""
    pair = [{"position": [0, 0], "q": s * q, "circulation": 0, "radius": 0.0}
            for q in (0.05, 1.0) for s in (1, -1)]
    pair[1]["position"] = pair[3]["position"] = [0, gap]
    bounds = ((-1.5, -1.5), (1.5, 1.5))
    assert find_critical_points(flow(pair, 0.0, bounds=bounds), bounds) == []
    source = {"position": [1.0, 0.0], "q": 0.25, "circulation": 0, "radius": 0.0}
    (cp,) = find_critical_points(flow([*pair, source], 1.0, bounds=bounds), bounds)
    assert cp.kind == "saddle"
    assert cp.position == pytest.approx([0.75, 0.0], abs=1e-10)


@pytest.mark.parametrize("gap", [1e-5, 1e-4, 3e-3])
def test_two_close_poles_that_balance_each_other_have_their_zero(gap: float) -> None:
    """Opposite vortices ``gap`` apart at k_t = 1.375: a_1 / (z - z_1) + a_2 / (z - z_2)
    vanishes near z_1 + a_1 (z_2 - z_1) / (a_1 + a_2), 2.75 gaps from the pair, out of sight
    of the grid and beyond the reach of either centre's expansion; the search had missed it
    (the trace's property test kept centres 0.05 apart for that). Checked against the
    rational reference, all zeros."""
    obs = [{"position": [0.1, -0.2], "q": 0.16, "circulation": 1.0, "radius": 0.0},
           {"position": [0.1 + gap, -0.2], "q": 0.29, "circulation": -1.0, "radius": 0.0}]
    bounds = ((-1.5, -1.5), (1.5, 1.5))
    data: dict[str, Any] = {"name": "pair", "bounds": bounds, "obstacles": obs,
                            "field": {"k_t": 1.375, "uniform_speed": 0.3,
                                      "uniform_angle_deg": 20.0}}
    f = compile_field(parse_scene(data))
    ref, ambiguous = rational_zeros(f, bounds)
    assert not ambiguous and ref.size == 2
    assert np.abs(ref - (0.1 - 0.2j)).min() == pytest.approx(
        abs((0.16 - 1.375j) / 0.45) * gap, rel=0.05)  # the pair's own zero
    got = np.array([complex(*cp.position) for cp in find_critical_points(f, bounds)])
    assert got.size == 2
    dist = np.abs(got[:, None] - ref[None, :])
    assert np.all(dist.min(axis=0) <= 1e-6 * gap)


def test_poles_farther_apart_than_a_few_ulps_stay_apart() -> None:
    """The merge is for rounding only: opposite sources 1e-9 apart (a dipole of moment 1e-9)
    in a flow of 1e-4 have the stagnation points of a doublet, at x = +-sqrt(1e-9 / 1e-4)."""
    d = 1e-9
    pair = [{"position": [0, 0], "q": 1.0, "circulation": 0, "radius": 0.0},
            {"position": [d, 0], "q": -1.0, "circulation": 0, "radius": 0.0}]
    bounds = ((-0.05, -0.05), (0.05, 0.05))
    got = find_critical_points(flow(pair, 1e-4, bounds=bounds), bounds)
    xs = sorted(cp.position[0] for cp in got)
    assert len(xs) == 2
    assert xs == pytest.approx([d / 2 - math.sqrt(d / 1e-4 + d * d / 4),
                                d / 2 + math.sqrt(d / 1e-4 + d * d / 4)], rel=1e-6)


# ----------------------------------------------------------------------------- double zeros

S_FOLD = brentq(lambda s: math.exp(s) - 1 - 2 * s, 0.5, 3.0)
"""The maximum of the quasi-harmonic pull k_g (1 - e^-s) / r (s = k r^2): e^s = 1 + 2 s."""


def fold(eps: float, k: float = 1.5, k_g: float = 0.8, angle: float = 30.0
         ) -> tuple[Any, float, float]:
    """Uniform flow U (1 + eps) against a quasi-harmonic goal at the origin: along the flow
    U = k_g (1 - e^-kr^2) / r has two roots (a stable node, then a saddle) while U is below
    the pull's maximum U* (eps < 0), a double root at eps = 0 and none beyond."""
    x = math.sqrt(S_FOLD / k)
    u_star = k_g * -math.expm1(-S_FOLD) / x
    f = flow([], u_star * (1 + eps), angle, bounds=((-2, -2), (2, 2)), position=[0, 0],
             model="quasi-harmonic", k_g=k_g, k=k)
    return f, x, u_star * (1 + eps)


@pytest.mark.parametrize("angle", [0.0, 30.0])
def test_saddle_node_merge_is_one_degenerate_point(angle: float) -> None:
    f, x, _ = fold(0.0, angle=angle)
    (cp,) = find_critical_points(f, ((-2, -2), (2, 2)))
    assert cp.kind == "degenerate"
    a = math.radians(angle)
    assert cp.position == pytest.approx([x * math.cos(a), x * math.sin(a)], abs=1e-6 * x)
    # One eigenvalue ~0 (the merge), the other the goal's tangential -k_g h(r) = -U / r.
    lo, hi = sorted(cp.eigenvalues.real, key=abs)
    assert abs(lo) < 1e-5 and hi == pytest.approx(-(-0.8 * math.expm1(-S_FOLD) / x) / x,
                                                  rel=1e-5)


@pytest.mark.parametrize("eps", [-1e-2, -1e-4, -1e-6])
def test_just_before_the_merge_a_node_and_a_saddle(eps: float) -> None:
    f, x, u = fold(eps, angle=0.0)
    g = lambda r: 0.8 * -math.expm1(-1.5 * r * r) / r - u  # noqa: E731
    node, saddle = brentq(g, 1e-6, x, xtol=1e-15), brentq(g, x, 10.0, xtol=1e-15)
    cps = find_critical_points(f, ((-2, -2), (2, 2)))
    assert [cp.kind for cp in sorted(cps, key=lambda c: c.position[0])] == ["stable node",
                                                                           "saddle"]
    xs = sorted(cp.position[0] for cp in cps)
    assert xs == pytest.approx([node, saddle], abs=1e-9)
    assert all(abs(cp.position[1]) < 1e-12 for cp in cps)


@pytest.mark.parametrize("eps", [1e-2, 1e-4, 1e-6])
def test_just_after_the_merge_nothing(eps: float) -> None:
    f, _, _ = fold(eps)
    assert find_critical_points(f, ((-2, -2), (2, 2))) == []


def two_sources(eps: float) -> tuple[Any, float]:
    """Unit flow along x past sources q at (0, +-h): w = 1 + 2 q z / (z^2 + h^2) has the
    zeros z = -q +- sqrt(q^2 - h^2): two saddles on the axis for q > h, one double zero
    (w = w' = 0, J = 0) at (-h, 0) for q = h, two saddles off the axis for q < h."""
    h = 0.5
    q = h * (1 + eps)
    return flow([{"position": [0, h], "q": q, "circulation": 0, "radius": 0.0},
                 {"position": [0, -h], "q": q, "circulation": 0, "radius": 0.0}], 1.0), q


def test_two_saddles_merging_are_one_degenerate_point() -> None:
    f, _ = two_sources(0.0)
    cps = find_critical_points(f, ((-3, -2), (3, 2)))
    assert [cp.kind for cp in cps] == ["degenerate"]
    assert cps[0].position == pytest.approx([-0.5, 0.0], abs=1e-6)
    assert np.abs(cps[0].jacobian).max() < 1e-5  # J = 0 there (|J| = 4 beside it)


@pytest.mark.parametrize("eps", [1e-2, 1e-4, -1e-4, -1e-2])
def test_two_saddles_just_before_and_after_the_merge(eps: float) -> None:
    f, q = two_sources(eps)
    root = complex(q * q - 0.25) ** 0.5
    expected = sorted([-q - root, -q + root], key=lambda z: (z.imag, z.real))
    cps = find_critical_points(f, ((-3, -2), (3, 2)))
    assert [cp.kind for cp in cps] == ["saddle", "saddle"]
    for cp, z in zip(cps, expected, strict=True):
        assert complex(*cp.position) == pytest.approx(z, abs=1e-10)


def test_classify_many_takes_known_degenerate_points() -> None:
    jac = np.array([[[1.0, 0.0], [0.0, -1.0]], [[1e-9, 0.0], [0.0, -1e-9]]])
    assert classify_many(jac)[0] == ["saddle", "saddle"]  # det / |J|^2 = 1/2 for both
    assert classify_many(jac, degenerate=[False, True])[0] == ["saddle", "degenerate"]


# ----------------------------------------------------------------------------- the human

HUMAN_BAND = (6.25, 8.75)  # D_r, D_a for follow 10, safety 5


def human_flow(u: float, angle: float = 0.0, obstacles: list[dict[str, Any]] | None = None
               ) -> tuple[Any, Any]:
    scene = parse_scene({
        "name": "hf", "bounds": [[-40, -30], [40, 30]], "obstacles": obstacles or [],
        "field": {"uniform_speed": u, "uniform_angle_deg": angle},
        "goal": {"position": [30, 20]},  # the human's destination: not in the field
        "human": {"position": [0.0, 0.0], "follow_distance": 10.0, "safety_distance": 5.0,
                  "attraction_gain": 60.0, "attraction_k": 0.02, "repulsion": 10.0}})
    return scene, compile_field(scene)


def test_the_human_alone_rests_on_a_band_not_on_points() -> None:
    scene = resolve_scene("human_walks_back")
    f = compile_field(scene)
    cps = find_critical_points(f, scene.bounds, sample=sample_grid(f, scene.bounds))
    assert cps == [] and isinstance(cps, CriticalPoints)
    doc = critical_points_to_json(cps)
    assert doc == {"critical_points": [], "rest_annuli": [
        {"center": [-12.0, 0.0], "inner_radius": 6.25, "outer_radius": 8.75}]}
    assert json.loads(json.dumps(doc)) == doc
    # v = 0 on the whole closed band, and only there.
    r = np.array([6.0, 6.25, 7.5, 8.75, 9.0])
    v = velocity(f, np.column_stack((r - 12.0, np.zeros_like(r))))
    assert np.all(v[1:4] == 0.0) and np.all(np.abs(v[[0, 4]]).max(axis=1) > 0)
    assert rest_annuli(f, ((100, 100), (110, 110))) == []  # out of sight
    # Any other term breaks the continuum into isolated points; no annulus then.
    _, g = human_flow(1e-3)
    assert rest_annuli(g, ((-40, -30), (40, 30))) == []
    assert "rest_annuli" not in critical_points_to_json(find_critical_points(
        g, ((-40, -30), (40, 30))))


@pytest.mark.parametrize("angle", [0.0, 33.0])
@pytest.mark.parametrize("u", [1e-7, 1e-4, 0.5, 2.0, 5.0, 6.0])
def test_human_in_uniform_flow(u: float, angle: float) -> None:
    # Upstream the source balances the flow, q_h (1/r - 1/D_r) = U (a saddle); downstream
    # the attraction does, f(r) = U: a stable node, and beyond the pull's maximum a saddle.
    scene, f = human_flow(u, angle)
    d_r, d_a = HUMAN_BAND
    e = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    rr = np.linspace(d_a + 1e-12, 60.0, 6001)
    g = human_speed(rr, d_r, d_a, 60.0, 0.02, 10.0) - u
    down = [brentq(lambda r: float(human_speed(r, d_r, d_a, 60.0, 0.02, 10.0)) - u,
                   rr[i], rr[i + 1], xtol=1e-15) for i in np.nonzero(np.diff(np.sign(g)))[0]]
    expected = [-1.0 / (u / 10.0 + 1.0 / d_r)] + [r for r in down if r * max(abs(e[0]) / 40,
                                                                             abs(e[1]) / 30) <= 1]
    cps = find_critical_points(f, scene.bounds)
    assert len(cps) == len(expected)
    along = sorted(cps, key=lambda cp: float(cp.position @ e))
    for cp, r in zip(along, expected, strict=True):
        assert cp.position == pytest.approx(r * e, abs=1e-9 * max(1.0, abs(r)))
        fr, df = human_speed_and_slope(f.human, np.array([abs(r)]))
        # J = diag(-f', -f / r) in the (radial, tangential) frame.
        lam = sorted([-df[0], -fr[0] / abs(r)])
        assert sorted(cp.eigenvalues.real) == pytest.approx(lam, rel=1e-6, abs=1e-12)
        if u >= 1e-4:
            assert cp.kind == ("saddle" if lam[0] < 0 < lam[1] else "stable node")


# Strengths zero or not tiny: a term of 1e-200 would leave the human's band "at rest" for
# the dense search's absolute threshold.
not_tiny = st.just(0.0) | st.floats(1e-3, 3) | st.floats(-3, -1e-3)
human_obstacle = st.fixed_dictionaries({
    "position": st.tuples(st.floats(-35, 35), st.floats(-25, 25)),
    "q": not_tiny,
    "circulation": not_tiny,
    "radius": st.just(0.0),
})


@settings(max_examples=25, deadline=None)
@given(obs=st.lists(human_obstacle, max_size=5), u=st.just(0.0) | st.floats(1e-3, 3),
       angle=st.floats(0, 360),
       k_t=st.just(0.0) | st.floats(0.05, 1) | st.floats(-1, -0.05),
       h=st.tuples(st.floats(-30, 30), st.floats(-20, 20)),
       safety=st.floats(1, 8), width=st.floats(0.5, 8))
def test_human_scenes_every_point_is_a_zero_and_dense_newton_finds_no_other(
        obs: list[dict[str, Any]], u: float, angle: float, k_t: float,
        h: tuple[float, float], safety: float, width: float) -> None:
    bounds = ((-40.0, -30.0), (40.0, 30.0))
    # (A source exactly on the human is radially symmetric with it: a circle of rest points.)
    assume(all(math.dist(o["position"], h) > 1e-3 for o in obs))
    f = compile_field(parse_scene({
        "name": "hp", "bounds": [list(bounds[0]), list(bounds[1])], "obstacles": obs,
        "field": {"k_t": k_t, "uniform_speed": u, "uniform_angle_deg": angle},
        "human": {"position": list(h), "follow_distance": safety + width,
                  "safety_distance": safety, "attraction_gain": 20.0, "attraction_k": 0.05,
                  "repulsion": 5.0}}))
    cps = find_critical_points(f, bounds)
    if rest_annuli(f, bounds):  # the human alone: v = 0 on its band, no isolated points
        assert cps == []
        return
    sing = singular_points(f)
    for cp in cps:
        assert cp.kind in KINDS
        # |v| small against the human's pull scale (k_h sqrt(k_a) ~ 4.5) and the terms.
        terms = u + 20.0 * math.sqrt(0.05) + float(np.sum((np.abs(f.q) + np.abs(
            k_t * f.circulation)) / np.hypot(*(f.centres - cp.position).T)))
        assert np.linalg.norm(velocity(f, cp.position)) <= 1e-8 * terms
        assert np.hypot(*(sing - cp.position).T).min() > 1e-6 * 80
    # An independent search: undamped Newton with the analytic Jacobian from a dense grid.
    _, _, p = grid_points(bounds, 121, 91, np.float64)
    p = p.reshape(-1, 2)
    for _ in range(60):
        j = jacobian(f, p)
        det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
        det = np.where(np.abs(det) > 1e-300, det, np.inf)
        v = velocity(f, p)
        step = np.stack((j[:, 1, 1] * v[:, 0] - j[:, 0, 1] * v[:, 1],
                         j[:, 0, 0] * v[:, 1] - j[:, 1, 0] * v[:, 0]), axis=-1) / det[:, None]
        size = np.hypot(*step.T)
        p = p - step * np.minimum(1.0, 2.0 / np.maximum(size, 1e-300))[:, None]
    v = np.hypot(*velocity(f, p).T)
    inb = np.all((p >= bounds[0]) & (p <= bounds[1]), axis=1)
    far = np.hypot(*(p[:, None] - sing[None]).transpose(2, 0, 1)).min(axis=1) > 0.5
    zeros = p[inb & far & (v < 1e-11)]
    got = np.array([cp.position for cp in cps]).reshape(-1, 2)
    for z in zeros:
        assert got.size and np.hypot(*(got - z).T).min() < 1e-6, z
