"""The field layer: the height surface, the streamlines and the command arrows of a field
frame (``/field/*``), and what the panel says about that frame (the colour legend, the
table and list of critical points).

The frame comes computed from the compute pool; drawing it is sending its arrays.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.sandbox.guides import legend_html
from app.sandbox.layers.context import DrawContext, Layer, set_content
from app.sandbox.markers import critical_markdown, point_options
from app.sandbox.wire import SURFACE_NODE

__all__ = ["FieldLayer", "FieldNodes"]


@dataclass
class FieldNodes:
    """Handles of the field layer."""

    surface: viser.GlbHandle | None = None
    streamlines: viser.LineSegmentsHandle | None = None
    arrows: viser.SceneNodeHandle | None = None


def draw_surface(api: viser.SceneApi, nodes: FieldNodes, glb: bytes, visible: bool) -> int:
    """Replace the height surface (GLB bytes from the compute pool); returns their size."""
    nodes.surface = api.add_glb(SURFACE_NODE, glb, visible=visible,
                                cast_shadow=False, receive_shadow=False)
    return len(glb)


def draw_streamlines(api: viser.SceneApi, nodes: FieldNodes, points: NDArray[np.float32],
                     colors: NDArray[np.uint8], visible: bool) -> int:
    """One line-segments node for every streamline: ``points`` (M, 2, 3) already on the
    surface, ``colors`` (M, 2, 3) RGB. Returns the payload size, bytes."""
    if len(points) == 0 or not visible:
        if nodes.streamlines is not None:
            nodes.streamlines.visible = False
        return 0
    nodes.streamlines = api.add_line_segments(
        "/field/streamlines", points, colors, thickness=1.5, thickness_units="screen")
    return points.nbytes + colors.nbytes


def draw_arrows(api: viser.SceneApi, nodes: FieldNodes, points: NDArray[np.float32],
                colors: NDArray[np.uint8], extent: float, visible: bool) -> None:
    """Arrows of the shown command field (computed with the frame) on a coarse grid."""
    if not visible or len(points) == 0:
        if nodes.arrows is not None:
            nodes.arrows.visible = False
        return
    nodes.arrows = api.add_arrows("/field/arrows", points, colors,
                                  shaft_radius=0.002 * extent, head_radius=0.006 * extent,
                                  head_length=0.012 * extent)


class FieldLayer(Layer):
    """Draws a new field frame; a click on the surface calls ``on_click(event)``."""

    def __init__(self, on_click: Callable[[Any], None] | None = None) -> None:
        self.nodes = FieldNodes()
        self.on_click = on_click

    def draw(self, ctx: DrawContext) -> None:
        res, v, scene = ctx.frame, ctx.snap.view, ctx.scene
        t0 = time.perf_counter()
        nbytes = draw_surface(ctx.api, self.nodes, res.surface_glb, visible=not ctx.inspecting)
        if self.nodes.surface is not None and self.on_click is not None:
            self.nodes.surface.on_click(self.on_click)
        nbytes += draw_streamlines(ctx.api, self.nodes, res.line_points, res.line_colors,
                                   v.show_streamlines and not ctx.inspecting)
        draw_arrows(ctx.api, self.nodes, res.arrow_points, res.arrow_colors, scene.extent,
                    v.show_arrows and not ctx.inspecting)
        g = ctx.gui
        set_content(g.legend, legend_html(ctx.surface, res.height.quantiles))
        set_content(g.critical_list, critical_markdown(res.critical, res.rest_annuli,
                                                        res.critical_done, scene.extent))
        opts = point_options(res.critical)
        if tuple(g.critical_select.options) != opts:
            g.critical_select.options = opts
        st = ctx.stats
        st.updates += 1
        st.last_compute_ms = res.compute_ms
        st.last_draw_ms = 1e3 * (time.perf_counter() - t0)
        st.last_bytes = nbytes
        st.critical = list(res.critical)
        st.n_segments = len(res.line_points)
        st.n_vertices = res.nx * res.ny

    def close_up(self, ctx: DrawContext, on: bool) -> None:
        v = ctx.snap.view
        if self.nodes.surface is not None:
            self.nodes.surface.visible = not on
        if self.nodes.streamlines is not None:
            self.nodes.streamlines.visible = not on and v.show_streamlines
        if self.nodes.arrows is not None:
            self.nodes.arrows.visible = not on and v.show_arrows

