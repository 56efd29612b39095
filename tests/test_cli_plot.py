"""``qh-sandbox plot`` and ``qh-sandbox figures``: real files of the suffix's format, sizes in
pixels, one-line errors before any work, labels in words, markers that differ in shape,
the simulated path where ``simulate`` says it ends, every paper figure, no cut labels."""

from __future__ import annotations

import csv
import json
import shlex
import sys
from pathlib import Path
from typing import Any

import pytest

from app.cli import figures as cli_figures
from app.cli import plot as cli_plot
from app.cli.common import load_cli_scene
from app.cli.main import build_parser
from app.cli.plot_files import clipped_texts, new_figure, require_matplotlib, style
from app.main import main
from tests.conftest import CliRunner
from tests.figure_files import (
    file_format,
    marker_shape,
    path_vertices,
    png_size,
    svg_groups,
    svg_root,
    svg_texts,
    svg_to_data,
)

pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[1]
MINUS = "\N{MINUS SIGN}"


@pytest.mark.parametrize("suffix", [".png", ".pdf", ".svg", ".PNG"])
def test_each_suffix_gives_a_real_file_of_that_format(
        tmp_path: Path, suffix: str, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / f"scene{suffix}"
    assert main(["plot", "fig1_two_obstacles_kt0", "--out", str(out), "--size", "4", "3",
                 "--dpi", "50", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert file_format(out) == suffix[1:].lower() == doc["format"]
    if doc["format"] == "png":
        assert png_size(out) == (200, 150) == tuple(doc["pixels"])


def test_png_pixels_are_size_times_dpi_and_print_resolution_by_default(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "a.png"
    assert main(["plot", "rankine_oval", "--out", str(out), "--size", "3.5", "2.5",
                 "--dpi", "120", "--no-streamlines"]) == 0
    assert png_size(out) == (420, 300)
    assert capsys.readouterr().out == f"wrote {out} (png, 420 x 300 px at 120 dpi)\n"
    assert main(["plot", "rankine_oval", "--out", str(out), "--size", "2", "1.5",
                 "--no-streamlines"]) == 0
    assert png_size(out) == (600, 450), "300 dpi unless told otherwise"


@pytest.mark.parametrize("name", ["fig.jpg", "fig.txt", "fig.png.bak", "fig.eps"])
def test_a_bad_suffix_is_one_line_naming_out_before_any_work(
        tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    def no_work(*a: Any, **k: Any) -> Any:
        raise AssertionError("work started before the suffix was checked")

    monkeypatch.setattr(cli_plot, "load_cli_scene", no_work)
    monkeypatch.setattr(cli_plot, "find_critical_points", no_work)
    out = tmp_path / name
    assert main(["plot", "fig1_two_obstacles_kt0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --out: ") and str(out) in err
    assert ".png, .pdf or .svg" in err
    assert not out.exists()


def test_bad_suffix_through_the_console_script(tmp_path: Path, cli: CliRunner) -> None:
    proc = cli("plot", "fig1_two_obstacles_kt0", "--out", str(tmp_path / "x.jpeg"))
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "--out" in proc.stderr and ".jpeg" in proc.stderr


@pytest.mark.parametrize(("args", "says"), [
    (["rankine_oval", "--simulate"], "robot"),
    (["fig1_two_obstacles_kt0", "--dpi", "5"], "--dpi"),
    (["fig1_two_obstacles_kt0", "--size", "100", "4"], "--size"),
    (["fig1_two_obstacles_kt0", "--size", "30", "30", "--dpi", "1200"], "--size/--dpi"),
    (["fig1_two_obstacles_kt0", "--view", "1", "0", "0", "1"], "--view"),
    (["fig1_two_obstacles_kt0", "--surface", "height"], "--surface"),
    (["no_such_scene"], "no_such_scene"),
])
def test_bad_arguments_are_one_line_and_write_nothing(
        tmp_path: Path, args: list[str], says: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.png"
    assert main(["plot", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err, err
    assert not out.exists()


def test_out_in_a_missing_folder_or_a_folder(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", "rankine_oval", "--out", str(tmp_path / "no" / "x.png")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert main(["plot", "rankine_oval", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_without_matplotlib_the_plot_commands_name_the_extra(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # the import fails
    want = "needs the 'study' extra (missing: matplotlib): pip install 'qh-sandbox[study]'\n"
    assert main(["plot", "rankine_oval", "--out", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err == "error: plot " + want
    assert main(["figures", "--out", str(tmp_path / "f")]) == 2
    assert capsys.readouterr().err == "error: figures " + want
    assert main(["trace", "rankine_oval", "--steps", "2", "--out", str(tmp_path / "t.svg")]) == 2
    assert capsys.readouterr().err == "error: trace --out " + want
    assert main(["basin", "fig4_holonomic_go_round", "--resolution", "2", "--png",
                 str(tmp_path / "b.pdf")]) == 2
    assert "basin --png (a .pdf file) " + want in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_labels_in_words_and_kinds_with_distinct_markers(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "f4.svg"
    assert main(["plot", "fig4_holonomic_go_round", "--out", str(out), "--json",
                 "--dpi", "72"]) == 0
    doc = json.loads(capsys.readouterr().out)
    texts = svg_texts(out)
    for words in ("x (m)", "y (m)", "potential Φ (m²/s)", "saddle", "stable node",
                  "obstacle (square, true size)", "goal (diamond) and arrival circle (r = 0.05 m)",
                  "sensor range (0.9 m)", "streamline (direction of motion)"):
        assert words in texts, words
    # every critical point analyze finds is drawn and labelled with its kind and position
    kinds = [cp["kind"] for cp in doc["critical_points"]]
    assert sorted(kinds) == ["saddle", "saddle", "stable node"]
    assert f"({MINUS}0.293, 1.032)" in texts
    groups = svg_groups(out)
    root = svg_root(out)
    saddle = marker_shape(root, groups["critical-0-saddle"])
    node = marker_shape(root, groups["critical-2-stable-node"])
    assert saddle and node and saddle != node, "the kinds differ in shape, not only colour"
    assert marker_shape(root, groups["critical-1-saddle"]) == saddle
    for gid in ("obstacle-0", "obstacle-1", "goal", "goal-circle", "robot", "sensor-range",
                "streamlines", "surface"):
        assert gid in groups, gid


def test_log_speed_and_no_surface(tmp_path: Path) -> None:
    out = tmp_path / "s.svg"
    assert main(["plot", "fig3_two_obstacles_kt1", "--surface", "log_speed", "--out",
                 str(out), "--dpi", "72"]) == 0
    assert "log₁₀ speed |v| (|v| in m/s)" in svg_texts(out)
    assert main(["plot", "fig6_car_follows_human", "--surface", "none", "--no-streamlines",
                 "--no-critical-points", "--out", str(out), "--dpi", "72"]) == 0
    texts = svg_texts(out)
    assert not any("potential" in t or "speed |v|" in t for t in texts)
    assert "saddle" not in texts
    for words in ("human", "follow distance (10 m)", "safety distance (5 m)",
                  "human's planned path (waypoints)", "car: body and wheels (true size)"):
        assert words in texts, words
    groups = svg_groups(out)
    assert {"human", "human-follow", "human-safety", "human-waypoints", "robot-body",
            "search-point"} <= set(groups)
    assert "surface" not in groups and "streamlines" not in groups


def test_close_up_view_compares_the_saddle_at_another_k_t(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "f3.svg"
    assert main(["plot", "fig3_two_obstacles_kt1", "--view", "-0.012", "-0.012", "0.012",
                 "0.008", "--compare-k-t", "0", "--origin-lines", "--out", str(out),
                 "--json", "--dpi", "72"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (cp,) = doc["critical_points"]  # only the one saddle near the gap is in the view
    assert cp["kind"] == "saddle"
    assert cp["position"] == pytest.approx([0.00249, -0.00249], abs=2e-5)  # the paper's
    texts = svg_texts(out)
    assert f"(0.00249, {MINUS}0.00250)" in texts
    assert f"(0, {MINUS}0.00499)" in texts  # k_t = 0: (0, 1 - sqrt(1.01))
    assert "saddle at k_t = 0 (hollow)" in texts and "saddle at k_t = 1" in texts
    groups = svg_groups(out)
    assert "compare-0-saddle" in groups and "line-x0" in groups
    assert "obstacle (disc, true size)" not in texts, "the bodies are outside the view"


def test_simulate_draws_the_path_that_ends_where_simulate_says(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    steps = tmp_path / "run.csv"
    assert main(["simulate", "fig4_holonomic_go_round", "--json", "--csv", str(steps)]) == 0
    sim_doc = json.loads(capsys.readouterr().out)
    rows = list(csv.DictReader(steps.open()))
    out = tmp_path / "run.svg"
    assert main(["plot", "fig4_holonomic_go_round", "--simulate", "--out", str(out),
                 "--json", "--dpi", "72"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["simulation"]["final_position"] == sim_doc["final_position"]
    assert doc["simulation"]["outcome"] == sim_doc["outcome"] == "reached_goal"
    groups = svg_groups(out)
    box = path_vertices(groups["axes-background"])
    path = path_vertices(groups["robot-path"])
    start = svg_to_data(path[0], box, doc["view"])
    end = svg_to_data(path[-1], box, doc["view"])
    tol = 0.005 * 3.5  # half a percent of the view
    assert start == pytest.approx([0.0, -1.5], abs=tol)  # the scene's robot.position
    assert end == pytest.approx(sim_doc["final_position"], abs=tol)
    # time marks every 2 s, labelled, on the path
    assert doc["time_marks"] == [2.0, 4.0, 6.0, 8.0, 10.0]
    texts = svg_texts(out)
    assert {"2 s", "4 s", "6 s", "8 s", "10 s"} <= set(texts)
    assert "robot at the end (t = 11.4 s)" in texts and "robot's path" in texts
    assert "robot-end" in groups
    # each dot sits where simulate's CSV has the robot at that time
    dots = [(float(u.get("x", "nan")), float(u.get("y", "nan")))
            for u in groups["robot-path-time-marks"].iter() if u.tag.endswith("use")]
    assert len(dots) == 5
    for t, dot in zip(doc["time_marks"], dots, strict=True):
        row = next(r for r in rows if float(r["t"]) >= t - 1e-9)
        at = svg_to_data(dot, box, doc["view"])
        assert at == pytest.approx([float(row["x"]), float(row["y"])], abs=tol), t


def test_simulate_a_human_scene_draws_both_walks(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "h.svg"
    assert main(["plot", "human_walks_back", "--simulate", "--duration", "30", "--out",
                 str(out), "--json", "--dpi", "72"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["simulation"]["human"] is not None
    groups = svg_groups(out)
    assert {"robot-path", "human-path", "human-path-time-marks", "robot-end-body"} <= set(
        groups)
    assert "car's path" in svg_texts(out)


# --- figures ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def all_figures(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("figs") / "figures"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["figures", "--out", str(out), "--dpi", "40", "--json"]) == 0
    return out, json.loads(buf.getvalue())


def test_figures_writes_every_figure(all_figures: tuple[Path, dict[str, Any]]) -> None:
    out, doc = all_figures
    names = [f["name"] for f in doc["figures"]]
    assert names == list(cli_figures.NAMES)
    assert {"fig1_velocity_commands", "fig2_harmonic_potential", "fig3_saddle_close_up_kt1",
            "fig4_holonomic_frames", "fig5_human_following_task", "fig6_car_frames",
            "trace_kt_default_scene"} == set(names)
    assert [f["figure"] for f in doc["figures"][:6]] == [f"Fig. {i}" for i in range(1, 7)]
    for f in doc["figures"]:
        path = Path(f["file"])
        assert path == out / f"{f['name']}.png" and file_format(path) == "png"
        assert f["caption"] and f["command"].startswith("qh-sandbox ")
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{n}.png" for n in names)
    spec = {f.name: f for f in cli_figures.FIGURES}
    w, h = spec["fig4_holonomic_frames"].size_in
    assert png_size(out / "fig4_holonomic_frames.png") == (round(w * 40), round(h * 40))


def test_figures_prints_what_it_wrote_and_takes_a_format(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["figures", "--out", str(tmp_path / "f"), "--format", "svg", "--only",
                 "fig2_harmonic_potential", "--only", "trace_kt_default_scene",
                 "--dpi", "50"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"wrote {tmp_path / 'f' / 'fig2_harmonic_potential.svg'} (Fig. 2)",
                     f"wrote {tmp_path / 'f' / 'trace_kt_default_scene.svg'} (k_t trace)"]
    fig2 = tmp_path / "f" / "fig2_harmonic_potential.svg"
    assert file_format(fig2) == "svg" and "saddle" in svg_texts(fig2)
    trace = svg_texts(tmp_path / "f" / "trace_kt_default_scene.svg")
    assert "k_t (vortex gain)" in trace
    assert main(["figures", "--out", str(tmp_path / "f"), "--format", "jpg"]) == 2
    assert "--format" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main(["figures", "--out", str(tmp_path / "file")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_the_listed_command_makes_the_same_file(
        all_figures: tuple[Path, dict[str, Any]], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out, doc = all_figures
    by_name = {f["name"]: f for f in doc["figures"]}
    for name in ("fig3_saddle_close_up_kt1", "fig1_velocity_commands"):
        argv = shlex.split(by_name[name]["command"])
        assert argv[0] == "qh-sandbox" and "--dpi" in argv
        i = argv.index("--out")
        again = tmp_path / name
        argv[i + 1] = str(again / f"{name}.png" if argv[1] == "plot" else again)
        if argv[1] == "plot":
            again.mkdir()
        assert main(argv[1:]) == 0
        capsys.readouterr()
        assert (again / f"{name}.png").read_bytes() == (out / f"{name}.png").read_bytes()


@pytest.mark.parametrize("fig", cli_figures.FIGURES, ids=lambda f: f.name)
def test_no_figure_cuts_a_label(fig: cli_figures.PaperFigure) -> None:
    require_matplotlib("test")
    with style():
        if fig.draw is not None:
            mfig = new_figure(fig.size_in, 72)
            fig.draw(mfig)
        else:
            args = build_parser().parse_args([*fig.command, "--out", "x.png"])
            if fig.command[0] == "plot":
                scene = load_cli_scene(args.scene)
                opts = cli_plot.options_from_args(args, scene)
                mfig = new_figure((cli_plot.DEFAULT_WIDTH_IN, 5.0), 72)
                cli_plot.draw_scene_plot(mfig, scene, opts, fit=True)
            else:
                from app.cli.trace_figure import DEFAULT_SIZE_IN, draw_trace, trace_title
                from qhcore.continuation import trace_critical_points

                scene = load_cli_scene(args.scene)
                trace = trace_critical_points(scene, args.param, tuple(args.range), 60)
                mfig = new_figure(DEFAULT_SIZE_IN, 72)
                draw_trace(mfig, trace, trace_title(scene.name, trace))
        assert clipped_texts(mfig) == []


def test_the_cut_label_check_can_fail() -> None:
    require_matplotlib("test")
    with style():
        fig = new_figure((3.0, 2.0), 72)
        ax = fig.add_subplot()
        ax.plot([0, 1], [0, 1], label="a label far too long to fit in three inches of width")
        fig.legend(loc="outside lower center", ncols=3)
        ax.set_title("a title that is much much much much much much too long for the figure")
        assert len(clipped_texts(fig)) >= 1


def test_the_gallery_shows_every_figure_with_its_command() -> None:
    page = (ROOT / "docs" / "gallery.md").read_text(encoding="utf-8")
    for fig in cli_figures.FIGURES:
        png = ROOT / "docs" / "figures" / f"{fig.name}.png"
        assert f"figures/{fig.name}.png" in page, fig.name
        assert file_format(png) == "png"
        if fig.draw is not None:  # the web copies are at 150 dpi
            w, h = fig.size_in
            assert png_size(png) == (round(w * 150), round(h * 150)), fig.name
        command = cli_figures.command_line(fig, Path("docs/figures") / f"{fig.name}.png",
                                           "png", 150, Path("docs/figures"))
        assert command in page, command
    assert "qh-sandbox figures --out docs/figures --dpi 150" in page
