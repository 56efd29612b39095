"""The ``qh-sandbox`` command line: ``serve`` (the default), ``analyze``, ``trace``,
``simulate``, ``basin``, ``sweep``, ``plot``, ``figures``.

Every subcommand that takes ``--json`` prints one JSON document on stdout, with its
``provenance`` (:mod:`app.cli.provenance`: the version and the input's hash). A bad scene
or argument prints one line on stderr naming the problem and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from app.cli.common import (
    ALLOW_LONG,
    DEFAULT_SCENE,
    EXIT_USAGE,
    UsageError,
    finite_float,
    port_number,
    positive_float,
    seed_number,
)
from app.cli.plot_files import PRINT_DPI
from app.cli.provenance import version_text

COMMANDS = ("serve", "analyze", "trace", "simulate", "basin", "sweep", "plot", "figures")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="qh-sandbox",
        description="Quasi-harmonic velocity potential fields (Nie & Necsulescu): "
        "the browser sandbox and headless analysis.",
    )
    parser.add_argument("--version", action="version", version=version_text())
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    serve = sub.add_parser("serve", help="serve the browser sandbox (the default command)")
    _add_serve_args(serve)

    analyze = sub.add_parser("analyze", help="find and classify the field's critical points")
    analyze.add_argument("scene", help="static scene name or path to a .toml/.json file")
    analyze.add_argument("--k-t", type=finite_float, default=None, help="override field.k_t")
    analyze.add_argument("--json", action="store_true", help="print one JSON document")

    trace = sub.add_parser("trace", help="follow the critical points as one scene key "
                           "(k_t by default) varies: their paths, where they meet and vanish")
    trace.add_argument("scene", help="static scene name or path to a .toml/.json file")
    trace.add_argument("--param", default="field.k_t", metavar="KEY",
                       help="the scalar scene key to vary, by its dotted path: field.k_t "
                       "(default), obstacles.0.q, goal.k, obstacles.1.position.0, ...")
    trace.add_argument("--range", type=finite_float, nargs=2, default=(0.0, 2.0),
                       metavar=("FROM", "TO"), help="the key's values (default 0 2)")
    trace.add_argument("--steps", type=_trace_steps, default=200,
                       help="grid steps over the range (default 200; branches take smaller "
                       "steps where they need to)")
    trace.add_argument("--search-every", type=_positive_int, default=1, metavar="N",
                       help="a full critical-point search every N steps to catch points "
                       "that are born (default 1)")
    _add_allow_long(trace)
    trace.add_argument("--json", action="store_true", help="print one JSON document")
    trace.add_argument("--out", "--png", dest="out", default=None, metavar="FILE",
                       help="plot the critical points' x and y against the key, with the "
                       "events: .png, .pdf or .svg (the suffix picks the format)")
    trace.add_argument("--dpi", type=positive_float, default=PRINT_DPI,
                       help=f"resolution of the plot, dots per inch (default {PRINT_DPI}, "
                       "print)")

    simulate = sub.add_parser("simulate", help="run the scene's robot (and human)")
    simulate.add_argument("scene")
    simulate.add_argument("--duration", type=positive_float, default=None, help="seconds")
    simulate.add_argument("--dt", type=positive_float, default=None, help="time step, s")
    simulate.add_argument("--k-t", type=finite_float, default=None, help="override field.k_t")
    simulate.add_argument("--seed", type=seed_number, default=None,
                          help="seed of the sensor noise (overrides simulation.seed)")
    _add_allow_long(simulate)
    simulate.add_argument("--json", action="store_true")
    simulate.add_argument("--csv", default=None, help="write one row per step to this file")

    basin = sub.add_parser("basin", help="outcome map over a grid of robot start positions")
    basin.add_argument("scene")
    basin.add_argument("--resolution", type=_int, default=50,
                       help="starts per side (default 50; at most 200, or 1000 with "
                       f"{ALLOW_LONG})")
    basin.add_argument("--duration", type=positive_float, default=None, help="seconds")
    basin.add_argument("--dt", type=positive_float, default=None, help="time step, s")
    basin.add_argument("--k-t", type=finite_float, default=None, help="override field.k_t")
    basin.add_argument("--seed", type=seed_number, default=None,
                       help="seed of the sensor noise (overrides simulation.seed)")
    _add_allow_long(basin)
    basin.add_argument("--json", action="store_true")
    basin.add_argument("--png", default=None, metavar="FILE",
                       help="write the outcome map with the bodies and the goal: .png, .pdf "
                       "or .svg (the suffix picks the format; no suffix: PNG)")
    basin.add_argument("--dpi", type=positive_float, default=PRINT_DPI,
                       help=f"resolution of the map, dots per inch (default {PRINT_DPI}, "
                       "print)")

    sweep = sub.add_parser("sweep", help="a parameter study: outcome fractions over many "
                           "scenes and starts (Dask, or --serial)")
    sweep.add_argument("study", help="study file (.toml/.json), see static_scenes/studies/")
    sweep.add_argument("--out", default=None,
                       help="the table, .parquet or .csv (default: STUDY.parquet); chunks "
                            "go to OUT.parts/ as they finish and a rerun resumes from them")
    sweep.add_argument("--summary", default=None, help="summary JSON (default: beside --out)")
    sweep.add_argument("--png", default=None, help="plot of the summary (default: beside --out)")
    mode = sweep.add_mutually_exclusive_group()
    mode.add_argument("--serial", action="store_true", help="run in this process, no Dask")
    mode.add_argument("--scheduler", default=None, metavar="ADDRESS",
                      help="run on an existing Dask cluster (tcp://host:port)")
    mode.add_argument("--workers", type=_positive_int, default=None,
                      help="worker processes of the local cluster (default: one per core)")
    sweep.add_argument("--json", action="store_true", help="print the summary as one JSON "
                       "document")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    from app.cli.plot import add_plot_arguments

    plot = sub.add_parser("plot", help="a figure of the scene as the paper draws it: bodies, "
                          "goal, human, surface, streamlines, critical points, the run")
    add_plot_arguments(plot, finite=finite_float, positive=positive_float, seed=seed_number)
    _add_allow_long(plot)

    from app.cli.figures import add_figures_arguments

    figures = sub.add_parser("figures", help="regenerate the paper's Figs. 1-6 and the "
                             "default scene's k_t trace in one command")
    add_figures_arguments(figures, positive=positive_float)
    return parser


def _add_allow_long(p: argparse.ArgumentParser) -> None:
    p.add_argument(ALLOW_LONG, action="store_true",
                   help="run even beyond the interactive limits (about a minute of work; "
                   "see docs/limits.md), up to the hard caps, with a progress bar on stderr")


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def _trace_steps(text: str) -> int:
    from app.cli.trace import steps_number

    return steps_number(text)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1: {text!r}")
    return value


def _add_serve_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default=DEFAULT_SCENE, help="static scene name or path")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=port_number, default=8080)
    p.add_argument("--shared", action="store_true",
                   help="one scene for every browser tab (default: one sandbox per tab)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="also accept pages and websockets from this origin or host name, "
                   "e.g. a reverse proxy's https://lab.school.example (repeatable); by "
                   "default only this server's own address and local names are accepted")
    p.add_argument("--workers", type=int, default=None,
                   help="processes that compute the field (default: one per core; "
                   "0 computes in the server process)")
    p.add_argument("--max-connections-per-address", type=_positive_int, default=None,
                   metavar="N", help="browser tabs (websockets) one client address may "
                   "have open at once (default 64; behind a reverse proxy every tab comes "
                   "from the proxy's address)")


def _serve(args: argparse.Namespace) -> int:
    from app.sandbox.server import ServeError, serve

    try:
        from app.sandbox.security import MAX_CONNECTIONS_PER_ADDRESS

        per_address = args.max_connections_per_address or MAX_CONNECTIONS_PER_ADDRESS
        return serve(scene=args.scene, host=args.host, port=args.port, shared=args.shared,
                     allow_origins=tuple(args.allow_origin), workers=args.workers,
                     max_connections_per_address=per_address)
    except ServeError as err:
        raise UsageError(str(err)) from None


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if not args_list or (args_list[0] not in COMMANDS
                         and args_list[0] not in ("-h", "--help", "--version")):
        args_list = ["serve", *args_list]
    try:
        args = build_parser().parse_args(args_list)
        if args.command == "analyze":
            from app.cli.analyze import run_analyze

            return run_analyze(args)
        if args.command == "trace":
            from app.cli.trace import run_trace

            return run_trace(args)
        if args.command == "simulate":
            from app.cli.simulate import run_simulate

            return run_simulate(args)
        if args.command == "basin":
            from app.cli.simulate import run_basin

            return run_basin(args)
        if args.command == "sweep":
            from app.cli.sweep import run_sweep

            return run_sweep(args)
        if args.command == "plot":
            from app.cli.plot import run_plot

            return run_plot(args)
        if args.command == "figures":
            from app.cli.figures import run_figures

            return run_figures(args)
        return _serve(args)
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
