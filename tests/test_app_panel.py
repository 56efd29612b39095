"""The panel made from its declarations (app.sandbox.controls, app.sandbox.panel): every
control built once with its declared label and range, its callback recording intent in
the state (stand-in handles fire the events), its value written back from the state;
scene edits, selection targets and the scene menu it uses."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import fields
from typing import Any

import pytest
import viser

from app.sandbox import edits
from app.sandbox.controls import CONTRACT_LABELS, PANEL, Slider, target_entries
from app.sandbox.panel import GuiHandles, build_panel, declarations, inputs, sync_panel, wire
from app.sandbox.scene_menu import SceneMenu, scene_titles
from app.sandbox.selection import Target, default_target, target_position, targets
from app.sandbox.state import SandboxState
from qhcore.scene import SceneError, resolve_scene


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def _state(key: str = "fig4_holonomic_go_round") -> SandboxState:
    s = resolve_scene(key)
    return SandboxState(scene=s, initial_scene=s, scene_key=key,
                        selected=0 if s.obstacles else None)


class Stand:
    """A stand-in for a viser GUI handle: it keeps the callbacks it is given, and
    :meth:`fire` sends them an event as a user's page would."""

    def __init__(self, value: Any = None) -> None:
        self.value = value
        self.callbacks: list[Callable[[Any], None]] = []
        self.options: tuple[str, ...] = ()

    def on_update(self, cb: Callable[[Any], None]) -> None:
        self.callbacks.append(cb)

    on_click = on_upload = on_update

    def fire(self, value: Any, client: Any = "a tab") -> None:
        self.value = value
        event = type("Event", (), {"client": client, "target": self})()
        for cb in self.callbacks:
            cb(event)


def _stand_ins() -> GuiHandles:
    return GuiHandles(**{f.name: Stand() for f in fields(GuiHandles)})


def test_every_declaration_is_one_handle_and_the_contract_labels_are_there(
        server: viser.ViserServer) -> None:
    st = _state()
    h = build_panel(server.gui, SceneMenu.for_start(st.scene_key, st.scene))
    named = [d.name for d in declarations() if getattr(d, "name", None)]
    assert len(named) == len(set(named)) == len(fields(GuiHandles))  # one each, all typed
    labels = {str(getattr(getattr(h, f.name), "label", "")) for f in fields(h)}
    options = {o for f in fields(h) for o in getattr(getattr(h, f.name), "options", ())}
    assert set(CONTRACT_LABELS) <= labels | options
    # the ranges the gate clamps to are the declared ones
    for d in declarations():
        if isinstance(d, Slider):
            handle = getattr(h, d.name)
            assert (float(handle.min), float(handle.max)) == (d.lo, d.hi), d.label
    assert len(inputs(h)) > 20 and all(hasattr(x, "value") for x in inputs(h))
    assert h.scene_select.value == st.scene.name
    assert list(h.scene_select.options) == list(scene_titles())


def test_callbacks_record_intent_and_ignore_values_written_back() -> None:
    st = _state()
    h = _stand_ins()
    wire(h, st, SceneMenu.for_start(st.scene_key, st.scene))
    h.k_t.fire(0.7, client=None)  # the loop writing a value back: nothing happens
    assert st.scene.field.k_t == 0.5  # (the scene's own)
    h.k_t.fire(0.7)
    assert st.scene.field.k_t == 0.7
    h.surface.fire("log10 speed |v|")
    h.density.fire(12)
    h.presentation.fire(True)
    assert (st.view.surface, st.view.streamline_density, st.view.presentation) == \
        ("log_speed", 12, True)
    h.time_scale.fire(3.0)
    h.sim_buttons.fire("Play")
    assert st.sim.playing and st.sim.time_scale == 3.0
    h.ob_q.fire(0.5)
    h.ob_shape.fire("circle")
    assert st.scene.obstacles[0].q == 0.5 and st.scene.obstacles[0].shape == "circle"
    h.target_select.fire("goal (0.00, 1.00)")
    assert st.target == Target("goal")
    h.position.fire((0.25, 1.25))
    assert st.scene.goal is not None and st.scene.goal.position == (0.25, 1.25)
    h.ob_add.fire(True)
    assert len(st.scene.obstacles) == 3 and st.target == Target.obstacle(2)
    h.camera_buttons.fire("Top view")
    assert st.camera_request == "top"
    h.k.fire(0.0)  # the scene refuses goal.k = 0: one line, the scene kept
    assert st.scene.goal.k > 0 and st.message.startswith("goal.k: ")


def test_sync_writes_the_scene_and_greys_out_what_it_lacks(server: viser.ViserServer) -> None:
    st = _state("fig6_car_follows_human")
    h = build_panel(server.gui, SceneMenu.for_start(st.scene_key, st.scene))
    sync_panel(h, st.take())
    robot, human = st.scene.robot, st.scene.human
    assert robot is not None and human is not None
    assert h.k_g.disabled and h.k.disabled  # with a human, the human is the goal
    assert not h.human_speed.disabled and h.human_speed.value == human.speed
    assert h.follow_distance.value == human.follow_distance
    assert h.follow_distance.max == pytest.approx(max(st.scene.extent, 2 * human.follow_distance))
    assert h.max_speed.value == robot.max_speed and h.sim_buttons.visible
    st.load_scene(resolve_scene("rankine_oval"), "rankine_oval")  # no robot, no human
    sync_panel(h, st.take())
    assert h.max_speed.disabled and h.max_speed.value == 1.0  # the default, not the last
    assert h.human_speed.disabled and not h.sim_buttons.visible
    assert h.scene_select.value == resolve_scene("rankine_oval").name


def test_the_panel_follows_the_declarations() -> None:
    """Tabs in the panel's order; each slider declared once with a range that holds its
    initial value."""
    tabs = [i for i in PANEL if type(i).__name__ == "Tabs"]
    assert [t.label for t in tabs[0].tabs] == ["Scene", "Objects", "Field", "Robot"]
    for d in declarations():
        if isinstance(d, Slider):
            assert d.lo <= d.initial <= d.hi, d.label


# -- what the panel's callbacks use ----------------------------------------------------


def test_targets_parse_and_format_and_name_their_object() -> None:
    s = resolve_scene("fig6_car_follows_human")
    for t in targets(s):
        assert Target.parse(str(t)) == t and t.exists_in(s)
        assert target_position(s, t) == tuple(float(c) for c in (
            s.obstacles[t.index].position if t.index is not None
            else getattr(s, t.kind).position))
    for bad in ("obstacle", "obstacle:x", "goal:1", "door"):
        with pytest.raises(ValueError):
            Target.parse(bad)
    with pytest.raises(ValueError):
        Target("obstacle")  # an obstacle needs its index
    assert default_target(s, None) == (Target("goal") if s.goal is not None else Target("human"))
    assert default_target(s, 1) == Target.obstacle(1)
    assert not Target.obstacle(99).exists_in(s)
    entries = target_entries(s)
    assert list(entries.values()) == targets(s)


def test_edits_name_the_key_they_refuse() -> None:
    s = resolve_scene("fig4_holonomic_go_round")
    with pytest.raises(SceneError, match="this scene has no human"):
        edits.set_key("human.speed", 1.0)(s)
    with pytest.raises(ValueError, match=r"obstacles has 2 items"):
        edits.set_key("obstacles[5].q", 1.0)(s)
    with pytest.raises(SceneError, match=r"goal\.k"):
        edits.set_key("goal.k", 0.0)(s)
    assert edits.set_obstacle(1, "radius", 0.07)(s).obstacles[1].radius == 0.07
    assert edits.set_obstacle(0, "shape", "circle")(s).obstacles[0].shape == "circle"
    assert len(edits.remove_obstacle(0)(s).obstacles) == 1
    assert edits.add_obstacle(s).obstacles[-1].position == pytest.approx(
        (s.xmin + 0.7 * (s.xmax - s.xmin), s.ymin + 0.5 * (s.ymax - s.ymin)))
    with pytest.raises(SceneError, match="this scene has no human"):
        edits.move(Target("human"), (0.0, 0.0))(s)


def test_the_scene_menu_offers_shipped_scenes_the_start_scene_and_the_upload() -> None:
    start = resolve_scene("rankine_oval").with_updates(name="my own")
    menu = SceneMenu.for_start("my own", start)
    options, current = menu.initial_entries()
    assert current == "my own" and options[0] == "my own"
    assert menu.choose("my own") == (start, "my own")
    assert menu.choose(resolve_scene("rankine_oval").name)[1] == "rankine_oval"
    with pytest.raises(SceneError, match="No shipped scene is called"):
        menu.choose("../../etc/passwd")
    menu.remember_upload("upload: a.toml", start)
    assert menu.choose("upload: a.toml") == (start, "upload: a.toml")
