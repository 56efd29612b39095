"""``qh-sandbox trace``: the JSON contract, the table, bad arguments (exit 2, one line)."""

from __future__ import annotations

import json
import math

import pytest

from app.main import main
from tests.conftest import CliRunner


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
