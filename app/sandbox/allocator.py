"""Process set-up for the sandbox: keep freed memory in the heap between updates.

An update allocates and frees about 10 MB of short-lived arrays (grids, line histories,
segments). With glibc's defaults the top of the heap is handed back to the kernel after
every update (the trim threshold adapts to the largest freed block, a few MB here) and
the next update page-faults it all back in: about 1000 minor faults, 2-3 ms of a 15 ms
update on a 2-core VM (``benchmarks/bench_update.py --allocator default`` shows it).
Raising the trim and mmap thresholds keeps up to ``trim_bytes`` of freed heap for reuse;
the process's resident size then stays at its high-water mark instead of breathing.

This is the process's C library configuration, so the sandbox's entry point calls it
(:func:`app.server.serve`); qhcore stays free of it.
"""

from __future__ import annotations

import ctypes
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def keep_freed_memory(trim_bytes: int = 128 << 20, mmap_bytes: int = 32 << 20) -> bool:
    """Tell glibc to keep up to ``trim_bytes`` of freed heap and to serve blocks below
    ``mmap_bytes`` (at most 32 MiB) from the heap. True if glibc took both settings;
    False elsewhere (another C library, another OS), where nothing is changed.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library this process already runs on
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, mmap_bytes)) and bool(
        mallopt(_M_TRIM_THRESHOLD, trim_bytes))
