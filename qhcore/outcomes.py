"""How a robot's run ends: the one definition of the outcome names.

The simulation (:mod:`qhcore.sim`) classifies every robot every step (its *status*) and
latches the first status that is not ``"running"`` as its *outcome*; a study
(:mod:`qhcore.study`) counts outcomes; ``qh-sandbox simulate --json`` prints one (the
public contract: ``docs/design.md``, "Public contract"). All three use these names:

* ``"reached_goal"``: inside the goal radius and slower than 1 % of max_speed (human runs:
  the human has arrived, the robot is within follow_distance of it and slow);
* ``"stuck"``: slower than 1 % of max_speed for 2 s while not at the goal;
* ``"collision"``: the robot's footprint overlaps an obstacle or the human's body;
* ``"timeout"``: none of these by the end of the run.

A stuck robot is stuck at an equilibrium of its own field (:func:`qhcore.sim.stuck_kinds`),
one of :data:`STUCK_KINDS`.

>>> STATUS_NAMES[REACHED_GOAL], OUTCOMES == STATUS_NAMES[1:]
('reached_goal', True)
"""

from __future__ import annotations

from typing import Literal, TypeAlias

__all__ = ["COLLISION", "OUTCOMES", "REACHED_GOAL", "RUNNING", "STATUS_NAMES", "STUCK",
           "STUCK_KINDS", "TIMEOUT", "Outcome", "Status", "StuckKind"]

Outcome: TypeAlias = Literal["reached_goal", "stuck", "collision", "timeout"]
"""How a run ended."""
Status: TypeAlias = Literal["running", "reached_goal", "stuck", "collision", "timeout"]
"""A robot's live classification: ``"running"`` or an outcome."""
StuckKind: TypeAlias = Literal["saddle", "trap", "short_of_goal"]
"""Where a stuck robot is caught: a saddle (the paper's unstable equilibrium), a trap (a
stable point the sensor range or the obstacles make) or the goal's own node moved beyond
the goal radius (short of the goal)."""

OUTCOMES: tuple[Outcome, ...] = ("reached_goal", "stuck", "collision", "timeout")
"""Every outcome, in the order of their codes."""
STATUS_NAMES: tuple[Status, ...] = ("running", *OUTCOMES)
"""Every status by its code (the int8 codes of :class:`qhcore.sim.SimState`)."""
RUNNING, REACHED_GOAL, STUCK, COLLISION, TIMEOUT = range(len(STATUS_NAMES))
"""The status codes: indices into :data:`STATUS_NAMES`."""
STUCK_KINDS: tuple[StuckKind, ...] = ("saddle", "trap", "short_of_goal")
"""Every kind of being stuck."""
