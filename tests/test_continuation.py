"""qhcore.continuation: critical points followed in a parameter, against closed forms and
independent solves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import fsolve

from qhcore.continuation import (
    END_REASONS,
    ParameterFamily,
    Trace,
    trace_critical_points,
    trace_to_json,
)
from qhcore.critical import find_critical_points
from qhcore.field import compile_field, jacobian, velocity
from qhcore.scene import SceneError, parse_scene, resolve_scene


def fig3_roots(k_t: float) -> np.ndarray:
    """Every zero of the Fig. 3 field in closed form: q = c = 1 at (+-0.1, 0), a harmonic
    goal k_g = 1 at (0, 1). conj(v) = w(z) = a / (z + 0.1) + a / (z - 0.1) - 1 / (z - i)
    with a = 1 - i k_t, whose numerator is (2a - 1) z^2 - 2 a i z + 0.01."""
    a = 1 - 1j * k_t
    A, B, C = 2 * a - 1, -2j * a, 0.01
    disc = np.sqrt(B * B - 4 * A * C)
    return np.array([(-B + disc) / (2 * A), (-B - disc) / (2 * A)])


def assert_zeros(trace: Trace, scene_name: str, rel: float = 1e-8) -> None:
    """Every point of every branch is a zero of the field at its value."""
    fam = ParameterFamily(resolve_scene(scene_name), trace.parameter)
    for b in trace.branches:
        for t, p in zip(b.values, b.positions, strict=True):
            f = fam.field(float(t))
            v = velocity(f, p)
            scale = np.abs(jacobian(f, p)).max() * resolve_scene(scene_name).extent
            assert np.hypot(*v) <= rel * max(scale, 1.0), (b.kind, t, p, v)


def test_fig3_saddle_path_matches_the_quadratic_formula_everywhere() -> None:
    scene = resolve_scene("fig3_two_obstacles_kt1")
    tr = trace_critical_points(scene, "field.k_t", (0.0, 1.0), steps=40)
    near = [b for b in tr.branches if abs(b.positions[0, 1]) < 0.1]
    assert len(near) == 1
    saddle = near[0]
    assert saddle.kind == "saddle" and saddle.starts == "range" and saddle.ends == "range"
    # The paper's two numbers: k_t = 0 on the axis, k_t = 1 off it.
    assert saddle.positions[0] == pytest.approx([0.0, 1 - math.sqrt(1.01)], abs=1e-12)
    assert saddle.values[-1] == 1.0
    assert saddle.positions[-1] == pytest.approx([0.00249068, -0.00249687], abs=1e-8)
    for b in tr.branches:
        for t, (x, y) in zip(b.values, b.positions, strict=True):
            roots = fig3_roots(float(t))
            assert np.abs(roots - complex(x, y)).min() < 1e-10, (t, x, y)
    # The far root enters through the top of the bounds (y = 1.4) where |root| says so.
    (far,) = [b for b in tr.branches if b is not saddle]
    assert far.starts == "bounds" and far.positions[0, 1] == pytest.approx(1.4, abs=1e-6)
    assert tr.events == ()


def test_fig4_node_meets_the_saddle_at_an_independently_solved_k_t() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    tr = trace_critical_points(scene, "field.k_t", (0.0, 2.0), steps=200)
    (ev,) = tr.events
    assert ev.kind == "saddle-node" and ev.change == "vanish"
    kinds = sorted(tr.branches[i].kind for i in ev.branches)
    assert kinds == ["saddle", "stable node"]
    assert all(tr.branches[i].ends == "event" for i in ev.branches)

    # Independent: scipy's fsolve on v = 0, det J = 0 with J by central differences of
    # the velocity (not qhcore's analytic Jacobian), from a point 0.02 off.
    def g(x: np.ndarray) -> list[float]:
        f = compile_field(scene, k_t=float(x[2]))
        p, h = np.array([x[0], x[1]]), 1e-6
        ex, ey = np.array([h, 0.0]), np.array([0.0, h])
        jx = (velocity(f, p + ex) - velocity(f, p - ex)) / (2 * h)
        jy = (velocity(f, p + ey) - velocity(f, p - ey)) / (2 * h)
        v = velocity(f, p)
        return [float(v[0]), float(v[1]), float(jx[0] * jy[1] - jy[0] * jx[1])]

    x = fsolve(g, [ev.position[0] + 0.02, ev.position[1] - 0.02, ev.value - 0.02],
               xtol=1e-13)
    assert max(abs(r) for r in g(x)) < 1e-9
    assert ev.value == pytest.approx(float(x[2]), abs=1e-8)
    assert ev.value == pytest.approx(0.62748, abs=1e-5)  # "near k_t = 0.63" (DESIGN.md)
    assert ev.position == pytest.approx(x[:2], abs=1e-6)
    # Beyond it the scene has no stable point: the search agrees.
    after = find_critical_points(compile_field(scene, k_t=ev.value + 1e-6), scene.bounds)
    before = find_critical_points(compile_field(scene, k_t=ev.value - 1e-6), scene.bounds)
    assert [c.kind for c in after] == ["saddle"]
    assert sorted(c.kind for c in before) == ["saddle", "saddle", "stable node"]
    # The branches' last points close in on the event (z - z* ~ sqrt(t* - t)).
    for i in ev.branches:
        b = tr.branches[i]
        assert ev.value - b.values[-1] < 1e-6
        assert math.dist(b.positions[-1], ev.position) < 2e-3


def test_backwards_the_pair_is_born_at_the_same_event() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    fwd = trace_critical_points(scene, "field.k_t", (0.0, 2.0), steps=100)
    back = trace_critical_points(scene, "field.k_t", (2.0, 0.0), steps=100, search_every=7)
    (e1,), (e2,) = fwd.events, back.events
    assert e2.value == pytest.approx(e1.value, abs=1e-9)
    assert e2.change == "vanish"  # as k_t increases, whichever way it was traced
    born = [back.branches[i] for i in e2.branches]
    assert sorted(b.kind for b in born) == ["saddle", "stable node"]
    assert all(b.starts == "event" and b.ends == "range" and b.values[-1] == 0.0 for b in born)
    # Followed back from where a search found them, to the fold.
    assert all(b.values[0] - e2.value < 1e-6 for b in born)


def test_branches_are_continuous_no_jump_beyond_the_step() -> None:
    """|dz| between consecutive points is what the implicit function theorem allows:
    dz/dt = -J^{-1} dv/dt at either end (dv/dt by central differences in t)."""
    scene = resolve_scene("fig4_holonomic_go_round")
    tr = trace_critical_points(scene, "field.k_t", (0.0, 2.0), steps=50)
    fam = ParameterFamily(scene, "field.k_t")

    def speed(t: float, p: np.ndarray) -> float:
        h = 1e-6
        vt = (velocity(fam.field(t + h), p) - velocity(fam.field(t - h), p)) / (2 * h)
        return float(np.hypot(*np.linalg.solve(jacobian(fam.field(t), p), vt)))

    checked = 0
    for b in tr.branches:
        # (a branch that ends at a fold ends on the fold's point, where dz/dt is infinite)
        last = len(b.values) - 1 - (b.ends == "event")
        for k in range(b.starts == "event", last):
            t0, t1 = float(b.values[k]), float(b.values[k + 1])
            jump = math.dist(b.positions[k], b.positions[k + 1])
            bound = max(speed(t0, b.positions[k]), speed(t1, b.positions[k + 1]))
            assert jump <= 1.5 * bound * abs(t1 - t0) + 1e-12, (b.kind, t0, t1, jump, bound)
            checked += 1
    assert checked > 60
    assert_zeros(tr, "fig4_holonomic_go_round")


def test_rankine_point_follows_minus_q_over_u_and_leaves_the_bounds() -> None:
    scene = resolve_scene("rankine_half_body")  # U = 1, q = 0.25, bounds x >= -1
    tr = trace_critical_points(scene, "field.uniform_speed", (1.0, 0.05), steps=40)
    (b,) = tr.branches
    assert b.ends == "bounds" and tr.events == ()
    assert b.positions[:, 0] == pytest.approx(-0.25 / b.values, rel=1e-9)
    assert b.positions[:, 1] == pytest.approx(0.0, abs=1e-12)
    # The crossing is bisected: x = -q / U = -1 at U = 0.25.
    assert b.values[-1] == pytest.approx(0.25, abs=1e-8)
    assert b.positions[-1, 0] == pytest.approx(-1.0, abs=1e-7)


def test_a_weakening_source_takes_its_point_into_its_centre() -> None:
    scene = resolve_scene("rankine_half_body")
    tr = trace_critical_points(scene, "obstacles.0.q", (1.0, 0.0), steps=50)
    (b,) = tr.branches
    assert b.ends == "singular"
    assert b.positions[:, 0] == pytest.approx(-b.values, rel=1e-9)  # x = -q / U, U = 1
    # It ends where the search stops reporting: 1e-6 x extent (3) from the centre.
    assert abs(b.positions[-1, 0]) == pytest.approx(3e-6, rel=1e-3)


def test_cylinder_saddles_meet_in_a_monkey_saddle_and_leave_along_the_axis() -> None:
    """Two stagnation points on a spinning cylinder meet at k_t c = 2 U R (k_t = 2 here,
    to the doublet's approximation) where J = 0, and leave along the axis: one into the
    flow, one into the cylinder."""
    scene = resolve_scene("cylinder_circulation")
    tr = trace_critical_points(scene, "field.k_t", (0.0, 3.0), steps=60)
    (ev,) = tr.events
    assert ev.kind == "saddle-saddle" and ev.change == "cross"
    assert ev.value == pytest.approx(2.0, abs=5e-3)
    assert ev.position == pytest.approx([0.0, 0.5], abs=2e-3)
    f = compile_field(scene, k_t=ev.value)
    assert np.abs(jacobian(f, ev.position)).max() < 1e-6 * np.abs(
        jacobian(f, ev.position + np.array([0.0, 0.05]))).max()
    ins = [tr.branches[i] for i in ev.branches if tr.branches[i].starts == "event"]
    outs = [tr.branches[i] for i in ev.branches if tr.branches[i].ends == "event"]
    assert len(ins) == 2 and len(outs) == 2
    assert sorted(b.ends for b in ins) == ["bounds", "range"]
    for b in outs:  # on the circle r = R while they slide up it
        assert np.hypot(*b.positions.T) == pytest.approx(0.5, abs=2e-3)


def test_ten_obstacles_every_step_agrees_with_a_fresh_search() -> None:
    rng = np.random.default_rng(3)
    obstacles = [{"position": [float(x), float(y)], "q": 0.12, "circulation": float(c),
                  "radius": 0.03}
                 for x, y, c in zip(rng.uniform(-1, 1, 10), rng.uniform(-1, 0.6, 10),
                                    rng.choice([-1.0, 1.0], 10), strict=True)]
    scene = parse_scene({"name": "ten", "bounds": [[-1.5, -1.5], [1.5, 1.5]],
                         "goal": {"position": [0, 1.2], "k": 4.0}, "obstacles": obstacles})
    tr = trace_critical_points(scene, "field.k_t", (0.0, 2.0), steps=20)
    for t in np.linspace(0.0, 2.0, 21)[::4]:
        found = [c for c in find_critical_points(compile_field(scene, k_t=float(t)),
                                                 scene.bounds) if c.kind != "degenerate"]
        alive = [p for _, p in tr.at(float(t))]
        assert len(alive) == len(found), t
        for c in found:
            assert min(math.dist(c.position, p) for p in alive) < 1e-7


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 0.5), st.floats(0.02, 0.3),
                          st.sampled_from([-1.0, 1.0])), min_size=1, max_size=4),
       st.floats(2.0, 8.0))
def test_property_branches_are_the_searches_at_every_searched_value(
        obs: list[tuple[float, float, float, float]], k: float) -> None:
    scene = parse_scene({
        "name": "random", "bounds": [[-2, -2], [2, 2]],
        "goal": {"position": [0, 1.5], "k": k},
        "obstacles": [{"position": [x, y], "q": q, "circulation": c, "radius": 0.0}
                      for x, y, q, c in obs]})
    tr = trace_critical_points(scene, "field.k_t", (0.0, 1.5), steps=12)
    for b in tr.branches:
        assert b.starts in END_REASONS and b.ends in END_REASONS
        assert np.all(np.diff(b.values) > 0)
    for t in np.linspace(0.0, 1.5, 13):
        found = find_critical_points(compile_field(scene, k_t=float(t)), scene.bounds)
        if any(c.kind == "degenerate" for c in found):
            continue
        alive = [p for _, p in tr.at(float(t))]
        assert len(alive) == len(found), t
        for c in found:
            assert min(math.dist(c.position, p) for p in alive) < 1e-6


def test_search_every_changes_the_cost_not_the_answer() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    a = trace_critical_points(scene, "field.k_t", (0.0, 2.0), steps=100)
    b = trace_critical_points(scene, "field.k_t", (0.0, 2.0), steps=100, search_every=10)
    assert b.searches == 11 and a.searches == 101
    assert [e.value for e in a.events] == pytest.approx([e.value for e in b.events], abs=1e-10)
    assert [(x.kind, x.starts, x.ends) for x in a.branches] == [
        (x.kind, x.starts, x.ends) for x in b.branches]


def test_other_keys_by_dotted_path() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    fam = ParameterFamily(scene, "obstacles.1.position.0")
    assert fam.base_value == 0.1
    assert fam.field(0.3).centres[1].tolist() == [0.3, 0.0]
    assert ParameterFamily(scene, "goal.k").field(2.0).k == 2.0
    tr = trace_critical_points(scene, "obstacles.0.q", (0.2, 2.0), steps=60)
    (ev,) = tr.events
    assert ev.kind == "saddle-node" and ev.change == "vanish"
    # A scene's own value of the key is on the branches: the search at it agrees.
    found = find_critical_points(compile_field(scene), scene.bounds)
    alive = [p for _, p in tr.at(0.2)]
    assert sorted(map(tuple, np.round(alive, 8))) == sorted(
        tuple(np.round(c.position, 8)) for c in found)


@pytest.mark.parametrize(("path", "says"), [
    ("field.nope", "no key 'nope'"),
    ("robot.max_speed", "not a key of the field"),
    ("obstacles.5.q", "not an index below 2"),
    ("obstacles.0.radius", "does not change the field"),
    ("obstacles.0.shape", "not a number"),
    ("obstacles.0.q.x", "goes below a number"),
    ("goal.model", "not a number"),
    ("", "expected a dotted key"),
])
def test_bad_parameter_paths_are_one_line_errors(path: str, says: str) -> None:
    with pytest.raises(SceneError, match=says) as err:
        ParameterFamily(resolve_scene("fig4_holonomic_go_round"), path)
    assert "\n" not in str(err.value)


def test_a_range_end_the_scene_refuses_names_the_key() -> None:
    with pytest.raises(SceneError, match=r"goal\.k.*greater than 0"):
        trace_critical_points(resolve_scene("fig4_holonomic_go_round"), "goal.k", (0.0, 4.0))
    with pytest.raises(SceneError, match="two different finite values"):
        trace_critical_points(resolve_scene("fig4_holonomic_go_round"), "field.k_t",
                              (1.0, 1.0))


def test_json_document() -> None:
    tr = trace_critical_points(resolve_scene("fig4_holonomic_go_round"), "field.k_t",
                               (0.0, 1.0), steps=10)
    doc = trace_to_json(tr)
    assert list(doc)[:2] == ["parameter", "range"] and doc["range"] == [0.0, 1.0]
    assert {"kind", "points", "ends"} <= set(doc["branches"][0])
    assert set(doc["branches"][0]["points"][0]) == {"value", "position"}
    assert {"kind", "value", "position"} <= set(doc["events"][0])
    assert doc["events"][0]["kind"] == "saddle-node"
    assert all(b["ends"] in END_REASONS for b in doc["branches"])


def test_no_critical_points_no_branches() -> None:
    scene = parse_scene({"name": "flat", "bounds": [[-1, -1], [1, 1]],
                         "field": {"uniform_speed": 1.0}})
    tr = trace_critical_points(scene, "field.k_t", (0.0, 1.0), steps=5)
    assert tr.branches == () and tr.events == ()


def test_known_points_are_on_the_trace_though_no_search_saw_them() -> None:
    """A coarse trace over [-5, 5] searches at -5, -3, ..., 5 only: Fig. 4's saddle and
    node (alive for |k_t| < 0.6275) are between two searches. Given the points at the
    scene's k_t = 0.5, the trace follows them both ways to their two events."""
    scene = resolve_scene("fig4_holonomic_go_round")
    coarse = trace_critical_points(scene, "field.k_t", (-5.0, 5.0), 50, search_every=10)
    assert len(coarse.branches) == 1 and coarse.events == ()
    found = find_critical_points(compile_field(scene), scene.bounds)
    tr = trace_critical_points(scene, "field.k_t", (-5.0, 5.0), 50, search_every=10,
                               known=[(0.5, c.position, c.kind) for c in found])
    assert len(tr.branches) == 3
    assert [(e.change, round(e.value, 9)) for e in tr.events] == [
        ("appear", -0.627483698), ("vanish", 0.627483698)]
    for c in found:  # each known point is on a branch at 0.5
        assert any(b.kind == c.kind and math.dist(b.at(0.5), c.position) < 0.02
                   for b in tr.branches if b.at(0.5) is not None)


def test_a_fold_where_the_humans_term_jumps_is_an_event_located_by_the_steps() -> None:
    """Moving the human across the car scene: a saddle and a node meet on the edge of the
    human's band, where J jumps (det J changes sign without passing 0): no fold to solve
    for, but an event all the same (exact=False), at the value both branches stopped."""
    scene = resolve_scene("fig6_car_follows_human")
    tr = trace_critical_points(scene, "human.position.0", (-20.0, 20.0), steps=50)
    assert all(b.ends != "lost" and b.starts != "lost" for b in tr.branches)
    stepped = [e for e in tr.events if not e.exact]
    assert len(stepped) == 1 and stepped[0].change == "vanish"
    i, j = stepped[0].branches
    assert sorted((tr.branches[i].kind, tr.branches[j].kind)) == ["saddle", "stable node"]
    for k in (i, j):
        assert tr.branches[k].values[-1] == pytest.approx(stepped[0].value, abs=1e-6)
    assert all(e.exact for e in tr.events if e is not stepped[0])


def test_both_spellings_of_a_key_trace_the_same_and_print_bracketed() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    dotted, bracketed = ParameterFamily(scene, "obstacles.0.q"), ParameterFamily(
        scene, "obstacles[0].q")
    assert dotted.path == bracketed.path == "obstacles[0].q"
    assert dotted.base_value == bracketed.base_value == scene.obstacles[0].q
    np.testing.assert_array_equal(dotted.field(0.35).q, bracketed.field(0.35).q)
    assert dotted.field(0.35).q.tolist() == [0.35, scene.obstacles[1].q]
    every = ParameterFamily(scene, "obstacles.q")
    assert every.field(0.1).q.tolist() == [0.1, 0.1]
    a = trace_critical_points(scene, "obstacles.0.q", (0.2, 0.3), steps=4)
    b = trace_critical_points(scene, "obstacles[0].q", (0.2, 0.3), steps=4)
    assert a.parameter == b.parameter == "obstacles[0].q"
    assert trace_to_json(a) == trace_to_json(b)
