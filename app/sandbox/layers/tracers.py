"""The tracers layer: particles flowing with the field shown (``/field/tracers``), advanced
by the loop's wall clock while *Tracer particles* is on; their motion is
:class:`app.sandbox.tracers.Tracers`."""

from __future__ import annotations

import numpy as np
import viser

from app.sandbox.layers.context import DrawContext, Layer, drop
from app.sandbox.tracers import Tracers
from qhcore.field import inside_obstacles

__all__ = ["MAX_STEP_S", "TracersLayer"]

MAX_STEP_S = 0.1
"""A frame advances the particles by at most this much (after a stall they do not jump)."""


class TracersLayer(Layer):
    """Removed when switched off or during a close-up; ``seed`` makes a tab's particles
    the same every run."""

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed
        self.particles: Tracers | None = None
        self.node: viser.PointCloudHandle | None = None

    def draw(self, ctx: DrawContext) -> None:
        snap, res = ctx.snap, ctx.frame
        if not snap.view.tracers or ctx.inspecting:
            drop(self.node)
            self.node = None
            self.particles = None
            return
        scene = snap.scene
        if self.particles is None or self.particles.bounds != scene.bounds:
            self.particles = Tracers.spawn(scene.bounds, seed=self.seed)
        f = res.field
        self.particles = self.particles.advance(
            res.probe.velocity, lambda p: inside_obstacles(f, p), min(ctx.wall_s, MAX_STEP_S),
            scene.extent)
        xy = self.particles.xy
        z = res.height.z_at(xy) + 0.006 * scene.extent
        pts = np.c_[xy, z].astype(np.float32)
        size = 0.006 * scene.extent * (1.6 if snap.view.presentation else 1.0)
        self.node = ctx.api.add_point_cloud("/field/tracers", pts, colors=(255, 255, 255),
                                            point_size=size, point_shape="circle")
        ctx.stats.tracers += 1
