"""Critical points: the paper's saddles, closed-form stagnation points, the goal's node."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qhcore.critical import (
    KINDS,
    CriticalPoint,
    classify,
    classify_many,
    critical_points_to_json,
    find_critical_points,
    inspect_grid,
)
from qhcore.field import compile_field, sample_grid, singular_points, velocity
from qhcore.scene import parse_scene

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
