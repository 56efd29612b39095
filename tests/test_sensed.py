"""The robot's field (qhcore.sensed): what the robot follows, its analytic Jacobian, the
display grid and the evaluation in blocks (its critical points: tests/test_sensed_critical.py)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from qhcore import robots as rb
from qhcore import sim
from qhcore.field import grid_points, inside_obstacles
from qhcore.scene import Scene, parse_scene, resolve_scene
from qhcore.sensed import SensedField


def wall_scene(fade: float = 0.2, k_t: float = 0.0, **robot: Any) -> Scene:
    """Five weak sources in a row between the robot and the goal: at k_t = 0 their terms,
    fading in at the edge of the 0.9 m range, stop a robot on the axis 2.3 m short of the
    goal (a stable node: the off-axis sources' growing weights push it back to the axis)."""
    return parse_scene({
        "name": "wall", "bounds": [[-3, -3], [3, 3]], "field": {"k_t": k_t},
        "goal": {"position": [0.0, 1.5], "k": 4.0},
        "obstacles": [{"position": [x, 0.0], "q": 0.2, "radius": 0.05}
                      for x in (-0.6, -0.3, 0.0, 0.3, 0.6)],
        "robot": {"position": [0.0, -2.0], "max_speed": 0.3, "sensor_range": 0.9,
                  "sensor_fade": fade, **robot}})


def test_velocity_is_what_the_simulated_robot_follows() -> None:
    world = sim.build_world(resolve_scene("fig4_holonomic_go_round"))
    pts = np.random.default_rng(0).uniform([-1.5, -2.0], [1.5, 1.5], (200, 2))
    np.testing.assert_array_equal(SensedField.from_world(world).velocity(pts),
                                  sim.sensed_velocity(world, pts))
    # Human runs: a robot at p that sees the human (or just lost it) follows this field.
    world = sim.build_world(resolve_scene("fig6_car_follows_human"))
    assert world.human is not None
    s0 = sim.initial_state(world, pts * 20.0)
    assert s0.human is not None
    seen = replace(s0, seen=np.ones(s0.n, bool), last_seen=np.broadcast_to(
        s0.human.position, (s0.n, 2)).copy())
    sf = SensedField.from_world(world, s0.human)
    u = rb.cap_speed(sf.velocity(s0.position), world.max_speed)
    # Cars facing their command drive forward (one whose command points behind it reverses
    # and takes its obstacle terms at its rear bumper: the plane field is the forward one).
    pose = s0.pose.copy()
    pose[:, 2] = np.arctan2(u[:, 1], u[:, 0])
    np.testing.assert_allclose(u, sim.robot_command(world, replace(seen, pose=pose)),
                               rtol=1e-12, atol=1e-12)
    backwards = replace(seen, pose=pose + np.array([0.0, 0.0, math.pi, 0.0]))
    assert not np.allclose(u, sim.robot_command(world, backwards))


def test_display_grid_is_float32_and_matches_velocity() -> None:
    world = sim.build_world(resolve_scene("fig6_car_follows_human"))
    sf = SensedField.from_world(world)
    g = sf.sample()
    assert g.speed.shape == (158, 158) and 24_000 < g.speed.size < 26_000
    assert g.velocity.dtype == np.float32 and g.speed.dtype == np.float32
    _, _, pts = grid_points(world.bounds, 158, 158, np.float64)
    ref = sf.velocity(pts)
    ok = ~g.inside
    np.testing.assert_allclose(g.velocity[ok], ref[ok], rtol=1e-4, atol=1e-4)
    assert np.array_equal(g.inside, inside_obstacles(world.field, pts.astype(np.float32)))
    assert g.inside.any() and np.all(np.isfinite(g.speed))


# ---------------------------------------------------------------------------------------
# The one-pass analytic Jacobian.


def _band_points(sf: SensedField, rng: np.random.Generator, n: int = 100) -> np.ndarray:
    """Points inside the fade band of every obstacle (surface distance R - u fade, u in
    (0, 1), found by bisection along random rays) and of the human's range."""
    f = sf.world.field
    big = sf.sensor_range
    out = [np.zeros((0, 2))]
    for c, rad, sq in zip(f.centres, f.radii, f.square, strict=True):
        t = rng.uniform(0, 2 * np.pi, n)
        u = np.stack((np.cos(t), np.sin(t)), -1)
        dist = big - sf.fade * rng.uniform(0.02, 0.98, n)
        lo, hi = np.zeros(n), np.full(n, big + 2 * rad + 1.0)
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            d = rb.surface_distance(c[None], rad[None], sq[None], c + mid[:, None] * u)[:, 0]
            lo, hi = np.where(d < dist, mid, lo), np.where(d < dist, hi, mid)
        out.append(c + lo[:, None] * u)
    if sf.human is not None:
        t = rng.uniform(0, 2 * np.pi, n)
        r = big - sf.human_fade * rng.uniform(0.02, 0.98, n)
        out.append(sf.human.position + r[:, None] * np.stack((np.cos(t), np.sin(t)), -1))
    return np.concatenate(out)


def mixed_scene(fade: float | None) -> Scene:
    """Circles and squares, sources and a sink, a walking human and a uniform flow."""
    return parse_scene({
        "name": "mixed", "bounds": [[-3, -3], [3, 3]],
        "field": {"k_t": 0.7, "uniform_speed": 0.1, "uniform_angle_deg": 30.0},
        "goal": {"position": [0.0, 1.5], "k": 4.0},
        "obstacles": [{"position": [-0.5, 0.0], "q": 0.2, "radius": 0.1, "shape": "square"},
                      {"position": [0.4, 0.2], "q": 0.15, "circulation": -1.0, "radius": 0.08},
                      {"position": [0.0, -0.6], "q": -0.05, "radius": 0.05}],
        "robot": {"position": [0.0, -2.0], "sensor_range": 1.2, "sensor_fade": fade},
        "human": {"position": [1.0, 1.0], "speed": 0.3, "waypoints": [[-1.0, 2.0]],
                  "follow_distance": 0.6, "safety_distance": 0.3}})


@pytest.mark.parametrize("scene", ["fig4_holonomic_go_round", "fig6_car_follows_human",
                                   "human_walks_back", "mixed", "mixed_hard", "mixed_blind"])
def test_analytic_jacobian_matches_central_differences(scene: str) -> None:
    """velocity_jacobian: the velocity itself (to rounding) and dv/dp (to the central
    differences' own error), also inside every fade band, where the weights' gradients
    make most of J, and at a scaled obstacle term (the goal node's continuation)."""
    if scene.startswith("mixed"):
        sc = mixed_scene({"mixed": 0.3, "mixed_hard": 0.0, "mixed_blind": None}[scene])
        if scene == "mixed_blind":
            assert sc.robot is not None
            sc = sc.with_updates(robot=sc.robot.model_copy(update={"sensor_range": None}))
    else:
        sc = resolve_scene(scene)
    sf = SensedField.from_world(sim.build_world(sc)).analysed()
    rng = np.random.default_rng(1)
    (x0, y0), (x1, y1) = sf.world.bounds
    pts = rng.uniform((x0, y0), (x1, y1), (400, 2))
    if math.isfinite(sf.sensor_range):
        pts = np.concatenate((pts, _band_points(sf, rng)))
    sing = sf.singular_points()
    pts = pts[np.hypot(*(pts[:, None] - sing[None]).transpose(2, 0, 1)).min(1)
              > 1e-3 * sf.extent]
    for s in (1.0, 0.4):
        v, jac = sf.velocity_jacobian(pts, obstacle_scale=s)
        ref = sf.velocity(pts, obstacle_scale=s)
        np.testing.assert_allclose(v, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        h = sf.fd_step
        e = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
        vf = sf.velocity(pts[:, None, :] + e, obstacle_scale=s)
        fd = np.stack(((vf[:, 0] - vf[:, 1]) / (2 * h), (vf[:, 2] - vf[:, 3]) / (2 * h)), -1)
        size = np.abs(fd).max(axis=(1, 2)) + sf.speed_scale / sf.extent
        err = np.abs(jac - fd).max(axis=(1, 2)) / size
        assert err.max() < 1e-4, (scene, s, pts[np.argmax(err)])
        if s == 1.0:  # the public jacobian is these central differences
            np.testing.assert_array_equal(sf.jacobian(pts), fd)
    # One point, (2,), gives (2,) and (2, 2).
    v1, j1 = sf.velocity_jacobian(pts[0])
    assert v1.shape == (2,) and j1.shape == (2, 2)


def test_blocks_of_points_give_the_same_field_and_critical_points(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The (obstacle, point) arrays are worked on in blocks (a scene of 200 obstacles made
    650 MB of them): blocks of a few points give the same velocities, Jacobians and critical
    points as one block of all (to rounding: numpy's sums group their terms by shape)."""
    import qhcore.sensed as sensed

    world = sim.build_world(wall_scene(fade=0.2, k_t=0.4))
    sf = SensedField.from_world(world)
    rng = np.random.default_rng(3)
    (x0, y0), (x1, y1) = world.bounds
    pts = rng.uniform([x0, y0], [x1, y1], size=(997, 2))
    z = pts[:, 0] + 1j * pts[:, 1]
    whole_v, whole_eval = sf.velocity(pts), sf.evaluate(z)
    whole_cps = sf.critical_points()
    monkeypatch.setattr(sensed, "EVAL_PAIRS", 3 * world.field.n_obstacles + 1)
    blocked_eval = sf.evaluate(z)
    np.testing.assert_allclose(sf.velocity(pts), whole_v, rtol=1e-13, atol=1e-15)
    for a, b in zip(blocked_eval, whole_eval, strict=True):
        scale = np.abs(b).max()
        assert np.abs(a - b).max() <= 1e-13 * scale
    blocked_cps = sf.critical_points()
    assert [c.kind for c in blocked_cps] == [c.kind for c in whole_cps]
    assert len(whole_cps) >= 2
    np.testing.assert_allclose([c.position for c in blocked_cps],
                               [c.position for c in whole_cps], rtol=0, atol=1e-10)
