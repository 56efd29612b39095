"""qhcore: the pure numpy/scipy core of qh-sandbox (Nie & Necsulescu's quasi-harmonic fields)."""
# qhcore is the pure numpy/scipy core: it must never import the viser front end or the app.

from importlib import metadata as _metadata

try:
    __version__: str = _metadata.version("qh-sandbox")
    """The installed distribution's version (``qh-sandbox --version`` prints it)."""
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"
