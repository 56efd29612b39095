"""Project rules: the README's commands are CI's, lint and types are clean, qhcore stays pure."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _tool(name: str) -> list[str]:
    # Prefer the tool installed beside this interpreter (the venv's), else the module.
    beside = Path(sys.executable).parent / name
    if beside.exists():
        return [str(beside)]
    if shutil.which(name):
        return [name]
    return [sys.executable, "-m", name]


def test_ci_runs_the_readme_test_command() -> None:
    ci_lines = (ROOT / ".ci/run").read_text().splitlines()
    marker = ci_lines.index("# --- test command (keep identical to README.md) ---")
    command = ci_lines[marker + 1].strip()
    readme = [line.strip() for line in (ROOT / "README.md").read_text().splitlines()]
    assert command in readme, "the README's test command and .ci/run's have drifted"
    assert command.endswith("-m pytest")


def test_readme_gives_the_run_command() -> None:
    readme = (ROOT / "README.md").read_text()
    assert "pip install -q -e . && .venv/bin/qh-sandbox" in readme


def test_ruff_is_clean() -> None:
    result = subprocess.run([*_tool("ruff"), "check", "."], cwd=ROOT, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_mypy_is_clean() -> None:
    result = subprocess.run([*_tool("mypy")], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize("module", ["viser", "app", "app.main", "trimesh"])
def test_lint_rule_keeps_front_end_out_of_qhcore(module: str) -> None:
    probe = f"import {module}\n"
    result = subprocess.run(
        [*_tool("ruff"), "check", "--stdin-filename", "qhcore/probe.py", "-"],
        cwd=ROOT, input=probe, capture_output=True, text=True,
    )
    assert result.returncode == 1 and "TID251" in result.stdout, result.stdout
    # The same import is fine in app/.
    ok = subprocess.run(
        [*_tool("ruff"), "check", "--select", "TID251", "--stdin-filename", "app/probe.py", "-"],
        cwd=ROOT, input=probe, capture_output=True, text=True,
    )
    assert ok.returncode == 0, ok.stdout


def test_importing_qhcore_loads_no_front_end() -> None:
    modules = sorted(p.stem for p in (ROOT / "qhcore").glob("*.py") if p.stem != "__init__")
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module('qhcore.' + m)\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('viser', 'app', 'trimesh')]\n"
        "print(bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
