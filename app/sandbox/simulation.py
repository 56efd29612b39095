"""The sandbox's view of a running simulation: ``qhcore.sim`` stepped by the loop.

:class:`SimRunner` holds the current frozen :class:`qhcore.sim.SimState` and rebuilds the
:class:`qhcore.sim.World` whenever the scene changes (a slider or a drag), so the running
robot reacts from its current state. It also keeps the trail and the plot history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qhcore import sim
from qhcore.scene import Scene

OUTCOME_TEXT = {
    "running": "running",
    "reached_goal": "reached goal",
    "stuck": "stuck at a saddle",
    "collision": "collision",
    "timeout": "timeout",
}
TRAIL_MAX = 4000
HISTORY_MAX = 3000


@dataclass(frozen=True)
class Pose:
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

    def __post_init__(self) -> None:
        self.reset(self.scene)

    def reset(self, scene: Scene) -> None:
        self.scene = scene
        if scene.simulation is not None:
            self.dt = min(scene.simulation.dt, 0.05)
        self.world = None if scene.robot is None else sim.build_world(scene)
        self.state = None if self.world is None else sim.initial_state(self.world)
        self.trail = [] if self.state is None else [self._xy()]
        self.history = []

    def _xy(self) -> tuple[float, float]:
        assert self.state is not None
        return float(self.state.pose[0, 0]), float(self.state.pose[0, 1])

    @property
    def time(self) -> float:
        return 0.0 if self.state is None else float(self.state.t)

    @property
    def pose(self) -> Pose:
        if self.state is None:
            return Pose(math.nan, math.nan, 0.0)
        p = self.state.pose[0]
        return Pose(float(p[0]), float(p[1]), float(p[2]), float(p[3]),
                    float(self.state.speed[0]))

    @property
    def human(self) -> tuple[float, float] | None:
        if self.state is None or self.state.human is None:
            return None
        h = self.state.human.position
        return float(h[0]), float(h[1])

    @property
    def outcome(self) -> str | None:
        """The first non-running status (latched), or None."""
        if self.state is None or int(self.state.outcome[0]) == sim.RUNNING:
            return None
        return sim.STATUS_NAMES[int(self.state.outcome[0])]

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
        if scene.human is not None and old.human is not None and \
                scene.human.position != old.human.position:
            self.state = sim.place_human(self.world, self.state, scene.human.position)

    def step(self) -> None:
        """Advance one fixed step with the current world."""
        if self.world is None or self.state is None:
            return
        self.state = sim.step(self.world, self.state, self.dt)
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
