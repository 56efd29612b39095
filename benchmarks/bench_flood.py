"""One tab floods, another drags: the dragging tab's latency against its quiet value (run by
hand, not a test).

The server runs in its own process (``python -m app.main --port P``: per-tab sandboxes, its
compute workers), as in ``bench_classroom.py``, whose dragging tab this reuses: a real
websocket client in its own process that selects obstacle 1 and drags it at ``--rate``
updates per second, every update with its own x, latency = arrival of the frame that shows
that x (new surface and the obstacle moved) - the update's send time (superseded updates
are not latencies). A second client process is the flooding tab, a fresh connection for
each phase (so that nothing it left queued spills into the next phase), reading every
frame the server sends it, as a page does. Phases, in one run against one server:

* ``quiet``: the dragging tab alone (the flooding tab connected, idle);
* ``messages``: the flooding tab sends k_t slider updates (every one a scene edit that
  makes the tab's last one stale) as fast as its socket takes them, ``--flood-rate`` at
  most, for the whole drag;
* ``clicks``: the flooding tab clicks *Add obstacle* ``--clicks`` times as fast as it
  can, while the other tab drags (the scene fills up to its 200 obstacles, then every click
  is refused with a message);
* ``connections``: the flooding tab opens connections from the same address until it is
  refused (the per-address limit), holding them through the drag.

Each flood phase comes right after a quiet one, and the figures are ratios of the flood's
median and p95 to the quiet phases' in the same run (target: within 2x). Also: the
messages the flooding tab sent and at what rate, the server's CPU (main process and
workers) per phase, and the machine's load (the machine may be shared).

    python benchmarks/bench_flood.py [--duration 10] [--rate 20] [--flood-rate 5000]
        [--clicks 1000] [--rounds 1] [--phases quiet,messages,quiet,clicks,...]
        [--server-arg=--shared] [--server-arg=--workers=2]

The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import os
import statistics
import sys
import tempfile
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import msgspec.msgpack
import viser
from bench_classroom import Clients, Meter, Server, loadavg, percentile
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from app.sandbox.wire import decode_frame

K_T_LABEL = "k_t (vortex)"
ADD_LABEL = "Add obstacle"


# -- the flooding tab (a client process of its own) ----------------------------------------

async def _open(ws_url: str) -> ClientConnection:
    # no keepalive: its pings would queue behind the flood (the server reads it slowly)
    ws = await connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
                       max_size=None, compression=None, open_timeout=60, ping_interval=None)
    await ws.send(msgspec.msgpack.encode({
        "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
        "position": (0.0, -3.0, 3.0), "fov": 1.3, "near": 0.01, "far": 1000.0,
        "image_height": 540, "image_width": 880, "look_at": (0.0, 0.0, 0.0),
        "up_direction": (0.0, 0.0, 1.0)}))
    return ws


async def _reader(ws: ClientConnection, gui: dict[str, str], frames: list[int]) -> None:
    """Read every frame (a tab that stops reading stalls the server's sends to it)."""
    with contextlib.suppress(Exception):
        async for frame in ws:
            assert isinstance(frame, bytes)
            frames[0] += 1
            for m in decode_frame(frame):
                props = m.get("props")
                if str(m.get("type", "")).startswith("Gui") and isinstance(props, dict) \
                        and "label" in props and "uuid" in m:
                    gui[str(props["label"])] = str(m["uuid"])


async def _flood(url: str, kind: str, t_start: float, duration: float, flood_rate: float,
                 clicks: int) -> dict[str, Any]:
    ws_url = url.replace("http://", "ws://", 1)
    ws = await _open(ws_url)
    gui: dict[str, str] = {}
    frames = [0]
    reader = asyncio.create_task(_reader(ws, gui, frames))
    extra: list[ClientConnection] = []
    refused, closed = None, None
    try:
        while K_T_LABEL not in gui or ADD_LABEL not in gui:
            await asyncio.sleep(0.05)
        await asyncio.sleep(max(0.0, t_start - time.monotonic()))
        t0 = time.monotonic()
        t_end = t0 + duration
        count = [0]
        try:
            refused = await _send_flood(ws, ws_url, kind, gui, t0, t_end, flood_rate, clicks,
                                        extra, count)
        except ConnectionClosed as err:  # the server may close a tab that floods it
            closed = str(err)
        sent = count[0]
        t_sent = time.monotonic() - t0
        await asyncio.sleep(max(0.0, t_end - time.monotonic()))
        return {"kind": kind, "sent": sent, "send_s": round(t_sent, 3),
                "send_rate": round(sent / max(t_sent, 1e-9), 1), "frames_read": frames[0],
                "extra_connections": len(extra), "refused": refused, "closed": closed}
    finally:
        for c in [ws, *extra]:
            with contextlib.suppress(Exception):
                await c.close()
        reader.cancel()


async def _send_flood(ws: ClientConnection, ws_url: str, kind: str, gui: dict[str, str],
                      t0: float, t_end: float, flood_rate: float, clicks: int,
                      extra: list[ClientConnection], sent: list[int]) -> str | None:
    """Send one phase's flood; ``sent[0]`` counts the messages. The refusal, if any."""
    if kind == "messages":
        k_t = gui[K_T_LABEL]
        while time.monotonic() < t_end:
            # k_t in [0.5, 1.5], never twice the same: each one is an edit
            value = 0.5 + (sent[0] % 1000) / 1000.0
            await ws.send(msgspec.msgpack.encode({
                "type": "GuiUpdateMessage", "uuid": k_t, "updates": {"value": value}}))
            sent[0] += 1
            ahead = t0 + sent[0] / flood_rate - time.monotonic()
            if ahead > 0:
                await asyncio.sleep(ahead)
    elif kind == "clicks":
        add = gui[ADD_LABEL]
        for _ in range(clicks):
            await ws.send(msgspec.msgpack.encode({
                "type": "GuiUpdateMessage", "uuid": add, "updates": {"value": True}}))
            sent[0] += 1
    elif kind == "connections":
        while time.monotonic() < t_end:
            try:
                extra.append(await _open(ws_url))
            except InvalidStatus as err:
                return f"{err.response.status_code} after {len(extra) + 1} open"
    return None


def flood_main(conn: Connection, url: str) -> None:
    """The flooding tab's process: one phase per command from ``conn``."""
    with contextlib.suppress(EOFError, KeyboardInterrupt):
        while True:
            cmd = conn.recv()
            if cmd[0] == "close":
                return
            conn.send(asyncio.run(_flood(url, *cmd[1:])))


# -- the run --------------------------------------------------------------------------------

def _figures(tabs: list[dict[str, Any]]) -> dict[str, Any]:
    lat = [x for t in tabs for x in t["latencies_ms"]]
    return {
        "latency_median_ms": round(statistics.median(lat), 1) if lat else None,
        "latency_p95_ms": round(percentile(lat, 95), 1) if lat else None,
        "latency_max_ms": round(max(lat), 1) if lat else None,
        "shown": sum(t["shown"] for t in tabs),
        "sent": sum(t["sent"] for t in tabs),
        "surfaces_per_s": round(sum(t["surfaces_per_s"] for t in tabs), 2),
        "_latencies": lat,
    }


def run_phase(server: Server, dragger: Clients, flood: Connection | None, kind: str,
              duration: float, rate: float, flood_rate: float, clicks: int
              ) -> dict[str, Any]:
    dragger.quiet(1.0, 60.0)
    t_start = time.monotonic() + 1.5
    if flood is not None:
        flood.send(("flood", kind, t_start, duration, flood_rate, clicks))
    for c in dragger.conns:
        c.send(("drag", [0], t_start, duration, rate, 30.0))
    while time.monotonic() < t_start:
        time.sleep(0.005)
    spids = server.pids
    meter = Meter({"server_main": [server.proc.pid], "server_workers": spids[1:]})
    while time.monotonic() < t_start + duration:
        meter.sample_memory(server.pids)
        time.sleep(0.25)
    machine = meter.stop()
    results = [c.recv()[1] for c in dragger.conns]
    flooded = flood.recv() if flood is not None else None
    out = {"phase": kind, **_figures([t for r in results for t in r["tabs"].values()]),
           "flood": flooded,
           "server_main_cores": machine["cores"]["server_main"],
           "server_worker_cores": machine["cores"]["server_workers"],
           "other_cores": machine["other_cores"], "steal_pct": machine["steal_pct"],
           "server_rss_mb": machine["rss_mb"], "server_processes": len(server.pids)}
    return out


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else round(a / b, 2)


def summarise(phases: list[dict[str, Any]]) -> dict[str, Any]:
    quiet = [x for p in phases if p["phase"] == "quiet" for x in p["_latencies"]]
    q_med = statistics.median(quiet) if quiet else None
    q_p95 = percentile(quiet, 95) if quiet else None
    out: dict[str, Any] = {"quiet_median_ms": None if q_med is None else round(q_med, 1),
                           "quiet_p95_ms": None if q_p95 is None else round(q_p95, 1)}
    for p in phases:
        if p["phase"] != "quiet":
            out[p["phase"]] = {"median_x": _ratio(p["latency_median_ms"], q_med),
                               "p95_x": _ratio(p["latency_p95_ms"], q_p95)}
    return out


def _print(p: dict[str, Any]) -> None:
    f = p.get("flood") or {}
    sent = f"{f.get('sent', 0)} sent at {f.get('send_rate', 0)}/s" if f.get("sent") else ""
    if f.get("extra_connections") or f.get("refused"):
        sent = f"{f['extra_connections']} more held, refused: {f['refused']}"
    if f.get("closed"):
        sent += f"; closed by the server: {f['closed'][:60]}"
    print(f"{p['phase']:>12s}  median {p['latency_median_ms']} ms  p95 {p['latency_p95_ms']} ms"
          f"  max {p['latency_max_ms']} ms  {p['surfaces_per_s']} surf/s  main "
          f"{p['server_main_cores']} + workers {p['server_worker_cores']} cores  "
          f"other {p['other_cores']}  {sent}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="s each phase's drag lasts")
    ap.add_argument("--rate", type=float, default=20.0, help="drag updates per s")
    ap.add_argument("--flood-rate", type=float, default=5000.0,
                    help="messages per s the flooding tab tries to send")
    ap.add_argument("--clicks", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=1, help="a fresh server per round")
    ap.add_argument("--phases", default="quiet,messages,quiet,clicks,quiet,connections")
    ap.add_argument("--server-arg", action="append", default=[],
                    help="passed to `python -m app.main` (e.g. --server-arg=--shared)")
    args = ap.parse_args()
    phases = [p.strip() for p in args.phases.split(",") if p.strip()]
    bad = set(phases) - {"quiet", "messages", "clicks", "connections"}
    if bad:
        raise SystemExit(f"--phases: unknown {sorted(bad)}")
    log_dir = Path(tempfile.mkdtemp(prefix="bench-flood-"))
    cmd = [sys.executable, "-m", "app.main", *args.server_arg]
    report: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "loadavg_before": loadavg()},
                              "server_cmd": cmd, "duration_s": args.duration,
                              "rate": args.rate, "rounds": []}
    ctx = multiprocessing.get_context("spawn")
    for r in range(args.rounds):
        print(f"-- round {r + 1} of {args.rounds}", flush=True)
        server = Server(log_dir, cmd)
        dragger = flood_proc = None
        mine, theirs = ctx.Pipe()
        try:
            dragger = Clients(server.url, 1, 1)
            flood_proc = ctx.Process(target=flood_main, args=(theirs, server.url), daemon=True)
            flood_proc.start()
            theirs.close()
            done = []
            for kind in phases:
                res = run_phase(server, dragger, None if kind == "quiet" else mine, kind,
                                args.duration, args.rate, args.flood_rate, args.clicks)
                _print(res)
                done.append(res)
            summary = summarise(done)
            print(json.dumps(summary), flush=True)
            for p in done:
                p.pop("_latencies")
            report["rounds"].append({"phases": done, "summary": summary})
        finally:
            with contextlib.suppress(OSError):
                mine.send(("close",))
            if flood_proc is not None:
                flood_proc.join(10)
            if dragger is not None:
                dragger.close()
            server.stop()
    report["server_logs"] = str(log_dir)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
