"""qhcore.outcomes: one definition of the outcome names, used by the simulation, studies
and the CLI."""

from __future__ import annotations

from typing import get_args

from qhcore import outcomes as oc
from qhcore import sim
from qhcore import study as st


def test_the_literals_and_the_tuples_agree() -> None:
    assert get_args(oc.Outcome) == oc.OUTCOMES
    assert get_args(oc.Status) == oc.STATUS_NAMES == ("running", *oc.OUTCOMES)
    assert get_args(oc.StuckKind) == oc.STUCK_KINDS
    assert [oc.STATUS_NAMES[c] for c in (oc.RUNNING, oc.REACHED_GOAL, oc.STUCK, oc.COLLISION,
                                         oc.TIMEOUT)] == list(oc.STATUS_NAMES)


def test_the_simulation_and_studies_use_them() -> None:
    assert sim.STATUS_NAMES is oc.STATUS_NAMES and sim.OUTCOME_NAMES is oc.OUTCOMES
    assert (sim.RUNNING, sim.REACHED_GOAL, sim.STUCK, sim.COLLISION, sim.TIMEOUT) == (
        0, 1, 2, 3, 4)
    assert (None, *oc.STUCK_KINDS) == sim.STUCK_KIND_NAMES
    assert st.CATEGORIES is oc.OUTCOMES and st.STUCK_KINDS is oc.STUCK_KINDS
    doc = st.summarize(["k"], [(0.0,)], [0, 0, 0], ["stuck", "stuck", "timeout"],
                       ["trap", "saddle", None])
    assert doc["categories"] == ["reached_goal", "stuck", "stuck:saddle", "stuck:trap",
                                 "collision", "timeout"]
