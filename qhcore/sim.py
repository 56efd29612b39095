"""Fixed-step simulation of the robot (and the human): outcomes, metrics and basin maps.

API (pure functions over frozen values; nothing is mutated, no module state)::

    world = build_world(scene, k_t=None)        # World (qhcore.world): once per scene/slider change
    world = world.with_(k_t=0.5)                # or build_world(edited_scene): cheap
    state = initial_state(world)                # SimState for the scene's robot (M = 1)
    state = initial_state(world, starts=(M, 2)) # many robots at once (basin maps)
    state = step(world, state, dt)              # one fixed step of dt s -> new SimState
    state = place_human(world, state, (x, y))   # the human dragged (walks on from there)
    state = place_robot(state, (x, y), index=0) # the robot dragged (outcome cleared)
    u     = robot_command(world, state)         # (M, 2) command each robot sees now
    res   = simulate(world, duration, dt, progress=None)  # RunResult: one robot's run
    many  = simulate_many(world, starts, duration, dt)     # BatchResult: every robot's outcome
    bm    = basin_map(world, resolution, duration, dt, progress=None)  # BasinResult (batched)
    summary(world, state)                       # the contract's JSON dict for robot 0
    kinds = stuck_kinds(world, state)           # saddle / trap / short_of_goal per robot

``SimState`` fields are arrays over robots: ``pose (M, 4)`` = (x, y, theta, phi) (the car's
front-wheel centre, eq. 6), ``velocity (M, 2)``, ``speed (M,)``, ``gear (M,)``, ``inputs
(M, 2)`` = (w_r, w), ``status (M,)`` (the live classification, ``STATUS_NAMES``),
``outcome (M,)`` / ``outcome_time (M,)`` (the first non-running status, latched), and the
human metrics. Keep stepping after an outcome: the physics goes on (a robot stuck at a
saddle leaves it when k_t is raised); only a collided robot stays where it crashed.

Outcomes (the names: :mod:`qhcore.outcomes`; the contract: ``docs/design.md``):
``reached_goal`` = inside the goal radius and slower than 1 % of max_speed (human runs: the
human has arrived, the robot is within follow_distance of it and slow); ``stuck`` = slower
than 1 % of max_speed for 2 s while not at the goal (in human runs, waiting within
follow_distance of the human or of its last seen position is not being stuck);
``collision`` = the footprint (holonomic: a circle of ``robot.radius``; car: its body and
wheels as rectangles, :func:`qhcore.robots.car_footprint`) overlaps an obstacle (circle or
square: exact signed distances) or the human's body (the human's ``radius`` round its
centre); a start inside an obstacle is a collision at t = 0. The distances to the human
that a run reports (and the follow band) are from the robot's body (:func:`body_distance`).
``timeout`` (set by :func:`simulate` / :func:`simulate_many` at the end).
:func:`simulate` stops at reached_goal or collision but runs on after stuck (latched with
its time), so the final position is where the robot is caught; :func:`simulate_many`
records each robot at the first check after its outcome (every ``check_every`` steps).

Human runs: before the human is first seen the robot patrols a circle round
``World.search_point``; once lost it drives to the last seen position (see
:mod:`qhcore.human`). The goal term of the scene is not used (the human is the goal).

Per step (explicit, deterministic): sense -> command -> move robots -> walk human -> check.
The command is the field at the robot's point with each obstacle weighted by its sensor
weight (:func:`qhcore.robots.sensor_weight`), plus in human runs the human's terms
(:mod:`qhcore.human`) instead of the goal, capped at max_speed. The holonomic robot moves
with it (Euler; with ``max_accel`` its velocity changes by at most ``max_accel dt`` a
step); the car turns it into (w_r, w) with :func:`qhcore.robots.car_controller`. A car in
reverse takes the obstacle terms at its rear bumper (:func:`leading_point`; see
:mod:`qhcore.robots`).

Sensor noise (``robot.sensor_noise`` > 0): each step every robot senses each obstacle and
the human at its true position plus a Gaussian offset (:func:`qhcore.robots.sensor_noise`,
keyed by ``(World.seed, SimState.robot_id)``, counter ``SimState.step_index``). The offsets
move the obstacles' terms and sensor weights and the human's terms (and its last seen
position); detection (the range) and every collision and distance use true positions.
Robot i's noise is the same whichever robots run with it and however a basin map is
chunked; with ``sensor_noise = 0`` nothing is drawn and runs are as before.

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
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qhcore import human as hm
from qhcore import robots as rb
from qhcore.critical import KINDS
from qhcore.field import velocity
from qhcore.outcomes import (
    COLLISION,
    OUTCOMES,
    REACHED_GOAL,
    RUNNING,
    STATUS_NAMES,
    STUCK,
    STUCK_KINDS,
    TIMEOUT,
    Outcome,
    StuckKind,
)
from qhcore.sensed import SensedField
from qhcore.types import FloatArray
from qhcore.world import World, build_world, sensed_obstacle_terms, sensed_velocity

__all__ = [
    "COLLISION",
    "OUTCOME_NAMES",
    "REACHED_GOAL",
    "RUNNING",
    "STATUS_NAMES",
    "STUCK",
    "STUCK_KIND_NAMES",
    "TIMEOUT",
    "BasinResult",
    "BatchResult",
    "RunResult",
    "SimState",
    "StuckKinds",
    "World",
    "basin_map",
    "body_distance",
    "build_world",
    "clearance",
    "footprint_distance",
    "initial_state",
    "leading_point",
    "place_human",
    "place_robot",
    "robot_command",
    "select",
    "sensed_velocity",
    "simulate",
    "simulate_many",
    "step",
    "stuck_kinds",
    "summary",
]

OUTCOME_NAMES = OUTCOMES
"""Every outcome (:data:`qhcore.outcomes.OUTCOMES`; :data:`STATUS_NAMES` is "running" and
these, by their codes :data:`RUNNING` ... :data:`TIMEOUT`)."""
STOP_SPEED_FRACTION = 0.01
"""'Stopped' means slower than this fraction of max_speed."""
STUCK_TIME = 2.0
"""Seconds of being stopped away from the goal that make a robot 'stuck'."""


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
    robot_id: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    """(M,) each robot's id (its index in :func:`initial_state`): keys its sensor noise,
    so a robot's run does not depend on the others stepped with it."""
    step_index: int = 0
    """Steps taken since the start: the sensor noise's counter."""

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
                  heading_rad: float | None = None,
                  robot_ids: ArrayLike | None = None) -> SimState:
    """Robots at rest at ``starts (M, 2)`` (default: the scene's robot), heading
    ``heading_rad`` (default the scene's), steering straight; the human at its start.
    ``robot_ids`` (M,) key each robot's sensor-noise stream (default 0..M-1): give a
    robot the same id and it senses the same noise whichever batch it runs in."""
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
        robot_id=(np.arange(m, dtype=np.int64) if robot_ids is None
                  else np.asarray(robot_ids, dtype=np.int64).reshape(m)),
    )
    # A start that already overlaps an obstacle is a collision at t = 0.
    gap = _clearance(world, pose)
    hit = gap < 0
    return replace(state, min_clearance=gap, status=np.where(hit, COLLISION, 0).astype(np.int8),
                   outcome=np.where(hit, COLLISION, 0).astype(np.int8),
                   outcome_time=np.where(hit, 0.0, np.nan))


def footprint_distance(world: World, pose: FloatArray,
                       rects: rb.Rects | None = None) -> FloatArray:
    """(M, K, N) exact signed distance from each part of each robot's footprint to each
    obstacle body, units (negative: overlap). Car: body and wheels
    (:func:`qhcore.robots.car_footprint`); holonomic: a circle of ``robot_radius``."""
    f = world.field
    if world.car is not None:
        if rects is None:
            rects = rb.car_footprint(pose, world.car)
        return rb.footprint_distance(rects, f.centres, f.radii, f.square)
    d = rb.surface_distance(f.centres, f.radii, f.square, pose[:, None, :2])
    return d - world.robot_radius


def clearance(world: World, pose: ArrayLike, rects: rb.Rects | None = None) -> FloatArray:
    """(M,) smallest gap between each robot's footprint and any obstacle, units (negative:
    they overlap, a collision; +inf with no obstacle). ``rects``: the car's footprint at
    ``pose`` if already computed."""
    pose = np.asarray(pose, dtype=np.float64).reshape(-1, 4)
    if world.field.n_obstacles == 0:
        return np.full(pose.shape[0], np.inf)
    return footprint_distance(world, pose, rects).min(axis=(1, 2))


_clearance = clearance


def body_distance(world: World, pose: ArrayLike, point: ArrayLike,
                  rects: rb.Rects | None = None) -> FloatArray:
    """(M,) distance from each robot's body to ``point`` (2,) or (M, 2), units (negative
    inside it): the car's nearest rectangle (body or wheel), the holonomic robot's circle."""
    pose = np.asarray(pose, dtype=np.float64).reshape(-1, 4)
    pt = np.broadcast_to(np.asarray(point, dtype=np.float64), (pose.shape[0], 2))
    if world.car is not None:
        if rects is None:
            rects = rb.car_footprint(pose, world.car)
        dx = pt[:, None, 0] - rects.centre[..., 0]  # (M, K)
        dy = pt[:, None, 1] - rects.centre[..., 1]
        ux, uy = rects.axis[..., 0], rects.axis[..., 1]
        a = np.abs(dx * ux + dy * uy) - rects.half[:, 0]
        b = np.abs(dy * ux - dx * uy) - rects.half[:, 1]
        sdf = np.hypot(np.maximum(a, 0.0), np.maximum(b, 0.0)) + np.minimum(
            np.maximum(a, b), 0.0)
        return sdf.min(axis=1)
    return np.hypot(pose[:, 0] - pt[:, 0], pose[:, 1] - pt[:, 1]) - world.robot_radius


def leading_point(world: World, pose: FloatArray, gear: FloatArray) -> FloatArray:
    """(M, 2) where the obstacle terms of each robot's command are evaluated: the
    reference point, except for a car in reverse (gear < 0): its rear bumper (centre of the
    body's rear edge), so the end that leads keeps the field's safety margin."""
    p = pose[:, :2]
    if world.car is None or not (gear < 0).any():
        return p
    back = world.car.rear_bumper
    rear = p - back * np.stack((np.cos(pose[:, 2]), np.sin(pose[:, 2])), axis=-1)
    return np.where((gear < 0)[:, None], rear, p)


def _noise(world: World, state: SimState) -> FloatArray | None:
    """(M, N + 1, 2) this step's sensing offsets (obstacles, then the human), or None."""
    if world.sensor_noise <= 0:
        return None
    return rb.sensor_noise(world.seed, state.robot_id, state.step_index,
                           world.field.n_obstacles + 1, world.sensor_noise)


def _human_terms(world: World, state: SimState, sensed: FloatArray | None = None
                 ) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """Human role / last-seen / search command (M, 2), which robots detect it now, and
    where each robot senses it (M, 2): the true position plus ``sensed`` noise (M, 2)."""
    assert world.human is not None and state.human is not None
    p = state.position
    h = state.human.position
    dist = np.hypot(p[:, 0] - h[0], p[:, 1] - h[1])
    detected = dist <= world.sensor_range
    h_seen = np.broadcast_to(h, p.shape) if sensed is None else h + sensed
    follow = hm.human_command(world.human, p, h_seen, state.human.velocity)
    goto = hm.goto_command(world.human, p, state.last_seen)
    search = hm.search_command(p, world.search_point, world.search_radius, world.max_speed)
    lost = np.where(state.seen[:, None], goto, search)
    return np.where(detected[:, None], follow, lost), detected, h_seen


@dataclass(frozen=True, eq=False)
class _Command:
    u: FloatArray
    """(M, 2) the command each robot follows, capped at max_speed."""
    gear_u: FloatArray
    """(M, 2) the command at the reference point (the car's gear is chosen from it)."""
    gear: FloatArray
    """(M,) the gear for this step."""
    detected: NDArray[np.bool_]
    h_seen: FloatArray | None


def _command(world: World, state: SimState) -> _Command:
    """This step's command. The obstacle and goal terms at the reference point (with this
    step's sensor noise) give the gear; a car in reverse then follows the command with its
    obstacle terms taken at its rear bumper (:func:`leading_point`), the rest unchanged."""
    p = state.position
    noise = _noise(world, state)
    obstacle_noise = None if noise is None else noise[:, :-1]
    if noise is None:
        u = sensed_velocity(world, p)  # the plain field (what qhcore.sensed evaluates)
    elif world.field.n_obstacles:
        u = sensed_obstacle_terms(world, p, obstacle_noise) + velocity(world.goal_field, p)
    else:
        u = velocity(world.field, p).astype(np.float64, copy=False)
    detected, h_seen = state.detected, None
    hterm = None
    if world.human is not None and state.human is not None:
        hterm, detected, h_seen = _human_terms(world, state,
                                               None if noise is None else noise[:, -1])
        u = u + hterm
    u = rb.cap_speed(u, world.max_speed)
    gear_u = u
    gear = state.gear
    if world.car is not None:
        gear = rb.car_gear(state.pose, state.gear, u)
        back = np.flatnonzero(gear < 0)
        if back.size and world.field.n_obstacles:
            pose = state.pose[back]
            lead = leading_point(world, pose, gear[back])
            ub = sensed_obstacle_terms(world, lead, None if obstacle_noise is None
                                 else obstacle_noise[back])
            ub = ub + velocity(world.goal_field, pose[:, :2])
            if hterm is not None:
                ub = ub + hterm[back]
            u = u.copy()
            u[back] = rb.cap_speed(ub, world.max_speed)
    return _Command(u=u, gear_u=gear_u, gear=gear, detected=detected, h_seen=h_seen)


def robot_command(world: World, state: SimState) -> FloatArray:
    """(M, 2) command each robot follows now (sensed obstacles + goal or human), capped at
    max_speed, units/s."""
    return _command(world, state).u


def step(world: World, state: SimState, dt: float) -> SimState:
    """The state ``dt`` s later (one explicit fixed step); see the module docstring."""
    p = state.position
    cmd = _command(world, state)
    detected, h_seen = cmd.detected, cmd.h_seen
    crashed = state.outcome == COLLISION
    u = np.where(crashed[:, None], 0.0, cmd.u)

    if world.car is not None:
        w_r, w, gear = rb.car_controller(state.pose, state.gear, u, world.car, dt,
                                         speed=state.inputs[:, 0] * world.car.wheel_radius,
                                         gear_command=cmd.gear_u)
        w_r = np.where(crashed, 0.0, w_r)
        w = np.where(crashed, 0.0, w)
        pose = rb.car_advance(state.pose, w_r, w, world.car, dt)
        inputs = np.stack((w_r, w), axis=-1)
    else:
        gear = state.gear
        if world.max_accel is not None:
            # |dv/dt| <= max_accel: the change of velocity is capped at max_accel dt.
            u = state.velocity + rb.cap_speed(u - state.velocity, world.max_accel * dt)
            u = np.where(crashed[:, None], 0.0, u)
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
    rects = None if world.car is None else rb.car_footprint(pose, world.car)
    if world.human is not None and human is not None:
        hp = world.human
        assert h_seen is not None
        first_seen = np.where(detected & ~seen, state.t, first_seen)
        seen = seen | detected
        last_seen = np.where(detected[:, None], h_seen, last_seen)
        human = hm.walk(hp, human, dt)
        # Distances to the human are from the robot's body (the car's rectangles).
        dist = body_distance(world, pose, human.position, rects)
        dmin = np.where(seen, np.minimum(dmin, dist), dmin)
        dmax = np.where(seen, np.maximum(dmax, dist), dmax)
        in_band = (dist >= hp.safety_distance) & (dist <= hp.follow_distance)
        band_time = band_time + np.where(seen & in_band, dt, 0.0)
        hit_human = dist < hp.radius
        h_hits = h_hits + (hit_human & ~crashed)
        at_goal = (detected & (dist <= hp.follow_distance)) & human.finished(hp)
    elif world.goal is not None and world.goal_radius is not None:
        g = world.goal
        at_goal = np.hypot(pose[:, 0] - g[0], pose[:, 1] - g[1]) < world.goal_radius
    else:
        at_goal = np.zeros(state.n, bool)

    gap_ob = clearance(world, pose, rects)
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
        band_time=band_time, human_collisions=h_hits, robot_id=state.robot_id,
        step_index=state.step_index + 1,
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
                 "human_collisions", "robot_id"):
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
             *, stop_when_done: bool = True,
             progress: Callable[[float], None] | None = None) -> RunResult:
    """Run one robot (and the human) for ``duration`` s in steps of ``dt`` s.

    Parameters
    ----------
    world
        The world (:func:`build_world`).
    duration, dt
        Simulated time and the fixed step, s.
    state
        Where to start (default: the scene's robot at rest, :func:`initial_state`); it
        must hold one robot (:func:`simulate_many` runs many).
    stop_when_done
        Stop early at "reached_goal" or "collision". A "stuck" outcome is latched with its
        time but the run goes on to the end, so the final position is where the robot is
        caught. An open run ends as "timeout".
    progress
        Called with the fraction done every :data:`PROGRESS_STEPS` steps.

    Returns
    -------
    RunResult
        The final state and the trajectory, kept in arrays allocated once (64 bytes a
        step: 10^7 steps once took 4 GB as lists).

    Raises
    ------
    ValueError
        For a state of more than one robot (only the first would be followed).

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> w = build_world(resolve_scene("fig4_holonomic_trapped_kt0"))
    >>> r = simulate(w, 20.0, 0.02)
    >>> summary(w, r.final)["outcome"], round(float(r.pose[-1, 1]), 2)  # the saddle
    ('stuck', -0.64)
    """
    st = initial_state(world) if state is None else state
    if st.n != 1:
        raise ValueError(f"simulate runs one robot, the state has {st.n}: use "
                         "simulate_many for many")
    n_steps = max(1, round(duration / dt))
    ts = np.empty(n_steps + 1)
    poses = np.empty((n_steps + 1, 4))
    speeds = np.empty(n_steps + 1)
    hpos = None if st.human is None else np.empty((n_steps + 1, 2))
    k = 0
    while True:
        ts[k], poses[k], speeds[k] = st.t, st.pose[0], st.speed[0]
        if hpos is not None and st.human is not None:
            hpos[k] = st.human.position
        if k == n_steps or (stop_when_done and st.outcome[0] in (REACHED_GOAL, COLLISION)):
            break
        st = step(world, st, dt)
        k += 1
        if progress is not None and k % PROGRESS_STEPS == 0:
            progress(k / n_steps)
    n = k + 1
    return RunResult(final=_finish(st), t=ts[:n].copy(), pose=poses[:n].copy(),
                     speed=speeds[:n].copy(), human=None if hpos is None else hpos[:n].copy())


PROGRESS_STEPS = 1000
""":func:`simulate` reports its progress this many steps apart."""
BASIN_BATCH_TERMS = 2_000_000
""":func:`basin_map` steps at most this many robot-obstacle pairs at once (robots per
batch = this / (obstacles + 1)): each temporary array of a step is then at most 32 MB,
whatever the resolution (a 1000 x 1000 map of 200 obstacles once asked for 3 GB each)."""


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
              chunk: int = 50, batch: int | None = None) -> BasinResult:
    """The outcome of a robot started at every node of a grid over the bounds.

    Robots run in batches of at most ``batch`` through :func:`simulate_many`, each robot
    keyed by its index, so the map is the same whatever the batches.

    Parameters
    ----------
    world
        The world (:func:`build_world`); every robot heads as the scene's.
    resolution
        Starts per side.
    duration, dt
        Simulated time and the fixed step, s.
    progress
        Called with the fraction done after each chunk.
    chunk
        Steps between drop-outs of finished robots.
    batch
        Robots stepped at once (default: :data:`BASIN_BATCH_TERMS` / (obstacles + 1)).

    Returns
    -------
    BasinResult
        ``outcome`` and ``time`` (resolution, resolution), indexed [iy, ix].

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> bm = basin_map(build_world(resolve_scene("fig4_holonomic_trapped_kt0")), 3, 20.0, 0.05)
    >>> sum(bm.counts().values())
    9
    """
    (x0, y0), (x1, y1) = world.bounds
    xs = np.linspace(x0, x1, resolution)
    ys = np.linspace(y0, y1, resolution)
    gx, gy = np.meshgrid(xs, ys)
    starts = np.stack((gx.ravel(), gy.ravel()), axis=-1)
    n = len(starts)
    if batch is None:
        batch = max(1, BASIN_BATCH_TERMS // (world.field.n_obstacles + 1))
    n_batches = -(-n // max(1, batch))
    size = -(-n // n_batches)  # batches of equal size
    outcome = np.empty(n, np.int8)
    otime = np.empty(n)
    for b in range(n_batches):
        ids = np.arange(b * size, min(n, (b + 1) * size))

        def batch_progress(fraction: float, b: int = b) -> None:
            if progress is not None:
                progress((b + fraction) / n_batches)

        part = simulate_many(world, starts[ids], duration, dt, robot_ids=ids, check_every=chunk,
                             progress=batch_progress)
        outcome[ids] = part.outcome
        otime[ids] = part.time
        if progress is not None:
            progress((b + 1) / n_batches)
    return BasinResult(xs=xs, ys=ys, outcome=outcome.reshape(resolution, resolution),
                       time=otime.reshape(resolution, resolution))


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Every robot's run of :func:`simulate_many`; arrays over the M robots, in the order
    of their starts."""

    starts: FloatArray
    """(M, 2) start positions, units."""
    outcome: NDArray[np.int8]
    """(M,) each robot's outcome code (:data:`STATUS_NAMES`; never ``RUNNING``)."""
    time: FloatArray
    """(M,) when it happened, s (the end of the run for a timeout)."""
    final_position: FloatArray
    """(M, 2) where each robot was when its outcome was recorded (at most ``check_every``
    steps after it happened: a stuck robot is still caught there) or at the end, units."""
    min_clearance: FloatArray
    """(M,) smallest footprint-to-obstacle gap, units (inf with no obstacle)."""
    stuck: StuckKinds | None
    """Why each stuck robot is stuck (:func:`stuck_kinds`, where it was recorded), with
    ``stuck_kinds=True``; else None."""
    robot_steps: int
    """Robot-steps stepped (finished robots drop out)."""
    trajectory: FloatArray | None = None
    """(S + 1, M, 2) every robot's position at every step from the start (nan after it was
    recorded finished), with ``trajectories=True``; else None."""

    @property
    def n(self) -> int:
        return int(self.outcome.shape[0])

    def names(self) -> list[Outcome]:
        """Each robot's outcome by name (:data:`qhcore.outcomes.OUTCOMES`)."""
        return [OUTCOMES[c - 1] for c in self.outcome.tolist()]

    def counts(self) -> dict[Outcome, int]:
        """How many robots had each outcome (every outcome, zeros included)."""
        return {name: int((self.outcome == code).sum())
                for code, name in enumerate(OUTCOMES, start=1)}


def simulate_many(world: World, starts: ArrayLike, duration: float, dt: float, *,
                  robot_ids: ArrayLike | None = None, heading_rad: float | None = None,
                  check_every: int = 25, stuck_kinds: bool = False,
                  trajectories: bool = False,
                  progress: Callable[[float], None] | None = None) -> BatchResult:
    """Run a robot from each of ``starts`` (all at once, vectorised) and return every
    robot's outcome.

    Parameters
    ----------
    world
        The world (:func:`build_world`); the human, if any, is shared by all robots.
    starts
        (M, 2) start positions, units. A start inside an obstacle is a collision at t = 0.
    duration, dt
        Simulated time and the fixed step, s.
    robot_ids
        (M,) each robot's id, which keys its sensor noise (default 0..M-1): a robot with
        the same id runs the same whatever the others (see :func:`initial_state`).
    heading_rad
        The robots' start heading (default the scene's).
    check_every
        Steps between the checks that record and drop finished robots: a robot's outcome
        and time are those latched by :func:`step` (to the step); its final position is
        where it was at the check after.
    stuck_kinds
        Classify every stuck robot where it was recorded (:func:`stuck_kinds`).
    trajectories
        Keep every robot's position at every step (memory: 16 x (S + 1) x M bytes).
    progress
        Called with the fraction of the steps done after each check.

    Returns
    -------
    BatchResult
        Every robot's outcome, time, final position and clearance (robots still running
        at the end are "timeout").

    Examples
    --------
    >>> from qhcore.scene import resolve_scene
    >>> w = build_world(resolve_scene("fig4_holonomic_trapped_kt0"))
    >>> res = simulate_many(w, [[0.0, -1.5], [0.4, -1.5], [0.1, 0.0]], 30.0, 0.02)
    >>> res.names()  # on the axis: the saddle; off it: round; in an obstacle
    ['stuck', 'reached_goal', 'collision']
    """
    p = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
    state = initial_state(world, p, heading_rad=heading_rad, robot_ids=robot_ids)
    m = state.n
    outcome = state.outcome.copy()
    otime = state.outcome_time.copy()
    clear = state.min_clearance.copy()
    final = state.position.copy()
    code = np.zeros(m, np.int8)
    equilibrium = np.full((m, 2), np.nan)
    goal_miss = np.full(m, np.nan)
    n_steps = max(1, round(duration / dt))
    traj = None
    if trajectories:
        traj = np.full((n_steps + 1, m, 2), np.nan)
        traj[0] = state.position
    active = np.flatnonzero(outcome == RUNNING)
    state = select(state, active)
    done, robot_steps = 0, 0
    while done < n_steps and active.size:
        k = min(check_every, n_steps - done)
        for i in range(k):
            state = step(world, state, dt)
            if traj is not None:
                traj[done + i + 1, active] = state.position
        robot_steps += k * active.size
        done += k
        fin = state.outcome != RUNNING
        if fin.any():
            idx = active[fin]
            outcome[idx] = state.outcome[fin]
            otime[idx] = state.outcome_time[fin]
            clear[idx] = state.min_clearance[fin]
            final[idx] = state.position[fin]
            stuck = np.flatnonzero(fin & (state.outcome == STUCK))
            if stuck_kinds and stuck.size:
                kinds = _stuck_kinds(world, select(state, stuck))
                code[active[stuck]] = kinds.code
                equilibrium[active[stuck]] = kinds.equilibrium
                goal_miss[active[stuck]] = kinds.goal_miss
            keep = np.flatnonzero(~fin)
            active = active[keep]
            state = select(state, keep)
        if progress is not None:
            progress(done / n_steps)
    outcome[active] = TIMEOUT
    otime[active] = state.t
    clear[active] = state.min_clearance
    final[active] = state.position
    return BatchResult(
        starts=p.copy(), outcome=outcome, time=otime, final_position=final,
        min_clearance=clear, robot_steps=robot_steps, trajectory=traj,
        stuck=StuckKinds(code=code, equilibrium=equilibrium, goal_miss=goal_miss)
        if stuck_kinds else None)


STUCK_KIND_NAMES: tuple[StuckKind | None, ...] = (None, *STUCK_KINDS)
"""Names of :attr:`StuckKinds.code` (0: not stuck, or no equilibrium found)."""
NOT_STUCK, STUCK_SADDLE, STUCK_TRAP, STUCK_SHORT = 0, 1, 2, 3


@dataclass(frozen=True, eq=False)
class StuckKinds:
    """Why each stuck robot is stuck (:func:`stuck_kinds`); arrays over robots (M,)."""

    code: NDArray[np.int8]
    """Index into :data:`STUCK_KIND_NAMES`."""
    equilibrium: FloatArray
    """(M, 2) the zero of the robot's field where it is caught, units (nan if none)."""
    goal_miss: FloatArray
    """(M,) that zero's distance from the goal, units (nan if none, or in human runs)."""

    def names(self) -> list[StuckKind | None]:
        return [STUCK_KIND_NAMES[c] for c in self.code.tolist()]


def stuck_kinds(world: World, state: SimState) -> StuckKinds:
    """What caught each robot whose outcome is "stuck", for M robots at once.

    From where each one stands, Newton on the robot's own field
    (:class:`qhcore.sensed.SensedField`, the human where it is now) finds the equilibrium
    it has crept up to (all robots in one vectorised pass); its Jacobian gives the kind:

    * ``"saddle"``: a saddle (det J < 0), the paper's unstable equilibrium;
    * ``"short_of_goal"``: a stable node (or focus) that is the goal's own node, moved
      beyond the goal radius by the obstacles in range. The goal's node is told from a
      trap by continuation (:meth:`qhcore.sensed.SensedField.goal_node`): it is the zero
      reached by following the goal-only field's node as the obstacle terms are scaled
      from 0 to 1. Not in human runs (the goal is the human: a robot at the human's own
      node is following, not stuck);
    * ``"trap"``: any other stable node or focus (one the sensor range or the obstacles
      make);
    * code 0 (None) for robots that are not stuck, or stuck where no equilibrium is found
      (e.g. chattering at a hard cut-off: its zero lies in the thin band, and is found
      only when the robot sits on it).
    """
    m = state.n
    code = np.zeros(m, np.int8)
    eq = np.full((m, 2), np.nan)
    miss = np.full(m, np.nan)
    idx = np.flatnonzero(state.outcome == STUCK)
    if idx.size == 0:
        return StuckKinds(code=code, equilibrium=eq, goal_miss=miss)
    sf = SensedField.from_world(world, state.human)
    pts, conv, kind = sf.equilibria_near(state.position[idx])
    saddle = conv & (kind == KINDS.index("saddle"))
    stable = conv & np.isin(kind, (KINDS.index("stable node"), KINDS.index("stable focus")))
    sub = np.zeros(idx.size, np.int8)
    sub[saddle] = STUCK_SADDLE
    sub[stable] = STUCK_TRAP
    if stable.any():
        node = sf.goal_node()
        if node is not None:
            own = stable & (np.hypot(pts[:, 0] - node[0], pts[:, 1] - node[1])
                            <= 1e-6 * sf.extent)
            sub[own] = NOT_STUCK if world.human is not None else STUCK_SHORT
    code[idx] = sub
    found = sub != NOT_STUCK
    eq[idx[found]] = pts[found]
    if world.goal is not None and world.human is None:
        miss[idx[found]] = np.hypot(pts[found, 0] - world.goal[0], pts[found, 1] - world.goal[1])
    return StuckKinds(code=code, equilibrium=eq, goal_miss=miss)


_stuck_kinds = stuck_kinds  # (simulate_many's flag of that name shadows it)


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summary(world: World, state: SimState, index: int = 0) -> dict[str, Any]:
    """The ``simulate --json`` document (``docs/design.md``, "Public contract") for one robot.

    Parameters
    ----------
    world
        The world it ran in.
    state
        The final state (:attr:`RunResult.final`).
    index
        Which robot of the state.

    Returns
    -------
    dict
        ``outcome`` (:data:`qhcore.outcomes.OUTCOMES`), ``time``, ``final_position``,
        ``final_speed``, ``min_clearance``, ``collisions``, ``human`` (metrics or None), and
        extra keys (``stuck_kind``, ``goal_miss``, ``model``, ``k_t``, ...).
    """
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
        "stuck_kind": None,
        "goal_miss": None,
        "final_heading_deg": math.degrees(float(state.pose[index, 2])),
        "sensor_range": _num(world.sensor_range),
        "sensor_fade": world.sensor_fade,
        "r_min": world.r_min,
    }
    if code == STUCK:
        kinds = stuck_kinds(world, select(state, np.array([index])))
        out["stuck_kind"] = kinds.names()[0]
        out["goal_miss"] = _num(float(kinds.goal_miss[0]))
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
