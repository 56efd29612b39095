"""app.sandbox.trace and the trace in a field frame: reuse over k_t, the points on screen,
the plot's HTML."""

from __future__ import annotations

import re
import time

import pytest

from app.sandbox.compute import FieldRequest, compute_frame
from app.sandbox.trace import (
    K_T_RANGE,
    TRACE_DRAG,
    TRACE_IDLE,
    covers,
    trace_key,
    trace_plot_svg,
)
from qhcore.continuation import trace_critical_points
from qhcore.scene import Scene, parse_scene, resolve_scene


def _with_k_t(scene: Scene, k_t: float) -> Scene:
    return scene.with_updates(field=scene.field.model_copy(update={"k_t": k_t}))


def test_the_trace_key_ignores_k_t_and_what_does_not_change_the_field() -> None:
    s = resolve_scene("fig4_holonomic_go_round")
    assert trace_key(s) == trace_key(_with_k_t(s, 1.7))
    assert trace_key(s) == trace_key(s.with_updates(description="other words"))
    assert trace_key(s) != trace_key(s.replace_obstacle(0, q=0.3))
    h = resolve_scene("fig6_car_follows_human")
    assert trace_key(h, (1.0, 2.0)) != trace_key(h)
    assert trace_key(h, (1.0, 2.0)).human.position == (1.0, 2.0)


def test_a_frame_reuses_the_last_trace_when_only_k_t_moved() -> None:
    s = resolve_scene("fig4_holonomic_go_round")
    first = compute_frame(FieldRequest(s, 1600, "phi", 1.0, 0, trace=TRACE_IDLE))
    assert first.trace is not None and first.trace_ms > 0
    assert first.trace_for == (trace_key(s), TRACE_IDLE)
    assert [e.kind for e in first.trace.events] == ["saddle-node", "saddle-node"]
    moved = compute_frame(FieldRequest(_with_k_t(s, 0.1), 1600, "phi", 1.0, 0,
                                       trace=TRACE_IDLE, trace_reuse=first.trace))
    assert moved.trace is first.trace and moved.trace_ms == 0.0
    # a trace that does not pass through the frame's points is not reused
    other = trace_critical_points(trace_key(s.replace_obstacle(0, q=0.6)), "field.k_t",
                                  K_T_RANGE, 20)
    fresh = compute_frame(FieldRequest(s, 1600, "phi", 1.0, 0, trace=TRACE_IDLE,
                                       trace_reuse=other))
    assert fresh.trace_ms > 0 and fresh.trace is not other


def test_the_drag_trace_holds_the_points_on_screen() -> None:
    s = resolve_scene("fig4_holonomic_go_round")
    frame = compute_frame(FieldRequest(s, 1600, "phi", 1.0, 0, trace=TRACE_DRAG))
    assert frame.trace is not None
    assert covers(frame.trace, 0.5, [(c.position, c.kind) for c in frame.critical], s.extent)
    assert sorted(round(e.value, 4) for e in frame.trace.events) == [-0.6275, 0.6275]


def test_the_robots_view_traces_the_scenes_field_without_its_points() -> None:
    s = resolve_scene("fig4_holonomic_go_round")
    frame = compute_frame(FieldRequest(s, 1600, "robot", 1.0, 0, trace=TRACE_IDLE))
    assert frame.trace is not None and len(frame.trace.branches) == 3


def test_a_human_scene_is_traced_with_the_human_where_it_is() -> None:
    s = resolve_scene("human_walks_back")
    a = compute_frame(FieldRequest(s, 1600, "phi", 1.0, 0, trace=TRACE_DRAG))
    assert a.trace_for is not None and a.trace_for[0].human is not None
    walked = ((s.human.position[0] + 0.5, s.human.position[1]), (0.0, 0.0), 0)
    b = compute_frame(FieldRequest(s, 1600, "phi", 1.0, 0, human=walked, trace=TRACE_DRAG))
    assert b.trace_for is not None and b.trace_for[0].human.position[0] == pytest.approx(
        s.human.position[0] + 0.5)


def test_plot_shows_every_branch_the_events_and_the_current_k_t() -> None:
    s = resolve_scene("fig4_holonomic_go_round")
    tr = trace_critical_points(s, "field.k_t", K_T_RANGE, 40, search_every=4)
    svg = trace_plot_svg(tr, 0.5)
    assert svg.count("<polyline") == 2 * len(tr.branches)
    assert svg.count("data-event=") == 2 * len(tr.events)
    assert svg.count("data-now='0.5'") == 2
    assert "saddle-node at k_t = 0.6275 (vanish)" in svg
    # numbers only: every coordinate of every polyline is finite and inside the chart
    for pts in re.findall(r"points='([^']*)'", svg):
        for pair in pts.split():
            x, y = map(float, pair.split(","))
            assert 40 <= x <= 300 and 0 <= y <= 200
    assert "computing" in trace_plot_svg(None, 0.0)
    empty = parse_scene({"name": "flat", "bounds": [[-1, -1], [1, 1]],
                         "field": {"uniform_speed": 1.0}})
    flat = trace_critical_points(empty, "field.k_t", K_T_RANGE, 4)
    assert "no events" in trace_plot_svg(flat, 0.0)


def test_a_scene_with_too_many_obstacles_is_not_traced_and_says_so() -> None:
    """With the state and loop of one sandbox (no browser): ticking Trace k_t on a
    31-obstacle scene draws no trace and the plot says why."""
    from app.sandbox.server import SandboxServer
    from app.sandbox.trace import MAX_TRACE_OBSTACLES
    from app.sandbox.wire import WireClient, has_surface

    obstacles = [{"position": [-1.4 + 0.09 * i, -1.0], "q": 0.01, "radius": 0.01}
                 for i in range(MAX_TRACE_OBSTACLES + 1)]
    crowded = parse_scene({"name": "crowded", "bounds": [[-1.5, -1.5], [1.5, 1.5]],
                           "goal": {"position": [0, 1]}, "obstacles": obstacles})
    srv = SandboxServer(crowded, port=0, workers=0)
    c = WireClient(srv.url)
    try:
        c.hello()
        c.until(has_surface)
        (sb,) = srv.sandboxes.values()
        c.set_gui("Trace k_t", True)
        t0 = time.monotonic()
        while "at most 30 obstacles" not in sb.loop.gui.trace_plot.content and \
                time.monotonic() - t0 < 30:
            time.sleep(0.05)
        assert "this one has 31" in sb.loop.gui.trace_plot.content
        assert sb.loop.result is not None and sb.loop.result.trace is None
        assert sb.loop.stats.trace_branches == 0
    finally:
        c.close()
        srv.stop()
