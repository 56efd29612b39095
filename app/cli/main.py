"""The ``qh-sandbox`` command line: ``serve`` (the default), ``analyze``, ``simulate``, ``basin``.

Every subcommand that takes ``--json`` prints one JSON document on stdout. A bad scene or
argument prints one line on stderr naming the problem and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from app.cli.common import (
    DEFAULT_SCENE,
    EXIT_USAGE,
    UsageError,
    finite_float,
    port_number,
    positive_float,
    seed_number,
)

COMMANDS = ("serve", "analyze", "simulate", "basin")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="qh-sandbox",
        description="Quasi-harmonic velocity potential fields (Nie & Necsulescu): "
        "the browser sandbox and headless analysis.",
    )
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    serve = sub.add_parser("serve", help="serve the browser sandbox (the default command)")
    _add_serve_args(serve)

    analyze = sub.add_parser("analyze", help="find and classify the field's critical points")
    analyze.add_argument("scene", help="static scene name or path to a .toml/.json file")
    analyze.add_argument("--k-t", type=finite_float, default=None, help="override field.k_t")
    analyze.add_argument("--json", action="store_true", help="print one JSON document")

    simulate = sub.add_parser("simulate", help="run the scene's robot (and human)")
    simulate.add_argument("scene")
    simulate.add_argument("--duration", type=positive_float, default=None, help="seconds")
    simulate.add_argument("--dt", type=positive_float, default=None, help="time step, s")
    simulate.add_argument("--k-t", type=finite_float, default=None, help="override field.k_t")
    simulate.add_argument("--seed", type=seed_number, default=None,
                          help="seed of the sensor noise (overrides simulation.seed)")
    simulate.add_argument("--json", action="store_true")
    simulate.add_argument("--csv", default=None, help="write one row per step to this file")

    basin = sub.add_parser("basin", help="outcome map over a grid of robot start positions")
    basin.add_argument("scene")
    basin.add_argument("--resolution", type=int, default=50, help="starts per side")
    basin.add_argument("--duration", type=positive_float, default=None, help="seconds")
    basin.add_argument("--dt", type=positive_float, default=None, help="time step, s")
    basin.add_argument("--k-t", type=finite_float, default=None, help="override field.k_t")
    basin.add_argument("--seed", type=seed_number, default=None,
                       help="seed of the sensor noise (overrides simulation.seed)")
    basin.add_argument("--json", action="store_true")
    basin.add_argument("--png", default=None, help="write the outcome map as a PNG")
    return parser


def _add_serve_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default=DEFAULT_SCENE, help="static scene name or path")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=port_number, default=8080)
    p.add_argument("--shared", action="store_true",
                   help="one scene for every browser tab (default: one sandbox per tab)")


def _serve(args: argparse.Namespace) -> int:
    from app.sandbox.server import ServeError, serve

    try:
        return serve(scene=args.scene, host=args.host, port=args.port, shared=args.shared)
    except ServeError as err:
        raise UsageError(str(err)) from None


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if not args_list or (args_list[0] not in COMMANDS and args_list[0] not in ("-h", "--help")):
        args_list = ["serve", *args_list]
    try:
        args = build_parser().parse_args(args_list)
        if args.command == "analyze":
            from app.cli.analyze import run_analyze

            return run_analyze(args)
        if args.command == "simulate":
            from app.cli.simulate import run_simulate

            return run_simulate(args)
        if args.command == "basin":
            from app.cli.simulate import run_basin

            return run_basin(args)
        return _serve(args)
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
