"""The field engine: v = -grad Phi, the analytic Jacobian, Ein, superposition, batch shapes."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from qhcore.field import (
    compile_field,
    ein,
    grid_points,
    human_band,
    inside_obstacles,
    jacobian,
    potential,
    sample_grid,
    singular_points,
    speed,
    velocity,
)
from qhcore.scene import parse_scene

BOUNDS = [[-2.0, -2.0], [2.0, 2.0]]


def make(obstacles: list[dict[str, Any]], *, goal: dict[str, Any] | None = None,
         k_t: float = 0.0, u: float = 0.0, angle: float = 0.0) -> Any:
    data: dict[str, Any] = {"name": "t", "bounds": BOUNDS, "obstacles": obstacles,
                            "field": {"k_t": k_t, "uniform_speed": u, "uniform_angle_deg": angle}}
    if goal is not None:
        data["goal"] = goal
    return compile_field(parse_scene(data))


OBSTACLES = [
    {"position": [-0.4, 0.1], "q": 0.7, "circulation": 1.0, "radius": 0.05},
    {"position": [0.5, -0.3], "q": -0.3, "circulation": -0.5, "radius": 0.05, "shape": "square"},
    {"position": [0.1, 0.6], "q": 0.2, "circulation": 2.0, "radius": 0.0},
]
QUASI: dict[str, Any] = {"position": [0.2, 1.1], "model": "quasi-harmonic", "k_g": 1.3, "k": 3.0}
HARMONIC: dict[str, Any] = {"position": [0.2, 1.1], "model": "harmonic", "k_g": 1.3}
# Points well away from every singular point (obstacle centres, the goal) but including
# points near the quasi-harmonic goal, where its term changes shape.
POINTS = np.array([[0.0, 0.0], [1.3, -1.1], [-1.2, 0.9], [0.21, 1.09], [0.25, 1.2],
                   [0.6, 0.6], [-0.7, -1.5], [0.2, 1.1 + 1e-4]])


def fd_gradient(fn: Any, p: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of a scalar function: (..., 2)."""
    ex = np.array([h, 0.0])
    ey = np.array([0.0, h])
    return np.stack(((fn(p + ex) - fn(p - ex)) / (2 * h), (fn(p + ey) - fn(p - ey)) / (2 * h)),
                    axis=-1)


@pytest.mark.parametrize("goal", [QUASI, HARMONIC, None], ids=["quasi", "harmonic", "no-goal"])
def test_velocity_is_minus_grad_phi_without_vortex(goal: dict[str, Any] | None) -> None:
    f = make(OBSTACLES, goal=goal, k_t=0.0, u=0.4, angle=35.0)
    pts = POINTS[np.hypot(*(POINTS - [0.2, 1.1]).T) > 0.05] if goal is HARMONIC else POINTS
    v = velocity(f, pts)
    grad = fd_gradient(lambda p: potential(f, p), pts)
    np.testing.assert_allclose(v, -grad, rtol=1e-6, atol=1e-7)


def test_minus_grad_phi_fails_with_vortex() -> None:
    """The vortex part is not in Phi: a guard that the test above can fail."""
    f = make(OBSTACLES, k_t=1.0)
    v = velocity(f, POINTS[:3])
    grad = fd_gradient(lambda p: potential(f, p), POINTS[:3])
    assert np.abs(v + grad).max() > 1e-2


@pytest.mark.parametrize("goal", [QUASI, HARMONIC], ids=["quasi", "harmonic"])
def test_analytic_jacobian_matches_finite_differences(goal: dict[str, Any]) -> None:
    f = make(OBSTACLES, goal=goal, k_t=0.8, u=0.3, angle=-20.0)
    pts = POINTS[:-1]
    if goal is HARMONIC:  # central differences lose accuracy next to the 1/r singularity
        pts = pts[np.hypot(*(pts - [0.2, 1.1]).T) > 0.05]
    h = 1e-6
    jac = jacobian(f, pts)
    for j, e in enumerate(np.eye(2) * h):
        col = (velocity(f, pts + e) - velocity(f, pts - e)) / (2 * h)
        np.testing.assert_allclose(jac[..., :, j], col, rtol=1e-6, atol=1e-6)


def test_jacobian_at_quasi_goal_is_minus_kg_k() -> None:
    f = make([], goal=QUASI)
    np.testing.assert_allclose(jacobian(f, np.array(QUASI["position"])),
                               -QUASI["k_g"] * QUASI["k"] * np.eye(2), rtol=1e-12)
    np.testing.assert_allclose(velocity(f, np.array(QUASI["position"])), [0.0, 0.0], atol=1e-15)


def test_paper_velocity_values() -> None:
    """Eq. 3/4 written out by hand at one point (q = 1, k_g = 1, k_t = 1, goal (0, 1))."""
    f = make([{"position": [-0.1, 0.0]}, {"position": [0.1, 0.0]}], k_t=1.0,
             goal={"position": [0.0, 1.0], "model": "harmonic"})
    x, y = 0.3, -0.2
    vx = ((x + 0.1) / ((x + 0.1) ** 2 + y**2) + (x - 0.1) / ((x - 0.1) ** 2 + y**2)
          - x / (x**2 + (y - 1) ** 2) - y / ((x + 0.1) ** 2 + y**2) - y / ((x - 0.1) ** 2 + y**2))
    vy = (y / ((x + 0.1) ** 2 + y**2) + y / ((x - 0.1) ** 2 + y**2)
          - (y - 1) / (x**2 + (y - 1) ** 2) + (x + 0.1) / ((x + 0.1) ** 2 + y**2)
          + (x - 0.1) / ((x - 0.1) ** 2 + y**2))
    np.testing.assert_allclose(velocity(f, np.array([x, y])), [vx, vy], rtol=1e-13)


@pytest.mark.parametrize("s", [0.0, 1e-8, 3e-3, 9.99e-3, 1e-2, 0.5, 1.0, 7.3, 40.0])
def test_ein_matches_quadrature(s: float) -> None:
    ref, _ = integrate.quad(lambda t: -math.expm1(-t) / t if t > 0 else 1.0, 0.0, s,
                            epsabs=1e-15, epsrel=1e-13)
    assert float(ein(s)) == pytest.approx(ref, rel=1e-12, abs=1e-15)


def test_float32_potential_lookup_table_agrees() -> None:
    f = make(OBSTACLES, goal=QUASI, u=0.2)
    _, _, pts = grid_points(((-2, -2), (2, 2)), 64, 64, np.float64)
    p64 = potential(f, pts)
    p32 = potential(f, pts.astype(np.float32))
    assert p32.dtype == np.float32
    np.testing.assert_allclose(p32, p64, rtol=1e-5, atol=1e-5)


def test_sample_grid_shapes_and_mask() -> None:
    f = make(OBSTACLES, goal=QUASI)
    g = sample_grid(f, ((-2, -2), (2, 2)), 30, 20)
    assert g.xs.shape == (30,) and g.ys.shape == (20,)
    assert g.velocity.shape == (20, 30, 2) and g.speed.shape == (20, 30)
    assert g.potential.shape == (20, 30) and g.inside.shape == (20, 30)
    assert g.velocity.dtype == np.float32
    np.testing.assert_allclose(g.speed, np.hypot(g.velocity[..., 0], g.velocity[..., 1]), rtol=1e-6)
    _, _, pts = grid_points(((-2, -2), (2, 2)), 30, 20, np.float64)
    np.testing.assert_array_equal(g.inside, inside_obstacles(f, pts))


def test_inside_obstacles_circle_square_margin() -> None:
    f = make([{"position": [0.0, 0.0], "radius": 0.1},
              {"position": [1.0, 0.0], "radius": 0.1, "shape": "square"}])
    pts = np.array([[0.09, 0.0], [0.11, 0.0], [1.09, 0.09], [1.11, 0.0], [1.12, 0.12]])
    assert inside_obstacles(f, pts).tolist() == [True, False, True, False, False]
    assert inside_obstacles(f, pts, margin=0.02).tolist() == [True, True, True, True, False]
    assert inside_obstacles(f, pts.astype(np.float32)).tolist() == [True, False, True, False,
                                                                    False]


def test_inside_obstacles_small_and_large_batches_agree() -> None:
    # Few points take one broadcast pass, many the per-obstacle loop: same answers.
    f = make([{"position": [0.0, 0.0], "radius": 0.3},
              {"position": [0.5, 0.5], "radius": 0.2, "shape": "square"},
              {"position": [-0.6, 0.4], "radius": 0.25}])
    pts = np.random.default_rng(3).uniform(-1, 1, (20000, 2))
    whole = inside_obstacles(f, pts)
    parts = np.concatenate([inside_obstacles(f, c) for c in np.array_split(pts, 400)])
    assert 0.1 < whole.mean() < 0.5
    np.testing.assert_array_equal(whole, parts)


# ----------------------------------------------------------------------------- properties

coord = st.floats(-1.5, 1.5, allow_nan=False)
obstacle = st.fixed_dictionaries({
    "position": st.tuples(coord, coord),
    "q": st.floats(-2, 2, allow_nan=False),
    "circulation": st.floats(-2, 2, allow_nan=False),
    "radius": st.floats(0, 0.2, allow_nan=False),
    "shape": st.sampled_from(["circle", "square"]),
})
points = st.lists(st.tuples(coord, coord), min_size=1, max_size=20).map(np.array)


@settings(max_examples=40, deadline=None)
@given(a=st.lists(obstacle, max_size=4), b=st.lists(obstacle, max_size=4), p=points,
       k_t=st.floats(-2, 2, allow_nan=False))
def test_superposition_is_linear(a: list[dict[str, Any]], b: list[dict[str, Any]],
                                 p: np.ndarray, k_t: float) -> None:
    fa, fb, fab = make(a, k_t=k_t), make(b, k_t=k_t), make(a + b, k_t=k_t)
    sing = np.concatenate((fa.centres, fb.centres)).reshape(-1, 2)
    if sing.size:
        p = p[np.min(np.hypot(*(p[:, None] - sing[None]).transpose(2, 0, 1)), axis=1) > 1e-3]
    vab, va, vb = velocity(fab, p), velocity(fa, p), velocity(fb, p)
    scale = 1.0 + np.abs(va).max(initial=0) + np.abs(vb).max(initial=0)
    np.testing.assert_allclose(vab, va + vb, atol=1e-12 * scale)
    np.testing.assert_allclose(potential(fab, p), potential(fa, p) + potential(fb, p),
                               atol=1e-9)
    np.testing.assert_allclose(jacobian(fab, p), jacobian(fa, p) + jacobian(fb, p),
                               atol=1e-9 * scale**2)


@settings(max_examples=25, deadline=None)
@given(obs=st.lists(obstacle, max_size=4), shape=st.sampled_from([(), (5,), (3, 4), (2, 1, 3)]),
       model=st.sampled_from(["quasi-harmonic", "harmonic"]), seed=st.integers(0, 2**16))
def test_any_batch_shape_and_dtype(obs: list[dict[str, Any]], shape: tuple[int, ...],
                                   model: str, seed: int) -> None:
    f = make(obs, goal={"position": [0.3, 1.7], "model": model, "k": 2.0}, k_t=0.7, u=0.2)
    rng = np.random.default_rng(seed)
    p = rng.uniform(-2, 2, (*shape, 2))
    v = velocity(f, p)
    assert v.shape == (*shape, 2) and v.dtype == np.float64
    assert potential(f, p).shape == shape and speed(f, p).shape == shape
    assert jacobian(f, p).shape == (*shape, 2, 2)
    assert inside_obstacles(f, p).shape == shape
    v32 = velocity(f, p.astype(np.float32))
    assert v32.dtype == np.float32 and v32.shape == v.shape
    flat = p.reshape(-1, 2)
    np.testing.assert_allclose(velocity(f, flat).reshape(v.shape), v, rtol=1e-15, atol=0)
    sing = singular_points(f)
    far = np.ones(shape, dtype=bool)
    if sing.size:
        far = np.min(np.linalg.norm(p[..., None, :] - sing, axis=-1), axis=-1) > 0.05
    scale = 1.0 + np.abs(v[far]).max(initial=0)
    np.testing.assert_allclose(v32[far], v[far], rtol=1e-4, atol=1e-5 * scale)
    np.testing.assert_allclose(potential(f, p.astype(np.float32))[far], potential(f, p)[far],
                               rtol=1e-4, atol=1e-4)


@settings(max_examples=40, deadline=None)
@given(obs=st.lists(obstacle, min_size=1, max_size=5), k_t=st.floats(-3, 3, allow_nan=False),
       model=st.sampled_from(["quasi-harmonic", "harmonic"]))
def test_finite_everywhere_including_singular_points(obs: list[dict[str, Any]], k_t: float,
                                                     model: str) -> None:
    goal = {"position": [1.9, 1.9], "model": model, "k": 5.0}
    try:
        f = make(obs, goal=goal, k_t=k_t, u=0.5)
    except ValueError:  # the goal fell inside a generated body: not this test's concern
        return
    p = np.concatenate((singular_points(f), f.centres, [[1.9, 1.9]],
                        grid_points(((-2, -2), (2, 2)), 9, 9, np.float64)[2].reshape(-1, 2)))
    for dtype in (np.float64, np.float32):
        q = p.astype(dtype)
        assert np.isfinite(velocity(f, q)).all()
        assert np.isfinite(potential(f, q)).all()
        assert np.isfinite(speed(f, q)).all()
    assert np.isfinite(jacobian(f, p)).all()


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_broadcast_and_inplace_obstacle_passes_agree(dtype: type[np.floating]) -> None:
    # A few points take the one-shot (P, N) broadcast; a large batch the in-place loop.
    f = make(OBSTACLES, goal=QUASI, k_t=0.8, u=0.3, angle=20.0)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-2, 2, size=(20000, 2)).astype(dtype)
    weight = rng.uniform(0, 1, size=(20000, len(OBSTACLES))).astype(dtype)
    big = velocity(f, pts, obstacle_weight=weight)
    small = np.concatenate([velocity(f, pts[i:i + 50], obstacle_weight=weight[i:i + 50])
                            for i in range(0, 20000, 50)])
    rtol = 1e-12 if dtype == np.float64 else 2e-5
    np.testing.assert_allclose(small, big, rtol=rtol, atol=rtol * np.abs(big).max())
    # The weight really scales obstacle i's terms: zero weight leaves goal + uniform flow.
    bare = make([], goal=QUASI, u=0.3, angle=20.0)
    np.testing.assert_allclose(velocity(f, pts[:40], obstacle_weight=0.0),
                               velocity(bare, pts[:40]), rtol=1e-5, atol=1e-6)


# ----------------------------------------------------------------------------- the human term

HUMAN: dict[str, Any] = {"position": [0.3, -0.2], "follow_distance": 1.0,
                         "safety_distance": 0.5, "attraction_gain": 2.0, "attraction_k": 3.0,
                         "repulsion": 0.4, "waypoints": [[1.5, 1.5]], "speed": 0.7}


def human_scene(obstacles: list[dict[str, Any]] | None = None, *, u: float = 0.0,
                angle: float = 0.0, k_t: float = 0.0, goal: dict[str, Any] | None = None,
                human: dict[str, Any] | None = None) -> Any:
    data: dict[str, Any] = {"name": "h", "bounds": BOUNDS, "obstacles": obstacles or [],
                            "field": {"k_t": k_t, "uniform_speed": u, "uniform_angle_deg": angle},
                            "human": human or HUMAN}
    if goal is not None:
        data["goal"] = goal
    return parse_scene(data)


# D_r = 0.5 + 0.25 * 0.5 = 0.625 and D_a = 1 - 0.25 * 0.5 = 0.875 round (0.3, -0.2): points in
# the source's disc, in the band, beyond D_a, and far away.
HUMAN_R = np.array([0.01, 0.2, 0.5, 0.7, 0.8, 0.9, 1.2, 1.7])
HUMAN_PTS = np.array([0.3, -0.2]) + HUMAN_R[:, None] * np.array([np.cos(0.7), np.sin(0.7)])


def test_human_term_is_human_command_without_v_human() -> None:
    from qhcore import human as hm

    scene = human_scene()
    f = compile_field(scene)
    assert f.human is not None and f.goal is None
    assert (f.human.inner, f.human.outer) == (0.625, 0.875) == human_band(1.0, 0.5)
    hp = hm.HumanParams.from_human(scene.human)
    rng = np.random.default_rng(5)
    p = np.concatenate((HUMAN_PTS, rng.uniform(-2, 2, (500, 2))))
    ref = hm.human_command(hp, p, np.array([0.3, -0.2]), np.array([0.5, -0.25]))
    ref -= np.array([0.5, -0.25])  # the shown field leaves the velocity matching out
    np.testing.assert_allclose(velocity(f, p), ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(velocity(f, p.astype(np.float32)), ref, rtol=2e-5, atol=2e-6)
    # Signs and sizes on the ray (e = (cos 0.7, sin 0.7) points away from the human):
    radial = velocity(f, HUMAN_PTS) @ np.array([np.cos(0.7), np.sin(0.7)])
    rho = HUMAN_R - 0.875
    attract = 2.0 * -np.expm1(-3.0 * rho**2) / rho
    np.testing.assert_allclose(radial[:3], 0.4 * (1 / HUMAN_R[:3] - 1 / 0.625), rtol=1e-12)
    assert np.all(radial[:3] > 0)  # inside D_r a source pushes away
    assert np.all(radial[3:5] == 0.0)  # the band: nothing
    np.testing.assert_allclose(radial[5:], -attract[5:], rtol=1e-12)  # beyond D_a: pulled in


def test_human_scene_drops_the_goal_and_build_world_drops_the_human() -> None:
    scene = human_scene(goal={"position": [1.5, 1.5]})
    f = compile_field(scene)
    assert f.goal is None and f.human is not None
    bare = compile_field(scene, include_human=False)  # what qhcore.sim.build_world compiles
    assert bare.human is None and bare.goal == (1.5, 1.5)
    # The goal is the human's destination, not the robot's: not in the shown field.
    np.testing.assert_array_equal(velocity(f, HUMAN_PTS), velocity(compile_field(human_scene()),
                                                                   HUMAN_PTS))
    assert np.abs(velocity(bare, HUMAN_PTS)).min() > 0  # the goal's pull, no band
    moved = compile_field(scene, human_position=(-1.0, 0.5))
    assert moved.human is not None and moved.human.position == (-1.0, 0.5)
    assert moved.human == f.human.at((-1.0, 0.5))
    np.testing.assert_allclose(velocity(moved, HUMAN_PTS + np.array([-1.3, 0.7])),
                               velocity(f, HUMAN_PTS), rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="human_position"):
        compile_field(parse_scene({"name": "x", "bounds": BOUNDS}), human_position=(0, 0))
    assert singular_points(f).tolist() == [[0.3, -0.2]]
    assert singular_points(bare).tolist() == []


def test_build_world_keeps_its_field() -> None:
    from qhcore.sim import build_world

    world = build_world(parse_scene({
        "name": "w", "bounds": BOUNDS, "goal": {"position": [1.5, 1.5]},
        "obstacles": [{"position": [0.0, 0.5], "q": 0.3}], "robot": {"position": [-1, -1]},
        "human": HUMAN}))
    assert world.field.human is None and world.field.goal is None
    np.testing.assert_allclose(world.field.q, [0.3])


@pytest.mark.parametrize("extra", [False, True], ids=["human", "human+obstacles+flow"])
def test_human_velocity_is_minus_grad_phi(extra: bool) -> None:
    scene = human_scene(OBSTACLES[:2] if extra else None, u=0.4 if extra else 0.0, angle=25.0)
    f = compile_field(scene)
    pts = np.concatenate((HUMAN_PTS, [[-1.5, 1.2], [1.1, -1.8]]))
    v = velocity(f, pts)
    grad = fd_gradient(lambda p: potential(f, p), pts)
    np.testing.assert_allclose(v, -grad, rtol=1e-6, atol=1e-7)
    if not extra:
        # Zero in the band, a hill at the human (finite there), continuous on both circles.
        assert np.all(potential(f, HUMAN_PTS[3:5]) == 0.0)
        hill = potential(f, np.array([[0.3, -0.2], [0.3 + 1e-12, -0.2]]))
        assert np.isfinite(hill).all() and np.all(hill > potential(f, HUMAN_PTS[1]))
        for rad in (0.625, 0.875):
            edge = np.array([0.3, -0.2]) + np.array([[rad - 1e-9, 0.0], [rad + 1e-9, 0.0]])
            assert abs(np.diff(potential(f, edge))[0]) < 1e-8
        ref = 0.5 * 2.0 * ein(3.0 * (1.7 - 0.875) ** 2)  # (k_h / 2) Ein(k_a rho^2)
        assert potential(f, HUMAN_PTS[-1]) == pytest.approx(ref, rel=1e-12)
        assert potential(f, HUMAN_PTS[1]) == pytest.approx(
            -0.4 * (math.log(0.2 / 0.625) - 0.2 / 0.625 + 1), rel=1e-12)
    np.testing.assert_allclose(potential(f, pts.astype(np.float32)), potential(f, pts),
                               rtol=1e-5, atol=1e-5)


def test_human_jacobian_matches_finite_differences() -> None:
    f = compile_field(human_scene(OBSTACLES, u=0.3, k_t=0.8, angle=-20.0))
    pts = HUMAN_PTS[1:]  # (none within 1e-6 of a circle D_r or D_a)
    h = 1e-7
    jac = jacobian(f, pts)
    for j, e in enumerate(np.eye(2) * h):
        col = (velocity(f, pts + e) - velocity(f, pts - e)) / (2 * h)
        np.testing.assert_allclose(jac[..., :, j], col, rtol=1e-6, atol=1e-6)
    # Beside the human: radial eigenvalue -f' = -q / r^2, tangential -f / r.
    r = 0.2
    lam = np.sort(np.linalg.eigvalsh(jacobian(compile_field(human_scene()), HUMAN_PTS[1])))
    np.testing.assert_allclose(lam, np.sort([-0.4 / r**2, 0.4 * (1 / r - 1 / 0.625) / r]),
                               rtol=1e-12)


@pytest.mark.parametrize("position", [[0.3, -0.2], [1.9, 1.95], [2.3, -2.4], [-6.0, 0.0]],
                         ids=["inside", "corner", "disc off the grid", "far"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sample_grid_has_the_human_term(position: list[float], dtype: type[np.floating]) -> None:
    f = compile_field(human_scene(OBSTACLES, u=0.2, k_t=0.5, human={**HUMAN, "position": position}))
    g = sample_grid(f, ((-2, -2), (2, 2)), 61, 47, dtype)
    _, _, pts = grid_points(((-2, -2), (2, 2)), 61, 47, np.float64)
    v, phi = velocity(f, pts), potential(f, pts)
    far = np.min(np.linalg.norm(pts[..., None, :] - singular_points(f), axis=-1), axis=-1) > 0.05
    tol = 1e-12 if dtype == np.float64 else 1e-5
    scale = np.abs(v[far]).max()
    np.testing.assert_allclose(g.velocity[far], v[far], rtol=tol, atol=tol * scale)
    np.testing.assert_allclose(g.potential[far], phi[far], rtol=tol, atol=tol * np.ptp(phi[far]))
    # The human really is in the drawn field: moving it changes the grid.
    g2 = sample_grid(f.with_(human=f.human.at((0.0, 0.0))), ((-2, -2), (2, 2)), 61, 47, dtype)
    assert np.abs(g2.velocity - g.velocity).max() > 1e-2
