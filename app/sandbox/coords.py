"""Coordinates as the panel and the labels write them: enough decimals for the scene.

>>> places(3.5, 5), places(160.0, 5), places(1e-3, 5)
(5, 5, 8)
>>> xy_text((0.1, -0.25), 2)
'(0.10, -0.25)'
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["places", "xy_text"]


def places(extent: float, base: int) -> int:
    """Decimals for coordinates in a scene of ``extent`` units: ``base`` for a scene of a
    few units, more for a smaller one (a 1 mm scene's saddle was "(-0.00000, -0.00000)")."""
    return base + max(0, -math.floor(math.log10(extent)))


def xy_text(p: Sequence[float], decimals: int) -> str:
    """``(x, y)`` with ``decimals`` decimals."""
    return f"({p[0]:.{decimals}f}, {p[1]:.{decimals}f})"
