"""qhcore.study.plan: plans, parameters applied to scenes, scene families, starts and seeds."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qhcore import study as st
from qhcore.field import surface_distance
from qhcore.scene import resolve_scene, shipped_dir
from qhcore.study.plan import _body_gap
from tests.studies import plan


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
            gaps = [_body_gap(bodies[i], bodies[j]) for j in range(len(bodies)) if j != i]
            assert min(gaps) >= 0.02 - 1e-12
            if i > 0:
                assert min(_body_gap(bodies[i], bodies[j]) for j in range(i)) <= 0.2 + 1e-12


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
    assert _body_gap(sq, (np.array([0.3, 0.0]), 0.1, True)) == pytest.approx(0.1)
    corner = _body_gap(sq, (np.array([0.3, 0.3]), 0.1, True))
    assert corner == pytest.approx(math.hypot(0.1, 0.1))
    assert _body_gap(sq, (np.array([0.3, 0.0]), 0.05, False)) == pytest.approx(0.15)
    assert _body_gap((np.array([0.0, 0.0]), 0.1, False),
                        (np.array([0.0, 0.5]), 0.2, False)) == pytest.approx(0.2)
    assert _body_gap(sq, (np.array([0.05, 0.0]), 0.1, True)) < 0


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


def test_noise_seeds_depend_on_identity_only() -> None:
    a = st.noise_seed(7, 3)
    assert 0 <= a < 2**63 and a == st.noise_seed(7, 3)
    assert len({a, st.noise_seed(8, 3), st.noise_seed(7, 4)}) == 3
