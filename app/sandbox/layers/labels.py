"""The labels layer: the critical points' markers and labels (``/critical``), the k_t
trace over the surface with its events (``/trace``) and its plot in the panel, and the
key's text, laid out together for the first tab's camera so that no label covers another,
the key or the axes' labels (:func:`app.sandbox.label_layout.declutter`).

Laid out again after every new frame, panel change or (at most every
:data:`LABEL_REFRESH_S`) camera move, at the size the tallest view asks for.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import viser
from numpy.typing import NDArray

from app.sandbox.analysis import CriticalMarker
from app.sandbox.guides import AXIS_FONT, axis_labels, key_html
from app.sandbox.label_layout import CameraView, Placement, declutter, label_box
from app.sandbox.layers.context import DrawContext, Layer, drop, set_content
from app.sandbox.markers import (
    EVENT_RGB,
    critical_text,
    event_text,
    kind_rgb,
    label_priority,
    label_texts,
    marker_rgb,
)
from app.sandbox.surface import HeightMap
from app.sandbox.trace import MAX_TRACE_OBSTACLES, too_many_html, trace_plot_svg
from qhcore.continuation import Trace
from qhcore.types import FloatArray

__all__ = ["LABEL_REFRESH_S", "CriticalNodes", "LabelsLayer", "TraceNodes", "draw_critical",
           "draw_trace", "trace_segments"]

LABEL_REFRESH_S = 0.25
"""Labels are laid out again at most this often while the camera moves."""
Lift = Callable[[FloatArray], FloatArray]


@dataclass
class CriticalNodes:
    """Marker and label handles, reused while the list of kinds is unchanged (a drag)."""

    frame: viser.FrameHandle | None = None
    key: tuple[object, ...] | None = None
    markers: list[viser.IcosphereHandle] = field(default_factory=list)
    labels: list[viser.LabelHandle] = field(default_factory=list)


def draw_critical(api: viser.SceneApi, nodes: CriticalNodes, points: list[CriticalMarker],
                  hm: HeightMap, extent: float, font: float = 1.0,
                  placements: Sequence[Placement] | None = None, lift: Lift | None = None
                  ) -> None:
    """A marker (coloured by kind, grey inside a body) and a label (kind and coordinates)
    per critical point outside the bodies. ``font`` is the labels' screen scale,
    ``placements`` their anchors and visibility (:func:`~app.sandbox.label_layout.declutter`);
    ``lift`` gives the lowest height each marker may sit at (above the bodies' drawn
    tops, so a point on a body's edge is not hidden under it)."""
    xy = np.array([c.position for c in points], dtype=np.float64).reshape(-1, 2)
    z = hm.z_at(xy) + 0.01 * extent
    if lift is not None and len(xy):
        z = np.maximum(z, lift(xy))
    anchors = tuple(p.anchor for p in placements) if placements is not None else None
    key = (tuple((c.kind, c.inside_obstacle, c.trap) for c in points), extent, round(font, 2),
           anchors)
    if nodes.frame is not None and key == nodes.key:
        for i, (c, zi) in enumerate(zip(points, z, strict=True)):
            nodes.markers[i].position = (c.position[0], c.position[1], float(zi))
            nodes.labels[i].text = critical_text(i, c, extent)
            nodes.labels[i].visible = _label_visible(c, placements, i)
        return
    nodes.key = key
    drop(nodes.frame)  # else markers of a longer previous list stay on screen
    nodes.frame = api.add_frame("/critical", show_axes=False)
    nodes.markers, nodes.labels = [], []
    for i, (c, zi) in enumerate(zip(points, z, strict=True)):
        nodes.markers.append(api.add_icosphere(
            f"/critical/p{i}", radius=0.012 * extent, color=marker_rgb(c),
            position=(c.position[0], c.position[1], float(zi)), subdivisions=2))
        anchor = placements[i].anchor if placements is not None else "bottom-center"
        nodes.labels.append(api.add_label(
            f"/critical/p{i}/label", critical_text(i, c, extent), position=(0.0, 0.0, 0.0),
            font_screen_scale=font, anchor=anchor,  # type: ignore[arg-type]
            visible=_label_visible(c, placements, i)))


def _label_visible(c: CriticalMarker, placements: Sequence[Placement] | None, i: int) -> bool:
    # Stagnation points inside a body are listed in the panel but not labelled: the robot
    # never gets there, and in block scenes their labels bury the rest.
    if c.inside_obstacle:
        return False
    return placements is None or placements[i].visible


@dataclass
class TraceNodes:
    """The k_t trace's handles: its paths, the points at the current k_t, the events."""

    frame: viser.FrameHandle | None = None
    paths: viser.LineSegmentsHandle | None = None
    now: viser.PointCloudHandle | None = None
    events: list[viser.IcosphereHandle] = field(default_factory=list)
    event_labels: list[viser.LabelHandle] = field(default_factory=list)
    key: object = None
    n_segments: int = 0


def trace_segments(trace: Trace, hm: HeightMap, extent: float, lift: Lift | None = None
                   ) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Every branch's path as segments on the surface (a hair above it and above the
    bodies' tops): (M, 2, 3) points and (M, 2, 3) RGB by the branch's kind."""
    segs, cols = [], []
    for b in trace.branches:
        if len(b.values) < 2:
            continue
        p = b.positions
        z = hm.z_at(p) + 0.006 * extent
        if lift is not None:
            z = np.maximum(z, lift(p))
        xyz = np.c_[p, z]
        segs.append(np.stack((xyz[:-1], xyz[1:]), axis=1))
        cols.append(np.broadcast_to(np.array(kind_rgb(b.kind), dtype=np.uint8),
                                    (len(p) - 1, 2, 3)))
    if not segs:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    return (np.concatenate(segs).astype(np.float32), np.concatenate(cols).astype(np.uint8))


def draw_trace(api: viser.SceneApi, nodes: TraceNodes, trace: Trace | None, hm: HeightMap,
               k_t: float, extent: float, visible: bool, *, font: float = 1.0,
               lift: Lift | None = None, placements: Sequence[Placement] | None = None
               ) -> None:
    """The trace over the surface: paths coloured by kind, a white dot on each path at the
    current k_t, each event a magenta marker with its label (``placements``: the labels'
    anchors and visibility, else all shown)."""
    if trace is None or not visible:
        if nodes.frame is not None:
            nodes.frame.visible = False
        return
    key = (id(trace), id(hm), round(font, 2),
           None if placements is None else tuple((p.anchor, p.visible) for p in placements))
    if nodes.frame is None or key != nodes.key:
        nodes.key = key
        drop(nodes.frame)
        nodes.frame = api.add_frame("/trace", show_axes=False)
        seg, rgb = trace_segments(trace, hm, extent, lift)
        nodes.n_segments = len(seg)
        nodes.paths = api.add_line_segments("/trace/paths", seg, rgb, thickness=3.0,
                                            thickness_units="screen") if len(seg) else None
        nodes.events, nodes.event_labels = [], []
        for i, e in enumerate(trace.events):
            xy = e.position.reshape(1, 2)
            z = hm.z_at(xy) + 0.01 * extent
            if lift is not None:
                z = np.maximum(z, lift(xy))
            nodes.events.append(api.add_icosphere(
                f"/trace/e{i}", radius=0.011 * extent, color=EVENT_RGB,
                position=(float(e.position[0]), float(e.position[1]), float(z[0])),
                subdivisions=1))
            shown = placements is None or (i < len(placements) and placements[i].visible)
            anchor = placements[i].anchor if placements is not None and i < len(placements) \
                else "bottom-center"
            nodes.event_labels.append(api.add_label(
                f"/trace/e{i}/label", event_text(e.kind, e.value), position=(0.0, 0.0, 0.0),
                font_screen_scale=font, anchor=anchor,  # type: ignore[arg-type]
                visible=shown))
        nodes.now = None
    nodes.frame.visible = True
    now = trace.at(k_t)
    if now:
        p = np.array([q for _, q in now], dtype=np.float64)
        z = hm.z_at(p) + 0.014 * extent
        if lift is not None:
            z = np.maximum(z, lift(p) + 0.004 * extent)
        pts = np.c_[p, z].astype(np.float32)
        nodes.now = api.add_point_cloud("/trace/now", pts, np.full((len(p), 3), 255, np.uint8),
                                        point_size=0.022 * extent, point_shape="circle")
    elif nodes.now is not None:
        nodes.now.visible = False


class LabelsLayer(Layer):
    def __init__(self) -> None:
        self.critical = CriticalNodes()
        self.trace = TraceNodes()
        self.laid_out = 0.0
        """When the labels were last laid out (monotonic s)."""

    def due(self) -> bool:
        """A camera move should lay the labels out again (not more than every
        :data:`LABEL_REFRESH_S`)."""
        return time.monotonic() - self.laid_out > LABEL_REFRESH_S

    def draw(self, ctx: DrawContext) -> None:
        res, snap, scene = ctx.frame, ctx.snap, ctx.scene
        font = ctx.font
        self.laid_out = time.monotonic()
        xy = np.array([c.position for c in res.critical], dtype=np.float64).reshape(-1, 2)
        z = res.height.z_at(xy) + 0.01 * scene.extent if len(xy) else np.zeros(0)
        z = np.maximum(z, ctx.lift(xy)) if len(xy) else z
        placements = None
        texts: list[str] = []
        trace = res.trace if snap.view.trace else None
        events = list(trace.events) if trace is not None else []
        ev_xy = np.array([e.position for e in events], dtype=np.float64).reshape(-1, 2)
        ev_xyz = np.c_[ev_xy, res.height.z_at(ev_xy) + 0.01 * scene.extent] \
            if events else np.zeros((0, 3))
        cams = [c.camera for c in ctx.target.clients() if c.camera.update_timestamp]
        st = ctx.stats
        if cams and (len(xy) or events):
            cam = cams[0]
            view = CameraView(tuple(cam.position), tuple(cam.look_at),
                              tuple(cam.up_direction), float(cam.fov),
                              float(cam.image_width), float(cam.image_height))
            marker_px = 0.012 * scene.extent  # lift the labels off their markers
            # keep clear of the key (bottom left) and of the axes' own labels
            blocked = [(0.0, view.height_px - 150.0 * font, view.width_px * 0.46,
                        view.height_px)]
            specs = axis_labels(scene)
            ax_px, ax_front = view.project(np.array([a.position for a in specs]))
            blocked += [label_box(p, a.text, AXIS_FONT * font, a.anchor)
                        for a, p, f in zip(specs, ax_px, ax_front, strict=True) if f]
            texts = label_texts(res.critical, scene.extent)
            prio = label_priority(res.critical)
            pts = np.c_[xy, z + marker_px].reshape(-1, 3)
            if events:
                # the trace's events take part: their labels never cover a point's
                pts = np.concatenate((pts, ev_xyz + np.array([0.0, 0.0, marker_px])))
                texts += [event_text(e.kind, e.value) for e in events]
                prio += [1] * len(events)
            placements = declutter(pts, texts, prio, view, font, blocked=blocked)
            st.blocked_boxes = blocked
        n_crit = len(res.critical)
        draw_critical(ctx.api, self.critical, res.critical, res.height, scene.extent,
                      font=font, placements=None if placements is None else placements[:n_crit],
                      lift=ctx.lift)
        draw_trace(ctx.api, self.trace, trace, res.height, scene.field.k_t, scene.extent,
                   visible=trace is not None and not ctx.inspecting, font=font, lift=ctx.lift,
                   placements=None if placements is None else placements[n_crit:])
        g = ctx.gui
        g.trace_plot.visible = snap.view.trace
        if snap.view.trace:
            n_obstacles = len(scene.obstacles)
            set_content(g.trace_plot, too_many_html(n_obstacles)
                        if n_obstacles > MAX_TRACE_OBSTACLES else trace_plot_svg(
                            trace, scene.field.k_t, busy=snap.dragging))
        st.trace_events = [(e.kind, e.value) for e in events]
        st.trace_branches = len(trace.branches) if trace is not None else 0
        st.trace_ms = res.trace_ms
        if self.critical.frame is not None:
            self.critical.frame.visible = not ctx.inspecting
        st.font = font
        st.label_visible = [lab.visible for lab in self.critical.labels]
        st.label_boxes = [p.box if p.visible else None for p in placements] \
            if placements is not None else []
        st.label_texts = texts if placements is not None else []
        set_content(g.key, key_html(ctx.surface, res.height, res.line_speeds
                                    if snap.view.show_streamlines else None,
                                    snap.view.presentation))

    def close_up(self, ctx: DrawContext, on: bool) -> None:
        if self.critical.frame is not None:
            self.critical.frame.visible = not on
