"""One declaration per panel control, in the panel's order: its label, widget, range or
options, step, hint, and what it edits (a scene key path, a view setting, the simulation)
or does (a button), with its callback beside it.

:mod:`app.sandbox.panel` builds the panel from :data:`PANEL`, wires each control's
callback (which only records intent in the state) and writes the state's values back
after every change. Every value a page sends is checked by the inbound gate
(:mod:`app.sandbox.inbound`) against the control's type and range before viser applies
it: callbacks get only valid values. The labels of :data:`CONTRACT_LABELS` are read by
tests outside the project: extend the panel, never rename them.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import viser

from app.sandbox import edits, messages
from app.sandbox.coords import places, xy_text
from app.sandbox.safe_text import plain_text, untrusted_markdown
from app.sandbox.scene_menu import UPLOAD_PREFIX, entries_with, entry_for
from app.sandbox.selection import Target, target_position
from app.sandbox.uploads import load_upload, shown_name
from qhcore.keys import KeyPath
from qhcore.scene import Scene, SceneError, scene_to_dict

if TYPE_CHECKING:
    from app.sandbox.panel import GuiHandles
    from app.sandbox.scene_menu import SceneMenu
    from app.sandbox.state import SandboxState, Snapshot

__all__ = ["CONTRACT_LABELS", "PANEL", "SURFACES", "Intent", "SceneKey", "Slider",
           "target_entries", "target_of_entry"]

NO_SELECTION = "-"
CONTRACT_LABELS = ("k_t (vortex)", "Time scale", "Tracer particles", "Trace k_t", "Scene",
                   "Presentation", "Next", "Back", "Overview", "Top view")
"""Labels (and button names) that tests outside the project look for; the lesson box's
label is "Lesson: step I of N"."""
SURFACES = {"Phi (potential)": "phi", "log10 speed |v|": "log_speed",
            "robot's view: log10 |v| it follows": "robot"}
"""Surface choices: the scene's potential, its speed, or the field the robot follows (its
sensor range and fade, the human's role; traps marked)."""


# -- what a control edits --------------------------------------------------------------


@dataclass(frozen=True)
class SceneKey:
    """One number of the scene, by key path (:mod:`qhcore.keys`)."""

    path: str
    when: Callable[[Scene], bool] | None = None
    """The control is greyed out (showing its initial value) unless this holds; default:
    the key's section (``goal``, ``robot``, ``human``) is in the scene."""

    def section(self) -> str:
        return _parsed(self.path).section

    def applies(self, scene: Scene) -> bool:
        if self.when is not None:
            return self.when(scene)
        return getattr(scene, self.section(), None) is not None

    def read(self, scene: Scene) -> float | None:
        """The number the path names (None: left unset, an unlimited sensor range). Read
        from the frozen models' attributes: the panel is synced after every edit, and
        :func:`qhcore.keys.scene_value` dumps the whole scene to read one number."""
        node: Any = scene
        for part in _parsed(self.path).parts:
            node = node[part] if isinstance(part, int) else getattr(node, part)
            if node is None:
                return None
        return float(node)


@functools.cache
def _parsed(path: str) -> KeyPath:
    return KeyPath.parse(path)


@dataclass(frozen=True)
class ObstacleKey:
    """One key of the selected obstacle (greyed out while none is selected)."""

    key: str


@dataclass(frozen=True)
class ViewSetting:
    """A display setting (a :class:`~app.sandbox.state.ViewParams` field)."""

    name: str
    choices: Mapping[str, str] | None = None
    """Dropdown entry -> the setting's value (None: the value is the entry)."""


@dataclass(frozen=True)
class SimSetting:
    """A setting of the running simulation (:class:`~app.sandbox.state.SimControl`)."""

    name: Literal["time_scale"]


Binding = SceneKey | ObstacleKey | ViewSetting | SimSetting


@dataclass(frozen=True)
class Intent:
    """What a control's own callback may use: the state it records intent in, the panel
    (to read another control), the sandbox's scene menu and the tab that sent it."""

    state: SandboxState
    panel: GuiHandles
    menu: SceneMenu
    client: viser.ClientHandle | None


Action = Callable[[Intent, Any], None]
"""A control's own callback: ``action(intent, value)``."""
Shows = Callable[[Any, "Snapshot"], None]
"""A control's own sync: ``shows(handle, snapshot)`` writes the state into it."""


# -- the widgets -----------------------------------------------------------------------


@dataclass(frozen=True)
class Slider:
    """A slider (or, ``number=True``, a number box) over ``[lo, hi]``."""

    name: str
    """Its field in :class:`~app.sandbox.panel.GuiHandles`."""
    label: str
    lo: float
    hi: float
    step: float
    initial: float
    edits: Binding
    hint: str | None = None
    number: bool = False
    integer: bool = False
    top: Callable[[float, float], float] | None = None
    """The range's top for a scene of extent ``e`` whose value is ``v``: ``top(e, v)``
    (None: ``hi``). A value left unset (an unlimited sensor range) shows the top."""
    step_for: Callable[[float], float] | None = None
    """The step for a scene of extent ``e`` (None: ``step``)."""
    clamp: bool = True
    """Show the scene's value clamped to the range."""
    wrap_deg: bool = False
    """Show an angle in degrees wrapped to [-180, 180)."""


@dataclass(frozen=True)
class Checkbox:
    name: str
    label: str
    initial: bool
    edits: Binding
    hint: str | None = None


@dataclass(frozen=True)
class Dropdown:
    name: str
    label: str
    options: tuple[str, ...]
    initial: str
    edits: Binding | None = None
    on: Action | None = None
    shows: Shows | None = None
    hint: str | None = None
    entries: Callable[[SceneMenu], tuple[tuple[str, ...], str]] | None = None
    """The options and the initial entry of a new panel, from the sandbox's scene menu
    (instead of ``options`` and ``initial``)."""


@dataclass(frozen=True)
class ButtonGroup:
    name: str
    label: str
    options: tuple[str, ...]
    on: Action
    shows: Shows | None = None


@dataclass(frozen=True)
class Button:
    name: str
    label: str
    icon: viser.IconName
    on: Action
    shows: Shows | None = None


@dataclass(frozen=True)
class Upload:
    name: str
    label: str
    icon: viser.IconName
    on: Action


@dataclass(frozen=True)
class Vector2:
    name: str
    label: str
    initial: tuple[float, float]
    step: float
    on: Action
    shows: Shows | None = None


@dataclass(frozen=True)
class Text:
    """Markdown (or HTML) the panel shows; the loop writes it."""

    name: str
    initial: str = ""
    html: bool = False
    visible: bool = True
    shows: Shows | None = None


@dataclass(frozen=True)
class Plot:
    """A uPlot chart of one simulated quantity against t, s (the robot layer fills it)."""

    name: str
    title: str
    label: str
    colour: str


@dataclass(frozen=True)
class Folder:
    label: str
    items: tuple[Item, ...]
    name: str | None = None
    """Its field in GuiHandles, when the loop shows, hides or relabels it."""
    visible: bool = True
    expand: bool = True
    shows: Shows | None = None


@dataclass(frozen=True)
class Tab:
    label: str
    icon: viser.IconName
    items: tuple[Item, ...]


@dataclass(frozen=True)
class Tabs:
    tabs: tuple[Tab, ...]


Input = Slider | Checkbox | Dropdown | ButtonGroup | Button | Upload | Vector2
Item = Input | Text | Plot | Folder | Tabs


# -- scale rules -----------------------------------------------------------------------


def fine_step(step: float, ndigits: int) -> float:
    """``step`` rounded to ``ndigits`` decimals, or its power of ten when that rounds to 0
    (a 1 mm scene's controls step by 1e-6, not by its whole size).

    >>> fine_step(0.0035, 4), fine_step(1e-6, 4)
    (0.0035, 1e-06)
    """
    return round(step, ndigits) or 10.0 ** math.floor(math.log10(step))


def _per_mille(extent: float) -> float:
    return fine_step(extent / 1000.0, 4)


def put(handle: Any, value: object) -> None:
    """Write a handle's value (viser's typed setter confuses mypy: "read-only"). viser
    sends nothing when the value is the one the handle has."""
    handle.value = value


def _goal_shown(scene: Scene) -> bool:
    return scene.goal is not None and scene.human is None  # with a human, it is the goal


# -- the callbacks of the controls with their own ---------------------------------------


def _sim(ctx: Intent, action: str) -> None:
    if action == "Play":
        ctx.state.control_sim(playing=True)
    elif action == "Pause":
        ctx.state.control_sim(playing=False)
    elif action == "Step":
        ctx.state.control_sim(step=True)
    elif action == "Reset":
        ctx.state.control_sim(reset=True)


def _camera(ctx: Intent, button: str) -> None:
    ctx.state.request_camera("overview" if button == "Overview" else "top")


def _lesson(ctx: Intent, button: str) -> None:
    ctx.state.lesson_go(-1 if button == "Back" else 1)


def _show_sim_buttons(h: viser.GuiButtonGroupHandle, snap: Snapshot) -> None:
    h.visible = snap.scene.robot is not None  # (button groups cannot be greyed out)


def _show_lesson(h: viser.GuiFolderHandle, snap: Snapshot) -> None:
    h.visible = bool(snap.lesson)
    if snap.lesson:
        i = min(max(snap.lesson_step, 0), len(snap.lesson) - 1)
        h.label = f"Lesson: step {i + 1} of {len(snap.lesson)}"


def _show_lesson_text(h: viser.GuiMarkdownHandle, snap: Snapshot) -> None:
    if snap.lesson:
        st = snap.lesson[min(max(snap.lesson_step, 0), len(snap.lesson) - 1)]
        h.content = f"**{plain_text(st.title)}**\n\n{untrusted_markdown(st.text.strip())}"


def _choose_scene(ctx: Intent, entry: str) -> None:
    try:
        scene, key = ctx.menu.choose(entry)
    except SceneError as err:
        ctx.state.set_message(str(err))
        return
    ctx.state.load_scene(scene, key)


def _show_scene(h: viser.GuiDropdownHandle[str], snap: Snapshot) -> None:
    if snap.scene_key:
        entry = entry_for(snap.scene_key)
        options = entries_with(tuple(h.options), entry)
        if options != tuple(h.options):
            h.options = options
        put(h, entry)


def _show_description(h: viser.GuiMarkdownHandle, snap: Snapshot) -> None:
    h.content = (f"### {plain_text(snap.scene.name)}\n\n"
                 f"{untrusted_markdown(snap.scene.description.strip())}")


def _upload(ctx: Intent, file: Any) -> None:
    full = Path(file.name).name or "upload"
    name = shown_name(full)
    try:
        scene = load_upload(full, file.content)
    except SceneError as err:
        ctx.state.set_message(messages.upload_rejected(str(err)))
        return
    entry = f"{UPLOAD_PREFIX}{name}"
    ctx.menu.remember_upload(entry, scene)
    ctx.state.load_scene(scene, entry)
    ctx.state.set_message(messages.loaded(name))


def _download(ctx: Intent, _value: object) -> None:
    if ctx.client is None:
        return
    scene = ctx.state.scene
    text = json.dumps(scene_to_dict(scene), indent=2) + "\n"
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in scene.name)[:60]
    ctx.client.send_file_download(f"{safe or 'scene'}.json", text.encode("utf-8"),
                                  save_immediately=True)


def _show_message(h: viser.GuiMarkdownHandle, snap: Snapshot) -> None:
    h.content = plain_text(snap.message)  # it may quote file names and keys
    h.visible = bool(snap.message)


def target_entries(scene: Scene) -> dict[str, Target]:
    """Entries of the *Selected* list -> their targets, in the order they are drawn.

    >>> from qhcore.scene import resolve_scene
    >>> for entry in target_entries(resolve_scene("fig4_holonomic_go_round")):
    ...     print(entry)
    obstacle 0 (-0.10, 0.00)
    obstacle 1 (0.10, 0.00)
    goal (0.00, 1.00)
    robot start (0.00, -1.50)
    """
    d = places(scene.extent, 2)
    out = {f"obstacle {i} {xy_text(o.position, d)}": Target.obstacle(i)
           for i, o in enumerate(scene.obstacles)}
    for kind, label in (("goal", "goal"), ("human", "human"), ("robot", "robot start")):
        part = getattr(scene, kind)
        if part is not None:
            out[f"{label} {xy_text(part.position, d)}"] = Target.parse(kind)
    return out


def target_of_entry(entry: str) -> Target | None:
    """The target of a *Selected* entry, read from its head (the coordinates after it
    may be older than the scene: the object moved since the list was written).

    >>> target_of_entry("obstacle 1 (0.10, 0.00)"), target_of_entry("robot start (0, 1)")
    (Target(kind='obstacle', index=1), Target(kind='robot', index=None))
    """
    head = entry.split(" (")[0]
    if head.startswith("obstacle ") and head[9:].isdigit():
        return Target.obstacle(int(head[9:]))
    kind = {"goal": "goal", "human": "human", "robot start": "robot"}.get(head)
    return None if kind is None else Target.parse(kind)


def _select_target(ctx: Intent, entry: str) -> None:
    ctx.state.select_target(None if entry == NO_SELECTION else target_of_entry(entry))


def _show_targets(h: viser.GuiDropdownHandle[str], snap: Snapshot) -> None:
    entries = target_entries(snap.scene)
    opts = (NO_SELECTION, *entries)
    if tuple(h.options) != opts:
        h.options = opts
    put(h, next((e for e, t in entries.items() if t == snap.target), NO_SELECTION))


def _move_target(ctx: Intent, xy: tuple[float, float]) -> None:
    target = ctx.state.target
    if target is None:
        ctx.state.set_message(messages.SELECT_AN_OBJECT)
        return
    ctx.state.edit_scene(edits.move(target, xy), "gizmos")


def _show_position(h: viser.GuiVector2Handle, snap: Snapshot) -> None:
    h.step = _per_mille(snap.scene.extent)
    t = snap.target
    h.disabled = t is None or not t.exists_in(snap.scene)
    if t is not None and t.exists_in(snap.scene):
        put(h, target_position(snap.scene, t))


def _select_obstacle(ctx: Intent, entry: str) -> None:
    head = entry.split(":")[0]
    ctx.state.select(int(head) if head.isdigit() else None)


def _show_obstacles(h: viser.GuiDropdownHandle[str], snap: Snapshot) -> None:
    d = places(snap.scene.extent, 2)
    opts = tuple(f"{i}: {xy_text(o.position, d)}"
                 for i, o in enumerate(snap.scene.obstacles)) or (NO_SELECTION,)
    if tuple(h.options) != opts:  # (every write is a message)
        h.options = opts
    i = snap.selected
    put(h, opts[i] if i is not None and i < len(snap.scene.obstacles) else opts[0])


def _add_obstacle(ctx: Intent, _value: object) -> None:
    if ctx.state.edit_scene(edits.add_obstacle, "gizmos"):
        ctx.state.select(len(ctx.state.scene.obstacles) - 1)


def _remove_obstacle(ctx: Intent, _value: object) -> None:
    ctx.state.remove_selected()


def _show_remove(h: viser.GuiButtonHandle, snap: Snapshot) -> None:
    i = snap.selected
    h.disabled = i is None or i >= len(snap.scene.obstacles)


def _inspect(ctx: Intent, _value: object) -> None:
    head = ctx.panel.critical_select.value.split(":")[0]
    ctx.state.inspect(int(head) if head.isdigit() else None)  # ("-": nothing to inspect)


# -- the panel -------------------------------------------------------------------------

PANEL: tuple[Item, ...] = (
    # The demo bar: what a teacher needs during a demonstration, whichever tab is open.
    ButtonGroup("sim_buttons", "Robot", ("Play", "Pause", "Step", "Reset"), on=_sim,
                shows=_show_sim_buttons),
    Slider("k_t", "k_t (vortex)", -5.0, 5.0, 0.01, 0.0, SceneKey("field.k_t")),
    Text("banner"),
    ButtonGroup("camera_buttons", "Camera", ("Overview", "Top view"), on=_camera),
    Checkbox("presentation", "Presentation", False, ViewSetting("presentation"),
             hint="Bigger labels and lines for a projector; no gizmos"),
    Checkbox("tracers", "Tracer particles", False, ViewSetting("tracers"),
             hint="Particles flowing with the field shown"),
    Checkbox("trace", "Trace k_t", False, ViewSetting("trace"),
             hint="Draw where every critical point goes as k_t runs over the slider's "
             "range, and where they meet and vanish"),
    Text("trace_plot", html=True, visible=False),
    Text("probe", "_Click the surface to probe Phi and v there._"),
    Text("key", html=True),
    Folder("Lesson", name="lesson_folder", visible=False, shows=_show_lesson, items=(
        Text("lesson_text", shows=_show_lesson_text),
        ButtonGroup("lesson_nav", "Step", ("Back", "Next"), on=_lesson),
    )),
    Tabs((
        Tab("Scene", viser.Icon.MAP, (
            Dropdown("scene_select", "Scene", (), "", on=_choose_scene, shows=_show_scene,
                     entries=lambda menu: menu.initial_entries()),
            Text("description", shows=_show_description),
            Upload("upload", "Upload scene (.toml/.json)", viser.Icon.UPLOAD, on=_upload),
            Button("download", "Download scene (.json)", viser.Icon.DOWNLOAD, on=_download),
            Text("message", shows=_show_message),
        )),
        Tab("Objects", viser.Icon.CUBE, (
            Dropdown("target_select", "Selected", (NO_SELECTION,), NO_SELECTION,
                     on=_select_target, shows=_show_targets,
                     hint="Or click an object in the view"),
            Vector2("position", "Position (x, y)", (0.0, 0.0), 0.01, on=_move_target,
                    shows=_show_position),
            Folder("Obstacle", (
                Dropdown("obstacle_select", "Obstacle", (NO_SELECTION,), NO_SELECTION,
                         on=_select_obstacle, shows=_show_obstacles),
                Slider("ob_q", "q (source)", -100.0, 100.0, 0.01, 0.2, ObstacleKey("q"),
                       number=True),
                Slider("ob_circulation", "circulation c", -100.0, 100.0, 0.1, 1.0,
                       ObstacleKey("circulation"), number=True),
                Slider("ob_radius", "radius", 0.0, 1000.0, 0.01, 0.05, ObstacleKey("radius"),
                       number=True),
                Dropdown("ob_shape", "shape", ("square", "circle"), "square",
                         ObstacleKey("shape")),
                Button("ob_add", "Add obstacle", viser.Icon.PLUS, on=_add_obstacle),
                Button("ob_remove", "Remove selected", viser.Icon.TRASH, on=_remove_obstacle,
                       shows=_show_remove),
            )),
        )),
        Tab("Field", viser.Icon.WAVE_SINE, (
            Slider("k_g", "k_g (goal)", 0.01, 10.0, 0.01, 1.0,
                   SceneKey("goal.k_g", when=_goal_shown)),
            Slider("k", "k (goal shape)", 0.1, 50.0, 0.1, 1.0,
                   SceneKey("goal.k", when=_goal_shown)),
            Slider("uniform_speed", "U (uniform)", 0.0, 5.0, 0.01, 0.0,
                   SceneKey("field.uniform_speed")),
            Slider("uniform_angle_deg", "U angle, deg", -180.0, 180.0, 1.0, 0.0,
                   SceneKey("field.uniform_angle_deg"), clamp=False, wrap_deg=True),
            Folder("View", (
                Dropdown("surface", "Surface", tuple(SURFACES), "Phi (potential)",
                         ViewSetting("surface", SURFACES)),
                Slider("height_scale", "Height scale", 0.0, 4.0, 0.05, 1.0,
                       ViewSetting("height_scale")),
                Text("legend", html=True),
                Checkbox("show_streamlines", "Streamlines", True,
                         ViewSetting("show_streamlines")),
                Slider("density", "Streamline density", 4, 30, 1, 8,
                       ViewSetting("streamline_density"), integer=True),
                Checkbox("show_arrows", "Command arrows", False, ViewSetting("show_arrows")),
                Dropdown("obstacle_style", "Obstacles drawn as", ("paper", "cylinder"),
                         "paper", ViewSetting("obstacle_style")),
            )),
            Folder("Critical points", (
                Text("critical_list"),
                Dropdown("critical_select", "Point", (NO_SELECTION,), NO_SELECTION),
                Button("inspect", "Inspect (fly + close-up)", viser.Icon.ZOOM_IN, on=_inspect),
            )),
        )),
        Tab("Robot", viser.Icon.ROBOT, (
            Slider("time_scale", "Time scale", 0.1, 10.0, 0.1, 1.0, SimSetting("time_scale")),
            Text("sim_status"),
            Slider("max_speed", "Robot max speed", 0.01, 10.0, 0.01, 1.0,
                   SceneKey("robot.max_speed"), top=lambda _e, v: max(10.0, 2.0 * v)),
            Slider("sensor_range", "Sensor range", 0.01, 10.0, 0.01, 1.0,
                   SceneKey("robot.sensor_range"), clamp=False,
                   top=lambda e, v: max(2.0 * e, v), step_for=_per_mille),
            Slider("sensor_noise", "Sensor noise (std dev)", 0.0, 1.0, 0.001, 0.0,
                   SceneKey("robot.sensor_noise"), clamp=False,
                   top=lambda e, v: max(0.05 * e, v),
                   step_for=lambda e: fine_step(e / 10000.0, 5),
                   hint="Gaussian noise on the sensed positions of the obstacles and the "
                   "human, drawn every step; the trail shows its effect"),
            Slider("human_speed", "Human speed", 0.0, 5.0, 0.01, 1.0, SceneKey("human.speed")),
            Slider("follow_distance", "Follow distance", 0.02, 10.0, 0.01, 2.0,
                   SceneKey("human.follow_distance"), clamp=False,
                   top=lambda e, v: max(e, 2.0 * v), step_for=_per_mille),
            Slider("safety_distance", "Safety distance", 0.01, 10.0, 0.01, 1.0,
                   SceneKey("human.safety_distance"), clamp=False,
                   top=lambda e, v: max(e, 2.0 * v), step_for=_per_mille),
            Folder("Plots (the whole run)", (
                Plot("speed_plot", "speed", "|v|, units/s", "#1f77b4"),
                Plot("steer_plot", "steering angle", "phi, deg", "#d62728"),
                Plot("distance_plot", "distance to human", "d, units", "#2ca02c"),
            )),
        )),
    )),
)
"""The whole panel, top to bottom."""
