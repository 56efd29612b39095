"""Polling for a condition that another thread or process makes true (a server's loop, a
browser), shared by the test modules."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def wait_for(cond: Callable[[], Any], timeout: float = 60.0, what: str = "condition",
             poll_s: float = 0.05) -> Any:
    """``cond()``'s first truthy value, polled every ``poll_s`` s; AssertionError naming
    ``what`` after ``timeout`` s."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        out = cond()
        if out:
            return out
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
