"""qhcore itself: the main API importable from the package, loaded on first use."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import qhcore


def test_every_name_is_its_modules_object() -> None:
    assert sorted(qhcore.__all__) == sorted(qhcore._EXPORTS)
    for name in qhcore.__all__:
        module = importlib.import_module(qhcore._EXPORTS[name])
        assert getattr(qhcore, name) is getattr(module, name), name
        assert name in dir(qhcore)


def test_the_areas_the_api_covers() -> None:
    for name in ("parse_scene", "resolve_scene", "KeyPath", "compile_field",
                 "find_critical_points", "trace_critical_points", "SensedField", "simulate",
                 "simulate_many", "plan_study", "run_study", "OUTCOMES"):
        assert name in qhcore.__all__


def test_importing_qhcore_loads_nothing_else_and_keeps_its_version() -> None:
    code = ("import sys, qhcore; print(sorted(m for m in sys.modules if m.startswith('qhcore')));"
            " print(qhcore.__version__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split("\n")
    assert out[0] == "['qhcore']"
    from importlib import metadata

    assert out[1] == metadata.version("qh-sandbox") == qhcore.__version__


def test_unknown_names_and_submodules() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        qhcore.nope  # noqa: B018
    from qhcore import sim, study  # the submodules still import as modules

    assert sim.simulate is qhcore.simulate and study.run_study is qhcore.run_study
