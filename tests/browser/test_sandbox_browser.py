"""The sandbox in a real browser: pixels on the canvas and server state after real input.

One server and one tab serve the single-tab tests in order (page loads are the slow part
under software WebGL); the classroom tests open more tabs. Clicks use ``force=True``: still
real mouse clicks at the element, but without Playwright's wait for two identical
animation frames, which takes seconds while software WebGL renders other tabs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.sandbox import viser_compat as compat
from app.sandbox.selection import Target
from tests.browser.helpers import pick_option

pytestmark = pytest.mark.browser



@pytest.fixture(scope="module")
def tab(context: Any, make_server: Any, ui: Any) -> tuple[Any, Any, Any]:
    """(server, page, sandbox) of the default scene, one sandbox per tab."""
    srv = make_server()
    page, sb = ui.open_sandbox(context, srv)
    return srv, page, sb


def slider_click(page: Any, handle: Any, fraction: float) -> None:
    """Click a viser slider's track at ``fraction`` of its width (a real mouse click)."""
    loc = page.locator(f'[id="{compat.element_id(handle)}"]')
    loc.scroll_into_view_if_needed()
    box = loc.bounding_box()
    page.mouse.click(box["x"] + fraction * box["width"], box["y"] + box["height"] / 2)


def _signature(sb: Any) -> tuple[Any, ...]:
    """What the field layers showed in the last update: critical points and line count."""
    st = sb.loop.stats
    return (tuple((c.kind, round(c.position[0], 6), round(c.position[1], 6))
                  for c in st.critical), st.n_segments)


def _wait_drawn(ui: Any, sb: Any, updates: int) -> None:
    ui.wait_for(lambda: sb.loop.stats.updates > updates and not sb.state.has_dirty(),
                what="the field update")


def test_surface_drawn_on_canvas(tab: Any, ui: Any) -> None:
    _, page, sb = tab
    with_surface = ui.canvas_pixels(page)
    # hide the field layers server-side: what is left is the background and small objects
    nodes = sb.loop.layers.field.nodes
    assert nodes.surface is not None
    nodes.surface.visible = False
    if nodes.streamlines is not None:
        nodes.streamlines.visible = False
    ui.settle(page, 1.0)
    without = ui.canvas_pixels(page)
    nodes.surface.visible = True
    if nodes.streamlines is not None:
        nodes.streamlines.visible = True
    f_with, f_without = ui.coloured_fraction(with_surface), ui.coloured_fraction(without)
    assert f_with > 0.15, f"surface covers only {f_with:.1%} of the canvas"
    assert f_with > 3 * f_without, (f_with, f_without)


def test_kt_slider_changes_field(tab: Any, ui: Any) -> None:
    _, page, sb = tab
    ui.settle(page, 0.5)
    before_sig, before_px = _signature(sb), ui.canvas_pixels(page)
    k_t0 = sb.state.scene.field.k_t
    updates = sb.loop.stats.updates
    slider_click(page, sb.gui.k_t, 0.1)  # near the left end: k_t about -4
    ui.wait_for(lambda: sb.state.scene.field.k_t != k_t0, what="k_t to change")
    _wait_drawn(ui, sb, updates)
    ui.settle(page)
    k_t1 = sb.state.scene.field.k_t
    assert k_t1 < -2.0, k_t1
    after_sig = _signature(sb)
    assert after_sig[0] != before_sig[0], "critical points did not move"
    assert after_sig[1] != before_sig[1], "streamlines did not change"
    diff = np.abs(ui.canvas_pixels(page).astype(int) - before_px.astype(int)).sum(-1)
    assert (diff > 60).mean() > 0.02, "the canvas did not change"
    # the loop wrote the new value back: the page shows it
    assert abs(float(sb.gui.k_t.value) - k_t1) < 1e-9


def number_box(page: Any, handle: Any) -> Any:
    """The number box a viser slider or number input shows (where a user types)."""
    el = page.locator(f'[id="{compat.element_id(handle)}"]')
    if el.evaluate("e => e.tagName") == "INPUT":
        return el
    return el.locator("xpath=..").locator("input.mantine-NumberInput-input")


def type_number(page: Any, handle: Any, text: str) -> None:
    box = number_box(page, handle)
    box.click(force=True)
    box.press("Control+a")
    box.type(text)
    box.press("Enter")
    box.evaluate("e => e.blur()")


def test_typed_values_are_clamped_to_the_control(tab: Any, ui: Any) -> None:
    """viser does not enforce a slider's range: a typed 1e12 (the page keeps "112") on the
    4..30 density slider once reached the server and a million streamlines froze the page."""
    _, page, sb = tab
    page.get_by_role("tab", name="Field").click(force=True)
    # (the top of the density range is not typed here: 30 per side is over 100k segments,
    # a minute of software WebGL; k_t below checks the upper clamp)
    type_number(page, sb.gui.density, "-5")
    ui.wait_for(lambda: sb.state.view.streamline_density == 4, what="density clamped to 4")
    box = number_box(page, sb.gui.density)
    ui.wait_for(lambda: box.input_value() == "4", what="the page to show 4")
    type_number(page, sb.gui.density, "8")
    ui.wait_for(lambda: sb.state.view.streamline_density == 8, what="density back to 8")
    k_t0 = sb.state.scene.field.k_t
    type_number(page, sb.gui.k_t, "1e12")
    ui.wait_for(lambda: sb.state.scene.field.k_t == 5.0, what="k_t clamped to 5")
    ui.wait_for(lambda: number_box(page, sb.gui.k_t).input_value() == "5", what="k_t shown")
    type_number(page, sb.gui.k_t, str(k_t0))
    ui.wait_for(lambda: sb.state.scene.field.k_t == k_t0, what="k_t restored")
    assert sb.loop.is_alive()


def _node_names(sb: Any) -> set[str]:
    """Scene nodes the sandbox's client currently has (viser drops removed ones)."""
    return compat.node_names(sb.loop.target.scene)


def title(stem: str) -> str:
    """The scene list shows titles (scenes in lesson order), not file names."""
    from qhcore.scene import resolve_scene

    return resolve_scene(stem).name


def choose(page: Any, handle: Any, option: str) -> None:
    """Pick an option of a viser dropdown with the mouse."""
    pick_option(page, handle, option)


def test_scene_dropdown_leaves_nothing_stale(tab: Any, ui: Any) -> None:
    """From the default scene (3 critical points, a robot) to fig3 (2 points, no robot):
    the third marker, the robot, its sensor circle and trail used to stay on screen."""
    _, page, sb = tab
    page.get_by_role("tab", name="Scene").click(force=True)
    default = sb.state.scene.name
    choose(page, sb.gui.scene_select, title("fig3_two_obstacles_kt1"))
    page.get_by_text("0.0025", exact=False).first.wait_for(timeout=60000)  # its description
    ui.wait_for(lambda: len(sb.loop.stats.critical) == 2 and not sb.state.has_dirty(),
                what="fig3's field")
    ui.settle(page, 1.0)
    names = _node_names(sb)
    stale = {n for n in names if n.startswith(("/critical/p2", "/robot", "/objects/robot",
                                                "/objects/human"))}
    assert not stale, stale
    choose(page, sb.gui.scene_select, title("fig4_holonomic_go_round"))
    ui.wait_for(lambda: sb.state.scene.name == default and not sb.state.has_dirty()
                and "/robot" in _node_names(sb), what="the default scene again")
    ui.settle(page, 1.0)


def test_drag_moves_obstacle_and_field(tab: Any, ui: Any) -> None:
    """A real mouse drag on obstacle 1's transform gizmo (its y arrow) in the page."""
    srv, page, sb = tab
    grab = ui.grab_obstacle_gizmo(srv, page, sb, 1)
    assert list(sb.loop.layers.gizmos.handles) == [Target.obstacle(1)]
    before_xy = sb.state.scene.obstacles[1].position
    before_sig, before_px = _signature(sb), ui.canvas_pixels(page)
    updates = sb.loop.stats.updates
    # live: the field follows while the button is still down
    ui.drag_up(page, grab, before_release=lambda: ui.wait_for(
        lambda: sb.loop.stats.updates > updates, what="a live update during the drag"))
    ui.wait_for(lambda: not sb.state.dragging, what="the drag to end")
    _wait_drawn(ui, sb, updates)
    ui.settle(page)
    after_xy = sb.state.scene.obstacles[1].position
    assert after_xy[1] > before_xy[1] + 0.1, (before_xy, after_xy)
    assert abs(after_xy[0] - before_xy[0]) < 0.05, "the y arrow moves along y only"
    assert _signature(sb)[0] != before_sig[0], "critical points did not follow"
    diff = np.abs(ui.canvas_pixels(page).astype(int) - before_px.astype(int)).sum(-1)
    assert (diff > 60).mean() > 0.02, "the canvas did not change"


def test_bad_upload_shows_error_and_keeps_scene(tab: Any, ui: Any, tmp_path: Path) -> None:
    _, page, sb = tab
    page.get_by_role("tab", name="Scene").click(force=True)
    scene_before = sb.state.scene
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "x"\nbounds = [[0, 0], [1, 1]]\n[field]\nk_t = "fast"\n')
    page.locator('input[type="file"]').first.set_input_files(str(bad))
    # the message as a notification (visible from any tab), whole, and in the panel
    note = page.locator(".mantine-Notification-description").get_by_text("broken.toml: field.k_t")
    note.wait_for(timeout=60000)
    assert note.inner_text().startswith("Upload rejected: broken.toml: field.k_t: ")
    assert note.inner_text().endswith("the current scene is kept.")
    assert page.get_by_test_id("floating-panel").get_by_text("broken.toml: field.k_t").count() \
        or page.get_by_text("broken.toml: field.k_t").count() == 2
    assert sb.state.scene is scene_before
    # and an unparseable one
    worse = tmp_path / "worse.json"
    worse.write_text("{not json")
    page.locator('input[type="file"]').first.set_input_files(str(worse))
    page.get_by_text("invalid JSON").first.wait_for(timeout=60000)
    assert sb.state.scene is scene_before


def test_good_upload_then_back_to_the_static_scene(tab: Any, ui: Any, tmp_path: Path) -> None:
    """The dropdown names the uploaded file; choosing the static scene it replaced works
    (the dropdown kept showing it, so picking it again changed nothing)."""
    _, page, sb = tab
    page.get_by_role("tab", name="Scene").click(force=True)
    default = sb.state.scene
    good = tmp_path / "my_oval.toml"
    good.write_text((Path(__file__).resolve().parents[2] / "static_scenes" /
                     "rankine_oval.toml").read_text())
    page.locator('input[type="file"]').first.set_input_files(str(good))
    ui.wait_for(lambda: sb.state.scene.name != default.name, what="the uploaded scene")
    page.get_by_text("Loaded my_oval.toml").first.wait_for(timeout=60000)
    select = page.locator(f'[id="{compat.element_id(sb.gui.scene_select)}"]')
    ui.wait_for(lambda: select.input_value() == "upload: my_oval.toml",
                what="the dropdown to name the upload")
    choose(page, sb.gui.scene_select, title("fig4_holonomic_go_round"))
    from qhcore.scene import resolve_scene

    fresh = resolve_scene("fig4_holonomic_go_round")  # (an earlier test dragged `default`)
    ui.wait_for(lambda: sb.state.scene == fresh and not sb.state.has_dirty(),
                what="the default scene again")
    ui.settle(page, 1.0)


def test_obstacle_editor_and_download(tab: Any, ui: Any) -> None:
    _, page, sb = tab
    page.get_by_role("tab", name="Scene").click(force=True)
    n = len(sb.state.scene.obstacles)
    page.get_by_role("tab", name="Objects").click(force=True)
    page.get_by_role("button", name="Add obstacle").click(force=True)
    ui.wait_for(lambda: len(sb.state.scene.obstacles) == n + 1, what="the new obstacle")
    ui.wait_for(lambda: Target.obstacle(n) in sb.loop.layers.gizmos.handles, what="its gizmo")
    page.get_by_role("button", name="Remove selected").click(force=True)
    ui.wait_for(lambda: len(sb.state.scene.obstacles) == n, what="the removal")
    page.get_by_role("tab", name="Scene").click(force=True)
    with page.expect_download(timeout=60000) as info:
        page.get_by_role("button", name="Download scene (.json)").click(force=True)
    download = info.value
    assert download.suggested_filename.endswith(".json")
    import json

    from qhcore.scene import parse_scene

    saved = parse_scene(json.loads(Path(download.path()).read_text()))
    assert saved == sb.state.scene


def test_play_moves_robot(tab: Any, ui: Any) -> None:
    _, page, sb = tab
    page.get_by_role("tab", name="Robot").click(force=True)
    page.get_by_role("button", name="Reset").click(force=True)
    ui.wait_for(lambda: sb.loop.runner.time == 0.0, what="the reset")
    x0, y0 = sb.loop.runner.pose.x, sb.loop.runner.pose.y
    before_px = ui.canvas_pixels(page)
    page.get_by_role("button", name="Play").click(force=True)
    ui.wait_for(lambda: sb.loop.runner.time > 0.4, what="the simulation to run")
    page.get_by_role("button", name="Pause").click(force=True)
    ui.settle(page)
    x1, y1 = sb.loop.runner.pose.x, sb.loop.runner.pose.y
    assert np.hypot(x1 - x0, y1 - y0) > 0.05, ((x0, y0), (x1, y1))
    diff = np.abs(ui.canvas_pixels(page).astype(int) - before_px.astype(int)).sum(-1)
    assert (diff > 60).mean() > 0.001, "the robot did not move on the canvas"
    assert "/robot_trail" in _node_names(sb)
    page.get_by_role("button", name="Reset").click(force=True)
    ui.wait_for(lambda: sb.loop.runner.time == 0.0 and not sb.state.has_dirty(),
                what="the reset")
    ui.wait_for(lambda: "/robot_trail" not in _node_names(sb), what="the old trail to go")


def test_tabs_are_independent_by_default(tab: Any, small_context: Any, ui: Any) -> None:
    srv, page, sb = tab
    page2, sb2 = ui.open_sandbox(small_context, srv)
    assert sb2 is not sb
    k_t_other = sb2.state.scene.field.k_t
    page.get_by_role("tab", name="Field").click(force=True)
    k_t0 = sb.state.scene.field.k_t
    slider_click(page, sb.gui.k_t, 0.9)
    ui.wait_for(lambda: sb.state.scene.field.k_t != k_t0, what="k_t to change in tab 1")
    ui.settle(page2, 1.0)
    assert sb2.state.scene.field.k_t == k_t_other
    assert float(sb2.gui.k_t.value) == k_t_other
    page2.close()
    ui.wait_for(lambda: sb2.state.closed, what="tab 2's sandbox to be torn down")
    page.close()  # the last single-tab test: free the CPU for the next server
    ui.wait_for(lambda: sb.state.closed, what="tab 1's sandbox to be torn down")


def test_shared_mode_is_one_scene(small_context: Any, make_server: Any, ui: Any) -> None:
    srv = make_server(shared=True)
    page1, sb1 = ui.open_sandbox(small_context, srv)
    page2, sb2 = ui.open_sandbox(small_context, srv)
    assert sb1 is sb2
    k_t0 = sb1.state.scene.field.k_t
    slider_click(page1, sb1.gui.k_t, 0.9)  # k_t is in the demo bar, above the tabs
    ui.wait_for(lambda: sb1.state.scene.field.k_t != k_t0, what="k_t to change")
    k_t1 = sb1.state.scene.field.k_t
    # tab 2 shows the new value in its own page
    thumb = page2.locator(f'[id="{compat.element_id(sb1.gui.k_t)}"] [role="slider"]')
    ui.wait_for(lambda: abs(float(thumb.get_attribute("aria-valuenow")) - k_t1) < 1e-6,
                what="tab 2's slider to follow")
    page1.close()
    page2.close()
