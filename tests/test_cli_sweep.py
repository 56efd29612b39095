"""``qh-sandbox sweep``: Dask equals serial, resume after a kill, outputs, one-line errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.main import main
from tests.conftest import CliRunner
from tests.figure_files import file_format, png_size, svg_texts

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

SMALL = """
name = "small"
seed = 5
scene = "fig4_holonomic_trapped_kt0"
duration = 12.0
dt = 0.02
chunk_robots = 4
task_seconds = 0.05

[parameters]
"field.k_t" = [0.0, 0.5]
"robot.sensor_range" = [0.9, "none"]

[starts]
kind = "grid"
region = [[-0.6, -1.8], [0.6, -1.2]]
nx = 3
ny = 3
"""
# 4 points x 9 starts; blocks of 4 starts -> 12 units, one per task (task_seconds is tiny).


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """One two-worker LocalCluster for the module (its start-up is the slow part)."""
    pytest.importorskip("dask.distributed")
    from app.cli.sweep import local_cluster

    cluster = local_cluster(2)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


@pytest.fixture(scope="module")
def serial_table(tmp_path_factory: pytest.TempPathFactory) -> Any:
    d = tmp_path_factory.mktemp("serial")
    (d / "small.toml").write_text(SMALL)
    assert main(["sweep", str(d / "small.toml"), "--serial", "--out", str(d / "t.parquet"),
                 "--no-progress"]) == 0
    return pq.read_table(d / "t.parquet")


def write(tmp_path: Path, text: str = SMALL, name: str = "small.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_two_worker_cluster_gives_exactly_the_serial_table(
        tmp_path: Path, scheduler: str, serial_table: Any,
        capsys: pytest.CaptureFixture[str]) -> None:
    study = write(tmp_path)
    assert main(["sweep", str(study), "--scheduler", scheduler, "--out",
                 str(tmp_path / "d.parquet"), "--json", "--no-progress"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["execution"] == "scheduler" and doc["workers"] == 2
    assert doc["tasks"] == 12 and doc["tasks_run"] == 12
    table = pq.read_table(tmp_path / "d.parquet")
    assert table.equals(serial_table)
    assert table.num_rows == 36
    assert table.column_names == ["scene", "point", "field.k_t", "robot.sensor_range", "start",
                                  "seed", "x", "y", "outcome", "stuck_kind", "goal_miss", "time",
                                  "min_clearance", "final_x", "final_y"]
    keys = list(zip(*(table.column(c).to_pylist() for c in ("scene", "point", "start")),
                    strict=True))
    assert keys == sorted(keys)


def test_outputs_csv_summary_and_plot(tmp_path: Path, serial_table: Any,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    study = write(tmp_path)
    out = tmp_path / "res" / "table.csv"
    out.parent.mkdir()
    assert main(["sweep", str(study), "--serial", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].split() == ["field.k_t", "robot.sensor_range", "n",
                                            "reached_goal", "stuck", "stuck:saddle",
                                            "collision", "timeout"]
    assert "[" in text.splitlines()[1]  # fraction [low, high]
    import pyarrow.csv as pacsv

    table = pacsv.read_csv(out)
    assert table.num_rows == 36
    assert table.column("outcome").to_pylist() == serial_table.column("outcome").to_pylist()
    assert table.column("time").to_pylist() == serial_table.column("time").to_pylist()
    summary = json.loads((tmp_path / "res" / "table.summary.json").read_text())
    png = (tmp_path / "res" / "table.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert summary["categories"] == ["reached_goal", "stuck", "stuck:saddle", "collision",
                                     "timeout"]
    assert summary["n_runs"] == 36 and len(summary["groups"]) == 4
    g = summary["groups"][0]
    assert g["parameters"] == {"field.k_t": 0.0, "robot.sensor_range": 0.9} and g["n"] == 9
    assert sum(v for k, v in g["counts"].items() if ":" not in k) == 9
    for c, f in g["fractions"].items():
        assert f["low"] <= f["fraction"] <= f["high"], c
    # k_t = 0 with the 0.9 sensor range: the starts on the axis (x = 0) stop at the saddle.
    col = {c: serial_table.column(c).to_pylist() for c in serial_table.column_names}
    axis = [o for o, x, k, r in zip(col["outcome"], col["x"], col["field.k_t"],
                                    col["robot.sensor_range"], strict=True)
            if x == 0 and k == 0 and r == 0.9]
    assert axis == ["stuck"] * 3
    kinds = [s for s, x, k, r in zip(col["stuck_kind"], col["x"], col["field.k_t"],
                                     col["robot.sensor_range"], strict=True)
             if x == 0 and k == 0 and r == 0.9]
    assert kinds == ["saddle"] * 3


def test_resume_after_a_killed_run(tmp_path: Path, scheduler: str, serial_table: Any) -> None:
    study = write(tmp_path)
    out = tmp_path / "r.parquet"
    parts = tmp_path / "r.parquet.parts"
    cmd = [sys.executable, "-m", "app.main", "sweep", str(study), "--serial", "--out", str(out),
           "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(list(parts.glob("part-*.parquet"))) < 3 and time.monotonic() < deadline:
            if proc.poll() is not None:
                break
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    written = {p.name: p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")}
    assert 3 <= len(written) < 12, "the run was not interrupted half-way"
    assert not out.exists()
    doc_path = tmp_path / "r.summary.json"
    # The rerun (here on the cluster) computes only the missing chunks.
    assert main(["sweep", str(study), "--scheduler", scheduler, "--out", str(out),
                 "--no-progress"]) == 0
    doc = json.loads(doc_path.read_text())
    assert doc["tasks_skipped"] == len(written) and doc["tasks_run"] == 12 - len(written)
    assert {p.name: p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")
            if p.name in written} == written
    assert pq.read_table(out).equals(serial_table)


def test_a_different_study_is_not_mixed_in(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    study = write(tmp_path, SMALL.replace('"robot.sensor_range" = [0.9, "none"]', ""))
    out = tmp_path / "m.parquet"
    assert main(["sweep", str(study), "--serial", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    # Same file name and --out, another seed: refused; a new description alone is not.
    write(tmp_path, SMALL.replace('"robot.sensor_range" = [0.9, "none"]', "")
          .replace("seed = 5", "seed = 6"))
    assert main(["sweep", str(study), "--serial", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: --out: {out}.parts holds results of another study")
    assert "\n" not in err
    write(tmp_path, SMALL.replace('"robot.sensor_range" = [0.9, "none"]', "")
          .replace('name = "small"', 'name = "small"\ndescription = "new words"'))
    assert main(["sweep", str(study), "--serial", "--out", str(out), "--no-progress",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["tasks_skipped"] == 6


def test_bad_study_file_one_line_error(tmp_path: Path, cli: CliRunner) -> None:
    study = write(tmp_path, SMALL.replace('"field.k_t"', '"field.k_tt"'))
    proc = cli("sweep", str(study), "--serial", "--out", str(tmp_path / "x.parquet"))
    assert proc.returncode == 2
    assert proc.stderr == f"error: {study}: parameters.field.k_tt: unknown key\n"
    assert proc.stdout == "" and not (tmp_path / "x.parquet.parts").exists()


@pytest.mark.parametrize(("change", "message"), [
    (('"field.k_t" = [0.0, 0.5]', '"field.k_t" = [0.0, "x"]'),
     'parameters.field.k_t: \'x\' is not a number or "none"'),
    (('"robot.sensor_range" = [0.9, "none"]', '"robot.sensor_range" = [0.9, -2]'),
     "parameters.robot.sensor_range: Input should be greater than 0 (value -2)"),
    (('"robot.sensor_range"', '"robot.sensor_range.x"'),
     "parameters.robot.sensor_range.x: expected SECTION.KEY"),
    (("nx = 3", "nx = 3\nmx = 1"), "starts.mx: unknown key"),
    (('scene = "fig4_holonomic_trapped_kt0"', 'scene = "nowhere"'),
     "scene: nowhere: no such scene file or static scene"),
])
def test_bad_study_files(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                         change: tuple[str, str], message: str) -> None:
    assert change[0] in SMALL
    study = write(tmp_path, SMALL.replace(*change))
    assert main(["sweep", str(study), "--serial"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {study}: {message}") and err.count("\n") == 1


def test_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    study = write(tmp_path)
    assert main(["sweep", str(study), "--serial", "--out", str(tmp_path / "t.txt")]) == 2
    assert "expected a .parquet or .csv" in capsys.readouterr().err
    assert main(["sweep", str(study), "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert main(["sweep", str(study), "--serial", "--workers", "2"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path / "none.toml"), "--serial"]) == 2
    assert capsys.readouterr().err.startswith(f"error: {tmp_path / 'none.toml'}: <file>: ")
    # a folder as --png or --summary: refused before the study runs (nothing written)
    out = tmp_path / "t.parquet"
    for flag in ("--png", "--summary"):
        assert main(["sweep", str(study), "--serial", "--out", str(out), flag,
                     str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert f"{flag}: {tmp_path} is a folder" in err and err.count("\n") == 1, err
        assert not out.exists() and not (tmp_path / "t.parquet.parts").exists()


def test_missing_extra_names_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails
    assert main(["sweep", str(write(tmp_path))]) == 2
    err = capsys.readouterr().err
    assert err == ("error: sweep needs the 'study' extra (missing: dask.distributed): "
                   "pip install 'qh-sandbox[study]'\n")
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    assert main(["sweep", str(write(tmp_path)), "--serial"]) == 2
    assert "(missing: pyarrow)" in capsys.readouterr().err


def test_local_cluster_default_path(tmp_path: Path, serial_table: Any,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    study = write(tmp_path, SMALL.replace("task_seconds = 0.05", "task_seconds = 100"))
    assert main(["sweep", str(study), "--workers", "1", "--out", str(tmp_path / "l.parquet"),
                 "--json", "--no-progress"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["execution"] == "local" and doc["workers"] == 1 and doc["tasks"] == 1
    assert pq.read_table(tmp_path / "l.parquet").equals(serial_table)


def test_plot_in_words_in_the_format_of_its_suffix(tmp_path: Path, serial_table: Any,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    study = write(tmp_path)
    svg = tmp_path / "plot.svg"
    assert main(["sweep", str(study), "--serial", "--out", str(tmp_path / "t.parquet"),
                 "--png", str(svg), "--no-progress", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["png"] == str(svg) and file_format(svg) == "svg"
    texts = svg_texts(svg)
    for words in ("k_t (vortex gain)", "reached the goal", "stuck", "stuck at a saddle",
                  "timed out"):
        assert words in texts, words
    assert any(t.startswith("sensor range = 0.9 m (n = ") for t in texts)
    assert any(t.startswith("sensor range = none (every obstacle sensed) (n = ") for t in texts)
    joined = " ".join(texts)
    for raw in ("field.k_t", "robot.sensor_range", "reached_goal", "stuck:saddle"):
        assert raw not in joined, raw
    # the parts are there now: the same study again, as a PDF and a PNG at print resolution
    for name, fmt in (("plot.pdf", "pdf"), ("plot.png", "png")):
        assert main(["sweep", str(study), "--serial", "--out", str(tmp_path / "t.parquet"),
                     "--png", str(tmp_path / name), "--no-progress"]) == 0
        assert file_format(tmp_path / name) == fmt
    capsys.readouterr()
    w, h = png_size(tmp_path / "plot.png")
    assert (w, h) == (round((3.4 * 2 + 0.4) * 300), round((2.9 + 1.1) * 300))


def test_a_bad_plot_suffix_is_refused_before_the_study_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t.parquet"
    assert main(["sweep", str(write(tmp_path)), "--serial", "--out", str(out), "--png",
                 str(tmp_path / "plot.jpg"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --png: ") and "plot.jpg" in err
    assert not out.exists() and not (tmp_path / "t.parquet.parts").exists()
