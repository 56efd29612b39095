"""The sandbox's view of a running simulation: ``qhcore.sim`` stepped by the loop.

:class:`SimRunner` holds the current frozen :class:`qhcore.sim.SimState` and rebuilds the
:class:`qhcore.sim.World` whenever the scene changes (a slider or a drag), so the running
robot reacts from its current state. :meth:`SimRunner.advance` steps it as the loop's
clock and the user's requests say (Play, Step, Reset, the time scale). It also keeps the
trail and the plot history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.sandbox.state import SimControl
from qhcore import sim
from qhcore.scene import Scene

OUTCOME_TEXT = {
    "running": "running",
    "reached_goal": "reached the goal",
    "stuck": "stuck",
    "collision": "collision",
    "timeout": "timeout",
}
STUCK_TEXT = {
    "saddle": "stuck at a saddle of its field",
    "trap": "trapped: a stable point of the field it follows that is not the goal",
    "short_of_goal": "stopped short of the goal: the goal's stable point moved {miss:.3g} "
                     "away",
    None: "stuck (no equilibrium found where it stands)",
}
TRAIL_MAX = 4000
HISTORY_MAX = 3000
STEP_S = 0.5
"""Simulated seconds one press of Step advances (one fixed step was 3 mm: invisible)."""
MAX_WALL_S = 0.25
"""A pass advances at most this much wall time (after a stall, the robot does not jump)."""
MAX_STEPS = 400
"""Fixed steps one pass takes at most while playing."""


@dataclass(frozen=True)
class RobotPose:
    x: float
    y: float
    theta: float
    """Heading, radians counter-clockwise from +x."""
    phi: float = 0.0
    """Steering angle of the front wheels, radians (car only)."""
    speed: float = 0.0
    """Speed of the (front-wheel) reference point, units/s."""


@dataclass
class SimRunner:
    """Mutable holder of the frozen simulation state (used by the loop thread only)."""

    scene: Scene
    dt: float = 0.01
    """Fixed step, s (the scene's [simulation] dt when it has one)."""
    world: sim.World | None = field(init=False, default=None)
    state: sim.SimState | None = field(init=False, default=None)
    trail: list[tuple[float, float]] = field(default_factory=list)
    history: list[tuple[float, float, float, float]] = field(default_factory=list)
    """(t s, speed units/s, steering angle deg, distance to human units) per step."""
    shown: str | None = field(init=False, default=None)
    """The outcome the banner shows now: the robot's current status when it is not
    running (reached_goal, stuck, collision); cleared when a stuck robot moves on."""
    stuck_kind: str | None = field(init=False, default=None)
    """Why it is stuck (:data:`qhcore.sim.STUCK_KIND_NAMES`), while ``shown == "stuck"``."""
    goal_miss: float = field(init=False, default=math.nan)
    """The goal's stable point's distance from the goal, for "short_of_goal"."""
    events: int = field(init=False, default=0)
    """Bumped whenever :attr:`shown` becomes a new outcome (the loop pauses on it)."""
    resets: int = field(init=False, default=0)
    """Bumped when the user resets the run or a scene is loaded (the robot is rebuilt)."""
    _stepped_scene: Scene = field(init=False)
    """The scene the state was last stepped in (an edit changes it mid-run)."""

    def __post_init__(self) -> None:
        self.reset(self.scene)
        self._stepped_scene = self.scene

    def reset(self, scene: Scene) -> None:
        self.scene = scene
        if scene.simulation is not None:
            self.dt = min(scene.simulation.dt, 0.05)
        self.world = None if scene.robot is None else sim.build_world(scene)
        self.state = None if self.world is None else sim.initial_state(self.world)
        self.trail = [] if self.state is None else [self._xy()]
        self.history = []
        self.shown, self.stuck_kind, self.goal_miss = None, None, math.nan
        self._note_status()

    def _xy(self) -> tuple[float, float]:
        assert self.state is not None
        return float(self.state.pose[0, 0]), float(self.state.pose[0, 1])

    @property
    def time(self) -> float:
        return 0.0 if self.state is None else float(self.state.t)

    @property
    def pose(self) -> RobotPose:
        if self.state is None:
            return RobotPose(math.nan, math.nan, 0.0)
        p = self.state.pose[0]
        return RobotPose(float(p[0]), float(p[1]), float(p[2]), float(p[3]),
                    float(self.state.speed[0]))

    @property
    def human(self) -> tuple[float, float] | None:
        if self.state is None or self.state.human is None:
            return None
        h = self.state.human.position
        return float(h[0]), float(h[1])

    @property
    def outcome(self) -> str | None:
        """The first non-running status (latched, as ``simulate`` reports it), or None."""
        if self.state is None or int(self.state.outcome[0]) == sim.RUNNING:
            return None
        return sim.STATUS_NAMES[int(self.state.outcome[0])]

    @property
    def banner(self) -> str | None:
        """What happened, in words, or None while the robot is on its way."""
        if self.shown is None:
            return None
        if self.shown == "stuck":
            return STUCK_TEXT.get(self.stuck_kind, STUCK_TEXT[None]).format(miss=self.goal_miss)
        return OUTCOME_TEXT.get(self.shown, self.shown)

    def _note_status(self) -> None:
        """Follow the live status: a new outcome is shown (and counted as an event); a
        stuck robot that moves on clears it."""
        if self.state is None:
            return
        status = sim.STATUS_NAMES[int(self.state.status[0])]
        if status == "running":
            if self.shown in ("stuck", "reached_goal"):
                self.shown, self.stuck_kind = None, None
            return
        if status == self.shown:
            return
        self.shown = status
        self.events += 1
        if status == "stuck" and self.world is not None:
            kinds = sim.stuck_kinds(self.world, self.state)
            self.stuck_kind = kinds.names()[0]
            self.goal_miss = float(kinds.goal_miss[0])

    def human_now(self) -> tuple[tuple[float, float], tuple[float, float], int] | None:
        """The walking human (position, velocity, next waypoint) once the run has started;
        None before (the field shows it at the scene's start) or without a human."""
        if self.state is None or self.state.human is None or self.time == 0.0:
            return None
        h = self.state.human
        return ((float(h.position[0]), float(h.position[1])),
                (float(h.velocity[0]), float(h.velocity[1])), int(h.target))

    @property
    def status(self) -> str:
        if self.state is None:
            return "no robot"
        return sim.STATUS_NAMES[int(self.state.status[0])]

    @property
    def can_run(self) -> bool:
        return self.state is not None and int(self.state.outcome[0]) != sim.COLLISION

    def update_scene(self, scene: Scene, old: Scene) -> None:
        """A live edit: new world, same state; dragged robot or human are placed."""
        if scene.robot is None:
            self.reset(scene)
            return
        if self.state is None or self.time == 0.0 or old.robot is None or \
                (old.robot.model != scene.robot.model) or \
                ((old.human is None) != (scene.human is None)):
            self.reset(scene)
            return
        self.scene = scene
        self.world = sim.build_world(scene)
        if scene.robot.position != old.robot.position:
            self.state = sim.place_robot(self.state, scene.robot.position)
            self.trail.append(self._xy())
            self._note_status()
        if scene.human is not None and old.human is not None and \
                scene.human.position != old.human.position:
            self.state = sim.place_human(self.world, self.state, scene.human.position)

    def advance(self, scene: Scene, control: SimControl, wall_s: float) -> tuple[bool, bool]:
        """Follow the user's requests and the clock: a reset, a live edit of ``scene`` (the
        running robot keeps its state: sliders act mid-run), Step (a stride of
        :data:`STEP_S`), and while playing ``wall_s`` of wall time times the time scale.
        Returns (moved: the robot layer must redraw, pause: a new outcome happened while
        playing, or the run cannot go on; Play goes on from there)."""
        moved = False
        if control.reset_requested:
            self.reset(scene)
            self._stepped_scene = scene
            self.resets += 1
            moved = True
        elif scene is not self._stepped_scene:
            self.update_scene(scene, self._stepped_scene)
            self._stepped_scene = scene
            moved = True
        n = control.step_requests * max(1, round(STEP_S / self.dt))
        if control.playing and self.can_run:
            n += max(1, min(MAX_STEPS, round(min(wall_s, MAX_WALL_S) * control.time_scale
                                             / self.dt)))
        before = self.events
        for _ in range(n):
            if not self.can_run:
                break
            self.step()
            moved = True
            if self.events != before:
                break
        # pause on each new outcome (the physics goes on: a stuck robot leaves its saddle
        # when k_t is raised, and the banner then says what is next)
        pause = control.playing and (not self.can_run or self.events != before)
        return moved, pause

    def step(self) -> None:
        """Advance one fixed step with the current world."""
        if self.world is None or self.state is None:
            return
        self.state = sim.step(self.world, self.state, self.dt)
        self._note_status()
        self.trail.append(self._xy())
        if len(self.trail) > TRAIL_MAX:
            del self.trail[: len(self.trail) - TRAIL_MAX]
        h = self.human
        p = self.pose
        dh = math.nan if h is None else math.hypot(h[0] - p.x, h[1] - p.y)
        self.history.append((self.time, p.speed, math.degrees(p.phi), dh))
        if len(self.history) > HISTORY_MAX:
            del self.history[: len(self.history) - HISTORY_MAX]

    def plot_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        h = np.asarray(self.history, dtype=np.float64).reshape(-1, 4)
        return h[:, 0], h[:, 1], h[:, 2], np.nan_to_num(h[:, 3], nan=0.0)
