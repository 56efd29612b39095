"""Each drawing layer without the sandbox server: a bare ``viser.ViserServer`` on port 0
(no tab connected) is the scene and panel it draws on, a field frame computed in-process
is what it draws, and the scheduler's table says when it is drawn."""

from __future__ import annotations

from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import viser

from app.sandbox import viser_compat as compat
from app.sandbox.compute import FieldFrame, FieldRequest, compute_frame
from app.sandbox.layers.axes import AxesLayer
from app.sandbox.layers.camera import CameraLayer
from app.sandbox.layers.context import DrawContext, DrawTarget, LoopStats
from app.sandbox.layers.field import FieldLayer
from app.sandbox.layers.gizmos import GizmosLayer
from app.sandbox.layers.labels import LabelsLayer
from app.sandbox.layers.objects import SELECTED_RGB, ObjectsLayer
from app.sandbox.layers.panel import NoticesLayer, PanelLayer
from app.sandbox.layers.probe import ProbeLayer
from app.sandbox.layers.robot import RobotLayer
from app.sandbox.layers.tracers import TracersLayer
from app.sandbox.loop import REDRAWS, redraws, what_changed
from app.sandbox.panel import GuiHandles, build_panel
from app.sandbox.scene_menu import SceneMenu
from app.sandbox.selection import Target
from app.sandbox.simulation import SimRunner
from app.sandbox.state import SandboxState, Snapshot
from app.sandbox.trace import TRACE_DRAG
from qhcore.scene import Scene, resolve_scene


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def panel(server: viser.ViserServer) -> GuiHandles:
    s = resolve_scene("fig4_holonomic_go_round")
    return build_panel(server.gui, SceneMenu.for_start("fig4_holonomic_go_round", s))


def frame_of(scene: Scene, surface: str = "phi", trace: bool = False) -> FieldFrame:
    return compute_frame(FieldRequest(scene, 1600, surface, 1.0, 4, arrows=True,
                                      trace=TRACE_DRAG if trace else None))


class Tab:
    """A stand-in for a viser client: its camera and the notifications it was sent."""

    def __init__(self) -> None:
        self.notes: list[tuple[str, str]] = []
        self.camera = SimpleNamespace(update_timestamp=0.0, image_height=800)

    def add_notification(self, title: str, body: str, **_kw: Any) -> None:
        self.notes.append((title, body))


def context(server: viser.ViserServer, panel: GuiHandles, state: SandboxState,
            changed: set[str] | None = None, frame: FieldFrame | None = None,
            snap: Snapshot | None = None, tabs: list[Tab] | None = None,
            runner: SimRunner | None = None) -> DrawContext:
    snap = state.take() if snap is None else snap
    target = DrawTarget(scene=server.scene, gui=server.gui, atomic=server.atomic,
                        clients=lambda: tabs or [])  # type: ignore[arg-type,return-value]
    return DrawContext(snap, frame_of(snap.scene) if frame is None else frame,
                       frozenset(changed if changed is not None else snap.dirty), target,
                       panel, state, LoopStats(), runner or SimRunner(snap.scene), 0.05)


def state_of(key: str = "fig4_holonomic_go_round") -> SandboxState:
    s = resolve_scene(key)
    return SandboxState(scene=s, initial_scene=s, selected=0 if s.obstacles else None)


def nodes(server: viser.ViserServer, prefix: str) -> set[str]:
    return {n for n in compat.node_names(server.scene) if n.startswith(prefix)}


# -- the scheduler's table ---------------------------------------------------------------


def test_the_table_names_every_change_and_layer() -> None:
    from app.sandbox.loop import ORDER
    from app.sandbox.state import ALL_LAYERS

    assert set(ALL_LAYERS) - {"field"} <= set(REDRAWS)  # every dirty layer has a row
    assert set().union(*REDRAWS.values()) == set(ORDER)  # every layer is drawn after something


def test_what_changed_decides_what_is_redrawn() -> None:
    st = state_of()
    st.take()
    st.mark("labels")  # a camera move: the labels only
    assert redraws(what_changed(st.take(), False, False, False)) == ["labels"]
    st.edit_scene(lambda s: s)  # an edit: the field frame, then everything on it
    snap = st.take()
    assert redraws(what_changed(snap, True, True, False)) == [
        "axes", "field", "panel", "notices", "gizmos", "objects", "labels", "probe",
        "tracers", "robot"]
    # a drag frame while paused: the robot stands still (redrawn when the drag ends)
    st.set_dragging(True, Target.obstacle(1))
    st.drag_edit(Target.obstacle(1), lambda s: s)
    snap = st.take()
    assert "robot" not in redraws(what_changed(snap, True, True, False))
    st.control_sim(playing=True)  # ... unless the simulation plays
    st.take()
    st.drag_edit(Target.obstacle(1), lambda s: s)
    snap = st.take()
    assert "robot" not in snap.dirty and "robot" in redraws(what_changed(snap, True, True, False))
    # tracers flowing: only they move; a close-up is made again on a new frame
    assert redraws(what_changed(st.take(), False, False, True)) == ["tracers"]
    st.inspect(0)
    snap = st.take()
    assert "camera" in redraws(what_changed(snap, False, False, False))
    assert "frame in close-up" in what_changed(snap, True, False, False)


# -- the layers --------------------------------------------------------------------------


def test_field_layer_draws_the_frame_and_its_panel_parts(server: Any, panel: Any) -> None:
    clicks: list[object] = []
    layer = FieldLayer(on_click=clicks.append)
    st = state_of()
    st.set_view(show_arrows=True)
    ctx = context(server, panel, st)
    layer.draw(ctx)
    assert {"/field/surface", "/field/streamlines", "/field/arrows"} <= nodes(server, "/field")
    assert ctx.stats.updates == 1 and ctx.stats.n_segments == len(ctx.frame.line_points) > 0
    assert ctx.stats.last_bytes >= len(ctx.frame.surface_glb)
    assert "saddle" in panel.critical_list.content and "Colour: Phi" in panel.legend.content
    assert panel.critical_select.options[0].startswith("0: ")
    layer.close_up(ctx, True)
    assert layer.nodes.surface is not None and not layer.nodes.surface.visible
    assert layer.nodes.streamlines is not None and not layer.nodes.streamlines.visible
    layer.close_up(ctx, False)
    assert layer.nodes.surface.visible and layer.nodes.streamlines.visible


def test_the_robots_view_falls_back_to_log_speed_without_a_robot(server: Any,
                                                                  panel: Any) -> None:
    st = state_of("rankine_oval")  # no robot
    st.set_view(surface="robot")
    ctx = context(server, panel, st, frame=frame_of(st.scene, "log_speed"))
    assert ctx.surface == "log_speed"
    FieldLayer().draw(ctx)
    assert "Colour: log10 |v|," in panel.legend.content


def test_axes_layer_is_redrawn_only_when_the_bounds_or_size_change(server: Any,
                                                                   panel: Any) -> None:
    layer = AxesLayer()
    ctx = context(server, panel, state_of())
    layer.draw(ctx)
    first = layer.nodes.frame
    assert {"/axes/lines", "/axes/x_name", "/axes/y_name"} <= nodes(server, "/axes")
    layer.draw(ctx)
    assert layer.nodes.frame is first  # nothing sent again
    layer.close_up(ctx, True)
    assert first is not None and not first.visible
    layer.draw(context(server, panel, state_of("fig6_car_follows_human")))
    assert layer.nodes.frame is not first and compat.is_removed(first)


def test_objects_layer_draws_and_moves_objects_and_picks_on_click(server: Any,
                                                                  panel: Any) -> None:
    st = state_of()
    layer = ObjectsLayer()
    ctx = context(server, panel, st)
    layer.draw(ctx)
    got = nodes(server, "/objects/")
    assert {"/objects/obstacle_0", "/objects/obstacle_1", "/objects/goal",
            "/objects/robot_start"} <= got
    assert tuple(layer.nodes.handles["/objects/obstacle_0"].color) == SELECTED_RGB
    box = layer.nodes.handles["/objects/obstacle_1"]
    st.edit_scene(lambda s: s.replace_obstacle(1, position=(0.3, 0.0)))
    layer.draw(context(server, panel, st))
    assert layer.nodes.handles["/objects/obstacle_1"] is box  # moved in place
    assert box.position[0] == pytest.approx(0.3)
    st.select_target(Target("goal"))
    layer.draw(context(server, panel, st))
    assert tuple(layer.nodes.handles["/objects/obstacle_0"].color) != SELECTED_RGB


def test_gizmo_layer_puts_one_gizmo_on_the_selected_object(server: Any, panel: Any) -> None:
    st = state_of()
    layer = GizmosLayer()
    layer.draw(context(server, panel, st, {"gizmos"}))
    assert list(layer.handles) == [Target.obstacle(0)]
    assert nodes(server, "/drag/") == {"/drag/obstacle_0"}
    st.select_target(Target("goal"))
    layer.draw(context(server, panel, st, {"gui"}))
    assert list(layer.handles) == [Target("goal")] and nodes(server, "/drag/") == {"/drag/goal"}
    st.set_view(presentation=True)  # no gizmos on a projector
    ctx = context(server, panel, st)
    layer.draw(ctx)
    assert layer.handles == {}
    st.set_view(presentation=False)
    ctx = context(server, panel, st)
    layer.draw(ctx)
    layer.close_up(ctx, True)
    assert not layer.handles[Target("goal")].visible


def test_labels_layer_marks_every_critical_point_and_writes_the_key(server: Any,
                                                                    panel: Any) -> None:
    st = state_of()
    st.set_view(trace=True)
    snap = st.take()
    ctx = context(server, panel, st, snap=snap, frame=frame_of(snap.scene, trace=True))
    layer = LabelsLayer()
    layer.draw(ctx)
    n = len(ctx.frame.critical)
    assert n > 0 and len(layer.critical.markers) == len(layer.critical.labels) == n
    assert layer.critical.labels[0].text.startswith("0: ")
    assert {"/trace/paths", "/trace/now"} <= nodes(server, "/trace")
    assert ctx.stats.trace_branches == len(ctx.frame.trace.branches) > 0
    assert panel.trace_plot.visible and "data-trace-plot" in panel.trace_plot.content
    assert "Surface: Phi" in panel.key.content
    assert not layer.due()  # just laid out
    layer.close_up(ctx, True)
    assert layer.critical.frame is not None and not layer.critical.frame.visible


def test_camera_layer_makes_the_close_up_and_hides_the_rest(server: Any, panel: Any) -> None:
    st = state_of()
    field, objects = FieldLayer(), ObjectsLayer()
    ctx = context(server, panel, st)
    field.draw(ctx)
    objects.draw(ctx)
    layer = CameraLayer([field, objects])
    st.inspect(0)
    ctx = context(server, panel, st, frame=ctx.frame)
    layer.draw(ctx)
    assert {"/inspect", "/inspect/surface", "/inspect/point"} <= nodes(server, "/inspect")
    assert field.nodes.surface is not None and not field.nodes.surface.visible
    assert objects.nodes.frame is not None and not objects.nodes.frame.visible
    st.inspect(None)
    layer.draw(context(server, panel, st, frame=ctx.frame))
    assert nodes(server, "/inspect") == set() and field.nodes.surface.visible
    # the top view looks straight down on what matters
    position, look_at = layer.pose(ctx, "top", None)
    down = np.asarray(look_at) - np.asarray(position)
    assert down[2] / np.linalg.norm(down) < -0.999


def test_probe_layer_shows_the_field_where_the_surface_was_clicked(server: Any,
                                                                   panel: Any) -> None:
    st = state_of()
    layer = ProbeLayer(st)
    ctx = context(server, panel, st)
    layer.draw(ctx)
    assert panel.probe.content.startswith("_Click the surface")
    # a click straight down at (0.5, 0.5): the ray meets the surface there
    layer.on_surface_click(SimpleNamespace(ray_origin=(0.5, 0.5, 50.0),
                                           ray_direction=(0.0, 0.0, -1.0)))
    assert st.probe == pytest.approx((0.5, 0.5), abs=1e-6)
    ctx = context(server, panel, st, frame=ctx.frame)
    layer.draw(ctx)
    assert {"/probe", "/probe/dot", "/probe/label"} <= nodes(server, "/probe")
    assert "Phi = " in panel.probe.content and ctx.stats.probe["x"] == pytest.approx(0.5)
    v = ctx.frame.probe.velocity(np.array([[0.5, 0.5]]))[0]
    assert ctx.stats.probe["vx"] == pytest.approx(float(v[0]))


def test_tracers_layer_flows_and_goes(server: Any, panel: Any) -> None:
    st = state_of()
    layer = TracersLayer(seed=1)
    st.set_view(tracers=True)
    ctx = context(server, panel, st)
    layer.draw(ctx)
    assert layer.particles is not None and "/field/tracers" in nodes(server, "/field")
    first = layer.particles.xy.copy()
    layer.draw(context(server, panel, st, {"tick"}, frame=ctx.frame))
    assert np.linalg.norm(layer.particles.xy - first, axis=1).max() > 0
    st.set_view(tracers=False)
    layer.draw(context(server, panel, st, frame=ctx.frame))
    assert layer.particles is None and "/field/tracers" not in nodes(server, "/field")


def test_robot_layer_builds_the_car_and_writes_the_banner_and_plots(server: Any,
                                                                    panel: Any) -> None:
    st = state_of("fig6_car_follows_human")
    objects = ObjectsLayer()
    layer = RobotLayer(objects)
    runner = SimRunner(st.scene)
    ctx = context(server, panel, st, runner=runner)
    objects.draw(ctx)
    layer.draw(ctx)
    assert layer.nodes.front_left is not None  # a car: its front wheels steer
    assert panel.banner.content.startswith("**t = 0.00 s**")
    for _ in range(20):
        runner.step()
    ctx = context(server, panel, st, {"robot"}, frame=ctx.frame, runner=runner)
    layer.draw(ctx)
    assert ctx.stats.sim_time == pytest.approx(runner.time) and runner.time > 0
    assert ctx.stats.plot_range[1] == pytest.approx(runner.time)
    assert layer.nodes.frame is not None
    assert layer.nodes.frame.position[0] == pytest.approx(runner.pose.x)
    layer.close_up(ctx, True)
    assert not layer.nodes.frame.visible


def test_panel_layer_writes_the_scene_back_and_notices_notify_once(server: Any,
                                                                   panel: Any) -> None:
    st = state_of("fig6_car_follows_human")  # a human: the goal's sliders are greyed out
    st.edit_scene(lambda s: s.with_updates(field=s.field.model_copy(update={"k_t": 0.75})))
    st.set_message("obstacles: at most 200 are allowed")
    tab = Tab()
    ctx = context(server, panel, st, tabs=[tab])
    PanelLayer().draw(ctx)
    assert panel.k_t.value == 0.75 and panel.k_g.disabled and not panel.human_speed.disabled
    robot = st.scene.robot
    assert robot is not None and robot.sensor_range is not None
    assert panel.sensor_range.max == pytest.approx(max(2 * st.scene.extent, robot.sensor_range))
    assert panel.message.visible and "at most 200" in panel.message.content
    notices = NoticesLayer()
    notices.draw(ctx)
    notices.draw(ctx)  # the same message is not notified twice
    assert tab.notes == [("Refused", "obstacles: at most 200 are allowed")]
