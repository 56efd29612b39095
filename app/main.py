"""``python -m app.main`` and the ``qh-sandbox`` script: both run :func:`app.cli.main.main`.

This module only forwards, so running it as ``__main__`` imports nothing twice (the CLI
modules never import this one).
"""

from __future__ import annotations

from app.cli.main import main

__all__ = ["main"]

if __name__ == "__main__":
    raise SystemExit(main())
