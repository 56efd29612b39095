"""What says what the view shows: the key (in the view's corner), the panel's legend and
the axes' ticks and labels.

The key's HTML (:func:`key_html`) names the surface quantity and its colour range with
units, the critical-point markers by kind, and the streamlines' colours exactly as drawn
(the black-red-yellow-white ramp over the 5th-95th percentile of the lines' speeds); the
page mirrors it over the 3D view (:mod:`app.sandbox.page`). The axes
(:mod:`app.sandbox.layers.axes` draws them) run along the bounds' lower and left edges on
the ground, with ticks at round values in scene units (:func:`axis_labels`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from app.sandbox.markers import INSIDE_RGB, KIND_RGB, TRAP_RGB
from app.sandbox.surface import HeightMap, colormap, hot_colours
from qhcore.scene import Scene

__all__ = ["AXIS_FONT", "AxisLabel", "axis_labels", "key_html", "legend_html", "nice_ticks",
           "tick_texts"]

MARKERS = (("saddle", KIND_RGB["saddle"]), ("stable node", KIND_RGB["stable node"]),
           ("trap (robot's view)", TRAP_RGB), ("inside a body", INSIDE_RGB))
"""Marker colours of the key (the markers' own: app.sandbox.markers)."""
AXIS_FONT = 0.85
"""The axes' labels' size relative to the critical points' labels."""


def nice_ticks(lo: float, hi: float, target: int = 5) -> NDArray[np.float64]:
    """Round tick values (0.5, 1, 2, 2.5 or 5 times a power of ten apart, about ``target``
    of them) inside ``[lo, hi]``.

    >>> nice_ticks(-1.5, 1.5).tolist()
    [-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5]
    >>> nice_ticks(-80, 80).tolist()
    [-75.0, -50.0, -25.0, 0.0, 25.0, 50.0, 75.0]
    """
    span = hi - lo
    if not span > 0:
        return np.array([lo])
    raw = span / max(target, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (0.5, 1, 2, 2.5, 5, 10)),
               key=lambda st: abs(span / st - target))
    first = math.ceil(lo / step - 1e-9) * step
    ticks = np.arange(first, hi + 1e-9 * step, step)
    return np.round(ticks / step) * step + 0.0


def _gradient(colours: NDArray[np.uint8]) -> str:
    stops = ",".join(f"rgb({r},{g},{b})" for r, g, b in colours.tolist())
    return f"linear-gradient(to right,{stops})"


def _fmt(v: float, digits: int = 3) -> str:
    return f"{v:.{digits}g}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


def tick_texts(ticks: NDArray[np.float64]) -> list[str]:
    """The ticks' labels with as many significant digits as tell them apart (3 at least):
    bounds far from the origin need more (1000.0002 and 1000.0004, not 1e3 twice).

    >>> tick_texts(nice_ticks(-1.5, 1.5))
    ['-1.5', '-1', '-0.5', '0', '0.5', '1', '1.5']
    >>> tick_texts(nice_ticks(1000.0, 1000.001))
    ['1000', '1000.0002', '1000.0004', '1000.0006', '1000.0008', '1000.001']
    >>> tick_texts(nice_ticks(-9.99e7, -9.98e7))[:2]
    ['-9.99e7', '-9.988e7']
    """
    if len(ticks) < 2:
        return [_fmt(float(v)) for v in ticks]
    step = float(np.min(np.diff(ticks)))
    for digits in range(3, 17):
        if all(abs(float(f"{v:.{digits}g}") - v) <= 1e-6 * step for v in ticks):
            break
    return [_fmt(float(v), digits) for v in ticks]


MODE_TEXT = {"phi": ("Phi, the potential (v = -grad Phi)", "m^2/s"),
             "log_speed": ("log10 |v|, the speed", "log10 m/s"),
             "robot": ("log10 |v| of the field the robot follows", "log10 m/s")}


def key_html(mode: str, hm: HeightMap, line_speeds: tuple[float, float] | None,
             presentation: bool = False) -> str:
    """The key as HTML (numbers and fixed words only: it is injected into the page)."""
    what, unit = MODE_TEXT.get(mode, (mode, ""))
    q = list(hm.quantiles) or [hm.lo, hm.hi]
    ticks = [q[round(i * (len(q) - 1) / 4)] for i in range(5)]
    t = np.linspace(0.0, 1.0, 9)
    bar = _gradient(colormap(t))
    size = "15px" if presentation else "12px"
    spans = "".join(f"<span>{_fmt(v)}</span>" for v in ticks)
    rows = [f'<div style="font-weight:600">Surface: {what}</div>',
            f'<div style="height:10px;border-radius:3px;background:{bar}"></div>',
            f'<div style="display:flex;justify-content:space-between;gap:6px">{spans}</div>',
            f'<div style="opacity:0.75">colour and height, {unit}; clipped at the 2nd and '
            "98th percentiles; black: inside a body</div>"]
    if line_speeds is not None:
        lo, hi = line_speeds
        ramp = _gradient(hot_colours(t))
        rows += ['<div style="font-weight:600;margin-top:4px">Streamlines: speed |v|, m/s'
                 "</div>",
                 f'<div style="height:8px;border-radius:3px;background:{ramp}"></div>',
                 f'<div style="display:flex;justify-content:space-between"><span>{_fmt(lo)}'
                 f"</span><span>{_fmt(hi)}</span></div>"]
    dots = "".join(
        f'<span style="white-space:nowrap;margin-right:8px"><span style="display:inline-block;'
        f'width:9px;height:9px;border-radius:50%;background:rgb{c};margin-right:3px"></span>'
        f"{name}</span>" for name, c in MARKERS)
    rows.append(f'<div style="margin-top:4px">{dots}</div>')
    return (f'<div class="qh-key-source" data-mode="{mode}" style="display:none;'
            f'font-size:{size}">{"".join(rows)}</div>')


@dataclass(frozen=True)
class AxisLabel:
    """One axis label: its text, where it is (world, m) and which of its sides is there."""

    name: str
    """Its node's name under /axes."""
    text: str
    position: tuple[float, float, float]
    anchor: Literal["top-center", "center-right", "top-right"]


def axis_labels(scene: Scene) -> list[AxisLabel]:
    """The axes' tick values and names (what :func:`draw_axes` labels), so the critical
    points' labels can keep clear of them.

    >>> from qhcore.scene import resolve_scene
    >>> [a.text for a in axis_labels(resolve_scene("fig1_two_obstacles_kt0"))][-2:]
    ['x, m', 'y, m']
    """
    (x0, y0), (x1, y1) = scene.bounds
    tick = 0.012 * scene.extent
    xt, yt = nice_ticks(x0, x1), nice_ticks(y0, y1)
    out = [AxisLabel(f"x{i}", text, (float(x), y0 - 1.8 * tick, 0.0), "top-center")
           for i, (x, text) in enumerate(zip(xt, tick_texts(xt), strict=True))]
    out += [AxisLabel(f"y{len(xt) + i}", text, (x0 - 1.8 * tick, float(y), 0.0),
                      "center-right")
            for i, (y, text) in enumerate(zip(yt, tick_texts(yt), strict=True))]
    out.append(AxisLabel("x_name", "x, m", (x1, y0 - 4 * tick, 0.0), "top-right"))
    out.append(AxisLabel("y_name", "y, m", (x0 - 4 * tick, y1, 0.0), "center-right"))
    return out


def legend_html(mode: str, quantiles: tuple[float, ...]) -> str:
    """The panel's legend: a CSS gradient bar (viridis stops) labelled with the values at
    0, 25, 50, 75, 100 % of the colour map (the map follows the values' quantiles between
    the clip limits)."""
    stops = "#440154,#472c7a,#3b518b,#2c718e,#21908d,#27ad81,#5cc863,#aadc32,#fde725"
    label = {"phi": "Phi", "log_speed": "log10 |v|",
             "robot": "log10 |v| of the robot's own field"}.get(mode, mode)
    q = list(quantiles) or [0.0, 1.0]
    ticks = [q[round(i * (len(q) - 1) / 4)] for i in range(5)]
    spans = "".join(f"<span>{v:.3g}</span>" for v in ticks)
    return (
        f'<div style="font-size:0.8em;padding:0 0.5em">Colour: {label}, clipped at the 2nd '
        f'and 98th percentiles; height: the same, linear'
        f'<div style="height:10px;border-radius:3px;background:linear-gradient(to right,{stops})">'
        f'</div><div style="display:flex;justify-content:space-between">{spans}</div>'
        f'<div>Streamlines: black-red-yellow = slow to fast</div></div>'
    )
