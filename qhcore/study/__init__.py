"""Parameter studies: the study file, scene families, parameter grids, runs and Wilson intervals.

A study asks: over many scenes and many robot starts, what fraction of runs reach the goal,
get stuck, collide or time out, as scene parameters vary? This package is the pure part
(numpy, scipy, pydantic), one module per step:

* :mod:`qhcore.study.model`: the frozen study model and its JSON Schema;
* :mod:`qhcore.study.plan`: the expansion of a study into a :class:`Plan` of independent
  :class:`Task` s;
* :mod:`qhcore.study.run`: the function that runs one task (:func:`run_task`: many robots
  stepped at once, finished ones dropped);
* :mod:`qhcore.study.stats`: the summary with 95 % Wilson score intervals.

Every public name is importable from ``qhcore.study`` itself. ``app/cli/sweep.py``
executes the plan (in-process or on Dask) and writes the table, the summary and the plot;
:func:`run_study` runs a small one here, in this process.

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

from qhcore.scene import SceneError
from qhcore.study.model import (
    Family,
    GridStarts,
    PointStarts,
    RandomStarts,
    SceneStart,
    Study,
    StudyError,
    list_shipped_studies,
    load_study,
    parameter_key,
    parse_study,
    resolve_study,
    study_json_schema,
    write_json_schema,
)
from qhcore.study.plan import (
    PLAN_FORMAT,
    Plan,
    Task,
    Unit,
    apply_parameter,
    family_scene,
    make_starts,
    noise_seed,
    plan_study,
    study_hash,
)
from qhcore.study.run import COLUMNS, StudyResult, TaskResult, run_study, run_task, stuck_kinds
from qhcore.study.stats import CATEGORIES, STUCK_KINDS, summarize, wilson_interval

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
    "SceneError",
    "SceneStart",
    "Study",
    "StudyError",
    "StudyResult",
    "Task",
    "TaskResult",
    "Unit",
    "apply_parameter",
    "family_scene",
    "list_shipped_studies",
    "load_study",
    "make_starts",
    "noise_seed",
    "parameter_key",
    "parse_study",
    "plan_study",
    "resolve_study",
    "run_study",
    "run_task",
    "stuck_kinds",
    "study_hash",
    "study_json_schema",
    "summarize",
    "wilson_interval",
    "write_json_schema",
]
