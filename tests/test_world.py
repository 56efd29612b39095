"""qhcore.world: the world a simulation runs in (built from a scene) and what the robot
senses in it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qhcore import robots as rb
from qhcore import world as wd
from qhcore.field import velocity
from qhcore.scene import resolve_scene


def _world(name: str, **kw: object) -> wd.World:
    return wd.build_world(resolve_scene(name), **kw)  # type: ignore[arg-type]


def test_obstacles_out_of_range_do_not_act() -> None:
    world = _world("fig4_holonomic_go_round")
    goal_only = wd.World(field=world.goal_field, bounds=world.bounds)
    far = np.array([[0.0, 1.2], [1.3, 1.3]])  # more than 0.9 m from both obstacle surfaces
    np.testing.assert_array_equal(wd.sensed_velocity(world, far),
                                  wd.sensed_velocity(goal_only, far))
    near = np.array([[0.0, -0.5]])
    assert not np.allclose(wd.sensed_velocity(world, near), wd.sensed_velocity(goal_only, near))


def test_build_errors() -> None:
    with pytest.raises(ValueError, match="robot"):
        wd.build_world(resolve_scene("fig4_holonomic_go_round").with_updates(robot=None))


def test_the_world_of_a_scene() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    w = wd.build_world(scene)
    assert scene.robot is not None and scene.goal is not None
    assert w.sensor_range == scene.robot.sensor_range and w.goal == scene.goal.position
    assert w.goal_radius == scene.goal.radius and w.field.k_t == scene.field.k_t
    assert w.with_(k_t=0.25).field.k_t == 0.25 and w.field.k_t == scene.field.k_t
    assert wd.build_world(scene, k_t=1.5).field.k_t == 1.5
    assert wd.build_world(scene, seed=9).seed == 9
    # The default fade is a fraction of the range; no range: no fade.
    blind = wd.build_world(scene.with_updates(robot=scene.robot.model_copy(
        update={"sensor_range": None, "sensor_fade": None})))
    assert math.isinf(blind.sensor_range) and blind.sensor_fade == 0.0
    assert w.r_min is None and w.goal_field.n_obstacles == 0
    assert w.obstacle_field.goal is None and w.obstacle_field.n_obstacles == 2


def test_in_human_runs_the_human_is_the_goal() -> None:
    scene = resolve_scene("fig6_car_follows_human")
    w = wd.build_world(scene)
    assert w.goal is None and w.goal_radius is None and w.human is not None
    assert w.human_start == scene.human.position  # type: ignore[union-attr]
    assert w.car is not None and w.r_min == pytest.approx(18.5, abs=0.05)  # eq. 7


def test_sensed_obstacle_terms_without_noise_are_the_weighted_field() -> None:
    world = _world("fig4_holonomic_go_round")
    p = np.array([[0.0, -0.5], [0.4, 0.2], [-0.2, -0.9]])
    f = world.field
    w = rb.sensor_weight(rb.surface_distance(f.centres, f.radii, f.square, p),
                         world.sensor_range, world.sensor_fade)
    np.testing.assert_allclose(wd.sensed_obstacle_terms(world, p, None),
                               velocity(world.obstacle_field, p, obstacle_weight=w),
                               rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(wd.sensed_obstacle_terms(world, p, None)
                               + velocity(world.goal_field, p), wd.sensed_velocity(world, p),
                               rtol=1e-12, atol=1e-14)
    # Seeing every obstacle moved by d is the field at p - d.
    d = np.array([0.03, -0.02])
    moved = wd.sensed_obstacle_terms(world, p, np.broadcast_to(d, (3, 2, 2)))
    np.testing.assert_allclose(moved, wd.sensed_obstacle_terms(world, p - d, None), rtol=1e-12)
