"""qhcore.study.run: running tasks (rows whatever the chunking, noise, timeouts, stuck kinds)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from qhcore import sim
from qhcore import study as st
from qhcore.scene import resolve_scene
from tests.studies import Z95, plan, rows


def test_fractions_of_a_tiny_study_against_hand_counts() -> None:
    # fig4 scene: goal (0, 1), radius 0.05, quasi-harmonic; q = 0.2 squares at (+-0.1, 0).
    # Starts 0 and 1 lie inside the goal radius: they reach it (at once). Starts 2 and 3 lie
    # on the symmetry axis behind the obstacles: at k_t = 0 they run into the saddle at
    # (0, -0.64) and get stuck; at k_t = 0.5 they go round and reach the goal.
    p = plan(parameters={"field.k_t": [0.0, 0.5]}, duration=30.0, dt=0.02,
             starts={"kind": "points", "points": [[0.0, 1.0], [0.02, 0.99], [0.0, -1.5],
                                                  [0.0, -1.2]]})
    cols: dict[str, list[Any]] = {"point": [], "outcome": [], "stuck_kind": [], "final_y": []}
    for task in p.tasks:
        res = st.run_task(task).columns
        for k in cols:
            cols[k] += list(res[k])
    summary = st.summarize(p.keys, p.points, cols["point"], cols["outcome"], cols["stuck_kind"])
    assert summary["categories"] == ["reached_goal", "stuck", "stuck:saddle", "collision",
                                     "timeout"]
    g0, g1 = summary["groups"]
    assert g0["parameters"] == {"field.k_t": 0.0} and g0["n"] == 4
    assert g0["counts"] == {"reached_goal": 2, "stuck": 2, "stuck:saddle": 2, "collision": 0,
                            "timeout": 0}
    assert g1["counts"] == {"reached_goal": 4, "stuck": 0, "stuck:saddle": 0, "collision": 0,
                            "timeout": 0}
    assert g0["fractions"]["stuck"]["fraction"] == 0.5
    assert g1["fractions"]["reached_goal"] == {
        "fraction": 1.0, "low": pytest.approx(4 / (4 + Z95**2)), "high": 1.0}
    stuck_y = [y for y, o in zip(cols["final_y"], cols["outcome"], strict=True) if o == "stuck"]
    assert stuck_y == pytest.approx([-0.64, -0.64], abs=0.01)


def test_same_rows_whatever_the_chunking() -> None:
    kw: dict[str, Any] = {"parameters": {"field.k_t": [0.0, 0.3]}, "duration": 6.0, "dt": 0.02,
                          "starts": {"kind": "grid", "region": [[-0.6, -1.6], [0.6, -1.0]],
                                     "nx": 3, "ny": 2}}
    big = plan(**kw)
    small = plan(**kw, chunk_robots=2, task_seconds=0.01)
    assert len(big.tasks) == 1 and len(small.tasks) == 6
    assert rows(big) == rows(small)
    assert big.hash != small.hash  # the chunking is part of what the parts on disk hold


def test_noisy_rows_whatever_the_chunking() -> None:
    """Each robot senses noise keyed by (scene seed, start id): the same run whichever
    chunk it lands in, and the noise does change the runs."""
    kw: dict[str, Any] = {"parameters": {"robot.sensor_noise": [0.0, 0.05]}, "duration": 4.0,
                          "dt": 0.02, "starts": {"kind": "grid",
                                                 "region": [[-0.6, -1.6], [0.6, -1.0]],
                                                 "nx": 3, "ny": 2}}
    big, small = plan(**kw), plan(**kw, chunk_robots=2, task_seconds=0.01)
    assert len(small.tasks) > len(big.tasks)
    got = rows(big)
    assert got == rows(small)
    by_point: dict[int, list[Any]] = {}
    for r in got:
        by_point.setdefault(r[1], []).append(r)
    assert by_point[0] != by_point[1]  # noise 0.05 moves the robots


def test_timeouts_run_the_whole_duration() -> None:
    p = plan(duration=1.0, dt=0.02, starts={"kind": "points", "points": [[0.5, -1.5]]})
    res = st.run_task(p.tasks[0])
    assert res.columns["outcome"] == ["timeout"] and res.columns["time"][0] == pytest.approx(1.0)
    assert res.robot_steps == 50 and res.columns["stuck_kind"] == [None]


def test_stuck_kinds_come_from_the_sim() -> None:
    world = sim.build_world(resolve_scene("fig4_holonomic_trapped_kt0"))
    res = sim.simulate(world, 20.0, 0.02)
    assert res.final.outcome[0] == sim.STUCK
    names, miss = st.stuck_kinds(world, res.final)
    assert names == ["saddle"] and np.isnan(miss[0])


def test_run_study_runs_every_task_sorts_the_rows_and_summarises() -> None:
    p = plan(parameters={"field.k_t": [0.0, 0.3]}, duration=6.0, dt=0.02, chunk_robots=2,
             task_seconds=0.01, starts={"kind": "grid", "region": [[-0.6, -1.6], [0.6, -1.0]],
                                        "nx": 3, "ny": 2})
    calls: list[tuple[int, int]] = []
    res = st.run_study(p, progress=lambda k, n: calls.append((k, n)))
    assert calls == [(k, len(p.tasks)) for k in range(1, len(p.tasks) + 1)]
    assert res.n_runs == p.n_runs == 12
    keys = list(zip(res.columns["scene"], res.columns["point"], res.columns["start"],
                    strict=True))
    assert keys == sorted(keys)
    assert list(res.columns)[:3] == ["scene", "point", "field.k_t"]
    got = sorted(zip(*(res.columns[k] for k in ("scene", "point", "start", "seed", "outcome",
                                                "time", "min_clearance", "final_x",
                                                "final_y")), strict=True))
    assert got == rows(p)
    assert res.summary == st.summarize(p.keys, p.points, res.columns["point"],
                                       res.columns["outcome"], res.columns["stuck_kind"])
