"""Shared fixtures: the command line's two entry points, never looked up on PATH; the
hypothesis profile of CI runs.

``python -m app.main`` (this interpreter) always; the ``qh-sandbox`` script only from this
interpreter's own environment (the venv's bin/, where ``pip install -e .`` puts it). A
``qh-sandbox`` elsewhere on PATH (an older install) is never used: it once hid a failure.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import settings

# CI replays the same examples every run (a property test that fails there fails for a
# reason anyone can reproduce with CI=true); a developer's runs explore new ones and keep
# what fails in .hypothesis/.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

CliRunner = Callable[..., subprocess.CompletedProcess[str]]


def entry_points() -> list[list[str]]:
    """The commands that run the CLI: ``python -m app.main`` and the venv's script."""
    out = [[sys.executable, "-m", "app.main"]]
    script = Path(sys.executable).parent / "qh-sandbox"
    if script.exists():
        out.append([str(script)])
    return out


@pytest.fixture(params=entry_points(), ids=lambda cmd: "script" if len(cmd) == 1 else "module")
def cli(request: pytest.FixtureRequest) -> CliRunner:
    """Run the CLI in a subprocess with each entry point in turn."""
    cmd: list[str] = request.param

    def run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=timeout,
                              check=False)
    return run
