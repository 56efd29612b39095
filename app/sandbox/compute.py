"""The field layers' compute, in worker processes: one interpreter per core, not one for all.

Every sandbox (one per tab) has its own loop thread, but threads of one Python process
share one interpreter lock: with a class dragging at once the server used about 1.2 of
2 cores and each tab's updates queued behind the others'. So the pure part of an update
(field grid, surface mesh and its GLB bytes, streamlines lifted onto the surface,
critical points: :func:`compute_frame`) runs in a :class:`ComputePool` of worker
processes, and the loop thread only draws the returned :class:`FieldFrame`.

Scheduling: each loop has at most one request in flight (it waits for its frame, then
takes the latest state: latest wins per tab), and the pool serves requests first come,
first served, so every tab gets its turn (round robin over the busy tabs). A loop
reserves its worker before it takes that state (:meth:`ComputePool.reserve`), so time
spent queueing behind other tabs does not age the frame it then computes. When many tabs
are busy at once :meth:`ComputePool.budget` lowers the surface resolution and the
streamline density for everybody alike, so the rate per tab stays up (coarser, never
starved). A worker that dies (killed, out of memory) is replaced and its request sent
again, so its tab redraws.

Latest wins across the compute too: a request that a newer edit made pointless (the loop
would not draw it) is abandoned where it is, through its :class:`Ticket`, and the worker
is free for the next request at once (a big scene's robot view or a trace used to run to
its end, seconds, for nothing). Workers end with the server however it ends: they read
EOF from their pipe between requests and watch their parent's sentinel meanwhile, so a
server killed with SIGKILL leaves no worker computing on.

Nothing here imports viser: workers load numpy, scipy and qhcore only.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.context import SpawnContext
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.sandbox.analysis import (
    CriticalMarker,
    RestAnnulus,
    critical_points,
    sensed_critical_points,
    streamline_segments,
)
from app.sandbox.surface import (
    HeightMap,
    build_surface,
    colormap,
    grid_shape,
    hot_colours,
    surface_glb,
)
from app.sandbox.trace import TraceSpec, frame_trace, trace_key
from qhcore import human as hm
from qhcore import sim
from qhcore.continuation import Trace
from qhcore.field import (
    CompiledField,
    GridSample,
    compile_field,
    grid_points,
    inside_obstacles,
    sample_grid,
    singular_points,
    velocity,
)
from qhcore.scene import Scene, parse_scene
from qhcore.sensed import SensedField

__all__ = ["STAGES", "ComputePool", "FieldFrame", "FieldProbe", "FieldRequest", "HumanNow",
           "PoolClosed", "Superseded", "Ticket", "Worker", "compute_frame"]


HumanNow = tuple[tuple[float, float], tuple[float, float], int]
"""The walking human: position (units), velocity (units/s), index of its next waypoint."""


@dataclass(frozen=True)
class FieldRequest:
    """What one field update needs (all of it frozen and picklable)."""

    scene: Scene
    n_vertices: int
    """Surface grid vertices (the grid adapts to the bounds' aspect)."""
    surface: str
    """"phi", "log_speed", or "robot" (log10 |v| of the field the robot follows)."""
    height_scale: float
    density: int
    """Streamline seeds per side; 0 draws none."""
    human: HumanNow | None = None
    """Where the human is now (a running simulation); None: at the scene's start."""
    critical: bool = True
    """Compute the critical points (the robot's view skips them while a drag lasts)."""
    arrows: bool = False
    """Command arrows on a coarse grid."""
    trace: TraceSpec | None = None
    """Trace the critical points over the k_t slider's range (None: no trace)."""
    trace_reuse: Trace | None = None
    """The last frame's trace, for the same :func:`trace_key` and spec: used again when
    it passes through this frame's critical points (a k_t change)."""


@dataclass(frozen=True, eq=False)
class FieldProbe:
    """The field a frame shows, for close-ups: the scene's (:class:`CompiledField`) or the
    robot's (:class:`qhcore.sensed.SensedField`)."""

    scene_field: CompiledField
    sensed: SensedField | None = None

    def velocity(self, pts: NDArray[np.floating]) -> NDArray[np.floating]:
        if self.sensed is not None:
            return self.sensed.velocity(pts)
        return velocity(self.scene_field, pts)

    def singular_points(self) -> NDArray[np.float64]:
        if self.sensed is not None:
            return self.sensed.singular_points()
        return singular_points(self.scene_field)


@dataclass(frozen=True)
class FieldFrame:
    """Everything the field layers draw, computed from one :class:`FieldRequest`."""

    field: CompiledField
    """The scene's field (obstacles, goal or human) the frame was computed for."""
    probe: FieldProbe
    """The field the surface shows (the robot's in the robot's view)."""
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
    line_speeds: tuple[float, float] | None
    """The speeds (units/s) the streamlines' colour ramp runs between, or None."""
    critical: list[CriticalMarker]
    rest_annuli: list[RestAnnulus]
    arrow_points: NDArray[np.float32]
    """(K, 2, 3) command arrows (tail, head) on the surface; empty unless asked for."""
    arrow_colors: NDArray[np.uint8]
    compute_ms: float
    critical_done: bool = True
    """False when the critical points were skipped (robot's view while dragging)."""
    trace: Trace | None = None
    """The critical points' paths over k_t (the scene's field), when asked for."""
    trace_ms: float = 0.0
    """Time the trace took (0 when the last frame's was used again)."""
    trace_for: tuple[Scene, TraceSpec] | None = None
    """What the trace was computed for: (:func:`trace_key`, spec)."""


def _human_state(scene: Scene, human: HumanNow | None) -> hm.HumanState | None:
    if scene.human is None:
        return None
    params = hm.HumanParams.from_human(scene.human)
    if human is None:
        return hm.human_start(params, scene.human.position)
    (x, y), (vx, vy), target = human
    return hm.HumanState(position=np.array([x, y]), velocity=np.array([vx, vy]),
                         target=int(target))


def compute_frame(req: FieldRequest, check: Callable[[str], None] | None = None
                  ) -> FieldFrame:
    """The field layers of a scene (pure: runs in a worker process or in the caller).

    The scene's view shows the scene's field with the human's term where the human is
    now; the robot's view the command field its robot follows (sensor range and fade,
    the human as goal or obstacle with its speed term), its traps flagged. The trace (of
    the scene's field, over k_t) passes through the scene's critical points shown.

    ``check(stage)`` is called as each of :data:`STAGES` begins (and after every step of
    the trace); it raises to abandon the frame (see :class:`Ticket`)."""
    step = check if check is not None else _no_check
    t0 = time.perf_counter()
    scene = req.scene
    step("grid")
    hs = _human_state(scene, req.human)
    human_xy = None if hs is None else (float(hs.position[0]), float(hs.position[1]))
    f = compile_field(scene, human_position=human_xy) if scene.human is not None \
        else compile_field(scene)
    nx, ny = grid_shape(scene.bounds, req.n_vertices)
    sensed: SensedField | None = None
    rings: list[RestAnnulus] = []
    crit: list[CriticalMarker] = []
    if req.surface == "robot" and scene.robot is not None:
        world = sim.build_world(scene)
        sensed = SensedField.from_world(world, hs)
        sg = sensed.sample(nx, ny)
        g = GridSample(xs=sg.xs, ys=sg.ys, velocity=sg.velocity, speed=sg.speed,
                       potential=np.zeros_like(sg.speed), inside=sg.inside)
        line_field = world.field
        mode = "log_speed"
        if req.critical:
            step("critical")
            crit = sensed_critical_points(sensed)
    else:
        g = sample_grid(f, scene.bounds, nx, ny)  # one field evaluation shared by all layers
        line_field = f
        mode = "phi" if req.surface == "phi" else "log_speed"
        if req.critical:
            step("critical")
            crit, rings = critical_points(f, scene.bounds, sample=g)
    step("surface")
    mesh = build_surface(f, scene.bounds, mode=mode,  # type: ignore[arg-type]
                         height_scale=req.height_scale, sample=g)
    pts = np.zeros((0, 2, 3), np.float32)
    rgb = np.zeros((0, 2, 3), np.uint8)
    speeds: tuple[float, float] | None = None
    if req.density > 0:
        step("streamlines")
        goal_r = 0.0 if scene.goal is None or scene.human is not None else scene.goal.radius
        seg, sp = streamline_segments(line_field, scene.bounds, req.density, sample=g,
                                      goal_radius=goal_r)
        if len(seg):
            pts, rgb, speeds = _lift_lines(mesh.height, seg, sp, scene.extent)
    probe = FieldProbe(f, sensed)
    if req.arrows:
        step("arrows")
    arrows, arrow_rgb = (_arrows(probe, mesh.height, scene) if req.arrows
                         else (np.zeros((0, 2, 3), np.float32), np.zeros((0, 3), np.uint8)))
    trace, trace_ms, trace_for = None, 0.0, None
    if req.trace is not None:
        step("trace")
        t1 = time.perf_counter()
        trace_for = (trace_key(scene, human_xy), req.trace)
        # the points drawn, when they are the scene field's (not the robot's view)
        known = [(c.position, c.kind) for c in crit] if sensed is None else []
        trace, computed = frame_trace(trace_for[0], req.trace, scene.field.k_t, known,
                                      req.trace_reuse,
                                      progress=lambda _k, _n: step(TRACE_STEP))
        if computed:
            trace_ms = 1e3 * (time.perf_counter() - t1)
    step("glb")
    glb = surface_glb(mesh)
    return FieldFrame(field=f, probe=probe, height=mesh.height, surface_glb=glb,
                      nx=nx, ny=ny, line_points=pts, line_colors=rgb, line_speeds=speeds,
                      critical=crit,
                      rest_annuli=rings, arrow_points=arrows, arrow_colors=arrow_rgb,
                      compute_ms=1e3 * (time.perf_counter() - t0), critical_done=req.critical,
                      trace=trace, trace_ms=trace_ms, trace_for=trace_for)


def _arrows(probe: FieldProbe, hm: HeightMap, scene: Scene
            ) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Arrows of the shown command field (direction; colour by log speed) on a coarse
    grid outside the bodies: (K, 2, 3) tail and head on the surface, (K, 3) RGB."""
    _, _, grid = grid_points(scene.bounds, 18, 18, np.float64)
    p = grid.reshape(-1, 2)
    p = p[~inside_obstacles(probe.scene_field, p)]
    v = np.asarray(probe.velocity(p), dtype=np.float64)
    sp = np.hypot(v[:, 0], v[:, 1])
    u = v / np.maximum(sp, 1e-12)[:, None]
    end = p + u * (0.035 * scene.extent)
    z0 = hm.z_at(p) + 0.01 * scene.extent
    seg = np.stack([np.c_[p, z0], np.c_[end, z0]], 1).astype(np.float32)
    t = np.clip((np.log10(np.maximum(sp, 1e-9)) + 2) / 3, 0, 1)
    return seg, colormap(1 - t)


def _lift_lines(hm: HeightMap, seg: NDArray[np.float32], sp: NDArray[np.float32],
                extent: float
                ) -> tuple[NDArray[np.float32], NDArray[np.uint8], tuple[float, float]]:
    """Segments on the surface (a hair above it), coloured by log speed between its 5th
    and 95th percentiles; also those two speeds (for the key), units/s."""
    z = hm.z_at(seg) + np.float32(0.004 * extent)
    pts = np.concatenate([seg, z[..., None].astype(np.float32)], axis=-1)
    ls = np.log10(np.maximum(sp, 1e-9))
    lo, hi = np.percentile(ls, (5, 95))
    return pts, hot_colours((ls - lo) / max(hi - lo, 1e-9)), (10.0 ** lo, 10.0 ** hi)


# -- abandoning a stale request ------------------------------------------------------------

STAGES = ("queued", "grid", "critical", "surface", "streamlines", "arrows", "trace", "glb")
"""The stages of :func:`compute_frame`, in order (where an abandoned request stopped)."""
TRACE_STEP = "trace step"
"""What :func:`compute_frame` checks after each step of a trace (its stage: "trace")."""


class Superseded(Exception):
    """A newer edit made the request pointless and it was abandoned in ``stage``."""

    def __init__(self, stage: str, steps: int = 0) -> None:
        super().__init__(f"abandoned for a newer edit (in {stage})")
        self.stage = stage
        """The :data:`STAGES` entry the request had reached."""
        self.steps = steps
        """Trace steps it had done (when it stopped in the trace)."""


class _Abandon(BaseException):
    """Raised inside a compute to abandon it: a BaseException, so that no ``except
    Exception`` on the way (qhcore's, scipy's) mistakes it for a failure and goes on."""


def _no_check(_stage: str) -> None:
    pass


@dataclass(frozen=True)
class _Abandoned:
    """A worker's answer to a request it abandoned."""

    stage: str
    steps: int


class Ticket:
    """One field request's claim, cancellable from any thread (:meth:`cancel`).

    Why cooperative checks plus a signal: the stages of :func:`compute_frame` call a
    check as each begins and after every step of a trace, which catches most of a long
    compute, but a single stage can run for seconds (the robot's view of a scene of 200
    obstacles spends 9 s finding its critical points) and lives in qhcore, which knows
    nothing of tabs. So cancelling also sends the worker SIGUSR1, whose handler raises
    between two bytecodes of whatever the worker runs, when (and only when) the request it
    computes is the cancelled one: the handler compares the request's number with the
    highest cancelled number in the memory the two processes share, so a late signal never
    stops a newer request, and an idle worker ignores it. Terminating the worker instead
    would cost a fresh interpreter, its imports and warm-up (0.8 s of CPU here) for every
    edit that lands during a long compute; a flood of edits would spend the machine on
    restarts. Computing in the caller (``workers=0``) the checks alone apply.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cancelled = False
        self._bound: tuple[_Worker, int] | None = None

    @property
    def cancelled(self) -> bool:
        return self._cancelled

    def cancel(self) -> None:
        """Abandon the request (before it is sent: it never is); never blocks."""
        with self._lock:
            self._cancelled = True
            if self._bound is not None:
                self._bound[0].cancel(self._bound[1])

    def _bind(self, worker: _Worker, seq: int) -> bool:
        with self._lock:
            if self._cancelled:
                return False
            self._bound = (worker, seq)
            return True

    def _unbind(self) -> None:
        with self._lock:
            self._bound = None

    def check(self, stage: str) -> None:
        """The in-process check (``workers=0``)."""
        if self._cancelled:
            raise _Abandon("trace" if stage == TRACE_STEP else stage)


# shared words of a worker (int64): what the parent cancelled, whether the worker listens
# for the cancel signal, which request it computes, in which stage, how many trace steps
_CANCELLED, _READY, _SEQ, _STAGE, _STEPS = range(5)
_CANCEL_SIGNAL = getattr(signal, "SIGUSR1", None)

WARM_UP_SCENE = parse_scene({
    "name": "warm-up", "bounds": [[-2, -2], [2, 2]], "field": {"k_t": 0.5},
    "goal": {"position": [0, 1]},
    "obstacles": [{"position": [-0.1, 0], "q": 0.2}, {"position": [0.1, 0], "q": 0.2}],
    "robot": {"position": [0, -1.5], "sensor_range": 1.0}})
"""What a new worker computes once before its first request (two obstacles, a goal and a
robot: every kernel a frame uses)."""


def _exit_with_parent() -> None:
    """End this worker as soon as its parent is gone, even in the middle of a compute: a
    server that is killed (SIGKILL, the OOM killer) cannot stop its workers, and a worker
    only reads its pipe's EOF between requests (a trace can take seconds). The parent's
    sentinel (a pipe only the parent holds open) becomes readable when it dies."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        if _CANCEL_SIGNAL is not None:  # the cancel signal interrupts the main thread
            signal.pthread_sigmask(signal.SIG_BLOCK, {_CANCEL_SIGNAL})
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(0)

    threading.Thread(target=watch, daemon=True, name="qh-sandbox-parent-watch").start()


def _serve_requests(conn: Connection, shared: Any) -> None:
    """A worker process: answer ``(number, FieldRequest)``s on ``conn`` until it closes
    (or the parent dies) with ``(number, FieldFrame | error text | _Abandoned)``.

    A request that fails is answered with the error's text (the worker lives on)."""
    # Ctrl-C reaches the whole process group: the server shuts the workers down itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent()
    armed = [0]  # the number of the request being computed (0: none)

    def on_cancel(_signum: int, _frame: object) -> None:
        seq = armed[0]
        if seq and shared[_CANCELLED] >= seq:
            armed[0] = 0  # once: a second signal for it changes nothing
            raise _Abandon(STAGES[shared[_STAGE]])

    if _CANCEL_SIGNAL is not None:
        signal.signal(_CANCEL_SIGNAL, on_cancel)
        shared[_READY] = 1
    from app.sandbox.allocator import keep_freed_memory

    keep_freed_memory()
    # warm up (imports, caches, allocator) so a tab's first update is not the slow one; a
    # scene made here, so a worker never depends on a file (or on which scene is served)
    compute_frame(FieldRequest(WARM_UP_SCENE, 400, "phi", 1.0, 4))
    while True:
        try:
            seq, req = conn.recv()
        except (EOFError, OSError):
            return

        def check(stage: str, seq: int = seq) -> None:
            if stage == TRACE_STEP:
                shared[_STEPS] += 1
            else:
                shared[_STAGE] = STAGES.index(stage)
            if shared[_CANCELLED] >= seq:
                raise _Abandon(STAGES[shared[_STAGE]])

        reply: FieldFrame | str | _Abandoned
        try:
            try:
                shared[_STAGE], shared[_STEPS], shared[_SEQ] = 0, 0, seq
                armed[0] = seq
                check("queued")
                reply = compute_frame(req, check)
            finally:
                armed[0] = 0  # (a signal from here on is ignored)
        except _Abandon:
            reply = _Abandoned(STAGES[shared[_STAGE]], int(shared[_STEPS]))
        except Exception as exc:  # a scene the core cannot draw: say so, stay alive
            reply = f"{type(exc).__name__}: {exc}"
        shared[_SEQ] = 0
        try:
            conn.send((seq, reply))
        except (BrokenPipeError, OSError):
            return


class _Worker:
    """One worker process, the pipe to it (only its end is open in the child, so a worker
    that dies mid-reply reads as EOF here instead of a hang) and the words they share."""

    def __init__(self, ctx: SpawnContext) -> None:
        self.conn, child = ctx.Pipe()
        self.shared = ctx.RawArray(ctypes.c_int64, 5)
        self.seq = 0
        self.process = ctx.Process(target=_serve_requests, args=(child, self.shared),
                                   daemon=True, name="qh-sandbox-compute")
        self.process.start()
        child.close()

    def call(self, req: FieldRequest, ticket: Ticket | None = None
             ) -> FieldFrame | str | _Abandoned:
        self.seq += 1
        seq = self.seq
        if ticket is not None and not ticket._bind(self, seq):
            return _Abandoned("queued", 0)  # cancelled before it was sent
        try:
            self.conn.send((seq, req))
            while True:
                got, reply = self.conn.recv()
                if got == seq:
                    return reply
        finally:
            if ticket is not None:
                ticket._unbind()

    def cancel(self, seq: int) -> None:
        """Abandon request ``seq`` if the worker is still on it (never blocks)."""
        if self.shared[_CANCELLED] < seq:
            self.shared[_CANCELLED] = seq
        pid = self.process.pid
        # a worker that is not (or no longer) on ``seq`` ignores the signal (see Ticket);
        # one that has not installed its handler yet would die of it
        if _CANCEL_SIGNAL is not None and self.shared[_READY] and pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, _CANCEL_SIGNAL)

    def progress(self) -> tuple[int, str, int]:
        """(request number or 0, its stage, trace steps done): for tests and benchmarks."""
        return (int(self.shared[_SEQ]), STAGES[self.shared[_STAGE]],
                int(self.shared[_STEPS]))

    def stop(self) -> None:
        if self.process.is_alive():
            self.process.terminate()
        self.conn.close()


Worker = _Worker
"""A reserved worker (:meth:`ComputePool.reserve`)."""


class PoolClosed(RuntimeError):
    """The pool was closed while a request waited (the server is stopping)."""


MIN_VERTICES = 1600
"""The coarsest surface while many tabs are busy (40 x 40)."""
BUSY_WINDOW_S = 1.0
"""A tab counts as busy for this long after its last request."""


@dataclass
class ComputePool:
    """Worker processes computing :class:`FieldFrame`s for every sandbox of a server.

    ``workers=0`` computes in the calling thread (no processes: tests, tiny machines).
    A request takes the first idle worker; requests waiting for one are served in the
    order they came (a condition variable wakes its oldest waiter first).
    """

    workers: int | None = None
    """Worker processes; None: one per core."""
    _idle: list[_Worker] = field(default_factory=list, init=False, repr=False)
    _all: list[_Worker] = field(default_factory=list, init=False, repr=False)
    _cond: threading.Condition = field(default_factory=threading.Condition, init=False,
                                       repr=False)
    _last_request: dict[int, float] = field(default_factory=dict, init=False, repr=False)
    _closed: bool = field(default=False, init=False)
    _started: bool = field(default=False, init=False)
    restarts: int = field(default=0, init=False)
    """How many dead workers were replaced."""
    superseded: Counter[str] = field(default_factory=Counter, init=False)
    """Requests abandoned for a newer edit, by the stage they had reached."""
    superseded_steps: list[int] = field(default_factory=list, init=False)
    """Trace steps each of the last abandoned requests had done."""

    def __post_init__(self) -> None:
        if self.workers is None:
            self.workers = max(1, os.cpu_count() or 1)

    @property
    def n_workers(self) -> int:
        return int(self.workers or 0)

    def start(self) -> None:
        """Start the workers now (else on the first request); they warm up on their own."""
        with self._cond:
            if self._started or self._closed or self.n_workers == 0:
                return
            self._started = True
            ctx = multiprocessing.get_context("spawn")  # never fork a threaded server
            for _ in range(self.n_workers):
                w = _Worker(ctx)
                self._all.append(w)
                self._idle.append(w)
            self._cond.notify_all()

    def worker_pids(self) -> list[int]:
        """Process ids of the live workers (for tests and the benchmark)."""
        with self._cond:
            return sorted(w.process.pid for w in self._all
                          if w.process.is_alive() and w.process.pid is not None)

    def busy_tabs(self, now: float | None = None) -> int:
        """Tabs that asked for a frame within the last :data:`BUSY_WINDOW_S` seconds."""
        now = time.monotonic() if now is None else now
        with self._cond:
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

    def _take(self) -> _Worker:
        with self._cond:
            while not self._idle and not self._closed:
                self._cond.wait()
            if self._closed:
                raise PoolClosed("the compute pool is closed")
            return self._idle.pop(0)

    def _give_back(self, worker: _Worker) -> None:
        with self._cond:
            if self._closed:
                return
            self._idle.append(worker)
            self._cond.notify()

    def _replace(self, dead: _Worker) -> _Worker:
        dead.stop()
        with self._cond:
            if self._closed:
                raise PoolClosed("the compute pool is closed")
            fresh = _Worker(multiprocessing.get_context("spawn"))
            self._all = [fresh if w is dead else w for w in self._all]
            self.restarts += 1
            return fresh

    def reserve(self) -> _Worker | None:
        """Wait (first come, first served) for an idle worker and keep it for the caller's
        next :meth:`compute` (or :meth:`release`); None when computing in the caller.

        A loop reserves before it takes its snapshot, so a request that queued behind
        other tabs' computes the latest state, not the one current when it began to queue:
        with 29 tabs dragging a frame was one whole turn of the queue old (about 250 ms)."""
        if self.n_workers == 0:
            return None
        self.start()
        return self._take()

    def release(self, worker: _Worker | None) -> None:
        """Give back a reserved worker that no :meth:`compute` took."""
        if worker is not None:
            self._give_back(worker)

    def compute(self, req: FieldRequest, tab: int = 0, worker: _Worker | None = None,
                ticket: Ticket | None = None) -> FieldFrame:
        """The frame for ``req``, computed by ``worker`` (reserved) or the next idle one;
        blocks the calling (loop) thread and gives the worker back whatever happens. A
        worker that dies on the way is replaced and the request sent again; a scene the
        core cannot draw raises RuntimeError with the worker's message. When ``ticket``
        is cancelled meanwhile the compute stops where it is and :class:`Superseded`
        is raised (the worker is free at once)."""
        with self._cond:
            self._last_request[tab] = time.monotonic()
        if self.n_workers == 0:
            try:
                return compute_frame(req, None if ticket is None else ticket.check)
            except _Abandon as stop:
                self._superseded(str(stop.args[0]) if stop.args else "queued", 0)
                raise Superseded(str(stop.args[0]) if stop.args else "queued") from None
        self.start()
        if worker is None:
            worker = self._take()
        try:
            for _ in range(3):
                try:
                    reply = worker.call(req, ticket)
                except (EOFError, OSError):
                    if self._closed:
                        raise PoolClosed("the compute pool is closed") from None
                    worker = self._replace(worker)
                    continue
                if isinstance(reply, _Abandoned):
                    self._superseded(reply.stage, reply.steps)
                    raise Superseded(reply.stage, reply.steps)
                if isinstance(reply, str):
                    raise RuntimeError(f"the field could not be computed: {reply}")
                return reply
            raise RuntimeError("the compute workers keep dying")
        finally:
            self._give_back(worker)

    def _superseded(self, stage: str, steps: int) -> None:
        with self._cond:
            self.superseded[stage] += 1
            self.superseded_steps.append(steps)
            del self.superseded_steps[:-100]

    def progress(self) -> list[tuple[int, str, int]]:
        """Each worker's (request number or 0, stage, trace steps): tests and benchmarks."""
        with self._cond:
            return [w.progress() for w in self._all]

    def forget(self, tab: int) -> None:
        """A tab is gone: it no longer counts as busy."""
        with self._cond:
            self._last_request.pop(tab, None)

    def close(self) -> None:
        """Stop the workers at once (requests in flight raise :class:`PoolClosed`)."""
        with self._cond:
            self._closed = True
            workers, self._all, self._idle = self._all, [], []
            self._cond.notify_all()
        for w in workers:
            w.stop()
        deadline = time.monotonic() + 0.5
        for w in workers:
            w.process.join(max(0.0, deadline - time.monotonic()))
