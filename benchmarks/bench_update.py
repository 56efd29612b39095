"""Benchmark the sandbox's default view update (run by hand; not a test).

    python3 benchmarks/bench_update.py [--runs 30] [--obstacles 10] [--human]

One update, as the sandbox does it on every drag, with 10 obstacles:

* field: a 200 x 200 float32 grid of velocity, speed and Phi (plus the body mask);
* streamlines: 200 seeds (Halton, outside the bodies), both directions, up to 200 steps
  of one grid cell each way, stopping at bodies, the goal, the bounds and stagnation; the
  direction grid is built from the field grid; then the (M, 2, 3) segments viser draws.
  (matplotlib counts a line traced both ways as one line, of up to ``maxlength`` in all:
  a row also times lines of up to 200 steps in all, 100 each way);
* critical: every critical point in the bounds (seeded from the field grid).

``--human`` adds a human to the scene (a human scene's field: uniform flow, obstacles and
the human's term, no goal term), as the sandbox shows it while the human is dragged.

The peer is matplotlib's streamplot on the same grid velocities and the same seeds
(``start_points``), both directions, ``broken_streamlines=False`` (so its density mask does
not cut lines), a maximum step of one grid cell (``density = (n - 1) / 30``) and the same
maximum length per direction (200 cells), with body points masked so that it stops there
too. Only its integration loop is timed (the same calls ``streamplot`` makes, without the
LineCollection); the whole ``Axes.streamplot`` call on the Agg backend is shown as well.

The process's allocator is set as the sandbox sets it (``--allocator sandbox``, see
app/allocator.py: glibc keeps freed memory instead of page-faulting it back in on every
update); ``--allocator default`` measures glibc's defaults.

The machine is shared: the share of CPU time stolen by other guests during the timed
updates is printed, and the streamplot peer, timed in the same run, shows how fast the
machine was at the time.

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

from app.sandbox.allocator import keep_freed_memory
from qhcore.critical import find_critical_points
from qhcore.field import compile_field, sample_grid
from qhcore.scene import parse_scene
from qhcore.streamlines import even_seeds, flow_grid, line_segments, trace_streamlines

N_GRID = 200
N_SEEDS = 200
MAX_STEPS = 200
BOUNDS = ((-1.5, -1.5), (1.5, 1.5))
GOAL_RADIUS = 0.05


def bench_scene(n_obstacles: int, human: bool = False) -> Any:
    """A fixed, reproducible scene: n obstacles on a jittered ring, a quasi-harmonic goal
    (and with ``human`` a human near the goal, whose term replaces the goal's)."""
    rng = np.random.default_rng(7)
    ang = np.linspace(0, 2 * np.pi, n_obstacles, endpoint=False) + rng.uniform(-0.2, 0.2,
                                                                              n_obstacles)
    rad = rng.uniform(0.4, 1.1, n_obstacles)
    obstacles = [{"position": [float(r * np.cos(a)), float(r * np.sin(a) - 0.2)], "q": 0.15,
                  "circulation": float(rng.choice([-1.0, 1.0])), "radius": 0.06,
                  "shape": "square" if i % 3 == 0 else "circle"}
                 for i, (a, r) in enumerate(zip(ang, rad, strict=True))]
    data: dict[str, Any] = {
        "name": "bench", "bounds": [list(BOUNDS[0]), list(BOUNDS[1])],
        "field": {"k_t": 1.0, "uniform_speed": 0.1, "uniform_angle_deg": 90.0},
        "goal": {"position": [0.0, 1.25], "model": "quasi-harmonic", "k_g": 1.0, "k": 4.0,
                 "radius": GOAL_RADIUS},
        "obstacles": obstacles,
    }
    if human:
        data["human"] = {"position": [0.1, 1.0], "follow_distance": 0.5,
                         "safety_distance": 0.25, "attraction_gain": 1.0,
                         "attraction_k": 4.0, "repulsion": 0.05}
    return parse_scene(data)


def update(field: Any, seeds: np.ndarray, max_steps: int = MAX_STEPS) -> dict[str, float]:
    """One full update; returns the stage times in ms (and keeps nothing)."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    grid = sample_grid(field, BOUNDS, N_GRID, N_GRID)
    t1 = time.perf_counter()
    fg = flow_grid(field, BOUNDS, sample=grid, goal_radius=GOAL_RADIUS)
    lines = trace_streamlines(field, seeds, BOUNDS, grid=fg, max_steps=max_steps)
    segments, speeds = line_segments(lines)
    t2 = time.perf_counter()
    cps = find_critical_points(field, BOUNDS, sample=grid)
    t3 = time.perf_counter()
    c3 = time.process_time()
    del segments, speeds, cps
    return {"field_ms": (t1 - t0) * 1e3, "streamlines_ms": (t2 - t1) * 1e3,
            "critical_ms": (t3 - t2) * 1e3, "update_ms": (t3 - t0) * 1e3,
            "update_cpu_ms": (c3 - c0) * 1e3}


def streamplot_integration(field: Any, seeds: np.ndarray) -> Callable[[], int]:
    """matplotlib's streamplot integration on the same grid and seeds; returns a runner."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import streamplot as msp

    g = sample_grid(field, BOUNDS, N_GRID, N_GRID)
    xs, ys = g.xs.astype(np.float64), g.ys.astype(np.float64)
    u = np.ma.masked_array(g.velocity[..., 0].astype(np.float64), mask=g.inside)
    v = np.ma.masked_array(g.velocity[..., 1].astype(np.float64), mask=g.inside)
    density = (N_GRID - 1) / 30.0  # mask of N_GRID - 1 cells: max step = one grid cell
    # streamplot halves maxlength for 'both'; lengths are in axes units (1 = the width).
    maxlength = 2.0 * MAX_STEPS / (N_GRID - 1)

    def run() -> int:
        grid = msp.Grid(xs, ys)
        mask = msp.StreamMask(density)
        dmap = msp.DomainMap(grid, mask)
        integrate = msp._get_integrator(  # type: ignore[attr-defined]
            u, v, dmap, 0.0, maxlength / 2.0, "both")
        n_points = 0
        for x0, y0 in seeds:
            xg, yg = dmap.data2grid(x0 - grid.x_origin, y0 - grid.y_origin)
            xg = np.clip(xg, 0, grid.nx - 1)
            yg = np.clip(yg, 0, grid.ny - 1)
            t = integrate(xg, yg, False)
            if t is not None:
                n_points += len(t)
        return n_points

    return run


def streamplot_full(field: Any, seeds: np.ndarray) -> Callable[[], None]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = sample_grid(field, BOUNDS, N_GRID, N_GRID)
    u = np.ma.masked_array(g.velocity[..., 0].astype(np.float64), mask=g.inside)
    v = np.ma.masked_array(g.velocity[..., 1].astype(np.float64), mask=g.inside)
    _fig, ax = plt.subplots()

    def run() -> None:
        ax.clear()
        ax.streamplot(g.xs.astype(np.float64), g.ys.astype(np.float64), u, v,
                      start_points=seeds, density=(N_GRID - 1) / 30.0,
                      maxlength=2.0 * MAX_STEPS / (N_GRID - 1), minlength=0.0,
                      broken_streamlines=False, integration_direction="both")

    return run


def cpu_ticks() -> list[int]:
    """The machine's CPU time counters (Linux /proc/stat), or [] elsewhere."""
    try:
        with open("/proc/stat") as f:
            return [int(x) for x in f.readline().split()[1:9]]
    except OSError:
        return []


def steal_percent(before: list[int], after: list[int]) -> float:
    """Share of CPU time the hypervisor gave to other guests between two readings (a VM
    being starved shows up here, not in this process's CPU time)."""
    if not before or not after:
        return math.nan
    d = [b - a for a, b in zip(before, after, strict=True)]
    return 100.0 * d[7] / max(sum(d), 1)


def median_ms(fn: Callable[[], Any], runs: int) -> float:
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="timed updates (median)")
    parser.add_argument("--peer-runs", type=int, default=3, help="timed streamplot runs")
    parser.add_argument("--obstacles", type=int, default=10)
    parser.add_argument("--human", action="store_true", help="a human scene's field")
    parser.add_argument("--allocator", choices=("sandbox", "default"), default="sandbox",
                        help="'sandbox': glibc keeps freed memory, as qh-sandbox sets it "
                        "(app/allocator.py); 'default': glibc's defaults")
    args = parser.parse_args(argv)
    allocator = args.allocator
    if allocator == "sandbox" and not keep_freed_memory():
        allocator = "default (not glibc)"

    scene = bench_scene(args.obstacles, args.human)
    field = compile_field(scene)
    seeds = even_seeds(BOUNDS, N_SEEDS + 40, field=field, margin=0.01)[:N_SEEDS]

    for _ in range(3):  # warm-up
        update(field, seeds)
    stages: dict[str, list[float]] = {}
    cpu_before = cpu_ticks()
    for _ in range(args.runs):
        for k, val in update(field, seeds).items():
            stages.setdefault(k, []).append(val)
    steal = steal_percent(cpu_before, cpu_ticks())
    med = {k: statistics.median(v) for k, v in stages.items()}
    best = {k: min(v) for k, v in stages.items()}
    # A line of at most 200 steps in all, as matplotlib counts a line traced both ways.
    half_stages: dict[str, list[float]] = {}
    for _ in range(args.runs):
        for k, val in update(field, seeds, MAX_STEPS // 2).items():
            half_stages.setdefault(k, []).append(val)
    half = {k: statistics.median(v) for k, v in half_stages.items()}
    half_best = {k: min(v) for k, v in half_stages.items()}

    grid = sample_grid(field, BOUNDS, N_GRID, N_GRID)
    lines = trace_streamlines(field, seeds, BOUNDS, grid=flow_grid(
        field, BOUNDS, sample=grid, goal_radius=GOAL_RADIUS), max_steps=MAX_STEPS)
    n_cps = len(find_critical_points(field, BOUNDS, sample=grid))
    n_points = int(lines.lengths.sum())

    peer = streamplot_integration(field, seeds)
    peer()
    peer_ms = median_ms(peer, args.peer_runs)
    peer_points = peer()
    full_ms = median_ms(streamplot_full(field, seeds), args.peer_runs)
    speedup = peer_ms / med["streamlines_ms"]

    rows = [
        ("field (200x200 velocity, speed, Phi, mask)", med["field_ms"], best["field_ms"]),
        (f"streamlines ({len(seeds)} seeds x 2 directions, <= {MAX_STEPS} steps, segments)",
         med["streamlines_ms"], best["streamlines_ms"]),
        (f"critical points ({n_cps} found)", med["critical_ms"], best["critical_ms"]),
        ("whole update", med["update_ms"], best["update_ms"]),
        ("whole update, CPU time of this process", med["update_cpu_ms"],
         best["update_cpu_ms"]),
        (f"whole update, lines of <= {MAX_STEPS} steps in all ({MAX_STEPS // 2} each way)",
         half["update_ms"], half_best["update_ms"]),
        ("matplotlib streamplot, integration only (same seeds/step)", peer_ms, math.nan),
        ("matplotlib Axes.streamplot, whole call (Agg)", full_ms, math.nan),
    ]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    print(f"qh-sandbox update benchmark: {args.obstacles} obstacles"
          f"{' and a human' if args.human else ''}, {args.runs} runs "
          f"(streamplot: {args.peer_runs}); python {platform.python_version()}, "
          f"numpy {np.__version__}, {os.cpu_count()} CPUs, load average {load:.2f}, "
          f"allocator {allocator}, steal {steal:.1f} % during the timed updates")
    width = max(len(r[0]) for r in rows)
    print(f"  {'stage':<{width}}  {'median':>9}     {'best':>9}")
    for name, ms, low in rows:
        low_text = f"{low:9.2f} ms" if low == low else ""
        print(f"  {name:<{width}}  {ms:9.2f} ms  {low_text}")
    print(f"  streamline points: ours {n_points}, streamplot {peer_points}; "
          f"speed-up over streamplot {speedup:.1f}x (target >= 30x); "
          f"update target < 16 ms: {'met' if med['update_ms'] < 16 else 'NOT met'}")
    result = {
        "update_ms": round(med["update_ms"], 3),
        "field_ms": round(med["field_ms"], 3),
        "streamlines_ms": round(med["streamlines_ms"], 3),
        "critical_ms": round(med["critical_ms"], 3),
        "streamplot_ms": round(peer_ms, 3),
        "streamplot_full_ms": round(full_ms, 3),
        "update_cpu_ms": round(med["update_cpu_ms"], 3),
        "update_half_steps_each_way_ms": round(half["update_ms"], 3),
        "update_best_ms": round(best["update_ms"], 3),
        "load_average": round(load, 2),
        "allocator": allocator,
        "steal_percent": round(steal, 1),
        "speedup": round(speedup, 2),
        "obstacles": args.obstacles,
        "human": args.human,
        "seeds": len(seeds),
        "critical_points": n_cps,
        "runs": args.runs,
    }
    sys.stdout.write(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
