"""qhcore: the pure numpy/scipy core of qh-sandbox (Nie & Necsulescu's quasi-harmonic fields).

The main API is importable from ``qhcore`` itself; each name lives in the module of its
idea (``qhcore.scene``, ``qhcore.field``, ...), where the rest of that module's API is:

* scenes: :class:`Scene` (and its tables :class:`Obstacle`, :class:`Goal`, :class:`Robot`,
  :class:`Human`, :class:`FieldParams`), :func:`parse_scene` (a scene built in code),
  :func:`load_scene`, :func:`resolve_scene` (a file or a shipped scene by name),
  :func:`save_scene`, :func:`list_static_scenes`, :class:`SceneError`;
* key paths (``obstacles[0].q``): :class:`KeyPath`, :func:`scene_value`,
  :func:`with_value`, :class:`KeyPathError`;
* the field: :func:`compile_field`, :class:`CompiledField`, :func:`velocity`,
  :func:`potential`, :func:`speed`, :func:`jacobian`, :func:`sample_grid`;
* critical points: :func:`find_critical_points`, :class:`CriticalPoint`,
  :func:`classify`, :data:`KINDS`;
* traces (critical points followed as a key varies): :func:`trace_critical_points`,
  :class:`Trace`, :func:`trace_to_json`;
* the robot's view (the field it follows, with its sensor range): :class:`SensedField`,
  :class:`SensedCriticalPoint`;
* simulation: :func:`build_world`, :class:`World`, :func:`simulate` (one robot),
  :func:`simulate_many` (every robot of many starts), :func:`basin_map`, :func:`summary`,
  :class:`RunResult`, :class:`BatchResult`, the outcome names :data:`OUTCOMES`
  (:data:`Outcome`);
* studies: :func:`resolve_study`, :func:`load_study`, :func:`parse_study`,
  :func:`plan_study`, :func:`run_study`, :class:`Study`, :class:`StudyResult`.

Names are loaded on first use, so ``import qhcore`` stays cheap.

>>> import qhcore as qh
>>> scene = qh.parse_scene({"name": "two obstacles", "bounds": [[-1, -1], [1, 1.5]],
...     "goal": {"position": [0, 1], "model": "harmonic"},
...     "obstacles": [{"position": [-0.1, 0]}, {"position": [0.1, 0]}]})
>>> [(cp.kind, round(float(cp.position[1]), 9))
...  for cp in qh.find_critical_points(qh.compile_field(scene), scene.bounds)]
[('saddle', -0.004987562)]
"""
# qhcore is the pure numpy/scipy core: it must never import the viser front end or the app.

from __future__ import annotations

import importlib
from importlib import metadata as _metadata
from typing import TYPE_CHECKING, Any

try:
    __version__: str = _metadata.version("qh-sandbox")
    """The installed distribution's version (``qh-sandbox --version`` prints it)."""
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

_EXPORTS: dict[str, str] = {
    # scenes
    "FieldParams": "qhcore.scene", "Goal": "qhcore.scene", "Human": "qhcore.scene",
    "Obstacle": "qhcore.scene", "Robot": "qhcore.scene", "Scene": "qhcore.scene",
    "SceneError": "qhcore.scene", "list_static_scenes": "qhcore.scene",
    "load_scene": "qhcore.scene", "parse_scene": "qhcore.scene",
    "resolve_scene": "qhcore.scene", "save_scene": "qhcore.scene",
    # key paths
    "KeyPath": "qhcore.keys", "KeyPathError": "qhcore.keys", "scene_value": "qhcore.keys",
    "with_value": "qhcore.keys",
    # the field
    "CompiledField": "qhcore.field", "compile_field": "qhcore.field",
    "jacobian": "qhcore.field", "potential": "qhcore.field", "sample_grid": "qhcore.field",
    "speed": "qhcore.field", "velocity": "qhcore.field",
    # critical points and traces
    "KINDS": "qhcore.critical", "CriticalPoint": "qhcore.critical",
    "classify": "qhcore.critical", "find_critical_points": "qhcore.critical",
    "Trace": "qhcore.continuation", "trace_critical_points": "qhcore.continuation",
    "trace_to_json": "qhcore.continuation",
    # the robot's view
    "SensedCriticalPoint": "qhcore.sensed", "SensedField": "qhcore.sensed",
    # simulation
    "World": "qhcore.world", "build_world": "qhcore.world",
    "BatchResult": "qhcore.sim", "RunResult": "qhcore.sim", "basin_map": "qhcore.sim",
    "simulate": "qhcore.sim", "simulate_many": "qhcore.sim", "summary": "qhcore.sim",
    "OUTCOMES": "qhcore.outcomes", "Outcome": "qhcore.outcomes",
    # studies
    "Study": "qhcore.study", "StudyResult": "qhcore.study", "load_study": "qhcore.study",
    "parse_study": "qhcore.study", "plan_study": "qhcore.study",
    "resolve_study": "qhcore.study", "run_study": "qhcore.study",
}
"""Each name of the main API, and the module that defines it."""

__all__ = [
    "KINDS",
    "OUTCOMES",
    "BatchResult",
    "CompiledField",
    "CriticalPoint",
    "FieldParams",
    "Goal",
    "Human",
    "KeyPath",
    "KeyPathError",
    "Obstacle",
    "Outcome",
    "Robot",
    "RunResult",
    "Scene",
    "SceneError",
    "SensedCriticalPoint",
    "SensedField",
    "Study",
    "StudyResult",
    "Trace",
    "World",
    "basin_map",
    "build_world",
    "classify",
    "compile_field",
    "find_critical_points",
    "jacobian",
    "list_static_scenes",
    "load_scene",
    "load_study",
    "parse_scene",
    "parse_study",
    "plan_study",
    "potential",
    "resolve_scene",
    "resolve_study",
    "run_study",
    "sample_grid",
    "save_scene",
    "scene_value",
    "simulate",
    "simulate_many",
    "speed",
    "summary",
    "trace_critical_points",
    "trace_to_json",
    "velocity",
    "with_value",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'qhcore' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # (loaded once)
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


if TYPE_CHECKING:  # what type checkers and editors see (the names are loaded lazily)
    from qhcore.continuation import Trace, trace_critical_points, trace_to_json
    from qhcore.critical import KINDS, CriticalPoint, classify, find_critical_points
    from qhcore.field import (
        CompiledField,
        compile_field,
        jacobian,
        potential,
        sample_grid,
        speed,
        velocity,
    )
    from qhcore.keys import KeyPath, KeyPathError, scene_value, with_value
    from qhcore.outcomes import OUTCOMES, Outcome
    from qhcore.scene import (
        FieldParams,
        Goal,
        Human,
        Obstacle,
        Robot,
        Scene,
        SceneError,
        list_static_scenes,
        load_scene,
        parse_scene,
        resolve_scene,
        save_scene,
    )
    from qhcore.sensed import SensedCriticalPoint, SensedField
    from qhcore.sim import BatchResult, RunResult, basin_map, simulate, simulate_many, summary
    from qhcore.study import (
        Study,
        StudyResult,
        load_study,
        parse_study,
        plan_study,
        resolve_study,
        run_study,
    )
    from qhcore.world import World, build_world
