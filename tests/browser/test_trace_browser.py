"""Trace k_t in a real browser: the checkbox draws the critical points' paths, the events
and the plot; the k_t slider moves the plot's marker (the trace is not recomputed); a real
drag of an obstacle redraws the trace for the new scene."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.sandbox import viser_compat as compat
from app.sandbox.trace import K_T_RANGE, TRACE_IDLE
from qhcore.continuation import trace_critical_points

pytestmark = pytest.mark.browser

DOCS = Path(__file__).resolve().parents[2] / "docs"


@pytest.fixture(scope="module")
def tab(context: Any, make_server: Any, ui: Any) -> tuple[Any, Any, Any]:
    srv = make_server()
    page, sb = ui.open_sandbox(context, srv)
    return srv, page, sb


def plot_state(page: Any) -> dict[str, Any]:
    """What the trace's plot in the panel shows, read from the page's DOM."""
    out: dict[str, Any] = page.evaluate("""() => {
      const svg = document.querySelector('svg[data-trace-plot]');
      if (!svg || !svg.getClientRects().length) return {shown: false};
      const now = svg.querySelector('line[data-now]');
      const ev = document.querySelector('[data-trace-events]');
      return {shown: true,
              lines: [...svg.querySelectorAll('polyline')].map(p => p.dataset.kind),
              events: svg.querySelectorAll('circle[data-event]').length,
              now: now ? now.dataset.now : null,
              note: ev ? ev.textContent : ''};
    }""")
    return out


def test_trace_draws_follows_k_t_and_a_drag(tab: Any, ui: Any) -> None:
    srv, page, sb = tab
    ui.wait_for(lambda: not sb.state.has_dirty(), what="the default scene drawn")
    ui.settle(page)
    before_px = ui.canvas_pixels(page)
    page.get_by_text("Trace k_t").first.click(force=True)
    ui.wait_for(lambda: sb.loop.stats.trace_branches > 0 and not sb.state.has_dirty(),
                what="the trace drawn")
    # The Fig. 4 scene: the stable node meets the off-axis saddle at k_t = +-0.6275.
    events = sb.loop.stats.trace_events
    assert [k for k, _ in events] == ["saddle-node", "saddle-node"]
    assert sorted(v for _, v in events) == pytest.approx([-0.62748, 0.62748], abs=1e-4)
    nodes = compat.node_names(sb.loop.target.scene)
    assert "/trace/paths" in nodes and "/trace/now" in nodes and "/trace/e0" in nodes
    # the event labels take part in the layout: kept clear of the points' labels, the key
    # and the axes' labels
    st = sb.loop.stats
    texts = dict(zip(st.label_texts, st.label_boxes, strict=True))
    shown_events = [t for t in texts if t.startswith("saddle-node: k_t = ")
                    and texts[t] is not None]
    assert shown_events, texts
    boxes = [b for b in st.label_boxes if b is not None]

    def overlap(a: Any, b: Any) -> bool:
        return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
    for i, a in enumerate(boxes):
        assert not any(overlap(a, b) for b in boxes[i + 1:] + st.blocked_boxes), a
    # and drawn: the canvas changes where an event's label is switched off
    label = next(lab for lab in sb.loop.layers.labels.trace.event_labels
                 if lab.text == shown_events[0])
    ui.settle(page, 1.0)
    with_label = ui.canvas_pixels(page).astype(int)
    label.visible = False
    ui.settle(page, 1.0)
    without = ui.canvas_pixels(page).astype(int)
    label.visible = True
    assert (np.abs(with_label - without).sum(-1) > 80).sum() > 30, "no event label drawn"
    ui.wait_for(lambda: plot_state(page).get("shown"), what="the trace plot")
    st = plot_state(page)
    assert sorted(st["lines"]) == sorted(["saddle", "saddle", "stable node"] * 2)  # x and y
    assert st["events"] == 4 and st["now"] == "0.5"
    assert "saddle-node at k_t = 0.6275 (vanish)" in st["note"]
    ui.settle(page)
    diff = np.abs(ui.canvas_pixels(page).astype(int) - before_px.astype(int)).sum(-1)
    assert (diff > 60).mean() > 0.002, "the trace's paths are not on the canvas"
    page.screenshot(path=str(DOCS / "trace.png"))  # the docs' picture of the trace

    # k_t: the marker moves, the trace comes from the cache
    computed = sb.loop.stats.trace_ms
    assert computed > 0
    updates = sb.loop.stats.updates
    slider = page.locator(f'[id="{compat.element_id(sb.gui.k_t)}"]')
    slider.scroll_into_view_if_needed()
    sbox = slider.bounding_box()
    page.mouse.click(sbox["x"] + 0.54 * sbox["width"], sbox["y"] + sbox["height"] / 2)
    ui.wait_for(lambda: sb.state.scene.field.k_t != 0.5 and sb.loop.stats.updates > updates
                and not sb.state.has_dirty(), what="the k_t update")
    k_t = sb.state.scene.field.k_t
    assert 0.0 < k_t < 0.8, k_t
    ui.wait_for(lambda: plot_state(page).get("now") == f"{k_t:.4g}", what="the plot's marker")
    assert sb.loop.stats.trace_ms == 0.0, "a k_t change recomputed the trace"

    # a real drag of obstacle 1's gizmo (its y arrow): the trace is redrawn for the new scene
    grab = ui.grab_obstacle_gizmo(srv, page, sb, 1)
    before_xy = sb.state.scene.obstacles[1].position
    seen_coarse: list[bool] = []
    ui.drag_up(page, grab, each=lambda: seen_coarse.append(
        "(drag: coarse)" in sb.loop.gui.trace_plot.content))
    ui.wait_for(lambda: not sb.state.dragging, what="the drag to end")
    ui.wait_for(lambda: not sb.state.has_dirty() and
                "(drag: coarse)" not in sb.loop.gui.trace_plot.content, what="the idle trace")
    assert any(seen_coarse), "no coarse trace while dragging"
    after = sb.state.scene
    assert after.obstacles[1].position[1] > before_xy[1] + 0.1
    want = trace_critical_points(after, "field.k_t", K_T_RANGE, TRACE_IDLE.steps,
                                 search_every=TRACE_IDLE.search_every)
    got = sb.loop.result.trace
    assert got is not None
    assert [e.value for e in got.events] == pytest.approx([e.value for e in want.events],
                                                          abs=1e-9)
    assert [e.value for e in got.events] != pytest.approx([-0.62748, 0.62748], abs=1e-3)
    assert sorted(b.kind for b in got.branches) == sorted(b.kind for b in want.branches)

    # unchecked: the trace and its plot go
    page.get_by_text("Trace k_t").first.click(force=True)
    ui.wait_for(lambda: not plot_state(page).get("shown"), what="the plot hidden")
    ui.wait_for(lambda: sb.loop.layers.labels.trace.frame is not None
                and not sb.loop.layers.labels.trace.frame.visible, what="the trace hidden")
