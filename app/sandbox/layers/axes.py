"""The axes layer: x and y axes on the ground along the bounds' lower and left edges,
ticks at round values, labelled in scene units (``/axes``; the ticks and texts are
:func:`app.sandbox.guides.axis_labels`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import viser

from app.sandbox.guides import AXIS_FONT, axis_labels, nice_ticks
from app.sandbox.layers.context import DrawContext, Layer, drop, live

__all__ = ["AxesLayer", "AxisNodes"]


@dataclass
class AxisNodes:
    frame: viser.FrameHandle | None = None
    key: tuple[object, ...] | None = None
    labels: list[viser.LabelHandle] = field(default_factory=list)


class AxesLayer(Layer):
    """Redrawn only when the bounds, the labels' size or presentation mode change."""

    def __init__(self) -> None:
        self.nodes = AxisNodes()

    def draw(self, ctx: DrawContext) -> None:
        scene, nodes, api = ctx.scene, self.nodes, ctx.api
        presentation = ctx.snap.view.presentation
        key = (scene.bounds, round(ctx.font, 2), presentation)
        if live(nodes.frame) and key == nodes.key:
            return
        drop(nodes.frame)
        nodes.key = key
        (x0, y0), (x1, y1) = scene.bounds
        tick = 0.012 * scene.extent
        nodes.frame = api.add_frame("/axes", show_axes=False)
        xt, yt = nice_ticks(x0, x1), nice_ticks(y0, y1)
        segs = [[[x0, y0, 0.0], [x1, y0, 0.0]], [[x0, y0, 0.0], [x0, y1, 0.0]]]
        segs += [[[x, y0, 0.0], [x, y0 - tick, 0.0]] for x in xt]
        segs += [[[x0, y, 0.0], [x0 - tick, y, 0.0]] for y in yt]
        api.add_line_segments("/axes/lines", np.asarray(segs, dtype=np.float32), (40, 40, 40),
                              thickness=3.0 if presentation else 1.5,
                              thickness_units="screen")
        small = AXIS_FONT * ctx.font
        nodes.labels = [api.add_label(f"/axes/{spec.name}", spec.text, position=spec.position,
                                      anchor=spec.anchor, font_screen_scale=small)
                        for spec in axis_labels(scene)]

    def close_up(self, ctx: DrawContext, on: bool) -> None:
        if live(self.nodes.frame):
            assert self.nodes.frame is not None
            self.nodes.frame.visible = not on
