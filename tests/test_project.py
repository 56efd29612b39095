"""Project rules: the README's commands are CI's and it stays short, lint and types are clean,
qhcore stays pure, the limits are documented with their values."""

from __future__ import annotations

import re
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


def test_readme_is_short_and_its_links_resolve() -> None:
    """What a newcomer needs first (about 150 lines at most); the rest is in docs/."""
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme)
    local = [t for t in targets if "://" not in t]
    assert "docs/getting-started.md" in local and "docs/screenshot.png" in local
    missing = [t for t in local if not (ROOT / t).exists()]
    assert not missing, missing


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
    modules = sorted(".".join(p.relative_to(ROOT / "qhcore").with_suffix("").parts)
                     for p in (ROOT / "qhcore").rglob("*.py")
                     if p.stem not in ("__init__", "__main__"))
    assert "study.plan" in modules
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module('qhcore.' + m)\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('viser', 'app', 'trimesh')]\n"
        "print(bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def _spellings(value: float) -> set[str]:
    """How the docs may write a limit: 0.001, 100 000, 1e9, 1e7."""
    out = {f"{value:g}", f"{value:.0e}".replace("e+0", "e").replace("e+", "e")}
    if float(value).is_integer():
        out.add(f"{int(value):,}".replace(",", " "))
    return out


def test_the_limits_page_cites_every_limit_with_its_value() -> None:
    from app.cli import common
    from qhcore import scene

    section = (ROOT / "docs" / "limits.md").read_text()
    rows = {m.group(1): line for line in section.splitlines()
            if (m := re.search(r"\(`([A-Z_]+)`\)", line.split("|")[1] if "|" in line else ""))}
    names = ["MAX_FILE_BYTES", "MAX_OBSTACLES", "MAX_WAYPOINTS", "MAX_LESSON_STEPS",
             "MAX_DESCRIPTION", "MAX_MAGNITUDE", "MIN_SIDE", "MAX_SIDE", "MAX_ASPECT",
             "MAX_OFFSET", "MIN_DT", "MAX_SIM_STEPS"]
    assert len(names) == len(scene.LIMITS)
    cli = ["MAX_RUN_STEPS", "MAX_BASIN_RESOLUTION", "MAX_BASIN_WORK", "MAX_TRACE_WORK"]
    for name in names + cli:
        value = getattr(scene, name) if name in names else getattr(common, name)
        assert name in rows, f"docs/limits.md's table has no row for {name}"
        assert any(s in rows[name] for s in _spellings(value)), (name, value, rows[name])
