"""Parameter studies: the study file, scene families, parameter grids, runs and Wilson intervals.

A study asks: over many scenes and many robot starts, what fraction of runs reach the goal,
get stuck, collide or time out, as scene parameters vary? This module is the pure part
(numpy, scipy, pydantic): the frozen study model and its JSON Schema, the expansion of a
study into a :class:`Plan` of independent :class:`Task` s, the function that runs one task
(:func:`run_task`: many robots stepped at once, finished ones dropped), and the summary
with 95 % Wilson score intervals. ``app/cli/sweep.py`` executes the plan (in-process or on
Dask) and writes the table, the summary and the plot.

A study file (``.toml`` or ``.json``; unknown keys are errors)::

    name = "k_t sweep"
    seed = 7
    scene = "fig4_holonomic_trapped_kt0"   # a static scene name or a path (or a [family])
    duration = 30.0                        # s (default: the scene's [simulation], else 30)
    dt = 0.02                              # s (default: the scene's, else 0.01)

    [parameters]                           # the Cartesian product of these, first = plot x
    "field.k_t" = { start = 0.0, stop = 1.0, num = 3 }   # np.linspace(start, stop, num)
    "robot.sensor_range" = [0.9, "none"]                 # a list; "none" unsets the key

    [starts]                               # per scene; starts inside a body are skipped
    kind = "grid"                          # "grid" | "random" | "points" | "scene"
    region = [[-0.5, -1.8], [0.5, -1.2]]
    nx = 3
    ny = 2

A parameter is any scalar key of a scene table by its key path (:mod:`qhcore.keys`):
``field.k_t``, ``robot.sensor_range``, ``goal.k_g``, ``obstacles.q`` (every obstacle),
``obstacles[1].radius`` or ``obstacles.1.radius`` (one obstacle; the table, the summary and
the plot name it ``obstacles[1].radius``). A path is checked by building the scene with
each of its values, so a key the scene model gains (``robot.sensor_noise``) works as soon
as it exists.

Seeds: everything random is drawn from ``numpy.random.SeedSequence([seed, stream, ...ids])``
with the ids of what is drawn (the scene, the start), never from the order of execution:
the same study gives the same table whatever the chunking and the number of workers.

>>> study = parse_study({"name": "t", "scene": "fig4_holonomic_trapped_kt0",
...                      "parameters": {"field.k_t": {"start": 0, "stop": 1, "num": 3}}})
>>> study.parameters
{'field.k_t': [0.0, 0.5, 1.0]}
>>> parse_study({"name": "t", "scene": "x", "starts": {"kind": "grid", "nx": 0, "ny": 1}})
Traceback (most recent call last):
...
qhcore.study.StudyError: <study>: starts.nx: Input should be greater than or equal to 1
>>> [round(v, 4) for v in wilson_interval(5, 10)]
[0.2366, 0.7634]
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import time
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from pydantic import (
    AfterValidator,
    BeforeValidator,
    Field,
    ValidationError,
    WithJsonSchema,
    model_validator,
)
from scipy.special import ndtri

from qhcore import sim
from qhcore._models import Finite, Frozen, NonNegative, Positive, Vec2, finite, one_line
from qhcore.field import surface_distance
from qhcore.keys import KeyPath, KeyPathError
from qhcore.outcomes import OUTCOMES, STUCK_KINDS, StuckKind
from qhcore.scene import (
    Scene,
    SceneError,
    parse_scene,
    resolve_scene,
    scene_to_dict,
    shipped_dir,
)
from qhcore.types import FloatArray, IntArray

__all__ = [
    "CATEGORIES",
    "COLUMNS",
    "PLAN_FORMAT",
    "STUCK_KINDS",
    "Family",
    "GridStarts",
    "Plan",
    "PointStarts",
    "RandomStarts",
    "SceneStart",
    "Study",
    "StudyError",
    "Task",
    "TaskResult",
    "Unit",
    "apply_parameter",
    "list_shipped_studies",
    "load_study",
    "noise_seed",
    "parameter_key",
    "parse_study",
    "plan_study",
    "resolve_study",
    "run_task",
    "stuck_kinds",
    "study_json_schema",
    "summarize",
    "wilson_interval",
    "write_json_schema",
]

PLAN_FORMAT = 1
"""Bumped when the expansion of a study into tasks or the table's columns change: part
files written under another format are not mixed with new ones (see the study hash)."""

CATEGORIES = OUTCOMES
"""Outcome categories of the summary (:data:`qhcore.outcomes.OUTCOMES`; ``stuck:KIND``
ones join once stuck_kind is filled). What :func:`stuck_kinds` may say about a stuck robot
is one of :data:`qhcore.outcomes.STUCK_KINDS`."""

# Streams of SeedSequence([seed, stream, ...]): one per kind of random draw.
_STREAM_FAMILY, _STREAM_STARTS, _STREAM_RUN = 1, 2, 3

# Cost model of a vectorised sim.step (measured on the default scene: about 105 us a
# step for a few robots plus 0.3 us per robot). Only used to group units into tasks of
# about ``task_seconds`` of work each; it is part of the plan, so it must stay a constant.
_STEP_S = 110e-6
_ROBOT_STEP_S = 0.3e-6
_CHECK_EVERY = 25
"""Steps between drop-outs of finished robots in :func:`run_task`."""
_PLACE_TRIES = 2000
"""Random draws per obstacle before a family scene is drawn again from scratch."""

class StudyError(SceneError):
    """A study that cannot be run; ``str(err)`` is one line: ``source: key: problem``."""


def _box(b: tuple[Vec2, Vec2]) -> tuple[Vec2, Vec2]:
    (x0, y0), (x1, y1) = b
    if x0 > x1 or y0 > y1:
        raise ValueError(f"need xmin <= xmax and ymin <= ymax, got {b}")
    return b


Box = Annotated[tuple[Vec2, Vec2], AfterValidator(_box)]
"""``[[xmin, ymin], [xmax, ymax]]``; a zero width or height is a line of points."""


def _span(v: Any) -> Any:
    return [v, v] if isinstance(v, int | float) and not isinstance(v, bool) else v


def _ordered(v: tuple[float, float]) -> tuple[float, float]:
    if v[0] > v[1]:
        raise ValueError(f"need min <= max, got {list(v)}")
    return v


FloatSpan = Annotated[tuple[Finite, Finite], BeforeValidator(_span), AfterValidator(_ordered),
                      WithJsonSchema({"oneOf": [
                          {"type": "number"},
                          {"type": "array", "items": {"type": "number"},
                           "minItems": 2, "maxItems": 2}]})]
"""A number (fixed) or ``[min, max]`` (drawn uniformly)."""
IntSpan = Annotated[tuple[Annotated[int, Field(ge=0, le=1000)],
                          Annotated[int, Field(ge=0, le=1000)]],
                    BeforeValidator(_span), AfterValidator(_ordered),
                    WithJsonSchema({"oneOf": [
                        {"type": "integer", "minimum": 0, "maximum": 1000},
                        {"type": "array", "items": {"type": "integer", "minimum": 0,
                                                    "maximum": 1000},
                         "minItems": 2, "maxItems": 2}]})]
"""An integer (fixed) or ``[min, max]`` (drawn uniformly, both included)."""

_MAX_VALUES = 10_000


def _values(v: Any) -> list[float | None]:
    """A parameter's values: a number, a list (``"none"`` unsets the key) or a range."""
    if isinstance(v, dict):
        if set(v) != {"start", "stop", "num"}:
            raise ValueError("a range needs exactly the keys start, stop, num")
        start, stop, num = v["start"], v["stop"], v["num"]
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in (start, stop)):
            raise ValueError("a range's start and stop must be numbers")
        if not isinstance(num, int) or isinstance(num, bool) or not 1 <= num <= _MAX_VALUES:
            raise ValueError(f"a range's num must be an integer from 1 to {_MAX_VALUES}")
        vals = np.linspace(finite(float(start)), finite(float(stop)), num)
        return [float(f"{x:.12g}") for x in vals]  # 0.6 rather than 0.6000000000000001
    items = v if isinstance(v, list | tuple) else [v]
    if not items:
        raise ValueError("needs at least one value")
    if len(items) > _MAX_VALUES:
        raise ValueError(f"more than {_MAX_VALUES} values")
    out: list[float | None] = []
    for x in items:
        if isinstance(x, str) and x.lower() == "none":
            out.append(None)
        elif isinstance(x, int | float) and not isinstance(x, bool):
            out.append(finite(float(x)))
        else:
            raise ValueError(f"{x!r} is not a number or \"none\"")
    if len(set(out)) != len(out):
        raise ValueError("repeats a value")
    return out


ParameterValues = Annotated[list[float | None], BeforeValidator(_values), WithJsonSchema({
    "description": "A number, a list of numbers (\"none\" unsets an optional key), or a "
                   "range {start, stop, num} (numpy.linspace).",
    "oneOf": [
        {"type": "number"},
        {"type": "array", "minItems": 1, "items": {"oneOf": [{"type": "number"},
                                                             {"const": "none"}]}},
        {"type": "object", "additionalProperties": False, "required": ["start", "stop", "num"],
         "properties": {"start": {"type": "number"}, "stop": {"type": "number"},
                        "num": {"type": "integer", "minimum": 1}}},
    ]})]

_SECTIONS = ("field", "goal", "robot", "human", "simulation", "obstacles")
_PATH = re.compile(r"^(field|goal|robot|human|simulation|obstacles(?:\[\d+\]|\.\d+)?)"
                   r"\.[A-Za-z_][A-Za-z0-9_]*$")
"""The shape of a parameter's key path (the JSON Schema's; :func:`parameter_key` reads it)."""
_PATH_HELP = ("expected SECTION.KEY (field.k_t, robot.sensor_range, obstacles.q, "
              "obstacles[0].q or obstacles.0.q)")


def parameter_key(path: str) -> KeyPath:
    """A study parameter's key path: ``SECTION.KEY`` (``field.k_t``, ``obstacles.q`` for
    every obstacle) or one obstacle's ``obstacles[i].KEY`` (also ``obstacles.i.KEY``).

    Raises ``ValueError`` (the expected shape) for any other path.

    >>> str(parameter_key("obstacles.1.q")), str(parameter_key("robot.sensor_range"))
    ('obstacles[1].q', 'robot.sensor_range')
    """
    try:
        key = KeyPath.parse(path)
    except KeyPathError:
        raise ValueError(_PATH_HELP) from None
    parts = key.parts
    if not ((len(parts) == 2 and parts[0] in _SECTIONS and isinstance(parts[1], str))
            or (len(parts) == 3 and parts[0] == "obstacles" and isinstance(parts[1], int)
            and isinstance(parts[2], str))):
        raise ValueError(_PATH_HELP)
    return key


def _paths(v: dict[str, list[float | None]]) -> dict[str, list[float | None]]:
    """The parameters with their keys in the canonical spelling (``obstacles[0].q``)."""
    out: dict[str, list[float | None]] = {}
    for key, values in v.items():
        try:
            canonical = str(parameter_key(key))
        except ValueError as err:
            raise ValueError(f"{key}: {err}") from None
        if canonical in out:
            raise ValueError(f"{key}: names the same key as an earlier one ({canonical})")
        out[canonical] = values
    return out


class Family(Frozen):
    """Random obstacle fields: ``scenes`` scenes drawn from the study seed, each the
    ``base`` scene (goal, robot, field, bounds) with its obstacles replaced."""

    base: Annotated[str, Field(min_length=1)]
    """Static scene name or path (relative to the study file) giving everything but the
    obstacles; it must have a [robot]."""
    scenes: Annotated[int, Field(ge=1, le=1_000_000)]
    """How many scenes to draw."""
    obstacles: IntSpan = (2, 2)
    """Obstacles per scene: a number or [min, max]."""
    q: FloatSpan = (0.2, 0.2)
    """Source strength of each obstacle: a number or [min, max] (uniform)."""
    radius: FloatSpan = (0.05, 0.05)
    """Body radius (half side of a square), units: a number or [min, max]."""
    circulation: Annotated[tuple[Finite, ...], Field(min_length=1)] = (1.0,)
    """Circulation senses, each obstacle's drawn uniformly from this list."""
    shape: Annotated[tuple[Literal["circle", "square"], ...], Field(min_length=1)] = ("circle",)
    """Shapes, each obstacle's drawn uniformly from this list."""
    region: Box | None = None
    """Where centres are drawn, [[xmin, ymin], [xmax, ymax]] (default: the bounds). Every
    body also lies inside the scene's bounds."""
    min_gap: NonNegative = 0.0
    """Smallest gap between two bodies' surfaces, units."""
    max_gap: Positive | None = None
    """Each obstacle after the first lies within this gap of an earlier one, units (None:
    anywhere): keeps the obstacles close together."""
    goal_clearance: NonNegative = 0.1
    """Smallest distance from the goal to a body's surface, units."""
    start_clearance: NonNegative = 0.1
    """Smallest gap between a start's footprint (the robot's radius) and a body, units."""

    @model_validator(mode="after")
    def _radius_non_negative(self) -> Family:
        if self.radius[0] < 0:
            raise ValueError(f"radius: must be >= 0, got {list(self.radius)}")
        if self.max_gap is not None and self.max_gap < self.min_gap:
            raise ValueError(f"max_gap: {self.max_gap} is below min_gap {self.min_gap}")
        return self


class SceneStart(Frozen):
    """One start per scene: the scene's robot position."""

    kind: Literal["scene"] = "scene"


class GridStarts(Frozen):
    """An ``nx x ny`` grid of starts over ``region`` (a single row/column sits mid-region)."""

    kind: Literal["grid"]
    region: Box | None = None
    """[[xmin, ymin], [xmax, ymax]], default the scene's bounds."""
    nx: Annotated[int, Field(ge=1, le=10_000)]
    ny: Annotated[int, Field(ge=1, le=10_000)]


class RandomStarts(Frozen):
    """``count`` starts drawn uniformly over ``region``, different in each scene."""

    kind: Literal["random"]
    region: Box | None = None
    """[[xmin, ymin], [xmax, ymax]], default the scene's bounds."""
    count: Annotated[int, Field(ge=1, le=1_000_000)]


class PointStarts(Frozen):
    """Starts given one by one."""

    kind: Literal["points"]
    points: Annotated[tuple[Vec2, ...], Field(min_length=1)]


Starts = Annotated[SceneStart | GridStarts | RandomStarts | PointStarts,
                   Field(discriminator="kind")]


class Study(Frozen):
    """One study file. Exactly one of ``scene`` and ``family`` names the scenes."""

    name: Annotated[str, Field(min_length=1)]
    description: str = ""
    """Markdown: what the study asks."""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    """Root of every random draw (family scenes, random starts, per-run noise seeds)."""
    scene: Annotated[str, Field(min_length=1)] | None = None
    """Static scene name or path (relative to the study file); it must have a [robot]."""
    family: Family | None = None
    parameters: Annotated[dict[str, ParameterValues], AfterValidator(_paths), Field(
        json_schema_extra={"propertyNames": {"pattern": _PATH.pattern}})] = {}  # noqa: RUF012
    """Scene key path (SECTION.KEY, or obstacles[i].KEY also written obstacles.i.KEY) ->
    values; the study runs their Cartesian product (file order, the last key varying
    fastest). The first key is the plot's x axis. Keys are kept as obstacles[i].KEY."""
    starts: Starts = SceneStart()
    duration: Positive | None = None
    """Simulated time per run, s (default: the scene's [simulation], else 30)."""
    dt: Positive | None = None
    """Fixed step, s (default: the scene's [simulation], else 0.01)."""
    chunk_robots: Annotated[int, Field(ge=1, le=100_000)] = 512
    """Most robots stepped together in one vectorised chunk."""
    task_seconds: Annotated[float, Field(gt=0, le=3600)] = 1.0
    """Estimated (upper bound) seconds of work per task: chunks are grouped into tasks
    of about this much so that scheduling overhead stays small."""

    @model_validator(mode="after")
    def _one_source(self) -> Study:
        if (self.scene is None) == (self.family is None):
            raise ValueError("scene: give either scene = NAME or a [family], not "
                             + ("both" if self.scene is not None else "neither"))
        return self


_STUDY_KEYS = frozenset(name for model in (Study, Family, SceneStart, GridStarts, RandomStarts,
                                           PointStarts) for name in model.model_fields)


def parse_study(data: Any, source: str = "<study>") -> Study:
    """Validate a decoded TOML/JSON study; raise :class:`StudyError` in one line."""
    if not isinstance(data, dict):
        raise StudyError(f"{source}: <study>: expected a table of keys, got {type(data).__name__}")
    try:
        return Study.model_validate(data)
    except ValidationError as err:
        raise StudyError(one_line(err, source, _STUDY_KEYS, whole="<study>",
                                  named=frozenset({"parameters"}))) from None


def load_study(path: str | Path | Traversable, shown_as: str | None = None) -> Study:
    """Load a ``.toml`` or ``.json`` study file (a path, or a shipped one from
    :func:`list_shipped_studies`); its scene references are not resolved yet:
    :func:`plan_study` does that. Errors name it ``shown_as`` (default: the path)."""
    path = Path(path) if isinstance(path, str) else path
    shown = str(path) if shown_as is None else shown_as
    suffix = Path(path.name).suffix.lower()
    if suffix not in (".toml", ".json"):
        raise StudyError(f"{shown}: <file>: expected a .toml or .json study file")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise StudyError(f"{shown}: <file>: {err.strerror or err}") from None
    except UnicodeDecodeError:
        raise StudyError(f"{shown}: <file>: not UTF-8 text") from None
    try:
        data = tomllib.loads(text) if suffix == ".toml" else json.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise StudyError(f"{shown}: <file>: invalid TOML: {err}") from None
    except json.JSONDecodeError as err:
        raise StudyError(f"{shown}: <file>: invalid JSON: {err}") from None
    return parse_study(data, shown)


def list_shipped_studies() -> list[Traversable]:
    """The study files shipped in ``static_scenes/studies/`` (package data), by name."""
    folder = shipped_dir() / "studies"
    return sorted((p for p in folder.iterdir() if p.is_file()
                   and Path(p.name).suffix in (".toml", ".json")
                   and not p.name.endswith(".schema.json")), key=lambda p: p.name)


def resolve_study(name_or_path: str) -> tuple[Study, Path | None]:
    """A study by file path, or a shipped study by its file stem (``fig4_kt_sweep``), and
    the folder its relative scene references are read from (None for a shipped study:
    its scenes are shipped ones, by name)."""
    path = Path(name_or_path)
    try:
        is_file = path.is_file()
    except (OSError, ValueError):
        is_file = False
    if is_file:
        return load_study(path), path.parent
    shipped = list_shipped_studies()
    for item in shipped:
        if Path(item.name).stem == name_or_path or item.name == name_or_path:
            return load_study(item, f"static_scenes/studies/{item.name}"), None
    names = ", ".join(Path(p.name).stem for p in shipped)
    raise StudyError(f"{name_or_path[:120]}: <file>: no such study file or shipped study "
                     f"({names})")


def study_json_schema() -> dict[str, Any]:
    """The JSON Schema of a study file (kept in ``static_scenes/studies/study.schema.json``)."""
    schema = Study.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "qh-sandbox parameter study"
    return schema


def write_json_schema(path: Path | None = None) -> None:
    """Regenerate ``static_scenes/studies/study.schema.json`` (``python -m qhcore.study``,
    in a checkout)."""
    path = Path(str(shipped_dir() / "studies" / "study.schema.json")) if path is None else path
    path.write_text(json.dumps(study_json_schema(), indent=2, sort_keys=True) + "\n",
                    encoding="utf-8")


# --- parameters ------------------------------------------------------------------------


def apply_parameter(data: dict[str, Any], path: str, value: float | None) -> None:
    """Set the scalar key ``path`` (``robot.sensor_range``, ``obstacles.q``,
    ``obstacles[1].q`` or ``obstacles.1.q``: :func:`parameter_key`) in a scene dict
    (``Scene.model_dump()``), in place; ``None`` unsets an optional key.

    Raises ``ValueError("problem")`` when the path cannot be set; a key the scene model
    does not know is set anyway (validating the scene then reports it).
    """
    parts = parameter_key(path).parts
    section, key = str(parts[0]), str(parts[-1])
    index = parts[1] if len(parts) == 3 else None
    if section == "obstacles":
        obstacles = data.get("obstacles") or []
        if not obstacles:
            raise ValueError("the scene has no obstacles")
        if isinstance(index, int) and index >= len(obstacles):
            raise ValueError(f"the scene has {len(obstacles)} obstacles")
        targets = obstacles if not isinstance(index, int) else [obstacles[index]]
    else:
        target = data.get(section)
        if target is None:
            if section != "simulation":
                raise ValueError(f"the scene has no [{section}]")
            target = data["simulation"] = {}
        targets = [target]
    for t in targets:
        if isinstance(t.get(key), dict | list | tuple):
            raise ValueError("not a scalar key")
        t[key] = value


def _scene_problem(err: SceneError) -> tuple[str, str]:
    """(key, problem) of a scene error ``<scene>: key: problem``."""
    text = str(err)
    text = text[len("<scene>: "):] if text.startswith("<scene>: ") else text
    key, _, problem = text.partition(": ")
    return key, problem


def _fmt(v: float | None) -> str:
    return "none" if v is None else f"{v:g}"


# --- the plan --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Unit:
    """One chunk: a block of starts of one scene at one parameter point."""

    scene_id: int
    point_id: int
    block: int
    """Index of this block among the point's blocks of at most ``chunk_robots`` starts."""
    scene: Scene
    """The scene with the point's parameters applied."""
    values: tuple[float | None, ...]
    """The point's parameter values, in the order of :attr:`Plan.keys`."""
    start_ids: IntArray
    """(M,) index of each start in its scene's list of starts (skipped ones included)."""
    starts: FloatArray
    """(M, 2) start positions, units."""
    duration: float
    dt: float
    seed: int
    """The study seed."""

    @property
    def n_steps(self) -> int:
        return max(1, round(self.duration / self.dt))

    @property
    def cost(self) -> float:
        """Estimated seconds of work (every robot runs to the end: an upper bound)."""
        return self.n_steps * (_STEP_S + _ROBOT_STEP_S * len(self.start_ids))


@dataclass(frozen=True, eq=False)
class Task:
    """What one worker runs: consecutive units (a few points of a scene, say)."""

    task_id: int
    keys: tuple[str, ...]
    units: tuple[Unit, ...]

    @property
    def n_runs(self) -> int:
        return sum(len(u.start_ids) for u in self.units)

    @property
    def cost(self) -> float:
        return sum(u.cost for u in self.units)


@dataclass(frozen=True, eq=False)
class Plan:
    """A study expanded: every scene, parameter point, start and task."""

    study: Study
    source: str
    keys: tuple[str, ...]
    """Swept scene keys, the study's order."""
    points: tuple[tuple[float | None, ...], ...]
    """Every point of the Cartesian product; ``point_id`` indexes it."""
    scenes: tuple[Scene, ...]
    """Each scene before parameters (family scenes, or the base scene once)."""
    n_starts: tuple[int, ...]
    """Starts per scene before skipping."""
    tasks: tuple[Task, ...]
    hash: str
    """SHA-256 of what determines the table (the study without name and description, the
    resolved base scene, :data:`PLAN_FORMAT`): a resumed run checks it."""

    @property
    def n_runs(self) -> int:
        return sum(t.n_runs for t in self.tasks)

    @property
    def robot_steps_bound(self) -> int:
        """Robot-steps if no robot finished early."""
        return sum(u.n_steps * len(u.start_ids) for t in self.tasks for u in t.units)


def _resolve(ref: str, base_dir: Path | None) -> Scene:
    if base_dir is not None and (base_dir / ref).is_file():
        return resolve_scene(str(base_dir / ref))
    return resolve_scene(ref)


def _derive(seed: int, *ids: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, *ids])


def _region(box: tuple[Vec2, Vec2] | None, scene: Scene) -> tuple[Vec2, Vec2]:
    return box if box is not None else scene.bounds


def _axis(lo: float, hi: float, n: int) -> FloatArray:
    return np.array([0.5 * (lo + hi)]) if n == 1 else np.linspace(lo, hi, n)


def make_starts(study: Study, scene: Scene, scene_id: int) -> FloatArray:
    """(S, 2) the starts of scene ``scene_id`` (before skipping those inside bodies)."""
    spec = study.starts
    if isinstance(spec, SceneStart):
        assert scene.robot is not None
        return np.array([scene.robot.position], dtype=np.float64)
    if isinstance(spec, PointStarts):
        return np.array(spec.points, dtype=np.float64).reshape(-1, 2)
    (x0, y0), (x1, y1) = _region(spec.region, scene)
    if isinstance(spec, GridStarts):
        gx, gy = np.meshgrid(_axis(x0, x1, spec.nx), _axis(y0, y1, spec.ny))
        return np.stack((gx.ravel(), gy.ravel()), axis=-1)
    rng = np.random.default_rng(_derive(study.seed, _STREAM_STARTS, scene_id))
    return np.stack((rng.uniform(x0, x1, spec.count), rng.uniform(y0, y1, spec.count)), axis=-1)


def _surface(centre: FloatArray, radius: float, square: bool, p: ArrayLike) -> FloatArray:
    """(K,) distance from points p (K, 2) to one body's surface."""
    return surface_distance(centre[None], np.array([radius]), np.array([square]),
                            np.asarray(p, dtype=np.float64).reshape(-1, 2))[:, 0]


def _body_gap(a: tuple[FloatArray, float, bool], b: tuple[FloatArray, float, bool]) -> float:
    """Gap between two bodies' surfaces (negative: they overlap), units."""
    (ca, ra, sa), (cb, rb, sb) = a, b
    if sa and sb:
        dx = abs(ca[0] - cb[0]) - ra - rb
        dy = abs(ca[1] - cb[1]) - ra - rb
        return max(dx, dy) if dx < 0 and dy < 0 else math.hypot(max(dx, 0.0), max(dy, 0.0))
    if not sa and not sb:
        return float(math.hypot(ca[0] - cb[0], ca[1] - cb[1]) - ra - rb)
    (cc, rc), (cs, rs) = ((ca, ra), (cb, rb)) if not sa else ((cb, rb), (ca, ra))
    return float(_surface(cs, rs, True, cc)[0] - rc)


def family_scene(study: Study, base: Scene, scene_id: int, starts: FloatArray,
                 source: str) -> Scene:
    """Scene ``scene_id`` of the study's family: obstacles drawn from
    ``SeedSequence([seed, family stream, scene_id])`` under the placement rules; the robot
    starts at the first start."""
    fam = study.family
    assert fam is not None and base.robot is not None
    rng = np.random.default_rng(_derive(study.seed, _STREAM_FAMILY, scene_id))
    (x0, y0), (x1, y1) = _region(fam.region, base)
    (bx0, by0), (bx1, by1) = base.bounds
    goal = None if base.goal is None else np.array(base.goal.position)
    margin = fam.start_clearance + base.robot.radius
    for _ in range(50):
        n = int(rng.integers(fam.obstacles[0], fam.obstacles[1] + 1))
        bodies: list[tuple[FloatArray, float, bool]] = []
        obstacles: list[dict[str, Any]] = []
        for _k in range(n):
            for _try in range(_PLACE_TRIES):
                r = float(rng.uniform(*fam.radius))
                square = bool(fam.shape[int(rng.integers(len(fam.shape)))] == "square")
                c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
                q = float(rng.uniform(*fam.q))
                circ = float(fam.circulation[int(rng.integers(len(fam.circulation)))])
                body = (c, r, square)
                if not (bx0 <= c[0] - r and c[0] + r <= bx1 and by0 <= c[1] - r
                        and c[1] + r <= by1):
                    continue
                if goal is not None and _surface(c, r, square, goal)[0] < fam.goal_clearance:
                    continue
                if len(starts) and _surface(c, r, square, starts).min() < margin:
                    continue
                gaps = [_body_gap(body, other) for other in bodies]
                if gaps and min(gaps) < fam.min_gap:
                    continue
                if gaps and fam.max_gap is not None and min(gaps) > fam.max_gap:
                    continue
                bodies.append(body)
                obstacles.append({"position": (float(c[0]), float(c[1])), "q": q,
                                  "circulation": circ, "radius": r,
                                  "shape": "square" if square else "circle"})
                break
            else:
                break
        if len(obstacles) == n:
            data = base.model_dump(mode="python")
            data["obstacles"] = obstacles
            data["robot"]["position"] = tuple(float(v) for v in starts[0]) if len(
                starts) else data["robot"]["position"]
            data["name"] = f"{base.name} #{scene_id}"
            try:
                return parse_scene(data)
            except SceneError as err:
                key, problem = _scene_problem(err)
                raise StudyError(f"{source}: family: scene {scene_id}: {key}: {problem}"
                                 ) from None
    raise StudyError(f"{source}: family: could not place the obstacles of scene {scene_id} "
                     f"({_PLACE_TRIES} tries per obstacle, 50 draws): widen region, lower "
                     "min_gap or the clearances, or raise max_gap")


def _scene_at(base_data: dict[str, Any], keys: Sequence[str],
              values: Sequence[float | None]) -> dict[str, Any]:
    data = json.loads(json.dumps(base_data))  # a deep copy of plain data
    for key, value in zip(keys, values, strict=True):
        apply_parameter(data, key, value)
    return data


def _check_parameters(study: Study, scene: Scene, source: str) -> None:
    """Each parameter's values one at a time on the first scene: a precise message."""
    base_data = scene.model_dump(mode="json")
    for key, values in study.parameters.items():
        for value in values:
            try:
                data = _scene_at(base_data, [key], [value])
            except ValueError as err:
                raise StudyError(f"{source}: parameters.{key}: {err}") from None
            try:
                parse_scene(data)
            except SceneError as err:
                skey, problem = _scene_problem(err)
                where = "" if skey == key else f"{skey}: "
                what = "" if problem == "unknown key" else f" (value {_fmt(value)})"
                raise StudyError(f"{source}: parameters.{key}: {where}{problem}{what}"
                                 ) from None


def _timing(scene: Scene, source: str) -> tuple[float, float]:
    sim_ = scene.simulation
    duration = 30.0 if sim_ is None else sim_.duration
    dt = 0.01 if sim_ is None else sim_.dt
    if dt > duration:
        raise StudyError(f"{source}: dt: {dt:g} is longer than duration {duration:g}")
    if duration / dt > 10_000_000:
        raise StudyError(f"{source}: dt: {dt:g} gives more than 10^7 steps over {duration:g} s")
    return duration, dt


def study_hash(study: Study, base: Scene) -> str:
    """SHA-256 (hex) of what determines a study's table."""
    doc = {"format": PLAN_FORMAT,
           "study": study.model_dump(mode="json", exclude={"name", "description"}),
           "base": scene_to_dict(base)}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def plan_study(study: Study, source: str = "<study>", base_dir: Path | None = None) -> Plan:
    """Expand a study into tasks, validating every scene it will run.

    Scene references resolve against ``base_dir`` (the study file's folder) first, then as
    static scene names or paths. Starts inside a body at any parameter point are skipped
    (every point of a scene runs the same starts)."""
    ref = study.scene if study.scene is not None else study.family.base  # type: ignore[union-attr]
    key_name = "scene" if study.scene is not None else "family.base"
    try:
        base = _resolve(ref, base_dir)
    except SceneError as err:
        text = str(err)
        if text.startswith(f"{ref}: <file>: "):  # not found, or not a scene file
            raise StudyError(f"{source}: {key_name}: {ref}: {text.split(': ', 2)[2]}"
                             ) from None
        raise  # a bad scene file: its own error names that file and its key
    if base.robot is None:
        raise StudyError(f"{source}: {key_name}: {ref}: the scene has no [robot] to simulate")
    if study.duration is not None or study.dt is not None:
        simulation = base.simulation.model_dump() if base.simulation else {}
        if study.duration is not None:
            simulation["duration"] = study.duration
        if study.dt is not None:
            simulation["dt"] = study.dt
        base = base.with_updates(simulation=simulation)
    keys = tuple(study.parameters)
    points = tuple(itertools.product(*(study.parameters[k] for k in keys)))
    n_scenes = 1 if study.family is None else study.family.scenes
    scenes: list[Scene] = []
    all_starts: list[FloatArray] = []
    for sid in range(n_scenes):
        starts = make_starts(study, base, sid)
        all_starts.append(starts)
        scenes.append(base if study.family is None
                      else family_scene(study, base, sid, starts, source))
    _check_parameters(study, scenes[0], source)

    units: list[Unit] = []
    for sid, (scene, starts) in enumerate(zip(scenes, all_starts, strict=True)):
        scene_data = scene.model_dump(mode="json")
        at_points: list[Scene] = []
        keep = np.ones(len(starts), bool)
        for values in points:
            try:
                s = parse_scene(_scene_at(scene_data, keys, values))
            except SceneError as err:
                skey, problem = _scene_problem(err)
                at = ", ".join(f"{k} = {_fmt(v)}" for k, v in zip(keys, values, strict=True))
                raise StudyError(f"{source}: parameters: scene {sid} at {at}: {skey}: "
                                 f"{problem}") from None
            at_points.append(s)
            state = sim.initial_state(sim.build_world(s), starts)
            keep &= state.outcome != sim.COLLISION
        ids = np.flatnonzero(keep).astype(np.int64)
        for pid, (s, values) in enumerate(zip(at_points, points, strict=True)):
            duration, dt = _timing(s, source)
            for block, lo in enumerate(range(0, len(ids), study.chunk_robots)):
                sel = ids[lo:lo + study.chunk_robots]
                units.append(Unit(scene_id=sid, point_id=pid, block=block, scene=s,
                                  values=tuple(values), start_ids=sel, starts=starts[sel],
                                  duration=duration, dt=dt, seed=study.seed))
    if not units:
        raise StudyError(f"{source}: starts: every start lies inside a body")
    tasks: list[Task] = []
    group: list[Unit] = []
    cost = 0.0
    for u in units:
        group.append(u)
        cost += u.cost
        if cost >= study.task_seconds:
            tasks.append(Task(task_id=len(tasks), keys=keys, units=tuple(group)))
            group, cost = [], 0.0
    if group:
        tasks.append(Task(task_id=len(tasks), keys=keys, units=tuple(group)))
    return Plan(study=study, source=source, keys=keys, points=points, scenes=tuple(scenes),
                n_starts=tuple(len(s) for s in all_starts), tasks=tuple(tasks),
                hash=study_hash(study, base))


# --- running ---------------------------------------------------------------------------

COLUMNS = ("scene", "point", "start", "seed", "x", "y", "outcome", "stuck_kind", "goal_miss",
           "time", "min_clearance", "final_x", "final_y")
"""Columns of the table besides the parameters (which follow ``point``, named by path)."""


def noise_seed(seed: int, scene_id: int) -> int:
    """The sensor-noise seed (63-bit) of every run of scene ``scene_id``, from the study
    seed and the scene only. The simulation keys each robot's noise stream by (this seed,
    the robot's id) and the study gives each robot its start's id, so a run senses the same
    noise whichever chunk or worker runs it, and every parameter point of a scene sees the
    same noise from the same start (common random numbers: differences between points are
    the parameters', not the draws')."""
    return int(_derive(seed, _STREAM_RUN, scene_id).generate_state(1, np.uint64)[0]
               & np.uint64(2**63 - 1))


def stuck_kinds(world: sim.World, state: sim.SimState
                ) -> tuple[list[StuckKind | None], FloatArray]:
    """Why each robot of ``state`` (all stuck, at the moment they are dropped) is stuck:
    one of :data:`STUCK_KINDS` (None when no equilibrium is found), and the goal miss of
    the short-of-goal ones (nan otherwise); :func:`qhcore.sim.stuck_kinds`."""
    kinds = sim.stuck_kinds(world, state)
    return kinds.names(), np.where(kinds.code == sim.STUCK_SHORT, kinds.goal_miss, np.nan)


@dataclass(frozen=True, eq=False)
class TaskResult:
    """The rows of one task (``columns``: name -> list/array, one entry per run)."""

    task_id: int
    columns: dict[str, Any]
    robot_steps: int
    """Robot-steps actually stepped (finished robots drop out)."""
    seconds: float
    """Wall time of the task in the worker, s."""
    cpu_seconds: float = 0.0
    """CPU time of the worker process over the task, s (below ``seconds``: the core was
    shared)."""


def _run_unit(unit: Unit) -> tuple[dict[str, Any], int]:
    seed = noise_seed(unit.seed, unit.scene_id)
    world = sim.build_world(unit.scene, seed=seed)
    state = sim.initial_state(world, unit.starts, robot_ids=unit.start_ids)
    m = len(unit.start_ids)
    outcome = state.outcome.copy()
    otime = state.outcome_time.copy()
    clear = state.min_clearance.copy()
    final = state.position.copy()
    kinds: list[StuckKind | None] = [None] * m
    goal_miss = np.full(m, np.nan)
    active = np.flatnonzero(outcome == sim.RUNNING)
    state = sim.select(state, active)
    n_steps, done, robot_steps = unit.n_steps, 0, 0
    while done < n_steps and active.size:
        k = min(_CHECK_EVERY, n_steps - done)
        for _ in range(k):
            state = sim.step(world, state, unit.dt)
        robot_steps += k * active.size
        done += k
        fin = state.outcome != sim.RUNNING
        if fin.any():
            idx = active[fin]
            outcome[idx] = state.outcome[fin]
            otime[idx] = state.outcome_time[fin]
            clear[idx] = state.min_clearance[fin]
            final[idx] = state.position[fin]
            stuck = np.flatnonzero(fin & (state.outcome == sim.STUCK))
            if stuck.size:
                names, misses = stuck_kinds(world, sim.select(state, stuck))
                for i, kind, miss in zip(active[stuck], names, misses, strict=True):
                    kinds[int(i)] = kind
                    goal_miss[int(i)] = miss
            keep = np.flatnonzero(~fin)
            active = active[keep]
            state = sim.select(state, keep)
    outcome[active] = sim.TIMEOUT
    otime[active] = state.t
    clear[active] = state.min_clearance
    final[active] = state.position
    cols: dict[str, Any] = {
        "scene": np.full(m, unit.scene_id, np.int64),
        "point": np.full(m, unit.point_id, np.int64),
        "start": unit.start_ids.astype(np.int64),
        "seed": np.full(m, seed, np.int64),
        "x": unit.starts[:, 0].copy(),
        "y": unit.starts[:, 1].copy(),
        "outcome": [sim.STATUS_NAMES[int(c)] for c in outcome],
        "stuck_kind": kinds,
        "goal_miss": [None if np.isnan(v) else float(v) for v in goal_miss],  # null, not NaN
        "time": np.round(otime.astype(np.float64), 9),  # t is a sum of dt: 11.9, not 11.8999..
        "min_clearance": clear.astype(np.float64),
        "final_x": final[:, 0].copy(),
        "final_y": final[:, 1].copy(),
    }
    return cols, robot_steps


def run_task(task: Task) -> TaskResult:
    """Run every unit of a task (robots of a unit stepped together, finished ones dropped
    every few steps, like :func:`qhcore.sim.basin_map`). Pure: the same task gives the
    same rows in any process."""
    t0, c0 = time.perf_counter(), time.process_time()
    parts: list[tuple[Unit, dict[str, Any]]] = []
    robot_steps = 0
    for unit in task.units:
        cols, steps = _run_unit(unit)
        parts.append((unit, cols))
        robot_steps += steps
    columns: dict[str, Any] = {}
    for name in ("scene", "point", *task.keys, *COLUMNS[2:]):
        if name in task.keys:
            j = task.keys.index(name)
            columns[name] = [u.values[j] for u, c in parts for _ in range(len(c["start"]))]
        elif name in ("outcome", "stuck_kind"):
            columns[name] = [v for _, c in parts for v in c[name]]
        else:
            columns[name] = np.concatenate([c[name] for _, c in parts])
    return TaskResult(task_id=task.task_id, columns=columns, robot_steps=robot_steps,
                      seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - c0)


# --- summary ---------------------------------------------------------------------------


def wilson_interval(k: ArrayLike, n: ArrayLike, confidence: float = 0.95
                    ) -> tuple[Any, Any]:
    """Wilson score interval (low, high) of a binomial proportion k / n at ``confidence``.

    Vectorised; nan where n = 0; exactly 0 (1) at the end where k = 0 (k = n)."""
    k_ = np.asarray(k, dtype=np.float64)
    n_ = np.asarray(n, dtype=np.float64)
    z = float(ndtri(0.5 + 0.5 * confidence))
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k_ / n_
        denom = 1.0 + z * z / n_
        centre = (p + z * z / (2 * n_)) / denom
        half = z * np.sqrt(p * (1 - p) / n_ + z * z / (4 * n_ * n_)) / denom
    low = np.where(k_ == 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    high = np.where(k_ == n_, 1.0, np.clip(centre + half, 0.0, 1.0))
    low = np.where(n_ > 0, low, np.nan)
    high = np.where(n_ > 0, high, np.nan)
    if low.ndim == 0:
        return float(low), float(high)
    return low, high


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summarize(keys: Sequence[str], points: Sequence[Sequence[float | None]],
              point: ArrayLike, outcome: Sequence[str], stuck_kind: Sequence[str | None],
              confidence: float = 0.95) -> dict[str, Any]:
    """Outcome fractions per parameter point with Wilson intervals.

    ``point``, ``outcome`` and ``stuck_kind`` are the table's columns. Categories:
    :data:`CATEGORIES`, and ``stuck:KIND`` for every kind found once any stuck run has a
    stuck_kind (each stuck run counts in ``stuck`` and in its kind)."""
    pid = np.asarray(point, dtype=np.int64)
    out_arr = np.asarray(list(outcome), dtype=object)
    kind_arr = np.asarray(list(stuck_kind), dtype=object)
    found = sorted({k for k in kind_arr.tolist() if k is not None},
                   key=lambda k: (STUCK_KINDS.index(k) if k in STUCK_KINDS else 99, k))
    categories: list[str] = [c for o in OUTCOMES
                  for c in (o, *(f"stuck:{k}" for k in found if o == "stuck"))]
    groups = []
    for i, values in enumerate(points):
        sel = pid == i
        n = int(sel.sum())
        counts: dict[str, int] = {c: int((out_arr[sel] == c).sum()) for c in CATEGORIES}
        for k in found:
            counts[f"stuck:{k}"] = int(((out_arr[sel] == "stuck") & (kind_arr[sel] == k)).sum())
        counts = {c: counts[c] for c in categories}
        lo, hi = wilson_interval(list(counts.values()), [n] * len(counts), confidence)
        groups.append({
            "point": i,
            "parameters": dict(zip(keys, values, strict=True)),
            "n": n,
            "counts": counts,
            "fractions": {c: {"fraction": counts[c] / n if n else None,
                              "low": _num(float(lo[j])), "high": _num(float(hi[j]))}
                          for j, c in enumerate(categories)},
        })
    return {"categories": categories, "confidence": confidence, "interval": "wilson",
            "groups": groups}


if __name__ == "__main__":
    write_json_schema()
