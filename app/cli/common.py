"""What the command-line modules share: the usage error, argument types, scene loading.

A bad argument or scene raises :class:`UsageError`; :func:`app.cli.main.main` prints it
as one line on stderr and exits with :data:`EXIT_USAGE`. Every subcommand module imports
these from here (never from ``app.cli.main``), so ``python -m app.main`` and the
``qh-sandbox`` script share one class.
"""

from __future__ import annotations

import argparse

from qhcore.scene import MAX_MAGNITUDE, Scene, SceneError, resolve_scene

DEFAULT_SCENE = "fig4_holonomic_go_round"
EXIT_USAGE = 2


class UsageError(Exception):
    """A bad argument or scene: reported in one line, exit status 2."""


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    if abs(value) > MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(f"out of range (|value| <= {MAX_MAGNITUDE:g}): {text!r}")
    return value


def positive_float(text: str) -> float:
    value = _finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return value


def finite_float(text: str) -> float:
    return _finite_float(text)


def seed_number(text: str) -> int:
    """``--seed``: an integer in [0, 2^63)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"must be between 0 and 2^63 - 1: {text!r}")
    return value


def port_number(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be between 1 and 65535: {text!r}")
    return value


def load_cli_scene(name_or_path: str) -> Scene:
    """A scene by static name or path; :class:`SceneError` becomes a one-line usage error."""
    try:
        return resolve_scene(name_or_path)
    except SceneError as err:
        raise UsageError(str(err)) from None
