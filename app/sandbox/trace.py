"""The sandbox's "Trace k_t": every critical point's path as k_t runs over the slider's
range (:mod:`qhcore.continuation`), and its small plot.

Pure (no viser): the trace is computed with the field frame (in a worker process). It
depends on the scene without its k_t: the loop sends the last frame's trace along when
that part is unchanged, so moving the k_t slider only moves the "now" markers, and an edit
(a drag) computes a new trace, coarse while the drag lasts. Every trace passes through
the critical points on screen (they are followed both ways if the trace's searches
missed them), so a pair that lives only between two coarse searches is still drawn.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qhcore.continuation import Trace, trace_critical_points
from qhcore.scene import Scene

__all__ = ["K_T_RANGE", "MAX_TRACE_OBSTACLES", "TRACE_DRAG", "TRACE_IDLE", "TraceSpec",
           "covers", "frame_trace", "too_many_html", "trace_key", "trace_plot_svg"]

K_T_RANGE = (-5.0, 5.0)
"""The k_t slider's range: the trace covers all of it."""
MAX_TRACE_OBSTACLES = 30
"""Scenes with more obstacles are not traced: a trace of 30 (29 saddles) takes about 0.3 s
while dragging and 0.7 s at rest, one of 200 would take seconds of a worker shared with
the class (and draws a tangle)."""


@dataclass(frozen=True)
class TraceSpec:
    """How finely to trace: grid steps over the range, a full search every so many."""

    steps: int
    search_every: int


TRACE_IDLE = TraceSpec(200, 2)
"""At rest: k_t steps of 0.05 (branches refine where they need to), a search every 0.1."""
TRACE_DRAG = TraceSpec(40, 4)
"""While dragging: steps of 0.25, a search every 1 (besides the points on screen, pairs
born and gone within 1 of k_t are missed until the drag ends)."""


def trace_key(scene: Scene, human_xy: tuple[float, float] | None = None) -> Scene:
    """The part of a scene a trace over k_t depends on (hashable): the field's keys
    without k_t, the human where it is now."""
    human = scene.human
    if human is not None and human_xy is not None:
        human = human.model_copy(update={"position": (float(human_xy[0]),
                                                      float(human_xy[1]))})
    return scene.model_copy(update={
        "name": "-", "description": "", "robot": None, "simulation": None, "lesson": (),
        "field": scene.field.model_copy(update={"k_t": 0.0}), "human": human})


def frame_trace(key: Scene, spec: TraceSpec, k_t: float,
                known: Sequence[tuple[tuple[float, float], str]] = (),
                reuse: Trace | None = None,
                progress: Callable[[int, int], None] | None = None) -> tuple[Trace, bool]:
    """The trace for a frame: ``reuse`` (the last frame's, same key) when it passes through
    every critical point ``known`` at the scene's ``k_t`` (``(position, kind)``: the
    points on screen), else a new one that does; and whether it was computed.
    ``progress(k, steps)`` after each step (a stale frame's trace stops there)."""
    if reuse is not None and covers(reuse, k_t, known, key.extent):
        return reuse, False
    tr = trace_critical_points(key, "field.k_t", K_T_RANGE, spec.steps,
                               search_every=spec.search_every, progress=progress,
                               known=[(k_t, p, kind) for p, kind in known])
    return tr, True


def covers(trace: Trace, k_t: float, known: Sequence[tuple[tuple[float, float], str]],
           extent: float) -> bool:
    """Every known point (not degenerate) lies on a branch of its kind at ``k_t``."""
    alive = [(trace.branches[i].kind, p) for i, p in trace.at(k_t)]
    for p, kind in known:
        if kind == "degenerate":
            continue
        if not any(k == kind and math.dist(p, q) <= 0.01 * extent for k, q in alive):
            return False
    return True


_KIND_HEX = {"saddle": "#e63c3c", "stable node": "#28a0ff", "unstable node": "#ff9600"}
EVENT_HEX = "#e600e6"


def kind_hex(kind: str) -> str:
    return _KIND_HEX.get(kind, "#a0a0a0")


def _polyline(xs: NDArray[np.float64], ys: NDArray[np.float64]) -> str:
    return " ".join(f"{x:.1f},{y:.1f}" for x, y in zip(xs, ys, strict=True))


def too_many_html(n_obstacles: int) -> str:
    return ("<div data-trace-events='-1' style='font-size:0.8em'>Trace k_t follows scenes of "
            f"at most {MAX_TRACE_OBSTACLES} obstacles; this one has {int(n_obstacles)}.</div>")


def trace_plot_svg(trace: Trace | None, k_t: float, *, busy: bool = False) -> str:
    """Two small charts, x and y of every branch against k_t (coloured by kind), the
    events as magenta dots, the current k_t as a dashed line; an HTML string (numbers
    only: nothing from a scene file reaches it)."""
    if trace is None:
        return "<div style='font-size:0.8em;opacity:0.7'>computing the trace…</div>"
    w, h, left, top, gap = 300.0, 78.0, 44.0, 6.0, 16.0
    lo, hi = trace.range
    sx = (w - left - 6) / (hi - lo)

    def px(t: NDArray[np.float64] | float) -> NDArray[np.float64]:
        return left + (np.asarray(t, dtype=np.float64) - lo) * sx

    parts = [f"<svg data-trace-plot='1' width='{w:.0f}' height='{2 * h + gap + 18:.0f}' "
             "xmlns='http://www.w3.org/2000/svg' style='font:10px sans-serif'>"]
    for row, (coord, name) in enumerate(((0, "x"), (1, "y"))):
        y0 = top + row * (h + gap)
        vals = [b.positions[:, coord] for b in trace.branches]
        if vals:
            allv = np.concatenate(vals)
            vmin, vmax = float(allv.min()), float(allv.max())
        else:
            vmin, vmax = -1.0, 1.0
        if vmax - vmin < 1e-9:
            vmin, vmax = vmin - 0.5, vmax + 0.5

        def py(v: NDArray[np.float64] | float, y0: float = y0, vmin: float = vmin,
               vmax: float = vmax) -> NDArray[np.float64]:
            return y0 + h - (np.asarray(v, dtype=np.float64) - vmin) / (vmax - vmin) * h

        parts.append(f"<rect x='{left}' y='{y0}' width='{w - left - 6}' height='{h}' "
                     "fill='none' stroke='#888' stroke-width='0.5'/>")
        parts.append(f"<text x='2' y='{y0 + 10}' fill='currentColor'>{name}</text>")
        parts.append(f"<text x='{left - 3}' y='{y0 + 9}' text-anchor='end' "
                     f"fill='currentColor'>{vmax:.3g}</text>")
        parts.append(f"<text x='{left - 3}' y='{y0 + h}' text-anchor='end' "
                     f"fill='currentColor'>{vmin:.3g}</text>")
        for i, b in enumerate(trace.branches):
            parts.append(f"<polyline data-branch='{i}' data-kind='{html.escape(b.kind)}' "
                         f"points='{_polyline(px(b.values), py(b.positions[:, coord]))}' "
                         f"fill='none' stroke='{kind_hex(b.kind)}' stroke-width='1.6'/>")
        for e in trace.events:
            parts.append(f"<circle data-event='{e.kind}' cx='{float(px(e.value)):.1f}' "
                         f"cy='{float(py(e.position[coord])):.1f}' r='3.5' "
                         f"fill='{EVENT_HEX}'/>")
        if lo <= k_t <= hi:
            xk = float(px(k_t))
            parts.append(f"<line data-now='{k_t:.4g}' x1='{xk:.1f}' x2='{xk:.1f}' y1='{y0}' "
                         f"y2='{y0 + h}' stroke='currentColor' stroke-dasharray='3,2'/>")
    yb = top + 2 * h + gap + 10
    parts.append(f"<text x='{left}' y='{yb}' fill='currentColor'>{lo:g}</text>")
    parts.append(f"<text x='{w - 6}' y='{yb}' text-anchor='end' fill='currentColor'>"
                 f"{hi:g}</text>")
    parts.append(f"<text x='{(left + w) / 2:.0f}' y='{yb}' text-anchor='middle' "
                 f"fill='currentColor'>k_t = {k_t:.3g}{' (drag: coarse)' if busy else ''}"
                 "</text></svg>")
    events = "; ".join(f"{e.kind} at k_t = {e.value:.4f} ({e.change})" for e in trace.events)
    note = events if events else "no events: no two critical points meet for k_t in " \
        f"[{lo:g}, {hi:g}]"
    return "".join(parts) + f"<div data-trace-events='{len(trace.events)}' " \
        f"style='font-size:0.8em'>{html.escape(note)}</div>"
