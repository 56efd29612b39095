"""The sandbox's control panel: typed GUI handles and callbacks that only record intent.

Every callback ignores events without a client (``event.client is None``): those come from
the loop writing values back into the panel (after a scene load), not from a user.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.uplot

from app.sandbox.safe_text import plain_text, untrusted_markdown
from app.sandbox.state import SandboxState, ViewParams
from qhcore.scene import (
    Scene,
    SceneError,
    list_static_scenes,
    parse_scene_text,
    resolve_scene,
)

MAX_UPLOAD_BYTES = 1 << 20
"""Largest scene file an upload may carry (1 MiB); larger ones are refused unread."""
UPLOAD_PART_BYTES = 512 * 1024
"""viser's client sends a file in parts of this size."""
UPLOAD_PREFIX = "upload: "
"""The scene dropdown's entry for an uploaded scene (choosing a static one again works)."""
SurfaceLabel = {"Phi (potential)": "phi", "log10 speed |v|": "log_speed",
                "robot's view: log10 |v| it follows": "robot"}
"""Surface choices: the scene's potential, its speed, or the field the robot follows (its
sensor range and fade, the human's role; traps marked)."""


@dataclass
class PlotHandles:
    speed: viser.GuiUplotHandle
    steer: viser.GuiUplotHandle
    distance: viser.GuiUplotHandle


@dataclass
class GuiHandles:
    """Every input and output of the panel, typed (viser's examples style)."""

    # scene
    scene_select: viser.GuiDropdownHandle[str]
    description: viser.GuiMarkdownHandle
    upload: viser.GuiUploadButtonHandle
    download: viser.GuiButtonHandle
    message: viser.GuiMarkdownHandle
    # field
    k_t: viser.GuiSliderHandle[float]
    k_g: viser.GuiSliderHandle[float]
    k: viser.GuiSliderHandle[float]
    uniform_speed: viser.GuiSliderHandle[float]
    uniform_angle_deg: viser.GuiSliderHandle[float]
    # view
    surface: viser.GuiDropdownHandle[str]
    height_scale: viser.GuiSliderHandle[float]
    legend: viser.GuiHtmlHandle
    show_streamlines: viser.GuiCheckboxHandle
    density: viser.GuiSliderHandle[int]
    show_arrows: viser.GuiCheckboxHandle
    obstacle_style: viser.GuiDropdownHandle[str]
    # obstacles
    obstacle_select: viser.GuiDropdownHandle[str]
    ob_q: viser.GuiNumberHandle[float]
    ob_circulation: viser.GuiNumberHandle[float]
    ob_radius: viser.GuiNumberHandle[float]
    ob_shape: viser.GuiDropdownHandle[str]
    ob_add: viser.GuiButtonHandle
    ob_remove: viser.GuiButtonHandle
    # critical points
    critical_list: viser.GuiMarkdownHandle
    critical_select: viser.GuiDropdownHandle[str]
    inspect: viser.GuiButtonHandle
    overview: viser.GuiButtonHandle
    # robot and human
    max_speed: viser.GuiSliderHandle[float]
    sensor_range: viser.GuiSliderHandle[float]
    sensor_noise: viser.GuiSliderHandle[float]
    human_speed: viser.GuiSliderHandle[float]
    follow_distance: viser.GuiSliderHandle[float]
    safety_distance: viser.GuiSliderHandle[float]
    # simulation
    play: viser.GuiButtonHandle
    pause: viser.GuiButtonHandle
    step: viser.GuiButtonHandle
    reset: viser.GuiButtonHandle
    time_scale: viser.GuiSliderHandle[float]
    banner: viser.GuiMarkdownHandle
    sim_status: viser.GuiMarkdownHandle
    plots: PlotHandles


def scene_options() -> dict[str, Path]:
    """Static scene stem -> path."""
    return {p.stem: p for p in list_static_scenes()}


def _empty_plot(gui: viser.GuiApi, title: str, label: str, colour: str) -> viser.GuiUplotHandle:
    t = np.zeros(2)
    return gui.add_uplot(
        data=(t, np.zeros(2)),
        series=(viser.uplot.Series(label="t, s"),
                viser.uplot.Series(label=label, stroke=colour, width=2)),
        title=title, aspect=2.0,
        scales={"x": viser.uplot.Scale(time=False, auto=True)},
    )


def build_gui(gui: viser.GuiApi, scene: Scene, scene_key: str) -> GuiHandles:
    """Create the panel for a scene (values are synced later by :func:`sync_gui`)."""
    options = scene_options()
    keys = list(options)
    if scene_key not in keys:
        keys.insert(0, scene_key)
    tabs = gui.add_tab_group()
    with tabs.add_tab("Scene", viser.Icon.MAP):
        scene_select = gui.add_dropdown("Scene", tuple(keys), initial_value=scene_key)
        description = gui.add_markdown("")
        upload = gui.add_upload_button("Upload scene (.toml/.json)", icon=viser.Icon.UPLOAD,
                                       mime_type="*/*")
        download = gui.add_button("Download scene (.json)", icon=viser.Icon.DOWNLOAD)
        message = gui.add_markdown("")
        with gui.add_folder("Obstacles"):
            obstacle_select = gui.add_dropdown("Selected", ("-",), initial_value="-")
            ob_q = gui.add_number("q (source)", 0.2, min=-100.0, max=100.0, step=0.01)
            ob_circulation = gui.add_number("circulation c", 1.0, min=-100.0, max=100.0,
                                            step=0.1)
            ob_radius = gui.add_number("radius", 0.05, min=0.0, max=1000.0, step=0.01)
            ob_shape = gui.add_dropdown("shape", ("square", "circle"), initial_value="square")
            ob_add = gui.add_button("Add obstacle", icon=viser.Icon.PLUS)
            ob_remove = gui.add_button("Remove selected", icon=viser.Icon.TRASH)
    with tabs.add_tab("Field", viser.Icon.WAVE_SINE):
        k_t = gui.add_slider("k_t (vortex)", -5.0, 5.0, 0.01, 0.0)
        k_g = gui.add_slider("k_g (goal)", 0.01, 10.0, 0.01, 1.0)
        k = gui.add_slider("k (goal shape)", 0.1, 50.0, 0.1, 1.0)
        uniform_speed = gui.add_slider("U (uniform)", 0.0, 5.0, 0.01, 0.0)
        uniform_angle_deg = gui.add_slider("U angle, deg", -180.0, 180.0, 1.0, 0.0)
        with gui.add_folder("View"):
            surface = gui.add_dropdown("Surface", tuple(SurfaceLabel),
                                       initial_value="Phi (potential)")
            height_scale = gui.add_slider("Height scale", 0.0, 4.0, 0.05, 1.0)
            legend = gui.add_html("")
            show_streamlines = gui.add_checkbox("Streamlines", True)
            density = gui.add_slider("Streamline density", 4, 30, 1, 8)
            show_arrows = gui.add_checkbox("Command arrows", False)
            obstacle_style = gui.add_dropdown("Obstacles drawn as", ("paper", "cylinder"),
                                              initial_value="paper")
        with gui.add_folder("Critical points"):
            critical_list = gui.add_markdown("")
            critical_select = gui.add_dropdown("Point", ("-",), initial_value="-")
            inspect = gui.add_button("Inspect (fly + close-up)", icon=viser.Icon.ZOOM_IN)
            overview = gui.add_button("Back to overview", icon=viser.Icon.ZOOM_OUT)
    with tabs.add_tab("Robot", viser.Icon.ROBOT):
        play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
        pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
        step = gui.add_button("Step", icon=viser.Icon.PLAYER_TRACK_NEXT)
        reset = gui.add_button("Reset", icon=viser.Icon.REFRESH)
        time_scale = gui.add_slider("Time scale", 0.1, 10.0, 0.1, 1.0)
        banner = gui.add_markdown("")
        sim_status = gui.add_markdown("")
        max_speed = gui.add_slider("Robot max speed", 0.01, 10.0, 0.01, 1.0)
        sensor_range = gui.add_slider("Sensor range", 0.01, 10.0, 0.01, 1.0)
        sensor_noise = gui.add_slider("Sensor noise (std dev)", 0.0, 1.0, 0.001, 0.0,
                                      hint="Gaussian noise on the sensed positions of the "
                                      "obstacles and the human, drawn every step; the "
                                      "trail shows its effect")
        human_speed = gui.add_slider("Human speed", 0.0, 5.0, 0.01, 1.0)
        follow_distance = gui.add_slider("Follow distance", 0.02, 10.0, 0.01, 2.0)
        safety_distance = gui.add_slider("Safety distance", 0.01, 10.0, 0.01, 1.0)
        with gui.add_folder("Plots", expand_by_default=True):
            plots = PlotHandles(
                speed=_empty_plot(gui, "speed", "|v|, units/s", "#1f77b4"),
                steer=_empty_plot(gui, "steering angle", "phi, deg", "#d62728"),
                distance=_empty_plot(gui, "distance to human", "d, units", "#2ca02c"),
            )
    return GuiHandles(
        scene_select=scene_select, description=description, upload=upload,
        download=download, message=message, k_t=k_t, k_g=k_g, k=k,
        uniform_speed=uniform_speed, uniform_angle_deg=uniform_angle_deg, surface=surface,
        height_scale=height_scale, legend=legend, show_streamlines=show_streamlines,
        density=density, show_arrows=show_arrows, obstacle_style=obstacle_style,
        obstacle_select=obstacle_select, ob_q=ob_q, ob_circulation=ob_circulation,
        ob_radius=ob_radius, ob_shape=ob_shape, ob_add=ob_add, ob_remove=ob_remove,
        critical_list=critical_list, critical_select=critical_select, inspect=inspect,
        overview=overview, max_speed=max_speed, sensor_range=sensor_range,
        sensor_noise=sensor_noise,
        human_speed=human_speed, follow_distance=follow_distance,
        safety_distance=safety_distance, play=play, pause=pause, step=step, reset=reset,
        time_scale=time_scale, banner=banner, sim_status=sim_status, plots=plots,
    )


def load_upload(name: str, content: bytes) -> Scene:
    """The scene in an uploaded file (what *Upload scene* does with it): ``.toml`` or
    ``.json`` only, at most :data:`MAX_UPLOAD_BYTES`, parsed without touching the disk and
    never evaluated (tomllib / json). Raises :class:`SceneError` in one line.

    >>> load_upload("a.txt", b"")
    Traceback (most recent call last):
    ...
    qhcore.scene.SceneError: a.txt: <file>: expected a .toml or .json scene file
    """
    suffix = Path(name).suffix.lower()
    if suffix not in (".toml", ".json"):
        raise SceneError(f"{name}: <file>: expected a .toml or .json scene file")
    if len(content) > MAX_UPLOAD_BYTES:
        raise SceneError(f"{name}: <file>: {len(content) / 1e6:.1f} MB is over the "
                         f"{MAX_UPLOAD_BYTES / 1e6:.1f} MB limit for scene files")
    return parse_scene_text(content, "toml" if suffix == ".toml" else "json", name)


def limit_uploads(gui: viser.GuiApi, upload: viser.GuiUploadButtonHandle,
                  state: SandboxState) -> None:
    """Refuse an upload over :data:`MAX_UPLOAD_BYTES` as soon as it announces itself.

    viser buffers every part of an upload in memory until the last one arrives; a 50 MB
    file would sit there (and then be parsed). This handler runs right after viser's own
    for the announcement: it drops the transfer from viser's buffer (later parts of an
    unknown transfer are discarded as they arrive), tells the client the transfer is over
    (so its progress bar closes) and says why in the panel. The scene is kept.
    """
    from viser import _messages

    uuid = upload._impl.uuid
    max_parts = -(-MAX_UPLOAD_BYTES // UPLOAD_PART_BYTES)

    def on_start(_client_id: int, msg: _messages.FileTransferStartUpload) -> None:
        if msg.source_component_uuid != uuid:
            return
        if 0 <= msg.size_bytes <= MAX_UPLOAD_BYTES and 0 <= msg.part_count <= max_parts:
            return
        gui._current_file_upload_states.pop(msg.transfer_uuid, None)
        gui._websock_interface.queue_message(_messages.FileTransferPartAck(
            source_component_uuid=uuid, transfer_uuid=msg.transfer_uuid,
            transferred_bytes=max(msg.size_bytes, 0), total_bytes=max(msg.size_bytes, 0)))
        name = Path(msg.filename).name or "upload"
        state.set_message(f"Upload rejected: {name}: {msg.size_bytes / 1e6:.1f} MB is over "
                          f"the {MAX_UPLOAD_BYTES / 1e6:.1f} MB limit for scene files; the "
                          "current scene is kept.")

    gui._websock_interface.register_handler(_messages.FileTransferStartUpload, on_start)


# -- scene edits (pure: Scene -> Scene; the state applies them and reports SceneError) -------

def _set_field(key: str, value: float) -> Callable[[Scene], Scene]:
    def edit(s: Scene) -> Scene:
        return s.with_updates(field=s.field.model_copy(update={key: value}))
    return edit


def _set_section(section: str, key: str, value: float) -> Callable[[Scene], Scene]:
    def edit(s: Scene) -> Scene:
        part = getattr(s, section)
        if part is None:
            raise SceneError(f"<edit>: {section}: this scene has no {section}")
        data = part.model_dump(mode="python")
        data[key] = value
        return s.with_updates(**{section: data})
    return edit


def _clamp(value: float, lo: float, hi: float, name: str) -> float:
    """Clamp a typed value; non-finite input raises a clear error for the panel."""
    if not math.isfinite(value):
        raise SceneError(f"<edit>: {name}: must be a finite number")
    return min(max(value, lo), hi)


def in_range(value: object, lo: float, hi: float, name: str) -> float:
    """A control's value clamped to its own [lo, hi]: viser does not enforce a slider's or
    number box's range, so a typed 112 on a 4..30 slider arrives as 112 (and a million
    streamlines would freeze the page). Non-numbers raise :class:`SceneError`.

    >>> in_range(112, 4, 30, "density"), in_range(-5, 4, 30, "density")
    (30.0, 4.0)
    """
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SceneError(f"<edit>: {name}: not a number: {value!r}") from None
    return float(_clamp(v, lo, hi, name))


def connect(h: GuiHandles, state: SandboxState) -> None:
    """Attach callbacks: each records an intent in the state and returns at once.

    Slider and number values are clamped to the control's range first (see
    :func:`in_range`); the loop writes the value that was applied back into the panel.
    """

    def user(fn: Callable[[Any], object]) -> Callable[[viser.GuiEvent[Any]], None]:
        def cb(event: viser.GuiEvent[Any]) -> None:
            if event.client is None:  # a value written back by the loop
                return
            target = event.target
            value = target.value
            if isinstance(target, (viser.GuiSliderHandle, viser.GuiNumberHandle)):
                label = str(target.label)
                try:
                    lo = -math.inf if target.min is None else float(target.min)
                    hi = math.inf if target.max is None else float(target.max)
                    value = in_range(value, lo, hi, label)
                except SceneError as err:
                    state.set_message(str(err).removeprefix("<edit>: "))
                    state.mark("gui")  # show the applied value again
                    return
                if value != target.value:
                    state.mark("gui")  # the panel shows the clamped value
            elif isinstance(target, viser.GuiDropdownHandle) and value not in target.options:
                # a hand-made message: never an option the panel did not offer
                state.set_message(f"Ignored {target.label!s}: {str(value)[:80]!r} is not "
                                  "one of its options.")
                state.mark("gui")
                return
            elif isinstance(target, viser.GuiCheckboxHandle) and not isinstance(value, bool):
                state.mark("gui")
                return
            fn(value)
        return cb

    def section_edit(section: str, key: str) -> Callable[[Any], object]:
        def apply(v: Any) -> object:
            if section == "field":
                return state.edit_scene(_set_field(key, float(v)))
            return state.edit_scene(_set_section(section, key, float(v)))
        return apply

    for section, key, handle in (
        ("field", "k_t", h.k_t), ("field", "uniform_speed", h.uniform_speed),
        ("field", "uniform_angle_deg", h.uniform_angle_deg),
        ("goal", "k_g", h.k_g), ("goal", "k", h.k),
        ("robot", "max_speed", h.max_speed), ("robot", "sensor_range", h.sensor_range),
        ("robot", "sensor_noise", h.sensor_noise),
        ("human", "speed", h.human_speed), ("human", "follow_distance", h.follow_distance),
        ("human", "safety_distance", h.safety_distance),
    ):
        handle.on_update(user(section_edit(section, key)))

    h.surface.on_update(user(lambda v: state.set_view(surface=SurfaceLabel[v])))
    h.height_scale.on_update(user(lambda v: state.set_view(height_scale=float(v))))
    h.show_streamlines.on_update(user(lambda v: state.set_view(show_streamlines=bool(v))))
    h.density.on_update(user(lambda v: state.set_view(streamline_density=int(v))))
    h.show_arrows.on_update(user(lambda v: state.set_view(show_arrows=bool(v))))
    h.obstacle_style.on_update(user(lambda v: state.set_view(obstacle_style=v)))

    def on_select(v: str) -> None:
        state.select(None if v == "-" else int(v.split(":")[0]))
    h.obstacle_select.on_update(user(on_select))

    def edit_selected(key: str, lo: float, hi: float) -> Callable[[Any], None]:
        def apply(v: Any) -> None:
            value = v if key == "shape" else _clamp(float(v), lo, hi, key)
            state.edit_selected(lambda s, i: s.replace_obstacle(i, **{key: value}), "gizmos")
        return apply
    h.ob_q.on_update(user(edit_selected("q", -100.0, 100.0)))
    h.ob_circulation.on_update(user(edit_selected("circulation", -100.0, 100.0)))
    h.ob_radius.on_update(user(edit_selected("radius", 0.0, 1000.0)))
    h.ob_shape.on_update(user(edit_selected("shape", 0.0, 0.0)))

    @h.ob_add.on_click
    def _(_: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        def add(s: Scene) -> Scene:
            (x0, y0), (x1, y1) = s.bounds
            # a free spot near the centre of the view, right of the middle
            pos = (x0 + 0.7 * (x1 - x0), y0 + 0.5 * (y1 - y0))
            proto = s.obstacles[-1].model_dump() if s.obstacles else {
                "q": 0.2, "circulation": 1.0, "radius": 0.02 * s.extent, "shape": "square"}
            proto["position"] = pos
            return s.with_updates(obstacles=[*s.obstacles, proto])
        if state.edit_scene(add, "gizmos"):
            state.select(len(state.scene.obstacles) - 1)

    @h.ob_remove.on_click
    def _(_: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        state.remove_selected()

    uploaded: dict[str, Scene] = {}
    """This sandbox's last uploaded scene by dropdown key (choosing it again reloads it)."""

    def on_scene(v: str) -> None:
        if v in uploaded:
            state.load_scene(uploaded[v], v)
            return
        if v not in scene_options():  # only shipped scenes: never a path from a client
            state.set_message(f"No shipped scene is called {v[:80]!r}.")
            return
        try:
            scene = resolve_scene(v)
        except SceneError as err:
            state.set_message(str(err))
            return
        state.load_scene(scene, v)
    h.scene_select.on_update(user(lambda v: on_scene(v)))

    @h.upload.on_upload
    def _(event: viser.GuiEvent[viser.GuiUploadButtonHandle]) -> None:
        f = event.target.value
        name = Path(f.name).name or "upload"
        try:
            scene = load_upload(name, f.content)
        except SceneError as err:
            state.set_message(f"Upload rejected: {err}; the current scene is kept.")
            return
        key = f"{UPLOAD_PREFIX}{name}"
        uploaded.clear()
        uploaded[key] = scene
        state.load_scene(scene, key)
        state.set_message(f"Loaded {name}.")

    @h.download.on_click
    def _(event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        import json

        from qhcore.scene import scene_to_dict

        client = event.client
        if client is None:
            return
        scene = state.scene
        text = json.dumps(scene_to_dict(scene), indent=2) + "\n"
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in scene.name)[:60]
        client.send_file_download(f"{safe or 'scene'}.json", text.encode("utf-8"),
                                  save_immediately=True)

    h.critical_select.on_update(user(lambda v: None))

    @h.inspect.on_click
    def _(_: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        v = h.critical_select.value
        state.inspect(None if v == "-" else int(v.split(":")[0]))

    @h.overview.on_click
    def _(_: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        state.inspect(None)

    h.play.on_click(lambda _: state.control_sim(playing=True))
    h.pause.on_click(lambda _: state.control_sim(playing=False))
    h.step.on_click(lambda _: state.control_sim(step=True))
    h.reset.on_click(lambda _: state.control_sim(reset=True))
    h.time_scale.on_update(user(lambda v: state.control_sim(time_scale=float(v))))


def _put(handle: Any, value: object) -> None:
    """Write a handle's value (viser's typed setter confuses mypy: "read-only")."""
    handle.value = value


def _set_slider(handle: viser.GuiSliderHandle[float], value: float, hi: float) -> None:
    handle.max = max(float(handle.max), hi)
    _put(handle, min(max(value, float(handle.min)), float(handle.max)))


def sync_gui(h: GuiHandles, scene: Scene, scene_key: str | None) -> None:
    """Write the scene's values into the panel (the loop calls this after a load)."""
    if scene_key:
        if scene_key not in h.scene_select.options:
            # an uploaded scene: listed first, in place of an earlier upload
            static = [o for o in h.scene_select.options if not o.startswith(UPLOAD_PREFIX)]
            h.scene_select.options = (scene_key, *static)
        _put(h.scene_select, scene_key)
    h.description.content = (f"### {plain_text(scene.name)}\n\n"
                             f"{untrusted_markdown(scene.description.strip())}")
    ext = scene.extent
    _set_slider(h.k_t, scene.field.k_t, 5.0)
    _set_slider(h.uniform_speed, scene.field.uniform_speed, 5.0)
    angle = float(scene.field.uniform_angle_deg)
    _put(h.uniform_angle_deg, (angle + 180.0) % 360.0 - 180.0)
    h.k_g.disabled = h.k.disabled = scene.goal is None
    if scene.goal is not None:
        _set_slider(h.k_g, scene.goal.k_g, 10.0)
        _set_slider(h.k, scene.goal.k, 50.0)
    r = scene.robot
    h.max_speed.disabled = h.sensor_range.disabled = h.sensor_noise.disabled = r is None
    h.play.disabled = h.step.disabled = r is None
    if r is not None:
        _set_slider(h.max_speed, r.max_speed, max(10.0, 2 * r.max_speed))
        h.sensor_range.max = max(2.0 * ext, float(r.sensor_range or 0.0))
        h.sensor_range.step = round(ext / 1000.0, 4) or 0.001
        _put(h.sensor_range, float(r.sensor_range) if r.sensor_range else h.sensor_range.max)
        h.sensor_noise.max = max(0.05 * ext, float(r.sensor_noise))
        h.sensor_noise.step = round(ext / 10000.0, 5) or 0.0001
        _put(h.sensor_noise, float(r.sensor_noise))
    hum = scene.human
    for handle in (h.human_speed, h.follow_distance, h.safety_distance):
        handle.disabled = hum is None
    if hum is not None:
        _set_slider(h.human_speed, hum.speed, 5.0)
        for handle, value in ((h.follow_distance, hum.follow_distance),
                              (h.safety_distance, hum.safety_distance)):
            handle.max = max(ext, 2 * value)
            handle.step = round(ext / 1000.0, 4) or 0.001
            _put(handle, value)


def sync_view(h: GuiHandles, view: ViewParams, time_scale: float) -> None:
    """Write the display settings and the time scale back (after a clamped input)."""
    _put(h.height_scale, view.height_scale)
    _put(h.density, view.streamline_density)
    _put(h.time_scale, time_scale)
    _put(h.surface, next(k for k, v in SurfaceLabel.items() if v == view.surface))
    _put(h.show_streamlines, view.show_streamlines)
    _put(h.show_arrows, view.show_arrows)
    _put(h.obstacle_style, view.obstacle_style)


def sync_obstacle_editor(h: GuiHandles, scene: Scene, selected: int | None) -> None:
    opts = tuple(f"{i}: ({o.position[0]:.2f}, {o.position[1]:.2f})"
                 for i, o in enumerate(scene.obstacles)) or ("-",)
    h.obstacle_select.options = opts
    if selected is None or selected >= len(scene.obstacles):
        _put(h.obstacle_select, opts[0])
        for handle in (h.ob_q, h.ob_circulation, h.ob_radius, h.ob_shape, h.ob_remove):
            handle.disabled = True
        return
    _put(h.obstacle_select, opts[selected])
    ob = scene.obstacles[selected]
    for handle in (h.ob_q, h.ob_circulation, h.ob_radius, h.ob_shape, h.ob_remove):
        handle.disabled = False
    _put(h.ob_q, ob.q)
    _put(h.ob_circulation, ob.circulation)
    _put(h.ob_radius, ob.radius)
    _put(h.ob_shape, ob.shape)


def legend_html(mode: str, quantiles: tuple[float, ...]) -> str:
    """A CSS gradient bar (viridis stops) labelled with the values at 0, 25, 50, 75, 100 %
    of the colour map (the map follows the values' quantiles between the clip limits)."""
    stops = "#440154,#472c7a,#3b518b,#2c718e,#21908d,#27ad81,#5cc863,#aadc32,#fde725"
    label = {"phi": "Phi", "log_speed": "log10 |v|",
             "robot": "log10 |v| of the robot's own field"}.get(mode, mode)
    q = list(quantiles) or [0.0, 1.0]
    ticks = [q[round(i * (len(q) - 1) / 4)] for i in range(5)]
    spans = "".join(f"<span>{v:.3g}</span>" for v in ticks)
    return (
        f'<div style="font-size:0.8em;padding:0 0.5em">Colour: {label}, clipped at the 2nd '
        f'and 98th percentiles; height: the same, linear'
        f'<div style="height:10px;border-radius:3px;background:linear-gradient(to right,{stops})">'
        f'</div><div style="display:flex;justify-content:space-between">{spans}</div>'
        f'<div>Streamlines: black-red-yellow = slow to fast</div></div>'
    )
