"""Types shared by qhcore and the app, defined once.

Array aliases name the dtype; shapes are in the docstrings of the functions that take them.
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

__all__ = ["BoolArray", "Bounds", "ComplexArray", "FloatArray", "IntArray", "Point"]

Point: TypeAlias = tuple[float, float]
"""A point ``(x, y)`` in scene units."""
Bounds: TypeAlias = tuple[Point, Point]
"""``((xmin, ymin), (xmax, ymax))``, scene units (a scene's ``bounds``)."""
FloatArray: TypeAlias = NDArray[np.float64]
ComplexArray: TypeAlias = NDArray[np.complex128]
"""Points or velocities as complex numbers ``x + i y``."""
IntArray: TypeAlias = NDArray[np.int64]
BoolArray: TypeAlias = NDArray[np.bool_]
