"""examples/: every script runs (as a user runs it, from another folder) and prints what
its docstring promises, checked against the paper and closed forms."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run(name: str, tmp_path: Path) -> str:
    proc = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_every_example_is_tested() -> None:
    tested = {"saddles.py", "trace_k_t.py", "many_robots.py", "small_study.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_saddles_of_the_paper(tmp_path: Path) -> None:
    out = run("saddles.py", tmp_path)
    # k_t = 0: one saddle at (0, 1 - sqrt(1.01)) (the paper: 0.004987562112, goal mirrored).
    assert f"k_t = 0: saddle at (0.000000000000, {1 - math.sqrt(1.01):.12f})" in out
    assert "-0.004987562112" in out and out.count("k_t = 0:") == 1
    # k_t = 1, both vortices counter-clockwise: off the axis, about (0.00249, -0.00249).
    m = re.search(r"k_t = 1: saddle at \((\S+), (\S+)\)", out)
    assert m is not None
    assert float(m.group(1)) == pytest.approx(0.00249, abs=2e-5)
    assert float(m.group(2)) == pytest.approx(-0.00249, abs=2e-5)


def test_trace_of_k_t(tmp_path: Path) -> None:
    out = run("trace_k_t.py", tmp_path)
    # The fold near k_t = 0.63 (docs/design.md): the off-axis saddle meets the goal's node.
    event = re.search(r"event: saddle-node at k_t = (\S+), .*: branches \[(\d+), (\d+)\] vanish",
                      out)
    assert event is not None and float(event.group(1)) == pytest.approx(0.6275, abs=1e-4)
    kinds = {int(i): k for i, k in re.findall(r"branch (\d+): ([a-z ]+),", out)}
    assert sorted(kinds[int(event.group(j))] for j in (2, 3)) == ["saddle", "stable node"]


def test_many_robots_and_their_outcomes(tmp_path: Path) -> None:
    out = run("many_robots.py", tmp_path)
    lines = out.splitlines()
    assert len(lines) == 6
    axis = next(line for line in lines if line.startswith("start (+0.0, -1.5)"))
    # The saddle in front of the obstacles at about (0, -0.64) (docs/design.md).
    assert "stuck (at a saddle)" in axis and re.search(r"at \([+-]0\.000, -0\.6[34]\d\)", axis)
    assert sum("reached_goal after" in line for line in lines) == 4
    assert lines[-1] == "counts: {'reached_goal': 4, 'stuck': 1, 'collision': 0, 'timeout': 0}"


def test_small_study(tmp_path: Path) -> None:
    out = run("small_study.py", tmp_path)
    assert out.splitlines()[0] == "18 runs"
    # The two starts on the axis are caught at k_t = 0; none once the saddle moves off it.
    assert "k_t = 0.00: reached the goal 4 of 6" in out and "stuck 2" in out
    assert "k_t = 0.50: reached the goal 6 of 6" in out
    # 6 of 6: the Wilson interval's low end is n / (n + z^2).
    z = 1.959963984540054
    assert "0.61 to 1.00" in out and round(6 / (6 + z * z), 2) == 0.61
