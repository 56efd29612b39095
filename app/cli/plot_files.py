"""Plot files: the format from the file name's suffix, matplotlib on Agg, print resolution.

Every plot the command line writes (``plot``, ``figures``, ``trace --out``, ``basin --png``,
``sweep --png``) goes through here:

* the format follows the suffix: ``.png``, ``.pdf`` or ``.svg`` (any case) is a real file of
  that format; a name without a suffix is a PNG (what ``--png NAME`` always wrote); any other
  suffix is a one-line :class:`~app.cli.common.UsageError` naming the option, raised by
  :func:`plot_path` before any work;
* matplotlib (the ``study`` extra) is imported by :func:`require_matplotlib`, which selects
  the Agg backend explicitly and otherwise fails in one line naming the extra;
* figures are :class:`matplotlib.figure.Figure` objects made without pyplot (no global
  figure registry), saved at :data:`PRINT_DPI` (300) unless told otherwise, with text kept
  as text (SVG ``<text>`` elements, TrueType fonts in PDF: a journal can edit them) and no
  time stamps in the metadata (the same figure gives the same file). Only the fonts that
  ship with matplotlib are used: nothing is downloaded.
"""

from __future__ import annotations

import importlib
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

from app.cli.common import UsageError, output_path

PLOT_FORMATS = ("png", "pdf", "svg")
"""The formats a plot may be written in, by suffix."""
PRINT_DPI = 300
"""Default resolution of every plot, dots per inch (print)."""
EXTRA_HINT = "pip install 'qh-sandbox[study]'"
MAX_DPI = 1200
MAX_SIZE_IN = 40.0
MAX_PIXELS = 1.2e8
"""Most pixels a plot may have (11 000 x 11 000): a typo in --dpi should not fill the disk."""

_RC: dict[str, Any] = {
    "svg.fonttype": "none",     # text stays text in SVG (searchable, editable)
    "svg.hashsalt": "qh-sandbox",  # stable element ids: the same figure, the same file
    "pdf.fonttype": 42,         # TrueType in PDF (editable; no Type 3 bitmaps)
    "font.family": "DejaVu Sans",  # ships with matplotlib
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "mathtext.fontset": "dejavusans",
    "axes.unicode_minus": True,
}


def plot_format(key: str, path: str | Path) -> str:
    """The format of a plot file named ``path``: its suffix without the dot, lower case;
    ``"png"`` without a suffix. Any other suffix is a one-line usage error naming ``key``.

    >>> plot_format("--out", "fig.PDF"), plot_format("--png", "map")
    ('pdf', 'png')
    >>> try:
    ...     plot_format("--out", "fig.jpg")
    ... except UsageError as err:
    ...     print(err)
    --out: fig.jpg: cannot write a .jpg plot; give a .png, .pdf or .svg file name
    """
    suffix = Path(path).suffix
    if not suffix:
        return "png"
    fmt = suffix[1:].lower()
    if fmt not in PLOT_FORMATS:
        raise UsageError(f"{key}: {path}: cannot write a {suffix} plot; give a .png, .pdf or "
                         ".svg file name")
    return fmt


def plot_path(key: str, path: str | Path) -> tuple[Path, str]:
    """``(path, format)`` of a plot to write, checked before any work: a known suffix
    (:func:`plot_format`), not a folder, in a folder that exists."""
    fmt = plot_format(key, path)
    return output_path(key, path), fmt


def check_size(size: tuple[float, float] | None, dpi: float) -> None:
    """Refuse an absurd ``--dpi`` or ``--size`` in one line, before any work."""
    if not 10 <= dpi <= MAX_DPI:
        raise UsageError(f"--dpi: must be between 10 and {MAX_DPI}, got {dpi:g}")
    if size is None:
        return
    w, h = size
    if not (0.5 <= w <= MAX_SIZE_IN and 0.5 <= h <= MAX_SIZE_IN):
        raise UsageError(f"--size: each side must be between 0.5 and {MAX_SIZE_IN:g} inches, "
                         f"got {w:g} x {h:g}")
    if w * h * dpi * dpi > MAX_PIXELS:
        raise UsageError(f"--size/--dpi: {w:g} x {h:g} in at {dpi:g} dpi is "
                         f"{w * h * dpi * dpi:.3g} pixels, over the limit of {MAX_PIXELS:.3g}")


def have_matplotlib() -> bool:
    """True when matplotlib can be imported."""
    try:
        importlib.import_module("matplotlib")
    except ImportError:
        return False
    return True


def require_matplotlib(what: str) -> None:
    """Import matplotlib with the Agg backend, or raise a one-line :class:`UsageError`
    naming the ``study`` extra (``what`` says which command or option needs it)."""
    try:
        matplotlib = importlib.import_module("matplotlib")
    except ImportError:
        raise UsageError(f"{what} needs the 'study' extra (missing: matplotlib): "
                         f"{EXTRA_HINT}") from None
    matplotlib.use("Agg")  # explicit: never a GUI backend, whatever MPLBACKEND says


def style() -> AbstractContextManager[Any]:
    """A context with the plots' rc settings (fonts, sizes, text kept as text)."""
    import matplotlib

    return matplotlib.rc_context(_RC)  # type: ignore[arg-type]


def new_figure(size_in: tuple[float, float], dpi: float) -> Any:
    """A :class:`matplotlib.figure.Figure` of ``size_in`` inches at ``dpi``, constrained
    layout (nothing clipped, nothing overlapping). Call inside :func:`style`."""
    from matplotlib.figure import Figure

    return Figure(figsize=size_in, dpi=dpi, layout="constrained")


def fit_legend(fig: Any, handles: list[Any], labels: list[str], *, most: int = 4,
               **kw: Any) -> Any:
    """A figure legend with as many columns (up to ``most``) as fit across the figure's
    width, measured (a legend wider than the figure would be cut)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(fig).get_renderer()
    n = max(1, min(most, len(labels)))
    while True:
        legend = fig.legend(handles, labels, ncols=n, **kw)
        if n == 1 or legend.get_window_extent(renderer).width <= 0.98 * fig.bbox.width:
            return legend
        legend.remove()
        n -= 1


def clipped_texts(fig: Any) -> list[str]:
    """What of ``fig`` reaches outside it (what a reader of the file would see cut): each
    axes with its labels and ticks, each legend, the figure's titles and texts, named by
    their text. Draws the figure once (Agg) to know."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    box = fig.bbox
    parts: list[tuple[str, Any]] = []
    for ax in fig.axes:
        if ax.get_visible():
            parts.append((f"axes {ax.get_title() or ax.get_xlabel() or ax.get_ylabel()!r}",
                          ax.get_tightbbox(renderer)))
    for legend in fig.legends:
        parts.append(("legend: " + " / ".join(t.get_text() for t in legend.get_texts()),
                      legend.get_window_extent(renderer)))
    for text in [*fig.texts, getattr(fig, "_suptitle", None)]:
        if text is not None and text.get_visible() and text.get_text():
            parts.append((text.get_text(), text.get_window_extent(renderer)))
    return [name for name, e in parts
            if e is not None and (e.x0 < box.x0 - 1 or e.y0 < box.y0 - 1
                                  or e.x1 > box.x1 + 1 or e.y1 > box.y1 + 1)]


def save_figure(fig: Any, path: Path, fmt: str, dpi: float, key: str) -> None:
    """Write ``fig`` to ``path`` as ``fmt`` at ``dpi`` (the figure's size in inches times
    ``dpi`` is the PNG's size in pixels); an OS error is a one-line error naming ``key``."""
    metadata: dict[str, Any] = {"Software": None} if fmt == "png" else {"Date": None}
    if fmt == "pdf":
        metadata["CreationDate"] = None
        metadata.pop("Date")
    try:
        fig.savefig(path, format=fmt, dpi=dpi, metadata=metadata)
    except OSError as err:
        raise UsageError(f"{key}: {path}: {err.strerror or err}") from None
