"""A class on one server: 30 real websocket tabs, some of them dragging (run by hand, not a test).

The server runs in its own process (``python -m app.main --port P``, per-tab sandboxes, its
compute workers), so the clients never share its interpreter lock. The tabs are asyncio
websocket clients spread over ``--client-procs`` processes; each tab sends the camera
report a page sends, then reads every frame the server sends it (a tab that stopped
reading would stall the server's sends), as a browser does.

Scenarios (``--drag 0,5,10,29``): that many of the ``--tabs`` connected tabs drag obstacle 1
at once, the others stay idle, connected and reading. A dragging tab behaves like a browser
dragging the obstacle's gizmo: ``TransformControlsDragStartMessage``, then
``TransformControlsUpdateMessage`` at ``--rate`` per second (20: the client's maximum while
dragging) sweeping the obstacle back and forth for ``--duration`` seconds, then
``TransformControlsDragEndMessage``. Tabs start a fraction of an update period apart (a
class is not synchronised).

Latency, honestly under latest-wins coalescing: every update carries a distinct x; the
server's frame that carries both a new surface (``GlbMessage`` for ``/field/surface``) and
the obstacle node's ``SetPositionMessage`` (``/objects/obstacle_1``) at that x (one atomic
frame) shows that update; latency = that frame's arrival - that update's send time. Updates
replaced by a later one before being drawn are counted as superseded, not as latencies.

Per scenario: median and p95 latency over all dragging tabs, the least surfaces per second
of any dragging tab, the total, the surface's vertex count (read from the GLB), the server's
CPU (server process and all its descendants: /proc/<pid>/stat utime + stime, in cores
busy) and memory (RSS and PSS summed), the client processes' CPU, the machine's load
(/proc/loadavg), steal and the CPU used by everything else (other users of the machine).

    python benchmarks/bench_classroom.py [--rounds 2] [--duration 10] [--drag 0,5,10,29]
        [--tabs 30] [--client-procs 2] [--no-baseline] [--server-cmd CMD]
        [--profile 29 [--profile-out DIR] [--py-spy-arg=--gil]]

A quick single-tab run (one tab, dragging) is the baseline of each round; each round has a
fresh server. ``--profile N`` adds a round of its own where ``py-spy record`` (raw,
collapsed stacks) samples the server and its workers during the N-dragging scenario (those
figures are not mixed with the others). ``--server-cmd`` runs another server (a patched
tree, an instrumented one), ``--port P`` appended. The machine may be shared: compare
``other_cores`` and ``steal_pct`` between runs; ``*_ms_per_surface`` (CPU per surface
drawn) depends less on the load than latency and rates do. Targets (issue 8, 2 cores):
5 dragging median < 33 ms; 29 dragging median < 150 ms and every dragging tab >= 5
surfaces/s. The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools
import json
import math
import multiprocessing
import os
import shlex
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import msgspec.msgpack
import viser
from websockets.asyncio.client import ClientConnection, connect

from app.sandbox.wire import SURFACE_NODE, decode_frame

GIZMO = "/drag/obstacle_1"
OBSTACLE_NODE = "/objects/obstacle_1"
SELECT_ENTRY = "obstacle 1 (0.10, 0.00)"
"""The *Selected* list's entry for obstacle 1 of the default scene."""
HZ = os.sysconf("SC_CLK_TCK")
PAGE_KB = os.sysconf("SC_PAGE_SIZE") // 1024
ROOT = Path(__file__).resolve().parents[1]


# -- the tabs (run in the client processes) -----------------------------------------------

@dataclass
class Frame:
    t: float
    nbytes: int
    surface: bool
    obstacle_x: float | None
    vertices: int


@dataclass
class Tab:
    index: int
    ws: ClientConnection
    owner: str | None = None
    select_uuid: str | None = None
    """The panel's *Selected* list: only the selected object has a gizmo."""
    select_ready: bool = False
    """The list offers obstacle 1 (the server has filled it)."""
    gizmo: tuple[float, float, float] | None = None
    surface_seen: bool = False
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    frames: list[Frame] = field(default_factory=list)


def glb_vertices(glb: bytes) -> int:
    """Vertex count of a GLB's first accessor (the surface's POSITION), from its JSON chunk.

    >>> doc = b'{"accessors":[{"count":7}]} '
    >>> glb_vertices(b"glTF" + bytes(8) + len(doc).to_bytes(4, "little") + b"JSON" + doc)
    7
    """
    n = int.from_bytes(glb[12:16], "little")
    doc = json.loads(glb[20:20 + n])
    return int(doc["accessors"][0]["count"])


def _note(tab: Tab, frame: bytes, t: float, last: list[float]) -> None:
    msgs = decode_frame(frame)
    surface, ox, verts = False, None, 0
    for m in msgs:
        kind, name = m.get("type"), m.get("name")
        if kind == "GlbMessage" and name == SURFACE_NODE:
            surface = True
            props = m.get("props")
            if isinstance(props, dict) and isinstance(props.get("glb_data"), bytes):
                verts = glb_vertices(props["glb_data"])
        elif kind == "SetPositionMessage" and name == OBSTACLE_NODE:
            ox = float(m["position"][0])
        elif kind == "SetPositionMessage" and name == GIZMO:
            p = m["position"]
            tab.gizmo = (float(p[0]), float(p[1]), float(p[2]))
        elif kind == "TransformControlsMessage" and name == GIZMO:
            tab.owner = str(m.get("owner", ""))
        elif kind == "GuiDropdownMessage" and isinstance(m.get("props"), dict) and \
                m["props"].get("label") == "Selected":
            tab.select_uuid = str(m["uuid"])
        elif kind == "GuiUpdateMessage" and m.get("uuid") == tab.select_uuid and \
                SELECT_ENTRY in (m.get("updates") or {}).get("options", ()):
            tab.select_ready = True
    tab.frames.append(Frame(t, len(frame), surface, ox, verts))
    last[0] = t
    if surface:
        tab.surface_seen = True
    if tab.surface_seen and tab.owner is not None and tab.gizmo is not None:
        tab.ready.set()


async def _read(tab: Tab, last: list[float]) -> None:
    try:
        async for frame in tab.ws:
            t = time.monotonic()  # arrival, before decoding
            assert isinstance(frame, bytes)
            _note(tab, frame, t, last)
    except Exception:  # the server went away: the tab stops reading
        return


async def _send(ws: ClientConnection, msg_type: str, **fields: Any) -> None:
    await ws.send(msgspec.msgpack.encode({"type": msg_type, **fields}))


async def _sleep_until(t: float) -> None:
    dt = t - time.monotonic()
    if dt > 0:
        await asyncio.sleep(dt)


def sweep_x(base: float, i: int, rate: float) -> float:
    """The i-th update's x: to the right and back once every 2 s, plus 1e-6 * i so that
    every update of a drag has its own x.

    >>> len({sweep_x(0.1, i, 20.0) for i in range(400)})
    400
    """
    n = max(2, round(2.0 * rate))  # updates per sweep (there and back)
    ph = (i % n) / n
    tri = 2.0 * ph if ph < 0.5 else 2.0 * (1.0 - ph)
    return base + 0.05 + 0.25 * tri + 1e-6 * i


async def _drag(tab: Tab, t0: float, duration: float, rate: float) -> dict[str, Any]:
    assert tab.owner is not None and tab.gizmo is not None
    gx, gy, gz = tab.gizmo
    n = max(1, round(duration * rate))
    sent: list[tuple[float, float]] = []
    await _sleep_until(t0)
    await _send(tab.ws, "TransformControlsDragStartMessage", name=GIZMO, owner=tab.owner)
    for i in range(n):
        await _sleep_until(t0 + i / rate)
        x = sweep_x(gx, i, rate)
        t = time.monotonic()
        await _send(tab.ws, "TransformControlsUpdateMessage", name=GIZMO,
                    wxyz=(1.0, 0.0, 0.0, 0.0), position=(x, gy, gz), owner=tab.owner)
        sent.append((x, t))
    await _sleep_until(t0 + n / rate)
    t_end = time.monotonic()
    await _send(tab.ws, "TransformControlsDragEndMessage", name=GIZMO, owner=tab.owner)
    return {"t0": t0, "t_end": t_end, "sent": sent}


def analyse(frames: list[Frame], t0: float, t_end: float,
            sent: list[tuple[float, float]]) -> dict[str, Any]:
    """One dragging tab's figures from its frames and what it sent."""
    index = {round(x, 9): i for i, (x, _) in enumerate(sent)}
    shown: dict[int, float] = {}
    order: list[int] = []
    in_window, verts, nbytes = 0, [], 0
    release = None
    for f in frames:
        if f.t < t0:
            continue
        if f.t <= t_end:
            nbytes += f.nbytes
            if f.surface:
                in_window += 1
                verts.append(f.vertices)
        elif f.surface and release is None:
            release = f.t - t_end
        if f.surface and f.obstacle_x is not None:
            i = index.get(round(f.obstacle_x, 9))
            if i is not None and i not in shown:
                shown[i] = f.t
                order.append(i)
    last = max(shown) if shown else -1
    superseded = sum(1 for i in range(len(sent)) if i not in shown and i < last)
    span = max(t_end - t0, 1e-9)
    return {
        "latencies_ms": [1e3 * (shown[i] - sent[i][1]) for i in sorted(shown)],
        "sent": len(sent),
        "shown": len(shown),
        "superseded": superseded,
        "unshown_at_end": len(sent) - len(shown) - superseded,
        "out_of_order": sum(1 for a, b in itertools.pairwise(order) if b < a),
        "surfaces_per_s": in_window / span,
        "send_rate": len(sent) / span,
        "vertices": verts,
        "bytes_per_s": nbytes / span,
        "release_ms": None if release is None else 1e3 * release,
    }


async def _client(conn: Connection, url: str, tab_ids: list[int]) -> None:
    loop = asyncio.get_running_loop()
    last = [time.monotonic()]
    ws_url = url.replace("http://", "ws://", 1)
    tabs: list[Tab] = []
    readers: list[asyncio.Task[None]] = []
    for i in tab_ids:
        ws = await connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
                           max_size=None, compression=None, open_timeout=60)
        tab = Tab(i, ws)
        tabs.append(tab)
        readers.append(asyncio.create_task(_read(tab, last)))
        await _send(ws, "ViewerCameraMessage", wxyz=(1.0, 0.0, 0.0, 0.0),
                    position=(0.0, -3.0, 3.0), fov=1.3, near=0.01, far=1000.0,
                    image_height=540, image_width=880, look_at=(0.0, 0.0, 0.0),
                    up_direction=(0.0, 0.0, 1.0))

    async def select_obstacle(tab: Tab) -> None:
        # only the selected object has a gizmo: select obstacle 1 as a user would
        while tab.select_uuid is None or not tab.select_ready:
            await asyncio.sleep(0.05)
        await _send(tab.ws, "GuiUpdateMessage", uuid=tab.select_uuid,
                    updates={"value": SELECT_ENTRY})

    try:
        await asyncio.wait_for(asyncio.gather(*(select_obstacle(t) for t in tabs)), 120)
        await asyncio.wait_for(asyncio.gather(*(t.ready.wait() for t in tabs)), 120)
    except TimeoutError:
        conn.send(("error", f"tabs not ready: {[t.index for t in tabs if not t.ready.is_set()]}"))
        return
    conn.send(("ready", len(tabs)))
    by_id = {t.index: t for t in tabs}
    while True:
        cmd = await loop.run_in_executor(None, conn.recv)
        if cmd[0] == "close":
            break
        if cmd[0] == "quiet":  # wait until no tab has had a frame for cmd[1] s
            quiet, limit = cmd[1], time.monotonic() + cmd[2]
            while time.monotonic() - last[0] < quiet and time.monotonic() < limit:
                await asyncio.sleep(0.1)
            conn.send(("quiet", time.monotonic() - last[0]))
            continue
        _, drag_ids, t_start, duration, rate, tail = cmd
        for t in tabs:
            t.frames.clear()
        await _sleep_until(t_start)
        cpu0 = sum(os.times()[:2])
        wall0 = time.monotonic()
        draggers = [by_id[i] for i in drag_ids if i in by_id]
        # a class is not synchronised: the dragging tabs start 1/len of a period apart
        stagger = 1.0 / rate / max(1, len(drag_ids))
        jobs = [_drag(t, t_start + drag_ids.index(t.index) * stagger, duration, rate)
                for t in draggers]
        lags: list[float] = []
        monitor = asyncio.create_task(_lag_monitor(lags))
        results = await asyncio.gather(*jobs)
        monitor.cancel()
        cpu1 = sum(os.times()[:2])
        wall1 = time.monotonic()
        limit = time.monotonic() + tail
        await asyncio.sleep(0.5)
        while time.monotonic() - last[0] < 1.0 and time.monotonic() < limit:
            await asyncio.sleep(0.1)
        out = {t.index: analyse(t.frames, r["t0"], r["t_end"], r["sent"])
               for t, r in zip(draggers, results, strict=True)}
        idle_frames = sum(len(t.frames) for t in tabs if t.index not in drag_ids)
        conn.send(("result", {"tabs": out, "cpu_s": cpu1 - cpu0, "wall_s": wall1 - wall0,
                              "idle_frames": idle_frames, "loop_lag_ms": lags}))
    for t in tabs:
        await t.ws.close()
    for r in readers:
        r.cancel()


async def _lag_monitor(lags: list[float], period: float = 0.01) -> None:
    """How late this client's event loop wakes up (ms): a busy or starved client process
    would delay the arrival times it records, and show here."""
    while True:
        t = time.monotonic()
        await asyncio.sleep(period)
        lags.append(1e3 * (time.monotonic() - t - period))


def client_main(conn: Connection, url: str, tab_ids: list[int]) -> None:
    """A client process: ``tab_ids`` tabs on one asyncio loop, driven over ``conn``."""
    with contextlib.suppress(EOFError, KeyboardInterrupt):
        asyncio.run(_client(conn, url, tab_ids))


# -- the machine and the server's processes (read from /proc) -----------------------------

def descendants(pid: int) -> list[int]:
    """``pid`` and every process below it (the server, its compute workers, ...)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    todo += [int(c) for c in fh.read().split()]
        except OSError:
            continue
    return out


def cpu_ticks(pid: int) -> int:
    """utime + stime of one process, clock ticks (0 if it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            rest = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0
    return int(rest[11]) + int(rest[12])  # fields 14 and 15 of proc(5)


def memory_kb(pid: int) -> tuple[int, int]:
    """(RSS, PSS) of one process, kB."""
    rss = pss = 0
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Rss:"):
                    rss = int(line.split()[1])
                elif line.startswith("Pss:"):
                    pss = int(line.split()[1])
    except OSError:
        try:
            with open(f"/proc/{pid}/statm") as fh:
                rss = int(fh.read().split()[1]) * PAGE_KB
        except OSError:
            pass
    return rss, pss


def machine_ticks() -> tuple[int, int, int]:
    """(busy, steal, total) clock ticks of the whole machine, from /proc/stat."""
    with open("/proc/stat") as fh:
        v = [int(x) for x in fh.readline().split()[1:9]]
    user, nice, system, _idle, _iowait, irq, softirq, steal = v
    return user + nice + system + irq + softirq, steal, sum(v)


def loadavg() -> float:
    with open("/proc/loadavg") as fh:
        return float(fh.read().split()[0])


class Meter:
    """CPU of process groups, the machine's busy and stolen time, and memory, over a window."""

    def __init__(self, groups: dict[str, list[int]]) -> None:
        self.groups = groups
        self.t0 = time.monotonic()
        self.ticks0 = {k: sum(cpu_ticks(p) for p in ps) for k, ps in groups.items()}
        self.machine0 = machine_ticks()
        self.load0 = loadavg()
        self.rss_max = self.pss_max = 0

    def sample_memory(self, pids: list[int]) -> None:
        mem = [memory_kb(p) for p in pids]
        self.rss_max = max(self.rss_max, sum(m[0] for m in mem))
        self.pss_max = max(self.pss_max, sum(m[1] for m in mem))

    def stop(self) -> dict[str, Any]:
        wall = max(time.monotonic() - self.t0, 1e-9)
        busy0, steal0, total0 = self.machine0
        busy1, steal1, total1 = machine_ticks()
        cores = {k: (sum(cpu_ticks(p) for p in ps) - self.ticks0[k]) / HZ / wall
                 for k, ps in self.groups.items()}
        machine = (busy1 - busy0) / HZ / wall
        return {
            "cores": {k: round(v, 3) for k, v in cores.items()},
            "machine_busy_cores": round(machine, 3),
            "other_cores": round(machine - sum(cores.values()), 3),
            "steal_pct": round(100.0 * (steal1 - steal0) / max(total1 - total0, 1), 2),
            "loadavg": [self.load0, loadavg()],
            "rss_mb": round(self.rss_max / 1024, 1),
            "pss_mb": round(self.pss_max / 1024, 1),
        }


# -- the server and the clients -----------------------------------------------------------

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """``cmd --port P`` (``python -m app.main``) in its own process, its log in a file."""

    def __init__(self, log_dir: Path, cmd: list[str]) -> None:
        self.port = free_port()
        self.log = log_dir / f"server-{self.port}.log"
        self._fh = self.log.open("w")
        self.proc = subprocess.Popen(
            [*cmd, "--port", str(self.port)],
            cwd=ROOT, stdout=self._fh, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while "serving" not in self.log.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the server did not start:\n{self.log.read_text()}")
            time.sleep(0.1)
        self.url = f"http://127.0.0.1:{self.port}"

    @property
    def pids(self) -> list[int]:
        return descendants(self.proc.pid)

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._fh.close()


class Clients:
    """``n_tabs`` tabs spread over ``n_procs`` client processes."""

    def __init__(self, url: str, n_tabs: int, n_procs: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.conns: list[Connection] = []
        self.procs: list[Any] = []
        n_procs = max(1, min(n_procs, n_tabs))
        for k in range(n_procs):
            ids = list(range(k, n_tabs, n_procs))
            mine, theirs = ctx.Pipe()
            p = ctx.Process(target=client_main, args=(theirs, url, ids), daemon=True)
            p.start()
            theirs.close()
            self.conns.append(mine)
            self.procs.append(p)
        for c in self.conns:
            if not c.poll(180):
                raise SystemExit("the tabs did not connect within 180 s")
            kind, info = c.recv()
            if kind != "ready":
                raise SystemExit(f"a client process failed: {info}")

    @property
    def pids(self) -> list[int]:
        return [int(p.pid) for p in self.procs]

    def quiet(self, quiet: float = 1.0, limit: float = 60.0) -> None:
        for c in self.conns:
            c.send(("quiet", quiet, limit))
        for c in self.conns:
            c.recv()

    def close(self) -> None:
        for c in self.conns:
            with contextlib.suppress(OSError):
                c.send(("close",))
        for p in self.procs:
            p.join(10)
            if p.is_alive():
                p.terminate()


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile ``q`` (0..100) of ``values``.

    >>> percentile([float(i) for i in range(1, 101)], 95)
    95.0
    """
    v = sorted(values)
    return v[max(0, min(len(v) - 1, math.ceil(q / 100.0 * len(v)) - 1))]


def run_scenario(server: Server, clients: Clients, n_drag: int, n_tabs: int, duration: float,
                 rate: float, profile_out: Path | None = None, spy_args: tuple[str, ...] = ()
                 ) -> dict[str, Any]:
    """``n_drag`` of the tabs drag at once for ``duration`` s; the figures of that window."""
    clients.quiet(1.0, 60.0)
    drag_ids = list(range(n_drag))  # tab i lives in client process i % n_procs
    t_start = time.monotonic() + 1.0
    for c in clients.conns:
        c.send(("drag", drag_ids, t_start, duration, rate, 30.0))
    spy = None
    if profile_out is not None:
        spy = subprocess.Popen(
            [str(Path(sys.executable).with_name("py-spy")), "record", "--pid",
             str(server.proc.pid), "--subprocesses", "--duration", str(int(duration - 1)),
             "--rate", "100", "--format", "raw", "--output", str(profile_out), "--nonblocking",
             *spy_args],
            stdout=profile_out.with_suffix(".log").open("w"), stderr=subprocess.STDOUT)
    while time.monotonic() < t_start:
        time.sleep(0.005)
    spids = server.pids
    meter = Meter({"server_main": [server.proc.pid], "server_workers": spids[1:],
                   "clients": clients.pids})
    while time.monotonic() < t_start + duration:
        meter.sample_memory(spids)
        time.sleep(0.25)
    machine = meter.stop()
    results = [c.recv()[1] for c in clients.conns]
    if spy is not None:
        spy.wait(60)
    tabs = [t for r in results for t in r["tabs"].values()]
    lat = [x for t in tabs for x in t["latencies_ms"]]
    verts = [v for t in tabs for v in t["vertices"]]
    sps = [t["surfaces_per_s"] for t in tabs]
    medians = [statistics.median(t["latencies_ms"]) for t in tabs if t["latencies_ms"]]
    rel = [t["release_ms"] for t in tabs if t["release_ms"] is not None]
    cores = machine["cores"]
    n_surf = max(sum(sps) * duration, 1e-9)
    lags = [x for r in results for x in r["loop_lag_ms"]]
    out: dict[str, Any] = {
        "tabs": n_tabs, "dragging": n_drag, "duration_s": duration,
        "latency_median_ms": round(statistics.median(lat), 1) if lat else None,
        "latency_p95_ms": round(percentile(lat, 95), 1) if lat else None,
        "latency_max_ms": round(max(lat), 1) if lat else None,
        "tab_median_ms_range": [round(min(medians), 1), round(max(medians), 1)]
        if medians else None,
        "surfaces_per_s_min": round(min(sps), 2) if sps else None,
        "surfaces_per_s_median": round(statistics.median(sps), 2) if sps else None,
        "surfaces_per_s_total": round(sum(sps), 1),
        "surfaces_per_s_per_tab": [round(x, 2) for x in sps],
        "updates_sent": sum(t["sent"] for t in tabs),
        "updates_shown": sum(t["shown"] for t in tabs),
        "updates_superseded": sum(t["superseded"] for t in tabs),
        "updates_unshown_at_end": sum(t["unshown_at_end"] for t in tabs),
        "out_of_order": sum(t["out_of_order"] for t in tabs),
        "send_rate_min": round(min(t["send_rate"] for t in tabs), 2) if tabs else None,
        "surface_vertices_median": int(statistics.median(verts)) if verts else None,
        "surface_vertices_range": [min(verts), max(verts)] if verts else None,
        "mb_per_s_per_tab_median": round(statistics.median(
            t["bytes_per_s"] for t in tabs) / 1e6, 2) if tabs else None,
        "release_ms_median": round(statistics.median(rel), 1) if rel else None,
        "idle_tab_frames": sum(r["idle_frames"] for r in results),
        "server_cores": round(cores["server_main"] + cores["server_workers"], 3),
        "server_main_cores": cores["server_main"],
        "server_worker_cores": cores["server_workers"],
        "server_main_ms_per_surface": round(1e3 * cores["server_main"] * duration / n_surf, 2)
        if n_drag else None,
        "worker_ms_per_surface": round(1e3 * cores["server_workers"] * duration / n_surf, 2)
        if n_drag else None,
        "client_cores": cores["clients"],
        "client_loop_lag_ms_p95": round(percentile(lags, 95), 1) if lags else None,
        "client_loop_lag_ms_max": round(max(lags), 1) if lags else None,
        "client_cores_self_reported": round(sum(r["cpu_s"] for r in results)
                                            / max(duration, 1e-9), 3),
        "machine_busy_cores": machine["machine_busy_cores"],
        "other_cores": machine["other_cores"],
        "steal_pct": machine["steal_pct"],
        "loadavg_start_end": machine["loadavg"],
        "server_rss_mb": machine["rss_mb"],
        "server_pss_mb": machine["pss_mb"],
        "server_processes": len(spids),
    }
    return out


def run_round(n_tabs: int, drags: list[int], duration: float, rate: float, n_procs: int,
              log_dir: Path, cmd: list[str], profile: tuple[int, Path] | None = None,
              spy_args: tuple[str, ...] = ()) -> list[dict[str, Any]]:
    server = Server(log_dir, cmd)
    clients = None
    try:
        t0 = time.monotonic()
        clients = Clients(server.url, n_tabs, n_procs)
        connect_s = time.monotonic() - t0
        out = []
        for n in drags:
            prof = profile[1] if profile is not None and profile[0] == n else None
            res = run_scenario(server, clients, n, n_tabs, duration, rate, prof, spy_args)
            res["connect_s"] = round(connect_s, 1)
            if prof is not None:
                res["profile"] = str(prof)
            out.append(res)
            _print_row(res)
        return out
    finally:
        if clients is not None:
            clients.close()
        server.stop()


COLUMNS = (("tabs", "tabs"), ("drag", "dragging"), ("med ms", "latency_median_ms"),
           ("p95 ms", "latency_p95_ms"), ("min s/s", "surfaces_per_s_min"),
           ("tot s/s", "surfaces_per_s_total"), ("verts", "surface_vertices_median"),
           ("srv cores", "server_cores"), ("main ms/s", "server_main_ms_per_surface"),
           ("wrk ms/s", "worker_ms_per_surface"), ("cli cores", "client_cores"),
           ("cli lag95", "client_loop_lag_ms_p95"),
           ("other", "other_cores"), ("steal%", "steal_pct"), ("load", "loadavg_start_end"),
           ("RSS MB", "server_rss_mb"), ("PSS MB", "server_pss_mb"))


def _print_row(res: dict[str, Any]) -> None:
    if not getattr(_print_row, "header", False):
        print("  ".join(f"{h:>9s}" for h, _ in COLUMNS), flush=True)
        _print_row.header = True  # type: ignore[attr-defined]
    cells = []
    for _, k in COLUMNS:
        v = res.get(k)
        if isinstance(v, list):
            v = "/".join(f"{x:g}" for x in v)
        cells.append(f"{'-' if v is None else v!s:>9s}")
    print("  ".join(cells), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tabs", type=int, default=30)
    ap.add_argument("--drag", default="0,5,10,29", help="dragging tabs per scenario")
    ap.add_argument("--duration", type=float, default=10.0, help="s each drag lasts")
    ap.add_argument("--rate", type=float, default=20.0, help="updates per s while dragging")
    ap.add_argument("--rounds", type=int, default=2, help="a fresh server per round")
    ap.add_argument("--client-procs", type=int, default=2)
    ap.add_argument("--no-baseline", action="store_true", help="skip the single-tab run")
    ap.add_argument("--profile", type=int, default=None, metavar="N",
                    help="an extra round: py-spy records the server during N dragging")
    ap.add_argument("--profile-out", type=Path, default=None,
                    help="where py-spy's raw (collapsed) stacks go (default: a temp dir)")
    ap.add_argument("--py-spy-arg", action="append", default=[],
                    help="passed to `py-spy record` (e.g. --py-spy-arg=--gil: only the "
                    "samples holding the interpreter lock)")
    ap.add_argument("--server-cmd", default="",
                    help="what serves (default: this python -m app.main); --port P follows")
    ap.add_argument("--server-arg", action="append", default=[],
                    help="passed to `python -m app.main` (e.g. --server-arg=--workers=2)")
    args = ap.parse_args()
    drags = [int(x) for x in args.drag.split(",") if x.strip()]
    if any(not 0 <= n <= args.tabs for n in drags):
        raise SystemExit("--drag: each count must be between 0 and --tabs")
    log_dir = Path(tempfile.mkdtemp(prefix="bench-classroom-"))
    cmd = [*(shlex.split(args.server_cmd) or [sys.executable, "-m", "app.main"]),
           *args.server_arg]
    report: dict[str, Any] = {
        "machine": {"cpus": os.cpu_count(), "loadavg_before": loadavg()},
        "tabs": args.tabs, "rate": args.rate, "duration_s": args.duration,
        "client_procs": args.client_procs, "server_cmd": cmd,
        "baseline": [], "rounds": [], "profile": None,
    }
    for r in range(args.rounds):
        print(f"-- round {r + 1} of {args.rounds}", flush=True)
        if not args.no_baseline:
            report["baseline"] += run_round(1, [1], args.duration, args.rate, 1, log_dir,
                                            cmd)
        report["rounds"].append(run_round(args.tabs, drags, args.duration, args.rate,
                                          args.client_procs, log_dir, cmd))
    if args.profile is not None:
        if shutil.which("py-spy", path=str(Path(sys.executable).parent)) is None:
            raise SystemExit("--profile needs py-spy beside this python (pip install py-spy)")
        out = args.profile_out or log_dir
        out.mkdir(parents=True, exist_ok=True)
        print(f"-- profile round ({args.profile} dragging; py-spy on the server)", flush=True)
        res = run_round(args.tabs, [args.profile], args.duration, args.rate,
                        args.client_procs, log_dir, cmd,
                        profile=(args.profile, out / f"server-{args.profile}-drag.txt"),
                        spy_args=tuple(args.py_spy_arg))
        report["profile"] = res[0]
    report["server_logs"] = str(log_dir)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
