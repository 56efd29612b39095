"""The walking human: its walk along waypoints, drags, and its roles in the robot's field."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qhcore import human as hm

WAYPOINTS = np.array([[4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])


def _params(**kw: object) -> hm.HumanParams:
    base: dict[str, object] = dict(speed=1.0, waypoints=WAYPOINTS, follow_distance=10.0,
                                   safety_distance=5.0, attraction_gain=60.0,
                                   attraction_k=0.02, repulsion=10.0)
    base.update(kw)
    return hm.HumanParams(**base)  # type: ignore[arg-type]


def test_walk_follows_the_waypoints_at_its_speed_and_stops_at_the_last() -> None:
    p = _params()
    s = hm.human_start(p, (0.0, 0.0))
    np.testing.assert_allclose(s.velocity, [1.0, 0.0])
    s = hm.walk(p, s, 5.0)  # 4 m to the first waypoint, then 1 m up
    np.testing.assert_allclose(s.position, [4.0, 1.0])
    assert s.target == 1
    np.testing.assert_allclose(s.velocity, [0.0, 1.0])
    s = hm.walk(p, s, 100.0)
    np.testing.assert_allclose(s.position, [0.0, 3.0])
    assert s.finished(p) and np.all(s.velocity == 0.0)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.001, 2.0), min_size=1, max_size=30))
def test_walk_is_exact_whatever_the_steps(dts: list[float]) -> None:
    """Arc length walked = speed x time (until the end of the route), in any step sizes."""
    p = _params(speed=1.3)
    s = hm.human_start(p, (0.0, 0.0))
    for dt in dts:
        s = hm.walk(p, s, dt)
    route = np.vstack(([0.0, 0.0], WAYPOINTS))
    legs = np.hypot(*np.diff(route, axis=0).T)
    walked = min(1.3 * sum(dts), legs.sum())
    k = int(np.searchsorted(np.cumsum(legs), walked, side="right"))
    k = min(k, len(legs) - 1)
    rest = walked - (np.cumsum(legs)[k - 1] if k else 0.0)
    expect = route[k] + (route[k + 1] - route[k]) * min(rest / legs[k], 1.0)
    np.testing.assert_allclose(s.position, expect, atol=1e-9)


def test_a_dragged_human_walks_on_to_its_next_waypoint() -> None:
    p = _params()
    s = hm.walk(p, hm.human_start(p, (0.0, 0.0)), 1.0)
    s = hm.place_human(p, s, (4.0, -2.0))
    assert s.target == 0
    np.testing.assert_allclose(s.velocity, [0.0, 1.0])
    s = hm.walk(p, s, 2.5)
    np.testing.assert_allclose(s.position, [4.0, 0.5])


def test_roles_attraction_matching_repulsion() -> None:
    p = _params()
    v_h = np.array([0.7, -0.2])
    h = np.array([0.0, 0.0])
    r = np.array([20.0, 10.0, 9.0, 8.0, 7.0, 6.0, 4.9, 2.0, 0.5])
    pts = np.column_stack((r, np.zeros_like(r)))  # robots on +x: towards the human is -x
    u = hm.human_command(p, pts, h, v_h) - v_h
    d_a = 10.0 - hm.SETTLE_FRACTION * (10.0 - 5.0)
    d_r = 5.0 + hm.SETTLE_FRACTION * (10.0 - 5.0)
    assert (d_r, d_a) == (6.25, 8.75)
    rho = r - d_a
    attract = 60.0 * -np.expm1(-0.02 * rho**2) / rho
    # Beyond the follow distance (and up to D_a): the quasi-harmonic pull (sign and size).
    np.testing.assert_allclose(u[:3, 0], -attract[:3], rtol=1e-12)
    assert np.all(u[:3, 0] < 0) and np.all(u[:, 1] == 0.0)
    # The middle of the band: nothing but the human's own velocity ("same speed").
    assert np.all(u[3:5] == 0.0)
    # Below D_r, and so everywhere inside the safety distance: a source pushing away.
    np.testing.assert_allclose(u[5:, 0], 10.0 * (1 / r[5:] - 1 / d_r), rtol=1e-12)
    assert np.all(u[5:, 0] > 0)
    # Continuous where the terms end.
    eps = 1e-7
    edge = np.array([[d_r - eps, 0.0], [d_r + eps, 0.0], [d_a - eps, 0.0], [d_a + eps, 0.0]])
    ue = hm.human_command(p, edge, h, np.zeros(2))
    assert np.abs(ue).max() < 1e-5


def test_goto_stops_on_the_target_and_search_patrols_a_circle() -> None:
    p = _params()
    target = np.array([[3.0, 4.0]])
    u = hm.goto_command(p, np.zeros((1, 2)), target)
    assert u[0] @ target[0] > 0 and abs(u[0, 0] * 4.0 - u[0, 1] * 3.0) < 1e-12
    np.testing.assert_allclose(hm.goto_command(p, target, target), [[0.0, 0.0]], atol=1e-9)
    ring = np.array([[10.0, 0.0], [0.0, 10.0], [40.0, 0.0], [0.5, 0.0]])
    s = hm.search_command(ring, (0.0, 0.0), 10.0, 2.0)
    np.testing.assert_allclose(np.hypot(*s.T), 2.0)
    np.testing.assert_allclose(s[0], [0.0, 2.0], atol=1e-12)  # counter-clockwise on the circle
    np.testing.assert_allclose(s[1], [-2.0, 0.0], atol=1e-12)
    assert s[2, 0] < 0 and s[3, 0] > 0, "outside it heads in, inside it heads out"


def test_from_scene() -> None:
    from qhcore.scene import resolve_scene

    scene = resolve_scene("fig6_car_follows_human")
    assert scene.human is not None
    p = hm.HumanParams.from_human(scene.human)
    assert p.waypoints.shape == (len(scene.human.waypoints), 2)
    assert p.follow_distance == pytest.approx(10.0) and p.safety_distance == pytest.approx(5.0)


def test_the_command_and_the_shown_field_share_one_radial_function() -> None:
    from qhcore import field as qf

    assert hm.SETTLE_FRACTION is qf.SETTLE_FRACTION
    p = _params()
    d_r, d_a = qf.human_band(p.follow_distance, p.safety_distance)
    assert (d_r, d_a) == (6.25, 8.75)
    r = np.array([0.3, 3.0, 6.2, 6.25, 7.0, 8.75, 8.8, 12.0, 40.0])
    pts = np.column_stack((-r, np.zeros_like(r)))  # robots on -x: towards the human is +x
    u = hm.human_command(p, pts, np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(u[:, 0], qf.human_speed(r, d_r, d_a, 60.0, 0.02, 10.0))
    term = qf.HumanTerm(position=(0.0, 0.0), inner=d_r, outer=d_a, gain=60.0, k=0.02, q=10.0)
    f, df = qf.human_speed_and_slope(term, r)
    np.testing.assert_array_equal(f, term.speed(r))
    # f' against central differences away from the kinks at D_r and D_a.
    h = 1e-6
    ok = (np.abs(r - d_r) > 1e-3) & (np.abs(r - d_a) > 1e-3)
    np.testing.assert_allclose(df[ok], (term.speed(r + h) - term.speed(r - h))[ok] / (2 * h),
                               rtol=1e-6, atol=1e-8)
    # f' jumps on the circles (the band's 0 exactly on them): q_h / D_r^2 inside, k_h k_a
    # just beyond D_a, where the pull starts as k_h k_a rho.
    assert df[3] == df[5] == 0.0
    assert qf.human_speed_and_slope(term, np.array([d_r - 1e-12]))[1][0] == pytest.approx(
        10.0 / d_r**2)
    assert qf.human_speed_and_slope(term, np.array([d_a + 1e-9]))[1][0] == pytest.approx(1.2)
