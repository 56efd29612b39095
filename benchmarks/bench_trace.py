"""Benchmark the critical-point continuation over k_t (run by hand; not a test).

    python3 benchmarks/bench_trace.py [--rounds 5] [--frames 30] [--obstacles 10]

(run it as a script from the repository root: it imports ``bench_scene`` from
benchmarks/bench_update.py next to it.)

1. The whole trace, ``trace_critical_points(scene, "field.k_t", (0, 2), 200)`` on the
   benchmark scene (``bench_scene(10)``: 10 obstacles on a jittered ring), against its
   peer: a separate full ``find_critical_points(compile_field(scene, k_t=t), bounds)`` at
   each of the trace's 201 grid values (``np.linspace(0, 2, 201)``). The same trace with
   ``search_every=4`` and ``search_every=10`` (fewer full searches) is timed too. Rounds
   interleave (searches, trace, trace/4, trace/10, searches, ...); printed: the median of
   each (s), the ratio trace / searches (of the medians, and the median of the per-round
   ratios), the branches, events and full searches of each trace.

2. The sandbox's trace redraw while dragging: ``app.sandbox.compute.compute_frame`` at the
   drag resolution (``DRAG_VERTICES`` surface vertices, streamline density 8, Phi
   surface) while obstacle 0 moves a little each frame (a small circle), so every frame
   computes its trace (it passes through the frame's critical points). Each frame is
   computed with ``trace=None`` and with ``trace=TRACE_DRAG`` (interleaved, the order
   alternating), the same request otherwise;
   printed: median and p95 (ms) of the frame without the trace, the frame with it, and the
   trace's own time (``frame.trace_ms``), for the sandbox's default scene
   (fig4_holonomic_go_round) and the benchmark scene. After the drag, one frame at the
   idle resolution with ``TRACE_IDLE``, and then frames with only k_t changed, each sent
   the last frame's trace as the loop does (``trace_reuse``): it holds (``trace_ms == 0``).

3. The share of CPU time stolen by other guests (the machine is shared), per part and
   over the whole run.

Prints a table; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from bench_update import bench_scene, cpu_ticks, steal_percent

from app.sandbox.allocator import keep_freed_memory
from app.sandbox.compute import FieldFrame, FieldRequest, compute_frame
from app.sandbox.loop import DRAG_VERTICES
from app.sandbox.state import ViewParams
from app.sandbox.trace import K_T_RANGE, TRACE_DRAG, TRACE_IDLE, TraceSpec
from qhcore.continuation import Trace, trace_critical_points
from qhcore.critical import find_critical_points
from qhcore.field import compile_field
from qhcore.scene import Scene, resolve_scene

K_T_LO, K_T_HI, STEPS = 0.0, 2.0, 200
SEARCH_EVERY = (1, 4, 10)
DEFAULT_SCENE = "fig4_holonomic_go_round"
DENSITY = ViewParams().streamline_density
IDLE_VERTICES = ViewParams().n_vertices
DRAG_RADIUS = 0.03
"""Obstacle 0 moves on a circle of this radius (x the scene's extent) during the drag."""


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def p95(xs: list[float]) -> float:
    return float(np.percentile(xs, 95))


# --------------------------------------------------------------------------- part 1


def bench_whole_trace(scene: Scene, rounds: int) -> dict[str, Any]:
    """Interleaved rounds of the 201 searches and the traces; times in s."""
    values = np.linspace(K_T_LO, K_T_HI, STEPS + 1)

    def searches() -> int:
        return sum(len(find_critical_points(compile_field(scene, k_t=float(t)), scene.bounds))
                   for t in values)

    def tracer(every: int) -> Callable[[], Trace]:
        return lambda: trace_critical_points(scene, "field.k_t", (K_T_LO, K_T_HI), STEPS,
                                             search_every=every)

    runners: dict[str, Callable[[], Any]] = {"searches": searches}
    for every in SEARCH_EVERY:
        runners[f"trace/{every}"] = tracer(every)
    for fn in runners.values():  # warm-up
        fn()
    times: dict[str, list[float]] = {k: [] for k in runners}
    last: dict[str, Any] = {}
    before = cpu_ticks()
    for _ in range(rounds):
        for name, fn in runners.items():
            dt, last[name] = timed(fn)
            times[name].append(dt)
    steal = steal_percent(before, cpu_ticks())
    med = {k: statistics.median(v) for k, v in times.items()}
    out: dict[str, Any] = {"steal_percent": steal, "searches_s": med["searches"],
                           "points_found_by_searches": last["searches"], "traces": {}}
    for every in SEARCH_EVERY:
        name = f"trace/{every}"
        tr: Trace = last[name]
        per_round = [a / b for a, b in zip(times[name], times["searches"], strict=True)]
        out["traces"][every] = {
            "trace_s": med[name], "ratio": med[name] / med["searches"],
            "ratio_per_round": statistics.median(per_round),
            "branches": len(tr.branches), "events": len(tr.events),
            "searches": tr.searches}
    return out


# --------------------------------------------------------------------------- part 2


def drag_scenes(scene: Scene, frames: int) -> list[Scene]:
    """The scene with obstacle 0 on a small circle around where it is (one per frame)."""
    x0, y0 = scene.obstacles[0].position
    r = DRAG_RADIUS * scene.extent
    out = []
    for i in range(frames):
        a = 2 * math.pi * (i + 1) / frames
        out.append(scene.replace_obstacle(0, position=(x0 + r * math.cos(a),
                                                       y0 + r * math.sin(a))))
    return out


def request(scene: Scene, trace: TraceSpec | None, n_vertices: int = DRAG_VERTICES,
            reuse: Trace | None = None) -> FieldRequest:
    return FieldRequest(scene, n_vertices, "phi", 1.0, DENSITY, trace=trace,
                        trace_reuse=reuse)


def with_k_t(scene: Scene, k_t: float) -> Scene:
    return scene.with_updates(field=scene.field.model_copy(update={"k_t": k_t}))


def bench_drag(scene: Scene, frames: int) -> dict[str, Any]:
    """Frames of a drag with and without the drag trace; times in ms."""
    x0, y0 = scene.obstacles[0].position
    warm = [scene, scene.replace_obstacle(0, position=(x0, y0 + 0.5 * DRAG_RADIUS
                                                       * scene.extent))]
    for s in warm:  # warm-up (positions the drag does not visit)
        compute_frame(request(s, None))
        compute_frame(request(s, TRACE_DRAG))
    plain: list[float] = []
    traced: list[float] = []
    trace_ms: list[float] = []
    branches: list[int] = []
    events: list[int] = []
    before = cpu_ticks()
    for i, s in enumerate(drag_scenes(scene, frames)):
        def with_trace(s: Scene = s) -> FieldFrame:
            return compute_frame(request(s, TRACE_DRAG))

        def without(s: Scene = s) -> FieldFrame:
            return compute_frame(request(s, None))

        order = (without, with_trace) if i % 2 == 0 else (with_trace, without)
        for fn in order:
            dt, frame = timed(fn)
            if fn is without:
                plain.append(1e3 * dt)
            else:
                traced.append(1e3 * dt)
                trace_ms.append(frame.trace_ms)
                assert frame.trace is not None
                branches.append(len(frame.trace.branches))
                events.append(len(frame.trace.events))
    steal = steal_percent(before, cpu_ticks())
    misses = sum(ms > 0 for ms in trace_ms)
    end = drag_scenes(scene, frames)[-1]
    # The drag ends: the idle trace of where the obstacle is now (idle resolution).
    idle_dt, idle = timed(lambda: compute_frame(request(end, TRACE_IDLE, IDLE_VERTICES)))
    assert idle.trace is not None
    # Only k_t moves: the loop sends the last frame's trace along, and it holds.
    kt_ms = []
    last = idle.trace
    for k_t in (scene.field.k_t + 0.25, scene.field.k_t - 0.5, K_T_RANGE[1]):
        frame = compute_frame(request(with_k_t(end, k_t), TRACE_IDLE, IDLE_VERTICES, last))
        kt_ms.append(frame.trace_ms)
        assert frame.trace is not None
        last = frame.trace
    return {
        "steal_percent": steal, "frames": frames, "trace_computed": misses,
        "frame_ms": (statistics.median(plain), p95(plain)),
        "frame_trace_ms": (statistics.median(traced), p95(traced)),
        "trace_ms": (statistics.median(trace_ms), p95(trace_ms)),
        "branches": (min(branches), max(branches)), "events": (min(events), max(events)),
        "idle_frame_ms": 1e3 * idle_dt, "idle_trace_ms": idle.trace_ms,
        "idle_branches": len(idle.trace.branches), "idle_events": len(idle.trace.events),
        "idle_searches": idle.trace.searches,
        "k_t_only_trace_ms": kt_ms,
    }


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5,
                        help="interleaved rounds of the whole-trace part (median)")
    parser.add_argument("--frames", type=int, default=30, help="frames of each drag")
    parser.add_argument("--obstacles", type=int, default=10,
                        help="obstacles of the benchmark scene")
    args = parser.parse_args(argv)
    allocator = "sandbox" if keep_freed_memory() else "default (not glibc)"

    bench = bench_scene(args.obstacles)
    run_before = cpu_ticks()
    t_run = time.perf_counter()
    whole = bench_whole_trace(bench, args.rounds)
    drags = {DEFAULT_SCENE: bench_drag(resolve_scene(DEFAULT_SCENE), args.frames),
             f"bench_scene({args.obstacles})": bench_drag(bench, args.frames)}
    run_s = time.perf_counter() - t_run
    steal = steal_percent(run_before, cpu_ticks())

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    print(f"qh-sandbox trace benchmark: python {platform.python_version()}, numpy "
          f"{np.__version__}, {os.cpu_count()} CPUs, load average {load:.2f}, allocator "
          f"{allocator}; run {run_s:.1f} s, steal {steal:.1f} % over the run")

    print(f"1. whole trace of bench_scene({args.obstacles}), k_t in [{K_T_LO:g}, {K_T_HI:g}], "
          f"{STEPS} steps; {args.rounds} interleaved rounds (steal "
          f"{whole['steal_percent']:.1f} %)")
    print(f"  {STEPS + 1} separate find_critical_points   median "
          f"{whole['searches_s']:7.3f} s  ({whole['points_found_by_searches']} points in all)")
    for every, r in whole["traces"].items():
        print(f"  trace, search_every={every:<2}             median {r['trace_s']:7.3f} s  "
              f"trace / searches {r['ratio']:.2f} (per round {r['ratio_per_round']:.2f}); "
              f"{r['branches']} branches, {r['events']} events, {r['searches']} searches")

    print(f"2. drag (obstacle 0 on a circle of {DRAG_RADIUS:g} x extent), compute_frame at "
          f"{DRAG_VERTICES} vertices, density {DENSITY}, trace {TRACE_DRAG} over k_t in "
          f"{K_T_RANGE}; {args.frames} frames each way")
    for name, d in drags.items():
        print(f"  {name} (steal {d['steal_percent']:.1f} %; trace computed "
              f"{d['trace_computed']} of {d['frames']} frames; branches "
              f"{d['branches'][0]}-{d['branches'][1]}, events {d['events'][0]}-"
              f"{d['events'][1]})")
        for label, key in (("frame, no trace", "frame_ms"),
                           ("frame, drag trace", "frame_trace_ms"),
                           ("trace_ms (the trace itself)", "trace_ms")):
            med, hi = d[key]
            print(f"    {label:<28} median {med:8.1f} ms   p95 {hi:8.1f} ms")
        print(f"    idle trace {TRACE_IDLE} after the drag: trace {d['idle_trace_ms']:.1f} ms "
              f"(frame at {IDLE_VERTICES} vertices {d['idle_frame_ms']:.1f} ms); "
              f"{d['idle_branches']} branches, {d['idle_events']} events, "
              f"{d['idle_searches']} searches")
        kt = d["k_t_only_trace_ms"]
        print(f"    only k_t moved ({len(kt)} frames, the last trace sent along): trace_ms "
              f"{kt} -> {'reused' if all(x == 0 for x in kt) else 'recomputed'}")

    result = {
        "steal_percent": round(steal, 1), "run_s": round(run_s, 1),
        "load_average": round(load, 2), "allocator": allocator, "rounds": args.rounds,
        "frames": args.frames, "obstacles": args.obstacles,
        "whole": {"searches_s": round(whole["searches_s"], 4),
                  "steal_percent": round(whole["steal_percent"], 1),
                  **{f"search_every_{k}": {kk: round(vv, 4) if isinstance(vv, float) else vv
                                           for kk, vv in v.items()}
                     for k, v in whole["traces"].items()}},
        "drag": {name: {k: ([round(x, 2) for x in v] if isinstance(v, tuple | list)
                            else round(v, 2) if isinstance(v, float) else v)
                        for k, v in d.items()} for name, d in drags.items()},
    }
    sys.stdout.write(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
