"""The command line's own argument checks: one line on stderr naming the argument, exit 2."""

from __future__ import annotations

import pytest

from app.main import main


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--port", "99999"], "argument --port: must be between 1 and 65535"),
        (["serve", "--port", "http"], "argument --port: not a port number"),
        (["analyze", "fig1_two_obstacles_kt0", "--k-t", "1e300"], "argument --k-t: out of range"),
        (["analyze", "fig1_two_obstacles_kt0", "--k-t", "nan"], "argument --k-t: not a finite"),
        (["simulate", "fig4_holonomic_go_round", "--dt", "-1"], "argument --dt: must be positive"),
        (["analyze", "no_such_scene"], "no_such_scene: <file>: no such scene file"),
        (["frobnicate"], "unrecognized arguments: frobnicate"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err, err
    assert err.count("\n") == 1, err
