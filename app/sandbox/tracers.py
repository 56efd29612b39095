"""Tracer particles flowing with the field shown, as Falstad's applets have them.

A fixed number of particles, all advanced at once (midpoint rule) by the field the
surface shows, at a display speed: a particle moves ``|v| / v_ref`` of a base distance
per frame, capped, so fast regions stream and slow ones creep. A particle is born again
at a random place (a seeded generator: the same run draws the same particles) when it
leaves the bounds, enters a body, stalls near a critical point or grows old.

>>> import numpy as np
>>> tr = Tracers.spawn(((0.0, 0.0), (1.0, 1.0)), n=5, seed=1)
>>> moved = tr.advance(lambda p: np.tile([1.0, 0.0], (len(p), 1)), lambda p: p[:, 0] < -1,
...                    dt_s=0.1, extent=1.0)
>>> bool((moved.xy[:, 0] >= tr.xy[:, 0]).all())
True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from qhcore.types import Bounds

__all__ = ["Tracers"]

Field = Callable[[NDArray[np.float64]], NDArray[np.floating]]
Inside = Callable[[NDArray[np.float64]], NDArray[np.bool_]]

N_TRACERS = 400
LIFE_S = 6.0
"""A particle is born again after this long (so the flow keeps being sampled evenly)."""
BASE_SPEED = 0.06
"""Display speed of a particle at the reference speed, extents per second."""


@dataclass(frozen=True)
class Tracers:
    """The particles: positions (N, 2) units, ages (N,) s, and the generator's state."""

    xy: NDArray[np.float64]
    age: NDArray[np.float64]
    bounds: Bounds
    rng: np.random.Generator

    @classmethod
    def spawn(cls, bounds: Bounds,
              n: int = N_TRACERS, seed: int = 0) -> Tracers:
        rng = np.random.default_rng(seed)
        (x0, y0), (x1, y1) = bounds
        xy = rng.uniform((x0, y0), (x1, y1), size=(n, 2))
        return cls(xy=xy, age=rng.uniform(0.0, LIFE_S, n), bounds=bounds, rng=rng)

    def advance(self, velocity: Field, inside: Inside, dt_s: float, extent: float,
                v_ref: float | None = None) -> Tracers:
        """The particles ``dt_s`` seconds of display time later."""
        v0 = np.asarray(velocity(self.xy), dtype=np.float64)
        sp0 = np.hypot(v0[:, 0], v0[:, 1])
        ref = v_ref if v_ref is not None else float(np.median(sp0[np.isfinite(sp0)])
                                                    if np.isfinite(sp0).any() else 1.0)
        ref = ref if ref > 0 else 1.0
        # display distance per unit of field speed, capped at 3 x the base speed
        scale = BASE_SPEED * extent * dt_s / ref
        cap = 3.0 * BASE_SPEED * extent * dt_s

        def step(v: NDArray[np.float64]) -> NDArray[np.float64]:
            d = v * scale
            n = np.hypot(d[:, 0], d[:, 1])
            return d * np.minimum(1.0, cap / np.maximum(n, 1e-300))[:, None]

        mid = self.xy + 0.5 * step(v0)
        v1 = np.asarray(velocity(mid), dtype=np.float64)
        xy = self.xy + step(v1)
        age = self.age + dt_s
        (x0, y0), (x1, y1) = self.bounds
        sp1 = np.hypot(v1[:, 0], v1[:, 1])
        dead = (~np.isfinite(xy).all(axis=1) | (xy[:, 0] < x0) | (xy[:, 0] > x1)
                | (xy[:, 1] < y0) | (xy[:, 1] > y1) | (age > LIFE_S)
                | ~(sp1 > 1e-3 * ref) | inside(xy))
        if dead.any():
            k = int(dead.sum())
            xy[dead] = self.rng.uniform((x0, y0), (x1, y1), size=(k, 2))
            age[dead] = 0.0
        return replace(self, xy=xy, age=age)
