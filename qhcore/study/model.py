"""The study file: the frozen model of a study, its JSON Schema, and loading one.

A study names its scenes (one, or a random :class:`Family`), the scene keys it varies
(``[parameters]``: :func:`parameter_key`), the robots' starts and the run's timing; see
:mod:`qhcore.study` for the file's keys. :func:`parse_study` and :func:`load_study` refuse
a bad file in one line naming the key (:class:`StudyError`); the scenes it refers to are
resolved by :func:`qhcore.study.plan.plan_study`.

>>> parse_study({"name": "t", "scene": "x", "parameters": {"obstacles.0.q": [0.1]}}
...             ).parameters
{'obstacles[0].q': [0.1]}
"""

from __future__ import annotations

import json
import re
import tomllib
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BeforeValidator,
    Field,
    ValidationError,
    WithJsonSchema,
    model_validator,
)

from qhcore._models import Finite, Frozen, NonNegative, Positive, Vec2, finite, one_line
from qhcore.keys import KeyPath, KeyPathError
from qhcore.scene import SceneError, shipped_dir

__all__ = ["Box", "Family", "GridStarts", "PointStarts", "RandomStarts", "SceneStart",
           "Starts", "Study", "StudyError", "list_shipped_studies", "load_study",
           "parameter_key", "parse_study", "resolve_study", "study_json_schema",
           "write_json_schema"]


class StudyError(SceneError):
    """A study that cannot be run; ``str(err)`` is one line: ``source: key: problem``."""


StudyError.__module__ = "qhcore.study"  # (where it is imported from; tracebacks say so)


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
    """A study from a decoded TOML/JSON document (or a dict built in code), validated.

    Parameters
    ----------
    data
        The document (the keys: :mod:`qhcore.study`).
    source
        What error messages name the document.

    Returns
    -------
    Study
        Its scene references are not resolved yet: :func:`qhcore.study.plan.plan_study`
        does that.

    Raises
    ------
    StudyError
        One line naming the source and the key.
    """
    if not isinstance(data, dict):
        raise StudyError(f"{source}: <study>: expected a table of keys, got {type(data).__name__}")
    try:
        return Study.model_validate(data)
    except ValidationError as err:
        raise StudyError(one_line(err, source, _STUDY_KEYS, whole="<study>",
                                  named=frozenset({"parameters"}))) from None


def load_study(path: str | Path | Traversable, shown_as: str | None = None) -> Study:
    """Load a ``.toml`` or ``.json`` study file.

    Parameters
    ----------
    path
        A path, or a shipped one from :func:`list_shipped_studies`.
    shown_as
        What errors name the file (default: the path).

    Returns
    -------
    Study

    Raises
    ------
    StudyError
        One line: a missing or unreadable file, invalid TOML or JSON, or a bad study.
    """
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
    """A study by file path, or a shipped study by its file stem.

    Parameters
    ----------
    name_or_path
        A study file, or a shipped study's name (``fig4_kt_sweep``).

    Returns
    -------
    tuple of (Study, Path or None)
        The study and the folder its relative scene references are read from (None for a
        shipped study: its scenes are shipped ones, by name).

    Examples
    --------
    >>> study, folder = resolve_study("fig4_kt_sweep")
    >>> study.scene, list(study.parameters), folder
    ('fig4_holonomic_trapped_kt0', ['field.k_t'], None)
    """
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
