"""``qh-sandbox trace``: the JSON contract, the table, bad arguments (exit 2, one line), the
plot of ``--out``/``--png`` (format by suffix, words, events)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from app.main import main
from tests.conftest import CliRunner
from tests.figure_files import file_format, marker_shape, png_size, svg_groups, svg_root, svg_texts


def test_subprocess_json_fig4(cli: CliRunner) -> None:
    res = cli("trace", "fig4_holonomic_go_round", "--param", "field.k_t", "--range", "0", "2",
              "--steps", "80", "--json")
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("\n") == 1
    doc = json.loads(res.stdout)
    assert doc["parameter"] == "field.k_t" and doc["range"] == [0.0, 2.0]
    kinds = sorted(b["kind"] for b in doc["branches"])
    assert kinds == ["saddle", "saddle", "stable node"]
    for b in doc["branches"]:
        assert b["ends"] in ("bounds", "event", "range", "singular", "lost")
        values = [p["value"] for p in b["points"]]
        assert values == sorted(values) and values[0] == 0.0
        assert all(len(p["position"]) == 2 for p in b["points"])
    (ev,) = doc["events"]
    assert ev["kind"] == "saddle-node" and ev["value"] == pytest.approx(0.6274837, abs=1e-6)
    ended = [doc["branches"][i] for i in ev["branches"]]
    assert all(b["ends"] == "event" for b in ended)
    assert all(math.dist(b["points"][-1]["position"], ev["position"]) < 2e-3 for b in ended)


def test_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["trace", "fig4_holonomic_go_round", "--steps", "40"]) == 0
    out = capsys.readouterr().out
    assert "field.k_t runs from 0 to 2 (40 steps)" in out
    assert "event: saddle-node at field.k_t = 0.62748" in out
    assert "meet and vanish" in out
    assert out.count("stable node") == 1


def test_table_without_events(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["trace", "rankine_half_body", "--param", "field.uniform_speed", "--range",
                 "1", "0.5", "--steps", "10"]) == 0
    out = capsys.readouterr().out
    assert "no events" in out and "the range's end / the range's end" in out


@pytest.mark.parametrize(("args", "says"), [
    (["--param", "robot.max_speed"], "robot.max_speed: not a key of the field"),
    (["--param", "obstacles.7.q"], "not an index below 2"),
    (["--param", "goal.k", "--range", "0", "3"], "goal.k: Input should be greater than 0"),
    (["--range", "1", "1"], "the two ends are equal"),
    (["--range", "0", "nan"], "argument --range: not a finite number"),
    (["--range", "0"], "argument --range: expected 2 arguments"),
    (["--steps", "0"], "argument --steps: must be between 1 and 10000"),
    (["--steps", "100001"], "argument --steps: must be between 1 and 10000"),
    (["--search-every", "0"], "argument --search-every: must be at least 1"),
])
def test_bad_arguments_exit_2_with_one_line(args: list[str], says: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["trace", "fig4_holonomic_go_round", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and says in err, err


def test_bad_scene(cli: CliRunner) -> None:
    res = cli("trace", "no_such_scene")
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "no_such_scene" in res.stderr and "Traceback" not in res.stderr


def test_a_long_trace_needs_allow_long_and_shows_progress(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import trace as cli_trace

    # 10 000 steps of a 2-obstacle scene: 30 000 units, within the limit; 20 000 steps are
    # refused by the 10 000-step cap; a lowered limit stands for a long run
    monkeypatch.setattr(cli_trace, "MAX_TRACE_WORK", 30)
    monkeypatch.setattr(cli_trace, "PROGRESS_MIN_WORK", 30)
    argv = ["trace", "fig4_holonomic_go_round", "--steps", "20", "--json"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--steps: 20 steps x 3 (obstacles + 1) is 60, over the interactive limit of 30; " \
           "add --allow-long" in err and err.count("\n") == 1
    assert main([*argv, "--allow-long"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["steps"] == 20
    assert "trace [" in out.err and "s left" in out.err and "100%" in out.err


# --- the plot (--out, alias --png) ---------------------------------------------------------


def test_out_plots_x_and_y_by_kind_with_the_events_in_words(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "trace.svg"
    assert main(["trace", "fig4_holonomic_go_round", "--steps", "60", "--json", "--out",
                 str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["plot"] == str(out) and file_format(out) == "svg"
    texts = svg_texts(out)
    for words in ("k_t (vortex gain)", "x of the critical point (m)",
                  "y of the critical point (m)", "saddle", "stable node"):
        assert words in texts, words
    assert "field.k_t" not in " ".join(texts), "the key in words, not its path"
    words = " ".join(texts)  # a wrapped legend entry is one <text> a line
    assert "event 1: saddle-node at k_t = 0.6275, (\N{MINUS SIGN}0.507, 0.899): saddle " \
           "and stable node (#0, #2) meet and vanish" in words
    groups = svg_groups(out)
    # every branch drawn in both panels, and the event marked in both
    for i in range(len(doc["branches"])):
        assert f"branch-{i}-x" in groups and f"branch-{i}-y" in groups
    assert {"event-1-x", "event-1-y"} <= set(groups)
    root = svg_root(out)
    assert marker_shape(root, groups["event-1-x"]) == marker_shape(root, groups["event-1-y"])


def test_png_alias_and_formats_follow_the_suffix(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    for name, fmt in (("t.png", "png"), ("t.pdf", "pdf"), ("t", "png")):
        out = tmp_path / name
        assert main(["trace", "fig3_two_obstacles_kt1", "--steps", "20", "--png", str(out),
                     "--dpi", "50"]) == 0
        assert capsys.readouterr().out.endswith(f"plot: {out}\n")
        assert file_format(out) == fmt, name
    from app.cli.trace_figure import DEFAULT_SIZE_IN

    assert png_size(tmp_path / "t.png") == (round(DEFAULT_SIZE_IN[0] * 50),
                                            round(DEFAULT_SIZE_IN[1] * 50))
    assert main(["trace", "fig3_two_obstacles_kt1", "--steps", "20", "--out",
                 str(tmp_path / "d.png")]) == 0
    assert png_size(tmp_path / "d.png")[0] == round(DEFAULT_SIZE_IN[0] * 300), "print dpi"
    capsys.readouterr()
    assert main(["trace", "fig3_two_obstacles_kt1", "--steps", "20", "--out",
                 str(tmp_path / "e.svg")]) == 0
    assert "no events: no two critical points meet in this range" in svg_texts(
        tmp_path / "e.svg")


@pytest.mark.parametrize("name", ["t.jpg", "t.gif", "t.png.txt"])
def test_a_bad_plot_suffix_is_refused_before_the_trace(
        tmp_path: Path, name: str, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import trace as cli_trace

    def no_trace(*a: object, **k: object) -> None:
        raise AssertionError("traced before the suffix was checked")

    monkeypatch.setattr(cli_trace, "trace_critical_points", no_trace)
    for flag in ("--out", "--png"):
        assert main(["trace", "fig4_holonomic_go_round", flag, str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: --out: ") and name in err
    assert not any(tmp_path.iterdir())
