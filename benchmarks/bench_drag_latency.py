"""Drag-to-update latency of the sandbox, measured on the wire (run by hand, not a test).

A Python websocket client speaks viser's protocol to a real in-process sandbox server on
127.0.0.1 (per-tab mode, the default scene and view): it sends the camera message a browser
sends, then a drag start and a series of ``TransformControlsUpdateMessage`` for obstacle 1
(what the page sends while the user drags a gizmo), and times each from the moment the
drag message is sent to the moment the websocket frame carrying the new surface GLB has
been received. That bounds "drag message reaching the server -> updated field messages
leaving it" from above (loopback transfer included). Bytes per update are all frames
received between one drag message and the next.

    python benchmarks/bench_drag_latency.py [--updates 60] [--interval 0.05]

Targets: median < 33 ms, < 1 MB per update. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import msgspec.msgpack
import viser
import zstandard
from websockets.sync.client import connect

from app.sandbox.allocator import keep_freed_memory
from app.sandbox.selection import Target
from app.sandbox.server import SandboxServer

OBSTACLE = "/drag/obstacle_1"
SURFACE = "/field/surface"


def _decode(frame: bytes) -> list[dict[str, Any]]:
    """Messages of one server frame: [len][zlen][zstd msgpack][binary buffers]."""
    n = int.from_bytes(frame[0:8], "little")
    z = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + z], max_output_size=n)
    doc = msgspec.msgpack.decode(inner)
    return list(doc["messages"])


def _has_surface(msgs: list[dict[str, Any]]) -> bool:
    return any(m.get("type") == "GlbMessage" and m.get("name") == SURFACE for m in msgs)


def _send(ws: Any, msg_type: str, **fields: Any) -> None:
    ws.send(msgspec.msgpack.encode({"type": msg_type, **fields}))


def run(updates: int, interval: float, drag_start: bool = True) -> dict[str, Any]:
    srv = SandboxServer(port=0)
    try:
        ws = connect(f"ws://127.0.0.1:{srv.port}", subprotocols=[f"viser-v{viser.__version__}"],
                     max_size=None, compression=None)
        scene = srv.scene
        (x0, y0), (x1, y1) = scene.bounds
        cx, cy, ext = 0.5 * (x0 + x1), 0.5 * (y0 + y1), scene.extent
        _send(ws, "ViewerCameraMessage", wxyz=(1.0, 0.0, 0.0, 0.0),
              position=(cx, cy - 0.8 * ext, 0.7 * ext), fov=1.3, near=0.01, far=1000.0,
              image_height=540, image_width=880, look_at=(cx, cy, 0.05 * ext),
              up_direction=(0.0, 0.0, 1.0))
        owner = None
        surface_seen = False
        selected = False
        t0 = time.monotonic()
        while (owner is None or not surface_seen) and time.monotonic() - t0 < 60:
            msgs = _decode(ws.recv(timeout=60))
            surface_seen |= _has_surface(msgs)
            for m in msgs:
                if m.get("type") == "TransformControlsMessage" and m.get("name") == OBSTACLE:
                    owner = m.get("owner", "")
            if not selected and surface_seen and srv.sandboxes:
                # only the selected object has a gizmo: select obstacle 1
                next(iter(srv.sandboxes.values())).state.select_target(Target.obstacle(1))
                selected = True
        if owner is None:
            raise SystemExit("no gizmo for obstacle 1 arrived")
        sb = next(iter(srv.sandboxes.values()))
        time.sleep(0.5)
        while True:  # drain the initial burst
            try:
                ws.recv(timeout=0.3)
            except TimeoutError:
                break
        if drag_start:  # the sandbox lowers the surface resolution while a drag lasts
            _send(ws, "TransformControlsDragStartMessage", name=OBSTACLE, owner=owner)
        latencies, sizes, compute, draw = [], [], [], []
        base = scene.obstacles[1].position
        for i in range(updates):
            x = base[0] + 0.05 + 0.2 * (i % 10) / 10  # a sweep to the right and back
            z = float(sb.loop.layers.gizmos.handles[Target.obstacle(1)].position[2])
            t_send = time.perf_counter()
            _send(ws, "TransformControlsUpdateMessage", name=OBSTACLE,
                  wxyz=(1.0, 0.0, 0.0, 0.0), position=(x, base[1], z), owner=owner)
            got, nbytes = False, 0
            while not got:
                frame = ws.recv(timeout=30)
                assert isinstance(frame, bytes)
                nbytes += len(frame)
                got = _has_surface(_decode(frame))
            latencies.append(1e3 * (time.perf_counter() - t_send))
            compute.append(sb.loop.stats.last_compute_ms)
            draw.append(sb.loop.stats.last_draw_ms)
            # the rest of this update (gizmo echoes, GUI text) until the next drag message
            t_end = time.perf_counter() + interval
            while (left := t_end - time.perf_counter()) > 0:
                try:
                    nbytes += len(ws.recv(timeout=left))
                except TimeoutError:
                    break
            sizes.append(nbytes)
        _send(ws, "TransformControlsDragEndMessage", name=OBSTACLE, owner=owner)
        ws.close()
    finally:
        srv.stop()
    lat = sorted(latencies)
    p95 = lat[min(len(lat) - 1, round(0.95 * (len(lat) - 1)))]
    return {
        "updates": updates,
        "surface_vertices": sb.loop.result.nx * sb.loop.result.ny
        if sb.loop.result is not None else 0,
        "latency_median_ms": round(statistics.median(lat), 2),
        "latency_p95_ms": round(p95, 2),
        "compute_median_ms": round(statistics.median(compute), 2),
        "draw_median_ms": round(statistics.median(draw), 2),
        "bytes_per_update_median": int(statistics.median(sizes)),
        "bytes_per_update_max": int(max(sizes)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--full-resolution", action="store_true",
                    help="no drag-start message: updates at the idle (full) surface resolution")
    ap.add_argument("--interval", type=float, default=0.05,
                    help="s between drag messages after an update (the client sends <= 20/s)")
    ap.add_argument("--allocator", choices=("sandbox", "default"), default="sandbox",
                    help="'sandbox': glibc keeps freed memory, as `qh-sandbox` sets it "
                    "(app/allocator.py); 'default': glibc's defaults")
    args = ap.parse_args()
    if args.allocator == "sandbox":
        keep_freed_memory()
    res = run(args.updates, args.interval, drag_start=not args.full_resolution)
    print(f"{'drag updates':28s} {res['updates']}")
    print(f"{'latency median / p95, ms':28s} {res['latency_median_ms']} / {res['latency_p95_ms']}"
          "   (target: median < 33)")
    print(f"{'  compute / draw median, ms':28s} {res['compute_median_ms']} / "
          f"{res['draw_median_ms']}")
    print(f"{'bytes per update, median':28s} {res['bytes_per_update_median']}"
          f"   (max {res['bytes_per_update_max']}; target < 1 MB)")
    print(json.dumps({**res, "allocator": args.allocator}))


if __name__ == "__main__":
    main()
