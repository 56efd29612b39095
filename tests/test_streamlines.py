"""Streamlines: straight lines in a uniform flow, circles round a vortex, every stop rule."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qhcore.field import clearance, compile_field, inside_obstacles, sample_grid, speed
from qhcore.scene import parse_scene
from qhcore.streamlines import (
    STOP_REASONS,
    even_seeds,
    flow_grid,
    line_segments,
    trace_streamlines,
)

B = ((-1.0, -1.0), (1.0, 1.0))
CELL = 2.0 / 199  # the default 200 x 200 grid over B


def make(obstacles: list[dict[str, Any]] = (), u: float = 0.0, angle: float = 0.0,  # type: ignore[assignment]
         k_t: float = 0.0, goal: dict[str, Any] | None = None) -> Any:
    data: dict[str, Any] = {"name": "s", "bounds": [list(B[0]), list(B[1])],
                            "obstacles": list(obstacles),
                            "field": {"uniform_speed": u, "uniform_angle_deg": angle, "k_t": k_t}}
    if goal:
        data["goal"] = goal
    return compile_field(parse_scene(data))


def line(lines: Any, i: int) -> np.ndarray:
    return lines.points[i, : lines.lengths[i]].astype(np.float64)


@pytest.mark.parametrize("angle", [0.0, 30.0, 135.0, -100.0])
def test_uniform_flow_gives_straight_lines_along_the_flow(angle: float) -> None:
    f = make(u=2.0, angle=angle)
    h = 0.01
    lines = trace_streamlines(f, [[0.05, -0.1]], B, step=h)
    fwd, back = line(lines, 0), line(lines, 1)
    d = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    for pts, sign in ((fwd, 1.0), (back, -1.0)):
        assert len(pts) > 20
        steps = np.diff(pts, axis=0)
        np.testing.assert_allclose(steps, np.broadcast_to(sign * h * d, steps.shape), atol=2e-6)
    assert lines.direction.tolist() == [1, -1]
    assert lines.seed_index.tolist() == [0, 0]
    assert [STOP_REASONS[r] for r in lines.reason] == ["bounds", "bounds"]
    # Both ends lie within a step (plus a cell) of the boundary, inside it.
    for pts in (fwd, back):
        end = pts[-1]
        assert np.all(end >= -1 - 1e-6) and np.all(end <= 1 + 1e-6)
        assert min(end[0] + 1, 1 - end[0], end[1] + 1, 1 - end[1]) < 2 * h + 2 * CELL
    np.testing.assert_allclose(lines.speed[0, : lines.lengths[0]], 2.0, rtol=1e-5)


def test_vortex_streamlines_are_circles() -> None:
    f = make([{"position": [0, 0], "q": 0.0, "circulation": 1.0, "radius": 0.02}], k_t=1.0)
    r0 = 0.6
    lines = trace_streamlines(f, [[r0, 0.0]], B, step=0.005, max_steps=760,
                              direction="forward")
    pts = line(lines, 0)
    assert len(pts) == 761  # a full turn (2 pi 0.6 = 3.77) and never stopped
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert np.abs(r - r0).max() < 2e-3  # 0.2 of a cell
    ang = np.unwrap(np.arctan2(pts[:, 1], pts[:, 0]))
    assert np.all(np.diff(ang) > 0)  # counter-clockwise for c = +1
    assert STOP_REASONS[lines.reason[0]] == "max_steps"


def test_lines_stop_at_obstacles() -> None:
    body = {"position": [0.5, 0.0], "q": 0.0, "circulation": 0.0, "radius": 0.1}
    f = make([body], u=1.0)
    lines = trace_streamlines(f, [[-0.5, 0.0], [-0.5, 0.5]], B, step=0.01, direction="forward")
    hit = line(lines, 0)
    assert STOP_REASONS[lines.reason[0]] == "obstacle"
    assert not inside_obstacles(f, hit).any()
    c = clearance(f, hit[-1])
    assert -CELL <= c < 0.01 + CELL
    assert STOP_REASONS[lines.reason[1]] == "bounds"  # the line above misses the body


def test_lines_stop_at_the_goal() -> None:
    goal = {"position": [0.2, 0.3], "model": "quasi-harmonic", "k": 4.0, "radius": 0.05}
    f = make(goal=goal)
    seeds = [[-0.8, -0.8], [0.9, 0.1], [-0.5, 0.9]]
    lines = trace_streamlines(f, seeds, B, step=0.01, direction="forward", goal_radius=0.05,
                              max_steps=400)
    for i in range(3):
        assert STOP_REASONS[lines.reason[i]] == "goal"
        end = line(lines, i)[-1]
        assert np.hypot(end[0] - 0.2, end[1] - 0.3) < 0.05 + 0.01 + 2 * CELL


def test_lines_stop_at_stagnation() -> None:
    # Rankine half-body: the upstream axis line runs into the stagnation point x = -q/U.
    f = make([{"position": [0.3, 0.0], "q": 0.25, "circulation": 0.0, "radius": 0.01}], u=1.0)
    lines = trace_streamlines(f, [[-0.9, 0.0]], B, step=0.005, direction="forward")
    assert STOP_REASONS[lines.reason[0]] == "stagnation"
    end = line(lines, 0)[-1]
    assert abs(end[0] - (0.3 - 0.25)) < 3 * CELL and abs(end[1]) < 1e-4


def test_shapes_nan_padding_and_speed() -> None:
    f = make([{"position": [0.1, 0.2], "q": 0.3, "circulation": 1.0, "radius": 0.05}], u=0.5,
             k_t=0.5, goal={"position": [-0.5, 0.5]})
    seeds = even_seeds(B, 30, field=f)
    lines = trace_streamlines(f, seeds, B, max_steps=50, goal_radius=0.05)
    n = len(seeds)
    assert lines.points.shape == (2 * n, 51, 2) and lines.speed.shape == (2 * n, 51)
    assert lines.lengths.shape == lines.reason.shape == lines.direction.shape == (2 * n,)
    assert np.all((lines.lengths >= 0) & (lines.lengths <= 51))
    valid = lines.valid
    assert np.isfinite(lines.points[valid]).all() and np.isnan(lines.points[~valid]).all()
    assert np.isnan(lines.speed[~valid]).all()
    np.testing.assert_allclose(lines.points[:n, 0], seeds, atol=1e-6)
    np.testing.assert_allclose(lines.points[n:, 0], seeds, atol=1e-6)
    # Per-point speed (the grid cell's mean) against the analytic speed, away from the body.
    pts = lines.points[valid].astype(np.float64)
    far = clearance(f, pts) > 0.1
    np.testing.assert_allclose(lines.speed[valid][far], speed(f, pts[far]), rtol=0.05)
    assert np.all(lines.reason[lines.lengths == 51] == STOP_REASONS.index("max_steps"))
    one = trace_streamlines(f, seeds, B, max_steps=50, direction="backward", goal_radius=0.05)
    assert one.points.shape == (n, 51, 2)
    np.testing.assert_allclose(one.points[one.valid], lines.points[n:][lines.valid[n:]])


def test_reusing_the_display_grid_gives_the_same_lines() -> None:
    f = make([{"position": [0.1, 0.2], "q": 0.3, "radius": 0.05}], u=0.5, k_t=0.3)
    g = sample_grid(f, B, 200, 200)
    seeds = even_seeds(B, 20, field=f)
    a = trace_streamlines(f, seeds, B, max_steps=80)
    b = trace_streamlines(f, seeds, B, max_steps=80, sample=g)
    c = trace_streamlines(f, seeds, B, max_steps=80, grid=flow_grid(f, B, sample=g, pad=3))
    for other in (b, c):
        np.testing.assert_array_equal(a.lengths, other.lengths)
        np.testing.assert_allclose(a.points[a.valid], other.points[other.valid], atol=1e-6)


def test_too_long_step_for_the_grid_padding_is_refused() -> None:
    f = make(u=1.0)
    with pytest.raises(ValueError, match="padding"):
        trace_streamlines(f, [[0, 0]], B, step=0.2, grid=flow_grid(f, B, pad=3))


def test_line_segments() -> None:
    f = make([{"position": [0.0, 0.0], "q": 0.2, "circulation": 1.0, "radius": 0.1}], u=1.0,
             k_t=1.0)
    lines = trace_streamlines(f, even_seeds(B, 25, field=f), B, max_steps=60)
    seg, spd = line_segments(lines)
    m = int(np.maximum(lines.lengths - 1, 0).sum())
    assert seg.shape == (m, 2, 3) and spd.shape == (m, 2) and seg.dtype == np.float32
    assert np.all(seg[:, :, 2] == 0.0) and np.isfinite(seg).all() and np.isfinite(spd).all()
    # Segments chain: each is one step long and consecutive segments of a line share ends.
    lengths = np.linalg.norm(seg[:, 1, :2] - seg[:, 0, :2], axis=-1)
    assert lengths.max() <= 2 * lines.step + 1e-6
    first = line(lines, int(np.argmax(lines.lengths)))
    k = len(first) - 1
    start = int(np.maximum(lines.lengths[: int(np.argmax(lines.lengths))] - 1, 0).sum())
    np.testing.assert_allclose(seg[start:start + k, 0, :2], first[:-1], atol=1e-6)
    np.testing.assert_allclose(seg[start:start + k, 1, :2], first[1:], atol=1e-6)
    flat, _ = line_segments(lines, z=None)
    assert flat.shape == (m, 2, 2)
    lifted, _ = line_segments(lines, z=0.25)
    assert np.all(lifted[:, :, 2] == np.float32(0.25))


def test_even_seeds() -> None:
    s = even_seeds(((0, 0), (2, 1)), 64)
    assert s.shape == (64, 2)
    assert np.all((s >= 0) & (s <= [2, 1]))
    counts = np.histogram2d(s[:, 0], s[:, 1], bins=(4, 2), range=((0, 2), (0, 1)))[0]
    assert counts.min() >= 6  # no empty or starved region
    f = make([{"position": [0.0, 0.0], "radius": 0.5}])
    kept = even_seeds(B, 100, field=f)
    assert 0 < len(kept) < 100 and not inside_obstacles(f, kept).any()


@settings(max_examples=20, deadline=None)
@given(n=st.integers(0, 12), steps=st.integers(1, 40),
       direction=st.sampled_from(["both", "forward", "backward"]),
       x=st.floats(-3, 3), y=st.floats(-3, 3))
def test_any_seed_count_and_off_grid_seeds(n: int, steps: int, direction: str, x: float,
                                          y: float) -> None:
    f = make([{"position": [0.3, 0.3], "q": 0.2, "circulation": 1.0, "radius": 0.05}], u=0.7,
             k_t=0.4)
    seeds = np.vstack((even_seeds(B, n), [[x, y]]))
    lines = trace_streamlines(f, seeds, B, max_steps=steps, direction=direction)  # type: ignore[arg-type]
    nl = len(seeds) * (2 if direction == "both" else 1)
    assert lines.points.shape == (nl, steps + 1, 2)
    outside = not (-1 <= x <= 1 and -1 <= y <= 1)
    if outside:
        assert np.all(lines.lengths[lines.seed_index == len(seeds) - 1] == 0)
    pts = lines.points[lines.valid]
    assert np.all((pts >= -1 - 1e-6) & (pts <= 1 + 1e-6))


@pytest.mark.parametrize("n", [40, 200, 401])
def test_any_display_grid_resolution_with_a_long_step(n: int) -> None:
    f = make(u=1.0, angle=90.0)
    g = sample_grid(f, B, n, n)
    lines = trace_streamlines(f, [[0.0, 0.0]], B, step=0.03, sample=g)
    assert lines.lengths.tolist() == [34, 34]  # 0 -> 0.99 and 0 -> -0.99 in steps of 0.03
    np.testing.assert_allclose(lines.points[0, 33], [0.0, 0.99], atol=1e-5)


def test_padding_holds_two_steps_along_the_finer_axis() -> None:
    # Cells 0.101 wide and 0.053 tall (a 10 x 1 grid): the padding was sized on the wider
    # side, so a step of 0.3 was refused as longer than the padding (ValueError).
    f = make(u=1.0)
    bounds = ((0.0, 0.0), (10.0, 1.0))
    g = sample_grid(f, bounds, 100, 20)
    lines = trace_streamlines(f, [[0.5, 0.5]], bounds, step=0.3, sample=g,
                              direction="forward")
    assert STOP_REASONS[lines.reason[0]] == "bounds"
    xs = lines.points[0, :lines.lengths[0], 0]
    assert np.allclose(np.diff(xs), 0.3, atol=1e-4) and xs[-1] > 9.5
