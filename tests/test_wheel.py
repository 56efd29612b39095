"""What an installed user gets: the wheel and the sdist built from this tree.

The wheel is installed (with the ``study`` extra) in a fresh virtual environment in a temporary
folder outside the clone, and every command runs there, never in the clone: ``qh-sandbox``
serves its default scene and a websocket tab (the installed :class:`app.sandbox.wire.WireClient`)
gets its panel and its first surface; ``analyze``, ``simulate``, ``basin`` and ``trace`` run on
shipped scenes and ``sweep`` on a shipped study, all by name, with results checked against the
paper and the docs. The sdist holds the tree; unpacked in another folder and installed in
that environment, part of its own test suite passes there.

About two minutes here (two cores shared): building 10 s, the environment 30 s (pip from the
local mirror, ``--no-compile``), the commands and the server 40 s, the sdist's tests 40 s.
``-m "not wheel"`` leaves it out of a quick run.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import urllib.request
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from app.cli.provenance import PARQUET_KEY, scene_sha256
from qhcore.scene import resolve_scene
from tests.waiting import wait_for

pytestmark = [pytest.mark.wheel, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parent.parent
CLEAN_ENV = {k: v for k, v in os.environ.items()
             if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP")}


@dataclass(frozen=True)
class Dists:
    wheel: Path
    sdist: Path
    version: str


@dataclass(frozen=True)
class Installed:
    venv: Path
    home: Path
    """An unrelated folder: every command runs here."""

    @property
    def python(self) -> Path:
        return self.venv / "bin" / "python"

    @property
    def script(self) -> Path:
        return self.venv / "bin" / "qh-sandbox"

    def run(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
        return subprocess.run([str(self.script), *args], cwd=self.home, env=CLEAN_ENV,
                              capture_output=True, text=True, timeout=timeout, check=False)

    def json(self, *args: str, timeout: float = 300) -> dict[str, Any]:
        out = self.run(*args, "--json", timeout=timeout)
        assert out.returncode == 0, out.stderr
        assert "Traceback" not in out.stderr, out.stderr
        return dict(json.loads(out.stdout))


def _pip(python: Path, *args: str, cwd: Path) -> None:
    """pip of this interpreter's environment, installing into ``python``'s (which has no pip
    of its own: it is made with --without-pip, 6 s less)."""
    cmd = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q",
           "--no-compile", *args]  # no byte-compiling scipy and dask: 35 s less
    out = subprocess.run(cmd, cwd=cwd, env=CLEAN_ENV, capture_output=True, text=True,
                         timeout=600, check=False)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.fixture(scope="module")
def dists(tmp_path_factory: pytest.TempPathFactory) -> Dists:
    try:
        import build  # noqa: F401
    except ImportError:
        if os.environ.get("CI"):  # .ci/run installs the test extra, which has it
            pytest.fail("the 'build' package is missing: the test extra should bring it")
        pytest.skip("no 'build' package (pip install -e '.[test]')")
    out = tmp_path_factory.mktemp("dist")
    res = subprocess.run([sys.executable, "-m", "build", "--outdir", str(out), str(ROOT)],
                         cwd=out, env=CLEAN_ENV, capture_output=True, text=True, timeout=600,
                         check=False)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    (wheel,) = out.glob("qh_sandbox-*-py3-none-any.whl")
    (sdist,) = out.glob("qh_sandbox-*.tar.gz")
    version = wheel.name.split("-")[1]
    return Dists(wheel, sdist, version)


@pytest.fixture(scope="module")
def installed(dists: Dists, tmp_path_factory: pytest.TempPathFactory) -> Installed:
    base = tmp_path_factory.mktemp("installed")
    assert ROOT not in base.parents and base != ROOT
    venv, home = base / "venv", base / "home"
    home.mkdir()
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   env=CLEAN_ENV, timeout=120)
    _pip(venv / "bin" / "python", f"{dists.wheel}[study]", cwd=home)
    return Installed(venv, home)


# --- what the files hold -----------------------------------------------------------------


def _tree_files(folder: str) -> set[str]:
    return {p.relative_to(ROOT).as_posix() for p in (ROOT / folder).rglob("*")
            if p.is_file() and "__pycache__" not in p.parts}


def test_the_wheel_holds_the_packages_the_shipped_files_and_the_licence(dists: Dists) -> None:
    names = set(zipfile.ZipFile(dists.wheel).namelist())
    code = {n for n in _tree_files("qhcore") | _tree_files("app") if n.endswith(".py")}
    assert code and code <= names, sorted(code - names)
    assert {"qhcore/py.typed", "app/py.typed"} <= names
    shipped = {"qhcore/static_scenes/" + n.removeprefix("static_scenes/")
               for n in _tree_files("static_scenes")}
    assert len(shipped) >= 15 and shipped <= names, sorted(shipped - names)
    info = f"qh_sandbox-{dists.version}.dist-info"
    assert f"{info}/licenses/LICENSE" in names
    meta = zipfile.ZipFile(dists.wheel).read(f"{info}/METADATA").decode()
    assert f"\nVersion: {dists.version}\n" in meta and "\nLicense-Expression: MIT\n" in meta
    for dep in ("numpy", "scipy", "pydantic", "viser", "msgspec", "websockets", "zstandard"):
        assert f"\nRequires-Dist: {dep}" in meta, dep
    entry = zipfile.ZipFile(dists.wheel).read(f"{info}/entry_points.txt").decode()
    assert "qh-sandbox = app.main:main" in entry
    others = {n for n in names if not n.startswith(("qhcore/", "app/", info))}
    assert not others, sorted(others)  # no tests, benchmarks or docs installed


def test_the_sdist_holds_the_tree(dists: Dists) -> None:
    with tarfile.open(dists.sdist) as tar:
        names = {m.name.split("/", 1)[1] for m in tar.getmembers()
                 if m.isfile() and "/" in m.name}
    needed = {"README.md", "LICENSE", "CHANGELOG.md", "CITATION.cff", "pyproject.toml",
              "mkdocs.yml", "MANIFEST.in", ".ci/run", "qhcore/ruff.toml", "tests/conftest.py",
              "tests/waiting.py", "tests/limit_corners.py", "tests/browser/helpers.py",
              "docs/index.md", "docs/design.md", "docs/hooks.py", "docs/api/field.md",
              "docs/screenshot.png", "static_scenes/_order.toml",
              "static_scenes/studies/fig4_kt_sweep.toml", "examples/saddles.py"}
    assert needed <= names, sorted(needed - names)
    git = shutil.which("git")
    listed = subprocess.run([git, "ls-files"], cwd=ROOT, capture_output=True, text=True,
                            check=False) if git else None
    if listed is not None and listed.returncode == 0:  # a clone: every tracked file but one
        tracked = set(listed.stdout.split("\n")) - {"", ".gitignore"}
        assert tracked <= names, sorted(tracked - names)
    assert not [n for n in names if n.startswith(("site/", ".venv/")) or "__pycache__" in n]


# --- the installed package, outside the clone --------------------------------------------


def test_the_installed_package_is_the_wheel_not_the_clone(installed: Installed,
                                                          dists: Dists) -> None:
    code = ("import app, qhcore, qhcore.scene as s; print(qhcore.__file__); print(app.__file__);"
            "print(qhcore.__version__); print(len(s.list_static_scenes()))")
    out = subprocess.run([str(installed.python), "-c", code], cwd=installed.home,
                         env=CLEAN_ENV, capture_output=True, text=True, timeout=120, check=True)
    qh_file, app_file, version, n_scenes = out.stdout.split()
    for f in (qh_file, app_file):
        assert Path(f).is_relative_to(installed.venv) and not Path(f).is_relative_to(ROOT), f
    assert version == dists.version
    assert int(n_scenes) == len(list((ROOT / "static_scenes").glob("[!_]*.toml")))
    res = installed.run("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"qh-sandbox {dists.version}"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=2) as resp:
            return bool(resp.status == 200)
    except OSError:
        return False


TAB = """
import json, sys
from app.sandbox.wire import WireClient, has_surface
tab = WireClient(sys.argv[1])
tab.hello()
frame = tab.until(has_surface, timeout=120)
tab.close()
print(json.dumps({"surface": [m["name"] for m in frame if m.get("type") == "GlbMessage"],
                  "labels": sorted(tab.gui)}))
"""


def test_qh_sandbox_serves_its_default_scene_and_a_tab_gets_its_surface(
        installed: Installed) -> None:
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    log = installed.home / "serve.log"
    with log.open("w") as fh:
        server = subprocess.Popen([str(installed.script), "--port", str(port)],
                                  cwd=installed.home, env=CLEAN_ENV, stdout=fh,
                                  stderr=subprocess.STDOUT, text=True)
    try:
        wait_for(lambda: _answers(url) or server.poll() is not None, timeout=120,
                 what="the installed server to answer")
        assert server.poll() is None, log.read_text()
        tab = subprocess.run([str(installed.python), "-c", TAB, url], cwd=installed.home,
                             env=CLEAN_ENV, capture_output=True, text=True, timeout=300,
                             check=False)
        assert tab.returncode == 0, tab.stderr + log.read_text()
        seen = json.loads(tab.stdout)
        assert seen["surface"] == ["/field/surface"]
        assert {"k_t (vortex)", "Scene", "Time scale", "Tracer particles", "Trace k_t",
                "Presentation"} <= set(seen["labels"])  # DESIGN.md's panel labels
    finally:
        if server.poll() is None:
            server.send_signal(signal.SIGTERM)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    text = log.read_text()
    assert "serving 'fig4_holonomic_go_round'" in text and f":{port}" in text, text
    assert server.returncode == 0 and "stopped" in text and "Traceback" not in text, text


def test_analyze_a_shipped_scene_by_name(installed: Installed, dists: Dists) -> None:
    doc = installed.json("analyze", "fig1_two_obstacles_kt0")
    (cp,) = doc["critical_points"]  # the paper's eq. 3: one saddle at (0, 1 - sqrt(1.01))
    assert cp["kind"] == "saddle"
    assert abs(cp["position"][0]) < 1e-12
    assert cp["position"][1] == pytest.approx(1 - math.sqrt(1.01), abs=1e-9)
    prov = doc["provenance"]
    assert prov["version"] == dists.version
    assert prov["scene"]["sha256"] == scene_sha256(resolve_scene("fig1_two_obstacles_kt0"))


def test_simulate_shipped_scenes_by_name(installed: Installed) -> None:
    doc = installed.json("simulate", "fig4_holonomic_go_round")
    assert doc["outcome"] == "reached_goal" and doc["collisions"] == 0
    trapped = installed.json("simulate", "fig4_holonomic_go_round", "--k-t", "0")
    assert trapped["outcome"] == "stuck" and trapped["stuck_kind"] == "saddle"
    assert trapped["final_position"][0] == pytest.approx(0.0, abs=0.01)  # on the axis


def test_basin_of_a_shipped_scene_by_name(installed: Installed) -> None:
    doc = installed.json("basin", "fig4_holonomic_trapped_kt0", "--resolution", "5",
                         "--png", "basin.png")
    assert sum(doc["counts"].values()) == 25 and doc["png_writer"] == "matplotlib"
    assert (installed.home / "basin.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_trace_a_shipped_scene_by_name(installed: Installed) -> None:
    doc = installed.json("trace", "fig4_holonomic_go_round", "--steps", "20")
    # the trapping saddle meets the goal's node at k_t = 0.6275 and both vanish (docs)
    (event,) = doc["events"]
    assert event["kind"] == "saddle-node" and event["change"] == "vanish"
    assert event["value"] == pytest.approx(0.62748, abs=1e-4)


def test_sweep_a_shipped_study_by_name(installed: Installed) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    doc = installed.json("sweep", "fig4_kt_sweep", "--workers", "1", "--out", "fig4.parquet",
                         "--no-progress")
    assert doc["execution"] == "local" and doc["workers"] == 1 and doc["n_runs"] == 90
    by_kt = {g["parameters"]["field.k_t"]: g["counts"] for g in doc["groups"]}
    # the docs' result: at k_t = 0 the three starts on the axis are stuck, from 0.2 none
    assert by_kt[0.0]["stuck"] == 3 and by_kt[0.0]["reached_goal"] == 12
    assert all(c["reached_goal"] == 15 for k, c in by_kt.items() if k >= 0.2)
    meta = json.loads(pq.read_schema(installed.home / "fig4.parquet").metadata[PARQUET_KEY])
    assert meta == doc["provenance"]
    assert meta["study"]["sha256"] == doc["hash"] and meta["study"]["source"] == "fig4_kt_sweep"
    summary = json.loads((installed.home / "fig4.summary.json").read_text())
    assert summary["provenance"]["version"] == meta["version"]


# --- the sdist's own tests ---------------------------------------------------------------

SDIST_TESTS = ["tests/test_scene.py", "tests/test_cli_analyze.py", "tests/test_cli_provenance.py",
               "tests/test_cli_trace.py", "tests/test_project.py::test_importing_qhcore_loads_"
               "no_front_end"]


def test_the_unpacked_sdist_passes_its_own_tests(installed: Installed, dists: Dists,
                                                 tmp_path: Path) -> None:
    """The sdist, unpacked outside the clone and installed (editable) in place of the wheel,
    runs its own tests with its own helpers and scenes; the wheel goes back afterwards."""
    with tarfile.open(dists.sdist) as tar:
        tar.extractall(tmp_path, filter="data")
    (src,) = tmp_path.iterdir()
    _pip(installed.python, "--no-deps", "-e", str(src), cwd=tmp_path)
    try:
        _pip(installed.python, "pytest>=8", "pytest-timeout>=2.3", "hypothesis>=6.100",
             cwd=tmp_path)
        out = subprocess.run([str(installed.python), "-m", "pytest", "-q", "-p",
                              "no:cacheprovider", *SDIST_TESTS], cwd=src, env=CLEAN_ENV,
                             capture_output=True, text=True, timeout=600, check=False)
        assert out.returncode == 0, out.stdout[-5000:] + out.stderr[-2000:]
        last = out.stdout.strip().splitlines()[-1]
        assert " passed" in last and "failed" not in last and "error" not in last, last
        assert int(last.split(" passed")[0].split()[-1]) >= 50, last
        probe = subprocess.run([str(installed.python), "-c", "import qhcore; print(qhcore."
                                "__file__)"], cwd=tmp_path, env=CLEAN_ENV, capture_output=True,
                               text=True, timeout=60, check=True)
        assert Path(probe.stdout.strip()).is_relative_to(src)  # the sdist's code ran
    finally:
        _pip(installed.python, "--no-deps", "--force-reinstall", str(dists.wheel),
             cwd=tmp_path)
