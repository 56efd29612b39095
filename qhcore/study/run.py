"""Running a study's tasks: many robots of a unit stepped at once, finished ones dropped,
one row per run (:data:`COLUMNS` and one column per parameter).

>>> from qhcore.study.model import parse_study
>>> from qhcore.study.plan import plan_study
>>> p = plan_study(parse_study({"name": "t", "scene": "fig4_holonomic_trapped_kt0",
...                             "duration": 20, "parameters": {"field.k_t": [0.0, 0.5]}}))
>>> [run_task(t).columns["outcome"] for t in p.tasks]
[['stuck', 'reached_goal']]
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from qhcore import sim
from qhcore.outcomes import StuckKind
from qhcore.study.plan import Plan, Task, Unit, noise_seed
from qhcore.study.stats import summarize
from qhcore.types import FloatArray

__all__ = ["COLUMNS", "StudyResult", "TaskResult", "run_study", "run_task", "stuck_kinds"]

_CHECK_EVERY = 25
"""Steps between drop-outs of finished robots in :func:`run_task`."""


COLUMNS = ("scene", "point", "start", "seed", "x", "y", "outcome", "stuck_kind", "goal_miss",
           "time", "min_clearance", "final_x", "final_y")
"""Columns of the table besides the parameters (which follow ``point``, named by path)."""


def stuck_kinds(world: sim.World, state: sim.SimState
                ) -> tuple[list[StuckKind | None], FloatArray]:
    """Why each robot of ``state`` (all stuck, at the moment they are dropped) is stuck:
    one of :data:`~qhcore.outcomes.STUCK_KINDS` (None when no equilibrium is found), and
    the goal miss of the short-of-goal ones (nan otherwise); :func:`qhcore.sim.stuck_kinds`."""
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
    res = sim.simulate_many(world, unit.starts, unit.duration, unit.dt,
                            robot_ids=unit.start_ids, check_every=_CHECK_EVERY, stuck_kinds=True)
    assert res.stuck is not None
    m = res.n
    outcome, otime, clear, final = res.outcome, res.time, res.min_clearance, res.final_position
    kinds = res.stuck.names()
    goal_miss = np.where(res.stuck.code == sim.STUCK_SHORT, res.stuck.goal_miss, np.nan)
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
    return cols, res.robot_steps


def run_task(task: Task) -> TaskResult:
    """Run every unit of a task (:func:`qhcore.sim.simulate_many`: robots of a unit stepped
    together, finished ones dropped every few steps). Pure: the same task gives the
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


@dataclass(frozen=True, eq=False)
class StudyResult:
    """A study run in this process (:func:`run_study`)."""

    plan: Plan
    columns: dict[str, list[Any]]
    """The table: name -> one value per run, sorted by (scene, point, start); the columns
    are ``scene``, ``point``, one per parameter (named by its key path), then
    :data:`COLUMNS` from ``start`` on."""
    summary: dict[str, Any]
    """Outcome fractions per parameter point (:func:`qhcore.study.stats.summarize`)."""

    @property
    def n_runs(self) -> int:
        return len(self.columns["outcome"])


def run_study(plan: Plan, progress: Callable[[int, int], None] | None = None) -> StudyResult:
    """Run every task of a plan here, one after the other, and summarise them.

    ``qh-sandbox sweep`` runs the same tasks on Dask (or ``--serial``), writes the table
    to Parquet or CSV and resumes from its parts; this is the library's small-study path.

    Parameters
    ----------
    plan
        The study expanded (:func:`qhcore.study.plan.plan_study`).
    progress
        Called with (tasks done, tasks) after each task.

    Returns
    -------
    StudyResult
        The table (one row per run) and the summary with Wilson intervals.

    Examples
    --------
    >>> from qhcore.study.model import parse_study
    >>> from qhcore.study.plan import plan_study
    >>> study = parse_study({"name": "t", "scene": "fig4_holonomic_trapped_kt0", "dt": 0.02,
    ...                      "duration": 20, "parameters": {"field.k_t": [0.0, 0.5]},
    ...                      "starts": {"kind": "points", "points": [[0, -1.5], [0.3, -1.5]]}})
    >>> res = run_study(plan_study(study))
    >>> [g["counts"]["reached_goal"] for g in res.summary["groups"]]
    [1, 2]
    """
    parts = []
    for i, task in enumerate(plan.tasks):
        parts.append(run_task(task).columns)
        if progress is not None:
            progress(i + 1, len(plan.tasks))
    names = list(parts[0]) if parts else ["scene", "point", *plan.keys, *COLUMNS[2:]]
    columns: dict[str, list[Any]] = {n: [v for part in parts for v in _as_list(part[n])]
                                     for n in names}
    if parts:
        order = np.lexsort((columns["start"], columns["point"], columns["scene"])).tolist()
        columns = {n: [col[i] for i in order] for n, col in columns.items()}
    summary = summarize(plan.keys, plan.points, columns["point"], columns["outcome"],
                        columns["stuck_kind"])
    return StudyResult(plan=plan, columns=columns, summary=summary)


def _as_list(values: Any) -> list[Any]:
    return values.tolist() if isinstance(values, np.ndarray) else list(values)

