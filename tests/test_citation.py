"""CITATION.cff: valid Citation File Format 1.2.0 (cffconvert's schema check), citing this
software at pyproject's version, with the paper as its reference; LICENSE is pyproject's."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _cffconvert() -> Any:
    try:
        import cffconvert
    except ImportError:
        if os.environ.get("CI"):  # .ci/run installs the test extra, which has it
            pytest.fail("cffconvert is missing: the test extra should bring it")
        pytest.skip("no cffconvert (pip install -e '.[test]')")
    return cffconvert


def _citation() -> Any:
    return _cffconvert().Citation((ROOT / "CITATION.cff").read_text(encoding="utf-8"))


def test_citation_is_valid_cff_1_2_0() -> None:
    citation = _citation()
    citation.validate()  # raises on a schema violation


def test_the_schema_check_can_fail() -> None:
    """The same check refuses the file without its title (so the test above can fail)."""
    cffconvert = _cffconvert()
    text = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    broken = "\n".join(line for line in text.splitlines() if not line.startswith("title:"))
    with pytest.raises(Exception, match="'title' is a required property"):
        cffconvert.Citation(broken).validate()


def test_citation_cites_this_version_and_the_paper() -> None:
    import yaml

    doc = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert doc["cff-version"] == "1.2.0" and doc["type"] == "software"
    assert str(doc["version"]) == PROJECT["version"]
    assert doc["license"] == PROJECT["license"] == "MIT"
    (paper,) = doc["references"]
    assert paper["title"] == "Quasi-harmonic Functions Approach to Human-following Robots"
    assert [a["family-names"] for a in paper["authors"]] == ["Nie", "Necsulescu"]
    # nothing the paper's text does not give (it names no venue, year or DOI)
    assert not {"doi", "year", "journal", "conference", "volume", "pages"} & set(paper)


def test_license_file_is_mit_and_declared() -> None:
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License\n")
    assert "Copyright (c) 2026 the qh-sandbox developers" in text
    assert PROJECT["license-files"] == ["LICENSE"]
