"""A study's statistics: outcome fractions per parameter point with Wilson score
intervals.

>>> [round(v, 4) for v in wilson_interval(5, 10)]
[0.2366, 0.7634]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import ndtri

from qhcore.outcomes import OUTCOMES, STUCK_KINDS

__all__ = ["CATEGORIES", "STUCK_KINDS", "summarize", "wilson_interval"]

CATEGORIES = OUTCOMES
"""Outcome categories of the summary (:data:`qhcore.outcomes.OUTCOMES`; ``stuck:KIND``
ones join once stuck_kind is filled). What :func:`qhcore.study.run.stuck_kinds` may say
about a stuck robot is one of :data:`qhcore.outcomes.STUCK_KINDS`."""


def wilson_interval(k: ArrayLike, n: ArrayLike, confidence: float = 0.95
                    ) -> tuple[Any, Any]:
    """Wilson score interval (low, high) of a binomial proportion k / n at ``confidence``.

    Vectorised; nan where n = 0; exactly 0 (1) at the end where k = 0 (k = n)."""
    k_ = np.asarray(k, dtype=np.float64)
    n_ = np.asarray(n, dtype=np.float64)
    z = float(ndtri(0.5 + 0.5 * confidence))
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k_ / n_
        denom = 1.0 + z * z / n_
        centre = (p + z * z / (2 * n_)) / denom
        half = z * np.sqrt(p * (1 - p) / n_ + z * z / (4 * n_ * n_)) / denom
    low = np.where(k_ == 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    high = np.where(k_ == n_, 1.0, np.clip(centre + half, 0.0, 1.0))
    low = np.where(n_ > 0, low, np.nan)
    high = np.where(n_ > 0, high, np.nan)
    if low.ndim == 0:
        return float(low), float(high)
    return low, high


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summarize(keys: Sequence[str], points: Sequence[Sequence[float | None]],
              point: ArrayLike, outcome: Sequence[str], stuck_kind: Sequence[str | None],
              confidence: float = 0.95) -> dict[str, Any]:
    """Outcome fractions per parameter point with Wilson intervals.

    ``point``, ``outcome`` and ``stuck_kind`` are the table's columns. Categories:
    :data:`CATEGORIES`, and ``stuck:KIND`` for every kind found once any stuck run has a
    stuck_kind (each stuck run counts in ``stuck`` and in its kind)."""
    pid = np.asarray(point, dtype=np.int64)
    out_arr = np.asarray(list(outcome), dtype=object)
    kind_arr = np.asarray(list(stuck_kind), dtype=object)
    found = sorted({k for k in kind_arr.tolist() if k is not None},
                   key=lambda k: (STUCK_KINDS.index(k) if k in STUCK_KINDS else 99, k))
    categories: list[str] = [c for o in OUTCOMES
                  for c in (o, *(f"stuck:{k}" for k in found if o == "stuck"))]
    groups = []
    for i, values in enumerate(points):
        sel = pid == i
        n = int(sel.sum())
        counts: dict[str, int] = {c: int((out_arr[sel] == c).sum()) for c in CATEGORIES}
        for k in found:
            counts[f"stuck:{k}"] = int(((out_arr[sel] == "stuck") & (kind_arr[sel] == k)).sum())
        counts = {c: counts[c] for c in categories}
        lo, hi = wilson_interval(list(counts.values()), [n] * len(counts), confidence)
        groups.append({
            "point": i,
            "parameters": dict(zip(keys, values, strict=True)),
            "n": n,
            "counts": counts,
            "fractions": {c: {"fraction": counts[c] / n if n else None,
                              "low": _num(float(lo[j])), "high": _num(float(hi[j]))}
                          for j, c in enumerate(categories)},
        })
    return {"categories": categories, "confidence": confidence, "interval": "wilson",
            "groups": groups}
