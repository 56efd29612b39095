"""A study expanded into a :class:`Plan` of independent :class:`Task` s: every scene
(the base scene, or a family's scenes drawn from the seed), every parameter point, every
start, grouped into tasks of about ``task_seconds`` of work.

Seeds: everything random is drawn from ``numpy.random.SeedSequence([seed, stream, ...ids])``
with the ids of what is drawn (the scene, the start), never from the order of execution
(:func:`noise_seed` is the runs' sensor noise): the same study gives the same table
whatever the chunking and the number of workers.

>>> from qhcore.study.model import parse_study
>>> p = plan_study(parse_study({"name": "t", "scene": "fig4_holonomic_trapped_kt0",
...                             "parameters": {"field.k_t": [0.0, 0.5]}}))
>>> p.keys, p.points, p.n_runs
(('field.k_t',), ((0.0,), (0.5,)), 2)
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from qhcore import sim
from qhcore._models import Vec2
from qhcore.field import surface_distance
from qhcore.scene import Scene, SceneError, parse_scene, resolve_scene, scene_to_dict
from qhcore.study.model import (
    GridStarts,
    PointStarts,
    SceneStart,
    Study,
    StudyError,
    parameter_key,
)
from qhcore.types import FloatArray, IntArray

__all__ = ["PLAN_FORMAT", "Plan", "Task", "Unit", "apply_parameter", "family_scene",
           "make_starts", "noise_seed", "plan_study", "study_hash"]

PLAN_FORMAT = 1
"""Bumped when the expansion of a study into tasks or the table's columns change: part
files written under another format are not mixed with new ones (see the study hash)."""

# Streams of SeedSequence([seed, stream, ...]): one per kind of random draw.
_STREAM_FAMILY, _STREAM_STARTS, _STREAM_RUN = 1, 2, 3

# Cost model of a vectorised sim.step (measured on the default scene: about 105 us a
# step for a few robots plus 0.3 us per robot). Only used to group units into tasks of
# about ``task_seconds`` of work each; it is part of the plan, so it must stay a constant.
_STEP_S = 110e-6
_ROBOT_STEP_S = 0.3e-6
_PLACE_TRIES = 2000
"""Random draws per obstacle before a family scene is drawn again from scratch."""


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

    Starts inside a body at any parameter point are skipped (every point of a scene runs the
    same starts).

    Parameters
    ----------
    study
        The study (:func:`qhcore.study.model.parse_study`, ``load_study``, ``resolve_study``).
    source
        What error messages name the study.
    base_dir
        The study file's folder: scene references resolve against it first, then as shipped
        scene names or paths.

    Returns
    -------
    Plan
        Every scene, parameter point, start and task; :func:`qhcore.study.run.run_study` runs
        it here, ``qh-sandbox sweep`` on Dask.

    Raises
    ------
    StudyError
        One line naming the study's key (or the scene file's own error).
    """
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


def noise_seed(seed: int, scene_id: int) -> int:
    """The sensor-noise seed (63-bit) of every run of scene ``scene_id``, from the study
    seed and the scene only. The simulation keys each robot's noise stream by (this seed,
    the robot's id) and the study gives each robot its start's id, so a run senses the same
    noise whichever chunk or worker runs it, and every parameter point of a scene sees the
    same noise from the same start (common random numbers: differences between points are
    the parameters', not the draws')."""
    return int(_derive(seed, _STREAM_RUN, scene_id).generate_state(1, np.uint64)[0]
               & np.uint64(2**63 - 1))
