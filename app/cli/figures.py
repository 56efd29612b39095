"""``qh-sandbox figures --out DIR``: the paper's Figs. 1-6 (and the default scene's k_t
trace) regenerated from the shipped scenes in one command.

::

    qh-sandbox figures --out DIR [--format png|pdf|svg] [--dpi DPI] [--only NAME ...] [--json]

Each figure is written as ``DIR/NAME.FORMAT`` (the folder is made if its parent exists):

=============================  ======  =====================================================
name                           paper   what
=============================  ======  =====================================================
fig1_velocity_commands         Fig. 1  the two obstacles, the goal and the velocity commands
                                       (V_n, V_t, V_g and their sum) at a robot position
fig2_harmonic_potential        Fig. 2  the harmonic potential of the two obstacles, k_t = 0,
                                       and its saddle (``plot fig1_two_obstacles_kt0``)
fig3_saddle_close_up_kt1       Fig. 3  the area near the saddle at k_t = 1, log speed: the
                                       saddle 0.0025 off the axis (``plot ... --view``)
fig4_holonomic_frames          Fig. 4  three frames of the holonomic robot going round
                                       (``fig4_holonomic_go_round``)
fig5_human_following_task      Fig. 5  the task: the car, the human and its path, the block
fig6_car_frames                Fig. 6  six frames of the car following the human
                                       (``fig6_car_follows_human``)
trace_kt_default_scene         --      the default scene's critical points against k_t,
                                       with the saddle-node event (``trace``)
=============================  ======  =====================================================

Figs. 2, 3, 5 and the trace are the ``plot`` and ``trace`` commands listed in
:data:`FIGURES` (run through the same parser: the gallery's commands are exactly what ran);
Figs. 1, 4 and 6 are drawn here from :mod:`app.cli.scene_figure`'s layers. ``--only NAME``
(repeatable) makes only those. Prints one line per file written (``--json``: one document,
``{"out", "format", "dpi", "figures": [{"name", "figure", "file", "caption", "command"}]}``).
"""

from __future__ import annotations

import argparse
import json
import shlex
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.cli import plot_style as ps
from app.cli import scene_figure as sf
from app.cli.common import UsageError, load_cli_scene
from app.cli.plot_files import (
    PLOT_FORMATS,
    PRINT_DPI,
    check_size,
    new_figure,
    require_matplotlib,
    save_figure,
    style,
)
from app.cli.provenance import provenance
from qhcore import sim
from qhcore.field import compile_field, velocity

FIG1_SCENE = "fig1_two_obstacles_kt0"
FIG4_SCENE = "fig4_holonomic_go_round"
FIG6_SCENE = "fig6_car_follows_human"
FIG1_ROBOT = (0.25, -0.35)
"""Where Fig. 1 draws the robot and its velocity commands, m."""
FIG1_K_T = 1.0
"""The vortex gain of Fig. 1's tangent commands (the scene's own k_t is 0)."""


@dataclass(frozen=True)
class PaperFigure:
    """One figure of the set: its file name, the paper's number, caption and how it is made."""

    name: str
    figure: str
    caption: str
    command: tuple[str, ...] = ()
    """A ``plot`` or ``trace`` command (without --out, --dpi) that makes it alone; empty:
    drawn by :attr:`draw`."""
    draw: Callable[[Any], None] | None = None
    size_in: tuple[float, float] = (6.5, 5.0)


# --- Fig. 1: the velocity commands ------------------------------------------------------


def _g(v: float) -> str:
    """A coordinate for a label, with a typographic minus (as the tick labels have)."""
    return f"{v:g}".replace("-", "\N{MINUS SIGN}")


def _arrow(ax: Any, tail: Any, vec: Any, *, colour: Any, width: Any, dash: Any,
           text: str, gid: str) -> None:
    from matplotlib.patches import FancyArrowPatch

    p = np.asarray(tail, dtype=float)
    q = p + np.asarray(vec, dtype=float)
    arrow = FancyArrowPatch(tuple(p), tuple(q), arrowstyle="-|>", mutation_scale=12,
                            color=colour, lw=width, ls=dash, zorder=9, shrinkA=0, shrinkB=0)
    arrow.set_gid(gid)
    ax.add_patch(arrow)
    d = (q - p) / max(float(np.hypot(*(q - p))), 1e-12)
    ax.annotate(text, tuple(q), xytext=(11 * d[0], 11 * d[1]), textcoords="offset points",
                ha="center", va="center", fontsize=10, color=colour, zorder=10)


def _command_terms(field: Any, p: Any) -> dict[str, Any]:
    """The velocity command's terms at ``p`` (m/s): V_n1, V_n2 (sources), V_t1, V_t2
    (vortices), V_g (goal) and v, their sum (:func:`qhcore.field.velocity` of each term's
    field alone)."""
    none = {"goal": None, "uniform": (0.0, 0.0)}
    terms: dict[str, Any] = {}
    for i in range(field.n_obstacles):
        one = {"centres": field.centres[i:i + 1], "radii": field.radii[i:i + 1],
               "square": field.square[i:i + 1]}
        terms[f"n{i + 1}"] = velocity(field.with_(**one, **none, q=field.q[i:i + 1],
                                                  circulation=np.zeros(1)), p)
        terms[f"t{i + 1}"] = velocity(field.with_(**one, **none, q=np.zeros(1),
                                                  circulation=field.circulation[i:i + 1]), p)
    terms["g"] = velocity(field.with_(centres=np.zeros((0, 2)), q=np.zeros(0),
                                      circulation=np.zeros(0), radii=np.zeros(0),
                                      square=np.zeros(0, bool), uniform=(0.0, 0.0)), p)
    terms["v"] = velocity(field, p)
    parts = sum(v for k, v in terms.items() if k != "v")
    if not np.allclose(parts, terms["v"], rtol=1e-9, atol=1e-12):
        raise RuntimeError(f"the terms {parts} do not add up to the command {terms['v']}")
    return terms


def draw_velocity_commands(fig: Any) -> None:
    """Fig. 1: (a) the two obstacles, the goal and the robot at (x, y) with its distances
    r_1, r_2 and the direction of its command; (b) the command's terms there as vectors
    (m/s): the normal (source) commands V_n1, V_n2, the tangent (vortex) commands V_t1,
    V_t2 at k_t = 1, the goal command V_g, and their sum v (eq. 1-4)."""
    from matplotlib.lines import Line2D

    scene = load_cli_scene(FIG1_SCENE)
    field = compile_field(scene, k_t=FIG1_K_T)
    p = np.array(FIG1_ROBOT)
    terms = _command_terms(field, p)
    ax, bx = fig.subplots(1, 2, width_ratios=[1.0, 1.25])
    key = sf.Key()
    # (a) the geometry
    view = ((-0.5, -0.65), (0.65, 1.2))
    sf.setup_axes(ax, view)
    ax.grid(alpha=0.25, lw=0.5)
    for i, ob in enumerate(scene.obstacles):
        ax.plot([ob.position[0], p[0]], [ob.position[1], p[1]], color="#777777", lw=0.8,
                ls=(0, (4, 3)), zorder=2)
        mid = 0.5 * (np.array(ob.position) + p)
        ax.annotate(f"$r_{i + 1}$", tuple(mid), xytext=(-9, -2) if i == 0 else (8, 4),
                    textcoords="offset points", fontsize=9.5, color="#333333", ha="center",
                    va="center")
    sf.draw_bodies(ax, scene.obstacles, key, view=view)
    if scene.goal is not None:
        sf.draw_goal(ax, scene.goal, key)
        ax.annotate(f"goal ({_g(scene.goal.position[0])}, {_g(scene.goal.position[1])})",
                    scene.goal.position, xytext=(10, 8), textcoords="offset points",
                    fontsize=8)
    for i, ob in enumerate(scene.obstacles):
        left = ob.position[0] < 0
        ax.annotate(f"obstacle {i + 1}\n({_g(ob.position[0])}, {_g(ob.position[1])})",
                    ob.position, xytext=(-20 if left else 20, 22), textcoords="offset points",
                    ha="center", va="bottom", fontsize=8,
                    arrowprops={"arrowstyle": "-", "lw": 0.6, "color": "#333333",
                                "shrinkB": 3})
    v = terms["v"]
    _arrow(ax, p, 0.3 * v / np.hypot(*v), colour="#000000", width=2.0, dash="-", text="$v$",
           gid="v-direction")
    (robot,) = ax.plot(*p, marker="o", ms=6, mfc=ps.ROBOT_COLOUR, mec="#000000", ls="none",
                       zorder=11)
    robot.set_gid("robot")
    ax.annotate(f"robot at (x, y)\n= ({_g(p[0])}, {_g(p[1])})", tuple(p), xytext=(0, -12),
                textcoords="offset points", ha="center", va="top", fontsize=8)
    ax.set_title("(a) obstacles, goal and robot")
    # (b) the commands at the robot, m/s
    n_style: dict[str, Any] = {"colour": ps.OKABE_ITO["orange"], "width": 1.7, "dash": "-"}
    t_style: dict[str, Any] = {"colour": ps.OKABE_ITO["bluish green"], "width": 1.7,
                               "dash": (0, (4, 2))}
    g_style: dict[str, Any] = {"colour": ps.OKABE_ITO["blue"], "width": 1.7,
                               "dash": (0, (1.5, 1.5))}
    v_style: dict[str, Any] = {"colour": "#000000", "width": 2.4, "dash": "-"}
    for i in (1, 2):
        _arrow(bx, (0, 0), terms[f"n{i}"], **n_style, text=f"$V_{{n{i}}}$", gid=f"V_n{i}")
        _arrow(bx, (0, 0), terms[f"t{i}"], **t_style, text=f"$V_{{t{i}}}$", gid=f"V_t{i}")
    _arrow(bx, (0, 0), terms["g"], **g_style, text="$V_g$", gid="V_g")
    _arrow(bx, (0, 0), v, **v_style, text="$v$", gid="v")
    ends = np.array([np.zeros(2), *terms.values()])
    lo, hi = ends.min(axis=0), ends.max(axis=0)
    pad = 0.18 * float(np.max(hi - lo))
    bx.set_xlim(lo[0] - pad, hi[0] + pad)
    bx.set_ylim(lo[1] - pad, hi[1] + pad)
    bx.set_aspect("equal", adjustable="box")
    bx.axhline(0, color="#999999", lw=0.6, zorder=1)
    bx.axvline(0, color="#999999", lw=0.6, zorder=1)
    bx.grid(alpha=0.25, lw=0.5)
    bx.set_xlabel("$v_x$ (m/s)")
    bx.set_ylabel("$v_y$ (m/s)")
    bx.set_title("(b) the velocity commands at the robot")
    for label, st in (
            ("normal command $V_n$ (source, q = 1)", n_style),
            (f"tangent command $V_t$ (vortex, k_t = {FIG1_K_T:g}, c = +1)", t_style),
            ("goal command $V_g$ (harmonic, k_g = 1)", g_style),
            ("velocity command v = their sum", v_style)):
        key.add(label, Line2D([], [], color=st["colour"], lw=st["width"], ls=st["dash"]))
    key.add("robot", Line2D([], [], marker="o", ms=6, mfc=ps.ROBOT_COLOUR, mec="#000000",
                            ls="none"))
    fig.suptitle("Fig. 1: position of the obstacles and the goal, and the velocity commands "
                 "of the robot", fontsize=9.5)
    key.draw(fig, ncols=2)


# --- Figs. 4 and 6: frames of a run -----------------------------------------------------


def _frame_times(t_end: float, n: int) -> list[float]:
    return [round(t_end * k / n, 1) if k < n else t_end for k in range(1, n + 1)]


def _run(name: str) -> tuple[Any, sim.World, sim.RunResult]:
    scene = load_cli_scene(name)
    world = sim.build_world(scene)
    duration = scene.simulation.duration if scene.simulation else 30.0
    dt = scene.simulation.dt if scene.simulation else 0.01
    return scene, world, sim.simulate(world, duration, dt)


def _frame_axes(fig: Any, nrows: int, ncols: int) -> list[Any]:
    axes = fig.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False)
    return list(axes.ravel())


def _label_outer(axes: list[Any], ncols: int) -> None:
    for i, ax in enumerate(axes):
        if i % ncols:
            ax.set_ylabel("")
        if i < len(axes) - ncols:
            ax.set_xlabel("")


def draw_holonomic_frames(fig: Any) -> None:
    """Fig. 4: three frames of the holonomic robot of ``fig4_holonomic_go_round``: its path
    so far with time marks, its heading and its sensor range (the circle with radials)."""
    scene, world, run = _run(FIG4_SCENE)
    view = ((-1.0, -2.0), (1.3, 1.45))
    axes = _frame_axes(fig, 1, 3)
    key = sf.Key()
    step = sf.mark_step(float(run.t[-1]))
    outcome = sim.summary(world, run.final)["outcome"]
    for ax, t in zip(axes, _frame_times(float(run.t[-1]), 3), strict=True):
        i = int(np.searchsorted(run.t, t - 1e-9))
        sf.setup_axes(ax, view)
        sf.draw_bodies(ax, scene.obstacles, key, view=view)
        if scene.goal is not None:
            sf.draw_goal(ax, scene.goal, key)
        sf.draw_path(ax, run.pose[:i + 1, :2], run.t[:i + 1], key, colour=ps.ROBOT_COLOUR,
                     dash="-", label="robot's path so far", gid="robot-path", every=step)
        sf.draw_robot(ax, world, run.pose[i], key, view=view)
        end = " (reached the goal)" if i == len(run.t) - 1 and outcome == "reached_goal" else ""
        ax.set_title(f"t = {run.t[i]:.1f} s{end}")
    _label_outer(axes, 3)
    fig.suptitle(f"Fig. 4: the holonomic robot goes round the two obstacles "
                 f"(k_t = {world.field.k_t:g}, sensor range {world.sensor_range:g} m)",
                 fontsize=9.5)
    key.draw(fig, ncols=3)


def _run_view(scene: Any, run: sim.RunResult, pad: float) -> tuple[tuple[float, float],
                                                                   tuple[float, float]]:
    pts = [run.pose[:, :2]]
    if run.human is not None:
        pts.append(run.human)
    pts.append(np.array([ob.position for ob in scene.obstacles]).reshape(-1, 2))
    if scene.goal is not None:
        pts.append(np.array([scene.goal.position]))
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0) - pad, allp.max(axis=0) + pad
    lo = np.maximum(lo, [scene.xmin, scene.ymin])
    hi = np.minimum(hi, [scene.xmax, scene.ymax])
    return (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))


def draw_car_frames(fig: Any) -> None:
    """Fig. 6: six frames of the car of ``fig6_car_follows_human`` following the human:
    both paths so far (dots at the same times), the car's body and wheels, its sensor
    range, and the human with its follow and safety circles."""
    scene, world, run = _run(FIG6_SCENE)
    assert run.human is not None and scene.human is not None
    view = _run_view(scene, run, pad=8.0)
    axes = _frame_axes(fig, 2, 3)
    key = sf.Key()
    step = sf.mark_step(float(run.t[-1]))
    for ax, t in zip(axes, _frame_times(float(run.t[-1]), 6), strict=True):
        i = int(np.searchsorted(run.t, t - 1e-9))
        sf.setup_axes(ax, view)
        sf.draw_bodies(ax, scene.obstacles, key, view=view)
        if scene.goal is not None:
            sf.draw_goal(ax, scene.goal, key, label="the human's goal")
        sf.draw_path(ax, run.human[:i + 1], run.t[:i + 1], key, colour=ps.HUMAN_COLOUR,
                     dash=(0, (5, 2)), label="human's walk so far", gid="human-path",
                     every=step, mark_label=False, hollow=True, width=1.1,
                     marks_words=f"the human every {step:g} s (hollow dots)")
        sf.draw_path(ax, run.pose[:i + 1, :2], run.t[:i + 1], key, colour=ps.ROBOT_COLOUR,
                     dash="-", label="car's path so far (front-wheel centre)",
                     gid="robot-path", every=step,
                     marks_words=f"the car every {step:g} s (labelled)")
        sf.draw_human(ax, scene.human, key, position=run.human[i], planned_path=False)
        sf.draw_robot(ax, world, run.pose[i], key, view=view, label="car")
        d = float(np.hypot(*(run.pose[i, :2] - run.human[i])))
        ax.set_title(f"t = {run.t[i]:.0f} s, human {d:.1f} m ahead", fontsize=8.5)
    _label_outer(axes, 3)
    fig.suptitle(f"Fig. 6: the car-like robot follows the human past the concave block "
                 f"(k_t = {world.field.k_t:g}, R_min = {world.r_min or 0:.1f} m)",
                 fontsize=9.5)
    key.draw(fig, ncols=3)


# --- the set ----------------------------------------------------------------------------

FIGURES: tuple[PaperFigure, ...] = (
    PaperFigure(
        "fig1_velocity_commands", "Fig. 1",
        "Position of the obstacles and the goal, and the velocity commands at a robot "
        "position: the normal (source) commands V_n1 and V_n2 push the robot away from the "
        "obstacles, the tangent (vortex) commands V_t1 and V_t2 (here k_t = 1) turn it round "
        "them, V_g pulls it to the goal; v is their sum (eq. 1-4). Obstacles at (-0.1, 0) "
        "and (0.1, 0), goal at (0, 1).",
        draw=draw_velocity_commands, size_in=(7.0, 5.2)),
    PaperFigure(
        "fig2_harmonic_potential", "Fig. 2",
        "The harmonic potential Phi of the two obstacles (q = 1) and the harmonic goal "
        "(k_g = 1) without vortices (k_t = 0): the obstacles are hills, the goal a valley. "
        "The one critical point is a saddle, at (0, 1 - sqrt(1.01)) = (0, -0.004988), just "
        "below the gap: a robot on the axis stops there (the paper's y = 0.004987562112, "
        "mirrored: its goal is below).",
        command=("plot", FIG1_SCENE, "--title",
                 "Fig. 2: the harmonic potential of two close obstacles (k_t = 0) and its "
                 "saddle")),
    PaperFigure(
        "fig3_saddle_close_up_kt1", "Fig. 3",
        "The area near the saddle point at k_t = 1 (both vortices counter-clockwise), "
        "log10 of the speed: the saddle has moved 0.0025 off the axis, to (0.00249, "
        "-0.00249) (the paper's MAPLE root (0.00249, 0.00249), mirrored in y). It is still "
        "a saddle: no combination of harmonic terms makes a minimum. The hollow marker is "
        "where the saddle sits at k_t = 0, on the axis x = 0 (dashed).",
        command=("plot", "fig3_two_obstacles_kt1", "--surface", "log_speed", "--view",
                 "-0.012", "-0.012", "0.012", "0.008", "--compare-k-t", "0",
                 "--origin-lines", "--title",
                 "Fig. 3: the area near the saddle at k_t = 1 (log speed)")),
    PaperFigure(
        "fig4_holonomic_frames", "Fig. 4",
        "Three frames of the simulation of a holonomic robot avoiding two close obstacles "
        "(scene fig4_holonomic_go_round: q = 0.2, quasi-harmonic goal, eq. 5, k_t = 0.5): "
        "the diamond is the goal and the circle round it its arrival area, the black squares "
        "the obstacles, the arrow the robot's heading, the circle with radials its detection "
        "range (0.9 m), the curve its trajectory with a dot every 2 s. The vortex commands "
        "take it round the obstacles to a smooth stop at the goal.",
        draw=draw_holonomic_frames, size_in=(7.0, 4.4)),
    PaperFigure(
        "fig5_human_following_task", "Fig. 5",
        "The human-following task: the car-like robot (bottom left, with its 18.5 m "
        "sensor range) must find the human (the small disc, with its follow and safety "
        "circles) and follow it along its path (dotted) past a concave block of square "
        "obstacles to the human's goal (the diamond). Until it sees the human the car "
        "patrols round its search point (+).",
        command=("plot", FIG6_SCENE, "--surface", "none", "--no-streamlines",
                 "--no-critical-points", "--view", "-80", "-48", "45", "32", "--title",
                 "Fig. 5: the human-following task")),
    PaperFigure(
        "fig6_car_frames", "Fig. 6",
        "Six frames of the simulation of the car-like (non-holonomic) robot following the "
        "human while avoiding the obstacles (scene fig6_car_follows_human, k_t = 1): the "
        "car's body and wheels at their true size with its sensor range, the human with its "
        "follow (long dashes) and safety (short dashes) circles, and both paths so far with "
        "dots at the same times. The car catches up, keeps in the 5-10 m band at the human's "
        "speed, swings wide round the block (R_min = 18.5 m) and stops behind the human at "
        "its goal.",
        draw=draw_car_frames, size_in=(7.0, 5.2)),
    PaperFigure(
        "trace_kt_default_scene", "k_t trace",
        "The default scene's critical points (fig4_holonomic_go_round, every obstacle "
        "sensed) as k_t runs from 0 to 2: the saddle that traps the robot at k_t = 0, "
        "(0, -0.64), swings off the axis and meets the goal's stable node, and both vanish "
        "at k_t = 0.6275 (a saddle-node event); the saddle between the obstacles stays.",
        command=("trace", FIG4_SCENE)),
)
NAMES = tuple(f.name for f in FIGURES)


def command_line(fig: PaperFigure, path: Path, fmt: str, dpi: float, out_dir: Path) -> str:
    """The exact command that makes ``fig`` alone, as a shell line."""
    if fig.command:
        argv = ["qh-sandbox", *fig.command, "--out", str(path)]
    else:
        argv = ["qh-sandbox", "figures", "--out", str(out_dir), "--only", fig.name]
        if fmt != "png":
            argv += ["--format", fmt]
    if dpi != PRINT_DPI:
        argv += ["--dpi", f"{dpi:g}"]
    return shlex.join(argv)


def _make(fig: PaperFigure, path: Path, fmt: str, dpi: float) -> None:
    if fig.draw is not None:
        with style():
            mfig = new_figure(fig.size_in, dpi)
            fig.draw(mfig)
            save_figure(mfig, path, fmt, dpi, "--out")
        return
    from app.cli.main import build_parser

    args = build_parser().parse_args([*fig.command, "--out", str(path), "--dpi", f"{dpi:g}"])
    if fig.command[0] == "plot":
        from app.cli.plot import make_plot

        make_plot(args)
        return
    from app.cli.trace import write_trace_file

    write_trace_file(args)


def run_figures(args: argparse.Namespace) -> int:
    out_dir = Path(args.out)
    fmt = args.format
    require_matplotlib("figures")
    check_size(None, args.dpi)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out: {out_dir} exists and is not a folder")
    parent = out_dir.parent if str(out_dir.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"--out: {out_dir}: no such folder {parent}")
    try:
        out_dir.mkdir(exist_ok=True)
    except OSError as err:
        raise UsageError(f"--out: {out_dir}: {err.strerror or err}") from None
    chosen = [f for f in FIGURES if not args.only or f.name in args.only]
    records = []
    for fig in chosen:
        path = out_dir / f"{fig.name}.{fmt}"
        _make(fig, path, fmt, args.dpi)
        rec = {"name": fig.name, "figure": fig.figure, "file": str(path),
               "caption": fig.caption, "command": command_line(fig, path, fmt, args.dpi,
                                                                out_dir)}
        records.append(rec)
        if not args.json:
            print(f"wrote {path} ({fig.figure})", flush=True)
    if args.json:
        print(json.dumps({"out": str(out_dir), "format": fmt, "dpi": args.dpi,
                          "figures": records, "provenance": provenance("figures", args)}))
    return 0


def add_figures_arguments(p: argparse.ArgumentParser, *, positive: Any) -> None:
    """The ``figures`` subcommand's arguments."""
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for the figures (made if missing), one file per figure")
    p.add_argument("--format", choices=PLOT_FORMATS, default="png",
                   help="png (default), pdf or svg")
    p.add_argument("--dpi", type=positive, default=PRINT_DPI,
                   help=f"resolution, dots per inch (default {PRINT_DPI}, print)")
    p.add_argument("--only", action="append", choices=NAMES, default=[], metavar="NAME",
                   help="make only this figure (repeatable): " + ", ".join(NAMES))
    p.add_argument("--json", action="store_true", help="print one JSON document")
