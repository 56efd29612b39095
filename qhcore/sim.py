"""Fixed-step simulation of the robot (and the human): outcomes, metrics and basin maps.

API (pure functions over frozen values; nothing is mutated, no module state)::

    world = build_world(scene, k_t=None)        # World: compiled once per scene/slider change
    world = world.with_(k_t=0.5)                # or build_world(edited_scene): cheap
    state = initial_state(world)                # SimState for the scene's robot (M = 1)
    state = initial_state(world, starts=(M, 2)) # many robots at once (basin maps)
    state = step(world, state, dt)              # one fixed step of dt s -> new SimState
    state = place_human(world, state, (x, y))   # the human dragged (walks on from there)
    state = place_robot(state, (x, y), index=0) # the robot dragged (outcome cleared)
    u     = robot_command(world, state)         # (M, 2) command each robot sees now
    res   = simulate(world, duration, dt)       # RunResult: final state, per-step trajectory
    bm    = basin_map(world, resolution, duration, dt, progress=None)  # BasinResult
    summary(world, state)                       # the contract's JSON dict for robot 0

``SimState`` fields are arrays over robots: ``pose (M, 4)`` = (x, y, theta, phi) (the car's
front-wheel centre, eq. 6), ``velocity (M, 2)``, ``speed (M,)``, ``gear (M,)``, ``inputs
(M, 2)`` = (w_r, w), ``status (M,)`` (the live classification, ``STATUS_NAMES``),
``outcome (M,)`` / ``outcome_time (M,)`` (the first non-running status, latched), and the
human metrics. Keep stepping after an outcome: the physics goes on (a robot stuck at a
saddle leaves it when k_t is raised); only a collided robot stays where it crashed.

Outcomes (DESIGN.md contract): ``reached_goal`` = inside the goal radius and slower than
1 % of max_speed (human runs: the human has arrived, the robot is within follow_distance of
it and slow); ``stuck`` = slower than 1 % of max_speed for 2 s while not at the goal (in
human runs, waiting within follow_distance of the human or of its last seen position is not
being stuck); ``collision`` = the footprint (holonomic: a circle of ``robot.radius``; car:
circles of radius d/2 from front to rear axle) touches an obstacle (circle or square) or the
human's body; a start inside an obstacle is a collision at t = 0; ``timeout`` (set by
:func:`simulate` / :func:`basin_map` at the end). :func:`simulate` stops at reached_goal
or collision but runs on after stuck (latched with its time), so the final position is
where the robot is caught.

Human runs: before the human is first seen the robot patrols a circle round
``World.search_point``; once lost it drives to the last seen position (see
:mod:`qhcore.human`). The goal term of the scene is not used (the human is the goal).

Per step (explicit, deterministic): sense -> command -> move robots -> walk human -> check.
The command is the field at the robot's point with each obstacle weighted by its sensor
weight (:func:`qhcore.robots.sensor_weight`), plus in human runs the human's terms
(:mod:`qhcore.human`) instead of the goal, capped at max_speed. The holonomic robot moves
with it (Euler); the car turns it into (w_r, w) with :func:`qhcore.robots.car_controller`.

>>> from qhcore.scene import resolve_scene
>>> w = build_world(resolve_scene("fig4_holonomic_go_round"))
>>> res = simulate(w, duration=40.0, dt=0.01)
>>> summary(w, res.final)["outcome"]
'reached_goal'
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore import human as hm
from qhcore import robots as rb
from qhcore.field import CompiledField, compile_field, velocity
from qhcore.scene import Scene

__all__ = [
    "COLLISION",
    "OUTCOME_NAMES",
    "REACHED_GOAL",
    "RUNNING",
    "STATUS_NAMES",
    "STUCK",
    "TIMEOUT",
    "BasinResult",
    "RunResult",
    "SimState",
    "World",
    "basin_map",
    "build_world",
    "initial_state",
    "place_human",
    "place_robot",
    "robot_command",
    "select",
    "sensed_velocity",
    "simulate",
    "step",
    "summary",
]

RUNNING, REACHED_GOAL, STUCK, COLLISION, TIMEOUT = 0, 1, 2, 3, 4
STATUS_NAMES = ("running", "reached_goal", "stuck", "collision", "timeout")
OUTCOME_NAMES = STATUS_NAMES[1:]
STOP_SPEED_FRACTION = 0.01
"""'Stopped' means slower than this fraction of max_speed."""
STUCK_TIME = 2.0
"""Seconds of being stopped away from the goal that make a robot 'stuck'."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class World:
    """Everything constant during a step: the field, the robot's and the human's models.

    Rebuild (``build_world``) or copy (``with_``) it when a slider or a drag changes the
    scene; a :class:`SimState` stays valid across such changes.
    """

    field: CompiledField
    """Obstacles and (for goal runs) the goal; in human runs the goal term is left out."""
    bounds: tuple[tuple[float, float], tuple[float, float]]
    model: Literal["holonomic", "car"] = "holonomic"
    max_speed: float = 1.0
    """units/s."""
    sensor_range: float = math.inf
    """units (inf: sees everything)."""
    sensor_fade: float = 0.0
    """Fade width inside the range, units (0: hard cut-off)."""
    robot_radius: float = 0.0
    """Holonomic footprint radius, units."""
    heading_rad: float = math.pi / 2
    start: tuple[float, float] = (0.0, 0.0)
    car: rb.CarParams | None = None
    human: hm.HumanParams | None = None
    human_start: tuple[float, float] | None = None
    goal_radius: float | None = None
    search_point: tuple[float, float] = (0.0, 0.0)
    """Centre of the patrol circle before the human is first seen, units."""
    search_radius: float = 1.0
    """Radius of that circle, units."""

    def with_(self, **changes: Any) -> World:
        """A copy with some attributes changed; ``k_t=`` changes the field's vortex gain."""
        k_t = changes.pop("k_t", None)
        out = replace(self, **changes)
        if k_t is not None:
            out = replace(out, field=out.field.with_(k_t=float(k_t)))
        return out

    @cached_property
    def goal_field(self) -> CompiledField:
        """The field without its obstacles (goal and uniform flow only)."""
        return self.field.with_(centres=np.zeros((0, 2)), q=np.zeros(0),
                                circulation=np.zeros(0), radii=np.zeros(0),
                                square=np.zeros(0, bool))

    @property
    def goal(self) -> tuple[float, float] | None:
        return self.field.goal

    @property
    def r_min(self) -> float | None:
        """Eq. 7 for a car, units; None for a holonomic robot."""
        return None if self.car is None else self.car.r_min


def build_world(scene: Scene, *, k_t: float | None = None) -> World:
    """The :class:`World` of a scene with a robot; ``k_t`` overrides ``scene.field.k_t``."""
    robot = scene.robot
    if robot is None:
        raise ValueError("robot: the scene has no [robot] to simulate")
    fld = compile_field(scene, k_t=k_t, include_human=False)
    human = None if scene.human is None else hm.HumanParams.from_human(scene.human)
    if human is not None:
        fld = fld.with_(goal=None)
    rng = math.inf if robot.sensor_range is None else robot.sensor_range
    fade = (rb.DEFAULT_FADE_FRACTION * rng if robot.sensor_fade is None else robot.sensor_fade)
    fade = 0.0 if not math.isfinite(fade) else min(fade, rng)
    (x0, y0), (x1, y1) = scene.bounds
    search = robot.search_point or (0.5 * (x0 + x1), 0.5 * (y0 + y1))
    return World(
        field=fld, bounds=scene.bounds, model=robot.model, max_speed=robot.max_speed,
        sensor_range=rng, sensor_fade=fade, robot_radius=robot.radius,
        heading_rad=robot.heading_rad, start=robot.position,
        car=rb.CarParams.from_robot(robot) if robot.model == "car" else None,
        human=human, human_start=None if scene.human is None else scene.human.position,
        goal_radius=None if scene.goal is None or human is not None else scene.goal.radius,
        search_point=(float(search[0]), float(search[1])),
        search_radius=(1.5 * rb.full_lock_radius(robot.wheelbase or 1.0, robot.max_steer_rad)
                       if robot.model == "car" else 0.5 * rng if math.isfinite(rng)
                       else 0.1 * scene.extent),
    )


@dataclass(frozen=True, eq=False)
class SimState:
    """The state of M robots (and the one human) at time ``t`` s. Arrays are never mutated."""

    t: float
    pose: FloatArray
    """(M, 4) x, y (units), theta, phi (rad)."""
    velocity: FloatArray
    """(M, 2) velocity of the reference point over the last step, units/s."""
    gear: FloatArray
    """(M,) +1 forward, -1 reverse (car)."""
    inputs: FloatArray
    """(M, 2) car inputs (w_r rad/s, w rad/s) of the last step; zeros for holonomic."""
    status: NDArray[np.int8]
    """(M,) live classification (STATUS_NAMES)."""
    slow_time: FloatArray
    """(M,) s spent stopped away from the goal."""
    outcome: NDArray[np.int8]
    """(M,) first non-running status (0 while none)."""
    outcome_time: FloatArray
    """(M,) when it happened, s (nan while none)."""
    min_clearance: FloatArray
    """(M,) smallest footprint-to-obstacle gap so far, units."""
    human: hm.HumanState | None = None
    seen: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))
    """(M,) the human has been detected at least once."""
    detected: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))
    """(M,) the human is inside the sensor range now."""
    last_seen: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    """(M, 2) where the human was last detected, units."""
    first_seen_time: FloatArray = field(default_factory=lambda: np.zeros(0))
    """(M,) s, nan before."""
    distance_min: FloatArray = field(default_factory=lambda: np.zeros(0))
    """(M,) min distance to the human since first detection, units (inf before)."""
    distance_max: FloatArray = field(default_factory=lambda: np.zeros(0))
    band_time: FloatArray = field(default_factory=lambda: np.zeros(0))
    """(M,) s with safety_distance <= distance <= follow_distance."""
    human_collisions: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def n(self) -> int:
        return int(self.pose.shape[0])

    @property
    def position(self) -> FloatArray:
        """(M, 2) reference points, units."""
        return self.pose[:, :2]

    @property
    def speed(self) -> FloatArray:
        """(M,) units/s."""
        return np.hypot(self.velocity[:, 0], self.velocity[:, 1])


def initial_state(world: World, starts: ArrayLike | None = None,
                  heading_rad: float | None = None) -> SimState:
    """Robots at rest at ``starts (M, 2)`` (default: the scene's robot), heading
    ``heading_rad`` (default the scene's), steering straight; the human at its start."""
    p = np.asarray(world.start if starts is None else starts, dtype=np.float64).reshape(-1, 2)
    m = p.shape[0]
    pose = np.zeros((m, 4))
    pose[:, :2] = p
    pose[:, 2] = world.heading_rad if heading_rad is None else heading_rad
    human = None
    if world.human is not None and world.human_start is not None:
        human = hm.human_start(world.human, world.human_start)
    state = SimState(
        t=0.0, pose=pose, velocity=np.zeros((m, 2)), gear=np.ones(m), inputs=np.zeros((m, 2)),
        status=np.zeros(m, np.int8), slow_time=np.zeros(m), outcome=np.zeros(m, np.int8),
        outcome_time=np.full(m, np.nan), min_clearance=np.full(m, np.inf), human=human,
        seen=np.zeros(m, bool), detected=np.zeros(m, bool), last_seen=np.zeros((m, 2)),
        first_seen_time=np.full(m, np.nan), distance_min=np.full(m, np.inf),
        distance_max=np.zeros(m), band_time=np.zeros(m),
        human_collisions=np.zeros(m, np.int64),
    )
    # A start that already overlaps an obstacle is a collision at t = 0.
    gap = _clearance(world, pose)
    hit = gap < 0
    return replace(state, min_clearance=gap, status=np.where(hit, COLLISION, 0).astype(np.int8),
                   outcome=np.where(hit, COLLISION, 0).astype(np.int8),
                   outcome_time=np.where(hit, 0.0, np.nan))


def _footprint(world: World, pose: FloatArray) -> tuple[FloatArray, float]:
    """Footprint circle centres (M, K, 2) and their radius, units."""
    if world.car is not None:
        return rb.car_footprint(pose, world.car), world.car.footprint_radius
    return pose[:, None, :2], world.robot_radius


def _clearance(world: World, pose: FloatArray,
               footprint: tuple[FloatArray, float] | None = None) -> FloatArray:
    """(M,) smallest gap between the footprint and any obstacle surface, units."""
    if world.field.n_obstacles == 0:
        return np.full(pose.shape[0], np.inf)
    centres, radius = _footprint(world, pose) if footprint is None else footprint
    f = world.field
    d = rb.surface_distance(f.centres, f.radii, f.square, centres)  # (M, K, N)
    return d.min(axis=(1, 2)) - radius


def sensed_velocity(world: World, p: ArrayLike) -> FloatArray:
    """The obstacle + goal command (..., 2) the robot sees at points p (..., 2): each
    obstacle's terms weighted by the sensor weight of its surface distance (no human, no
    speed cap). Its zeros are where a goal-seeking robot can stop. Equals
    ``field.velocity(world.field, p, obstacle_weight=w)``."""
    pts = np.asarray(p, dtype=np.float64)
    f = world.field
    if f.n_obstacles == 0:
        return velocity(f, pts).astype(np.float64, copy=False)
    d = rb.surface_distance(f.centres, f.radii, f.square, pts)
    return velocity(f, pts, obstacle_weight=rb.sensor_weight(d, world.sensor_range,
                                                             world.sensor_fade)
                    ).astype(np.float64, copy=False)


def _human_terms(world: World, state: SimState) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Human role / last-seen / search command (M, 2) and which robots detect it now."""
    assert world.human is not None and state.human is not None
    p = state.position
    h = state.human.position
    dist = np.hypot(p[:, 0] - h[0], p[:, 1] - h[1])
    detected = dist <= world.sensor_range
    follow = hm.human_command(world.human, p, h, state.human.velocity)
    goto = hm.goto_command(world.human, p, state.last_seen)
    search = hm.search_command(p, world.search_point, world.search_radius, world.max_speed)
    lost = np.where(state.seen[:, None], goto, search)
    return np.where(detected[:, None], follow, lost), detected


def robot_command(world: World, state: SimState) -> FloatArray:
    """(M, 2) command each robot sees now (sensed obstacles + goal or human), capped at
    max_speed, units/s."""
    u = sensed_velocity(world, state.position)
    if world.human is not None and state.human is not None:
        u = u + _human_terms(world, state)[0]
    return rb.cap_speed(u, world.max_speed)


def step(world: World, state: SimState, dt: float) -> SimState:
    """The state ``dt`` s later (one explicit fixed step); see the module docstring."""
    p = state.position
    u = sensed_velocity(world, p)
    detected = state.detected
    if world.human is not None and state.human is not None:
        hterm, detected = _human_terms(world, state)
        u = u + hterm
    u = rb.cap_speed(u, world.max_speed)
    crashed = state.outcome == COLLISION
    u = np.where(crashed[:, None], 0.0, u)

    if world.car is not None:
        w_r, w, gear = rb.car_controller(state.pose, state.gear, u, world.car, dt)
        w_r = np.where(crashed, 0.0, w_r)
        w = np.where(crashed, 0.0, w)
        pose = rb.car_advance(state.pose, w_r, w, world.car, dt)
        inputs = np.stack((w_r, w), axis=-1)
    else:
        gear = state.gear
        pose = state.pose.copy()
        pose[:, :2] = p + u * dt
        moving = np.hypot(u[:, 0], u[:, 1]) > 1e-12
        pose[:, 2] = np.where(moving, np.arctan2(u[:, 1], u[:, 0]), state.pose[:, 2])
        inputs = state.inputs
    vel = (pose[:, :2] - p) / dt
    t = state.t + dt

    human = state.human
    seen, last_seen = state.seen, state.last_seen
    first_seen, dmin, dmax = state.first_seen_time, state.distance_min, state.distance_max
    band_time, h_hits = state.band_time, state.human_collisions
    hit_human = np.zeros(state.n, bool)
    footprint = _footprint(world, pose)
    if world.human is not None and human is not None:
        hp = world.human
        h_now = human.position
        first_seen = np.where(detected & ~seen, state.t, first_seen)
        seen = seen | detected
        last_seen = np.where(detected[:, None], h_now, last_seen)
        human = hm.walk(hp, human, dt)
        dist = np.hypot(pose[:, 0] - human.position[0], pose[:, 1] - human.position[1])
        dmin = np.where(seen, np.minimum(dmin, dist), dmin)
        dmax = np.where(seen, np.maximum(dmax, dist), dmax)
        in_band = (dist >= hp.safety_distance) & (dist <= hp.follow_distance)
        band_time = band_time + np.where(seen & in_band, dt, 0.0)
        centres, radius = footprint
        gap = np.hypot(centres[..., 0] - human.position[0],
                       centres[..., 1] - human.position[1]).min(axis=1)
        hit_human = gap < radius + hp.radius
        h_hits = h_hits + (hit_human & ~crashed)
        at_goal = (detected & (dist <= hp.follow_distance)) & human.finished(hp)
    elif world.goal is not None and world.goal_radius is not None:
        g = world.goal
        at_goal = np.hypot(pose[:, 0] - g[0], pose[:, 1] - g[1]) < world.goal_radius
    else:
        at_goal = np.zeros(state.n, bool)

    gap_ob = _clearance(world, pose, footprint)
    min_clear = np.minimum(state.min_clearance, gap_ob)
    collided = crashed | (gap_ob < 0) | hit_human
    speed = np.hypot(vel[:, 0], vel[:, 1])
    slow = speed < STOP_SPEED_FRACTION * world.max_speed
    waiting = np.zeros(state.n, bool)
    if world.human is not None and human is not None:
        # Walking with (or waiting for) a standing human is not being stuck.
        waiting = (detected & (dist <= world.human.follow_distance)) | (
            ~detected & seen & (np.hypot(pose[:, 0] - last_seen[:, 0],
                                         pose[:, 1] - last_seen[:, 1])
                                <= world.human.follow_distance))
    slow_time = np.where(slow & ~at_goal & ~waiting, state.slow_time + dt, 0.0)
    status = np.where(collided, COLLISION, np.where(
        at_goal & slow, REACHED_GOAL, np.where(slow_time >= STUCK_TIME - 1e-9, STUCK, RUNNING)
    )).astype(np.int8)
    new = (state.outcome == RUNNING) & (status != RUNNING)
    return SimState(
        t=t, pose=pose, velocity=vel, gear=gear, inputs=inputs, status=status,
        slow_time=slow_time, outcome=np.where(new, status, state.outcome).astype(np.int8),
        outcome_time=np.where(new, t, state.outcome_time), min_clearance=min_clear,
        human=human, seen=seen, detected=detected, last_seen=last_seen,
        first_seen_time=first_seen, distance_min=dmin, distance_max=dmax,
        band_time=band_time, human_collisions=h_hits,
    )


def place_human(world: World, state: SimState, position: ArrayLike) -> SimState:
    """The state with the human moved to ``position`` (2,) (it walks on from there)."""
    if world.human is None or state.human is None:
        raise ValueError("human: the scene has no human")
    return replace(state, human=hm.place_human(world.human, state.human, position))


def place_robot(state: SimState, position: ArrayLike, index: int = 0) -> SimState:
    """The state with robot ``index`` moved to ``position`` (2,), at rest, outcome cleared."""
    pose = state.pose.copy()
    pose[index, :2] = np.asarray(position, dtype=np.float64).reshape(2)
    vel = state.velocity.copy()
    vel[index] = 0.0
    outcome = state.outcome.copy()
    outcome[index] = RUNNING
    status = state.status.copy()
    status[index] = RUNNING
    otime = state.outcome_time.copy()
    otime[index] = np.nan
    slow = state.slow_time.copy()
    slow[index] = 0.0
    return replace(state, pose=pose, velocity=vel, outcome=outcome, status=status,
                   outcome_time=otime, slow_time=slow)


def select(state: SimState, index: NDArray[np.intp]) -> SimState:
    """The sub-state of robots ``index`` (the human is shared)."""
    out: dict[str, Any] = {}
    for name in ("pose", "velocity", "gear", "inputs", "status", "slow_time", "outcome",
                 "outcome_time", "min_clearance", "seen", "detected", "last_seen",
                 "first_seen_time", "distance_min", "distance_max", "band_time",
                 "human_collisions"):
        out[name] = getattr(state, name)[index]
    return replace(state, **out)


@dataclass(frozen=True, eq=False)
class RunResult:
    """A run of :func:`simulate`: the final state and the per-step trajectory of robot 0."""

    final: SimState
    t: FloatArray
    """(S,) times, s, from 0 (the start) to the end."""
    pose: FloatArray
    """(S, 4) robot 0's pose."""
    speed: FloatArray
    """(S,) robot 0's speed, units/s."""
    human: FloatArray | None
    """(S, 2) the human's position, or None."""


def simulate(world: World, duration: float, dt: float, state: SimState | None = None,
             *, stop_when_done: bool = True) -> RunResult:
    """Run robot 0 (and the human) for ``duration`` s in steps of ``dt`` s.

    The run stops early at "reached_goal" or "collision" (unless ``stop_when_done`` is
    False). A "stuck" outcome is latched with its time but the run goes on to the end, so
    the final position is where the robot is caught (it only creeps closer to the
    equilibrium). An open run ends as "timeout"."""
    state = initial_state(world) if state is None else state
    n_steps = max(1, round(duration / dt))
    ts, poses, speeds, hpos = [state.t], [state.pose[0]], [float(state.speed[0])], []
    if state.human is not None:
        hpos.append(state.human.position)
    for _ in range(n_steps):
        if stop_when_done and state.outcome[0] in (REACHED_GOAL, COLLISION):
            break
        state = step(world, state, dt)
        ts.append(state.t)
        poses.append(state.pose[0])
        speeds.append(float(state.speed[0]))
        if state.human is not None:
            hpos.append(state.human.position)
    state = _finish(state)
    return RunResult(final=state, t=np.array(ts), pose=np.array(poses), speed=np.array(speeds),
                     human=np.array(hpos) if hpos else None)


def _finish(state: SimState) -> SimState:
    open_ = state.outcome == RUNNING
    return replace(state, outcome=np.where(open_, TIMEOUT, state.outcome).astype(np.int8),
                   outcome_time=np.where(open_, state.t, state.outcome_time))


@dataclass(frozen=True, eq=False)
class BasinResult:
    """Outcome map over a grid of starts; arrays (ny, nx) indexed [iy, ix]."""

    xs: FloatArray
    ys: FloatArray
    outcome: NDArray[np.int8]
    """STATUS_NAMES codes (1 reached_goal, 2 stuck, 3 collision, 4 timeout)."""
    time: FloatArray
    """When the outcome happened, s."""

    def counts(self) -> dict[str, int]:
        return {name: int((self.outcome == code).sum())
                for code, name in enumerate(STATUS_NAMES) if code}


def basin_map(world: World, resolution: int, duration: float, dt: float,
              progress: Callable[[float], None] | None = None,
              chunk: int = 50) -> BasinResult:
    """Start a robot at every node of a ``resolution x resolution`` grid over the bounds
    (heading as in the scene), run them all at once, and record each one's outcome and
    time. Finished robots are dropped every ``chunk`` steps; ``progress(fraction)`` is
    called after each chunk."""
    (x0, y0), (x1, y1) = world.bounds
    xs = np.linspace(x0, x1, resolution)
    ys = np.linspace(y0, y1, resolution)
    gx, gy = np.meshgrid(xs, ys)
    starts = np.stack((gx.ravel(), gy.ravel()), axis=-1)
    state = initial_state(world, starts)
    outcome = state.outcome.copy()
    otime = state.outcome_time.copy()
    active = np.flatnonzero(outcome == RUNNING)
    state = select(state, active)
    n_steps = max(1, round(duration / dt))
    done = 0
    while done < n_steps and active.size:
        for _ in range(min(chunk, n_steps - done)):
            state = step(world, state, dt)
        done += min(chunk, n_steps - done)
        fin = state.outcome != RUNNING
        outcome[active[fin]] = state.outcome[fin]
        otime[active[fin]] = state.outcome_time[fin]
        keep = np.flatnonzero(~fin)
        active = active[keep]
        state = select(state, keep)
        if progress is not None:
            progress(done / n_steps)
    outcome[active] = TIMEOUT
    otime[active] = state.t
    return BasinResult(xs=xs, ys=ys, outcome=outcome.reshape(resolution, resolution),
                       time=otime.reshape(resolution, resolution))


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summary(world: World, state: SimState, index: int = 0) -> dict[str, Any]:
    """The ``simulate --json`` document (DESIGN.md contract) for robot ``index``."""
    code = int(state.outcome[index])
    out: dict[str, Any] = {
        "outcome": STATUS_NAMES[code] if code else "timeout",
        "time": float(state.outcome_time[index]) if code else float(state.t),
        "final_position": [float(v) for v in state.pose[index, :2]],
        "final_speed": float(state.speed[index]),
        "min_clearance": _num(float(state.min_clearance[index])),
        "collisions": int(code == COLLISION),
        "human": None,
        "model": world.model,
        "k_t": float(world.field.k_t),
        "final_heading_deg": math.degrees(float(state.pose[index, 2])),
        "sensor_range": _num(world.sensor_range),
        "sensor_fade": world.sensor_fade,
        "r_min": world.r_min,
    }
    if world.model == "car":
        out["final_steer_deg"] = math.degrees(float(state.pose[index, 3]))
    if world.human is not None and state.human is not None:
        seen = bool(state.seen[index])
        first = float(state.first_seen_time[index])
        tracked = state.t - first if seen else 0.0
        hpos = state.human.position
        out["human"] = {
            "first_detection_time": first if seen else None,
            "min_distance": _num(float(state.distance_min[index])) if seen else None,
            "max_distance": float(state.distance_max[index]) if seen else None,
            "time_in_band": float(state.band_time[index]),
            "band_fraction": float(state.band_time[index] / tracked) if tracked > 0 else None,
            "collisions": int(state.human_collisions[index]),
            "final_distance": float(np.hypot(*(state.pose[index, :2] - hpos))),
            "final_human_position": [float(v) for v in hpos],
            "human_arrived": state.human.finished(world.human),
            "follow_distance": world.human.follow_distance,
            "safety_distance": world.human.safety_distance,
        }
    return out
