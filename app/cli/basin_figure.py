"""The figure of a basin map (:func:`qhcore.sim.basin_map`): the outcome of a robot started
at every grid node, with the scene's bodies and goal drawn over it.

Each start's cell is coloured by its outcome (Okabe-Ito) and, for every outcome but
"reached the goal", hatched with that outcome's own pattern, so the map reads in greyscale;
the legend says the outcomes in words with their counts. The obstacles (true size, black),
the goal (diamond and arrival circle) and the human's start are drawn on top: a start
inside a body is a collision at t = 0, hidden under the body.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from app.cli import plot_style as ps
from app.cli import scene_figure as sf
from app.cli.plot_files import fit_legend, new_figure, save_figure, style
from app.cli.words import outcome_label
from qhcore.scene import Scene
from qhcore.sim import STATUS_NAMES, BasinResult

HATCH_UPSAMPLE = 4
"""Sub-cells per cell side of the hatch masks (their edges follow the cells' to 1/8 cell)."""


def cell_extent(result: BasinResult) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) of the map: each start is the centre of its cell."""
    xs, ys = result.xs, result.ys
    dx = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
    dy = float(ys[1] - ys[0]) if len(ys) > 1 else 1.0
    return (float(xs[0]) - dx / 2, float(xs[-1]) + dx / 2, float(ys[0]) - dy / 2,
            float(ys[-1]) + dy / 2)


def draw_basin(fig: Any, result: BasinResult, scene: Scene | None, *, title: str = "") -> Any:
    """Draw the outcome map (and the scene's bodies and goal) on ``fig``; returns the axes."""
    import matplotlib
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    ax = fig.add_subplot()
    left, right, bottom, top = cell_extent(result)
    sf.setup_axes(ax, ((left, bottom), (right, top)))
    colours = [ps.outcome_style(name).colour for name in STATUS_NAMES]
    codes = np.clip(result.outcome, 0, len(STATUS_NAMES) - 1)
    image = ax.imshow(codes, origin="lower", cmap=ListedColormap(colours), vmin=-0.5,
                      vmax=len(STATUS_NAMES) - 0.5, extent=(left, right, bottom, top),
                      interpolation="nearest", zorder=0)
    image.set_gid("outcomes")
    ny, nx = codes.shape
    up = HATCH_UPSAMPLE
    sub_x = left + (np.arange(nx * up) + 0.5) * (right - left) / (nx * up)
    sub_y = bottom + (np.arange(ny * up) + 0.5) * (top - bottom) / (ny * up)
    handles, labels = [], []
    for code, name in enumerate(STATUS_NAMES):
        count = int((codes == code).sum())
        if not count:
            continue
        st = ps.outcome_style(name)
        if st.hatch:
            mask = np.kron((codes == code).astype(float), np.ones((up, up)))
            with matplotlib.rc_context({"hatch.color": "#1a1a1a", "hatch.linewidth": 0.5}):
                hatch = ax.contourf(sub_x, sub_y, mask, levels=[0.5, 1.5], colors="none",
                                    hatches=[st.hatch], zorder=0.5)
            hatch.set_gid(f"hatch-{name}")
        handles.append(Patch(facecolor=st.colour, edgecolor="#1a1a1a", hatch=st.hatch,
                             lw=0.5))
        labels.append(f"{outcome_label(name)} ({count} starts)")
    key = sf.Key()
    if scene is not None:
        view = ((left, bottom), (right, top))
        sf.draw_bodies(ax, scene.obstacles, key, view=view)
        if scene.goal is not None:
            sf.draw_goal(ax, scene.goal, key, label="the human's goal"
                         if scene.human is not None else "goal")
        if scene.human is not None:
            sf.draw_human(ax, scene.human, key, planned_path=False, circles=False)
    for label, handle in key.handles.items():
        handles.append(handle)
        labels.append(label)
    if title:
        ax.set_title(textwrap.fill(title, 70))
    fit_legend(fig, handles, labels, most=2, loc="outside lower center", frameon=False)
    return ax


def basin_title(scene: Scene | None, k_t: float | None, duration: float | None) -> str:
    if scene is None:
        return "Outcome by start position"
    bits = [] if k_t is None else [f"k_t = {k_t:g}"]
    if duration is not None:
        bits.append(f"runs of {duration:g} s")
    return f"Outcome by start position: {scene.name}" + (f" ({', '.join(bits)})" if bits
                                                          else "")


def default_size(result: BasinResult, width: float = 6.0) -> tuple[float, float]:
    left, right, bottom, top = cell_extent(result)
    return width, round(min(max((width - 0.9) * (top - bottom) / (right - left) + 2.3, 3.5),
                            9.5), 2)


def write_basin_plot(path: Path, fmt: str, result: BasinResult, scene: Scene | None, *,
                     dpi: float, title: str = "", size_in: tuple[float, float] | None = None,
                     key: str = "--png") -> None:
    """Write the outcome map to ``path`` in ``fmt`` at ``dpi``."""
    with style():
        fig = new_figure(size_in or default_size(result), dpi)
        draw_basin(fig, result, scene, title=title)
        save_figure(fig, path, fmt, dpi, key)
