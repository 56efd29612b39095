"""The field layers' compute, in worker processes: one interpreter per core, not one for all.

Every sandbox (one per tab) has its own loop thread, but threads of one Python process
share one interpreter lock: with a class dragging at once the server used about 1.2 of
2 cores and each tab's updates queued behind the others'. So the pure part of an update
(field grid, surface mesh and its GLB bytes, streamlines lifted onto the surface,
critical points: :func:`compute_frame`) runs in a :class:`ComputePool` of worker
processes, and the loop thread only draws the returned :class:`FieldFrame`.

Scheduling: each loop has at most one request in flight (it waits for its frame, then
takes the latest state: latest wins per tab), and the pool serves requests first come,
first served, so every tab gets its turn (round robin over the busy tabs). When many tabs
are busy at once :meth:`ComputePool.budget` lowers the surface resolution and the
streamline density for everybody alike, so the rate per tab stays up (coarser, never
starved). A worker that dies (killed, out of memory) breaks the executor: the pool
replaces it and the requests in flight are sent again, so their tabs redraw.

Nothing here imports viser: workers load numpy, scipy and qhcore only.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.sandbox.analysis import CriticalPoint, critical_points, streamline_segments
from app.sandbox.surface import HeightMap, build_surface, grid_shape, hot_colours, surface_glb
from qhcore.field import CompiledField, compile_field, sample_grid
from qhcore.scene import Scene

__all__ = ["ComputePool", "FieldFrame", "FieldRequest", "compute_frame"]


@dataclass(frozen=True)
class FieldRequest:
    """What one field update needs (all of it frozen and picklable)."""

    scene: Scene
    n_vertices: int
    """Surface grid vertices (the grid adapts to the bounds' aspect)."""
    surface: str
    """"phi" or "log_speed"."""
    height_scale: float
    density: int
    """Streamline seeds per side; 0 draws none."""


@dataclass(frozen=True)
class FieldFrame:
    """Everything the field layers draw, computed from one :class:`FieldRequest`."""

    field: CompiledField
    height: HeightMap
    """How values become heights; objects and markers are placed with it."""
    surface_glb: bytes
    """The coloured surface mesh as GLB bytes, ready for ``add_glb``."""
    nx: int
    ny: int
    line_points: NDArray[np.float32]
    """(M, 2, 3) streamline segments lifted onto the surface, display units."""
    line_colors: NDArray[np.uint8]
    """(M, 2, 3) RGB at both ends (black-red-yellow-white, slow to fast)."""
    critical: list[CriticalPoint]
    compute_ms: float


def compute_frame(req: FieldRequest) -> FieldFrame:
    """The field layers of a scene (pure: runs in a worker process or in the caller)."""
    t0 = time.perf_counter()
    scene = req.scene
    f = compile_field(scene)
    nx, ny = grid_shape(scene.bounds, req.n_vertices)
    g = sample_grid(f, scene.bounds, nx, ny)  # one field evaluation shared by all layers
    mesh = build_surface(f, scene.bounds, mode="phi" if req.surface == "phi" else "log_speed",
                         height_scale=req.height_scale, sample=g)
    pts = np.zeros((0, 2, 3), np.float32)
    rgb = np.zeros((0, 2, 3), np.uint8)
    if req.density > 0:
        goal_r = 0.0 if scene.goal is None else scene.goal.radius
        seg, sp = streamline_segments(f, scene.bounds, req.density, sample=g,
                                      goal_radius=goal_r)
        if len(seg):
            pts, rgb = _lift_lines(f, mesh.height, seg, sp, scene.extent)
    crit = critical_points(f, scene.bounds, sample=g)
    return FieldFrame(field=f, height=mesh.height, surface_glb=surface_glb(mesh), nx=nx, ny=ny,
                      line_points=pts, line_colors=rgb, critical=crit,
                      compute_ms=1e3 * (time.perf_counter() - t0))


def _lift_lines(f: CompiledField, hm: HeightMap, seg: NDArray[np.float32],
                sp: NDArray[np.float32], extent: float
                ) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Segments on the surface (a hair above it) and coloured by log speed."""
    z = hm.z_at(f, seg) + np.float32(0.004 * extent)
    pts = np.concatenate([seg, z[..., None].astype(np.float32)], axis=-1)
    ls = np.log10(np.maximum(sp, 1e-9))
    lo, hi = np.percentile(ls, (5, 95))
    return pts, hot_colours((ls - lo) / max(hi - lo, 1e-9))


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: the server shuts the workers down itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from app.sandbox.allocator import keep_freed_memory

    keep_freed_memory()


def _warm_up() -> int:
    """A first small task (imports, allocator) so a tab's first update is not the slow one."""
    from qhcore.scene import resolve_scene

    compute_frame(FieldRequest(resolve_scene("fig4_holonomic_go_round"), 400, "phi", 1.0, 4))
    return os.getpid()


MIN_VERTICES = 1600
"""The coarsest surface while many tabs are busy (40 x 40)."""
BUSY_WINDOW_S = 1.0
"""A tab counts as busy for this long after its last request."""


@dataclass
class ComputePool:
    """Worker processes computing :class:`FieldFrame`s for every sandbox of a server.

    ``workers=0`` computes in the calling thread (no processes: tests, tiny machines).
    """

    workers: int | None = None
    """Worker processes; None: one per core."""
    _executor: ProcessPoolExecutor | None = field(default=None, init=False, repr=False)
    _generation: int = field(default=0, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)
    _last_request: dict[int, float] = field(default_factory=dict, init=False, repr=False)
    _closed: bool = field(default=False, init=False)
    restarts: int = field(default=0, init=False)
    """How often a broken executor (a dead worker) was replaced."""

    def __post_init__(self) -> None:
        if self.workers is None:
            self.workers = max(1, os.cpu_count() or 1)

    @property
    def n_workers(self) -> int:
        return int(self.workers or 0)

    def start(self) -> None:
        """Start the workers now (else on the first request) and warm them up."""
        if self.n_workers == 0:
            return
        ex, _ = self._current()
        for _ in range(self.n_workers):
            ex.submit(_warm_up)

    def _current(self) -> tuple[ProcessPoolExecutor, int]:
        with self._lock:
            if self._closed:
                raise RuntimeError("the compute pool is closed")
            if self._executor is None:
                self._executor = ProcessPoolExecutor(
                    max_workers=self.n_workers, mp_context=multiprocessing.get_context("spawn"),
                    initializer=_worker_init)
            return self._executor, self._generation

    def _replace(self, generation: int) -> None:
        """Swap a broken executor for a new one (once per breakage, whoever notices)."""
        with self._lock:
            if self._generation != generation or self._closed:
                return
            old, self._executor = self._executor, None
            self._generation += 1
            self.restarts += 1
        if old is not None:
            old.shutdown(wait=False, cancel_futures=True)

    def worker_pids(self) -> list[int]:
        """Process ids of the live workers (for tests and the benchmark)."""
        with self._lock:
            ex = self._executor
        procs = getattr(ex, "_processes", None) or {}
        return sorted(p.pid for p in procs.values() if p.is_alive() and p.pid is not None)

    def busy_tabs(self, now: float | None = None) -> int:
        """Tabs that asked for a frame within the last :data:`BUSY_WINDOW_S` seconds."""
        now = time.monotonic() if now is None else now
        with self._lock:
            return sum(now - t < BUSY_WINDOW_S for t in self._last_request.values())

    def budget(self, n_vertices: int, density: int, busy: int) -> tuple[int, int]:
        """``(vertices, density)`` for a frame while ``busy`` tabs share the workers.

        Up to two busy tabs per worker get what they asked for; beyond that the surface
        shrinks with the number of busy tabs per worker (down to :data:`MIN_VERTICES`)
        and the streamline density with its square root, the same for every tab.

        >>> ComputePool(workers=2).budget(14400, 8, 4), ComputePool(workers=2).budget(14400, 8, 29)
        ((14400, 8), (1986, 4))
        """
        per_worker = busy / max(self.n_workers, 1)
        if per_worker <= 2.0:
            return n_vertices, density
        share = 2.0 / per_worker
        vertices = max(MIN_VERTICES, min(n_vertices, round(n_vertices * share)))
        dens = density if density == 0 else max(4, min(density, round(density * math.sqrt(share))))
        return int(vertices), int(dens)

    def compute(self, req: FieldRequest, tab: int = 0) -> FieldFrame:
        """The frame for ``req``, computed by a worker; blocks the calling (loop) thread.
        A worker death on the way is repaired and the request sent again."""
        with self._lock:
            self._last_request[tab] = time.monotonic()
        if self.n_workers == 0:
            return compute_frame(req)
        last: BaseException | None = None
        for _ in range(3):
            ex, gen = self._current()
            try:
                fut: Future[FieldFrame] = ex.submit(compute_frame, req)
                return fut.result()
            except BrokenProcessPool as err:
                last = err
                self._replace(gen)
            except RuntimeError as err:  # submit after shutdown: the executor was replaced
                if self._closed:
                    raise
                last = err
        raise RuntimeError(f"the compute workers keep failing: {last}")

    def forget(self, tab: int) -> None:
        """A tab is gone: it no longer counts as busy."""
        with self._lock:
            self._last_request.pop(tab, None)

    def close(self) -> None:
        """Stop the workers at once (requests in flight fail; their loops are ending)."""
        with self._lock:
            self._closed = True
            ex, self._executor = self._executor, None
        if ex is None:
            return
        procs = list((getattr(ex, "_processes", None) or {}).values())
        ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        deadline = time.monotonic() + 1.0
        for p in procs:
            p.join(max(0.0, deadline - time.monotonic()))

