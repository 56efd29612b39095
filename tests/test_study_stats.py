"""qhcore.study.stats: the summary and Wilson score intervals."""

from __future__ import annotations

import numpy as np
import pytest

from qhcore import study as st
from tests.studies import Z95


def test_summary_adds_stuck_kinds_once_present() -> None:
    s = st.summarize(["field.k_t"], [(0.0,), (1.0,)], [0, 0, 0, 1, 1],
                     ["stuck", "stuck", "reached_goal", "timeout", "collision"],
                     ["saddle", "trap", None, None, None])
    assert s["categories"] == ["reached_goal", "stuck", "stuck:saddle", "stuck:trap",
                               "collision", "timeout"]
    g = s["groups"][0]
    assert g["counts"]["stuck"] == 2 and g["counts"]["stuck:saddle"] == 1
    empty = st.summarize(["a.b"], [(0.0,)], [], [], [])["groups"][0]
    assert empty["n"] == 0 and empty["fractions"]["stuck"]["fraction"] is None


def wilson_by_quadratic(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Roots in p of (k/n - p)^2 = z^2 p (1 - p) / n: the score interval's definition."""
    ph = k / n
    roots = np.roots([1 + z * z / n, -(2 * ph + z * z / n), ph * ph])
    lo, hi = sorted(float(r.real) for r in roots)
    return lo, hi


@pytest.mark.parametrize(("k", "n"), [(1, 10), (5, 10), (9, 10), (3, 7), (50, 200), (1, 1000)])
def test_wilson_against_closed_form(k: int, n: int) -> None:
    lo, hi = st.wilson_interval(k, n)
    assert (lo, hi) == pytest.approx(wilson_by_quadratic(k, n), abs=1e-12)


def test_wilson_edges_and_vectorised() -> None:
    assert st.wilson_interval(0, 10) == (0.0, pytest.approx(Z95**2 / (10 + Z95**2)))
    assert st.wilson_interval(10, 10) == (pytest.approx(10 / (10 + Z95**2)), 1.0)
    assert st.wilson_interval(5, 10) == pytest.approx((0.236593090, 0.763406910), abs=1e-9)
    lo, hi = st.wilson_interval([0, 5, 10, 0], [10, 10, 10, 0])
    assert np.isnan(lo[3]) and np.isnan(hi[3])
    assert lo[:3] == pytest.approx([0.0, 0.236593090, 10 / (10 + Z95**2)])
    lo99, hi99 = st.wilson_interval(5, 10, confidence=0.99)
    assert lo99 < 0.2366 and hi99 > 0.7634
