"""The control panel, made from its declarations (:data:`app.sandbox.controls.PANEL`):
:func:`build_panel` creates the typed handles, :func:`wire` attaches each control's
callback and :func:`sync_panel` writes the state's values back.

Callbacks only record intent in the state, and ignore events without a client
(``event.client is None``): those come from the loop writing values back, not from a
user. They get only values the inbound gate let through (of the control's type, within
its range: see :func:`inputs`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import viser
import viser.uplot

from app.sandbox import edits
from app.sandbox.controls import (
    PANEL,
    Binding,
    Button,
    ButtonGroup,
    Checkbox,
    Dropdown,
    Folder,
    Input,
    Intent,
    Item,
    ObstacleKey,
    Plot,
    SceneKey,
    SimSetting,
    Slider,
    Tabs,
    Text,
    Upload,
    Vector2,
    ViewSetting,
)
from app.sandbox.scene_menu import SceneMenu
from app.sandbox.state import SandboxState, Snapshot

__all__ = ["GuiHandles", "build_panel", "declarations", "inputs", "sync_panel", "wire"]


@dataclass
class GuiHandles:
    """Every input and output of the panel, typed (viser's examples style); each field is
    a declaration's ``name`` in :data:`~app.sandbox.controls.PANEL`."""

    # the demo bar, above the tabs: visible from every tab
    sim_buttons: viser.GuiButtonGroupHandle
    """Play, Pause, Step (a stride of :data:`~app.sandbox.simulation.STEP_S` s), Reset."""
    k_t: viser.GuiSliderHandle[float]
    banner: viser.GuiMarkdownHandle
    """Simulated time and what happened (the outcome)."""
    camera_buttons: viser.GuiButtonGroupHandle
    presentation: viser.GuiCheckboxHandle
    tracers: viser.GuiCheckboxHandle
    trace: viser.GuiCheckboxHandle
    trace_plot: viser.GuiHtmlHandle
    """The trace's x and y against k_t, the current k_t dashed (shown with the trace)."""
    probe: viser.GuiMarkdownHandle
    """Phi, v and |v| where the surface was last clicked."""
    key: viser.GuiHtmlHandle
    """The key's HTML, hidden here: the page shows it over the 3D view (app.sandbox.page)."""
    lesson_folder: viser.GuiFolderHandle
    lesson_text: viser.GuiMarkdownHandle
    lesson_nav: viser.GuiButtonGroupHandle
    # scene
    scene_select: viser.GuiDropdownHandle[str]
    description: viser.GuiMarkdownHandle
    upload: viser.GuiUploadButtonHandle
    download: viser.GuiButtonHandle
    message: viser.GuiMarkdownHandle
    # objects
    target_select: viser.GuiDropdownHandle[str]
    position: viser.GuiVector2Handle
    obstacle_select: viser.GuiDropdownHandle[str]
    ob_q: viser.GuiNumberHandle[float]
    ob_circulation: viser.GuiNumberHandle[float]
    ob_radius: viser.GuiNumberHandle[float]
    ob_shape: viser.GuiDropdownHandle[str]
    ob_add: viser.GuiButtonHandle
    ob_remove: viser.GuiButtonHandle
    # field
    k_g: viser.GuiSliderHandle[float]
    k: viser.GuiSliderHandle[float]
    uniform_speed: viser.GuiSliderHandle[float]
    uniform_angle_deg: viser.GuiSliderHandle[float]
    surface: viser.GuiDropdownHandle[str]
    height_scale: viser.GuiSliderHandle[float]
    legend: viser.GuiHtmlHandle
    show_streamlines: viser.GuiCheckboxHandle
    density: viser.GuiSliderHandle[int]
    show_arrows: viser.GuiCheckboxHandle
    obstacle_style: viser.GuiDropdownHandle[str]
    critical_list: viser.GuiMarkdownHandle
    critical_select: viser.GuiDropdownHandle[str]
    inspect: viser.GuiButtonHandle
    # robot and human
    time_scale: viser.GuiSliderHandle[float]
    sim_status: viser.GuiMarkdownHandle
    max_speed: viser.GuiSliderHandle[float]
    sensor_range: viser.GuiSliderHandle[float]
    sensor_noise: viser.GuiSliderHandle[float]
    human_speed: viser.GuiSliderHandle[float]
    follow_distance: viser.GuiSliderHandle[float]
    safety_distance: viser.GuiSliderHandle[float]
    speed_plot: viser.GuiUplotHandle
    steer_plot: viser.GuiUplotHandle
    distance_plot: viser.GuiUplotHandle


def declarations(items: tuple[Item, ...] = PANEL) -> Iterator[Item]:
    """Every declaration of the panel, depth first, in the panel's order."""
    for item in items:
        yield item
        if isinstance(item, Folder):
            yield from declarations(item.items)
        elif isinstance(item, Tabs):
            for tab in item.tabs:
                yield from declarations(tab.items)


DECLARED: tuple[Item, ...] = tuple(declarations())
"""Every declaration, flat, in the panel's order."""


# -- build -----------------------------------------------------------------------------


def build_panel(gui: viser.GuiApi, menu: SceneMenu) -> GuiHandles:
    """Create the panel (its values are written by :func:`sync_panel` once the loop has
    taken the first snapshot)."""
    made: dict[str, Any] = {}
    _build(gui, PANEL, menu, made)
    return GuiHandles(**made)


def _build(gui: viser.GuiApi, items: tuple[Item, ...], menu: SceneMenu,
           made: dict[str, Any]) -> None:
    for item in items:
        if isinstance(item, Folder):
            with gui.add_folder(item.label, visible=item.visible,
                                expand_by_default=item.expand) as folder:
                _build(gui, item.items, menu, made)
            if item.name is not None:
                made[item.name] = folder
        elif isinstance(item, Tabs):
            group = gui.add_tab_group()
            for tab in item.tabs:
                with group.add_tab(tab.label, tab.icon):
                    _build(gui, tab.items, menu, made)
        else:
            made[item.name] = _widget(gui, item, menu)


def _widget(gui: viser.GuiApi, d: Input | Text | Plot, menu: SceneMenu) -> Any:
    if isinstance(d, Slider):
        if d.number:
            return gui.add_number(d.label, d.initial, min=d.lo, max=d.hi, step=d.step,
                                  hint=d.hint)
        if d.integer:
            return gui.add_slider(d.label, int(d.lo), int(d.hi), int(d.step), int(d.initial),
                                  hint=d.hint)
        return gui.add_slider(d.label, d.lo, d.hi, d.step, d.initial, hint=d.hint)
    if isinstance(d, Checkbox):
        return gui.add_checkbox(d.label, d.initial, hint=d.hint)
    if isinstance(d, Dropdown):
        options, initial = d.entries(menu) if d.entries is not None else (d.options, d.initial)
        return gui.add_dropdown(d.label, options, initial_value=initial, hint=d.hint)
    if isinstance(d, ButtonGroup):
        return gui.add_button_group(d.label, d.options)
    if isinstance(d, Button):
        return gui.add_button(d.label, icon=d.icon)
    if isinstance(d, Upload):
        return gui.add_upload_button(d.label, icon=d.icon, mime_type="*/*")
    if isinstance(d, Vector2):
        return gui.add_vector2(d.label, d.initial, step=d.step)
    if isinstance(d, Text):
        return (gui.add_html if d.html else gui.add_markdown)(d.initial, visible=d.visible)
    return _empty_plot(gui, d)


def _empty_plot(gui: viser.GuiApi, d: Plot) -> viser.GuiUplotHandle:
    t = np.zeros(2)
    return gui.add_uplot(
        data=(t, np.zeros(2)),
        series=(viser.uplot.Series(label="t, s"),
                viser.uplot.Series(label=d.label, stroke=d.colour, width=2)),
        title=d.title, aspect=2.0,
        scales={"x": viser.uplot.Scale(time=False, auto=False, range=(0.0, 1.0)),
                "y": viser.uplot.Scale(auto=True)},
        axes=(viser.uplot.Axis(label="t, s"), viser.uplot.Axis(label=d.label, size=64)),
    )


def inputs(h: GuiHandles) -> list[Any]:
    """Every control of the panel a client can set (what the inbound gate checks: a
    control's type and range are its handle's, made from its declaration)."""
    names = {d.name for d in DECLARED
             if isinstance(d, Slider | Checkbox | Dropdown | ButtonGroup | Button | Upload
                           | Vector2)}
    return [getattr(h, f.name) for f in fields(h) if f.name in names]


# -- wire ------------------------------------------------------------------------------


def wire(h: GuiHandles, state: SandboxState, menu: SceneMenu) -> None:
    """Attach every control's callback; each records an intent in the state and returns."""
    for d in DECLARED:
        if not isinstance(d, Slider | Checkbox | Dropdown | ButtonGroup | Button | Upload
                          | Vector2):
            continue
        act, own = None, None
        if isinstance(d, Slider | Checkbox | Dropdown) and d.edits is not None:
            act = _binding_action(d, d.edits, state)
        if not isinstance(d, Slider | Checkbox):
            own = d.on
        if act is None and own is None:
            continue  # (a list the gate checks and another control reads)
        handle = getattr(h, d.name)
        cb = _callback(state, h, menu, own, act)
        if isinstance(d, Button | ButtonGroup):
            handle.on_click(cb)
        elif isinstance(d, Upload):
            handle.on_upload(cb)
        else:
            handle.on_update(cb)


def _callback(state: SandboxState, h: GuiHandles, menu: SceneMenu,
              own: Callable[[Intent, Any], None] | None,
              act: Callable[[Any], None] | None) -> Callable[[viser.GuiEvent[Any]], None]:
    def cb(event: viser.GuiEvent[Any]) -> None:
        if event.client is None:  # a value written back by the loop
            return
        value = event.target.value
        if own is not None:
            own(Intent(state, h, menu, event.client), value)
        elif act is not None:
            act(value)
    return cb


def _binding_action(d: Slider | Checkbox | Dropdown, b: Binding,
                    state: SandboxState) -> Callable[[Any], None]:
    """What a control that edits a scene key, a view setting or the simulation does."""
    if isinstance(b, SceneKey):
        path = b.path

        def edit_key(v: Any) -> None:
            state.edit_scene(edits.set_key(path, float(v)))
        return edit_key
    if isinstance(b, ObstacleKey):
        key = b.key

        def edit_selected(v: Any) -> None:
            value = str(v) if key == "shape" else float(v)
            state.edit_selected(lambda s, i: edits.set_obstacle(i, key, value)(s), "gizmos")
        return edit_selected
    if isinstance(b, ViewSetting):
        name, choices = b.name, b.choices
        cast: Callable[[Any], Any] = (
            bool if isinstance(d, Checkbox) else
            int if isinstance(d, Slider) and d.integer else
            float if isinstance(d, Slider) else
            choices.__getitem__ if choices is not None else str)
        return lambda v: state.set_view(**{name: cast(v)})
    return lambda v: state.control_sim(time_scale=float(v))


# -- sync ------------------------------------------------------------------------------


def sync_panel(h: GuiHandles, snap: Snapshot) -> None:
    """Write the snapshot's values into the panel: the scene's keys (greyed out where
    the scene lacks their part, ranges and steps scaled to the scene where declared), the
    view settings, the simulation's, and what the controls with their own sync show."""
    for d in DECLARED:
        name = getattr(d, "name", None)
        if name is None:
            continue
        handle = getattr(h, name)
        b = getattr(d, "edits", None)
        if isinstance(b, SceneKey):
            assert isinstance(d, Slider)
            _show_key(handle, d, b, snap)
        elif isinstance(b, ObstacleKey):
            _show_obstacle_key(handle, b, snap)
        elif isinstance(b, ViewSetting):
            value = getattr(snap.view, b.name)
            if b.choices is not None:
                value = next(k for k, v in b.choices.items() if v == value)
            handle.value = value
        elif isinstance(b, SimSetting):
            handle.value = getattr(snap.sim, b.name)
        shows = getattr(d, "shows", None)
        if shows is not None:
            shows(handle, snap)


def _show_key(handle: Any, d: Slider, b: SceneKey, snap: Snapshot) -> None:
    scene = snap.scene
    if not b.applies(scene):
        handle.disabled = True
        handle.value = d.initial  # the scene file's default, never the last scene's value
        return
    handle.disabled = False
    raw = b.read(scene)
    if d.top is not None:
        handle.max = d.top(scene.extent, 0.0 if raw is None else raw)
    if d.step_for is not None:
        handle.step = d.step_for(scene.extent)
    value = float(handle.max) if raw is None else raw  # unset (no sensor limit): the top
    if d.wrap_deg:
        value = (value + 180.0) % 360.0 - 180.0
    if d.clamp:
        value = min(max(value, float(handle.min)), float(handle.max))
    handle.value = value


def _show_obstacle_key(handle: Any, b: ObstacleKey, snap: Snapshot) -> None:
    i = snap.selected
    if i is None or i >= len(snap.scene.obstacles):
        handle.disabled = True
        return
    handle.disabled = False
    handle.value = getattr(snap.scene.obstacles[i], b.key)
