"""Helpers of the study tests (tests/test_study_*.py): a study of the trapped Fig. 4 scene,
its plan, and a plan's rows."""

from __future__ import annotations

from typing import Any

from qhcore import study as st

Z95 = 1.959963984540054


def study(**extra: Any) -> st.Study:
    return st.parse_study({"name": "t", "scene": "fig4_holonomic_trapped_kt0", **extra}, "s.toml")


def plan(**extra: Any) -> st.Plan:
    return st.plan_study(study(**extra), "s.toml")


def rows(p: st.Plan) -> list[tuple[Any, ...]]:
    """Every run of a plan as sorted tuples (scene, point, start, outcome, time, ...)."""
    out = []
    for task in p.tasks:
        cols = st.run_task(task).columns
        out += list(zip(*(cols[k] for k in ("scene", "point", "start", "seed", "outcome",
                                            "time", "min_clearance", "final_x", "final_y")),
                        strict=True))
    return sorted(out)
