"""The documentation site: ``mkdocs build --strict`` passes (every link, anchor and nav entry
resolves; the API pages render the docstrings), the CLI reference holds every subcommand's
help, and every figure in the docs names the command or test that makes it."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    try:
        import mkdocs  # noqa: F401
        import mkdocstrings  # noqa: F401
    except ImportError:
        if os.environ.get("CI"):  # .ci/run installs the docs extra: its absence fails there
            pytest.fail("mkdocs is missing: the test extra should include the docs extra")
        pytest.skip("the docs extra is not installed (pip install -e '.[docs]')")
    out = tmp_path_factory.mktemp("site")
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                          str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "NO_MKDOCS_2_WARNING": "1"}, check=False)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    assert "WARNING" not in res.stderr, res.stderr
    return out


def test_the_site_builds_strictly_with_every_page(site: Path) -> None:
    pages = [p.relative_to(DOCS) for p in DOCS.rglob("*.md")]
    assert len(pages) >= 20
    for page in pages:
        html = page.parent if page.stem == "index" else page.with_suffix("")
        assert (site / html / "index.html").is_file(), page
    assert "0.1.0" in (site / "changelog" / "index.html").read_text(encoding="utf-8")
    assert (site / "screenshot.png").is_file()
    assert not (site / "hooks.py").exists()


@pytest.mark.parametrize(("module", "member"), [
    ("scene", "resolve_scene"), ("field", "compile_field"), ("critical", "find_critical_points"),
    ("continuation", "trace_critical_points"), ("sim", "build_world"), ("study", "plan_study"),
    ("sensed", "SensedField"), ("streamlines", "FlowGrid"),
])
def test_the_api_pages_render_the_docstrings(site: Path, module: str, member: str) -> None:
    html = (site / "api" / module / "index.html").read_text(encoding="utf-8")
    assert f'id="qhcore.{module}.{member}"' in html, member
    assert '<span class="gp">&gt;&gt;&gt; </span>' in html or module not in (
        "critical", "scene"), "doctests are not rendered as code"


def test_the_cli_reference_is_the_parsers_help_for_every_subcommand(site: Path) -> None:
    from app.cli.main import build_parser

    (sub,) = (a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    html = (site / "cli" / "index.html").read_text(encoding="utf-8")
    for name in sub.choices:  # type: ignore[attr-defined]
        assert f"usage: qh-sandbox {name}" in html, name
    assert "<!-- qh-sandbox help" not in html


def test_every_figure_names_the_command_that_makes_it() -> None:
    """An image in the docs or the README is followed, before the next image or heading, by
    the command (`qh-sandbox ...`) or the test (`tests/browser/...`) that makes it."""
    figures = 0
    for page in [*DOCS.rglob("*.md"), ROOT / "README.md"]:
        lines = page.read_text(encoding="utf-8").splitlines()
        for i, line in enumerate(lines):
            if not line.lstrip().startswith("!["):
                continue
            figures += 1
            end = next((j for j in range(i + 1, len(lines))
                        if lines[j].lstrip().startswith(("![", "#"))), len(lines))
            after = "\n".join(lines[i + 1:end])
            assert re.search(r"qh-sandbox (sweep|plot|figures|basin|trace)|tests/browser/",
                             after), f"{page.name}:{i + 1}: no command beside {line[:60]}"
            image = re.search(r"\]\(([^)]+)\)", line)
            assert image is not None
            assert (page.parent / image.group(1)).is_file(), (page.name, image.group(1))
    assert figures >= 13
