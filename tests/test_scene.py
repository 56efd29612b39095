"""Scene files: the contract's keys, one-line errors, round trips and the JSON Schema."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from qhcore.scene import (
    Scene,
    SceneError,
    list_static_scenes,
    load_scene,
    load_static_scene,
    parse_scene,
    parse_scene_text,
    resolve_scene,
    save_scene,
    scene_json_schema,
    shipped_dir,
)

BASE = {"name": "t", "bounds": [[-1, -1], [1, 1]]}

FULL_TOML = """
name = "every key"
description = "A *markdown* description."
bounds = [[-2.0, -3.0], [4.0, 5.0]]

[field]
k_t = 0.5
uniform_speed = 0.3
uniform_angle_deg = 30.0

[goal]
position = [1.0, 4.0]
model = "harmonic"
k_g = 2.0
k = 3.0
radius = 0.1

[[obstacles]]
position = [0.0, 0.0]
q = -0.5
circulation = -1.0
radius = 0.2
shape = "square"

[robot]
model = "car"
position = [0.0, -2.0]
heading_deg = 45.0
max_speed = 1.5
sensor_range = 3.0
wheelbase = 0.5
track = 0.4
wheel_radius = 0.1
max_steer_deg = 30.0
max_steer_rate_deg = 60.0

[human]
position = [2.0, 2.0]
speed = 0.8
waypoints = [[3.0, 3.0], [3.0, 4.0]]
follow_distance = 1.5
safety_distance = 0.5
"""


def scene(**extra: object) -> dict[str, object]:
    return {**BASE, **extra}


def test_every_contract_key_parses_from_toml() -> None:
    s = parse_scene_text(FULL_TOML, "toml", "full.toml")
    assert s.bounds == ((-2.0, -3.0), (4.0, 5.0))
    assert (s.field.k_t, s.field.uniform_speed, s.field.uniform_angle_deg) == (0.5, 0.3, 30.0)
    assert s.goal is not None and s.goal.model == "harmonic" and s.goal.k_g == 2.0
    assert s.goal.k == 3.0 and s.goal.radius == 0.1
    ob = s.obstacles[0]
    assert (ob.q, ob.circulation, ob.radius, ob.shape) == (-0.5, -1.0, 0.2, "square")
    r = s.robot
    assert r is not None and r.model == "car"
    assert (r.wheelbase, r.track, r.wheel_radius) == (0.5, 0.4, 0.1)
    assert r.max_steer_rad == pytest.approx(math.radians(30.0))
    assert r.heading_rad == pytest.approx(math.pi / 4)
    h = s.human
    assert h is not None and h.waypoints == ((3.0, 3.0), (3.0, 4.0))
    assert (h.speed, h.follow_distance, h.safety_distance) == (0.8, 1.5, 0.5)


def test_toml_and_json_take_the_same_keys(tmp_path: Path) -> None:
    s = parse_scene_text(FULL_TOML, "toml", "full.toml")
    path = tmp_path / "full.json"
    save_scene(s, path)
    again = load_scene(path)
    assert again == s
    assert json.loads(path.read_text())["obstacles"][0]["shape"] == "square"


def test_scene_is_frozen() -> None:
    s = parse_scene(scene(obstacles=[{"position": [0.5, 0.5]}]))
    with pytest.raises(Exception, match="frozen"):
        s.name = "other"  # type: ignore[misc]
    edited = s.replace_obstacle(0, q=2.0)
    assert edited.obstacles[0].q == 2.0 and s.obstacles[0].q == 1.0


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (scene(colour="red"), "f.toml: colour: unknown key"),
        (scene(obstacles=[{"position": [0, 0], "strength": 1}]),
         "f.toml: obstacles[0].strength: unknown key"),
        (scene(obstacles=[{"position": [0, "a"]}]), "f.toml: obstacles[0].position[1]: "),
        (scene(obstacles=[{"position": [0, float("nan")]}]),
         "f.toml: obstacles[0].position[1]: Input should be a finite number"),
        (scene(field={"k_t": float("inf")}), "f.toml: field.k_t: Input should be a finite"),
        (scene(field={"k_t": 1e300}), "f.toml: field.k_t: 1e+300 is out of range"),
        (scene(obstacles=[{"position": [0, 0], "q": -2e9}]),
         "f.toml: obstacles[0].q: -2e+09 is out of range"),
        (scene(goal={"position": [0, 0], "k": -1}), "f.toml: goal.k: Input should be greater"),
        (scene(goal={"position": [0, 0], "model": "magic"}), "f.toml: goal.model: Input should"),
        (scene(robot={"model": "car", "position": [0, 0]}),
         "f.toml: robot.wheelbase: required for a car robot"),
        (scene(goal={"position": [0.5, 0.5]}, obstacles=[{"position": [0.5, 0.5]}]),
         "f.toml: goal.position: (0.5, 0.5) lies inside obstacles[0]"),
        (scene(robot={"position": [0.52, 0.5]}, obstacles=[{"position": [0.5, 0.5]}]),
         "f.toml: robot.position: (0.52, 0.5) lies inside obstacles[0]"),
        (scene(human={"position": [0, 0], "follow_distance": 1, "safety_distance": 2}),
         "f.toml: human.safety_distance: 2.0 must be below follow_distance 1.0"),
        ({"name": "t", "bounds": [[1, 0], [1, 1]]}, "f.toml: bounds: need xmin < xmax"),
        ({"bounds": [[0, 0], [1, 1]]}, "f.toml: name: Field required"),
        (scene(robot={"position": [0, 0], "max_steer_deg": 95}),
         "f.toml: robot.max_steer_deg: Input should be less than 90"),
        # union arms and validator tags never leak into the key
        (scene(goal="x"), "f.toml: goal: Input should be a valid dictionary"),
        (scene(human={"position": [0, 0], "speed": None}),
         "f.toml: human.speed: Input should be a valid number"),
        (scene(robot={"position": "zz"}), "f.toml: robot.position: Input should be a valid"),
        (scene(robot={"position": [0, 0], "model": "car", "wheelbase": 2, "colour": 1}),
         "f.toml: robot.colour: unknown key"),
    ],
)
def test_errors_name_the_file_and_key_in_one_line(data: dict[str, object], expected: str) -> None:
    with pytest.raises(SceneError) as err:
        parse_scene(data, "f.toml")
    message = str(err.value)
    assert message.startswith(expected), message
    assert "\n" not in message


def test_square_obstacle_inside_test_uses_the_square() -> None:
    # (0.54, 0.54) is outside a circle of radius 0.05 at (0.5, 0.5) but inside the square.
    with pytest.raises(SceneError, match=r"goal\.position"):
        parse_scene(scene(goal={"position": [0.54, 0.54]},
                          obstacles=[{"position": [0.5, 0.5], "shape": "square"}]))
    parse_scene(scene(goal={"position": [0.54, 0.54]}, obstacles=[{"position": [0.5, 0.5]}]))


@pytest.mark.parametrize(
    ("text", "fmt", "expected"),
    [
        ("name = ", "toml", "up.toml: <file>: invalid TOML"),
        ("{", "json", "up.json: <file>: invalid JSON"),
        ("[1, 2]", "json", "up.json: <scene>: expected a table of keys"),
        (b"\xff\xfe", "toml", "up.toml: <file>: not UTF-8 text"),
        ('{"name": "x", "bounds": [[0, 0], [1, 1]], "field": {"k_t": NaN}}', "json",
         "up.json: field.k_t: Input should be a finite number"),
    ],
)
def test_malformed_text_is_one_line(text: str | bytes, fmt: str, expected: str) -> None:
    with pytest.raises(SceneError) as err:
        parse_scene_text(text, fmt, "up." + fmt)  # type: ignore[arg-type]
    assert str(err.value).startswith(expected) and "\n" not in str(err.value)


def test_load_scene_errors_name_the_path(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match=r"missing\.toml: <file>: "):
        load_scene(tmp_path / "missing.toml")
    with pytest.raises(SceneError, match=r"scene\.yaml: <file>: expected a \.toml or \.json"):
        load_scene(tmp_path / "scene.yaml")
    with pytest.raises(SceneError, match="no such scene file or static scene"):
        resolve_scene("no_such_scene")
    other = tmp_path / "notes.txt"
    other.write_text("name = 'x'")
    with pytest.raises(SceneError, match=r"notes\.txt: <file>: expected a \.toml or \.json"):
        resolve_scene(str(other))


def test_static_scenes_all_load_and_describe_themselves() -> None:
    paths = list_static_scenes()
    assert len(paths) >= 5
    for path in paths:
        s = load_scene(path)
        assert s.description.strip(), f"{path.name} has no description"
        assert resolve_scene(path.stem) == s


def test_static_toml_scenes_have_comments() -> None:
    for path in list_static_scenes():
        if path.suffix == ".toml":
            assert any(line.lstrip().startswith("#") for line in path.read_text().splitlines()), (
                f"{path.name}: hand-written scenes explain themselves with comments")


def test_json_schema_file_is_in_sync() -> None:
    on_disk = json.loads((shipped_dir() / "scene.schema.json").read_text())
    assert on_disk == scene_json_schema(), "run: python -m qhcore.scene"


def test_json_schema_forbids_unknown_keys_and_documents_units() -> None:
    schema = scene_json_schema()
    assert schema["additionalProperties"] is False
    for name in ("Goal", "Obstacle", "Robot", "Human", "FieldParams"):
        assert schema["$defs"][name]["additionalProperties"] is False
    assert "units/s" in schema["$defs"]["Robot"]["properties"]["max_speed"]["description"]
    assert set(schema["required"]) == {"name", "bounds"}
    assert set(schema["properties"]) >= {"name", "description", "bounds", "field", "goal",
                                         "obstacles", "robot", "human"}


def test_with_updates_revalidates() -> None:
    s = parse_scene(scene(goal={"position": [0.5, 0.5]}))
    with pytest.raises(SceneError, match=r"goal\.position"):
        s.with_updates(obstacles=[{"position": [0.5, 0.5]}])
    moved = s.with_updates(goal={"position": [0.2, 0.2]})
    assert isinstance(moved, Scene) and moved.goal is not None
    assert moved.goal.position == (0.2, 0.2)


def test_robot_body_noise_and_seed_keys() -> None:
    base = {"name": "k", "bounds": [[0, 0], [1, 1]]}
    car = {"model": "car", "position": [0.5, 0.5], "wheelbase": 0.2, "track": 0.1,
           "wheel_radius": 0.02, "max_steer_deg": 30, "max_steer_rate_deg": 90}
    s = parse_scene({**base, "robot": car})
    assert s.robot is not None
    r = s.robot
    assert (r.front_overhang, r.rear_overhang, r.body_width, r.wheel_width) == (None,) * 4
    assert r.max_accel is None and r.sensor_noise == 0.0
    s = parse_scene({**base, "simulation": {"seed": 42},
                     "robot": {**car, "front_overhang": 0.0, "rear_overhang": 0.05,
                               "body_width": 0.12, "wheel_width": 0.01, "max_accel": 2.0,
                               "sensor_noise": 0.01}})
    assert s.simulation is not None and s.simulation.seed == 42
    assert s.robot is not None and s.robot.rear_overhang == 0.05 and s.robot.max_accel == 2.0
    for key, value in (("sensor_noise", -0.1), ("max_accel", 0.0), ("body_width", 0.0),
                       ("front_overhang", -1.0)):
        with pytest.raises(SceneError, match=rf"robot\.{key}"):
            parse_scene({**base, "robot": {**car, key: value}})
    with pytest.raises(SceneError, match=r"simulation\.seed"):
        parse_scene({**base, "simulation": {"seed": -1}})
    props = scene_json_schema()["$defs"]["Robot"]["properties"]
    assert {"front_overhang", "rear_overhang", "body_width", "wheel_width", "max_accel",
            "sensor_noise"} <= set(props)
    assert "units/s^2" in props["max_accel"]["description"]


@pytest.mark.parametrize(("fmt", "text"), [
    ("json", '{"name": "x", "bounds": [[0, 0], [1, 1]], "field": {"k_t": ' + "9" * 5000 + "}}"),
    ("toml", 'name = "x"\nbounds = [[0, 0], [1, 1]]\n[field]\nk_t = ' + "9" * 5000 + "\n"),
])
def test_a_5000_digit_number_is_a_one_line_scene_error(fmt: str, text: str) -> None:
    with pytest.raises(SceneError, match="a number in it is too long") as err:
        parse_scene_text(text, fmt, f"up.{fmt}")  # type: ignore[arg-type]
    assert "\n" not in str(err.value) and len(str(err.value)) < 200


@pytest.mark.parametrize("name", ["x" * 5000 + ".toml", "x" * 5000, "\x00bad.toml",
                                  "a\nb.toml", "y" * 300 + "/z.json"])
def test_file_names_too_long_or_odd_are_one_line_scene_errors(name: str) -> None:
    with pytest.raises(SceneError) as err:
        resolve_scene(name)
    msg = str(err.value)
    assert "\n" not in msg and len(msg) < 600 and "<file>" in msg
    with pytest.raises(SceneError) as err2:
        load_scene(name if name.endswith((".toml", ".json")) else name + ".toml")
    assert "\n" not in str(err2.value) and len(str(err2.value)) < 400


# -- limits ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("bounds", "expected"),
    [
        ([[0, 0], [300.1, 3]], "an aspect ratio of 100.033 (at most 100)"),  # a wide corridor
        ([[0, 0], [3, 300.1]], "an aspect ratio of 100.033 (at most 100)"),  # and a tall one
        ([[0, 0], [1e-4, 1e-4]], "the smaller side is 0.0001, under the limit of 0.001"),
        ([[-1, -1.2e6], [1, 1]], "the larger side is 1.2e+06, over the limit of 100000"),
        ([[1000, 1000], [1000.002, 1000.002]], "they reach 1000 from the origin, over 1000"),
        ([[-2e6, 0], [-1999999, 1]], "they reach 2e+06 from the origin, over 1000"),
        ([[0, 0], [float("inf"), 1]], "bounds[1][0]: Input should be a finite number"),
    ],
)
def test_bounds_outside_the_limits_are_one_line_errors_naming_bounds(
        bounds: list[list[float]], expected: str) -> None:
    with pytest.raises(SceneError) as err:
        parse_scene({"name": "t", "bounds": bounds}, "f.toml")
    message = str(err.value)
    assert message.startswith("f.toml: bounds") and expected in message, message
    assert "\n" not in message


def test_bounds_at_the_limits_pass() -> None:
    from qhcore.scene import MAX_ASPECT, MAX_OFFSET, MAX_SIDE, MIN_SIDE
    from tests.limit_corners import CORNERS, corner_bounds

    for corner in CORNERS:
        b = corner_bounds(*corner)
        assert parse_scene({"name": "t", "bounds": b}).bounds == b
    # the limits themselves, exactly
    for b in ([[0, 0], [MIN_SIDE, MIN_SIDE]], [[0, 0], [MAX_SIDE, MAX_SIDE / MAX_ASPECT]],
              [[0, 0], [MIN_SIDE, MIN_SIDE * MAX_ASPECT]],
              [[MAX_OFFSET - 1, 0], [MAX_OFFSET, 1]]):
        parse_scene({"name": "t", "bounds": b})


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (scene(simulation={"dt": 1e-4}), "f.toml: simulation.dt: Input should be greater than"),
        (scene(simulation={"duration": 2e5, "dt": 0.01}),
         "f.toml: simulation.dt: 200000 s in steps of 0.01 s is 2e+07 steps, over the limit"),
        (scene(description="x" * 20_001), "f.toml: description: String should have at most"),
        (scene(obstacles=[{"position": [0.5, 0.5]}] * 201),
         "f.toml: obstacles: 201 obstacles, at most 200 are allowed"),
        (scene(human={"position": [0, 0], "waypoints": [[0, 0]] * 1001}),
         "f.toml: human.waypoints: 1001 waypoints, at most 1000 are allowed"),
    ],
)
def test_other_limits_are_one_line_errors_naming_the_key(data: dict[str, object],
                                                         expected: str) -> None:
    with pytest.raises(SceneError) as err:
        parse_scene(data, "f.toml")
    assert str(err.value).startswith(expected) and "\n" not in str(err.value), str(err.value)


def test_a_file_over_the_size_limit_is_refused_unread(tmp_path: Path) -> None:
    from qhcore.scene import MAX_FILE_BYTES

    ok = json.dumps(BASE)
    path = tmp_path / "big.json"
    path.write_text(ok + " " * (MAX_FILE_BYTES - len(ok)))  # exactly at the limit: loads
    assert load_scene(path).name == "t"
    path.write_text(ok + " " * (MAX_FILE_BYTES + 1 - len(ok)))
    with pytest.raises(SceneError, match=r"big\.json: <file>: over the 1 MiB limit"):
        load_scene(path)


def test_json_schema_carries_the_limits() -> None:
    from qhcore import scene as sc

    schema = scene_json_schema()
    assert schema["x-limits"] == sc.LIMITS
    assert sc.LIMITS == {
        "max_file_bytes": sc.MAX_FILE_BYTES, "max_obstacles": sc.MAX_OBSTACLES,
        "max_waypoints": sc.MAX_WAYPOINTS, "max_lesson_steps": sc.MAX_LESSON_STEPS,
        "max_description_chars": sc.MAX_DESCRIPTION, "max_magnitude": sc.MAX_MAGNITUDE,
        "min_side": sc.MIN_SIDE, "max_side": sc.MAX_SIDE, "max_aspect": sc.MAX_ASPECT,
        "max_offset": sc.MAX_OFFSET, "min_dt": sc.MIN_DT, "max_sim_steps": sc.MAX_SIM_STEPS}
    props = schema["properties"]
    assert props["obstacles"]["maxItems"] == sc.MAX_OBSTACLES
    assert props["description"]["maxLength"] == sc.MAX_DESCRIPTION
    assert props["lesson"]["maxItems"] == sc.MAX_LESSON_STEPS
    human = schema["$defs"]["Human"]["properties"]
    assert human["waypoints"]["maxItems"] == sc.MAX_WAYPOINTS
    assert schema["$defs"]["Simulation"]["properties"]["dt"]["minimum"] == sc.MIN_DT
    text = props["bounds"]["description"]
    for value in (sc.MIN_SIDE, sc.MAX_SIDE, sc.MAX_ASPECT, sc.MAX_OFFSET):
        assert f"{value:g}" in text, text


def test_a_shipped_scene_is_named_without_where_the_server_keeps_it(tmp_path: Path) -> None:
    """The sandbox loads shipped scenes by stem only: a broken one is named
    static_scenes/NAME (the browser never learns the server's directories), and a name that
    is a path is not tried as one."""
    (tmp_path / "broken.toml").write_text('name = "x"\nbounds = [[0, 0], [1, 1]]\nk_t = [\n')
    with pytest.raises(SceneError) as err:
        load_static_scene("broken", tmp_path)
    assert str(err.value).startswith("static_scenes/broken.toml: ")
    assert str(tmp_path) not in str(err.value)
    elsewhere = tmp_path / "elsewhere.toml"
    elsewhere.write_text((shipped_dir() / "fig1_two_obstacles_kt0.toml").read_text())
    for name in (str(elsewhere), "../elsewhere", "elsewhere.toml"):
        with pytest.raises(SceneError, match="no shipped scene has this name"):
            load_static_scene(name, tmp_path / "none")
    assert load_static_scene("fig1_two_obstacles_kt0").name == load_scene(
        shipped_dir() / "fig1_two_obstacles_kt0.toml").name
