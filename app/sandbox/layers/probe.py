"""The probe layer: a click on the surface shows Phi, v and |v| of the field shown there
(a dot and a label at ``/probe``, the same in the panel).

The click's ray is met with the drawn surface here (:func:`ray_surface`); the callback
only records the point in the state, and the loop draws it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from app.sandbox.compute import FieldFrame
from app.sandbox.coords import places
from app.sandbox.layers.context import DrawContext, Layer, drop, set_content
from app.sandbox.safe_text import plain_text
from app.sandbox.state import SandboxState
from app.sandbox.surface import HeightMap
from qhcore.field import potential
from qhcore.types import Bounds, FloatArray, Point

__all__ = ["PROBE_HINT", "ProbeLayer", "ray_surface"]

PROBE_HINT = "_Click the surface to probe Phi and v there._"


def ray_surface(hm: HeightMap, bounds: Bounds, origin: FloatArray, direction: FloatArray
                ) -> Point | None:
    """Where a view ray first meets the drawn surface, (x, y) units, or None.

    >>> flat = HeightMap("phi", 0.0, 1.0, 1.0, 1.0, values=np.zeros((3, 3), np.float32),
    ...                  origin=(0.0, 0.0), spacing=(0.5, 0.5))
    >>> ray_surface(flat, ((0, 0), (1, 1)), np.array([0.5, 0.5, 2.0]), np.array([0, 0, -1.0]))
    (0.5, 0.5)
    """
    d = direction / max(float(np.linalg.norm(direction)), 1e-12)
    (x0, y0), (x1, y1) = bounds
    top = float(hm.z(np.array([hm.hi]))[0]) + 1e-6
    # march from where the ray enters the slab below the surface's top to where it leaves z=0
    t_lo = 0.0 if origin[2] <= top or d[2] >= 0 else (top - origin[2]) / d[2]
    t_hi = (-origin[2] / d[2]) if d[2] < 0 else t_lo + 4.0 * max(x1 - x0, y1 - y0)
    ts = np.linspace(t_lo, t_hi, 600)
    p = origin[None, :] + ts[:, None] * d[None, :]
    inside = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
    below = (p[:, 2] - hm.z_at(p[:, :2])) <= 0
    hit = np.flatnonzero(below & inside)
    if hit.size == 0:
        return None
    k = int(hit[0])
    a, b = (ts[k - 1], ts[k]) if k > 0 else (ts[0], ts[0])
    for _ in range(30):  # bisect the crossing
        m = 0.5 * (a + b)
        q = origin + m * d
        if q[2] - float(hm.z_at(q[None, :2])[0]) > 0:
            a = m
        else:
            b = m
    q = origin + b * d
    return float(q[0]), float(q[1])


class ProbeLayer(Layer):
    """Redrawn after a click and with every new frame (the field under the point moved)."""

    def __init__(self, state: SandboxState) -> None:
        self.state = state
        self.node: viser.FrameHandle | None = None
        self._frame: FieldFrame | None = None
        """The frame last drawn, what a click's ray meets (read on viser's thread pool)."""

    def on_surface_click(self, event: Any) -> None:
        """A click on the surface (``SceneNodePointerEvent``): probe where the ray meets it."""
        res = self._frame
        if res is None:
            return
        xy = ray_surface(res.height, self.state.scene.bounds,
                         np.asarray(event.ray_origin, dtype=float),
                         np.asarray(event.ray_direction, dtype=float))
        if xy is not None:
            self.state.set_probe(xy)

    def draw(self, ctx: DrawContext) -> None:
        self._frame = res = ctx.frame
        drop(self.node)
        self.node = None
        snap = ctx.snap
        if snap.probe is None:
            set_content(ctx.gui.probe, PROBE_HINT)
            return
        pt = np.array([snap.probe], dtype=np.float64)
        v = np.asarray(res.probe.velocity(pt), dtype=np.float64)[0]
        sp = float(np.hypot(*v))
        phi = None if res.probe.sensed is not None else float(potential(res.field, pt)[0])
        x, y = snap.probe
        extent = snap.scene.extent
        z = float(res.height.z_at(pt)[0]) + 0.01 * extent
        d = places(extent, 3)
        text = (f"({x:.{d}f}, {y:.{d}f}): " + (f"Phi = {phi:.4g}, " if phi is not None else "") +
                f"v = ({v[0]:.3g}, {v[1]:.3g}), |v| = {sp:.3g}")
        ctx.stats.probe = {"x": x, "y": y, "vx": float(v[0]), "vy": float(v[1]), "speed": sp,
                           **({"phi": phi} if phi is not None else {})}
        self.node = ctx.api.add_frame("/probe", show_axes=False, position=(x, y, z))
        ctx.api.add_icosphere("/probe/dot", radius=0.008 * extent, color=(255, 255, 255))
        ctx.api.add_label("/probe/label", text, anchor="bottom-left",
                          font_screen_scale=ctx.font, position=(0.0, 0.0, 0.0))
        which = "robot's field" if phi is None else "field"
        ctx.gui.probe.content = f"**Probe** ({which}) at {plain_text(text)}"
