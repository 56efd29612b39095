"""Provenance (``app/cli/provenance.py``): ``--version``, and the version, the command and the
input's SHA-256 in every ``--json`` document, the sweep's Parquet metadata and summary."""

from __future__ import annotations

import json
import shutil
import tomllib
from importlib import metadata
from pathlib import Path
from typing import Any

import pytest

import qhcore
from app.cli.provenance import PARQUET_KEY, scene_sha256, version_text
from app.main import main
from qhcore.scene import resolve_scene, save_scene, shipped_dir
from tests.conftest import CliRunner

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT_VERSION = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


def test_version_is_pyprojects_and_the_installed_metadata(cli: CliRunner) -> None:
    # an editable install made before a version bump keeps the old metadata: reinstall
    assert metadata.version("qh-sandbox") == PYPROJECT_VERSION == qhcore.__version__
    out = cli("--version")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"qh-sandbox {PYPROJECT_VERSION}" == version_text()


def _doc(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    assert main(list(argv)) == 0
    return dict(json.loads(capsys.readouterr().out))


@pytest.mark.parametrize("argv", [
    ["analyze", "fig4_holonomic_go_round", "--json"],
    ["trace", "fig4_holonomic_go_round", "--steps", "5", "--json"],
    ["simulate", "fig4_holonomic_go_round", "--duration", "1", "--json"],
    ["basin", "fig4_holonomic_trapped_kt0", "--resolution", "3", "--duration", "1", "--json"],
    ["plot", "fig1_two_obstacles_kt0", "--out", "{tmp}/p.svg", "--json"],
], ids=lambda a: a[0])
def test_every_json_document_names_the_version_the_command_and_the_scene(
        argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    if argv[0] == "plot":
        pytest.importorskip("matplotlib")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    doc = _doc(capsys, *argv)
    prov = doc["provenance"]
    assert prov["software"] == "qh-sandbox" and prov["version"] == PYPROJECT_VERSION
    assert prov["command"] == argv[0]
    assert prov["arguments"]["scene"] == argv[1] and prov["arguments"]["json"] is True
    scene = resolve_scene(argv[1])
    assert prov["scene"] == {"source": argv[1], "name": scene.name,
                             "sha256": scene_sha256(scene)}
    if argv[0] == "analyze":  # the contract's keys stay beside it
        assert "critical_points" in doc and "sensed_critical_points" in doc
    elif argv[0] == "trace":
        assert "branches" in doc and "events" in doc
    elif argv[0] == "plot":
        assert doc["format"] == "svg" and Path(doc["out"]).is_file()
    elif argv[0] == "simulate":
        assert {"outcome", "time", "final_position", "final_speed", "min_clearance",
                "collisions", "human"} <= set(doc)


def test_figures_names_the_version_and_its_arguments(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    doc = _doc(capsys, "figures", "--out", str(tmp_path), "--only", "fig1_velocity_commands",
               "--dpi", "50", "--json")
    prov = doc["provenance"]
    assert prov["version"] == PYPROJECT_VERSION and prov["command"] == "figures"
    assert prov["arguments"]["only"] == ["fig1_velocity_commands"]
    assert [f["name"] for f in doc["figures"]] == ["fig1_velocity_commands"]


def test_the_scene_hash_is_the_scenes_not_its_files(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """The shipped name, a copy of its .toml with a comment added and the .json the sandbox
    downloads hash the same; one changed value does not."""
    name = "fig1_two_obstacles_kt0"
    by_name = _doc(capsys, "analyze", name, "--json")["provenance"]["scene"]["sha256"]
    toml = tmp_path / "copy.toml"
    toml.write_text("# a comment\n" + (shipped_dir() / f"{name}.toml").read_text("utf-8"))
    as_json = tmp_path / "copy.json"
    save_scene(resolve_scene(name), as_json)
    for path in (toml, as_json):
        prov = _doc(capsys, "analyze", str(path), "--json")["provenance"]
        assert prov["scene"]["sha256"] == by_name and prov["scene"]["source"] == str(path)
    changed = tmp_path / "changed.toml"
    changed.write_text(toml.read_text().replace("k_t = 0.0", "k_t = 0.5", 1))
    assert "k_t = 0.5" in changed.read_text()
    prov = _doc(capsys, "analyze", str(changed), "--json")["provenance"]
    assert prov["scene"]["sha256"] != by_name


def test_sweep_records_the_version_and_the_study_hash_everywhere(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    pd = pytest.importorskip("pandas")
    study = tmp_path / "small.toml"
    shutil.copy(shipped_dir() / "studies" / "fig4_kt_sweep.toml", study)
    study.write_text(study.read_text().replace("num = 6", "num = 2").replace("nx = 5", "nx = 2")
                     .replace("ny = 3", "ny = 1"))
    out = tmp_path / "t.parquet"
    doc = _doc(capsys, "sweep", str(study), "--serial", "--out", str(out), "--json",
               "--no-progress")
    prov = doc["provenance"]
    assert prov["version"] == PYPROJECT_VERSION and prov["command"] == "sweep"
    assert prov["study"] == {"source": str(study), "name": doc["study"], "sha256": doc["hash"]}
    summary = json.loads((tmp_path / "t.summary.json").read_text())
    assert summary["provenance"] == prov
    in_table = json.loads(pq.read_schema(out).metadata[PARQUET_KEY])
    assert in_table == prov
    manifest = json.loads((tmp_path / "t.parquet.parts" / "manifest.json").read_text())
    assert manifest["version"] == PYPROJECT_VERSION and manifest["study_hash"] == doc["hash"]
    frame = pd.read_parquet(out)  # the study extra's pandas reads the table
    assert len(frame) == doc["n_runs"] == 4
    assert list(frame["outcome"]) == pq.read_table(out).column("outcome").to_pylist()
