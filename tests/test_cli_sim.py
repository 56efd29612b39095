"""``qh-sandbox simulate`` and ``qh-sandbox basin``: the contract's JSON, CSV, PNG and errors."""

from __future__ import annotations

import csv
import json
import math
import zlib
from pathlib import Path

import numpy as np
import pytest

from app.cli import simulate as cli_sim
from app.main import main
from qhcore import sim
from qhcore.scene import save_scene
from tests.conftest import CliRunner
from tests.figure_files import file_format, png_size, svg_groups, svg_texts
from tests.limit_corners import CORNERS, corner_bounds, corner_id, corner_scene

CONTRACT_KEYS = {"outcome", "time", "final_position", "final_speed", "min_clearance",
                 "collisions", "human"}


def test_simulate_console_script_trapped_scene(tmp_path: Path, cli: CliRunner) -> None:
    out_csv = tmp_path / "run.csv"
    proc = cli("simulate", "fig4_holonomic_trapped_kt0", "--json", "--csv", str(out_csv),
                "--duration", "20")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert set(doc) >= CONTRACT_KEYS
    assert doc["outcome"] == "stuck" and doc["human"] is None and doc["collisions"] == 0
    assert doc["final_position"][0] == 0.0
    assert doc["final_position"][1] == pytest.approx(-0.6407, abs=1e-3)
    with out_csv.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "x", "y", "theta_rad", "phi_rad", "speed", "human_x", "human_y"]
    assert len(rows) - 1 == doc["steps"] + 1  # one row per step plus the start
    assert float(rows[1][0]) == 0.0 and float(rows[-1][0]) == pytest.approx(20.0)


def test_simulate_main_with_overrides(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "fig4_holonomic_trapped_kt0", "--k-t", "0.5", "--dt", "0.02",
                 "--duration", "30", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["outcome"] == "reached_goal" and doc["k_t"] == 0.5 and doc["dt"] == 0.02
    assert doc["final_speed"] < 0.01 * 0.3


def test_simulate_human_scene_reports_the_human(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out_csv = tmp_path / "h.csv"
    assert main(["simulate", "human_walks_back", "--duration", "5", "--json",
                 "--csv", str(out_csv)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["outcome"] == "timeout" and doc["time"] == pytest.approx(5.0)
    h = doc["human"]
    assert {"first_detection_time", "min_distance", "max_distance", "time_in_band",
            "band_fraction", "collisions"} <= set(h)
    assert h["first_detection_time"] == 0.0 and doc["r_min"] == pytest.approx(18.5)
    rows = list(csv.reader(out_csv.open()))
    assert rows[1][6] != "" and float(rows[1][6]) == pytest.approx(-12.0)


def test_basin_json_and_png(tmp_path: Path, cli: CliRunner) -> None:
    png = tmp_path / "basin.png"
    proc = cli("basin", "fig4_holonomic_trapped_kt0", "--resolution", "5", "--duration",
                "20", "--dt", "0.02", "--json", "--png", str(png))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["resolution"] == 5 and len(doc["outcome"]) == 5 and len(doc["outcome"][0]) == 5
    assert sum(doc["counts"].values()) == 25
    assert doc["outcome"][0][2] == "stuck", "the axis start below the obstacles is trapped"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _decode_png(data: bytes) -> np.ndarray:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, size = 8, b"", (0, 0)
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        tag, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        crc = int.from_bytes(data[pos + 8 + n:pos + 12 + n], "big")
        assert zlib.crc32(tag + body) & 0xFFFFFFFF == crc
        if tag == b"IHDR":
            size = (int.from_bytes(body[:4], "big"), int.from_bytes(body[4:8], "big"))
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    w, h = size
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    assert np.all(raw[:, 0] == 0)
    return raw[:, 1:].reshape(h, w, 3)


def test_builtin_png_writer_without_matplotlib(tmp_path: Path) -> None:
    outcome = np.array([[1, 2], [3, 4]], dtype=np.int8)  # [iy][ix], y up
    res = sim.BasinResult(xs=np.array([0.0, 1.0]), ys=np.array([0.0, 1.0]), outcome=outcome,
                          time=np.zeros((2, 2)))
    path = tmp_path / "m.png"
    assert cli_sim.write_outcome_png(path, res, use_matplotlib=False) == "builtin"
    img = _decode_png(path.read_bytes())
    assert img.shape == (400, 400, 3)
    # Row 0 of the image is the top (largest y): outcomes 3 (collision) and 4 (timeout).
    assert img[0, 0].tolist() == cli_sim.OUTCOME_RGB[3].tolist()
    assert img[-1, -1].tolist() == cli_sim.OUTCOME_RGB[2].tolist()
    assert img[-1, 0].tolist() == cli_sim.OUTCOME_RGB[1].tolist()


def test_progress_bar_on_stderr() -> None:
    import io

    buf = io.StringIO()
    bar = cli_sim._Progress(buf, "basin")
    for f in (0.0, 0.5, 0.5, 1.0):
        bar(f)
    text = buf.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n")
    assert "50%" in text and "s left" in text and "100%" in text.rsplit("\r", 1)[1]


def test_errors_are_one_line_naming_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], cli: CliRunner) -> None:
    bare = tmp_path / "no_robot.toml"
    bare.write_text('name = "x"\ndescription = "d"\nbounds = [[0, 0], [1, 1]]\n')
    proc = cli("simulate", str(bare), "--json")
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "robot" in proc.stderr
    cases = [
        (["basin", str(bare), "--json"], "robot"),
        (["basin", "fig4_holonomic_go_round", "--resolution", "1"], "--resolution"),
        (["simulate", "fig4_holonomic_go_round", "--dt", "5", "--duration", "1"], "--dt"),
        (["simulate", "fig4_holonomic_go_round", "--dt", "-1"], "--dt"),
        (["simulate", "no_such_scene", "--json"], "no_such_scene"),
        (["simulate", "fig4_holonomic_go_round", "--csv", str(tmp_path / "no/dir.csv")],
         "--csv"),
    ]
    for argv, key in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and key in err, (argv, err)


def test_simulate_reports_what_the_robot_is_stuck_at(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "fig4_holonomic_trapped_kt0", "--duration", "20", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["stuck_kind"] == "saddle" and doc["goal_miss"] == pytest.approx(1.6407, abs=1e-3)
    assert main(["simulate", "fig4_holonomic_trapped_kt0", "--duration", "20"]) == 0
    assert "(stuck at a saddle, 1.641 from the goal)" in capsys.readouterr().out
    assert main(["simulate", "fig4_holonomic_go_round", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["outcome"] == "reached_goal" and doc["stuck_kind"] is None
    assert doc["goal_miss"] is None


def test_text_names_short_of_goal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from qhcore.scene import resolve_scene, save_scene

    scene = resolve_scene("fig4_holonomic_go_round")
    scene = scene.with_updates(obstacles=[*scene.obstacles, {
        "position": (0.3, 1.0), "q": 0.1, "radius": 0.03, "circulation": 0.0}])
    path = tmp_path / "near_goal.json"
    save_scene(scene, path)
    assert main(["simulate", str(path), "--duration", "40"]) == 0
    assert "(stuck short of the goal, 0.06848 from the goal)" in capsys.readouterr().out


def _noisy_scene_file(tmp_path: Path, seed: int = 0) -> Path:
    from qhcore.scene import resolve_scene, save_scene

    scene = resolve_scene("fig4_holonomic_trapped_kt0")
    assert scene.robot is not None and scene.simulation is not None
    scene = scene.with_updates(
        robot=scene.robot.model_copy(update={"sensor_noise": 0.02}),
        simulation=scene.simulation.model_copy(update={"seed": seed}))
    path = tmp_path / f"noisy{seed}.json"
    save_scene(scene, path)
    return path


def test_simulate_and_basin_honour_the_seed(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    path = str(_noisy_scene_file(tmp_path, seed=4))

    def simulate(seed: int | None) -> dict:
        ns = argparse.Namespace(scene=path, duration=8.0, dt=0.02, k_t=None, json=True,
                                csv=None, seed=seed)
        assert cli_sim.run_simulate(ns) == 0
        return json.loads(capsys.readouterr().out)

    a, b, c = simulate(None), simulate(4), simulate(5)
    assert a["seed"] == 4 and c["seed"] == 5
    assert a["final_position"] == b["final_position"] != c["final_position"]

    def basin(seed: int | None) -> dict:
        ns = argparse.Namespace(scene=path, resolution=3, duration=4.0, dt=0.02, k_t=None,
                                json=True, png=None, seed=seed)
        assert cli_sim.run_basin(ns) == 0
        return json.loads(capsys.readouterr().out)

    ba, bc = basin(None), basin(5)
    assert ba["seed"] == 4 and bc["seed"] == 5 and ba["time"] == basin(4)["time"]
    # From the command line: --seed N, an integer in [0, 2^63), or a one-line error.
    assert main(["simulate", path, "--duration", "2", "--seed", "12", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["seed"] == 12
    assert main(["basin", path, "--resolution", "2", "--duration", "1", "--seed", "-1"]) == 2
    assert "argument --seed: must be between 0" in capsys.readouterr().err


# -- limits ----------------------------------------------------------------------------


@pytest.mark.parametrize("corner", CORNERS, ids=corner_id)
def test_every_corner_of_the_bounds_limits_simulates(
        corner: tuple[str, int, int], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "corner.json"
    save_scene(corner_scene(corner_bounds(*corner), car=corner[2] != 0), path)
    assert main(["simulate", str(path), "--json"]) == 0, capsys.readouterr().err
    doc = json.loads(capsys.readouterr().out)
    assert doc["steps"] > 0 and all(math.isfinite(v) for v in doc["final_position"])
    assert main(["basin", str(path), "--resolution", "3", "--duration", "0.1", "--json"]) == 0
    assert sum(json.loads(capsys.readouterr().out)["counts"].values()) == 9


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        # 10^7 steps: 20 minutes here, and once 4 GB of trajectory
        (["simulate", "fig4_holonomic_go_round", "--duration", "1e5"],
         "--duration/--dt: 100000 s in steps of 0.01 s is 1e+07 steps, over the interactive "
         "limit of 100000; add --allow-long"),
        (["basin", "fig4_holonomic_go_round", "--resolution", "201"],
         "--resolution: 201 starts per side, over the interactive limit of 200; add "
         "--allow-long"),
        (["basin", "fig4_holonomic_go_round", "--resolution", "200", "--duration", "1000"],
         "--resolution/--duration: 200 x 200 starts x 100000 steps x 3 (obstacles + 1) is "
         "1.2e+10, over the interactive limit of 1e+09; add --allow-long"),
        # the hard caps hold with the flag too
        (["simulate", "fig4_holonomic_go_round", "--duration", "1e6", "--allow-long"],
         "--duration/--dt: 1e+06 s in steps of 0.01 s is 1e+08 steps, over the limit of "
         "1e+07"),
        (["basin", "fig4_holonomic_go_round", "--resolution", "1001", "--allow-long"],
         "--resolution: must be between 2 and 1000, got 1001"),
    ],
)
def test_runs_over_the_limits_are_refused_in_one_line(
        argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1, err


def test_allow_long_runs_past_the_limit_with_progress_and_time_left(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    # the limit and the bar's threshold lowered, so a short run stands for a long one
    monkeypatch.setattr(cli_sim, "MAX_RUN_STEPS", 100)
    monkeypatch.setattr(cli_sim, "PROGRESS_MIN_STEPS", 100)
    monkeypatch.setattr(sim, "PROGRESS_STEPS", 50)
    argv = ["simulate", "fig4_holonomic_trapped_kt0", "--duration", "4", "--json"]
    assert main(argv) == 2
    assert "over the interactive limit of 100; add --allow-long" in capsys.readouterr().err
    assert main([*argv, "--allow-long"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["steps"] == 400
    assert "simulate [" in out.err and "s left" in out.err and out.err.endswith("\n")
    assert "100%" in out.err.rsplit("\r", 1)[1]


def test_outputs_that_are_folders_are_refused_before_the_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # ``--png DIR`` once wrote DIR.png silently (matplotlib adds the suffix)
    assert main(["basin", "fig4_holonomic_go_round", "--resolution", "3", "--png",
                 str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"--png: {tmp_path} is a folder" in err and err.count("\n") == 1
    assert not tmp_path.with_name(tmp_path.name + ".png").exists()
    assert main(["simulate", "fig4_holonomic_go_round", "--csv", str(tmp_path)]) == 2
    assert f"--csv: {tmp_path} is a folder" in capsys.readouterr().err
    # a name without .png is written as given, still a PNG
    plot = tmp_path / "map"
    assert main(["basin", "fig4_holonomic_go_round", "--resolution", "3", "--duration", "1",
                 "--png", str(plot)]) == 0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- the basin map's plot ------------------------------------------------------------------


def test_basin_map_draws_the_bodies_and_the_goal_and_says_outcomes_in_words(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "basin.svg"
    assert main(["basin", "fig4_holonomic_trapped_kt0", "--resolution", "9", "--duration",
                 "20", "--dt", "0.02", "--json", "--png", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["png"] == str(out) and doc["png_writer"] == "matplotlib"
    assert file_format(out) == "svg"
    groups = svg_groups(out)
    assert {"obstacle-0", "obstacle-1", "goal", "goal-circle"} <= set(groups)
    assert b"<image" in out.read_bytes(), "the outcome cells"
    texts = svg_texts(out)
    counts = doc["counts"]
    assert f"reached the goal ({counts['reached_goal']} starts)" in texts
    assert f"stuck ({counts['stuck']} starts)" in texts and counts["stuck"] > 0
    for words in ("x (m)", "y (m)", "obstacle (square, true size)",
                  "goal (diamond) and arrival circle (r = 0.05 m)"):
        assert words in texts, words
    joined = " ".join(texts)
    assert "reached_goal" not in joined and "Outcome by start position" in joined
    assert "hatch-stuck" in groups, "stuck cells are hatched: the map reads in greyscale"


def test_basin_png_shows_the_bodies_and_the_goal_at_their_places(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from app.cli import plot_style as ps
    from app.cli.basin_figure import draw_basin
    from app.cli.plot_files import new_figure, require_matplotlib, style
    from qhcore.scene import resolve_scene

    scene = resolve_scene("fig4_holonomic_go_round")
    res = sim.basin_map(sim.build_world(scene), 7, 30.0, 0.05)
    require_matplotlib("test")
    with style():
        fig = new_figure((5.0, 5.0), 100)
        ax = draw_basin(fig, res, scene)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        img = np.asarray(canvas.buffer_rgba())[..., :3]

    def pixel(x: float, y: float) -> list[int]:
        px, py = ax.transData.transform((x, y))
        return img[img.shape[0] - 1 - round(py), round(px)].tolist()

    for ob in scene.obstacles:  # the squares are black at their centres
        assert pixel(*ob.position) == [0, 0, 0]
    assert pixel(0.0, 1.0) == [255, 255, 255], "the goal's white diamond"
    # a start far from everything shows its outcome's colour
    green = [int(ps.OUTCOME_STYLE["reached_goal"].colour[i:i + 2], 16) for i in (1, 3, 5)]
    i = int(np.argmin(np.abs(res.xs - 1.0)))
    j = int(np.argmin(np.abs(res.ys + 1.5)))
    assert res.outcome[j, i] == sim.REACHED_GOAL
    assert pixel(float(res.xs[i]), float(res.ys[j])) == green


def test_builtin_writer_draws_the_bodies_and_the_goal(tmp_path: Path) -> None:
    from qhcore.scene import resolve_scene

    scene = resolve_scene("fig4_holonomic_go_round")
    res = sim.basin_map(sim.build_world(scene), 41, 0.02, 0.02)
    path = tmp_path / "m.png"
    assert cli_sim.write_outcome_png(path, res, use_matplotlib=False, scene=scene) == "builtin"
    img = _decode_png(path.read_bytes())
    scale = img.shape[1] // 41
    x0, dx = res.xs[0], res.xs[1] - res.xs[0]
    y1, dy = res.ys[-1], res.ys[1] - res.ys[0]

    def pixel(x: float, y: float) -> list[int]:
        col = int(((x - x0) / dx + 0.5) * scale)
        row = int(((y1 - y) / dy + 0.5) * scale)
        return img[row, col].tolist()

    for ob in scene.obstacles:
        assert pixel(*ob.position) == [0, 0, 0]
    assert pixel(0.0, 1.0) == [255, 255, 255]  # the diamond's white inside ...
    assert [0, 0, 0] in [pixel(0.0 + d, 1.0) for d in np.linspace(0.04, 0.12, 9)]  # ... edge
    assert pixel(1.2, -1.6) == cli_sim.OUTCOME_RGB[res.outcome[2, 38]].tolist()


def test_basin_plot_formats_and_print_resolution(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    base = ["basin", "fig4_holonomic_go_round", "--resolution", "3", "--duration", "1"]
    assert main([*base, "--png", str(tmp_path / "b.pdf")]) == 0
    assert file_format(tmp_path / "b.pdf") == "pdf"
    assert main([*base, "--png", str(tmp_path / "b.png")]) == 0
    from app.cli.basin_figure import default_size
    from qhcore.scene import resolve_scene

    width_in = default_size(sim.basin_map(sim.build_world(resolve_scene(
        "fig4_holonomic_go_round")), 3, 1.0, 0.01))[0]
    assert png_size(tmp_path / "b.png")[0] == round(width_in * 300), "300 dpi by default"
    assert main([*base, "--png", str(tmp_path / "c.png"), "--dpi", "80"]) == 0
    assert png_size(tmp_path / "c.png")[0] == 480
    capsys.readouterr()


@pytest.mark.parametrize("name", ["b.jpg", "b.tiff", "b.svg.gz"])
def test_a_bad_basin_plot_suffix_is_refused_before_the_run(
        tmp_path: Path, name: str, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    def no_run(*a: object, **k: object) -> None:
        raise AssertionError("the map ran before the suffix was checked")

    monkeypatch.setattr(sim, "basin_map", no_run)
    assert main(["basin", "fig4_holonomic_go_round", "--resolution", "3", "--png",
                 str(tmp_path / name)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --png: ") and name in err
    assert ".png, .pdf or .svg" in err and not any(tmp_path.iterdir())
