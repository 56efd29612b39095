"""qhcore.study: the study file, its schema, scene families, plans, runs and Wilson intervals."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qhcore import sim
from qhcore import study as st
from qhcore.field import surface_distance
from qhcore.scene import resolve_scene, shipped_dir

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


# --- the file ------------------------------------------------------------------------------


def test_json_schema_file_is_in_sync() -> None:
    on_disk = json.loads((shipped_dir() / "studies" / "study.schema.json").read_text())
    assert on_disk == st.study_json_schema(), "run: python -m qhcore.study"


def test_json_schema_forbids_unknown_keys() -> None:
    schema = st.study_json_schema()
    assert schema["additionalProperties"] is False
    for name in ("Family", "GridStarts", "RandomStarts", "PointStarts", "SceneStart"):
        assert schema["$defs"][name]["additionalProperties"] is False
    assert set(schema["required"]) == {"name"}
    assert "units" in schema["$defs"]["Family"]["properties"]["min_gap"]["description"]


def test_shipped_studies_parse_and_plan() -> None:
    files = st.list_shipped_studies()
    assert [Path(f.name).stem for f in files] == ["fig4_kt_sweep", "two_obstacles_random"]
    for item in files:
        s, base_dir = st.resolve_study(Path(item.name).stem)
        assert base_dir is None
        assert s.parameters, item.name
        if s.family is None:  # a family study takes a second or two to plan: not here
            assert st.plan_study(s, item.name, base_dir).n_runs > 0


def test_parameter_values_lists_ranges_and_none() -> None:
    s = study(parameters={"field.k_t": {"start": 0, "stop": 2, "num": 11},
                          "robot.sensor_range": [0.9, "none"], "goal.k_g": 2})
    assert s.parameters["field.k_t"] == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0]
    assert s.parameters["robot.sensor_range"] == [0.9, None]
    assert s.parameters["goal.k_g"] == [2.0]
    p = st.plan_study(s, "s.toml")
    assert len(p.points) == 22 and p.points[1] == (0.0, None, 2.0)
    assert p.keys == ("field.k_t", "robot.sensor_range", "goal.k_g")
    unit = next(u for t in p.tasks for u in t.units if u.point_id == 1)
    assert unit.scene.robot is not None and unit.scene.robot.sensor_range is None
    assert unit.scene.goal is not None and unit.scene.goal.k_g == 2.0


@pytest.mark.parametrize(("data", "message"), [
    ({"colour": 1}, "s.toml: colour: unknown key"),
    ({"family": {"base": "x", "scenes": 1}}, "s.toml: scene: give either scene = NAME or a "
                                             "[family], not both"),
    ({"parameters": {"k_t": [1]}}, "s.toml: parameters.k_t: expected SECTION.KEY"),
    ({"parameters": {"field.k_t": "abc"}}, "s.toml: parameters.field.k_t: 'abc' is not a number"),
    ({"parameters": {"field.k_t": {"start": 0, "stop": 1}}},
     "s.toml: parameters.field.k_t: a range needs exactly the keys start, stop, num"),
    ({"parameters": {"field.k_t": [1, 1]}}, "s.toml: parameters.field.k_t: repeats a value"),
    ({"starts": {"kind": "grid", "nx": 2}}, "s.toml: starts.ny: Field required"),
    ({"starts": {"kind": "spiral"}}, "s.toml: starts: Input tag 'spiral'"),
    ({"seed": -1}, "s.toml: seed: Input should be greater than or equal to 0"),
    ({"dt": 0}, "s.toml: dt: Input should be greater than 0"),
])
def test_bad_study_files_get_one_line_errors(data: dict[str, Any], message: str) -> None:
    with pytest.raises(st.StudyError) as info:
        study(**data)
    assert str(info.value).startswith(message)
    assert "\n" not in str(info.value)


def test_family_errors_name_the_family_key() -> None:
    with pytest.raises(st.StudyError, match=r"^s\.toml: family\.radius: need min <= max"):
        st.parse_study({"name": "t", "family": {"base": "x", "scenes": 1, "radius": [0.3, 0.1]}},
                       "s.toml")
    with pytest.raises(st.StudyError, match=r"^s\.toml: family\.max_gap: 0\.1 is below min_gap"):
        st.parse_study({"name": "t", "family": {"base": "x", "scenes": 1, "min_gap": 0.2,
                                                "max_gap": 0.1}}, "s.toml")


@pytest.mark.parametrize(("parameters", "message"), [
    ({"robot.sensor_rnage": [1.0]}, "s.toml: parameters.robot.sensor_rnage: unknown key"),
    ({"robot.sensor_range": [0.5, -1]},
     "s.toml: parameters.robot.sensor_range: Input should be greater than 0 (value -1)"),
    ({"goal.radius": ["none"]}, "s.toml: parameters.goal.radius: Input should be a valid number"),
    ({"robot.position": [1.0]}, "s.toml: parameters.robot.position: not a scalar key"),
    ({"human.speed": [1.0]}, "s.toml: parameters.human.speed: the scene has no [human]"),
    ({"obstacles[2].q": [1.0]}, "s.toml: parameters.obstacles[2].q: the scene has 2 obstacles"),
    ({"obstacles.radius": [0.05, 1.2]},
     "s.toml: parameters.obstacles.radius: goal.position: (0.0, 1.0) lies inside obstacles[0]"),
])
def test_bad_dotted_paths_and_values_are_found_by_building_the_scene(
        parameters: dict[str, Any], message: str) -> None:
    with pytest.raises(st.StudyError) as info:
        plan(parameters=parameters)
    assert str(info.value).startswith(message), str(info.value)


def test_plan_errors() -> None:
    with pytest.raises(st.StudyError, match=r"^s\.toml: scene: nope: no such scene file"):
        st.plan_study(st.parse_study({"name": "t", "scene": "nope"}, "s.toml"), "s.toml")
    with pytest.raises(st.StudyError, match=r"^s\.toml: scene: fig1_two_obstacles_kt0: the "
                                            r"scene has no \[robot\]"):
        st.plan_study(st.parse_study({"name": "t", "scene": "fig1_two_obstacles_kt0"}), "s.toml")
    with pytest.raises(st.StudyError, match=r"^s\.toml: dt: 5 is longer than duration 1"):
        plan(dt=5, duration=1)
    with pytest.raises(st.StudyError, match=r"^s\.toml: starts: every start lies inside a body"):
        plan(starts={"kind": "points", "points": [[0.1, 0.0]]})


def test_scene_reference_resolves_against_the_study_folder(tmp_path: Path) -> None:
    scene_text = (shipped_dir() / "fig4_holonomic_go_round.toml").read_text()
    (tmp_path / "mine.toml").write_text(scene_text)
    (tmp_path / "s.toml").write_text('name = "t"\nscene = "mine.toml"\n')
    s = st.load_study(tmp_path / "s.toml")
    p = st.plan_study(s, "s.toml", tmp_path)
    assert p.scenes[0].field.k_t == 0.5


def test_apply_parameter_to_all_or_one_obstacle() -> None:
    data = resolve_scene("fig4_holonomic_go_round").model_dump(mode="json")
    st.apply_parameter(data, "obstacles.q", 0.1)
    assert [o["q"] for o in data["obstacles"]] == [0.1, 0.1]
    st.apply_parameter(data, "obstacles[1].q", 0.3)
    assert [o["q"] for o in data["obstacles"]] == [0.1, 0.3]
    st.apply_parameter(data, "simulation.dt", 0.05)
    assert data["simulation"]["dt"] == 0.05



def test_both_spellings_of_a_key_are_read_and_kept_bracketed() -> None:
    import re

    s = study(parameters={"obstacles.1.q": [0.1, 0.3], "obstacles[0].radius": [0.05]})
    assert list(s.parameters) == ["obstacles[1].q", "obstacles[0].radius"]
    p = st.plan_study(s, "s.toml")
    assert p.keys == ("obstacles[1].q", "obstacles[0].radius")
    unit = next(u for t in p.tasks for u in t.units if u.point_id == 1)
    assert [o.q for o in unit.scene.obstacles] == [p.scenes[0].obstacles[0].q, 0.3]
    data = resolve_scene("fig4_holonomic_go_round").model_dump(mode="json")
    st.apply_parameter(data, "obstacles.1.q", 0.25)
    assert data["obstacles"][1]["q"] == 0.25
    with pytest.raises(st.StudyError, match=r"parameters\.obstacles\[0\]\.q: names the same "):
        study(parameters={"obstacles.0.q": [0.1], "obstacles[0].q": [0.2]})
    # The schema's pattern reads the same keys as the model.
    pattern = re.compile(st.study_json_schema()["properties"]["parameters"]["propertyNames"][
        "pattern"])
    for key in ("field.k_t", "obstacles.q", "obstacles[3].q", "obstacles.3.q", "simulation.dt"):
        assert pattern.match(key) and st.parameter_key(key)
    for key in ("k_t", "robot.sensor_range.x", "obstacles[3]", "field.0", "obstacles.x.q"):
        assert not pattern.match(key)
        with pytest.raises(ValueError, match=r"expected SECTION\.KEY"):
            st.parameter_key(key)

# --- families and starts --------------------------------------------------------------------

FAMILY = {"base": "fig4_holonomic_go_round", "scenes": 30, "obstacles": [2, 3], "q": [0.1, 0.3],
          "radius": [0.03, 0.07], "circulation": [1.0, -1.0], "shape": ["square", "circle"],
          "region": [[-0.4, -0.3], [0.4, 0.3]], "min_gap": 0.02, "max_gap": 0.2,
          "goal_clearance": 0.5, "start_clearance": 0.2}
STARTS = {"kind": "random", "region": [[-0.6, -1.8], [0.6, -1.2]], "count": 5}


def family_plan(**extra: Any) -> st.Plan:
    data = {"name": "f", "seed": 11, "family": FAMILY, "starts": STARTS, **extra}
    return st.plan_study(st.parse_study(data), "f.toml")


def test_family_scenes_follow_the_placement_rules() -> None:
    p = family_plan()
    assert len(p.scenes) == 30
    counts = {len(s.obstacles) for s in p.scenes}
    assert counts == {2, 3}
    for sid, s in enumerate(p.scenes):
        assert s.goal is not None and s.robot is not None
        c = np.array([o.position for o in s.obstacles])
        r = np.array([o.radius for o in s.obstacles])
        sq = np.array([o.shape == "square" for o in s.obstacles])
        assert np.all(np.abs(c[:, 0]) <= 0.4) and np.all(np.abs(c[:, 1]) <= 0.3)
        assert np.all((r >= 0.03) & (r <= 0.07))
        assert all(0.1 <= o.q <= 0.3 for o in s.obstacles)
        assert {o.circulation for o in s.obstacles} <= {1.0, -1.0}
        assert surface_distance(c, r, sq, np.array(s.goal.position)).min() >= 0.5
        starts = st.make_starts(p.study, s, sid)
        assert surface_distance(c, r, sq, starts).min() >= 0.2 + s.robot.radius - 1e-12
        assert s.robot.position == tuple(starts[0])
        bodies = [(c[i], float(r[i]), bool(sq[i])) for i in range(len(c))]
        for i in range(len(bodies)):
            gaps = [st._body_gap(bodies[i], bodies[j]) for j in range(len(bodies)) if j != i]
            assert min(gaps) >= 0.02 - 1e-12
            if i > 0:
                assert min(st._body_gap(bodies[i], bodies[j]) for j in range(i)) <= 0.2 + 1e-12


def test_family_and_starts_depend_on_the_seed_and_scene_only() -> None:
    a, b = family_plan(), family_plan(parameters={"field.k_t": [0.0, 1.0]}, chunk_robots=2)
    assert [s.obstacles for s in a.scenes] == [s.obstacles for s in b.scenes]
    assert a.scenes[0].obstacles != a.scenes[1].obstacles
    c = family_plan(seed=12)
    assert a.scenes[0].obstacles != c.scenes[0].obstacles
    s1 = st.make_starts(a.study, a.scenes[3], 3)
    assert np.array_equal(s1, st.make_starts(b.study, b.scenes[3], 3))
    assert not np.array_equal(s1, st.make_starts(a.study, a.scenes[4], 4))


def test_body_gap_of_squares_and_circles() -> None:
    sq = (np.array([0.0, 0.0]), 0.1, True)
    assert st._body_gap(sq, (np.array([0.3, 0.0]), 0.1, True)) == pytest.approx(0.1)
    corner = st._body_gap(sq, (np.array([0.3, 0.3]), 0.1, True))
    assert corner == pytest.approx(math.hypot(0.1, 0.1))
    assert st._body_gap(sq, (np.array([0.3, 0.0]), 0.05, False)) == pytest.approx(0.15)
    assert st._body_gap((np.array([0.0, 0.0]), 0.1, False),
                        (np.array([0.0, 0.5]), 0.2, False)) == pytest.approx(0.2)
    assert st._body_gap(sq, (np.array([0.05, 0.0]), 0.1, True)) < 0


def test_grid_starts_and_skipping_starts_inside_bodies() -> None:
    p = plan(starts={"kind": "grid", "region": [[-0.2, -1.0], [0.2, 0.0]], "nx": 3, "ny": 3})
    (u,) = p.tasks[0].units
    assert p.n_starts == (9,)
    # (0, 0) lies between the two squares of side 0.1 centred at x = +-0.1: free; none inside.
    assert u.start_ids.tolist() == list(range(9))
    # A radius sweep that swallows the top row (y = 0, in and beside the gap) at one value
    # skips it at every value (all points run the same starts).
    p = plan(starts={"kind": "grid", "region": [[-0.2, -1.0], [0.2, 0.0]], "nx": 3, "ny": 3},
             parameters={"obstacles.radius": [0.05, 0.12]})
    ids = [u.start_ids.tolist() for t in p.tasks for u in t.units]
    assert ids == [[0, 1, 2, 3, 4, 5], [0, 1, 2, 3, 4, 5]]


# --- runs -----------------------------------------------------------------------------------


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


def test_noise_seeds_depend_on_identity_only() -> None:
    a = st.noise_seed(7, 3)
    assert 0 <= a < 2**63 and a == st.noise_seed(7, 3)
    assert len({a, st.noise_seed(8, 3), st.noise_seed(7, 4)}) == 3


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


def test_summary_adds_stuck_kinds_once_present() -> None:
    s = st.summarize(["field.k_t"], [(0.0,), (1.0,)], [0, 0, 0, 1, 1],
                     ["stuck", "stuck", "reached_goal", "timeout", "collision"],
                     ["saddle", "trap", None, None, None])
    assert s["categories"] == ["reached_goal", "stuck", "stuck:saddle", "stuck:trap",
                               "collision", "timeout"]
    g = s["groups"][0]
    assert g["counts"]["stuck"] == 2 and g["counts"]["stuck:saddle"] == 1
    empty = st.summarize(["a.b"], [(0.0,)], [], [], [])["groups"][0]
    assert empty["n"] == 0 and empty["fractions"]["stuck"]["fraction"] is None


# --- Wilson -------------------------------------------------------------------------------


def wilson_by_quadratic(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Roots in p of (k/n - p)^2 = z^2 p (1 - p) / n: the score interval's definition."""
    ph = k / n
    roots = np.roots([1 + z * z / n, -(2 * ph + z * z / n), ph * ph])
    lo, hi = sorted(float(r.real) for r in roots)
    return lo, hi


@pytest.mark.parametrize(("k", "n"), [(1, 10), (5, 10), (9, 10), (3, 7), (50, 200), (1, 1000)])
def test_wilson_against_closed_form(k: int, n: int) -> None:
    lo, hi = st.wilson_interval(k, n)
    assert (lo, hi) == pytest.approx(wilson_by_quadratic(k, n), abs=1e-12)


def test_wilson_edges_and_vectorised() -> None:
    assert st.wilson_interval(0, 10) == (0.0, pytest.approx(Z95**2 / (10 + Z95**2)))
    assert st.wilson_interval(10, 10) == (pytest.approx(10 / (10 + Z95**2)), 1.0)
    assert st.wilson_interval(5, 10) == pytest.approx((0.236593090, 0.763406910), abs=1e-9)
    lo, hi = st.wilson_interval([0, 5, 10, 0], [10, 10, 10, 0])
    assert np.isnan(lo[3]) and np.isnan(hi[3])
    assert lo[:3] == pytest.approx([0.0, 0.236593090, 10 / (10 + Z95**2)])
    lo99, hi99 = st.wilson_interval(5, 10, confidence=0.99)
    assert lo99 < 0.2366 and hi99 > 0.7634
