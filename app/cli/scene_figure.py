"""A scene drawn as the paper draws it, one function per layer, on a matplotlib ``Axes``.

Layers: the surface (the potential Phi's filled contours, or log10 |v|), streamlines
(:func:`qhcore.streamlines.trace_streamlines`), the obstacles at their true size (black
squares or discs; a point element as a dot), the goal (a diamond and its arrival circle),
the human (a small disc, its path through the waypoints, its follow and safety circles),
the robot (a marker with its heading, or the car's body and wheels, and its sensor range
as a circle with radials, as in the paper's Fig. 4), the critical points (a marker shape
and colour per kind, labelled in words with their position) and trajectories with time
marks. Every layer adds its entries to a :class:`Key` (the legend, in words) and gives its
artists an SVG id (``gid``: ``obstacle-0``, ``goal``, ``robot-path``, ...), so the figures
can be checked.

Positions are in the scene's units (metres in every shipped scene: the axes say so).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.cli import plot_style as ps
from app.cli.plot_files import fit_legend
from qhcore.critical import CriticalPoint
from qhcore.field import CompiledField, sample_grid
from qhcore.robots import car_footprint
from qhcore.scene import Goal, Human, Obstacle, Scene
from qhcore.sim import World
from qhcore.streamlines import even_seeds, trace_streamlines

Bounds = tuple[tuple[float, float], tuple[float, float]]
Surface = Literal["phi", "log_speed", "none"]
UNIT = "m"
SURFACE_LABELS = {
    "phi": "potential Φ (m²/s)",
    "log_speed": "log₁₀ speed |v| (|v| in m/s)",
}


class Key:
    """The legend's entries in words, in the order they were first added, each once."""

    def __init__(self) -> None:
        self.handles: dict[str, Any] = {}

    def add(self, label: str, handle: Any) -> None:
        self.handles.setdefault(label, handle)

    def draw(self, fig: Any, ncols: int = 3) -> Any:
        """The legend under the axes (outside them: it covers nothing), in as many
        columns, up to ``ncols``, as fit."""
        if not self.handles:
            return None
        return fit_legend(fig, list(self.handles.values()), list(self.handles), most=ncols,
                          loc="outside lower center", frameon=False, handlelength=2.6,
                          columnspacing=1.4)


def _line(**kw: Any) -> Any:
    from matplotlib.lines import Line2D

    return Line2D([], [], **kw)


def view_extent(view: Bounds) -> float:
    (x0, y0), (x1, y1) = view
    return max(x1 - x0, y1 - y0)


def setup_axes(ax: Any, view: Bounds) -> None:
    """Limits, equal aspect (true sizes) and axis labels with the unit."""
    (x0, y0), (x1, y1) = view
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x ({UNIT})")
    ax.set_ylabel(f"y ({UNIT})")
    ax.patch.set_gid("axes-background")


# --- the surface and the streamlines ----------------------------------------------------


def _grid_shape(view: Bounds, n: int) -> tuple[int, int]:
    (x0, y0), (x1, y1) = view
    w, h = x1 - x0, y1 - y0
    if w >= h:
        return n, max(40, round(n * h / w))
    return max(40, round(n * w / h)), n


def surface_values(field: CompiledField, view: Bounds, surface: Surface, n: int = 320
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], Any]:
    """``(xs, ys, values)`` of Phi or log10 |v| on a grid over ``view``; values inside the
    bodies are masked."""
    nx, ny = _grid_shape(view, n)
    sample = sample_grid(field, view, nx, ny, dtype=np.float64)
    if surface == "phi":
        z = np.asarray(sample.potential, dtype=np.float64)
    else:
        with np.errstate(divide="ignore"):
            z = np.log10(np.asarray(sample.speed, dtype=np.float64))
    z = np.ma.masked_invalid(np.ma.masked_where(sample.inside, z))
    return np.asarray(sample.xs, float), np.asarray(sample.ys, float), z


def draw_surface(ax: Any, fig: Any, field: CompiledField, view: Bounds, surface: Surface,
                 *, colorbar: bool = True) -> Any:
    """Filled contours of the surface (the 2nd and 98th percentiles bound the colour
    range: Phi runs to infinity at the obstacles and at a harmonic goal) with thin contour
    lines, and its colour bar."""
    if surface == "none":
        return None
    from matplotlib.ticker import MaxNLocator

    xs, ys, z = surface_values(field, view, surface)
    finite = z.compressed()
    if finite.size == 0:
        return None
    lo, hi = np.percentile(finite, [2.0, 98.0])
    if not hi > lo:
        lo, hi = float(finite.min()), float(finite.max()) + 1e-12
    levels = MaxNLocator(nbins=14).tick_values(lo, hi)
    cmap = ps.PHI_CMAP if surface == "phi" else ps.SPEED_CMAP
    filled = ax.contourf(xs, ys, z, levels=levels, cmap=cmap, extend="both", alpha=0.8,
                         zorder=0)
    filled.set_gid("surface")
    lines = ax.contour(xs, ys, z, levels=levels, colors="#000000", linewidths=0.3,
                       alpha=0.35, zorder=0.5)
    lines.set_gid("surface-contours")
    if colorbar:
        cb = fig.colorbar(filled, ax=ax, shrink=0.85, pad=0.02, aspect=30)
        cb.set_label(SURFACE_LABELS[surface])
        cb.ax.tick_params(labelsize=7)
    return filled


def draw_streamlines(ax: Any, field: CompiledField, view: Bounds, key: Key, *,
                     goal_radius: float = 0.0, seeds: int = 70) -> int:
    """Streamlines from evenly spread seeds, both ways, with an arrowhead half-way along
    each downstream line; returns how many lines were drawn."""
    from matplotlib.collections import LineCollection

    extent = view_extent(view)
    starts = even_seeds(view, seeds, field=field, margin=0.01 * extent)
    if len(starts) == 0:
        return 0
    lines = trace_streamlines(field, starts, view, step=extent / 300, max_steps=900,
                              resolution=320, goal_radius=goal_radius)
    pts = np.asarray(lines.points, dtype=np.float64)
    segs, arrows = [], []
    for i in range(pts.shape[0]):
        n = int(lines.lengths[i])
        if n < 2:
            continue
        segs.append(pts[i, :n])
        if lines.direction[i] > 0 and n >= 24:
            m = n // 2
            arrows.append((pts[i, m - 1], pts[i, m + 1]))
    if not segs:
        return 0
    coll = LineCollection(segs, colors=ps.STREAM_COLOUR, linewidths=0.45, alpha=0.6,
                          zorder=1)
    coll.set_gid("streamlines")
    ax.add_collection(coll)
    for a, b in arrows:
        ax.annotate("", xy=b, xytext=a, zorder=1,
                    arrowprops={"arrowstyle": "-|>,head_length=0.35,head_width=0.18",
                                "color": ps.STREAM_COLOUR, "lw": 0.45, "alpha": 0.7,
                                "shrinkA": 0, "shrinkB": 0})
    key.add("streamline (direction of motion)",
            _line(color=ps.STREAM_COLOUR, lw=0.8, alpha=0.7, marker=">", markevery=[1],
                  markersize=3.5))
    return len(segs)


# --- bodies, goal, human, robot ---------------------------------------------------------


def draw_bodies(ax: Any, obstacles: Sequence[Obstacle], key: Key, *, view: Bounds) -> None:
    """Every obstacle at its true size: a black square (half side ``radius``) or disc;
    a point element (radius 0) as a dot."""
    from matplotlib.patches import Circle, Rectangle

    squares = circles = points = False
    (vx0, vy0), (vx1, vy1) = view
    for i, ob in enumerate(obstacles):
        x, y = ob.position
        r = ob.radius
        seen = vx0 - r <= x <= vx1 + r and vy0 - r <= y <= vy1 + r
        if r <= 0:
            (dot,) = ax.plot([x], [y], marker="o", ms=3, color=ps.BODY_COLOUR, ls="none",
                             zorder=4)
            dot.set_gid(f"obstacle-{i}")
            points = points or seen
            continue
        if ob.shape == "square":
            patch: Any = Rectangle((x - r, y - r), 2 * r, 2 * r, facecolor=ps.BODY_COLOUR,
                                   edgecolor=ps.BODY_COLOUR, lw=0.5, zorder=4)
            squares = squares or seen
        else:
            patch = Circle((x, y), r, facecolor=ps.BODY_COLOUR, edgecolor=ps.BODY_COLOUR,
                           lw=0.5, zorder=4)
            circles = circles or seen
        patch.set_gid(f"obstacle-{i}")
        ax.add_patch(patch)
    if squares:
        key.add("obstacle (square, true size)",
                _line(marker="s", ms=7, color=ps.BODY_COLOUR, ls="none"))
    if circles:
        key.add("obstacle (disc, true size)",
                _line(marker="o", ms=7, color=ps.BODY_COLOUR, ls="none"))
    if points:
        key.add("point source or sink", _line(marker="o", ms=3, color=ps.BODY_COLOUR,
                                              ls="none"))


def draw_goal(ax: Any, goal: Goal, key: Key, *, label: str = "goal",
              view: Bounds | None = None) -> None:
    """The goal as a diamond, and its arrival circle (radius ``goal.radius``); in the
    legend if it is inside ``view`` (default: always)."""
    from matplotlib.patches import Circle

    gx, gy = goal.position
    ring = Circle((gx, gy), goal.radius, fill=False, edgecolor="#000000", lw=0.9, zorder=5)
    ring.set_gid("goal-circle")
    ax.add_patch(ring)
    (mark,) = ax.plot([gx], [gy], marker="D", ms=7, mfc="#FFFFFF", mec="#000000", mew=1.3,
                      ls="none", zorder=7)
    mark.set_gid("goal")
    if view is not None and not (view[0][0] <= gx <= view[1][0]
                                 and view[0][1] <= gy <= view[1][1]):
        return
    key.add(f"{label} (diamond) and arrival circle (r = {goal.radius:g} {UNIT})",
            _line(marker="D", ms=7, mfc="#FFFFFF", mec="#000000", mew=1.3, ls="none"))


def draw_human(ax: Any, human: Human, key: Key, *, position: ArrayLike | None = None,
               planned_path: bool = True, circles: bool = True) -> None:
    """The human (a small disc) at ``position`` (default its start), its planned path
    through the waypoints, and its follow (dashed) and safety (dotted) circles."""
    from matplotlib.patches import Circle

    p = np.asarray(human.position if position is None else position, dtype=float)
    if planned_path and human.waypoints:
        path = np.array([human.position, *human.waypoints], dtype=float)
        (line,) = ax.plot(path[:, 0], path[:, 1], color=ps.HUMAN_COLOUR, lw=0.9,
                          ls=(0, (1, 1.5)), zorder=2)
        line.set_gid("human-waypoints")
        key.add("human's planned path (waypoints)",
                _line(color=ps.HUMAN_COLOUR, lw=0.9, ls=(0, (1, 1.5))))
    if circles:
        for radius, dash, gid, words in (
                (human.follow_distance, (0, (6, 2)), "human-follow", "follow distance"),
                (human.safety_distance, (0, (2.5, 1.5)), "human-safety", "safety distance")):
            ring = Circle(tuple(p), radius, fill=False, edgecolor=ps.HUMAN_COLOUR, lw=0.9,
                          ls=dash, zorder=5)
            ring.set_gid(gid)
            ax.add_patch(ring)
            key.add(f"{words} ({radius:g} {UNIT})",
                    _line(color=ps.HUMAN_COLOUR, lw=0.9, ls=dash))
    (mark,) = ax.plot([p[0]], [p[1]], marker="o", ms=5.5, mfc=ps.HUMAN_COLOUR, mec="#000000",
                      mew=0.7, ls="none", zorder=8)
    mark.set_gid("human")
    key.add("human", _line(marker="o", ms=5.5, mfc=ps.HUMAN_COLOUR, mec="#000000", mew=0.7,
                           ls="none"))


def draw_sensor_range(ax: Any, centre: ArrayLike, radius: float, key: Key, *,
                      radials: int = 12) -> None:
    """The detection range as a circle with radials (the paper's Fig. 4)."""
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle

    if not (radius > 0 and math.isfinite(radius)):
        return
    c = np.asarray(centre, dtype=float)
    ring = Circle(tuple(c), radius, fill=False, edgecolor=ps.SENSOR_COLOUR, lw=0.8,
                  ls=(0, (6, 2, 1, 2)), zorder=3)
    ring.set_gid("sensor-range")
    ax.add_patch(ring)
    a = np.linspace(0.0, 2 * np.pi, radials, endpoint=False)
    spokes = list(np.stack([np.broadcast_to(c, (radials, 2)),
                            c + radius * np.stack((np.cos(a), np.sin(a)), axis=-1)], axis=1))
    coll = LineCollection(spokes, colors=ps.SENSOR_COLOUR, linewidths=0.35, alpha=0.45,
                          zorder=3)
    ax.add_collection(coll)
    key.add(f"sensor range ({radius:g} {UNIT})",
            _line(color=ps.SENSOR_COLOUR, lw=0.8, ls=(0, (6, 2, 1, 2))))


def draw_robot(ax: Any, world: World, pose: ArrayLike, key: Key, *, view: Bounds,
               sensor: bool = True, label: str = "robot", gid: str = "robot",
               heading: bool = True, marker: str = "o", detail: bool = True) -> None:
    """The robot at ``pose`` (x, y, theta, phi): the car's body and wheels at their true
    size (and a marker at its front-wheel centre), or a holonomic robot's disc with an
    arrow along its heading; with ``sensor``, its sensor range."""
    from matplotlib.patches import FancyArrow, Polygon

    q = np.asarray(pose, dtype=float).reshape(4)
    x, y, theta = q[0], q[1], q[2]
    if sensor:
        draw_sensor_range(ax, (x, y), world.sensor_range, key)
    if world.car is not None:
        corners = car_footprint(q[None, :], world.car).corners[0]  # (5, 4, 2)
        for k, quad in enumerate(corners):
            body = k == 0
            poly = Polygon(quad, closed=True, zorder=8 if body else 9,
                           facecolor=ps.ROBOT_COLOUR if body else "#000000",
                           edgecolor="#000000", lw=0.5)
            poly.set_gid(f"{gid}-body" if body else f"{gid}-wheel-{k}")
            ax.add_patch(poly)
        key.add(f"{label}: body and wheels (true size)" if detail else label,
                _line(marker="s", ms=6, mfc=ps.ROBOT_COLOUR, mec="#000000", ls="none"))
        return
    if heading:
        length = 0.045 * view_extent(view)
        arrow = FancyArrow(x, y, length * math.cos(theta), length * math.sin(theta),
                           width=0.06 * length, head_width=0.35 * length,
                           head_length=0.35 * length, length_includes_head=True,
                           color=ps.ROBOT_COLOUR, zorder=9)
        arrow.set_gid(f"{gid}-heading")
        ax.add_patch(arrow)
    (mark,) = ax.plot([x], [y], marker=marker, ms=6, mfc=ps.ROBOT_COLOUR, mec="#000000",
                      mew=0.8, ls="none", zorder=9)
    mark.set_gid(gid)
    key.add(f"{label} (arrow: its heading)" if heading else label,
            _line(marker=marker, ms=6, mfc=ps.ROBOT_COLOUR, mec="#000000", mew=0.8,
                  ls="none"))


# --- trajectories -----------------------------------------------------------------------


def mark_step(duration: float) -> float:
    """Seconds between time marks: 1, 2 or 5 times a power of ten, 4 to 10 marks."""
    if not duration > 0:
        return 1.0
    raw = duration / 7.0
    p = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if duration / (m * p) <= 10:
            return m * p
    return 10.0 * p


def draw_path(ax: Any, xy: ArrayLike, t: ArrayLike, key: Key, *, colour: str, dash: Any,
              label: str, gid: str, every: float | None, mark_label: bool = True,
              hollow: bool = False, width: float = 1.5,
              marks_words: str | None = None) -> list[float]:
    """A trajectory ``xy (S, 2)`` at times ``t (S,)`` s, with a dot every ``every`` s
    (None: :func:`mark_step`), labelled "N s" beside the path (on its outer side, inside
    the view) when ``mark_label``; ``marks_words`` names the dots in the legend. Returns
    the marks' times."""
    p = np.asarray(xy, dtype=float)
    ts = np.asarray(t, dtype=float)
    (line,) = ax.plot(p[:, 0], p[:, 1], color=colour, lw=width, ls=dash, zorder=6,
                      solid_capstyle="round")
    line.set_gid(gid)
    key.add(label, _line(color=colour, lw=width, ls=dash))
    step = mark_step(float(ts[-1] - ts[0])) if every is None else every
    marks = np.arange(ts[0] + step, ts[-1] + 1e-9, step) if step > 0 else np.array([])
    if marks.size == 0:
        return []
    idx = np.clip(np.searchsorted(ts, marks - 1e-9), 0, len(ts) - 1)
    face = "#FFFFFF" if hollow else "#000000"
    (dots,) = ax.plot(p[idx, 0], p[idx, 1], marker="o", ms=3.2, mfc=face, mec="#000000",
                      mew=0.7, ls="none", zorder=10)
    dots.set_gid(f"{gid}-time-marks")
    words = marks_words or (f"time marks every {step:g} s" +
                            (" (labelled)" if mark_label else ""))
    key.add(words, _line(marker="o", ms=3.2, mfc=face, mec="#000000", ls="none"))
    if mark_label:
        x0, x1 = sorted(ax.get_xlim())
        y0, y1 = sorted(ax.get_ylim())
        ext = max(x1 - x0, y1 - y0)
        centre = p.mean(axis=0)
        for tk, i in zip(marks, idx, strict=True):
            j0, j1 = max(i - 3, 0), min(i + 3, len(p) - 1)
            d = p[j1] - p[j0]
            n = math.hypot(*d)
            normal = np.array([-d[1] / n, d[0] / n]) if n > 0 else np.array([0.0, 1.0])

            def score(u: NDArray[np.float64], i: int = i) -> float:
                q = p[i] + 0.12 * ext * u
                inside = x0 <= q[0] <= x1 and y0 <= q[1] <= y1
                return float(np.hypot(*(q - centre))) + (0.0 if inside else -10 * ext)

            u = normal if score(normal) >= score(-normal) else -normal
            ax.annotate(f"{tk:g} s", (p[i, 0], p[i, 1]), xytext=(7 * u[0], 7 * u[1]),
                        textcoords="offset points", fontsize=7,
                        ha="left" if u[0] > 0.3 else "right" if u[0] < -0.3 else "center",
                        va="bottom" if u[1] > 0.3 else "top" if u[1] < -0.3 else "center",
                        zorder=11, bbox={"boxstyle": "round,pad=0.12", "fc": "#FFFFFF",
                                         "ec": "none", "alpha": 0.75})
    return [float(v) for v in marks]


# --- critical points --------------------------------------------------------------------

_DIRECTIONS = [(math.cos(a), math.sin(a)) for a in np.radians([45, 135, 315, 225, 90, 270,
                                                               0, 180])]


def _coordinate_digits(view: Bounds) -> int:
    return max(0, min(6, 2 - math.floor(math.log10(view_extent(view))) + 1))


def _coordinate(v: float, digits: int) -> str:
    """``v`` to ``digits`` decimals, or to 3 significant digits if it is smaller (the
    saddle at y = -0.004988 in a 2 m view reads -0.00499, not -0.005); 0 as "0"; a
    typographic minus sign, as the tick labels have."""
    if v == 0 or abs(v) < 0.5 * 10.0 ** -(digits + 3):
        return "0"
    d = max(digits, 2 - math.floor(math.log10(abs(v))))
    return f"{v:.{min(d, 9)}f}".replace("-", "\N{MINUS SIGN}")


def critical_label(cp: CriticalPoint, view: Bounds, suffix: str = "") -> str:
    """"saddle (0.00249, -0.0025)": the kind in words and the position, to a precision
    that suits the view."""
    d = _coordinate_digits(view)
    x, y = (float(v) for v in cp.position)
    return f"{cp.kind}{suffix}\n({_coordinate(x, d)}, {_coordinate(y, d)})"


def _label_direction(p: NDArray[np.float64], others: NDArray[np.float64], view: Bounds
                     ) -> tuple[float, float]:
    """The direction, of eight, in which a label beside ``p`` is farthest from the
    ``others`` (other markers and bodies) and stays inside the view."""
    (x0, y0), (x1, y1) = view
    ext = view_extent(view)
    best, best_score = _DIRECTIONS[0], -math.inf
    for ux, uy in _DIRECTIONS:
        at = p + 0.09 * ext * np.array([ux, uy])
        far = p + 0.2 * ext * np.array([ux, uy])
        inside = x0 <= far[0] <= x1 and y0 <= far[1] <= y1
        near = float(np.min(np.hypot(*(others - at).T))) if len(others) else ext
        score = near - (0 if inside else ext)
        if score > best_score + 1e-12:
            best, best_score = (ux, uy), score
    return best


def draw_critical_points(ax: Any, points: Sequence[CriticalPoint], view: Bounds, key: Key,
                         *, avoid: ArrayLike = (), labels: bool = True,
                         note: str = "", hollow: bool = False) -> list[CriticalPoint]:
    """Every critical point inside ``view``: a marker whose shape and colour say its kind,
    and (``labels``) the kind in words with its position beside it. Points inside a
    body are hollow grey and not labelled (a robot cannot reach them). ``note``
    (``"at k_t = 0"``) is added to the labels and the legend; ``hollow`` markers are the
    points of another field, for comparison. Returns the points drawn."""
    (x0, y0), (x1, y1) = view
    shown = [cp for cp in points
             if x0 <= cp.position[0] <= x1 and y0 <= cp.position[1] <= y1]
    where = np.array([cp.position for cp in shown], dtype=float).reshape(-1, 2)
    avoid_pts = np.asarray(avoid, dtype=float).reshape(-1, 2)
    prefix = "compare" if hollow else "critical"
    for i, cp in enumerate(shown):
        st = ps.kind_style(cp.kind)
        x, y = (float(v) for v in cp.position)
        if cp.inside_obstacle:
            (m,) = ax.plot([x], [y], marker=st.marker, ms=6, mfc="none", mec="#BBBBBB",
                           mew=0.8, ls="none", zorder=12)
            m.set_gid(f"{prefix}-{i}-inside")
            key.add("critical point inside a body (not reachable)",
                    _line(marker="o", ms=6, mfc="none", mec="#BBBBBB", mew=0.8, ls="none"))
            continue
        face = "none" if hollow else st.colour
        edge = st.colour if hollow else "#000000"
        width = 1.4 if hollow else 0.9
        (m,) = ax.plot([x], [y], marker=st.marker, ms=9, mfc=face, mec=edge, mew=width,
                       ls="none", zorder=12)
        m.set_gid(f"{prefix}-{i}-{cp.kind.replace(' ', '-')}")
        words = " ".join(w for w in (cp.kind, note, "(hollow)" if hollow else "") if w)
        key.add(words, _line(marker=st.marker, ms=9, mfc=face, mec=edge, mew=width,
                             ls="none"))
        if labels:
            others = np.concatenate([np.delete(where, i, axis=0), avoid_pts])
            ux, uy = _label_direction(np.array([x, y]), others, view)
            ax.annotate(critical_label(cp, view, f" {note}" if note else ""), (x, y),
                        xytext=(16 * ux, 16 * uy),
                        textcoords="offset points", fontsize=7.5, zorder=13,
                        ha="left" if ux > 0.3 else "right" if ux < -0.3 else "center",
                        va="bottom" if uy > 0.3 else "top" if uy < -0.3 else "center",
                        bbox={"boxstyle": "round,pad=0.2", "fc": "#FFFFFF", "ec": "#666666",
                              "lw": 0.5, "alpha": 0.9},
                        arrowprops={"arrowstyle": "-", "color": "#333333", "lw": 0.6,
                                    "shrinkA": 0, "shrinkB": 4})
    return shown


def draw_origin_lines(ax: Any, view: Bounds, key: Key) -> None:
    """The lines x = 0 and y = 0 where they cross the view (the paper's scenes are
    symmetric about x = 0)."""
    (x0, y0), (x1, y1) = view
    style = {"color": "#ffffff", "lw": 1.1, "ls": (0, (6, 3)), "zorder": 2}
    if x0 < 0 < x1:
        ax.axvline(0.0, **style).set_gid("line-x0")
    if y0 < 0 < y1:
        ax.axhline(0.0, **style).set_gid("line-y0")
    key.add("x = 0 and y = 0", _line(color="#888888", lw=1.1, ls=(0, (6, 3))))


def scene_landmarks(scene: Scene) -> NDArray[np.float64]:
    """Points labels should keep away from: obstacle centres, the goal, the robot's and
    the human's starts."""
    pts = [ob.position for ob in scene.obstacles]
    if scene.goal is not None:
        pts.append(scene.goal.position)
    if scene.robot is not None:
        pts.append(scene.robot.position)
    if scene.human is not None:
        pts.append(scene.human.position)
    return np.array(pts, dtype=float).reshape(-1, 2)
