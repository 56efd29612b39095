"""The sandbox as a teacher uses it on a projector, in a real browser at 1280x800 and
1920x1080 (issue 10): keys, cameras, readable labels, handles, the key and axes, plots,
the demo bar, scenes in lesson order, notifications, the probe, tracers and the lesson.

One server and one tab per viewport serve the tests of that viewport in order (page loads
are slow under software WebGL). Clicks use ``force=True`` (still real mouse clicks).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.sandbox import viser_compat as compat
from app.sandbox.layers.context import body_top
from app.sandbox.selection import Target
from qhcore.field import potential
from qhcore.scene import resolve_scene, scenes_in_lesson_order
from tests.browser.helpers import pick_option

pytestmark = pytest.mark.browser

DOCS = Path(__file__).resolve().parents[2] / "docs"
VIEWPORTS = [(1280, 800), (1920, 1080)]


@pytest.fixture(scope="module", params=VIEWPORTS, ids=lambda v: f"{v[0]}x{v[1]}")
def teacher(request: pytest.FixtureRequest, browser: Any, make_server: Any,
            ui: Any) -> Iterator[tuple[Any, Any, Any, tuple[int, int]]]:
    w, h = request.param
    ctx = browser.new_context(viewport={"width": w, "height": h}, device_scale_factor=1)
    ctx.set_default_timeout(60000)
    srv = make_server()
    page, sb = ui.open_sandbox(ctx, srv)
    try:
        yield srv, page, sb, (w, h)
    finally:
        page.close()
        ctx.close()


def client_of(srv: Any, sb: Any) -> Any:
    return next(c for cid, c in srv.server.get_clients().items()
                if srv.sandboxes.get(cid) is sb)


def pose(cam: Any) -> np.ndarray:
    return np.r_[np.asarray(cam.position, float), np.asarray(cam.look_at, float)]


def test_the_default_scene_opens_framed_with_its_key(teacher: Any, ui: Any) -> None:
    """The first thing a class sees: the default scene in its overview, the key and the
    axes in the view (the README's and the docs' screenshot, at 1280x800)."""
    _srv, page, sb, (w, h) = teacher
    ui.wait_for(lambda: sb.loop.stats.camera == "overview" and not sb.state.has_dirty(),
                what="the default scene's overview")
    ui.settle(page, 1.5)
    key = page.locator(".qh-key")
    assert key.is_visible() and "Surface: Phi" in key.inner_text()
    assert ui.coloured_fraction(ui.canvas_pixels(page)) > 0.2, "an empty canvas"
    if (w, h) == (1280, 800):
        DOCS.mkdir(exist_ok=True)
        page.mouse.move(w - 5, h - 5)
        ui.settle(page, 0.5)
        page.screenshot(path=str(DOCS / "screenshot.png"))


def test_arrow_keys_on_a_slider_leave_the_camera(teacher: Any, ui: Any) -> None:
    """viser's camera listened to the arrow keys on the whole document: five ArrowRight
    on the k_t slider turned the view about 66 degrees."""
    srv, page, sb, _ = teacher
    cam = client_of(srv, sb).camera
    ui.settle(page, 1.0)
    before, k_t0 = pose(cam), sb.state.scene.field.k_t
    thumb = page.locator(f'[id="{compat.element_id(sb.gui.k_t)}"] [role="slider"]')
    thumb.focus()
    for _ in range(5):
        thumb.press("ArrowRight")
        page.wait_for_timeout(120)
    ui.wait_for(lambda: sb.state.scene.field.k_t > k_t0 + 0.04, what="k_t to follow the keys")
    page.wait_for_timeout(800)  # the camera would keep turning while a key is held
    assert np.allclose(pose(cam), before, atol=1e-6), "the camera moved"
    # the control: keys with nothing in the panel focused still move the camera
    page.evaluate("() => document.activeElement && document.activeElement.blur()")
    page.keyboard.down("ArrowLeft")
    page.wait_for_timeout(600)
    page.keyboard.up("ArrowLeft")
    ui.wait_for(lambda: not np.allclose(pose(cam), before, atol=1e-4),
                what="the view to turn with the canvas focused")
    sb.state.request_camera("overview")
    ui.wait_for(lambda: sb.loop.stats.camera == "overview", what="back to the overview")


def test_top_view_overview_and_reset_view(teacher: Any, ui: Any) -> None:
    srv, page, sb, (w, h) = teacher
    cam = client_of(srv, sb).camera
    page.get_by_role("button", name="Top view").click(force=True)
    ui.wait_for(lambda: sb.loop.stats.camera == "top", what="the top view")
    ui.wait_for(lambda: (np.asarray(cam.look_at) - np.asarray(cam.position))[2] /
                np.linalg.norm(np.asarray(cam.look_at) - np.asarray(cam.position)) < -0.99,
                what="the camera to look straight down")
    ui.settle(page, 1.0)
    px = ui.canvas_pixels(page)
    assert ui.coloured_fraction(px) > 0.2  # the surface fills the view
    # the car scene: the overview frames block, human, goal, car and sensor circle
    choose_scene(page, sb, "fig6_car_follows_human")
    ui.wait_for(lambda: sb.state.scene_key == "fig6_car_follows_human"
                and sb.loop.stats.camera == "overview" and not sb.state.has_dirty(),
                what="the car scene's overview")
    ui.settle(page, 1.5)
    assert ui.coloured_fraction(ui.canvas_pixels(page)) > 0.2, "an empty canvas"
    overview = pose(cam)
    # viser's own Reset View returns to this overview (it showed an empty canvas here)
    cam.position = tuple(np.asarray(cam.position) + np.array([30.0, -20.0, 40.0]))
    ui.wait_for(lambda: not np.allclose(pose(cam), overview, atol=1e-3), what="a moved view")
    page.locator("svg.tabler-icon-adjustments").first.click(force=True)  # viser's settings
    page.get_by_role("button", name="Reset View").click(force=True)
    ui.wait_for(lambda: np.allclose(pose(cam), overview, atol=1e-2 * 160),
                what="Reset View to return to the overview")
    page.locator("svg.tabler-icon-arrow-back").first.click(force=True)  # back to the panel
    ui.settle(page, 1.0)
    assert ui.coloured_fraction(ui.canvas_pixels(page)) > 0.2, "an empty canvas"
    if (w, h) == (1920, 1080):
        DOCS.mkdir(exist_ok=True)
        page.mouse.move(w - 5, h - 5)  # no tooltip of the last button in the picture
        ui.settle(page, 0.5)
        page.screenshot(path=str(DOCS / "screenshot_car.png"))


def choose_scene(page: Any, sb: Any, stem: str) -> None:
    """Pick a scene by its title in the Scene tab's dropdown, with the mouse."""
    page.get_by_role("tab", name="Scene").click(force=True)
    pick_option(page, sb.gui.scene_select, resolve_scene(stem).name)


def test_scenes_in_lesson_order_and_a_switch_leaves_nothing(teacher: Any, ui: Any) -> None:
    _srv, page, sb, (w, _) = teacher
    if w != 1280:
        pytest.skip("the list and the switch are the same at every size")
    page.get_by_role("tab", name="Scene").click(force=True)
    page.locator(f'[id="{compat.element_id(sb.gui.scene_select)}"]').click(force=True)
    shown = [o.inner_text() for o in page.get_by_role("option").all()]
    page.keyboard.press("Escape")
    titles = [resolve_scene(p.stem).name for p in scenes_in_lesson_order()]
    assert shown == titles and shown[0].startswith("Lesson")
    # from the car scene (a robot, a human, a goal) to a scene without any of them
    choose_scene(page, sb, "rankine_half_body")
    ui.wait_for(lambda: sb.state.scene_key == "rankine_half_body" and not sb.state.has_dirty()
                and "/robot" not in compat.node_names(sb.loop.target.scene),
                what="the Rankine scene")
    ui.settle(page, 1.0)
    names = compat.node_names(sb.loop.target.scene)
    stale = {n for n in names if n.startswith(("/robot", "/objects/human", "/objects/goal",
                                               "/objects/robot", "/probe", "/inspect"))}
    assert not stale, stale
    assert len(sb.loop.stats.critical) == len(sb.loop.layers.labels.critical.markers)
    # greyed-out controls show defaults, not the car scene's values
    assert sb.gui.human_speed.disabled and float(sb.gui.human_speed.value) == 1.0
    assert sb.gui.follow_distance.disabled and float(sb.gui.follow_distance.value) == 2.0
    assert sb.gui.k_g.disabled and float(sb.gui.k_g.value) == 1.0
    assert sb.state.message == "" and not sb.gui.message.visible


def test_readable_labels_that_never_overlap_and_markers_over_bodies(teacher: Any,
                                                                    ui: Any) -> None:
    _srv, page, sb, (_w, h) = teacher
    choose_scene(page, sb, "fig6_car_follows_human")
    ui.wait_for(lambda: sb.state.scene_key == "fig6_car_follows_human"
                and not sb.state.has_dirty(), what="the car scene")
    ui.settle(page, 1.5)
    sb.state.mark("labels")
    ui.wait_for(lambda: not sb.state.has_dirty(), what="the label layout")
    font = sb.loop.stats.font
    em_px = 12.0 * font
    assert 0.72 * em_px >= 14.0 * h / 1080.0 - 0.01  # capitals at least 14 px at 1080 high
    # the labels drawn: the boxes the layout gave them overlap neither each other nor the
    # key or the axes' labels, and the labels shown are those the layout placed
    st = sb.loop.stats
    assert len(st.label_boxes) == len(st.label_visible) == len(sb.loop.result.critical)
    boxes = [b for b, shown in zip(st.label_boxes, st.label_visible, strict=True)
             if shown and b is not None]
    assert boxes and len(boxes) == sum(st.label_visible)
    assert len(st.blocked_boxes) > 5  # the key and the axes' tick labels

    def overlap(a: Any, b: Any) -> bool:
        return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
    for i, a in enumerate(boxes):
        assert not any(overlap(a, b) for b in boxes[i + 1:] + st.blocked_boxes), a
    # the label text on screen: a label's pixels are as tall as its font says
    labels = sb.loop.layers.labels.critical.labels
    shown = [i for i, lab in enumerate(labels) if lab.visible]
    assert shown, "no label shown"
    for i, lab in enumerate(labels):
        lab.visible = i == shown[0]
    ui.settle(page, 1.0)
    with_label = ui.canvas_pixels(page).astype(int)
    labels[shown[0]].visible = False
    ui.settle(page, 1.0)
    without = ui.canvas_pixels(page).astype(int)
    rows = np.flatnonzero((np.abs(with_label - without).sum(-1) > 80).any(axis=1))
    assert rows.size and rows[-1] - rows[0] + 1 >= 14 * h / 1080.0, rows
    sb.state.mark("labels")
    # cylinder_circulation: its two surface saddles sit on the body's edge; their markers
    # are drawn above the body's top, not hidden under it
    choose_scene(page, sb, "cylinder_circulation")
    ui.wait_for(lambda: sb.state.scene_key == "cylinder_circulation"
                and not sb.state.has_dirty() and sb.loop.result is not None
                and len(sb.loop.layers.labels.critical.markers) == len(sb.loop.result.critical)
                and sb.loop.result.field.n_obstacles == 3, what="the cylinder scene")
    top = body_top(sb.state.scene, sb.loop.result.height)
    edge = [m for c, m in zip(sb.loop.result.critical, sb.loop.layers.labels.critical.markers,
                              strict=True)
            if not c.inside_obstacle and abs(math.hypot(*c.position) - 0.5) < 0.01]
    assert len(edge) == 2 and all(m.position[2] >= top - 1e-6 for m in edge)
    # presentation mode: bigger labels and lines, no gizmos
    page.get_by_text("Presentation").first.click(force=True)
    ui.wait_for(lambda: sb.state.view.presentation and not sb.loop.layers.gizmos.handles
                and sb.loop.stats.font > 1.4 * font, what="presentation mode")
    page.get_by_text("Presentation").first.click(force=True)
    ui.wait_for(lambda: not sb.state.view.presentation and sb.loop.layers.gizmos.handles,
                what="presentation off")


def test_the_key_and_the_axes_are_in_the_view(teacher: Any, ui: Any) -> None:
    _srv, page, sb, _ = teacher
    choose_scene(page, sb, "fig4_holonomic_go_round")
    ui.wait_for(lambda: sb.state.scene_key == "fig4_holonomic_go_round"
                and not sb.state.has_dirty(), what="the default scene")
    key = page.locator(".qh-key")
    ui.wait_for(lambda: key.count() == 1 and "Surface: Phi" in key.inner_text(), what="the key")
    box, canvas = key.bounding_box(), page.locator("canvas[data-engine]").bounding_box()
    assert canvas["x"] <= box["x"] and box["x"] + box["width"] <= canvas["x"] + canvas["width"]
    assert box["y"] + box["height"] <= canvas["y"] + canvas["height"] + 1
    res = sb.loop.result
    first, last = (f"{q:.3g}" for q in (res.height.quantiles[0], res.height.quantiles[-1]))
    ui.wait_for(lambda: first in key.inner_text() and last in key.inner_text(),
                what="the key to show this scene's colour range")
    text = key.inner_text()
    lo, hi = res.line_speeds
    assert f"{lo:.3g}" in text and f"{hi:.3g}" in text and "Streamlines: speed" in text
    for name in ("saddle", "stable node", "trap", "inside a body"):
        assert name in text
    # the key follows the surface chosen
    sb.state.set_view(surface="log_speed")
    ui.wait_for(lambda: "log10 |v|" in key.inner_text(), what="the key to follow")
    sb.state.set_view(surface="phi")
    names = compat.node_names(sb.loop.target.scene)
    assert {"/axes/lines", "/axes/x_name", "/axes/y_name"} <= names
    ticks = [compat.node(sb.loop.target.scene, n) for n in names
             if n.startswith("/axes/x") and n[7:].isdigit()]
    assert {t.text for t in ticks} >= {"-1", "0", "1"}


def test_handles_select_and_typed_positions(teacher: Any, ui: Any) -> None:
    _srv, page, sb, (w, _) = teacher
    if w != 1280:
        pytest.skip("the same at every size")
    page.get_by_role("tab", name="Objects").click(force=True)
    ui.pick_option(page, sb.gui.target_select, "goal (0.00, 1.00)")
    ui.wait_for(lambda: sb.state.target == Target("goal")
                and list(sb.loop.layers.gizmos.handles) == [Target("goal")],
                what="the goal selected, its gizmo alone")
    x_box = page.locator(f'[id="{compat.element_id(sb.gui.position)}"]')
    y_box = x_box.locator("xpath=following::input[1]")
    for box, text in ((x_box, "0.3"), (y_box, "0.9")):
        box.click(force=True)
        box.press("Control+a")
        box.type(text)
        box.press("Enter")
    ui.wait_for(lambda: sb.state.scene.goal.position == (0.3, 0.9), what="the typed position")
    # a refused edit says why, as a notification seen from any tab
    # (the panel's list names the goal where it is now: synced before it is opened)
    ui.wait_for(lambda: "goal (0.30, 0.90)" in sb.gui.target_select.options,
                what="the panel synced")
    ui.pick_option(page, sb.gui.target_select, "robot start (0.00, -1.50)")
    ui.wait_for(lambda: sb.state.target == Target("robot"), what="the robot selected")
    page.get_by_role("tab", name="Field").click(force=True)  # another tab is open
    sb.state.edit_scene(lambda s: s.with_updates(robot={**s.robot.model_dump(),
                                                        "position": (0.1, 0.0)}))
    note = page.locator(".mantine-Notification-description").get_by_text("robot.position")
    note.first.wait_for(timeout=60000)
    assert "lies inside obstacles[" in note.first.inner_text()
    assert sb.state.scene.robot.position == (0.0, -1.5)


def test_the_plots_show_the_whole_run(teacher: Any, ui: Any) -> None:
    """A run that ended at 11.4 s was plotted 0-2.3 s: read the range back from the page."""
    _srv, page, sb, (w, _) = teacher
    if w != 1280:
        pytest.skip("the same at every size")
    choose_scene(page, sb, "fig4_holonomic_go_round")
    ui.wait_for(lambda: sb.state.scene_key == "fig4_holonomic_go_round"
                and not sb.state.has_dirty(), what="the default scene")
    sb.state.control_sim(time_scale=10.0)
    page.get_by_role("button", name="Play").click(force=True)
    ui.wait_for(lambda: sb.loop.runner.shown == "reached_goal", timeout=120, what="the goal")
    t_end = sb.loop.runner.time
    assert t_end > 8.0
    page.get_by_role("tab", name="Robot").click(force=True)
    plot = page.locator(".uplot").first
    plot.wait_for(state="visible")
    page.wait_for_timeout(500)

    def t_at(fraction: float) -> float:
        over = page.locator(".uplot").first.locator(".u-over")
        over.scroll_into_view_if_needed()
        b = over.bounding_box()
        page.mouse.move(b["x"] + fraction * b["width"], b["y"] + b["height"] / 2)
        page.wait_for_timeout(300)
        return float(page.locator(".uplot").first.locator(".u-legend .u-value").first
                     .inner_text())

    right, left = t_at(0.999), t_at(0.001)
    assert right == pytest.approx(t_end, abs=0.3), (right, t_end)
    assert left == pytest.approx(0.0, abs=0.3)
    # the demo bar's banner says what happened, in every tab
    for tab in ("Scene", "Objects", "Field", "Robot"):
        page.get_by_role("tab", name=tab).click(force=True)
        assert page.get_by_role("button", name="Play").is_visible()
        assert page.locator(f'[id="{compat.element_id(sb.gui.k_t)}"]').is_visible()
        assert page.get_by_text("reached the goal").first.is_visible()
    page.get_by_role("button", name="Reset").click(force=True)
    ui.wait_for(lambda: sb.loop.runner.time == 0.0, what="the reset")
    page.get_by_role("button", name="Step").click(force=True)
    ui.wait_for(lambda: sb.loop.runner.time == pytest.approx(0.5, abs=1e-6),
                what="one Step: half a second")


def test_probe_tracers_and_the_lesson(teacher: Any, ui: Any) -> None:
    srv, page, sb, (w, h) = teacher
    choose_scene(page, sb, "fig4_holonomic_go_round")
    ui.wait_for(lambda: sb.state.scene_key == "fig4_holonomic_go_round"
                and not sb.state.has_dirty(), what="the default scene")
    sb.state.request_camera("top")
    ui.wait_for(lambda: sb.loop.stats.camera == "top", what="the top view")
    ui.settle(page, 1.5)
    # the probe: click the surface at (0.6, -1.0) and read Phi and v there
    cam = client_of(srv, sb).camera
    res = sb.loop.result
    target = np.array([[0.6, -1.0]])
    z = float(res.height.z_at(target)[0])
    box = page.locator("canvas[data-engine]").bounding_box()
    page.mouse.click(*ui.project(cam, (0.6, -1.0, z), box))
    ui.wait_for(lambda: sb.loop.stats.probe, what="the probe")
    got = sb.loop.stats.probe
    assert math.dist((got["x"], got["y"]), (0.6, -1.0)) < 0.05
    phi = float(potential(res.field, np.array([[got["x"], got["y"]]]))[0])
    assert got["phi"] == pytest.approx(phi, rel=1e-9)
    shown = page.get_by_text("Probe (field) at").first  # the panel's line, under the demo bar
    shown.wait_for()
    text = shown.locator("xpath=ancestor-or-self::p[1]").inner_text()
    assert f"Phi = {phi:.4g}" in text and f"|v| = {got['speed']:.3g}" in text, text
    # tracers: particles flowing with the field, on demand
    page.get_by_text("Tracer particles").first.click(force=True)
    ui.wait_for(lambda: sb.loop.stats.tracers > 3, what="the tracers")
    first = sb.loop.layers.tracers.particles.xy.copy()
    n = sb.loop.stats.tracers
    ui.wait_for(lambda: sb.loop.stats.tracers > n + 5, what="more tracer frames")
    moved = np.linalg.norm(sb.loop.layers.tracers.particles.xy - first, axis=1)
    assert np.median(moved) > 1e-3, "the particles do not flow"
    page.get_by_text("Tracer particles").first.click(force=True)
    ui.wait_for(lambda: "/field/tracers" not in compat.node_names(sb.loop.target.scene),
                what="the tracers gone")
    # the lesson: Next and Back through the saddle-point steps
    choose_scene(page, sb, "lesson_saddle_points")
    ui.wait_for(lambda: sb.state.lesson and sb.state.lesson_step == 0
                and sb.state.scene_key == "fig1_two_obstacles_kt0", what="the lesson's step 1")
    folder = page.get_by_text("Lesson: step 1 of 9")
    folder.first.wait_for()
    assert page.get_by_text("1. Two close obstacles make a saddle").first.is_visible()
    next_button = page.get_by_role("button", name="Next")
    next_button.click(force=True)
    ui.wait_for(lambda: sb.state.lesson_step == 1 and sb.loop.stats.camera == "inspect",
                what="step 2: the saddle's close-up")
    next_button.click(force=True)
    ui.wait_for(lambda: sb.state.scene_key == "fig3_two_obstacles_kt1"
                and sb.state.inspect_index is not None and sb.loop.stats.camera == "inspect",
                what="step 3: fig 3 inspected")
    saddle = sb.loop.result.critical[sb.state.inspect_index]
    assert saddle.kind == "saddle" and 0.002 < saddle.position[0] < 0.003
    if (w, h) == (1920, 1080):
        ui.settle(page, 2.0)
        page.screenshot(path=str(DOCS / "lesson.png"))
    for _ in range(2):  # step 5: the trapped robot
        next_button.click(force=True)
        page.wait_for_timeout(300)
    ui.wait_for(lambda: sb.state.lesson_step == 4
                and sb.state.scene_key == "fig4_holonomic_trapped_kt0", what="step 5")
    ui.wait_for(lambda: sb.loop.runner.stuck_kind == "saddle", timeout=120,
                what="the robot stuck at the saddle")
    page.get_by_text("stuck at a saddle").first.wait_for()
    next_button.click(force=True)  # step 6: k_t up, it escapes
    ui.wait_for(lambda: sb.state.scene.field.k_t == 0.5, what="k_t raised")
    ui.wait_for(lambda: sb.loop.runner.shown == "reached_goal", timeout=180,
                what="the escape to the goal")
    page.get_by_role("button", name="Back").click(force=True)
    ui.wait_for(lambda: sb.state.lesson_step == 4, what="Back")
