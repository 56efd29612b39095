"""Label layout (app.sandbox.label_layout) and the axes' labels it keeps clear of (guides)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.sandbox.guides import axis_labels, nice_ticks
from app.sandbox.label_layout import ANCHORS, CameraView, declutter, font_scale, label_box
from qhcore.scene import resolve_scene
from tests.limit_corners import CORNERS, corner_bounds, corner_id, corner_scene

TOP_DOWN = CameraView((0.0, 0.0, 10.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), math.radians(60),
                      800.0, 600.0)


@pytest.mark.parametrize("anchor", [*ANCHORS, "top-right"])
def test_a_label_box_sits_on_its_side_of_the_point(anchor: str) -> None:
    x0, y0, x1, y1 = label_box((400.0, 300.0), "saddle (0.1, 0.2)", 1.0, anchor)
    assert x1 > x0 and y1 > y0
    side = {"bottom-center": y1 <= 300.0 and x0 < 400.0 < x1,
            "top-center": y0 >= 300.0 and x0 < 400.0 < x1,
            "center-left": x0 >= 400.0 and y0 < 300.0 < y1,
            "center-right": x1 <= 400.0 and y0 < 300.0 < y1,
            "top-right": x1 <= 400.0 and y0 >= 300.0}
    assert side[anchor], (anchor, (x0, y0, x1, y1))


def test_a_blocked_box_moves_the_label_to_a_free_side() -> None:
    point = np.array([[0.0, 0.0, 0.0]])
    free = declutter(point, ["saddle a"], [0], TOP_DOWN, 1.0)[0]
    assert free.visible and free.anchor == "bottom-center"
    assert free.box is not None
    blocked = declutter(point, ["saddle a"], [0], TOP_DOWN, 1.0, blocked=[free.box])[0]
    assert blocked.visible and blocked.anchor != "bottom-center"
    assert blocked.box is not None
    a, b = free.box, blocked.box
    assert not (a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3])
    # boxed in on every side: hidden, never drawn over what it must keep clear of
    everywhere = [(0.0, 0.0, 800.0, 600.0)]
    assert not declutter(point, ["saddle a"], [0], TOP_DOWN, 1.0, blocked=everywhere)[0].visible


def test_axis_labels_are_the_ticks_drawn_on_the_bounds_edges() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    (x0, y0), (x1, y1) = scene.bounds
    labels = axis_labels(scene)
    names = [a.name for a in labels]
    assert len(set(names)) == len(names) and names[-2:] == ["x_name", "y_name"]
    xs = [a for a in labels if a.anchor == "top-center"]
    ys = [a for a in labels[:-1] if a.anchor == "center-right"]
    assert [a.position[0] for a in xs] == pytest.approx(nice_ticks(x0, x1))
    assert [a.position[1] for a in ys] == pytest.approx(nice_ticks(y0, y1))
    assert all(a.position[1] < y0 for a in xs) and all(a.position[0] < x0 for a in ys)


@pytest.mark.parametrize("corner", CORNERS, ids=corner_id)
def test_axis_labels_tell_every_tick_apart_at_the_limits_corners(
        corner: tuple[str, int, int]) -> None:
    """Far from the origin three significant digits made every tick "1e3" (or "1e8")."""
    scene = corner_scene(corner_bounds(*corner))
    (x0, y0), (x1, y1) = scene.bounds
    labels = axis_labels(scene)
    for anchor, lo, hi in (("top-center", x0, x1), ("center-right", y0, y1)):
        texts = [a.text for a in labels if a.anchor == anchor and not a.name.endswith("name")]
        ticks = nice_ticks(lo, hi)
        assert len(texts) == len(ticks) >= 3 and len(set(texts)) == len(texts), texts
        values = [float(t) for t in texts]
        assert values == pytest.approx(ticks, rel=1e-12), texts


def test_labels_are_at_least_14_px_on_a_1080_projector() -> None:
    assert 12.0 * font_scale(1080.0) * 0.72 >= 14.0 - 1e-9
    assert font_scale(1080.0, presentation=True) > font_scale(1080.0)


def test_coordinates_in_labels_and_lists_resolve_a_1_mm_scene() -> None:
    """A 1 mm scene's saddle was labelled "(-0.00000, -0.00000)" and every entry of the
    Selected list read "(0.00, 0.00)"."""
    from app.sandbox.analysis import CriticalMarker
    from app.sandbox.controls import target_entries
    from app.sandbox.markers import critical_markdown, label_texts

    pts = [CriticalMarker((1.2e-4, -3e-4), "saddle", ()),
           CriticalMarker((1.3e-4, -3e-4), "stable node", ())]
    assert label_texts(pts, 1e-3) == ["0: saddle (0.00012000, -0.00030000)",
                                      "1: stable node (0.00013000, -0.00030000)"]
    assert "| 0.000120000 |" in critical_markdown(pts, extent=1e-3)
    assert label_texts(pts, 3.5)[0] == "0: saddle (0.00012, -0.00030)"  # as before
    scene = corner_scene(corner_bounds("min", 0, 0))
    entries = list(target_entries(scene))
    coords = [e.split(" (", 1)[1] for e in entries]
    assert len(set(coords)) == len(coords), entries
