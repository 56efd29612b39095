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
from dataclasses import dataclass
from typing import Any

import numpy as np

from qhcore import sim
from qhcore.outcomes import StuckKind
from qhcore.study.plan import Task, Unit, noise_seed
from qhcore.types import FloatArray

__all__ = ["COLUMNS", "TaskResult", "run_task", "stuck_kinds"]

_CHECK_EVERY = 25
"""Steps between drop-outs of finished robots in :func:`run_task`."""


COLUMNS = ("scene", "point", "start", "seed", "x", "y", "outcome", "stuck_kind", "goal_miss",
           "time", "min_clearance", "final_x", "final_y")
"""Columns of the table besides the parameters (which follow ``point``, named by path)."""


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
