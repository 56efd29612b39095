"""Sandbox state and intents without a browser: coalescing, edits, drags, every scene."""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import numpy as np
import pytest

from app.sandbox.camera import interest_box, overview_pose, top_pose, view_range
from app.sandbox.edits import move, set_key
from app.sandbox.selection import Target, target_position, targets
from app.sandbox.state import SandboxState
from qhcore.scene import list_static_scenes, load_scene, resolve_scene
from tests.limit_corners import CORNERS, corner_bounds, corner_id, corner_scene
from tests.waiting import wait_for


def _state() -> SandboxState:
    s = resolve_scene("fig4_holonomic_go_round")
    return SandboxState(scene=s, initial_scene=s)


def test_latest_wins() -> None:
    st = _state()
    st.take()
    for x in (0.2, 0.3, 0.4, 0.5):
        st.edit_scene(move(Target.obstacle(1), (x, 0.0)))
    snap = st.take()
    assert "field" in snap.dirty
    assert snap.scene.obstacles[1].position == (0.5, 0.0)
    assert not st.take().dirty  # one snapshot for the whole burst


def test_an_edit_abandons_the_compute_in_flight_a_drag_does_not() -> None:
    """The loop's compute for a snapshot is abandoned by the next scene edit (once), or
    at once when one came before it started watching; drag moves wait for the next
    snapshot, so a frame computed during a drag is always drawn."""
    st = _state()
    snap = st.take()
    fired: list[str] = []
    st.watch_compute(snap.scene_version, lambda: fired.append("stale"))
    st.drag_edit(Target.obstacle(1), move(Target.obstacle(1), (0.3, 0.0)))
    st.set_view(height_scale=2.0)  # a view change is not an edit of the scene
    assert fired == []
    st.edit_scene(set_key("field.k_t", 0.7))
    st.edit_scene(set_key("field.k_t", 0.8))
    assert fired == ["stale"]
    st.unwatch_compute()
    st.watch_compute(snap.scene_version, lambda: fired.append("late"))  # already stale
    assert fired == ["stale", "late"]
    snap = st.take()  # (applies the drag: a new version)
    st.watch_compute(snap.scene_version, lambda: fired.append("load"))
    st.load_scene(resolve_scene("rankine_oval"))
    assert fired == ["stale", "late", "load"]


def test_bad_edit_keeps_scene_and_says_why() -> None:
    st = _state()
    before = st.scene
    # the goal inside an obstacle, a band the wrong way round, a non-number
    assert not st.edit_scene(move(Target.obstacle(0), st.scene.goal.position))
    assert st.scene is before and "goal.position" in st.message
    assert not st.edit_scene(set_key("human.speed", 1.0))
    assert "no human" in st.message
    assert not st.edit_scene(set_key("field.k_t", float("nan")))
    assert st.scene is before
    assert st.edit_scene(set_key("field.k_t", 2.0))
    assert st.scene.field.k_t == 2.0 and st.message == ""


def test_editing_an_obstacle_another_tab_removed() -> None:
    # Shared sandbox: tab A selected obstacle 1, tab B removed it; A's edit and remove must
    # say so and change nothing (they read the selection and the scene under one lock).
    st = _state()
    st.select(1)
    assert st.remove_selected()  # "tab B"
    assert len(st.scene.obstacles) == 1 and st.selected == 0
    st.selected = 1  # tab A's stale selection
    before = st.scene
    assert not st.edit_selected(lambda s, i: s.replace_obstacle(i, q=0.5))
    assert not st.remove_selected()
    assert st.scene is before and st.message == "Select an obstacle first."
    st.selected = 0
    assert st.edit_selected(lambda s, i: s.replace_obstacle(i, q=0.5))
    assert st.scene.obstacles[0].q == 0.5 and st.message == ""
    assert st.remove_selected() and st.scene.obstacles == () and st.selected is None


def test_a_repeating_draw_error_is_logged_once_and_retried_slower(
        capsys: pytest.CaptureFixture[str]) -> None:
    from app.sandbox.loop import ERROR_RETRY_S, SandboxLoop

    st = _state()
    calls: list[float] = []

    class Broken(SandboxLoop):
        def pass_once(self) -> None:
            calls.append(time.perf_counter())
            raise RuntimeError("mesh has no vertices")

    loop = Broken(st, None, None, None)  # type: ignore[arg-type]  # never drawn
    loop.start()
    time.sleep(2.5)
    st.close()
    loop.join(timeout=5)
    err = capsys.readouterr().err
    assert err.count("Traceback") == 1 and "mesh has no vertices" in err
    assert "RuntimeError: mesh has no vertices" in st.message
    gaps = [b - a for a, b in itertools.pairwise(calls)]
    assert 3 <= len(calls) <= 6  # 0.2, 0.4, 0.8, 1.6 s apart instead of 12 retries
    assert gaps[0] >= ERROR_RETRY_S[0] and gaps[-1] > 2 * gaps[0]


def _project(position: tuple[float, ...], look_at: tuple[float, ...], fov: float,
             aspect: float, pts: np.ndarray) -> np.ndarray:
    """Pinhole projection to normalised view coordinates: |x|, |y| <= 1 is on screen."""
    eye, target = np.asarray(position), np.asarray(look_at)
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = pts - eye
    depth = rel @ fwd
    t = math.tan(fov / 2)
    return np.stack(((rel @ right) / (depth * t * aspect), (rel @ up) / (depth * t)), axis=-1)


@pytest.mark.parametrize("aspect", [0.8, 1.0, 1.6, 2.4])
@pytest.mark.parametrize("key", ["fig4_holonomic_go_round", "fig6_car_follows_human",
                                 "rankine_oval"])
def test_overview_frames_what_matters(key: str, aspect: float) -> None:
    """The obstacles, goal, robot and its sensor circle, human and its path (the interest
    box) fill the view; in the car scene that is a part of the 160 m bounds."""
    scene = resolve_scene(key)
    fov = math.radians(75.0)
    position, look_at = overview_pose(scene, fov, aspect)
    (x0, y0), (x1, y1) = interest_box(scene)
    box = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1)
                    for z in (0.0, 0.25 * scene.extent)])
    uv = _project(position, look_at, fov, aspect, box)
    assert np.abs(uv).max() <= 0.98  # all of it on screen
    # and not lost in the middle: it spans most of the limiting side
    assert max(np.ptp(uv[:, 0]), np.ptp(uv[:, 1])) / 2 > 0.7


def test_top_view_looks_down_with_y_up_the_screen() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    position, look_at = top_pose(scene, math.radians(75.0), 1.6)
    down = np.asarray(look_at) - np.asarray(position)
    assert down[2] / np.linalg.norm(down) < -0.999  # straight down (but for a hair)
    uv = _project(position, look_at, math.radians(75.0), 1.6,
                  np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]))
    assert uv[0, 1] > uv[1, 1] and uv[2, 0] > uv[0, 0]  # +y is up, +x is right


def test_targets_cover_every_draggable() -> None:
    s = resolve_scene("fig6_car_follows_human")
    names = targets(s)
    assert Target("human") in names and Target("robot") in names
    assert sum(n.kind == "obstacle" for n in names) == len(s.obstacles)
    moved = move(Target("human"), (1.0, 2.0))(s)
    assert target_position(moved, Target("human")) == (1.0, 2.0)


def test_sim_controls() -> None:
    st = _state()
    st.take()
    st.control_sim(playing=True, time_scale=3.0)
    st.control_sim(step=True)
    snap = st.take()
    assert snap.sim.step_requests == 1 and not snap.sim.playing
    assert snap.sim.time_scale == 3.0
    assert st.take().sim.step_requests == 0


@pytest.mark.parametrize("path", list_static_scenes(), ids=lambda p: p.stem)
def test_every_static_scene_draws_and_runs(path) -> None:  # type: ignore[no-untyped-def]
    """A shared sandbox (no browser) computes, draws and steps every shipped scene."""
    from app.sandbox.server import SandboxServer

    srv = SandboxServer(load_scene(path), port=0, shared=True)
    try:
        sb = srv.shared_sandbox
        assert sb is not None
        t0 = time.monotonic()
        while sb.loop.stats.updates == 0 and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        assert sb.loop.stats.updates > 0
        if sb.state.scene.robot is not None:
            for _ in range(3):
                sb.state.control_sim(step=True)
            t0 = time.monotonic()
            while sb.loop.runner.time == 0.0 and time.monotonic() - t0 < 30:
                time.sleep(0.05)
            assert sb.loop.runner.time > 0.0
        sb.state.set_view(surface="log_speed", show_arrows=True)
        sb.state.inspect(0 if sb.loop.stats.critical else None)
        n = sb.loop.stats.updates
        t0 = time.monotonic()
        while (sb.loop.stats.updates == n or sb.state.has_dirty()) and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        time.sleep(0.2)
        assert sb.state.message == ""  # the loop reports its own errors here
    finally:
        srv.stop()


def test_car_stands_on_the_surface_not_in_it() -> None:
    """On a slope the level car body stood at the height of its reference point (the front
    axle), so its rear wheels sank into the surface; it stands on its highest wheel now."""
    import numpy as np

    from app.sandbox.server import SandboxServer

    srv = SandboxServer(resolve_scene("fig6_car_follows_human"), port=0, shared=True)
    try:
        sb = srv.shared_sandbox
        assert sb is not None
        t0 = time.monotonic()
        while (sb.loop.layers.robot.nodes.frame is None or sb.state.has_dirty()) and \
                time.monotonic() - t0 < 30:
            time.sleep(0.05)
        time.sleep(0.2)
        loop = sb.loop
        assert loop.layers.robot.nodes.frame is not None
        # a car: four wheels, the front ones steer
        assert loop.layers.robot.nodes.front_left is not None
        robot = sb.state.scene.robot
        assert robot is not None and robot.wheelbase is not None and robot.track is not None
        pose = loop.runner.pose
        c, s = np.cos(pose.theta), np.sin(pose.theta)
        wheels = np.array([[x * c - y * s + pose.x, x * s + y * c + pose.y]
                           for x in (0.0, -robot.wheelbase)
                           for y in (robot.track / 2, -robot.track / 2)])
        assert loop.result is not None
        ground = loop.result.height.z_at(wheels)
        assert np.ptp(ground) > 0.05, "the start is on a slope (else this tests nothing)"
        z = float(loop.layers.robot.nodes.frame.position[2])
        assert z >= float(ground.max()) - 1e-3, (z, ground)
    finally:
        srv.stop()


# -- limits ----------------------------------------------------------------------------


@pytest.mark.parametrize("corner", CORNERS, ids=corner_id)
def test_the_camera_sees_every_scene_inside_the_limits(corner: tuple[str, int, int]) -> None:
    """viser's fixed clipping planes (0.01 to 1000) hid a 1 mm scene in front of the near
    plane and a 100 km one behind the far plane; they scale with the scene now."""
    scene = corner_scene(corner_bounds(*corner))
    near, far, closest, farthest = view_range(scene.extent)
    for pose in (overview_pose(scene, math.radians(75.0), 1.6),
                 top_pose(scene, math.radians(75.0), 1.6)):
        position, look_at = np.asarray(pose[0]), np.asarray(pose[1])
        (x0, y0), (x1, y1) = scene.bounds
        corners = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1)
                            for z in (0.0, 0.25 * scene.extent)])
        depth = np.linalg.norm(corners - position, axis=1)
        assert near < depth.min() and depth.max() < far
        assert closest < np.linalg.norm(position - look_at) < farthest
    # a close-up (the Fig. 3 saddle 1e-6 of the extent from a centre) comes in front of it
    half = 1e-6 * scene.extent
    assert view_range(scene.extent, close=3.0 * half)[0] < 3.0 * half


def test_a_scene_that_fails_to_draw_is_taken_back(monkeypatch: pytest.MonkeyPatch) -> None:
    """A scene that passes validation but whose frame cannot be computed: the panel showed
    it while the view kept the last one. Now the state goes back to the scene the view
    shows (its panel, its dropdown entry) and says why in one line."""
    from app.sandbox import compute
    from app.sandbox.server import SandboxServer

    real = compute.compute_frame

    def failing(req: compute.FieldRequest, check: Any = None) -> compute.FieldFrame:
        if req.scene.name.startswith("cannot draw"):
            raise ValueError("step 3.6 is too long\nfor the grid")
        return real(req, check)

    monkeypatch.setattr(compute, "compute_frame", failing)
    srv = SandboxServer(resolve_scene("fig4_holonomic_go_round"), port=0, shared=True,
                        workers=0)
    try:
        sb = srv.shared_sandbox
        assert sb is not None
        st, gui, loop = sb.state, sb.loop.gui, sb.loop
        # (the first pass drawn to its end: it sets `updated` last)
        assert wait_for(lambda: loop.updated.is_set() and not st.has_dirty())
        good, key = st.scene, st.scene_key
        bad = resolve_scene("rankine_oval").with_updates(name="cannot draw: an oval")
        loop.updated.clear()
        st.load_scene(bad, "upload: oval.json")  # an upload, as the panel's button does
        # the failure, then a whole pass drawn (of the scene that came back)
        assert wait_for(lambda: "Could not draw" in st.message and st.scene is good
                     and loop.updated.is_set(), timeout=30)
        assert st.scene is good and st.initial_scene is good and st.scene_key == key
        assert "\n" not in st.message and "ValueError: step 3.6 is too long for" in st.message
        assert "Could not draw that scene" in st.message
        shown = gui.description.content  # (markdown-escaped)
        assert "holonomic robot goes round" in shown and "an oval" not in shown
        assert "Could not draw" in gui.message.content and gui.message.visible
        assert loop.result is not None and loop.result.field.n_obstacles == len(good.obstacles)
        assert st.drawn is not None and st.drawn.scene is good
        # an edit that cannot be drawn goes back too (and the scene stays editable)
        loop.updated.clear()
        assert st.edit_scene(lambda s: s.with_updates(name="cannot draw: renamed"))
        assert wait_for(lambda: loop.updated.is_set() and st.scene is good
                     and "Could not draw" in st.message)
        assert st.edit_scene(lambda s: s.with_updates(name="fine"))
        assert wait_for(lambda: st.drawn is not None and st.drawn.scene.name == "fine")
        assert gui.description.content.startswith("### fine")
    finally:
        srv.stop()


def test_the_201st_obstacle_is_refused_with_a_message() -> None:
    """Obstacles cap what a redraw costs (1000 clicks on Add obstacle once made a redraw
    take 30 s): the click past the limit says so and the scene stays."""
    from app.sandbox.server import SandboxServer
    from app.sandbox.wire import WireClient, has_surface
    from qhcore.scene import MAX_OBSTACLES

    base = resolve_scene("fig4_holonomic_go_round")
    full = base.with_updates(obstacles=[
        {"position": [-1.4 + 0.014 * i, 1.4], "q": 0.001, "radius": 0.005}
        for i in range(MAX_OBSTACLES)])
    srv = SandboxServer(full, port=0, shared=True, workers=0)
    c = WireClient(srv.url)
    try:
        c.hello()
        c.until(has_surface)
        sb = srv.shared_sandbox
        assert sb is not None
        c.click("Add obstacle")
        assert wait_for(lambda: "obstacles" in sb.state.message)
        msg = sb.state.message
        assert "at most 200" in msg and "\n" not in msg, msg
        assert len(sb.state.scene.obstacles) == MAX_OBSTACLES
    finally:
        c.close()
        srv.stop()
