"""``qh-sandbox plot SCENE --out FILE``: the scene drawn as the paper draws it.

::

    qh-sandbox plot SCENE --out FILE.png|.pdf|.svg [--surface phi|log_speed|none]
                    [--no-streamlines] [--no-critical-points] [--simulate] [--k-t K]
                    [--view XMIN YMIN XMAX YMAX] [--duration S] [--dt S] [--seed N]
                    [--mark-every S] [--compare-k-t K] [--origin-lines] [--title TEXT]
                    [--dpi DPI] [--size W H] [--json]

The figure: the obstacles at their true size (black squares or discs), the goal (a
diamond and its arrival circle), the human (its planned path and its follow and safety
circles) if the scene has one, the robot's start and its sensor range (a circle with
radials) if it has one; the potential Phi's filled contours (``--surface phi``, the
default), log10 |v| (``log_speed``: every critical point is a dip) or nothing (``none``);
streamlines (:mod:`qhcore.streamlines`); every critical point of the field
(:func:`qhcore.critical.find_critical_points`, the points ``analyze`` lists) marked with a
shape and colour per kind and labelled with its kind and position. ``--simulate`` adds
the robot's run (:func:`qhcore.sim.simulate`, with the defaults of ``simulate``: it ends
where ``simulate --json`` says) with a dot every few seconds (``--mark-every``), labelled,
the human's walk beside it, and the robot where the run ends.

``--view`` draws only that part of the bounds (a close-up; the critical points are still
searched over the whole bounds); ``--compare-k-t K`` also marks, hollow, the critical
points at k_t = K (where the saddle was before the vortices moved it); ``--origin-lines``
draws x = 0 and y = 0. ``--size W H`` is the figure's size in inches (default
7 wide, the height from the view's shape); ``--dpi`` its resolution (default 300, print):
a PNG is W x dpi by H x dpi pixels (without ``--size``: 7 in wide, the height from the
view's shape and the legend). The format follows the suffix of ``--out`` (see
:mod:`app.cli.plot_files`); a bad suffix is refused before any work.

``--json`` prints one document: ``out``, ``format``, ``dpi``, ``size_in``, ``pixels``
(PNG only), ``scene``, ``k_t``, ``view``, ``surface``, ``streamlines`` (lines drawn),
``critical_points`` (those drawn, as ``analyze --json`` gives them), ``simulation`` (the
``simulate --json`` document, or null) and ``time_marks`` (s).
"""

from __future__ import annotations

import argparse
import json
import textwrap
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.cli import plot_style as ps
from app.cli import scene_figure as sf
from app.cli.common import UsageError, load_cli_scene
from app.cli.plot_files import (
    PRINT_DPI,
    check_size,
    new_figure,
    plot_path,
    require_matplotlib,
    save_figure,
    style,
)
from app.cli.provenance import scene_provenance
from qhcore import sim
from qhcore.critical import critical_points_to_json, find_critical_points
from qhcore.field import compile_field
from qhcore.scene import Scene, bounds_problem

DEFAULT_WIDTH_IN = 7.0
"""Default figure width, inches (a page-wide figure); the height follows the view."""

Bounds = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class ScenePlot:
    """What ``plot`` draws (its options, parsed)."""

    surface: sf.Surface = "phi"
    streamlines: bool = True
    critical_points: bool = True
    simulate: bool = False
    k_t: float | None = None
    view: Bounds | None = None
    mark_every: float | None = None
    title: str | None = None
    """None: the scene's name (and the k_t override); "" for none."""
    compare_k_t: float | None = None
    """Also mark (hollow) the critical points at this k_t."""
    origin_lines: bool = False


def check_view(view: Any, scene: Scene) -> Bounds:
    """``--view XMIN YMIN XMAX YMAX`` as bounds (default: the scene's), checked."""
    if view is None:
        return (tuple(scene.bounds[0]), tuple(scene.bounds[1]))  # type: ignore[return-value]
    x0, y0, x1, y1 = (float(v) for v in view)
    b: Bounds = ((x0, y0), (x1, y1))
    problem = bounds_problem(b)
    if problem:
        raise UsageError(f"--view: {problem}")
    return b


def fit_height(fig: Any, legend: Any, view: Bounds, *, colorbar: bool, title: str) -> float:
    """The height, inches, at which the equal-aspect axes of ``view`` fill the figure's
    width, with room for the title, the axis labels and the ``legend`` (measured)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    width = float(fig.get_size_inches()[0])
    renderer = FigureCanvasAgg(fig).get_renderer()
    legend_h = 0.0 if legend is None else legend.get_window_extent(renderer).height / fig.dpi
    (x0, y0), (x1, y1) = view
    axes_h = (width - (1.75 if colorbar else 0.8)) * (y1 - y0) / (x1 - x0)
    title_h = 0.2 * (title.count("\n") + 1) + 0.12 if title else 0.05
    return round(min(max(axes_h + legend_h + title_h + 0.7, 2.5), 11.0), 2)


def auto_title(scene: Scene, k_t: float | None) -> str:
    title = scene.name
    if k_t is not None and k_t != scene.field.k_t:
        title += f" (here k_t = {k_t:g})"
    return title


def draw_scene_plot(fig: Any, scene: Scene, opts: ScenePlot,
                    run: sim.RunResult | None = None, world: sim.World | None = None,
                    *, fit: bool = False) -> dict[str, Any]:
    """Draw ``scene`` on ``fig`` (one axes); ``run`` (of ``world``) adds the trajectories;
    ``fit`` sets the figure's height to the view's shape (:func:`fit_height`). Returns
    what was drawn (the ``--json`` keys but the file's)."""
    view = check_view(opts.view, scene) if opts.view is None else opts.view
    field = compile_field(scene, k_t=opts.k_t)
    ax = fig.add_subplot()
    sf.setup_axes(ax, view)
    key = sf.Key()
    sf.draw_surface(ax, fig, field, view, opts.surface)
    n_lines = 0
    goal_radius = scene.goal.radius if scene.goal is not None and scene.human is None else 0.0
    if opts.streamlines:
        n_lines = sf.draw_streamlines(ax, field, view, key, goal_radius=goal_radius)
    if opts.origin_lines:
        sf.draw_origin_lines(ax, view, key)
    sf.draw_bodies(ax, scene.obstacles, key, view=view)
    if scene.goal is not None:
        sf.draw_goal(ax, scene.goal, key, view=view,
                     label="the human's goal" if scene.human is not None else "goal")
    if scene.human is not None:
        sf.draw_human(ax, scene.human, key)
    if world is None and scene.robot is not None:
        world = sim.build_world(scene, k_t=opts.k_t)
    if world is not None and scene.robot is not None:
        start = (*scene.robot.position, scene.robot.heading_rad, 0.0)
        who = "car" if world.car is not None else "robot"
        sf.draw_robot(ax, world, start, key, view=view,
                      label=f"{who} at the start" if run is not None else who)
        if world.search_point and scene.human is not None and world.car is not None:
            (m,) = ax.plot(*world.search_point, marker="+", ms=8, mew=1.2, color=ps.ROBOT_COLOUR,
                           ls="none", zorder=6)
            m.set_gid("search-point")
            key.add("search point (patrolled until the human is seen)",
                    sf._line(marker="+", ms=8, mew=1.2, color=ps.ROBOT_COLOUR, ls="none"))
    marks: list[float] = []
    doc_sim = None
    if run is not None and world is not None:
        who = "car" if world.car is not None else "robot"
        marks = sf.draw_path(ax, run.pose[:, :2], run.t, key, colour=ps.ROBOT_COLOUR, dash="-",
                             label=f"{who}'s path", gid="robot-path", every=opts.mark_every)
        if run.human is not None and scene.human is not None:
            step = marks[1] - marks[0] if len(marks) > 1 else opts.mark_every
            sf.draw_path(ax, run.human, run.t, key, colour=ps.HUMAN_COLOUR, dash=(0, (5, 2)),
                         label="human's walk", gid="human-path", every=step,
                         mark_label=False, hollow=True, width=1.2,
                         marks_words="the human at the same times")
            sf.draw_human(ax, scene.human, key, position=run.human[-1], planned_path=False,
                          circles=False)
        sf.draw_robot(ax, world, run.pose[-1], key, view=view, sensor=False, heading=False,
                      marker="s", label=f"{who} at the end (t = {run.t[-1]:.1f} s)",
                      gid="robot-end", detail=False)
        doc_sim = sim.summary(world, run.final)
    shown: list[Any] = []
    if opts.critical_points:
        points = find_critical_points(field, scene.bounds)
        landmarks = sf.scene_landmarks(scene)
        if run is not None:  # labels keep off the paths too
            paths = [run.pose[::25, :2]] + ([] if run.human is None else [run.human[::25]])
            landmarks = np.concatenate([landmarks, *paths])
        if opts.compare_k_t is not None:
            other = find_critical_points(compile_field(scene, k_t=opts.compare_k_t),
                                         scene.bounds)
            sf.draw_critical_points(ax, other, view, key, note=f"at k_t = {opts.compare_k_t:g}",
                                    hollow=True, avoid=np.concatenate(
                                        [landmarks, *[[cp.position] for cp in points]]))
            landmarks = np.concatenate([landmarks, *[[cp.position] for cp in other]])
        shown = sf.draw_critical_points(
            ax, points, view, key, avoid=landmarks,
            note="" if opts.compare_k_t is None else f"at k_t = {field.k_t:g}")
    title = auto_title(scene, opts.k_t) if opts.title is None else opts.title
    width_in = float(fig.get_size_inches()[0])
    title = textwrap.fill(title, max(30, int((width_in - 1.8) / 0.072))) if title else ""
    if title:
        ax.set_title(title)
    legend = key.draw(fig, ncols=2)
    if fit:
        fig.set_size_inches(fig.get_size_inches()[0],
                            fit_height(fig, legend, view, colorbar=opts.surface != "none",
                                       title=title))
    return {
        "scene": scene.name, "k_t": float(field.k_t),
        "view": [list(view[0]), list(view[1])], "surface": opts.surface,
        "streamlines": n_lines,
        "critical_points": critical_points_to_json(shown)["critical_points"],
        "simulation": doc_sim, "time_marks": marks,
    }


def options_from_args(args: argparse.Namespace, scene: Scene) -> ScenePlot:
    return ScenePlot(surface=args.surface, streamlines=not args.no_streamlines,
                     critical_points=not args.no_critical_points, simulate=args.simulate,
                     k_t=args.k_t, view=check_view(args.view, scene),
                     mark_every=args.mark_every, title=args.title,
                     compare_k_t=args.compare_k_t, origin_lines=args.origin_lines)


def make_plot(args: argparse.Namespace) -> dict[str, Any]:
    """Everything ``plot`` does but printing: checks (before any work), the run, the file.
    Returns the ``--json`` document."""
    out, fmt = plot_path("--out", args.out)
    require_matplotlib("plot")
    size = None if args.size is None else (float(args.size[0]), float(args.size[1]))
    check_size(size, args.dpi)
    scene = load_cli_scene(args.scene)
    opts = options_from_args(args, scene)
    run = world = None
    if opts.simulate:
        from app.cli.simulate import _scene_with_robot, _timing

        scene = _scene_with_robot(args.scene)
        duration, dt = _timing(scene, args)
        world = sim.build_world(scene, k_t=opts.k_t, seed=args.seed)
        run = sim.simulate(world, duration, dt)
    with style():
        fig = new_figure(size or (DEFAULT_WIDTH_IN, 5.0), args.dpi)
        doc = draw_scene_plot(fig, scene, opts, run, world, fit=size is None)
        size = (float(fig.get_size_inches()[0]), float(fig.get_size_inches()[1]))
        check_size(size, args.dpi)
        save_figure(fig, out, fmt, args.dpi, "--out")
    pixels = [round(size[0] * args.dpi), round(size[1] * args.dpi)] if fmt == "png" else None
    return {"out": str(out), "format": fmt, "dpi": args.dpi, "size_in": list(size),
            "pixels": pixels, **doc, "provenance": scene_provenance("plot", args, scene)}


def describe(doc: dict[str, Any]) -> str:
    """``wrote FILE (png, 1950 x 1500 px at 300 dpi)``."""
    w, h = doc["size_in"]
    what = (f"{doc['pixels'][0]} x {doc['pixels'][1]} px at {doc['dpi']:g} dpi"
            if doc.get("pixels") else f"{w:g} x {h:g} in")
    return f"wrote {doc['out']} ({doc['format']}, {what})"


def run_plot(args: argparse.Namespace) -> int:
    doc = make_plot(args)
    if args.json:
        print(json.dumps(doc))
    else:
        print(describe(doc))
    return 0


def add_plot_arguments(p: argparse.ArgumentParser, *, finite: Any, positive: Any,
                       seed: Any) -> None:
    """The ``plot`` subcommand's arguments (``main`` passes its argument types)."""
    p.add_argument("scene", help="static scene name or path to a .toml/.json file")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="the figure: .png, .pdf or .svg (the suffix picks the format; no "
                   "suffix: PNG)")
    p.add_argument("--surface", choices=("phi", "log_speed", "none"), default="phi",
                   help="the potential Phi's contours (default), log10 |v|, or none")
    p.add_argument("--no-streamlines", action="store_true", help="no streamlines")
    p.add_argument("--no-critical-points", action="store_true",
                   help="no critical points")
    p.add_argument("--simulate", action="store_true",
                   help="add the robot's run (and the human's) with time marks")
    p.add_argument("--k-t", type=finite, default=None, help="override field.k_t")
    p.add_argument("--compare-k-t", type=finite, default=None, metavar="K",
                   help="also mark the critical points at k_t = K (hollow), to show how "
                   "they move")
    p.add_argument("--origin-lines", action="store_true",
                   help="draw the lines x = 0 and y = 0 (the paper's symmetry axis)")
    p.add_argument("--view", type=finite, nargs=4, default=None,
                   metavar=("XMIN", "YMIN", "XMAX", "YMAX"),
                   help="draw only this part of the scene, units (default: its bounds)")
    p.add_argument("--duration", type=positive, default=None, help="--simulate: seconds")
    p.add_argument("--dt", type=positive, default=None, help="--simulate: time step, s")
    p.add_argument("--seed", type=seed, default=None,
                   help="--simulate: seed of the sensor noise (overrides simulation.seed)")
    p.add_argument("--mark-every", type=positive, default=None, metavar="S",
                   help="--simulate: seconds between time marks (default: 4 to 10 marks)")
    p.add_argument("--title", default=None,
                   help="the title (default: the scene's name; \"\" for none)")
    p.add_argument("--dpi", type=positive, default=PRINT_DPI,
                   help=f"resolution, dots per inch (default {PRINT_DPI}, print)")
    p.add_argument("--size", type=positive, nargs=2, default=None, metavar=("W", "H"),
                   help=f"figure size in inches (default {DEFAULT_WIDTH_IN:g} wide, the "
                   "height from the view's shape and the legend)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
