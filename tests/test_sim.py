"""The simulation: the paper's claims as outcomes (Fig. 4, Fig. 6, future work), the step API,
sensing, collisions, basin maps, and random scenes that never break."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from qhcore import human as hm
from qhcore import robots as rb
from qhcore import sim
from qhcore.critical import find_critical_points
from qhcore.field import compile_field
from qhcore.scene import SceneError, parse_scene, resolve_scene


def _world(name: str, **kw: Any) -> sim.World:
    return sim.build_world(resolve_scene(name), **kw)


# --- Fig. 4: trapped at k_t = 0, round the obstacles at k_t > 0 ------------------------------

def test_trapped_at_the_axis_saddle_that_analyze_reports() -> None:
    scene = resolve_scene("fig4_holonomic_trapped_kt0")
    world = sim.build_world(scene)
    res = sim.simulate(world, 30.0, 0.01)
    out = sim.summary(world, res.final)
    assert out["outcome"] == "stuck"
    saddles = [c for c in find_critical_points(compile_field(scene), scene.bounds)
               if c.kind == "saddle" and abs(c.position[0]) < 1e-6 and c.position[1] < -0.3]
    assert len(saddles) == 1
    assert saddles[0].position[1] == pytest.approx(-0.64, abs=0.01)  # DESIGN.md's number
    np.testing.assert_allclose(out["final_position"], saddles[0].position, atol=1e-3)
    assert out["collisions"] == 0
    assert np.all(res.pose[:, 0] == 0.0), "on the axis the robot feels no sideways push"


def test_goes_round_and_stops_at_the_goal_when_k_t_is_positive() -> None:
    world = _world("fig4_holonomic_go_round")
    assert world.field.k_t > 0
    res = sim.simulate(world, 30.0, 0.01)
    out = sim.summary(world, res.final)
    assert out["outcome"] == "reached_goal"
    assert out["final_speed"] < 0.01 * world.max_speed
    assert out["collisions"] == 0 and out["min_clearance"] > 0
    assert world.goal is not None and world.goal_radius is not None
    assert math.dist(out["final_position"], world.goal) < world.goal_radius
    # Round, not through: it leaves the axis by more than the obstacles' half width.
    assert np.abs(res.pose[:, 0]).max() > 0.3
    assert 10.0 < out["time"] < 30.0, "a classroom-sized run"
    # It slows down smoothly into the goal (eq. 5): no jump in speed on the way in.
    assert np.abs(np.diff(res.speed[1:])).max() < 0.05 * world.max_speed


@pytest.mark.parametrize("k_t", [0.3, 1.0, 2.0])
def test_reaches_the_goal_for_a_range_of_k_t(k_t: float) -> None:
    world = _world("fig4_holonomic_go_round", k_t=k_t)
    out = sim.summary(world, sim.simulate(world, 30.0, 0.01).final)
    assert out["outcome"] == "reached_goal" and out["collisions"] == 0


def test_seeing_every_obstacle_stops_the_robot_away_from_the_goal() -> None:
    """Why the detection range matters (DESIGN.md): with an unlimited range the sources and
    vortices shift the stable node away from the goal, and the robot stops there."""
    scene = resolve_scene("fig4_holonomic_go_round")
    assert scene.robot is not None
    blind = scene.with_updates(robot=scene.robot.model_copy(update={"sensor_range": None}))
    world = sim.build_world(blind, k_t=0.5)
    out = sim.summary(world, sim.simulate(world, 30.0, 0.01).final)
    assert out["outcome"] == "stuck"
    assert world.goal is not None and math.dist(out["final_position"], world.goal) > 0.1


def test_k_t_changed_between_steps_frees_a_trapped_robot() -> None:
    """The sandbox's slider: trapped at k_t = 0, then k_t = 0.5 from the current state."""
    world = _world("fig4_holonomic_trapped_kt0")
    state = sim.initial_state(world)
    for _ in range(1500):
        state = sim.step(world, state, 0.01)
    assert sim.STATUS_NAMES[state.status[0]] == "stuck"
    world = world.with_(k_t=0.5)
    for _ in range(3000):
        state = sim.step(world, state, 0.01)
        if state.status[0] == sim.REACHED_GOAL:
            break
    assert state.status[0] == sim.REACHED_GOAL
    assert state.outcome[0] == sim.STUCK, "the first outcome stays latched"


def test_step_is_pure_and_deterministic() -> None:
    world = _world("fig6_car_follows_human")
    s0 = sim.initial_state(world)
    before = s0.pose.copy()
    a = sim.step(world, sim.step(world, s0, 0.02), 0.02)
    b = sim.step(world, sim.step(world, s0, 0.02), 0.02)
    assert np.array_equal(s0.pose, before), "step does not touch its input"
    assert np.array_equal(a.pose, b.pose) and a.t == b.t
    with pytest.raises(AttributeError):
        a.t = 3.0  # type: ignore[misc]


def test_place_robot_and_human() -> None:
    world = _world("fig6_car_follows_human")
    s = sim.place_robot(sim.initial_state(world), (-50.0, 0.0))
    s = sim.place_human(world, s, (-40.0, 0.0))
    assert s.pose[0, :2].tolist() == [-50.0, 0.0]
    assert s.human is not None and s.human.position.tolist() == [-40.0, 0.0]
    s = sim.step(world, s, 0.02)
    assert s.detected[0] and s.first_seen_time[0] == 0.0
    with pytest.raises(ValueError, match="human"):
        sim.place_human(_world("fig4_holonomic_go_round"), s, (0.0, 0.0))


# --- sensing (what the robot senses: tests/test_world.py) ----------------------------------

def test_search_before_seeing_and_last_seen_after_losing_the_human() -> None:
    world = _world("fig6_car_follows_human")
    s = sim.initial_state(world)
    assert world.human is not None and s.human is not None
    assert not s.seen[0]
    patrol = hm.search_command(s.position, world.search_point, world.search_radius,
                               world.max_speed)
    np.testing.assert_allclose(sim.robot_command(world, s), rb.cap_speed(
        patrol + sim.sensed_velocity(world, s.position), world.max_speed))
    # Seen once at (-50, 30), now out of range: the command leads back there.
    lost = replace(s, seen=np.array([True]), last_seen=np.array([[-50.0, 30.0]]))
    u = sim.robot_command(world, lost)[0]
    to_last = np.array([-50.0, 30.0]) - s.position[0]
    assert u @ to_last / (np.linalg.norm(u) * np.linalg.norm(to_last)) > 0.99


# --- Fig. 6: the car follows the human -------------------------------------------------------

@pytest.fixture(scope="module")
def fig6() -> tuple[sim.World, sim.RunResult]:
    world = _world("fig6_car_follows_human")
    return world, sim.simulate(world, 150.0, 0.02)


def test_car_follows_the_human_past_the_block(fig6: tuple[sim.World, sim.RunResult]) -> None:
    world, res = fig6
    out = sim.summary(world, res.final)
    h = out["human"]
    assert out["outcome"] == "reached_goal" and h["human_arrived"]
    assert out["collisions"] == 0 and h["collisions"] == 0 and out["min_clearance"] > 1.0
    # First seen after searching, at the edge of the sensor range.
    assert h["first_detection_time"] > 5.0
    # (distances are from the car's body: the human is first seen 18.5 m from the
    # front-wheel centre, so at most that far from the body and at least 18.5 - l - rear)
    assert world.car is not None
    assert world.sensor_range - world.car.rear_bumper < h["max_distance"] <= (
        world.sensor_range + 0.1)
    # Inside the follow band most of the time after detection (measured: 0.967 with the
    # distances from the car's body; 0.974 from its front-wheel centre).
    assert h["band_fraction"] >= 0.9
    assert h["min_distance"] > 0.8 * h["safety_distance"]
    assert out["r_min"] == pytest.approx(18.5)
    assert res.human is not None
    assert np.all(np.isfinite(res.pose))


def test_car_matches_the_human_speed_in_the_band(fig6: tuple[sim.World, sim.RunResult]) -> None:
    world, res = fig6
    assert res.human is not None and world.human is not None
    d = np.hypot(*(res.pose[:, :2] - res.human).T)
    walking = np.r_[np.hypot(*np.diff(res.human, axis=0).T) > 0, False]
    hp = world.human
    width = hp.follow_distance - hp.safety_distance
    # The middle of the band, where neither the attraction nor the source acts.
    mid = ((d >= hp.safety_distance + hm.SETTLE_FRACTION * width)
           & (d <= hp.follow_distance - hm.SETTLE_FRACTION * width) & walking)
    assert mid.sum() > 1000
    assert np.median(res.speed[mid]) == pytest.approx(hp.speed, rel=0.02)


def test_car_steering_stays_within_limits(fig6: tuple[sim.World, sim.RunResult]) -> None:
    world, res = fig6
    assert world.car is not None
    assert np.abs(res.pose[:, 3]).max() <= world.car.max_steer_rad + 1e-12
    rate = np.abs(np.diff(res.pose[:, 3])) / 0.02
    assert rate.max() <= world.car.max_steer_rate_rad + 1e-9
    assert res.speed.max() <= world.max_speed + 1e-9


def _towards_world() -> sim.World:
    scene = resolve_scene("human_walks_back")
    assert scene.human is not None
    human = scene.human.model_copy(update={"position": (-22.0, 0.0),
                                           "waypoints": ((-60.0, 0.0),)})
    return sim.build_world(scene.with_updates(human=human))


def test_car_reverses_when_the_human_walks_at_it_inside_the_safety_distance() -> None:
    world = _towards_world()  # car at (-25, 0) facing +x, human 3 m ahead walking at it
    assert world.human is not None
    s = sim.initial_state(world)
    dist, gears, xs = [], [], []
    for _ in range(500):
        s = sim.step(world, s, 0.02)
        assert s.human is not None
        dist.append(float(np.hypot(*(s.pose[0, :2] - s.human.position))))
        gears.append(float(s.gear[0]))
        xs.append(float(s.pose[0, 0]))
    assert gears[5] == -1.0, "reverse engaged at once"
    assert xs[-1] < -25.0 - 10.0, "it moved backwards (towards -x)"
    assert abs(rb.wrap_angle(s.pose[0, 2])) < math.radians(10), "without turning round"
    assert min(dist) > world.human.radius + 1.0 and s.outcome[0] != sim.COLLISION
    assert world.human.safety_distance <= dist[-1] <= world.human.follow_distance


def test_human_walks_back_scene_reverses_and_keeps_its_distance() -> None:
    world = _world("human_walks_back")
    res = sim.simulate(world, 100.0, 0.02)
    out = sim.summary(world, res.final)
    assert out["outcome"] == "reached_goal" and out["human"]["collisions"] == 0
    forward = np.stack((np.cos(res.pose[:, 2]), np.sin(res.pose[:, 2])), -1)
    vel = np.diff(res.pose[:, :2], axis=0) / 0.02
    backwards = np.einsum("ij,ij->i", vel, forward[1:]) < -0.5
    assert backwards.sum() * 0.02 > 30.0, "backs up for most of the human's walk back"
    assert out["human"]["min_distance"] > out["human"]["safety_distance"]


# --- collisions and outcomes ---------------------------------------------------------------

def _point_scene(shape: str, **robot: Any) -> dict[str, Any]:
    return {"name": "sink", "bounds": [[-2, -2], [2, 2]], "goal": {"position": [0.0, 1.5]},
            "obstacles": [{"position": [0.0, 0.0], "q": -1.0, "radius": 0.3, "shape": shape}],
            "robot": {"position": [0.0, -1.0], "max_speed": 1.0, **robot}}


@pytest.mark.parametrize("shape", ["circle", "square"])
def test_a_sink_pulls_the_robot_into_a_collision(shape: str) -> None:
    world = sim.build_world(parse_scene(_point_scene(shape, radius=0.1)))
    res = sim.simulate(world, 5.0, 0.01)
    out = sim.summary(world, res.final)
    assert out["outcome"] == "collision" and out["collisions"] == 1
    # Stopped on contact: the footprint (radius 0.1) touches the body (half size 0.3).
    assert res.pose[-1, 1] == pytest.approx(-0.4, abs=0.011)
    assert out["min_clearance"] < 0


def test_a_car_footprint_collides_with_a_square() -> None:
    car = dict(model="car", heading_deg=90.0, wheelbase=0.3, track=0.2, wheel_radius=0.05,
               max_steer_deg=30.0, max_steer_rate_deg=90.0)
    world = sim.build_world(parse_scene(_point_scene("square", **car)))
    out = sim.summary(world, sim.simulate(world, 10.0, 0.01).final)
    assert out["outcome"] == "collision"
    # Stopped when its front bumper (0.15 l = 0.045 ahead of the front axle) met the face
    # at y = -0.3.
    assert out["final_position"][1] == pytest.approx(-0.345, abs=0.011)


def test_a_start_inside_an_obstacle_is_a_collision_at_t0() -> None:
    world = _world("fig4_holonomic_go_round")
    s = sim.initial_state(world, np.array([[0.1, 0.0], [0.0, -1.5]]))
    assert s.outcome.tolist() == [sim.COLLISION, sim.RUNNING]


def test_timeout() -> None:  # (the World's build errors: tests/test_world.py)
    world = _world("fig4_holonomic_go_round")
    out = sim.summary(world, sim.simulate(world, 1.0, 0.01).final)
    assert out["outcome"] == "timeout" and out["time"] == pytest.approx(1.0)


# --- basin maps -----------------------------------------------------------------------------

def test_basin_map_matches_single_runs() -> None:
    world = _world("fig4_holonomic_trapped_kt0")
    bm = sim.basin_map(world, 3, 8.0, 0.02, chunk=7)
    assert bm.outcome.shape == (3, 3) and bm.time.shape == (3, 3)
    assert sum(bm.counts().values()) == 9
    for iy, y in enumerate(bm.ys):
        for ix, x in enumerate(bm.xs):
            single = sim.simulate(world, 8.0, 0.02, sim.initial_state(world, [[x, y]]))
            assert bm.outcome[iy, ix] == single.final.outcome[0]
            assert bm.time[iy, ix] == pytest.approx(single.final.outcome_time[0])


def test_basin_axis_starts_are_stuck_at_k_t_0() -> None:
    world = _world("fig4_holonomic_trapped_kt0")
    bm = sim.basin_map(world, 5, 20.0, 0.02)  # x = 0 is the middle column
    assert sim.STATUS_NAMES[bm.outcome[0, 2]] == "stuck"
    assert sim.STATUS_NAMES[bm.outcome[0, 0]] == "reached_goal"



# --- many robots ----------------------------------------------------------------------------

def test_simulate_many_gives_every_robots_outcome_as_single_runs_do() -> None:
    """Every robot of a batch ends as it does alone (outcome and time to the step), the
    trapped one at the saddle; a start inside an obstacle is a collision at t = 0."""
    world = _world("fig4_holonomic_trapped_kt0")
    starts = np.array([[0.0, -1.5], [0.4, -1.5], [-0.5, -1.2], [0.1, 0.0], [0.3, -0.3]])
    res = sim.simulate_many(world, starts, 30.0, 0.02, check_every=10)
    assert res.n == 5 and not np.any(res.outcome == sim.RUNNING)
    for i, p in enumerate(starts):
        single = sim.simulate(world, 30.0, 0.02, sim.initial_state(world, [p], robot_ids=[i]))
        assert res.outcome[i] == single.final.outcome[0], i
        assert res.time[i] == pytest.approx(single.final.outcome_time[0], abs=1e-9)
    assert res.names()[:4] == ["stuck", "reached_goal", "reached_goal", "collision"]
    assert res.time[3] == 0.0 and res.final_position[3].tolist() == [0.1, 0.0]
    assert res.final_position[0] == pytest.approx([0.0, -0.64], abs=0.01)
    assert res.counts() == {"reached_goal": int((res.outcome == sim.REACHED_GOAL).sum()),
                            "stuck": 1, "collision": 1,
                            "timeout": int((res.outcome == sim.TIMEOUT).sum())}
    assert sum(res.counts().values()) == 5 and res.stuck is None and res.trajectory is None


def test_simulate_many_times_out_open_runs_and_classifies_stuck_robots() -> None:
    world = _world("fig4_holonomic_trapped_kt0")
    short = sim.simulate_many(world, [[0.0, -1.5], [0.4, -1.5]], 1.0, 0.02)
    assert short.names() == ["timeout", "timeout"] and short.time == pytest.approx([1.0, 1.0])
    assert short.robot_steps == 2 * 50
    res = sim.simulate_many(world, [[0.0, -1.5], [0.4, -1.5]], 30.0, 0.02, stuck_kinds=True)
    assert res.stuck is not None and res.stuck.names() == ["saddle", None]
    one = sim.simulate(world, 30.0, 0.02, sim.initial_state(world, [[0.0, -1.5]]))
    assert sim.stuck_kinds(world, one.final).names() == ["saddle"]


def test_simulate_many_keeps_trajectories_when_asked() -> None:
    world = _world("fig4_holonomic_go_round")
    starts = [[0.0, -1.5], [0.0, 0.99]]  # the second starts in the goal radius
    res = sim.simulate_many(world, starts, 4.0, 0.02, trajectories=True, check_every=5)
    assert res.trajectory is not None and res.trajectory.shape == (201, 2, 2)
    assert res.trajectory[0].tolist() == starts
    moving = sim.simulate(world, 4.0, 0.02, sim.initial_state(world, [starts[0]]))
    np.testing.assert_array_equal(res.trajectory[:, 0], moving.pose[:, :2])
    # Robot 1 is recorded at the first check (every 5 steps) after it arrived: nan after.
    assert res.names()[1] == "reached_goal"
    k = 5 * math.ceil(round(res.time[1] / 0.02) / 5)
    assert 0 < k < 200 and res.trajectory[k, 1].tolist() == res.final_position[1].tolist()
    assert np.all(np.isfinite(res.trajectory[:k + 1, 1]))
    assert np.all(np.isnan(res.trajectory[k + 1:, 1]))


def test_simulate_refuses_many_robots() -> None:
    world = _world("fig4_holonomic_go_round")
    with pytest.raises(ValueError, match="simulate runs one robot, the state has 2: use "
                                         "simulate_many"):
        sim.simulate(world, 1.0, 0.02, sim.initial_state(world, [[0.0, -1.5], [0.3, -1.5]]))

# --- random scenes --------------------------------------------------------------------------

obstacle = st.fixed_dictionaries({
    "position": st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    "q": st.floats(-0.5, 0.5), "circulation": st.floats(-1, 1),
    "radius": st.floats(0.0, 0.4), "shape": st.sampled_from(["circle", "square"]),
})


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(obs=st.lists(obstacle, min_size=0, max_size=4), k_t=st.floats(0, 2),
       goal=st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)),
       start=st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)),
       car=st.booleans(), sensor=st.one_of(st.none(), st.floats(0.2, 3.0)),
       with_human=st.booleans())
def test_random_scenes_never_nan_and_never_inside_without_collision(
    obs: list[dict[str, Any]], k_t: float, goal: tuple[float, float],
    start: tuple[float, float], car: bool, sensor: float | None, with_human: bool,
) -> None:
    robot: dict[str, Any] = {"position": start, "max_speed": 1.0, "sensor_range": sensor,
                             "heading_deg": 30.0, "radius": 0.05}
    if car:
        robot.update(model="car", wheelbase=0.3, track=0.2, wheel_radius=0.05,
                     max_steer_deg=30.0, max_steer_rate_deg=90.0)
    data: dict[str, Any] = {"name": "random", "bounds": [[-3, -3], [3, 3]],
                            "field": {"k_t": k_t}, "obstacles": obs, "robot": robot,
                            "goal": {"position": goal, "k": 4.0}}
    if with_human:
        data["human"] = {"position": goal, "speed": 0.5, "waypoints": [start],
                         "follow_distance": 0.8, "safety_distance": 0.4, "radius": 0.05}
    try:
        scene = parse_scene(data)
    except SceneError:
        assume(False)
        return
    world = sim.build_world(scene)
    state = sim.initial_state(world)
    f = world.field
    for _ in range(100):
        state = sim.step(world, state, 0.02)
        assert np.all(np.isfinite(state.pose)) and np.all(np.isfinite(state.velocity))
        if f.n_obstacles:
            if world.car is not None:
                gap = rb.footprint_distance(rb.car_footprint(state.pose, world.car),
                                            f.centres, f.radii, f.square).min()
            else:
                gap = rb.surface_distance(f.centres, f.radii, f.square,
                                          state.pose[:, :2]).min() - 0.05
            if gap < 0:
                assert state.outcome[0] == sim.COLLISION
        assert state.speed[0] <= world.max_speed * (1 + 1e-9)


# --- the car's real body (issue 9 item 6) ----------------------------------------------------

FIG6_CAR = dict(model="car", heading_deg=0.0, wheelbase=5.0, track=2.0, wheel_radius=0.4,
                max_steer_deg=16.601549599020235, max_steer_rate_deg=30.0, max_speed=3.0)


def _car_world(obstacles: list[dict[str, Any]], **robot: Any) -> sim.World:
    """The fig6 car at the origin heading +x, among inert obstacles (q = 0, c = 0)."""
    return sim.build_world(parse_scene({
        "name": "car", "bounds": [[-20, -20], [20, 20]],
        "obstacles": [{"q": 0.0, "circulation": 0.0, **o} for o in obstacles],
        "robot": {"position": [0.0, 0.0], **FIG6_CAR, **robot}}))


def test_a_reversing_car_whose_drawn_body_clears_by_0_2_reports_no_collision() -> None:
    # Rear bumper at x = -(l + 0.15 l) = -5.75; a circle of radius 0.5 whose surface is
    # 0.2 m behind it. The old footprint (circles of radius d/2 = 1 round the rear axle)
    # reached x = -6 and reported a collision.
    world = _car_world([{"position": [-6.45, 0.0], "radius": 0.5}])
    s = replace(sim.initial_state(world), gear=np.array([-1.0]))
    assert s.outcome[0] == sim.RUNNING
    assert s.min_clearance[0] == pytest.approx(0.2, abs=1e-12)
    for _ in range(10):
        s = sim.step(world, s, 0.02)
    assert s.outcome[0] == sim.RUNNING and s.min_clearance[0] == pytest.approx(0.2)
    # A square 0.2 behind, and one 0.2 off the body's side (body 0.8 d = 1.6 wide).
    sq = _car_world([{"position": [-7.45, 0.0], "radius": 1.5, "shape": "square"},
                     {"position": [-2.5, 0.8 + 0.2 + 0.5], "radius": 0.5, "shape": "square"}])
    np.testing.assert_allclose(sim.footprint_distance(sq, sim.initial_state(sq).pose).min(axis=1),
                               [[0.2, 0.2]], atol=1e-12)


@pytest.mark.parametrize("shape", ["circle", "square"])
def test_a_car_whose_wheel_overlaps_an_obstacle_reports_contact(shape: str) -> None:
    # Front-left tyre: 0.8 long, 0.16 wide, centred at (0, 1): its outer edge at y = 1.08,
    # beyond the old footprint's y = 1. An obstacle whose surface is at y = 1.05.
    world = _car_world([{"position": [0.0, 1.1], "radius": 0.05, "shape": shape}])
    s = sim.initial_state(world)
    assert s.outcome[0] == sim.COLLISION and s.min_clearance[0] == pytest.approx(-0.03)
    d = sim.footprint_distance(world, s.pose)[0, :, 0]
    assert d.argmin() == rb.CAR_PARTS.index("front_left")
    # The steered wheel: turned by 30 deg it reaches 0.4 sin 30 + 0.08 cos 30 past y = 1.
    phi = math.radians(30.0)
    # Its top corner (0.4 cos 30 - 0.08 sin 30, 1 + 0.4 sin 30 + 0.08 cos 30).
    corner = (0.4 * math.cos(phi) - 0.08 * math.sin(phi),
              1.0 + 0.4 * math.sin(phi) + 0.08 * math.cos(phi))
    world = _car_world([{"position": [corner[0], corner[1] + 0.05 + 0.01], "radius": 0.05,
                         "shape": shape}])
    pose = np.array([[0.0, 0.0, 0.0, phi]])
    assert sim.clearance(world, pose)[0] == pytest.approx(0.01, abs=1e-12)
    assert sim.clearance(world, pose * [1, 1, 1, 0])[0] > 0.1


def test_distances_to_the_human_are_from_the_car_body() -> None:
    world = _towards_world()
    pose = np.array([[0.0, 0.0, 0.0, 0.0]])
    # Front bumper at x = 0.75, rear at -5.75, sides at +-0.8; tyres reach y = +-1.08.
    pts = [(3.75, 0.0), (-8.75, 0.0), (-2.5, 4.0), (0.0, 5.08)]
    got = [float(sim.body_distance(world, pose, q)[0]) for q in pts]
    np.testing.assert_allclose(got, [3.0, 3.0, 3.2, 4.0], atol=1e-12)


def test_a_reversing_car_keeps_its_margin_at_the_rear() -> None:
    """The car backs away from a human walking at it towards an obstacle behind it: the
    obstacle terms of its command are taken at its rear bumper, so it stops clear of it.
    Taken at the front-wheel centre (5.75 m ahead of the rear), the same car backs into it."""
    scene = resolve_scene("human_walks_back")
    assert scene.human is not None
    human = scene.human.model_copy(update={"position": (-22.0, 0.0),
                                           "waypoints": ((-40.0, 0.0),)})
    world = sim.build_world(scene.with_updates(human=human, obstacles=[
        {"position": (-50.0, 0.5), "q": 5.0, "radius": 1.0, "circulation": 0.0}]))
    res = sim.simulate(world, 60.0, 0.02)
    out = sim.summary(world, res.final)
    assert out["outcome"] == "reached_goal" and out["min_clearance"] > 0.2
    gear_changes = 0
    s = sim.initial_state(world)
    for _ in range(1500):
        nxt = sim.step(world, s, 0.02)
        gear_changes += int(nxt.gear[0] != s.gear[0])
        s = nxt
    assert gear_changes <= 2, "the gear does not chatter"
    # The rear bumper is where the obstacle terms act in reverse.
    rev = replace(s, gear=np.array([-1.0]))
    rear = sim.leading_point(world, rev.pose, rev.gear)[0]
    np.testing.assert_allclose(rear, s.pose[0, :2] - 5.75 * np.array(
        [math.cos(s.pose[0, 2]), math.sin(s.pose[0, 2])]))


def test_a_reversing_car_backs_into_the_obstacle_when_only_its_front_is_protected(
        monkeypatch: pytest.MonkeyPatch) -> None:
    scene = resolve_scene("human_walks_back")
    assert scene.human is not None
    human = scene.human.model_copy(update={"position": (-22.0, 0.0),
                                           "waypoints": ((-40.0, 0.0),)})
    world = sim.build_world(scene.with_updates(human=human, obstacles=[
        {"position": (-50.0, 0.5), "q": 5.0, "radius": 1.0, "circulation": 0.0}]))
    monkeypatch.setattr(sim, "leading_point", lambda w, pose, gear: pose[:, :2])
    assert sim.summary(world, sim.simulate(world, 60.0, 0.02).final)["outcome"] == "collision"


@pytest.mark.parametrize("name", ["fig4_holonomic_go_round", "human_walks_back"])
def test_max_accel_limits_speed_changes(name: str) -> None:
    scene = resolve_scene(name)
    assert scene.robot is not None
    a = 0.2
    world = sim.build_world(scene.with_updates(
        robot=scene.robot.model_copy(update={"max_accel": a})))
    dt = 0.02
    res = sim.simulate(world, 40.0, dt, stop_when_done=False)
    vel = np.diff(res.pose[:, :2], axis=0) / dt
    if world.car is None:
        acc = np.hypot(*np.diff(vel, axis=0).T) / dt  # |dv/dt| of the holonomic robot
    else:
        s, v = sim.initial_state(world), [0.0]
        for _ in range(2000):
            s = sim.step(world, s, dt)
            v.append(float(s.inputs[0, 0]) * 0.4)  # signed speed r w_r
        acc = np.abs(np.diff(v)) / dt
        assert min(v) < -0.5, "it still reverses"
    assert acc.max() <= a * (1 + 1e-9)
    free = sim.build_world(scene)
    vel0 = np.diff(sim.simulate(free, 40.0, dt, stop_when_done=False).pose[:, :2], axis=0) / dt
    assert (np.hypot(*np.diff(vel0, axis=0).T) / dt).max() > 5 * a, "without it: jumps"


# --- what a stuck robot is stuck at (issue 9 item 5) -----------------------------------------

def test_stuck_kind_saddle_for_the_trapped_fig4_scene() -> None:
    world = _world("fig4_holonomic_trapped_kt0")
    out = sim.summary(world, sim.simulate(world, 30.0, 0.01).final)
    assert out["outcome"] == "stuck" and out["stuck_kind"] == "saddle"
    assert out["goal_miss"] == pytest.approx(1.0 + 0.6407, abs=1e-3)


def test_stuck_kind_trap_at_the_edge_of_the_sensor_range() -> None:
    from tests.test_sensed import wall_scene

    world = sim.build_world(wall_scene())
    out = sim.summary(world, sim.simulate(world, 30.0, 0.01).final)
    assert out["stuck_kind"] == "trap"
    assert out["goal_miss"] == pytest.approx(2.296, abs=1e-3)


def test_stuck_kind_short_of_goal_when_an_obstacle_shifts_the_goal_node() -> None:
    from qhcore.sensed import SensedField

    scene = resolve_scene("fig4_holonomic_go_round")
    scene = scene.with_updates(obstacles=[*scene.obstacles, {
        "position": (0.3, 1.0), "q": 0.1, "radius": 0.03, "circulation": 0.0}])
    world = sim.build_world(scene)
    out = sim.summary(world, sim.simulate(world, 40.0, 0.01).final)
    node = SensedField.from_world(world).goal_node()
    assert node is not None and world.goal is not None and world.goal_radius is not None
    miss = math.dist(node, world.goal)
    assert miss > world.goal_radius
    assert out["outcome"] == "stuck" and out["stuck_kind"] == "short_of_goal"
    assert out["goal_miss"] == pytest.approx(miss, abs=1e-9)
    assert math.dist(out["final_position"], node) < 1e-3
    # Every obstacle sensed (no range limit): the vortices shift it about 0.3 (DESIGN.md).
    assert scene.robot is not None
    blind = sim.build_world(resolve_scene("fig4_holonomic_go_round").with_updates(
        robot=scene.robot.model_copy(update={"sensor_range": None})), k_t=0.5)
    out = sim.summary(blind, sim.simulate(blind, 30.0, 0.01).final)
    assert out["stuck_kind"] == "short_of_goal"
    assert out["goal_miss"] == pytest.approx(0.295, abs=2e-3)


def test_stuck_kinds_is_vectorised_over_robots() -> None:
    from tests.test_sensed import wall_scene

    world = sim.build_world(wall_scene())
    starts = np.array([[0.0, -2.0], [0.0, -1.5], [2.5, -2.0], [0.0, -2.5]])
    state = sim.initial_state(world, starts)
    for _ in range(3000):
        state = sim.step(world, state, 0.01)
    kinds = sim.stuck_kinds(world, state)
    names = kinds.names()
    assert names == ["trap", "trap", None, "trap"]
    assert sim.STATUS_NAMES[state.outcome[2]] == "reached_goal"
    np.testing.assert_allclose(kinds.equilibrium[[0, 1, 3]], np.broadcast_to(
        kinds.equilibrium[0], (3, 2)), atol=1e-9)
    assert np.isnan(kinds.goal_miss[2]) and kinds.code.dtype == np.int8
    assert sim.summary(world, state, 2)["stuck_kind"] is None


def test_no_stuck_kind_when_not_stuck_and_in_human_runs(
        fig6: tuple[sim.World, sim.RunResult]) -> None:
    world, res = fig6
    out = sim.summary(world, res.final)
    assert out["stuck_kind"] is None and out["goal_miss"] is None


# --- sensor noise (issue 11 item 4) ----------------------------------------------------------

def _noisy(name: str, sigma: float, seed: int = 0) -> sim.World:
    scene = resolve_scene(name)
    assert scene.robot is not None
    return sim.build_world(scene.with_updates(
        robot=scene.robot.model_copy(update={"sensor_noise": sigma})), seed=seed)


def test_zero_noise_is_todays_run_exactly() -> None:
    # Recorded with the code before sensor noise existed (commit 33913be).
    res = sim.simulate(_noisy("fig4_holonomic_go_round", 0.0, seed=123), 30.0, 0.01)
    assert res.final.pose[0].tolist() == [0.0005706781378127039, 0.9995807233443023,
                                          2.5079563204554107, 0.0]
    assert len(res.t) == 1145 and float(res.pose[:, :2].sum()) == 273.6573430807065
    res = sim.simulate(_noisy("fig4_holonomic_trapped_kt0", 0.0), 20.0, 0.01)
    assert res.final.pose[0].tolist() == [0.0, -0.6406909780221274, 1.5707963267948966, 0.0]
    assert float(res.pose[:, :2].sum()) == -1433.4507774571762
    bm = sim.basin_map(_noisy("fig4_holonomic_go_round", 0.0).with_(k_t=0.0), 6, 8.0, 0.02)
    assert bm.outcome.tolist() == [[4] * 6, [4] * 6, [4, 1, 4, 4, 1, 4]] + [[1] * 6] * 3


def test_same_seed_same_run_different_seeds_differ() -> None:
    a = sim.simulate(_noisy("fig4_holonomic_go_round", 0.02, seed=7), 10.0, 0.01)
    b = sim.simulate(_noisy("fig4_holonomic_go_round", 0.02, seed=7), 10.0, 0.01)
    c = sim.simulate(_noisy("fig4_holonomic_go_round", 0.02, seed=8), 10.0, 0.01)
    assert np.array_equal(a.pose, b.pose)
    assert not np.array_equal(a.pose, c.pose)
    clean = sim.simulate(_world("fig4_holonomic_go_round"), 10.0, 0.01)
    assert 1e-4 < np.abs(a.pose[:, :2] - clean.pose[:, :2]).max() < 0.2
    # The scene's own seed is used unless overridden.
    scene = resolve_scene("fig4_holonomic_go_round")
    assert scene.robot is not None and scene.simulation is not None
    seeded = scene.with_updates(
        robot=scene.robot.model_copy(update={"sensor_noise": 0.02}),
        simulation=scene.simulation.model_copy(update={"seed": 7}))
    assert sim.build_world(seeded).seed == 7 and sim.build_world(seeded, seed=3).seed == 3
    d = sim.simulate(sim.build_world(seeded), 10.0, 0.01)
    assert np.array_equal(a.pose, d.pose)


def test_noise_statistics_and_what_is_noisy() -> None:
    sigma = 0.05
    z = rb.sensor_noise(11, np.arange(200), 0, 10, sigma)
    zs = np.concatenate([z] + [rb.sensor_noise(11, np.arange(200), k, 10, sigma)
                               for k in range(1, 25)])
    assert zs.shape == (25 * 200, 10, 2)
    assert zs.std() == pytest.approx(sigma, rel=0.02) and abs(zs.mean()) < 0.01 * sigma
    assert abs(np.corrcoef(zs[:, 0, 0], zs[:, 0, 1])[0, 1]) < 0.05
    assert abs(np.corrcoef(zs[:, 0, 0], zs[:, 1, 0])[0, 1]) < 0.05
    # In a human run the last seen position is the sensed one: true position + noise.
    world = _noisy("human_walks_back", 0.3, seed=5)
    s = sim.initial_state(world)
    errs = []
    for _ in range(400):
        assert s.human is not None
        h_true = s.human.position
        s = sim.step(world, s, 0.02)
        assert s.detected[0]
        errs.append(s.last_seen[0] - h_true)
    err = np.array(errs)
    assert err.std() == pytest.approx(0.3, rel=0.1)
    np.testing.assert_allclose(err[0], rb.sensor_noise(5, [0], 0, 1, 0.3)[0, 0], atol=1e-12)
    # ... while distances and collisions use the true positions.
    assert s.human is not None
    assert s.distance_min[0] <= sim.body_distance(world, s.pose, s.human.position)[0]


def test_a_robots_noise_does_not_depend_on_the_others() -> None:
    world = _noisy("fig4_holonomic_trapped_kt0", 0.01, seed=2)
    starts = np.array([[0.0, -1.5], [0.5, -1.5], [-0.5, -1.8], [1.0, -1.0]])
    together = sim.initial_state(world, starts)
    alone = sim.select(sim.initial_state(world, starts), np.array([2]))
    for _ in range(300):
        together = sim.step(world, together, 0.01)
        alone = sim.step(world, alone, 0.01)
    assert np.array_equal(together.pose[2], alone.pose[0])
    # The stream is the robot's id's: the same start as robot 0 (id 0) runs differently.
    other = sim.initial_state(world, starts[[2]])
    for _ in range(300):
        other = sim.step(world, other, 0.01)
    assert not np.array_equal(other.pose[0], alone.pose[0])


def test_noisy_basin_does_not_depend_on_the_chunk_size() -> None:
    world = _noisy("fig4_holonomic_trapped_kt0", 0.02, seed=9)
    a = sim.basin_map(world, 5, 20.0, 0.02, chunk=7)
    b = sim.basin_map(world, 5, 20.0, 0.02, chunk=50)
    c = sim.basin_map(world, 5, 20.0, 0.02, chunk=500)
    assert np.array_equal(a.outcome, b.outcome) and np.array_equal(a.outcome, c.outcome)
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_array_equal(a.time, c.time)
    # The noise shakes the robot on the axis off the saddle: no longer stuck.
    clean = sim.basin_map(_world("fig4_holonomic_trapped_kt0"), 5, 20.0, 0.02)
    assert sim.STATUS_NAMES[clean.outcome[0, 2]] == "stuck"
    assert sim.STATUS_NAMES[a.outcome[0, 2]] != "stuck"


def test_noisy_basin_does_not_depend_on_the_robot_batches() -> None:
    # batches bound the memory of a large map (robots x obstacles); each robot keeps its
    # own noise and the human its walk, so the map is the same
    world = _noisy("fig6_car_follows_human", 0.05, seed=3)
    one = sim.basin_map(world, 4, 3.0, 0.02, batch=10_000)
    fractions: list[float] = []
    batched = sim.basin_map(world, 4, 3.0, 0.02, batch=5, progress=fractions.append)
    np.testing.assert_array_equal(one.outcome, batched.outcome)
    np.testing.assert_array_equal(one.time, batched.time)
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert sim.BASIN_BATCH_TERMS // (world.field.n_obstacles + 1) >= 1000


def test_simulate_reports_progress_and_keeps_the_same_trajectory() -> None:
    world = _world("fig4_holonomic_trapped_kt0")
    fractions: list[float] = []
    a = sim.simulate(world, 25.0, 0.01, progress=fractions.append)
    assert fractions == [k * sim.PROGRESS_STEPS / 2500 for k in range(1, 3)]
    b = sim.simulate(world, 25.0, 0.01)
    assert len(a.t) == 2501 and a.t.dtype == np.float64 and a.pose.shape == (2501, 4)
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.speed, b.speed)
