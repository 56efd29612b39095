"""Robots: sensing weights, footprints, the car's kinematics (eq. 6), R_min (eq. 7), controller."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage, optimize

from qhcore import robots as rb
from qhcore import sim
from qhcore.field import CompiledField, clearance, inside_obstacles
from qhcore.scene import resolve_scene


def _car(**kw: float) -> rb.CarParams:
    base = dict(wheelbase=5.0, track=2.0, wheel_radius=0.4,
                max_steer_rad=math.asin(5.0 / 17.5), max_steer_rate_rad=math.radians(30.0),
                max_speed=3.0, steer_gain=4.0)
    base.update(kw)
    return rb.CarParams(**base)  # type: ignore[arg-type]


# --- sensing -------------------------------------------------------------------------------

def test_sensor_weight_fade_is_c1_and_hard_cutoff_is_a_step() -> None:
    R, f = 1.0, 0.2
    d = np.linspace(0.0, 1.2, 1201)
    w = rb.sensor_weight(d, R, f)
    assert np.all(w[d <= R - f] == 1.0) and np.all(w[d >= R] == 0.0)
    assert np.all(np.diff(w) <= 1e-15), "the weight falls monotonically with distance"
    slope = np.gradient(w, d)
    # C1: the slope is 0 at both edges of the band, and at most 1.5 / f in the middle.
    assert abs(slope[np.searchsorted(d, R - f)]) < 0.05 and abs(slope[np.searchsorted(d, R)]) < 0.05
    assert slope.min() == pytest.approx(-1.5 / f, rel=1e-2)
    assert rb.sensor_weight(np.array([0.99, 1.0, 1.01]), R, 0.0).tolist() == [1.0, 1.0, 0.0]
    assert rb.sensor_weight(np.array([1e9]), math.inf, 0.0).tolist() == [1.0]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(0.01, 0.5),
                          st.booleans()), min_size=1, max_size=4),
       st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=20))
def test_surface_distance_matches_sampled_boundaries(obs: list, pts: list) -> None:
    f = CompiledField(centres=np.array([o[:2] for o in obs]), q=np.ones(len(obs)),
                      circulation=np.ones(len(obs)), radii=np.array([o[2] for o in obs]),
                      square=np.array([o[3] for o in obs]))
    p = np.array(pts)
    d = rb.surface_distance(f.centres, f.radii, f.square, p)
    assert d.shape == (len(pts), len(obs))
    # Reference: the distance to 4000 points sampled on each body's boundary (outside only).
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    for i, (cx, cy, r, is_square) in enumerate(obs):
        ring = np.stack((np.cos(t), np.sin(t)), -1)
        if is_square:
            ring = ring / np.abs(ring).max(-1, keepdims=True)  # the unit square's boundary
        boundary = np.array([cx, cy]) + r * ring
        ref = np.hypot(*(p[:, None, :] - boundary).transpose(2, 0, 1)).min(-1)
        outside = d[:, i] > 0
        np.testing.assert_allclose(d[outside, i], ref[outside], atol=2e-3 * r + 1e-12)
    np.testing.assert_allclose(d.min(-1), clearance(f, p), atol=1e-12)
    assert np.array_equal(d.min(-1) < 0, inside_obstacles(f, p))


def test_cap_speed() -> None:
    v = np.array([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]])
    out = rb.cap_speed(v, 1.0)
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]])


def _sensed_equilibria(world: sim.World) -> list[tuple[np.ndarray, np.ndarray]]:
    """Zeros of the sensed field in the bounds with the eigenvalues of their Jacobian."""
    (x0, y0), (x1, y1) = world.bounds
    xs, ys = np.linspace(x0, x1, 151), np.linspace(y0, y1, 176)
    grid = np.stack(np.meshgrid(xs, ys), -1)
    sp = np.linalg.norm(sim.sensed_velocity(world, grid), axis=-1)
    seeds = grid[(sp == ndimage.minimum_filter(sp, size=5))
                 & ~inside_obstacles(world.field, grid, 0.01)]
    found: list[tuple[np.ndarray, np.ndarray]] = []
    for p0 in seeds:
        sol = optimize.root(lambda p: sim.sensed_velocity(world, p), p0, tol=1e-13)
        if not sol.success or np.linalg.norm(sim.sensed_velocity(world, sol.x)) > 1e-9:
            continue
        if any(np.linalg.norm(sol.x - q) < 1e-6 for q, _ in found):
            continue
        h = 1e-6
        jac = np.stack([(sim.sensed_velocity(world, sol.x + h * e)
                         - sim.sensed_velocity(world, sol.x - h * e)) / (2 * h)
                        for e in np.eye(2)], axis=-1)
        found.append((sol.x, np.linalg.eigvals(jac)))
    return found


@pytest.mark.parametrize("k_t", [0.0, 0.5, 1.0])
def test_fade_makes_no_local_minimum_only_the_goal_is_stable(k_t: float) -> None:
    """The default scene's sensed field (obstacles faded at the range's edge): its only
    stable equilibrium is exactly at the goal; every other zero (including those the fade
    band makes) is a saddle, so no robot can come to rest anywhere but the goal."""
    world = sim.build_world(resolve_scene("fig4_holonomic_go_round"), k_t=k_t)
    eq = _sensed_equilibria(world)
    stable = [p for p, ev in eq if np.all(ev.real < 0)]
    assert len(stable) == 1
    np.testing.assert_allclose(stable[0], world.goal, atol=1e-9)
    for p, ev in eq:
        if not np.all(ev.real < 0):
            assert ev.real.min() < 0 < ev.real.max(), f"{p} is not a saddle: {ev}"


# --- the car: eq. 6 and 7 ------------------------------------------------------------------

def test_eq7_gives_18_5_for_the_fig6_scene() -> None:
    scene = resolve_scene("fig6_car_follows_human")
    world = sim.build_world(scene)
    assert world.r_min == pytest.approx(18.5, abs=1e-9)
    assert scene.robot is not None and scene.robot.sensor_range == pytest.approx(world.r_min)
    assert rb.r_min(2.0, 1.0, math.radians(30.0)) == pytest.approx(4.5)


def test_kinematics_is_eq6() -> None:
    p = _car()
    pose = np.array([[1.0, 2.0, 0.3, 0.1]])
    d = rb.car_kinematics(pose, np.array([5.0]), np.array([0.2]), p)
    v = 0.4 * 5.0
    np.testing.assert_allclose(d[0], [v * math.cos(0.4), v * math.sin(0.4),
                                      v * math.sin(0.1) / 5.0, 0.2])
    # One small step of car_advance agrees with eq. 6 to first order.
    dt = 1e-5
    new = rb.car_advance(pose, np.array([5.0]), np.array([0.0]), p, dt)
    np.testing.assert_allclose((new - pose)[0] / dt, d[0] * [1, 1, 1, 0], rtol=1e-4, atol=1e-9)


@pytest.mark.parametrize("dt", [0.005, 0.05, 0.5])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_full_lock_front_wheel_circle_has_radius_l_over_sin(dt: float, sign: float) -> None:
    p = _car()
    pose = np.array([[0.0, 0.0, 0.0, sign * p.max_steer_rad]])
    pts = []
    for _ in range(int(40.0 / dt)):
        pose = rb.car_advance(pose, np.array([2.0 / p.wheel_radius]), np.zeros(1), p, dt)
        pts.append(pose[0].copy())
    traj = np.array(pts)
    # Fit a circle x^2 + y^2 + a x + b y + c = 0 through the front-wheel centres.
    a_mat = np.column_stack((traj[:, 0], traj[:, 1], np.ones(len(traj))))
    sol = np.linalg.lstsq(a_mat, -(traj[:, 0] ** 2 + traj[:, 1] ** 2), rcond=None)[0]
    centre = -0.5 * sol[:2]
    radius = math.sqrt(centre @ centre - sol[2])
    r0 = p.wheelbase / math.sin(p.max_steer_rad)
    assert radius == pytest.approx(r0, rel=1e-9)
    assert sign * centre[1] > 0, "turns left for phi > 0, right for phi < 0"
    # The outer front wheel sits d/2 outside the front-wheel centre along the front axle:
    # its radius is R_min of eq. 7 up to the paper's approximation (exact value
    # sqrt((R_rear + d/2)^2 + l^2), within 0.3 % here).
    normal = np.column_stack((-np.sin(traj[:, 2]), np.cos(traj[:, 2])))
    outer = traj[:, :2] - sign * 0.5 * p.track * normal
    r_outer = np.hypot(*(outer - centre).T)
    assert np.ptp(r_outer) < 1e-6
    assert r_outer[0] == pytest.approx(p.r_min, rel=3e-3)
    assert r_outer[0] < p.r_min


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), min_size=5, max_size=60),
       st.sampled_from([0.005, 0.02, 0.1]))
def test_controller_keeps_every_limit(commands: list, dt: float) -> None:
    p = _car()
    pose = np.array([[0.0, 0.0, 0.5, 0.0]])
    gear = np.ones(1)
    for u in commands:
        w_r, w, gear = rb.car_controller(pose, gear, np.array([u]), p, dt)
        assert abs(w_r[0]) * p.wheel_radius <= p.max_speed + 1e-12
        assert abs(w[0]) <= p.max_steer_rate_rad + 1e-12
        pose = rb.car_advance(pose, w_r, w, p, dt)
        assert abs(pose[0, 3]) <= p.max_steer_rad + 1e-12
        assert np.all(np.isfinite(pose))


def test_controller_drives_towards_the_command_and_reverses_when_it_points_behind() -> None:
    p = _car()
    pose = np.array([[0.0, 0.0, 0.0, 0.0]] * 3)
    cmd = np.array([[2.0, 0.0], [0.0, 2.0], [-2.0, 0.1]])
    w_r, w, gear = rb.car_controller(pose, np.ones(3), cmd, p, 0.01)
    assert gear.tolist() == [1.0, 1.0, -1.0]
    assert w_r[0] * p.wheel_radius == pytest.approx(2.0)  # straight ahead at full command
    assert w[0] == 0.0
    assert w[1] > 0, "a command to the left steers left"
    assert w_r[2] < 0, "a command behind the car makes it back up"
    # Reverse: to swing the rear to the left (+y) the wheels turn left too (phi > 0).
    assert w[2] > 0
    # Hysteresis: at 95 deg a reversing car keeps reversing, a forward car keeps going.
    side = np.array([[math.cos(math.radians(95)), math.sin(math.radians(95))]] * 2)
    _, _, g = rb.car_controller(pose[:2], np.array([1.0, -1.0]), side, p, 0.01)
    assert g.tolist() == [1.0, -1.0]


def test_reversing_towards_a_point_behind_is_stable() -> None:
    """A car backing up to a target behind and to the side lines its rear up with it."""
    p = _car()
    pose = np.array([[0.0, 0.0, 0.0, 0.0]])
    gear = np.ones(1)
    target = np.array([-25.0, 5.0])
    for _ in range(3000):
        u = rb.cap_speed((target - pose[:, :2]) * 0.2, 1.0)
        w_r, w, gear = rb.car_controller(pose, gear, u, p, 0.01)
        pose = rb.car_advance(pose, w_r, w, p, 0.01)
    assert gear[0] == -1.0
    assert np.hypot(*(pose[0, :2] - target)) < 3.0
    assert abs(rb.wrap_angle(pose[0, 2])) < math.radians(45), "still facing away: it backed up"


# --- the car's footprint: body and wheels as rectangles, exact distances --------------------

def test_default_footprint_is_the_drawn_car() -> None:
    """Defaults = app/sandbox/layers/robot.py's car: body 1.3 l x 0.8 d centred 0.5 l behind the
    front-wheel centre; wheels 2 r x 0.4 r at (0, +-d/2) and (-l, +-d/2); front ones steered."""
    p = _car()  # l = 5, d = 2, r = 0.4
    phi = 0.3
    rects = rb.car_footprint(np.array([[10.0, 1.0, math.pi / 2, phi]]), p)
    assert rects.centre.shape == (1, 5, 2) and rects.half.shape == (5, 2)
    np.testing.assert_allclose(rects.half, [[3.25, 0.8]] + [[0.4, 0.08]] * 4)
    # Heading +y: car frame (x fwd, y left) -> world (-y_car, x_car) + (10, 1).
    np.testing.assert_allclose(rects.centre[0], [[10.0, -1.5], [9.0, 1.0], [11.0, 1.0],
                                                 [9.0, -4.0], [11.0, -4.0]], atol=1e-12)
    ang = np.arctan2(rects.axis[0, :, 1], rects.axis[0, :, 0])
    np.testing.assert_allclose(ang, [math.pi / 2, math.pi / 2 + phi, math.pi / 2 + phi,
                                     math.pi / 2, math.pi / 2])
    # Bumpers 0.15 l beyond each axle.
    corners = rects.corners[0, 0]
    assert corners[:, 1].max() == pytest.approx(1.0 + 0.75)
    assert corners[:, 1].min() == pytest.approx(1.0 - 5.75)
    assert p.rear_bumper == pytest.approx(5.75)
    # Keys override the defaults.
    q = _car(front_overhang=1.0, rear_overhang=0.0, body_width=1.0, wheel_width=0.3)
    c, size = rb.car_local_rects(q)
    np.testing.assert_allclose(c[0], [-2.0, 0.0])
    np.testing.assert_allclose(size[0], [6.0, 1.0])
    np.testing.assert_allclose(size[1], [0.8, 0.3])


def _rect(cx: float, cy: float, ang: float, hl: float, hw: float) -> rb.Rects:
    return rb.Rects(centre=np.array([[[cx, cy]]]),
                    axis=np.array([[[math.cos(ang), math.sin(ang)]]]), half=np.array([[hl, hw]]))


def test_rectangle_distances_closed_form() -> None:
    s2 = math.sqrt(2.0)
    r = _rect(0.0, 0.0, 0.0, 1.0, 0.5)
    # Circles: off a side, off a corner, overlapping a side.
    d = rb.footprint_distance(r, [[3.0, 0.0], [2.0, 2.0], [0.0, 0.7]], [0.5, 0.5, 0.3],
                              [False, False, False])[0, 0]
    np.testing.assert_allclose(d, [1.5, math.hypot(1.0, 1.5) - 0.5, -0.1], atol=1e-12)
    # Squares (axis-aligned, half side 1 at the origin) against rectangles:
    sq = ([[0.0, 0.0]], [1.0])
    # side to side, apart and overlapping (penetration 0.2 along x)
    assert rb.rect_square_distance(_rect(3.0, 0.0, 0.0, 1.0, 0.5), *sq)[0, 0, 0] == (
        pytest.approx(1.0))
    assert rb.rect_square_distance(_rect(1.8, 0.3, 0.0, 1.0, 0.5), *sq)[0, 0, 0] == (
        pytest.approx(-0.2))
    # a corner of the rectangle (turned 45 deg) to the square's side: 2 - 1.5 / sqrt(2)
    assert rb.rect_square_distance(_rect(3.0, 0.0, math.pi / 4, 1.0, 0.5), *sq)[0, 0, 0] == (
        pytest.approx(2.0 - 1.5 / s2))
    # the square's corner (1, 1) to the rectangle's long side (across the diagonal)
    d = rb.rect_square_distance(_rect(2.0, 2.0, 3 * math.pi / 4, 2.0, 0.25), *sq)[0, 0, 0]
    assert d == pytest.approx(s2 * (2.0 - 1.0) - 0.25)
    # corner to corner, both axis-aligned, apart diagonally
    d = rb.rect_square_distance(_rect(1.0 + 1.0 + 0.3, 1.0 + 0.5 + 0.4, 0.0, 1.0, 0.5), *sq)
    assert d[0, 0, 0] == pytest.approx(0.5)
    # a square deep inside a long rectangle: it must move 1 + 0.5 sideways (or 3 along)
    d = rb.rect_square_distance(_rect(0.0, 0.0, 0.0, 4.0, 0.5), [[0.5, 0.0]], [0.2])
    assert d[0, 0, 0] == pytest.approx(-(0.5 + 0.2))
    # a point inside: minus the depth to the nearest side
    assert rb.rect_point_distance(r, [[0.9, 0.1]])[0, 0, 0] == pytest.approx(-0.1)


def _polygon_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Brute force: the gap between two polygons (corners (4, 2)) from densely sampled
    boundaries (only used for shapes that are apart)."""
    t = np.linspace(0.0, 1.0, 400, endpoint=False)[:, None]

    def boundary(c: np.ndarray) -> np.ndarray:
        return np.concatenate([c[i] + t * (c[(i + 1) % 4] - c[i]) for i in range(4)])

    pa, pb = boundary(a), boundary(b)
    return float(np.sqrt(((pa[:, None, :] - pb[None, :, :]) ** 2).sum(-1)).min())


@settings(max_examples=60, deadline=None)
@given(st.floats(-4, 4), st.floats(-4, 4), st.floats(-math.pi, math.pi), st.floats(0.1, 2),
       st.floats(0.05, 1), st.floats(0.1, 1.5))
def test_rectangle_square_distance_matches_sampled_boundaries(
        x: float, y: float, ang: float, hl: float, hw: float, hs: float) -> None:
    r = _rect(x, y, ang, hl, hw)
    d = float(rb.rect_square_distance(r, [[0.0, 0.0]], [hs])[0, 0, 0])
    square = hs * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    if d > 0:
        assert d == pytest.approx(_polygon_distance(r.corners[0, 0], square), abs=2e-2 * hs)
    else:
        # Overlapping: moving the square by -d (plus a hair) along the best axis separates
        # them, moving it by less than -d along any of the four axes does not.
        u = r.axis[0, 0]
        axes = [u, np.array([-u[1], u[0]]), np.array([1.0, 0.0]), np.array([0.0, 1.0])]
        def apart(shift: np.ndarray) -> bool:
            return float(rb.rect_square_distance(r, [shift], [hs])[0, 0, 0]) > 0
        assert any(apart(sgn * (-d + 1e-6) * ax) for ax in axes for sgn in (1, -1))
        if -d > 1e-6:
            assert not any(apart(sgn * (-d * 0.999) * ax) for ax in axes for sgn in (1, -1))


def test_footprint_distance_is_vectorised_over_robots_parts_and_obstacles() -> None:
    p = _car()
    poses = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 0.5, 0.2], [-3.0, 1.0, 2.0, -0.2]])
    centres = np.array([[4.0, 0.0], [-8.0, 1.0], [0.0, 3.0]])
    radii, square = np.array([0.5, 1.0, 0.3]), np.array([False, True, True])
    d = rb.footprint_distance(rb.car_footprint(poses, p), centres, radii, square)
    assert d.shape == (3, 5, 3)
    for m in range(3):
        one = rb.car_footprint(poses[m:m + 1], p)
        for n in range(3):
            np.testing.assert_array_equal(
                d[m, :, n], rb.footprint_distance(one, centres[n:n + 1], radii[n:n + 1],
                                                  square[n:n + 1])[0, :, 0])
