"""qhcore.study.model: the study file, its JSON Schema and its one-line errors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from qhcore import study as st
from qhcore.scene import resolve_scene, shipped_dir
from tests.studies import study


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
