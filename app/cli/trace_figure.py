"""The figure of a trace (:func:`qhcore.continuation.trace_critical_points`): the critical
points' x and y against the parameter, by kind, with the events marked and labelled.

Two panels share the parameter axis (labelled in words, :func:`app.cli.words.parameter_label`):
x above, y below. Each branch is a line whose colour and dash pattern say its kind
(:data:`app.cli.plot_style.KIND_STYLE`), numbered at its start as ``trace`` numbers it
(#0, #1, ...); each event is a dotted vertical line and a star where the branches meet,
labelled with its kind, what happens and the parameter's value.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from app.cli import plot_style as ps
from app.cli.plot_files import new_figure, save_figure, style
from app.cli.words import CHANGE_WORDS, parameter_label, parameter_symbol
from qhcore.continuation import Trace

DEFAULT_SIZE_IN = (6.5, 5.6)


def _num(v: float, digits: int) -> str:
    """``v`` to ``digits`` significant digits with a typographic minus (as the ticks)."""
    return f"{v:.{digits}g}".replace("-", "\N{MINUS SIGN}")
EVENT_COLOUR = "#000000"


def _label_spots(trace: Trace, k: int, span: tuple[float, float]) -> list[tuple[float, float]]:
    """Where to write each branch's number in panel ``k`` (0: x, 1: y): the point, of a
    few along the branch, farthest from every other branch (in panel-relative units)."""
    lo, hi = span
    ys = np.concatenate([b.positions[:, k] for b in trace.branches])
    yspan = float(np.ptp(ys)) or 1.0
    spots = []
    for i, b in enumerate(trace.branches):
        others = [np.column_stack(((o.values - lo) / (hi - lo), o.positions[:, k] / yspan))
                  for j, o in enumerate(trace.branches) if j != i]
        rest = np.concatenate(others) if others else np.empty((0, 2))
        best, best_d = (float(b.values[0]), float(b.positions[0, k])), -1.0
        for f in (0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 0.95):
            m = min(len(b.values) - 1, int(f * (len(b.values) - 1)))
            p = np.array([(b.values[m] - lo) / (hi - lo), b.positions[m, k] / yspan])
            d = float(np.min(np.hypot(*(rest - p).T))) if len(rest) else 1.0
            if d > best_d + 1e-9:
                best, best_d = (float(b.values[m]), float(b.positions[m, k])), d
        spots.append(best)
    return spots


def draw_trace(fig: Any, trace: Trace, title: str = "") -> list[Any]:
    """Draw ``trace`` on ``fig``: two axes (x, y against the parameter); returns them."""
    from matplotlib.lines import Line2D

    ax_x, ax_y = fig.subplots(2, 1, sharex=True)
    lo, hi = sorted(trace.range)
    seen: dict[str, Any] = {}
    for i, b in enumerate(trace.branches):
        st = ps.kind_style(b.kind)
        for k, ax in enumerate((ax_x, ax_y)):
            (line,) = ax.plot(b.values, b.positions[:, k], color=st.colour, ls=st.dash, lw=1.6,
                              zorder=3)
            line.set_gid(f"branch-{i}-{'xy'[k]}")
        seen.setdefault(b.kind, Line2D([], [], color=st.colour, ls=st.dash, lw=1.6,
                                       marker=st.marker, ms=5, mfc=st.colour, mec="#000000",
                                       markevery=[1], mew=0.6))
    for k, ax in enumerate((ax_x, ax_y)):
        for i, (v, c) in enumerate(_label_spots(trace, k, (lo, hi)) if trace.branches else []):
            ax.annotate(f"#{i}", (v, c), xytext=(0, 4), textcoords="offset points",
                        fontsize=7, color="#333333", ha="center", va="bottom", zorder=5,
                        bbox={"boxstyle": "round,pad=0.1", "fc": "#FFFFFF", "ec": "none",
                              "alpha": 0.8})
    for j, e in enumerate(trace.events, 1):
        met = " and ".join(dict.fromkeys(trace.branches[m].kind for m in e.branches))
        who = ", ".join(f"#{m}" for m in e.branches)
        words = (f"event {j}: {e.kind} at {parameter_symbol(trace.parameter)} = "
                 f"{_num(e.value, 4)}, ({_num(e.position[0], 3)}, {_num(e.position[1], 3)}): "
                 f"{met} ({who}) "
                 f"{CHANGE_WORDS.get(e.change, e.change)}")
        for k, ax in enumerate((ax_x, ax_y)):
            ax.axvline(e.value, color=EVENT_COLOUR, ls=(0, (1, 2)), lw=0.9, zorder=2)
            (star,) = ax.plot([e.value], [e.position[k]], marker="*", ms=11, mfc="#FFFFFF",
                              mec=EVENT_COLOUR, mew=1.0, ls="none", zorder=6)
            star.set_gid(f"event-{j}-{'xy'[k]}")
            ax.annotate(str(j), (e.value, e.position[k]), xytext=(6, -6),
                        textcoords="offset points", fontsize=7.5, fontweight="bold",
                        ha="left", va="top", zorder=7)
        seen[words] = Line2D([], [], color=EVENT_COLOUR, ls=(0, (1, 2)), lw=0.9, marker="*",
                             ms=10, mfc="#FFFFFF", mec=EVENT_COLOUR, markevery=[1])
    for ax in (ax_x, ax_y):
        ax.set_xlim(lo, hi)
        ax.grid(alpha=0.3, lw=0.5)
        ax.margins(y=0.12)
    ax_x.set_ylabel("x of the critical point (m)")
    ax_y.set_ylabel("y of the critical point (m)")
    ax_y.set_xlabel(parameter_label(trace.parameter))
    if not trace.branches:
        ax_x.text(0.5, 0.5, "no critical points inside the bounds in this range",
                  transform=ax_x.transAxes, ha="center", va="center")
    if title:
        ax_x.set_title(textwrap.fill(title, 80))
    kinds = {k: v for k, v in seen.items() if not k.startswith("event ")}
    events = {k: v for k, v in seen.items() if k.startswith("event ")}
    if kinds:  # the kinds where they cover least of the x panel, the events one a line below
        ax_x.legend(list(kinds.values()), list(kinds), loc="best", ncols=min(4, len(kinds)),
                    framealpha=0.92, handlelength=3.2)
    if events:
        fig.legend(list(events.values()), [textwrap.fill(w, 95) for w in events],
                   loc="outside lower center", ncols=1, frameon=False, handlelength=3.2)
    elif trace.branches:
        fig.legend([Line2D([], [], ls="none")],
                   ["no events: no two critical points meet in this range"],
                   loc="outside lower center", frameon=False, handlelength=0)
    return [ax_x, ax_y]


def write_trace_plot(path: Path, fmt: str, trace: Trace, *, title: str = "",
                     dpi: float, size_in: tuple[float, float] = DEFAULT_SIZE_IN,
                     key: str = "--out") -> None:
    """Write the trace's figure to ``path`` in ``fmt`` at ``dpi``."""
    with style():
        fig = new_figure(size_in, dpi)
        draw_trace(fig, trace, title)
        save_figure(fig, path, fmt, dpi, key)


def trace_title(scene_name: str, trace: Trace) -> str:
    lo, hi = trace.range
    return (f"{scene_name}: critical points as {parameter_symbol(trace.parameter)} runs from "
            f"{lo:g} to {hi:g}")

