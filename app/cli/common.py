"""What the command-line modules share: the usage error, argument types, scene loading,
the limits on what a command may cost, output paths and the progress bar.

A bad argument or scene raises :class:`UsageError`; :func:`app.cli.main.main` prints it
as one line on stderr and exits with :data:`EXIT_USAGE`. Every subcommand module imports
these from here (never from ``app.cli.main``), so ``python -m app.main`` and the
``qh-sandbox`` script share one class.

Limits (docs/limits.md): a run that would cost more than the interactive limits below
(about a minute on a 2-core laptop) is refused in one line before any work, unless
``--allow-long`` is given; then only the hard caps hold, and a progress bar with the time
left goes to stderr. The scene limits (:mod:`qhcore.scene`) hold everywhere, flag or not.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from qhcore.scene import MAX_MAGNITUDE, MAX_SIM_STEPS, Scene, SceneError, resolve_scene

DEFAULT_SCENE = "fig4_holonomic_go_round"
EXIT_USAGE = 2
ALLOW_LONG = "--allow-long"
"""The flag that lets a command exceed the interactive limits (up to the hard caps)."""

MAX_RUN_STEPS = 100_000
"""``simulate``: most steps (duration / dt) without --allow-long: about 20 s for a
holonomic robot and 70 s for the car following a human here (5000 and 1500 steps/s)."""
HARD_RUN_STEPS = MAX_SIM_STEPS
"""``simulate``, ``basin``: most steps with --allow-long (10^7)."""
MAX_BASIN_RESOLUTION = 200
"""``basin``: most starts per side without --allow-long (40 000 robots)."""
HARD_BASIN_RESOLUTION = 1000
"""``basin``: most starts per side with --allow-long (robots run in batches, so memory
stays bounded; the time does not)."""
MAX_BASIN_WORK = 1e9
"""``basin``: most starts x steps x (obstacles + 1) without --allow-long: a unit costs
50-80 ns here, so about a minute (the default map, 50 x 50 starts for 3000 steps in the
Fig. 4 scene, is 2.3e7 and takes about 1 s)."""
MAX_TRACE_WORK = 50_000
"""``trace``: most --steps x (obstacles + 1) without --allow-long (0.4-1 ms a unit here:
200 steps of a 200-obstacle scene take about 20 s; the 10 000-step cap holds anyway)."""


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


def check_cost(key: str, what: str, cost: float, limit: float, allow_long: bool,
               hard: float | None = None, hard_what: str = "") -> None:
    """Refuse a run whose ``cost`` is over the interactive ``limit`` (unless
    ``allow_long``) or over the ``hard`` cap, in one line naming ``key``.

    >>> try:
    ...     check_cost("--duration", "1e+07 steps", 1e7, 1e5, False)
    ... except UsageError as err:
    ...     print(err)
    --duration: 1e+07 steps, over the interactive limit of 100000; add --allow-long to run it anyway
    """
    if hard is not None and cost > hard:
        raise UsageError(f"{key}: {what}, over the limit of {hard:g}{hard_what}")
    if cost > limit and not allow_long:
        raise UsageError(f"{key}: {what}, over the interactive limit of {limit:g}; add "
                         f"{ALLOW_LONG} to run it anyway")


def output_path(key: str, path: str | Path) -> Path:
    """An output file the command will write, checked before any work: not a folder (a
    plot once went silently to DIR.png) and in a folder that exists."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{key}: {path} is a folder; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{key}: {path}: no such folder {parent}")
    return p


class Progress:
    """A one-line progress bar on stderr with the time spent and an estimate of the time
    left (the style of ``sweep``'s); call it with the fraction done.

    >>> import io
    >>> buf = io.StringIO()
    >>> bar = Progress(buf, "basin", clock=iter([0.0, 2.0, 4.0]).__next__)
    >>> bar(0.5); bar(1.0)
    >>> print(buf.getvalue().replace("\\r", "\\n"), end="")
    <BLANKLINE>
    basin [############.............]  50%, 2 s, ~2 s left
    basin [#########################] 100%, 4 s
    """

    def __init__(self, stream: TextIO | None, label: str,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.stream = stream
        self.label = label
        self.clock = clock
        self.t0 = clock()
        self.last = -1

    def __call__(self, fraction: float) -> None:
        pct = int(100 * min(max(fraction, 0.0), 1.0))
        if pct == self.last or self.stream is None:
            return
        self.last = pct
        n = pct // 4
        elapsed = self.clock() - self.t0
        left = elapsed * (100 - pct) / pct if pct else math.inf
        self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (25 - n)}] {pct:3d}%, "
                          f"{elapsed:.0f} s" + (f", ~{left:.0f} s left" if pct < 100 and
                                                math.isfinite(left) else ""))
        if pct >= 100:
            self.stream.write("\n")
        self.stream.flush()
