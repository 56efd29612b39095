"""The sandbox's control panel: typed GUI handles and callbacks that only record intent.

Every callback ignores events without a client (``event.client is None``): those come from
the loop writing values back into the panel (after a scene load), not from a user.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.uplot

from app.sandbox.draw import places
from app.sandbox.interaction import move_target, target_position
from app.sandbox.safe_text import plain_text, untrusted_markdown
from app.sandbox.state import SandboxState, ViewParams
from qhcore.scene import (
    MAX_FILE_BYTES,
    MAX_OBSTACLES,
    LessonStep,
    Scene,
    SceneError,
    load_scene,
    load_static_scene,
    parse_scene_text,
    scenes_in_lesson_order,
    shipped_dir,
)

MAX_UPLOAD_BYTES = MAX_FILE_BYTES
"""Largest scene file an upload may carry (1 MiB, the scene files' limit); larger ones are
refused unread."""
UPLOAD_PART_BYTES = 512 * 1024
"""viser's client sends a file in parts of this size."""
UPLOAD_TIMEOUT_S = 60.0
"""An upload not finished this long after it started is dropped (1 MiB in 60 s: 17 kB/s)."""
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

    # the demo bar, above the tabs: visible from every tab
    sim_buttons: viser.GuiButtonGroupHandle
    """Play, Pause, Step (a stride of :data:`STEP_S` s), Reset."""
    k_t: viser.GuiSliderHandle[float]
    banner: viser.GuiMarkdownHandle
    """Simulated time and what happened (the outcome)."""
    camera_buttons: viser.GuiButtonGroupHandle
    """Overview, Top view."""
    presentation: viser.GuiCheckboxHandle
    tracers: viser.GuiCheckboxHandle
    trace: viser.GuiCheckboxHandle
    """Trace k_t: the critical points' paths over the slider's range."""
    trace_plot: viser.GuiHtmlHandle
    """The trace's x and y against k_t, the current k_t dashed (shown with the trace)."""
    probe: viser.GuiMarkdownHandle
    """Phi, v and |v| where the surface was last clicked."""
    key: viser.GuiHtmlHandle
    """The key's HTML, hidden here: the page shows it over the 3D view (app.sandbox.page)."""
    # the lesson box (shown when a lesson is open)
    lesson_folder: viser.GuiFolderHandle
    lesson_text: viser.GuiMarkdownHandle
    lesson_nav: viser.GuiButtonGroupHandle
    """Back, Next."""
    # scene
    scene_select: viser.GuiDropdownHandle[str]
    description: viser.GuiMarkdownHandle
    upload: viser.GuiUploadButtonHandle
    download: viser.GuiButtonHandle
    message: viser.GuiMarkdownHandle
    # objects
    target_select: viser.GuiDropdownHandle[str]
    """Every draggable object; the selected one has the gizmo."""
    position: viser.GuiVector2Handle
    """The selected object's position, typed."""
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
    # view
    surface: viser.GuiDropdownHandle[str]
    height_scale: viser.GuiSliderHandle[float]
    legend: viser.GuiHtmlHandle
    show_streamlines: viser.GuiCheckboxHandle
    density: viser.GuiSliderHandle[int]
    show_arrows: viser.GuiCheckboxHandle
    obstacle_style: viser.GuiDropdownHandle[str]
    # critical points
    critical_list: viser.GuiMarkdownHandle
    critical_select: viser.GuiDropdownHandle[str]
    inspect: viser.GuiButtonHandle
    # robot and human
    max_speed: viser.GuiSliderHandle[float]
    sensor_range: viser.GuiSliderHandle[float]
    sensor_noise: viser.GuiSliderHandle[float]
    human_speed: viser.GuiSliderHandle[float]
    follow_distance: viser.GuiSliderHandle[float]
    safety_distance: viser.GuiSliderHandle[float]
    time_scale: viser.GuiSliderHandle[float]
    sim_status: viser.GuiMarkdownHandle
    plots: PlotHandles


def gui_inputs(h: GuiHandles) -> list[Any]:
    """Every control of the panel a client can set (what :mod:`app.sandbox.inbound`
    checks)."""
    out = []
    for f in fields(h):
        v = getattr(h, f.name)
        if isinstance(v, viser.GuiInputHandle | viser.GuiButtonHandle | viser.GuiButtonGroupHandle
                      | viser.GuiUploadButtonHandle):
            out.append(v)
    return out


STEP_S = 0.5
"""Simulated seconds one press of Step advances (one fixed step was 3 mm: invisible)."""
NO_SELECTION = "-"


def scene_options() -> dict[str, Traversable]:
    """Shipped scene stem -> its file, in lesson order."""
    return {Path(p.name).stem: p for p in scenes_in_lesson_order()}


_TITLES: dict[tuple[tuple[str, int, int], ...], dict[str, str]] = {}


def scene_titles() -> dict[str, str]:
    """Dropdown entry (the scene's title) -> static scene stem, in lesson order.

    Read again only when a file in ``static_scenes/`` changes: the loop syncs the panel
    after every edit, and parsing every shipped scene each time was a fifth of the server's
    time while one tab sent a flood of slider moves."""
    folder = shipped_dir()
    try:
        # (installed from a wheel the files never change; in a checkout they may)
        key = tuple(sorted((p.name, st.st_mtime_ns, st.st_size)
                           for p in folder.iterdir() for st in (p.stat(),))) \
            if isinstance(folder, Path) else (("package", 0, 0),)
    except OSError:
        key = ()
    cached = _TITLES.get(key)
    if cached is not None:
        return dict(cached)
    out: dict[str, str] = {}
    for stem, path in scene_options().items():
        try:
            out[load_scene(path, f"static_scenes/{path.name}").name] = stem
        except SceneError:
            out[stem] = stem
    _TITLES.clear()
    _TITLES[key] = out
    return dict(out)


def _empty_plot(gui: viser.GuiApi, title: str, label: str, colour: str) -> viser.GuiUplotHandle:
    t = np.zeros(2)
    return gui.add_uplot(
        data=(t, np.zeros(2)),
        series=(viser.uplot.Series(label="t, s"),
                viser.uplot.Series(label=label, stroke=colour, width=2)),
        title=title, aspect=2.0,
        scales={"x": viser.uplot.Scale(time=False, auto=False, range=(0.0, 1.0)),
                "y": viser.uplot.Scale(auto=True)},
        axes=(viser.uplot.Axis(label="t, s"), viser.uplot.Axis(label=label, size=64)),
    )


def build_gui(gui: viser.GuiApi, scene: Scene, scene_key: str) -> GuiHandles:
    """Create the panel for a scene (values are synced later by :func:`sync_gui`)."""
    titles = scene_titles()
    entries = list(titles)
    current = next((t for t, stem in titles.items() if stem == scene_key), scene_key)
    if current not in entries:
        entries.insert(0, current)
    # The demo bar: what a teacher needs during a demonstration, whichever tab is open.
    sim_buttons = gui.add_button_group("Robot", ("Play", "Pause", "Step", "Reset"))
    k_t = gui.add_slider("k_t (vortex)", -5.0, 5.0, 0.01, 0.0)
    banner = gui.add_markdown("")
    camera_buttons = gui.add_button_group("Camera", ("Overview", "Top view"))
    presentation = gui.add_checkbox("Presentation", False,
                                    hint="Bigger labels and lines for a projector; no gizmos")
    tracers = gui.add_checkbox("Tracer particles", False,
                               hint="Particles flowing with the field shown")
    trace = gui.add_checkbox("Trace k_t", False,
                             hint="Draw where every critical point goes as k_t runs over "
                             "the slider's range, and where they meet and vanish")
    trace_plot = gui.add_html("", visible=False)
    probe = gui.add_markdown("_Click the surface to probe Phi and v there._")
    key = gui.add_html("")
    with gui.add_folder("Lesson", visible=False) as lesson_folder:
        lesson_text = gui.add_markdown("")
        lesson_nav = gui.add_button_group("Step", ("Back", "Next"))
    tabs = gui.add_tab_group()
    with tabs.add_tab("Scene", viser.Icon.MAP):
        scene_select = gui.add_dropdown("Scene", tuple(entries), initial_value=current)
        description = gui.add_markdown("")
        upload = gui.add_upload_button("Upload scene (.toml/.json)", icon=viser.Icon.UPLOAD,
                                       mime_type="*/*")
        download = gui.add_button("Download scene (.json)", icon=viser.Icon.DOWNLOAD)
        message = gui.add_markdown("")
    with tabs.add_tab("Objects", viser.Icon.CUBE):
        target_select = gui.add_dropdown("Selected", (NO_SELECTION,),
                                         initial_value=NO_SELECTION,
                                         hint="Or click an object in the view")
        position = gui.add_vector2("Position (x, y)", (0.0, 0.0), step=0.01)
        with gui.add_folder("Obstacle"):
            obstacle_select = gui.add_dropdown("Obstacle", (NO_SELECTION,),
                                               initial_value=NO_SELECTION)
            ob_q = gui.add_number("q (source)", 0.2, min=-100.0, max=100.0, step=0.01)
            ob_circulation = gui.add_number("circulation c", 1.0, min=-100.0, max=100.0,
                                            step=0.1)
            ob_radius = gui.add_number("radius", 0.05, min=0.0, max=1000.0, step=0.01)
            ob_shape = gui.add_dropdown("shape", ("square", "circle"), initial_value="square")
            ob_add = gui.add_button("Add obstacle", icon=viser.Icon.PLUS)
            ob_remove = gui.add_button("Remove selected", icon=viser.Icon.TRASH)
    with tabs.add_tab("Field", viser.Icon.WAVE_SINE):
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
    with tabs.add_tab("Robot", viser.Icon.ROBOT):
        time_scale = gui.add_slider("Time scale", 0.1, 10.0, 0.1, 1.0)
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
        with gui.add_folder("Plots (the whole run)", expand_by_default=True):
            plots = PlotHandles(
                speed=_empty_plot(gui, "speed", "|v|, units/s", "#1f77b4"),
                steer=_empty_plot(gui, "steering angle", "phi, deg", "#d62728"),
                distance=_empty_plot(gui, "distance to human", "d, units", "#2ca02c"),
            )
    return GuiHandles(
        sim_buttons=sim_buttons, k_t=k_t, banner=banner, camera_buttons=camera_buttons,
        presentation=presentation, tracers=tracers, trace=trace, trace_plot=trace_plot,
        probe=probe, key=key,
        lesson_folder=lesson_folder, lesson_text=lesson_text, lesson_nav=lesson_nav,
        scene_select=scene_select, description=description, upload=upload,
        download=download, message=message, target_select=target_select, position=position,
        obstacle_select=obstacle_select, ob_q=ob_q, ob_circulation=ob_circulation,
        ob_radius=ob_radius, ob_shape=ob_shape, ob_add=ob_add, ob_remove=ob_remove,
        k_g=k_g, k=k, uniform_speed=uniform_speed, uniform_angle_deg=uniform_angle_deg,
        surface=surface, height_scale=height_scale, legend=legend,
        show_streamlines=show_streamlines, density=density, show_arrows=show_arrows,
        obstacle_style=obstacle_style, critical_list=critical_list,
        critical_select=critical_select, inspect=inspect, max_speed=max_speed,
        sensor_range=sensor_range, sensor_noise=sensor_noise, human_speed=human_speed,
        follow_distance=follow_distance, safety_distance=safety_distance,
        time_scale=time_scale, sim_status=sim_status, plots=plots,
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
    suffix = Path(name[-16:]).suffix.lower()  # (the name is the client's: any length)
    name = shown_name(name)
    if suffix not in (".toml", ".json"):
        raise SceneError(f"{name}: <file>: expected a .toml or .json scene file")
    if len(content) > MAX_UPLOAD_BYTES:
        raise SceneError(f"{name}: <file>: {len(content) / 1e6:.1f} MB is over the "
                         f"{MAX_UPLOAD_BYTES / 1e6:.1f} MB limit for scene files")
    return parse_scene_text(content, "toml" if suffix == ".toml" else "json", name)


MAX_SHOWN_NAME = 120
"""Longest file name a message shows (a browser may send a 5,000-character name)."""


def shown_name(name: str) -> str:
    """An uploaded file's name as messages show it: control characters escaped, at most
    :data:`MAX_SHOWN_NAME` characters (the middle elided: the suffix stays visible).

    >>> shown_name("a" * 200 + ".toml")[-12:], len(shown_name("a" * 200 + ".toml"))
    ('aaaaaaa.toml', 120)
    """
    if not name.isprintable():
        name = name.encode("unicode_escape").decode("ascii")
    if len(name) <= MAX_SHOWN_NAME:
        return name
    keep = (MAX_SHOWN_NAME - 3) // 2
    return name[:keep] + "..." + name[-(MAX_SHOWN_NAME - 3 - keep):]


def limit_uploads(gui: viser.GuiApi, upload: viser.GuiUploadButtonHandle,
                  state: SandboxState) -> None:
    """Refuse an upload over :data:`MAX_UPLOAD_BYTES` as soon as it announces itself, and
    hold at most one unfinished upload per tab, for at most :data:`UPLOAD_TIMEOUT_S`.

    viser buffers every part of an upload in memory until the last one arrives; a 50 MB
    file would sit there (and then be parsed). This handler runs right after viser's own
    for the announcement: it drops the transfer from viser's buffer (later parts of an
    unknown transfer are discarded as they arrive), tells the client the transfer is over
    (so its progress bar closes) and says why in the panel. The scene is kept.

    viser keeps an unfinished transfer until its tab disconnects, however many a tab
    starts and whatever size its parts are: one tab starting transfers it never finished
    held 367 MiB. So a tab's new upload replaces its unfinished one (a page sends one file
    at a time), a transfer whose parts come to more than it announced is dropped, and one
    not finished within :data:`UPLOAD_TIMEOUT_S` is dropped too.
    """
    import asyncio

    from viser import _messages

    uuid = upload._impl.uuid
    max_parts = -(-MAX_UPLOAD_BYTES // UPLOAD_PART_BYTES)
    uploads = gui._current_file_upload_states
    timers: dict[str, asyncio.TimerHandle] = {}

    def drop(transfer: str, total: int, why: str) -> None:
        timer = timers.pop(transfer, None)
        if timer is not None:
            timer.cancel()
        if uploads.pop(transfer, None) is None:
            return
        gui._websock_interface.queue_message(_messages.FileTransferPartAck(
            source_component_uuid=uuid, transfer_uuid=transfer,
            transferred_bytes=max(total, 0), total_bytes=max(total, 0)))
        state.set_message(f"Upload rejected: {why}; the current scene is kept.")

    def on_start(client_id: int, msg: _messages.FileTransferStartUpload) -> None:
        if msg.source_component_uuid != uuid:
            return
        name = shown_name(Path(msg.filename).name or "upload")
        if not (0 <= msg.size_bytes <= MAX_UPLOAD_BYTES and 0 <= msg.part_count <= max_parts):
            drop(msg.transfer_uuid, msg.size_bytes,
                 f"{name}: {msg.size_bytes / 1e6:.1f} MB is over the "
                 f"{MAX_UPLOAD_BYTES / 1e6:.1f} MB limit for scene files")
            return
        for transfer, st in list(uploads.items()):  # this tab's earlier, unfinished one
            if transfer != msg.transfer_uuid and st.get("client_id") == client_id:
                uploads.pop(transfer, None)
        for transfer in [k for k in timers if k not in uploads]:  # finished or replaced
            timers.pop(transfer).cancel()
        timers[msg.transfer_uuid] = asyncio.get_running_loop().call_later(  # (handlers run
            UPLOAD_TIMEOUT_S, drop, msg.transfer_uuid, msg.size_bytes,  # on the event loop)
            f"{name} was not finished within {UPLOAD_TIMEOUT_S:.0f} s")

    def on_part(_client_id: int, msg: _messages.FileTransferPart) -> None:
        st = uploads.get(msg.transfer_uuid)
        if st is not None and st["transferred_bytes"] > st["total_bytes"]:
            name = shown_name(Path(st["filename"]).name or "upload")
            drop(msg.transfer_uuid, st["total_bytes"], f"{name}: more bytes than it announced")

    gui._websock_interface.register_handler(_messages.FileTransferStartUpload, on_start)
    gui._websock_interface.register_handler(_messages.FileTransferPart, on_part)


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
            if len(s.obstacles) >= MAX_OBSTACLES:  # said before validating 201 obstacles
                raise SceneError(f"obstacles: at most {MAX_OBSTACLES} are allowed")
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
    titles = scene_titles()
    startup = next((t for t, stem in titles.items() if stem == state.scene_key), state.scene_key)
    own = {} if startup in titles else {startup: state.scene}
    """The scene the server was started with (``--scene PATH``), kept as it was loaded:
    choosing its entry again reloads it without reading any file."""

    def on_scene(v: str) -> None:
        if v in uploaded:
            state.load_scene(uploaded[v], v)
            return
        if v in own:
            state.load_scene(own[v], v)
            return
        stem = scene_titles().get(v)
        if stem is None:  # only shipped scenes by their titles: never a path from a client
            state.set_message(f"No shipped scene is called {v[:80]!r}.")
            return
        try:
            scene = load_static_scene(stem)
        except SceneError as err:
            state.set_message(str(err))
            return
        state.load_scene(scene, stem)
    h.scene_select.on_update(user(lambda v: on_scene(v)))

    @h.upload.on_upload
    def _(event: viser.GuiEvent[viser.GuiUploadButtonHandle]) -> None:
        f = event.target.value
        full = Path(f.name).name or "upload"
        name = shown_name(full)
        try:
            scene = load_upload(full, f.content)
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
        head = v.split(":")[0]
        state.inspect(int(head) if head.isdigit() else None)  # ("-": nothing to inspect)

    def on_sim(event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        if event.client is None:
            return
        action = event.target.value
        if action == "Play":
            state.control_sim(playing=True)
        elif action == "Pause":
            state.control_sim(playing=False)
        elif action == "Step":
            state.control_sim(step=True)
        elif action == "Reset":
            state.control_sim(reset=True)
    h.sim_buttons.on_click(on_sim)

    def on_camera(event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        if event.client is None:
            return
        if event.target.value in ("Overview", "Top view"):
            state.request_camera("overview" if event.target.value == "Overview" else "top")
    h.camera_buttons.on_click(on_camera)

    def on_lesson(event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        if event.client is None:
            return
        if event.target.value in ("Back", "Next"):
            state.lesson_go(-1 if event.target.value == "Back" else 1)
    h.lesson_nav.on_click(on_lesson)

    h.presentation.on_update(user(lambda v: state.set_view(presentation=bool(v))))
    h.tracers.on_update(user(lambda v: state.set_view(tracers=bool(v))))
    h.trace.on_update(user(lambda v: state.set_view(trace=bool(v))))
    h.time_scale.on_update(user(lambda v: state.control_sim(time_scale=float(v))))

    def on_target(v: str) -> None:
        state.select_target(None if v == NO_SELECTION else target_of_entry(v))
    h.target_select.on_update(user(on_target))

    def on_position(v: Any) -> None:
        target = state.target
        if target is None:
            state.set_message("Select an object first (click it in the view or pick it "
                              "in the list).")
            return
        try:
            x, y = (float(c) for c in v)
        except (TypeError, ValueError):
            state.set_message("Position: type two numbers, x and y.")
            state.mark("gui")
            return
        if not (math.isfinite(x) and math.isfinite(y)):
            state.set_message("Position: x and y must be finite numbers.")
            state.mark("gui")
            return
        if not state.edit_scene(lambda s: move_target(s, target, (x, y)), "gizmos"):
            state.mark("gui")  # refused: the box shows where the object still is
    h.position.on_update(user(on_position))


def target_entries(scene: Scene) -> dict[str, str]:
    """Entries of the *Selected* list -> target names, in the order they are drawn.

    >>> from qhcore.scene import resolve_scene
    >>> for entry in target_entries(resolve_scene("fig4_holonomic_go_round")):
    ...     print(entry)
    obstacle 0 (-0.10, 0.00)
    obstacle 1 (0.10, 0.00)
    goal (0.00, 1.00)
    robot start (0.00, -1.50)
    """
    d = places(scene.extent, 2)
    out = {f"obstacle {i} ({o.position[0]:.{d}f}, {o.position[1]:.{d}f})": f"obstacle:{i}"
           for i, o in enumerate(scene.obstacles)}
    for name, label in (("goal", "goal"), ("human", "human"), ("robot", "robot start")):
        part = getattr(scene, name)
        if part is not None:
            out[f"{label} ({part.position[0]:.{d}f}, {part.position[1]:.{d}f})"] = name
    return out


def target_of_entry(entry: str) -> str | None:
    """The target name of a *Selected* entry (``"obstacle 1 (...)"`` -> ``"obstacle:1"``)."""
    head = entry.split(" (")[0]
    if head.startswith("obstacle "):
        return f"obstacle:{head.split()[1]}"
    return {"goal": "goal", "human": "human", "robot start": "robot"}.get(head)


def _put(handle: Any, value: object) -> None:
    """Write a handle's value (viser's typed setter confuses mypy: "read-only")."""
    handle.value = value


def _fine_step(step: float, ndigits: int) -> float:
    """``step`` rounded to ``ndigits`` decimals, or its power of ten when that rounds to 0
    (a 1 mm scene's controls step by 1e-6, not by its whole size).

    >>> _fine_step(0.0035, 4), _fine_step(1e-6, 4)
    (0.0035, 1e-06)
    """
    return round(step, ndigits) or 10.0 ** math.floor(math.log10(step))


def _set_slider(handle: viser.GuiSliderHandle[float], value: float, hi: float) -> None:
    handle.max = max(float(handle.max), hi)
    _put(handle, min(max(value, float(handle.min)), float(handle.max)))


DEFAULTS = {"k_g": 1.0, "k": 1.0, "max_speed": 1.0, "sensor_range": 1.0, "sensor_noise": 0.0,
            "human_speed": 1.0, "follow_distance": 2.0, "safety_distance": 1.0}
"""What a greyed-out control shows (its part is missing from the scene): the scene file's
default, never the previous scene's value."""


def sync_gui(h: GuiHandles, scene: Scene, scene_key: str | None) -> None:
    """Write the scene's values into the panel (the loop calls this after a load)."""
    if scene_key:
        titles = scene_titles()
        entry = next((t for t, stem in titles.items() if stem == scene_key), scene_key)
        if entry not in h.scene_select.options:
            # an uploaded scene: listed first, in place of an earlier upload
            static = [o for o in h.scene_select.options if not o.startswith(UPLOAD_PREFIX)]
            h.scene_select.options = (entry, *static)
        _put(h.scene_select, entry)
    h.description.content = (f"### {plain_text(scene.name)}\n\n"
                             f"{untrusted_markdown(scene.description.strip())}")
    ext = scene.extent
    _set_slider(h.k_t, scene.field.k_t, 5.0)
    _set_slider(h.uniform_speed, scene.field.uniform_speed, 5.0)
    angle = float(scene.field.uniform_angle_deg)
    _put(h.uniform_angle_deg, (angle + 180.0) % 360.0 - 180.0)
    goal = scene.goal if scene.human is None else None  # in human runs the human is the goal
    h.k_g.disabled = h.k.disabled = goal is None
    _set_slider(h.k_g, DEFAULTS["k_g"] if goal is None else goal.k_g, 10.0)
    _set_slider(h.k, DEFAULTS["k"] if goal is None else goal.k, 50.0)
    r = scene.robot
    for handle in (h.max_speed, h.sensor_range, h.sensor_noise):
        handle.disabled = r is None
    h.sim_buttons.visible = r is not None  # (button groups cannot be greyed out)
    if r is None:
        _put(h.max_speed, DEFAULTS["max_speed"])
        _put(h.sensor_range, DEFAULTS["sensor_range"])
        _put(h.sensor_noise, DEFAULTS["sensor_noise"])
    else:
        _set_slider(h.max_speed, r.max_speed, max(10.0, 2 * r.max_speed))
        h.sensor_range.max = max(2.0 * ext, float(r.sensor_range or 0.0))
        h.sensor_range.step = _fine_step(ext / 1000.0, 4)
        _put(h.sensor_range, float(r.sensor_range) if r.sensor_range else h.sensor_range.max)
        h.sensor_noise.max = max(0.05 * ext, float(r.sensor_noise))
        h.sensor_noise.step = _fine_step(ext / 10000.0, 5)
        _put(h.sensor_noise, float(r.sensor_noise))
    hum = scene.human
    for handle in (h.human_speed, h.follow_distance, h.safety_distance):
        handle.disabled = hum is None
    if hum is None:
        _put(h.human_speed, DEFAULTS["human_speed"])
        _put(h.follow_distance, DEFAULTS["follow_distance"])
        _put(h.safety_distance, DEFAULTS["safety_distance"])
    else:
        _set_slider(h.human_speed, hum.speed, 5.0)
        for handle, value in ((h.follow_distance, hum.follow_distance),
                              (h.safety_distance, hum.safety_distance)):
            handle.max = max(ext, 2 * value)
            handle.step = _fine_step(ext / 1000.0, 4)
            _put(handle, value)
    h.position.step = _fine_step(ext / 1000.0, 4)


def sync_lesson(h: GuiHandles, lesson: tuple[LessonStep, ...], step: int) -> None:
    """The lesson box: shown while a lesson is open, with the current step's text."""
    h.lesson_folder.visible = bool(lesson)
    if not lesson:
        return
    i = min(max(step, 0), len(lesson) - 1)
    st = lesson[i]
    h.lesson_folder.label = f"Lesson: step {i + 1} of {len(lesson)}"
    h.lesson_text.content = (f"**{plain_text(st.title)}**\n\n"
                             f"{untrusted_markdown(st.text.strip())}")


def sync_targets(h: GuiHandles, scene: Scene, target: str | None) -> None:
    """The *Selected* list and the typed position of the selected object."""
    entries = target_entries(scene)
    opts = (NO_SELECTION, *entries)
    if tuple(h.target_select.options) != opts:
        h.target_select.options = opts
    entry = next((e for e, t in entries.items() if t == target), NO_SELECTION)
    _put(h.target_select, entry)
    h.position.disabled = entry == NO_SELECTION
    if target is not None and entry != NO_SELECTION:
        _put(h.position, target_position(scene, target))


def sync_view(h: GuiHandles, view: ViewParams, time_scale: float) -> None:
    """Write the display settings and the time scale back (after a clamped input)."""
    _put(h.height_scale, view.height_scale)
    _put(h.density, view.streamline_density)
    _put(h.time_scale, time_scale)
    _put(h.surface, next(k for k, v in SurfaceLabel.items() if v == view.surface))
    _put(h.show_streamlines, view.show_streamlines)
    _put(h.show_arrows, view.show_arrows)
    _put(h.obstacle_style, view.obstacle_style)
    _put(h.tracers, view.tracers)
    _put(h.trace, view.trace)


def sync_obstacle_editor(h: GuiHandles, scene: Scene, selected: int | None) -> None:
    d = places(scene.extent, 2)
    opts = tuple(f"{i}: ({o.position[0]:.{d}f}, {o.position[1]:.{d}f})"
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
