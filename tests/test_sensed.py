"""The robot's field (qhcore.sensed): what the robot follows, its critical points, traps,
the goal's own node by continuation, and the display grid."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from qhcore import human as hm
from qhcore import robots as rb
from qhcore import sim
from qhcore.critical import KINDS, critical_points_to_json
from qhcore.field import grid_points, inside_obstacles
from qhcore.scene import Scene, parse_scene, resolve_scene
from qhcore.sensed import THIN_FADE_FRACTION, SensedField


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


def _stable(cps: list[Any]) -> list[Any]:
    return [c for c in cps if c.kind in ("stable node", "stable focus")]


def test_fig4_default_has_one_stable_node_at_the_goal() -> None:
    world = sim.build_world(resolve_scene("fig4_holonomic_go_round"))
    sf = SensedField.from_world(world)
    cps = sf.critical_points()
    (node,) = _stable(cps)
    assert node.kind == "stable node" and not node.trap
    np.testing.assert_allclose(node.position, world.goal, atol=1e-12)
    assert not any(c.trap for c in cps)
    assert all(c.kind == "saddle" for c in cps if c is not node)
    np.testing.assert_allclose(sf.goal_node(), world.goal, atol=1e-12)
    rec = critical_points_to_json(cps)["critical_points"]
    assert all(set(r) >= {"position", "kind", "eigenvalues", "trap"} for r in rec)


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


def test_the_sensor_range_trap_is_where_a_simulated_robot_halts() -> None:
    world = sim.build_world(wall_scene())
    res = sim.simulate(world, 30.0, 0.01)
    out = sim.summary(world, res.final)
    assert out["outcome"] == "stuck"
    assert world.goal is not None
    assert math.dist(out["final_position"], world.goal) == pytest.approx(2.3, abs=0.01)
    sf = SensedField.from_world(world)
    traps = [c for c in sf.critical_points() if c.trap]
    assert len(traps) == 1 and traps[0].kind == "stable node"
    np.testing.assert_allclose(traps[0].position, out["final_position"], atol=1e-4)
    # It sits in the fade band of the nearest obstacle (0.7 to 0.9 m from its surface).
    f = world.field
    d = rb.surface_distance(f.centres, f.radii, f.square, traps[0].position).min()
    assert world.sensor_range - world.sensor_fade < d < world.sensor_range
    # The goal's own node is not a trap; without a range limit there is no trap at all.
    assert [c.trap for c in _stable(sf.critical_points())].count(False) == 1
    blind = sim.build_world(wall_scene(sensor_range=None))
    assert not any(c.trap for c in SensedField.from_world(blind).critical_points())


def test_a_hard_cutoff_is_analysed_as_a_thin_fade() -> None:
    """At a hard cut-off the robot chatters on the edge of the range: the analysis reports
    the equilibrium inside a band THIN_FADE_FRACTION * R wide, where the robot jitters."""
    world = sim.build_world(wall_scene(fade=0.0))
    assert world.sensor_fade == 0.0
    res = sim.simulate(world, 30.0, 0.01)
    sf = SensedField.from_world(world)
    assert sf.analysed().fade == pytest.approx(THIN_FADE_FRACTION * 0.9)
    assert sf.fade == 0.0, "the field itself stays the robot's (hard) one"
    traps = [c for c in sf.critical_points() if c.trap]
    assert len(traps) == 1
    tail = res.pose[-200:, :2]
    assert np.abs(tail - traps[0].position).max() < 5e-3, "the robot jitters round it"
    assert np.ptp(tail[:, 1]) > 0, "it does not come to rest (it chatters)"


def test_goal_node_by_continuation_shifted_and_lost() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    assert scene.robot is not None
    blind = scene.with_updates(robot=scene.robot.model_copy(update={"sensor_range": None}))
    world = sim.build_world(blind, k_t=0.5)
    sf = SensedField.from_world(world)
    node = sf.goal_node()
    assert node is not None and world.goal is not None
    # DESIGN.md: with every obstacle sensed the node sits about 0.3 from the goal.
    assert math.dist(node, world.goal) == pytest.approx(0.3, abs=0.01)
    (stable,) = _stable(sf.critical_points())
    np.testing.assert_allclose(stable.position, node, atol=1e-9)
    assert not stable.trap
    # ... and near k_t = 0.63 it meets the off-axis saddle: beyond, no node to continue.
    lost = SensedField.from_world(sim.build_world(blind, k_t=0.7))
    assert lost.goal_node() is None
    assert not _stable(lost.critical_points())


def test_human_runs_the_human_is_the_goal() -> None:
    world = sim.build_world(resolve_scene("human_walks_back"))
    sf = SensedField.from_world(world)
    assert sf.human is not None and world.human is not None
    cps = sf.critical_points()
    (node,) = _stable(cps)
    assert not node.trap
    # The walking human's own node: ahead of it where its pull equals its speed.
    ahead = node.position - sf.human.position
    assert ahead[1] == pytest.approx(0.0, abs=1e-9) and ahead[0] > world.human.follow_distance - (
        hm.SETTLE_FRACTION * (world.human.follow_distance - world.human.safety_distance))
    np.testing.assert_allclose(sf.goal_node(), node.position, atol=1e-9)
    # A standing human: the middle of the band is a ring of rest points, not reported.
    standing = replace(sf.human, velocity=np.zeros(2))
    sf2 = SensedField.from_world(world, standing)
    assert sf2.goal_node() is None
    assert not [c for c in sf2.critical_points() if c.kind == "degenerate"]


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


def test_kinds_are_from_classify_many() -> None:
    world = sim.build_world(wall_scene())
    for c in SensedField.from_world(world).critical_points():
        assert c.kind in KINDS
        assert np.all(np.isfinite(c.jacobian)) and c.residual < 1e-9
