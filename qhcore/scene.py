"""Scene files: frozen pydantic models, loading, saving and the JSON Schema.

A scene is everything the field, the robot and the human need: obstacles (sources with
an optional vortex), the goal, the uniform flow and the robot. Files are ``.toml`` or
``.json`` with the same keys (see ``docs/design.md``, "Public contract"). Unknown keys
are errors. Lengths are scene units (metres unless the scene says otherwise), speeds are
units per second, angles in files are degrees.

Scenes are immutable: an edit is ``scene.model_copy(update=...)`` or :func:`replace_obstacle`,
which validates again and returns a new scene.

>>> s = parse_scene({"name": "one", "bounds": [[-1, -1], [1, 1]],
...                  "obstacles": [{"position": [0, 0], "q": 0.5}]})
>>> s.obstacles[0].q, s.field.k_t
(0.5, 0.0)
>>> parse_scene({"name": "x", "bounds": [[0, 0], [1, 1]], "colour": 3})
Traceback (most recent call last):
...
qhcore.scene.SceneError: <scene>: colour: unknown key
"""

from __future__ import annotations

import json
import math
import tomllib
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    Field,
    ValidationError,
    model_validator,
)

from qhcore._models import (
    MAX_MAGNITUDE,
    Finite,
    Frozen,
    NonNegative,
    Positive,
    Vec2,
    finite,
    one_line,
    shown,
)
from qhcore.types import Bounds

__all__ = [
    "LIMITS",
    "MAX_ASPECT",
    "MAX_DESCRIPTION",
    "MAX_FILE_BYTES",
    "MAX_LESSON_STEPS",
    "MAX_MAGNITUDE",
    "MAX_OBSTACLES",
    "MAX_OFFSET",
    "MAX_SIDE",
    "MAX_SIM_STEPS",
    "MAX_WAYPOINTS",
    "MIN_DT",
    "MIN_SIDE",
    "SHIPPED_PACKAGE",
    "CameraPose",
    "FieldParams",
    "Goal",
    "Human",
    "LessonStep",
    "Obstacle",
    "Robot",
    "Scene",
    "SceneError",
    "Simulation",
    "list_static_scenes",
    "load_scene",
    "parse_scene",
    "parse_scene_text",
    "resolve_scene",
    "save_scene",
    "scene_json_schema",
    "scene_to_dict",
    "scenes_in_lesson_order",
    "shipped_dir",
    "write_json_schema",
]

SHIPPED_PACKAGE = "qhcore.static_scenes"
"""The package that holds the shipped scenes, schemas and studies: the repository's
top-level ``static_scenes/`` folder, installed with qhcore (see pyproject.toml)."""


def shipped_dir() -> Traversable:
    """The shipped scenes' folder, read with :mod:`importlib.resources` (a wheel, an
    editable install or a zip alike; never a path relative to the checkout or the working
    directory)."""
    return resources.files(SHIPPED_PACKAGE)


class SceneError(ValueError):
    """A scene that cannot be used; ``str(err)`` is one line naming the source and the key."""


# -- limits -------------------------------------------------------------------------------
# What a scene may ask for, refused with a one-line SceneError before any expensive work
# (docs/limits.md lists them with their reasons; the JSON Schema carries them too).
# MAX_MAGNITUDE (the largest |value| of any number) is qhcore._models'.

MAX_FILE_BYTES = 1 << 20
"""Largest scene file, bytes (1 MiB): an upload or a file is refused unread beyond it."""
MAX_OBSTACLES = 200
"""Most obstacles a scene may have (the sandbox draws every one on every update)."""
MAX_WAYPOINTS = 1000
"""Most waypoints a human may have."""
MAX_LESSON_STEPS = 50
"""Most steps a lesson may have."""
MAX_DESCRIPTION = 20_000
"""Longest description, characters (the panel renders it as markdown on every load)."""
MIN_SIDE = 1e-3
"""Shortest side of the bounds, units: lengths of a scene scale with it (goal.k is
1/units^2), and below 1e-3 they would run into MAX_MAGNITUDE and the absolute floors
(1e-9, 1e-12) the numerics keep."""
MAX_SIDE = 1e5
"""Longest side of the bounds, units: with :data:`MAX_OFFSET` every coordinate of the
bounds stays within 1e8, well inside MAX_MAGNITUDE (the field is scale-free: a larger
scene is the same scene in another unit)."""
MAX_ASPECT = 100.0
"""Largest ratio of the bounds' sides (a 3 x 300 corridor): the surface grid keeps square
cells, so its 25600 vertices still give 16 rows across the short side (8 while many tabs
are busy); beyond it the short side would be a few cells and show nothing."""
MAX_OFFSET = 1000.0
"""The bounds lie within this many times their longer side of the origin (every |x|, |y|
of the bounds <= MAX_OFFSET * extent). The browser draws in float32 (24-bit mantissa):
at 1000 extents from the origin a coordinate still resolves 1/8000 of the extent, below a
pixel of the overview and a fifth of a surface cell; farther out the surface, the
streamlines and the markers would visibly jitter (and the grid spacing fall to zero)."""
MIN_DT = 1e-3
"""Shortest simulation.dt, s: the sandbox's Step button runs 0.5 s of simulated time, at
most 500 steps at this dt (the CLI's --dt may be shorter, within its step limits)."""
MAX_SIM_STEPS = 10_000_000
"""Most steps simulation.duration / simulation.dt may ask for (the CLI's hard cap; its
interactive limit is lower, see :mod:`app.cli.common`)."""
LIMITS: dict[str, float] = {
    "max_file_bytes": MAX_FILE_BYTES, "max_obstacles": MAX_OBSTACLES,
    "max_waypoints": MAX_WAYPOINTS, "max_lesson_steps": MAX_LESSON_STEPS,
    "max_description_chars": MAX_DESCRIPTION, "max_magnitude": MAX_MAGNITUDE,
    "min_side": MIN_SIDE, "max_side": MAX_SIDE, "max_aspect": MAX_ASPECT,
    "max_offset": MAX_OFFSET, "min_dt": MIN_DT, "max_sim_steps": MAX_SIM_STEPS,
}
"""Every scene limit by name (the JSON Schema's ``x-limits``)."""


class FieldParams(Frozen):
    """Global field parameters (eq. 1 and the vortex gain of eq. 2-4)."""

    k_t: Finite = 0.0
    """Tangential (vortex) gain; multiplies every obstacle's circulation."""
    uniform_speed: Finite = 0.0
    """U of the uniform flow (eq. 1), units/s."""
    uniform_angle_deg: Finite = 0.0
    """Direction a of the uniform flow, degrees counter-clockwise from +x."""


class Goal(Frozen):
    """The goal sink: harmonic (eq. 3/4) or quasi-harmonic (eq. 5)."""

    position: Vec2
    model: Literal["quasi-harmonic", "harmonic"] = "quasi-harmonic"
    k_g: Positive = 1.0
    """Goal gain; the harmonic goal's speed is k_g / r."""
    k: Positive = 1.0
    """Quasi-harmonic shape constant, 1/units^2: the command fades inside r ~ 1/sqrt(k)."""
    radius: Positive = 0.05
    """Arrival radius, units: inside it the robot has reached the goal."""


class Obstacle(Frozen):
    """A source (eq. 2, ``q``) with a vortex (eq. 2, ``k_t * circulation``) at its centre."""

    position: Vec2
    q: Finite = 1.0
    """Source strength (the paper's q / 2 pi); negative makes a sink."""
    circulation: Finite = 1.0
    """Vortex sense and strength c (+1 counter-clockwise); the field's k_t scales it."""
    radius: NonNegative = 0.05
    """Body size, units: a circle's radius or half a square's side; 0 is a point element."""
    shape: Literal["circle", "square"] = "circle"


class Robot(Frozen):
    """The robot. Car parameters (eq. 6, 7) are required when ``model == "car"``."""

    model: Literal["holonomic", "car"] = "holonomic"
    position: Vec2
    """Start position, units (the front-wheel centre for the car, eq. 6)."""
    heading_deg: Finite = 90.0
    max_speed: Positive = 1.0
    """Speed limit, units/s."""
    sensor_range: Positive | None = None
    """Detection range, units; None sees everything."""
    sensor_fade: NonNegative | None = None
    """Width of the band inside sensor_range over which a term fades out, units.

    None uses the default fade of :mod:`qhcore.robots`; 0 is a hard cut-off."""
    radius: NonNegative = 0.0
    """Footprint radius of a holonomic robot, units (0: a point)."""
    wheelbase: Positive | None = None
    """l: front to rear axle, units."""
    track: Positive | None = None
    """d: distance between the front wheels, units."""
    wheel_radius: Positive | None = None
    """r: wheel radius, units."""
    max_steer_deg: Annotated[float, Field(gt=0, lt=90)] | None = None
    max_steer_rate_deg: Positive | None = None
    """Steering-rate limit |w|, degrees/s."""
    steer_gain: Positive = 4.0
    """Car controller: steering-angle servo gain, 1/s (w = gain * (phi_ref - phi), clipped)."""
    front_overhang: NonNegative | None = None
    """Car body: length in front of the front axle, units. None: 0.15 * wheelbase."""
    rear_overhang: NonNegative | None = None
    """Car body: length behind the rear axle, units. None: 0.15 * wheelbase."""
    body_width: Positive | None = None
    """Car body width, units. None: 0.8 * track."""
    wheel_width: Positive | None = None
    """Car tyre width, units (a wheel is 2 * wheel_radius long). None: 0.4 * wheel_radius."""
    max_accel: Positive | None = None
    """Limit on speed changes, units/s^2 (holonomic: |dv/dt|; car: |d(r w_r)/dt|).

    None: no limit (the paper's kinematic eq. 6: the speed follows the command at once)."""
    sensor_noise: NonNegative = 0.0
    """Standard deviation of the Gaussian noise on each sensed obstacle and human position
    (per coordinate, drawn anew every step), units. 0: exact sensing."""
    search_point: Vec2 | None = None
    """Human runs: where the robot drives before it first sees the human, units.

    None: the centre of the scene's bounds (see :mod:`qhcore.human`)."""

    @model_validator(mode="after")
    def _car_needs_geometry(self) -> Robot:
        if self.model == "car":
            for key in ("wheelbase", "track", "wheel_radius", "max_steer_deg",
                        "max_steer_rate_deg"):
                if getattr(self, key) is None:
                    raise ValueError(f"{key}: required for a car robot")
        return self

    @property
    def heading_rad(self) -> float:
        return math.radians(self.heading_deg)

    @property
    def max_steer_rad(self) -> float:
        """Maximum steering angle theta_max of eq. 7, radians (car only)."""
        if self.max_steer_deg is None:
            raise ValueError("max_steer_deg: not set (holonomic robot)")
        return math.radians(self.max_steer_deg)


class Human(Frozen):
    """The walking human: a goal beyond follow_distance, an obstacle inside safety_distance."""

    position: Vec2
    speed: NonNegative = 1.0
    """Walking speed, units/s."""
    waypoints: Annotated[tuple[Vec2, ...], Field(max_length=MAX_WAYPOINTS)] = ()
    """Points walked through in order; the last is where the human stops."""
    follow_distance: Positive = 2.0
    """Beyond this distance, units, the human attracts the robot."""
    safety_distance: Positive = 1.0
    """Inside this distance, units, the human repels the robot."""
    attraction_gain: Positive = 1.0
    """k_h of the human's quasi-harmonic attraction, units^2/s: beyond follow_distance the
    command is k_h (1 - exp(-attraction_k rho^2)) / rho towards the human, rho = r - follow."""
    attraction_k: Positive = 1.0
    """Shape constant of that attraction, 1/units^2 (like the goal's k, eq. 5)."""
    repulsion: Positive = 1.0
    """q_h of the human's source inside safety_distance, units^2/s: the command there is
    q_h (1/r - 1/D_r) away from the human, zero at D_r a quarter of the band beyond the
    safety distance (see :mod:`qhcore.human`)."""
    radius: NonNegative = 0.3
    """Body radius for collisions with the robot, units."""

    @model_validator(mode="after")
    def _band(self) -> Human:
        if self.safety_distance >= self.follow_distance:
            raise ValueError(
                f"safety_distance: {self.safety_distance} must be below follow_distance "
                f"{self.follow_distance}"
            )
        return self


class Simulation(Frozen):
    """Defaults for ``qh-sandbox simulate`` (the command line overrides them)."""

    duration: Positive = 30.0
    """Simulated time, s."""
    dt: Annotated[float, Field(ge=MIN_DT, description=(
        f"Fixed step, s (at least {MIN_DT:g}; duration / dt at most {MAX_SIM_STEPS:.0e} "
        "steps).")), AfterValidator(finite)] = 0.01
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    """Seed of the sensor-noise generator (``robot.sensor_noise``); ``--seed`` overrides it."""

    @model_validator(mode="after")
    def _steps(self) -> Simulation:
        steps = self.duration / self.dt
        if steps > MAX_SIM_STEPS:
            raise ValueError(f"dt: {self.duration:g} s in steps of {self.dt:g} s is {steps:.3g} "
                             f"steps, over the limit of {MAX_SIM_STEPS:.0e}")
        return self


class CameraPose(Frozen):
    """A camera pose for a lesson step, scene units (z up)."""

    position: tuple[Finite, Finite, Finite]
    look_at: tuple[Finite, Finite, Finite]


class LessonStep(Frozen):
    """One step of a lesson: what to say, and what the sandbox sets when the step opens.

    Every key but ``title`` is optional; what a step does not set stays as it was."""

    title: Annotated[str, Field(min_length=1, max_length=120)]
    text: Annotated[str, Field(max_length=4000)] = ""
    """Markdown shown under the title (raw HTML is shown as text)."""
    scene: Annotated[str, Field(max_length=200)] | None = None
    """A shipped scene to open at this step (its name in static_scenes/, no path)."""
    k_t: Finite | None = None
    """Vortex gain to set, as the k_t slider would."""
    surface: Literal["phi", "log_speed", "robot"] | None = None
    """Surface to show: Phi, log10 |v|, or the robot's view."""
    streamlines: bool | None = None
    tracers: bool | None = None
    """Tracer particles flowing with the field."""
    trace: bool | None = None
    """Trace k_t: the critical points' paths over the k_t slider's range."""
    camera: Literal["overview", "top"] | CameraPose | None = None
    inspect: Literal["saddle", "trap", "stable node"] | None = None
    """Fly to the first critical point of this kind (in the order of the list) and show
    its close-up."""
    reset: bool = False
    """Put the robot (and the human) back at the start first."""
    play: bool | None = None
    """Play the simulation from where it is (True) or pause it (False)."""


def bounds_problem(bounds: Bounds) -> str:
    """Why ``((xmin, ymin), (xmax, ymax))`` is outside the limits, or ``""``.

    >>> bounds_problem(((0, 0), (300, 3)))
    ''
    >>> bounds_problem(((0, 0), (300, 2)))
    'the sides are 300 x 2, an aspect ratio of 150 (at most 100)'
    >>> bounds_problem(((1000, 1000), (1000.002, 1000.002)))[:62]
    'they reach 1000 from the origin, over 1000 times their larger '
    """
    (x0, y0), (x1, y1) = bounds
    if not (x0 < x1 and y0 < y1):
        return f"need xmin < xmax and ymin < ymax, got {_pair(bounds)}"
    w, h = x1 - x0, y1 - y0
    lo, hi = min(w, h), max(w, h)
    tol = 1 + 1e-9  # a side computed as xmax - xmin may miss a limit by a rounding error
    if hi > MAX_SIDE * tol:
        return f"the larger side is {hi:.6g}, over the limit of {MAX_SIDE:g}"
    if lo * tol < MIN_SIDE:
        return f"the smaller side is {lo:.6g}, under the limit of {MIN_SIDE:g}"
    if hi > MAX_ASPECT * lo * tol:
        return (f"the sides are {w:.6g} x {h:.6g}, an aspect ratio of {hi / lo:.6g} "
                f"(at most {MAX_ASPECT:g})")
    far = max(abs(x0), abs(x1), abs(y0), abs(y1))
    if far > MAX_OFFSET * hi * tol:
        return (f"they reach {far:.6g} from the origin, over {MAX_OFFSET:g} times their larger "
                f"side ({hi:.6g}): move the scene nearer the origin (the view draws in float32)")
    return ""


def _pair(bounds: Bounds) -> str:
    (x0, y0), (x1, y1) = bounds
    return f"[[{x0:g}, {y0:g}], [{x1:g}, {y1:g}]]"


class Scene(Frozen):
    """One scene file. ``bounds`` is ``((xmin, ymin), (xmax, ymax))`` in scene units."""

    name: Annotated[str, Field(min_length=1, max_length=200)]
    description: Annotated[str, Field(max_length=MAX_DESCRIPTION)] = ""
    """Markdown shown next to the scene in the sandbox."""
    bounds: Annotated[tuple[Vec2, Vec2], Field(description=(
        "[[xmin, ymin], [xmax, ymax]], units. Limits: xmin < xmax, ymin < ymax; each side "
        f"between {MIN_SIDE:g} and {MAX_SIDE:g}; the longer side at most {MAX_ASPECT:g} times "
        f"the shorter; every coordinate within {MAX_OFFSET:g} times the longer side of the "
        "origin."))]
    field: FieldParams = FieldParams()
    goal: Goal | None = None
    obstacles: Annotated[tuple[Obstacle, ...], Field(max_length=MAX_OBSTACLES)] = ()
    robot: Robot | None = None
    human: Human | None = None
    simulation: Simulation | None = None
    lesson: Annotated[tuple[LessonStep, ...], Field(max_length=MAX_LESSON_STEPS)] = ()
    """Ordered lesson steps the panel walks through with Back and Next."""

    @model_validator(mode="after")
    def _consistent(self) -> Scene:
        problem = bounds_problem(self.bounds)
        if problem:
            raise ValueError(f"bounds: {problem}")
        for i, ob in enumerate(self.obstacles):
            if self.goal is not None and _inside(ob, self.goal.position):
                raise ValueError(f"goal.position: {self.goal.position} lies inside obstacles[{i}]")
            if self.robot is not None and _inside(ob, self.robot.position, self.robot.radius):
                raise ValueError(
                    f"robot.position: {self.robot.position} lies inside obstacles[{i}]"
                )
            if self.human is not None and _inside(ob, self.human.position):
                raise ValueError(
                    f"human.position: {self.human.position} lies inside obstacles[{i}]"
                )
        return self

    @property
    def xmin(self) -> float:
        return self.bounds[0][0]

    @property
    def ymin(self) -> float:
        return self.bounds[0][1]

    @property
    def xmax(self) -> float:
        return self.bounds[1][0]

    @property
    def ymax(self) -> float:
        return self.bounds[1][1]

    @property
    def extent(self) -> float:
        """The larger side of the bounds, units."""
        return max(self.xmax - self.xmin, self.ymax - self.ymin)

    def replace_obstacle(self, index: int, **update: Any) -> Scene:
        """A new scene with obstacle ``index`` updated (validated)."""
        obstacles = list(self.obstacles)
        obstacles[index] = _revalidate(obstacles[index], update)
        return _revalidate(self, {"obstacles": tuple(obstacles)})

    def with_updates(self, **update: Any) -> Scene:
        """A new, validated scene; nested models may be given as dicts."""
        return _revalidate(self, update)


def _revalidate(model: Any, update: dict[str, Any]) -> Any:
    data = model.model_dump(mode="python")
    for key, value in update.items():
        data[key] = value.model_dump(mode="python") if isinstance(value, BaseModel) else (
            [v.model_dump(mode="python") if isinstance(v, BaseModel) else v for v in value]
            if isinstance(value, tuple | list) and key == "obstacles" else value
        )
    try:
        return type(model).model_validate(data)
    except ValidationError as err:
        raise SceneError(one_line(err, "<edit>", _SCENE_KEYS)) from None


def _inside(ob: Obstacle, p: tuple[float, float], margin: float = 0.0) -> bool:
    dx, dy = p[0] - ob.position[0], p[1] - ob.position[1]
    r = ob.radius + margin
    if ob.shape == "square":
        return max(abs(dx), abs(dy)) < r or (margin > 0 and math.hypot(
            max(abs(dx) - ob.radius, 0.0), max(abs(dy) - ob.radius, 0.0)) < margin)
    return math.hypot(dx, dy) < r


_SCENE_KEYS = frozenset(name for model in (Scene, FieldParams, Goal, Obstacle, Robot, Human,
                                           Simulation, LessonStep, CameraPose)
                        for name in model.model_fields)
"""Every key a scene file can have, at any depth."""


def parse_scene(data: Any, source: str = "<scene>") -> Scene:
    """A scene from a decoded TOML/JSON document (or a dict built in code), validated.

    Parameters
    ----------
    data
        The document: the keys of a scene file (``docs/design.md``, "Public contract").
    source
        What error messages name the document (a file name, say).

    Returns
    -------
    Scene
        The frozen scene.

    Raises
    ------
    SceneError
        One line naming the source and the key, for any problem.

    Examples
    --------
    >>> s = parse_scene({"name": "two obstacles", "bounds": [[-1, -1], [1, 1.5]],
    ...                  "goal": {"position": [0, 1], "model": "harmonic"},
    ...                  "obstacles": [{"position": [-0.1, 0]}, {"position": [0.1, 0]}]})
    >>> len(s.obstacles), s.goal.model
    (2, 'harmonic')
    >>> parse_scene({"name": "x", "bounds": [[0, 0], [1, 1]], "goal": {"position": [2, 0],
    ...              "k_g": -1}}, "mine.toml")
    Traceback (most recent call last):
    ...
    qhcore.scene.SceneError: mine.toml: goal.k_g: Input should be greater than 0
    """
    if not isinstance(data, dict):
        raise SceneError(f"{source}: <scene>: expected a table of keys, got {type(data).__name__}")
    _check_counts(data, source)
    try:
        return Scene.model_validate(data)
    except ValidationError as err:
        raise SceneError(one_line(err, source, _SCENE_KEYS)) from None


def _check_counts(data: dict[str, Any], source: str) -> None:
    """Refuse absurd list lengths before validation costs anything (a 1 MB file can hold
    tens of thousands of obstacles)."""
    obstacles = data.get("obstacles")
    if isinstance(obstacles, list | tuple) and len(obstacles) > MAX_OBSTACLES:
        raise SceneError(f"{source}: obstacles: {len(obstacles)} obstacles, at most "
                         f"{MAX_OBSTACLES} are allowed")
    human = data.get("human")
    waypoints = human.get("waypoints") if isinstance(human, dict) else None
    if isinstance(waypoints, list | tuple) and len(waypoints) > MAX_WAYPOINTS:
        raise SceneError(f"{source}: human.waypoints: {len(waypoints)} waypoints, at most "
                         f"{MAX_WAYPOINTS} are allowed")


def parse_scene_text(text: str | bytes, fmt: Literal["toml", "json"], source: str) -> Scene:
    """Parse scene text (an upload, say) without touching the file system."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise SceneError(f"{source}: <file>: not UTF-8 text") from None
    try:
        data = tomllib.loads(text) if fmt == "toml" else json.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{source}: <file>: invalid TOML: {err}") from None
    except json.JSONDecodeError as err:
        raise SceneError(f"{source}: <file>: invalid JSON: {err}") from None
    except RecursionError:
        raise SceneError(f"{source}: <file>: nested too deeply to be a scene") from None
    except ValueError as err:
        # Python refuses integers of more than 4300 digits (int_max_str_digits) while
        # decoding: a number no scene needs.
        raise SceneError(f"{source}: <file>: a number in it is too long "
                         f"({shown(str(err), 80)})") from None
    return parse_scene(data, source)


def load_scene(path: str | Path | Traversable, shown_as: str | None = None) -> Scene:
    """Load a ``.toml`` or ``.json`` scene file.

    Parameters
    ----------
    path
        A path, or a shipped file from :func:`shipped_dir`.
    shown_as
        What errors name the file (default: the path as given; shipped files are named
        ``static_scenes/NAME``, never where the package keeps them).

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        One line: a missing or unreadable file, a file over :data:`MAX_FILE_BYTES`, invalid
        TOML or JSON, or a scene that does not validate.
    """
    path = Path(path) if isinstance(path, str) else path
    name = shown(str(path) if shown_as is None else shown_as, 120)  # (a file name can
    # hold newlines and be 4 kB long)
    suffix = Path(path.name).suffix.lower()
    if suffix not in (".toml", ".json"):
        raise SceneError(f"{name}: <file>: expected a .toml or .json scene file")
    try:
        with path.open("rb") as fh:
            # read one byte more than allowed: a larger file is refused without reading it all
            text = fh.read(MAX_FILE_BYTES + 1)
    except (OSError, ValueError) as err:  # (ValueError: a NUL in the name)
        raise SceneError(f"{name}: <file>: {getattr(err, 'strerror', None) or err}") from None
    if len(text) > MAX_FILE_BYTES:
        raise SceneError(f"{name}: <file>: over the {MAX_FILE_BYTES / 2**20:g} MiB limit for "
                         "scene files")
    return parse_scene_text(text, "toml" if suffix == ".toml" else "json", name)


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """A JSON-ready dict of the scene, omitting unset optional sections."""
    return scene.model_dump(mode="json", exclude_none=True)


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write the scene as JSON (the format round-trips through :func:`load_scene`).

    Parameters
    ----------
    scene
        The scene.
    path
        The file to write (``.json``; unset optional tables are left out).
    """
    Path(path).write_text(json.dumps(scene_to_dict(scene), indent=2) + "\n", encoding="utf-8")


def scene_json_schema() -> dict[str, Any]:
    """The JSON Schema of a scene file (kept in ``static_scenes/scene.schema.json``)."""
    schema = Scene.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "qh-sandbox scene"
    # The limits that JSON Schema cannot say (file size, the bounds' shape, steps), as an
    # annotation; maxItems / maxLength / minimum carry the others as well.
    schema["x-limits"] = dict(LIMITS)
    return schema


def load_static_scene(stem: str, directory: Path | Traversable | None = None) -> Scene:
    """A shipped scene by its file stem, and only that: no path is tried, and errors name
    the file ``static_scenes/NAME``."""
    for item in list_static_scenes(directory):
        if Path(item.name).stem == stem:
            return load_scene(item, f"static_scenes/{item.name}")
    raise SceneError(f"{shown(stem, 120)}: <file>: no shipped scene has this name")


def _is_scene_file(name: str) -> bool:
    return (Path(name).suffix in (".toml", ".json") and not name.endswith(".schema.json")
            and not name.startswith("_"))


def list_static_scenes(directory: Path | Traversable | None = None) -> list[Traversable]:
    """The shipped scene files, sorted by name.

    Parameters
    ----------
    directory
        The folder (default: :func:`shipped_dir`). Files whose name starts with ``_`` are not
        scenes (``_order.toml`` lists their lesson order).

    Returns
    -------
    list of Traversable
        Read them with :func:`load_scene`; ``Path(item.name).stem`` is the name
        :func:`resolve_scene` takes.
    """
    folder = shipped_dir() if directory is None else directory
    if not folder.is_dir():
        return []
    return sorted((p for p in folder.iterdir() if p.is_file() and _is_scene_file(p.name)),
                  key=lambda p: p.name)


def scenes_in_lesson_order(directory: Path | Traversable | None = None) -> list[Traversable]:
    """The shipped scenes in the order ``_order.toml`` gives (``order = [stem, ...]``),
    then any others by name: the order a teacher goes through them."""
    folder = shipped_dir() if directory is None else directory
    scenes = list_static_scenes(folder)
    order_file = folder / "_order.toml"
    order: list[str] = []
    if order_file.is_file():
        order = [str(x) for x in tomllib.loads(order_file.read_text("utf-8")).get("order", [])]
    rank = {stem: i for i, stem in enumerate(order)}
    return sorted(scenes, key=lambda p: (rank.get(Path(p.name).stem, len(rank)), p.name))


def resolve_scene(name_or_path: str, directory: Path | Traversable | None = None) -> Scene:
    """A scene by file path, or a shipped scene by its file stem.

    Parameters
    ----------
    name_or_path
        A ``.toml``/``.json`` file, or a shipped scene's name (``fig1_two_obstacles_kt0``;
        :func:`list_static_scenes` lists them).
    directory
        Where shipped scenes are looked for (default: :func:`shipped_dir`).

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        One line, naming the shipped scenes when nothing has that name.

    Examples
    --------
    >>> resolve_scene("fig1_two_obstacles_kt0").field.k_t
    0.0
    """
    path = Path(name_or_path)
    try:
        is_file = path.is_file()
    except (OSError, ValueError):  # a name too long for the file system, a NUL in it
        is_file = False
    if is_file:
        return load_scene(path)  # names the file, and refuses other suffixes
    shipped = list_static_scenes(directory)
    for candidate in shipped:
        if Path(candidate.name).stem == name_or_path or candidate.name == name_or_path:
            return load_scene(candidate, f"static_scenes/{candidate.name}")
    names = ", ".join(Path(p.name).stem for p in shipped)
    raise SceneError(f"{shown(name_or_path, 120)}: <file>: no such scene file or static scene "
                     f"({names})")


def write_json_schema(path: Path | None = None) -> None:
    """Regenerate ``static_scenes/scene.schema.json`` (``python -m qhcore.scene``, in a
    checkout)."""
    path = Path(str(shipped_dir() / "scene.schema.json")) if path is None else path
    path.write_text(json.dumps(scene_json_schema(), indent=2, sort_keys=True) + "\n",
                    encoding="utf-8")


if __name__ == "__main__":
    write_json_schema()
