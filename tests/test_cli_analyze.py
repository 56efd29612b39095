"""``qh-sandbox analyze``: the JSON contract, the table, --k-t, bad scenes (exit 2)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from app.main import main
from qhcore.critical import KINDS
from qhcore.scene import list_static_scenes, load_scene, save_scene
from tests.conftest import CliRunner
from tests.limit_corners import CORNERS, corner_bounds, corner_id, corner_scene

MY_SCENES = ["fig1_two_obstacles_kt0", "fig3_two_obstacles_kt1", "rankine_half_body",
             "rankine_oval", "cylinder_circulation"]


def analyze_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict[str, Any]:
    assert main(["analyze", *args, "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # exactly one JSON document on one line
    doc: dict[str, Any] = json.loads(out)
    return doc


def test_subprocess_json_fig1(cli: CliRunner) -> None:
    res = cli("analyze", "fig1_two_obstacles_kt0", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert list(doc) == ["critical_points", "provenance"]  # no robot: no sensed points
    (cp,) = doc["critical_points"]
    assert cp["kind"] == "saddle"
    x, y = cp["position"]
    assert abs(x) < 1e-12 and y == pytest.approx(1 - math.sqrt(1.01), abs=1e-9)
    lo, hi = cp["eigenvalues"]
    assert isinstance(lo, float) and lo < 0 < hi


def test_main_json_fig3(capsys: pytest.CaptureFixture[str]) -> None:
    doc = analyze_json(capsys, "fig3_two_obstacles_kt1")
    near = [cp for cp in doc["critical_points"]
            if math.dist(cp["position"], (0.00249, -0.00249)) < 1e-4]
    assert len(near) == 1 and near[0]["kind"] == "saddle"
    assert near[0]["position"] == pytest.approx([0.00249068, -0.00249687], abs=1e-8)


def test_k_t_override_moves_the_saddle(capsys: pytest.CaptureFixture[str]) -> None:
    doc = analyze_json(capsys, "fig1_two_obstacles_kt0", "--k-t", "1")
    assert any(math.dist(cp["position"], (0.00249068, -0.00249687)) < 1e-7
               for cp in doc["critical_points"])
    doc0 = analyze_json(capsys, "fig3_two_obstacles_kt1", "--k-t", "0")
    assert [cp["position"][0] for cp in doc0["critical_points"]] == pytest.approx([0.0],
                                                                                  abs=1e-12)


def test_scene_by_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "half.toml"
    p.write_text('name = "h"\nbounds = [[-2, -2], [2, 2]]\n[field]\nuniform_speed = 2.0\n'
                 '[[obstacles]]\nposition = [0, 0]\nq = 0.5\nradius = 0.01\n')
    doc = analyze_json(capsys, str(p))
    (cp,) = doc["critical_points"]
    assert cp["position"] == pytest.approx([-0.25, 0.0], abs=1e-12)


def test_table_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["analyze", "rankine_oval"]) == 0
    out = capsys.readouterr().out
    assert "saddle" in out and "-0.866025404" in out and "0.866025404" in out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)


def test_table_subprocess_marks_points_inside_bodies(cli: CliRunner) -> None:
    res = cli("analyze", "cylinder_circulation")
    assert res.returncode == 0, res.stderr
    assert "inside an obstacle body" in res.stdout


@pytest.mark.parametrize("args", [
    ["analyze", "no_such_scene", "--json"],
    ["analyze", "/nonexistent/dir/scene.toml"],
    ["analyze", "fig1_two_obstacles_kt0", "--k-t", "nan"],
])
def test_bad_arguments_exit_2_with_one_line(args: list[str], cli: CliRunner) -> None:
    res = cli(*args)
    assert res.returncode == 2
    assert res.stdout == ""
    assert res.stderr.strip().count("\n") == 0 and res.stderr.startswith("error:")


def test_bad_key_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('name = "b"\nbounds = [[0, 0], [1, 1]]\n[[obstacles]]\nposition = [0.5, 0.5]\n'
                 'strength = 2\n')
    assert main(["analyze", str(p), "--json"]) == 2
    err = capsys.readouterr()
    assert err.out == "" and "obstacles[0].strength" in err.err and err.err.count("\n") == 1


@pytest.mark.parametrize("path", list_static_scenes(), ids=lambda p: p.stem)
def test_every_static_scene_analyzes(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = load_scene(path)
    doc = analyze_json(capsys, str(path))
    (x0, y0), (x1, y1) = scene.bounds
    for cp in doc["critical_points"]:
        assert cp["kind"] in KINDS
        x, y = cp["position"]
        assert x0 <= x <= x1 and y0 <= y <= y1
        assert len(cp["eigenvalues"]) == 2


def test_my_scenes_have_descriptions_and_the_numbers_they_state(
        capsys: pytest.CaptureFixture[str]) -> None:
    expected = {
        "fig1_two_obstacles_kt0": [(0.0, -0.004987562)],
        "fig3_two_obstacles_kt1": [(0.00249068, -0.00249687), (-0.40249068, 1.20249687)],
        "rankine_half_body": [(-0.25, 0.0)],
        "rankine_oval": [(-0.5 * math.sqrt(3), 0.0), (0.5 * math.sqrt(3), 0.0)],
        "cylinder_circulation": [(0.4332, 0.2496), (-0.4332, 0.2496)],
    }
    for name in MY_SCENES:
        scene = load_scene(next(p for p in list_static_scenes() if p.stem == name))
        assert len(scene.description) > 200 and scene.robot is None
        doc = analyze_json(capsys, name)
        outside = [cp for cp in doc["critical_points"] if not cp["inside_obstacle"]]
        assert len(outside) == len(expected[name]), name
        for xy in expected[name]:
            assert any(math.dist(cp["position"], xy) < 1e-4 for cp in outside), (name, xy)
            assert all(cp["kind"] == "saddle" for cp in outside)


def test_robot_scenes_add_the_robots_field(capsys: pytest.CaptureFixture[str]) -> None:
    doc = analyze_json(capsys, "fig4_holonomic_go_round")
    assert list(doc) == ["critical_points", "sensed_critical_points", "provenance"]
    sensed = doc["sensed_critical_points"]
    assert all(set(r) == set(doc["critical_points"][0]) | {"trap"} for r in sensed)
    stable = [r for r in sensed if r["kind"] == "stable node"]
    assert len(stable) == 1 and stable[0]["position"] == pytest.approx([0.0, 1.0], abs=1e-12)
    assert not any(r["trap"] for r in sensed)
    # The scene's own field has its stable node 0.3 away (the robot does not see it all).
    (own,) = [r for r in doc["critical_points"] if r["kind"] == "stable node"]
    assert math.dist(own["position"], (0.0, 1.0)) > 0.25


def test_table_prints_the_robots_field_and_its_traps(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from qhcore.scene import save_scene
    from tests.test_sensed import wall_scene

    path = tmp_path / "wall.json"
    save_scene(wall_scene(), path)
    assert main(["analyze", str(path)]) == 0
    text = capsys.readouterr().out
    assert "the robot's field" in text
    (line,) = [ln for ln in text.splitlines() if "TRAP" in ln]
    assert "stable node" in line and "-0.79" in line
    doc = analyze_json(capsys, str(path))
    assert [r["trap"] for r in doc["sensed_critical_points"]].count(True) == 1


@pytest.mark.parametrize("corner", CORNERS, ids=corner_id)
def test_every_corner_of_the_bounds_limits_analyzes(
        corner: tuple[str, int, int], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Scenes at the limits' corners (smallest, largest, aspect 100 both ways, far from
    the origin): every critical point found lies inside the bounds and is classified."""
    bounds = corner_bounds(*corner)
    path = tmp_path / "corner.json"
    save_scene(corner_scene(bounds, car=corner[2] != 0), path)
    doc = analyze_json(capsys, str(path))
    (x0, y0), (x1, y1) = bounds
    for cp in [*doc["critical_points"], *doc["sensed_critical_points"]]:
        x, y = cp["position"]
        assert x0 <= x <= x1 and y0 <= y <= y1 and cp["kind"] in KINDS
