"""``qh-sandbox trace SCENE [--param KEY] [--range A B] [--steps N] [--json]``: how the
critical points move, meet and vanish as one scalar key of the scene varies.

A trace over :data:`app.cli.common.MAX_TRACE_WORK` (``--steps`` x (obstacles + 1)) is
refused unless ``--allow-long`` is given; long ones draw a progress bar on stderr.

``--json`` prints one document (:func:`qhcore.continuation.trace_to_json`)::

    {"parameter": "field.k_t", "range": [0, 2], "steps": 200,
     "branches": [{"kind": "saddle", "points": [{"value": 0.0, "position": [x, y]}, ...],
                   "starts": "range", "ends": "bounds" | "event" | "range" | "singular" | "lost"}],
     "events": [{"kind": "saddle-node", "value": 0.6274..., "position": [x, y],
                 "change": "vanish" | "appear" | "cross", "branches": [0, 2],
                 "exact": true}]}

Without ``--json``: one line per branch (where it starts and ends, and why) and per event.

``--out FILE`` (alias ``--png``) also writes the plot (:mod:`app.cli.trace_figure`): the
critical points' x and y against the key, by kind, with the events marked and labelled, in
the format of the suffix (.png, .pdf, .svg; checked before any work) at ``--dpi`` (default
300, print); the ``--json`` document then has ``"plot"``: FILE.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.cli.common import MAX_TRACE_WORK, Progress, UsageError, check_cost, load_cli_scene
from app.cli.plot_files import PRINT_DPI, check_size, plot_path, require_matplotlib
from app.cli.provenance import scene_provenance
from app.cli.trace_figure import trace_title, write_trace_plot
from qhcore.continuation import Trace, trace_critical_points, trace_to_json
from qhcore.scene import Scene, SceneError

MAX_STEPS = 10_000
"""Most grid steps a trace may take (each is a full critical-point search)."""
PROGRESS_MIN_WORK = 5000
"""Steps x (obstacles + 1) above which trace draws a progress bar (a few seconds)."""

_WHY = {"range": "the range's end", "event": "an event", "bounds": "the bounds",
        "singular": "a singular centre", "lost": "lost (no step continues it)"}


def steps_number(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 1 <= value <= MAX_STEPS:
        raise argparse.ArgumentTypeError(f"must be between 1 and {MAX_STEPS}: {text!r}")
    return value


def run_trace(args: argparse.Namespace) -> int:
    """Run ``trace`` for parsed ``args`` (``.scene``, ``.param``, ``.range``, ``.steps``,
    ``.search_every``, ``.json``, ``.out``, ``.dpi``); exit status."""
    scene, trace, plot = write_trace_file(args)
    if args.json:
        doc = trace_to_json(trace)
        if plot is not None:
            doc["plot"] = str(plot)
        doc["provenance"] = scene_provenance("trace", args, scene)
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return 0
    _table(scene.name, trace)
    if plot is not None:
        sys.stdout.write(f"plot: {plot}\n")
    return 0


def write_trace_file(args: argparse.Namespace) -> tuple[Scene, Trace, Path | None]:
    """The trace of parsed ``args``, and its plot written to ``args.out`` if given (checked
    before any work): ``(scene, trace, plot path or None)``."""
    scene = load_cli_scene(args.scene)
    lo, hi = args.range
    if lo == hi:
        raise UsageError(f"argument --range: the two ends are equal ({lo:g})")
    work = args.steps * (len(scene.obstacles) + 1)
    check_cost("--steps", f"{args.steps} steps x {len(scene.obstacles) + 1} (obstacles + 1) "
               f"is {work}", work, MAX_TRACE_WORK, getattr(args, "allow_long", False))
    plot = None
    dpi = getattr(args, "dpi", PRINT_DPI)
    if getattr(args, "out", None):
        plot = plot_path("--out", args.out)
        require_matplotlib("trace --out")
        check_size(None, dpi)
    bar = Progress(sys.stderr, "trace") if work >= PROGRESS_MIN_WORK else None
    try:
        trace = trace_critical_points(
            scene, args.param, (lo, hi), args.steps,
            search_every=min(args.search_every, args.steps),
            progress=None if bar is None else (lambda k, n: bar(k / n)))
    except SceneError as err:
        raise UsageError(str(err)) from None
    if bar is not None:
        bar(1.0)
    if plot is not None:
        write_trace_plot(*plot, trace, title=trace_title(scene.name, trace), dpi=dpi)
    return scene, trace, None if plot is None else plot[0]


def _table(name: str, trace: Trace) -> None:
    out = sys.stdout
    out.write(f"{name}: critical points as {trace.parameter} runs from {trace.range[0]:g} to "
              f"{trace.range[1]:g} ({trace.steps} steps)\n")
    if not trace.branches:
        out.write("no critical points inside the bounds anywhere in the range\n")
    else:
        out.write(f"{'#':>3}  {'kind':<12} {'from':>10} {'x':>11} {'y':>11}   "
                  f"{'to':>10} {'x':>11} {'y':>11}   starts at / ends at\n")
    for i, b in enumerate(trace.branches):
        (x0, y0), (x1, y1) = b.positions[0], b.positions[-1]
        out.write(f"{i:>3}  {b.kind:<12} {b.values[0]:>10.6g} {x0:>11.6f} {y0:>11.6f}   "
                  f"{b.values[-1]:>10.6g} {x1:>11.6f} {y1:>11.6f}   "
                  f"{_WHY[b.starts]} / {_WHY[b.ends]}\n")
    if not trace.events:
        out.write("no events: no two critical points meet in the range\n")
    for e in trace.events:
        who = ", ".join(f"#{j}" for j in e.branches[:-1]) + f" and #{e.branches[-1]}"
        what = {"vanish": "meet and vanish", "appear": "appear",
                "cross": "meet and leave in new directions"}[e.change]
        how = "" if e.exact else " (where J jumps, on the human's band: located by the steps)"
        out.write(f"event: {e.kind} at {trace.parameter} = {e.value:.10g}, "
                  f"({e.position[0]:.6f}, {e.position[1]:.6f}): {who} {what}{how}\n")
