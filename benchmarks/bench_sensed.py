"""Benchmark of the robot's field analysis (by hand: ``python benchmarks/bench_sensed.py``;
not a test).

What the sandbox's "robot's view" computes on every update: ``SensedField.from_world(world)
.critical_points()`` (every zero, its kind, the trap flags and the goal's node), for a few
shipped scenes, against a baseline version of ``qhcore/sensed.py`` read from git
(``--baseline REV``, default ``main``) and loaded as a module of its own, in the same run.
The two are timed alternately, ``--runs`` times each (the machine is shared: the minimum
and the median of each are printed, and their ratios), and their results compared
(positions to 1e-9 x extent, kinds, trap flags, the goal's node).

The CPU share (process time over wall time) of the timed calls is printed: below 1 the
cores were shared with other processes. The process's allocator is glibc's default
(``--allocator default``, as in ``qh-sandbox analyze`` and the tests) or set as the
sandbox's worker processes set it (``--allocator sandbox``, app/sandbox/allocator.py: freed
memory kept for reuse instead of page-faulted back in).

    python benchmarks/bench_sensed.py [--runs 30] [--baseline main] [--allocator default]
                                      [--scene NAME ...] [--crowd N ...]

``--crowd N`` adds the Fig. 4 scene with N obstacles (small discs at seeded random places:
the obstacle limit's cost, 200, is the case the sandbox must survive).

The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from app.sandbox.allocator import keep_freed_memory
from qhcore import sensed, sim
from qhcore.scene import Scene, resolve_scene

ROOT = Path(__file__).resolve().parent.parent
SCENES = ("fig4_holonomic_go_round", "fig6_car_follows_human", "human_walks_back",
          "fig4_holonomic_trapped_kt0")


def load_baseline(rev: str) -> ModuleType:
    """``qhcore/sensed.py`` at git revision ``rev``, imported as ``sensed_baseline``."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:qhcore/sensed.py"],
                         capture_output=True, text=True, check=True).stdout
    path = Path(tempfile.mkdtemp()) / "sensed_baseline.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("sensed_baseline", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["sensed_baseline"] = mod
    spec.loader.exec_module(mod)
    return mod


def same(a: list[Any], b: list[Any], na: Any, nb: Any, extent: float) -> bool:
    """The same points (to 1e-9 x extent), kinds, trap flags and goal node."""
    if (na is None) != (nb is None):
        return False
    if na is not None and float(np.hypot(*(np.asarray(na) - nb))) > 1e-9 * extent:
        return False
    if len(a) != len(b):
        return False
    pa = np.array([c.position for c in a]).reshape(-1, 2)
    for c in b:
        d = np.hypot(*(pa - c.position).T)
        i = int(np.argmin(d))
        if d[i] > 1e-9 * extent or a[i].kind != c.kind or a[i].trap != c.trap:
            return False
    return True


def bench(mod: ModuleType, world: sim.World, runs: int) -> tuple[list[float], float]:
    """Wall times of ``runs`` calls, s, and their CPU share; built afresh each call (the
    sandbox builds one field per update)."""
    times = []
    cpu = wall = 0.0
    for _ in range(runs):
        c0, t0 = time.process_time(), time.perf_counter()
        mod.SensedField.from_world(world).critical_points()
        t1 = time.perf_counter()
        cpu += time.process_time() - c0
        wall += t1 - t0
        times.append(t1 - t0)
    return times, cpu / wall


def crowd_scene(n: int) -> Scene:
    """The Fig. 4 scene with ``n`` obstacles: its own, then discs of radius 0.02 at seeded
    random places inside the bounds."""
    s = resolve_scene("fig4_holonomic_go_round")
    (x0, y0), (x1, y1) = s.bounds
    proto = s.obstacles[0].model_dump()
    rng = np.random.default_rng(0)
    obs: list[Any] = list(s.obstacles)
    while len(obs) < n:
        obs.append({**proto, "radius": 0.02,
                    "position": (rng.uniform(x0 + 0.2, x1 - 0.2), rng.uniform(y0 + 0.2, y1 - 0.2))})
    return s.with_updates(name=f"crowd {n}", obstacles=obs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--baseline", default="main")
    ap.add_argument("--scene", action="append", default=None)
    ap.add_argument("--crowd", action="append", type=int, default=[],
                    help="add the Fig. 4 scene with this many obstacles")
    ap.add_argument("--allocator", choices=("default", "sandbox"), default="default")
    args = ap.parse_args()
    allocator = args.allocator
    if allocator == "sandbox" and not keep_freed_memory():
        allocator = "default (not glibc)"
    base = load_baseline(args.baseline)
    figures: dict[str, Any] = {
        "python": platform.python_version(), "numpy": np.__version__,
        "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
        "baseline": args.baseline, "runs": args.runs, "allocator": allocator, "scenes": {},
    }
    print(f"baseline {args.baseline}, allocator {allocator}, {args.runs} runs each")
    print(f"{'scene':32s} {'points':>6s} {'baseline ms':>17s} {'new ms':>15s} "
          f"{'ratio':>11s} {'cpu':>9s} same")
    print(f"{'':32s} {'':6s} {'min':>8s} {'median':>8s} {'min':>7s} {'median':>7s} "
          f"{'min':>5s} {'med':>5s}")
    scenes = [(name, resolve_scene(name)) for name in (args.scene or ([] if args.crowd
                                                                       else SCENES))]
    scenes += [(f"crowd {n}", crowd_scene(n)) for n in args.crowd]
    for name, scene in scenes:
        world = sim.build_world(scene)
        new = sensed.SensedField.from_world(world)
        old = base.SensedField.from_world(world)
        ok = same(new.critical_points(), old.critical_points(), new.goal_node(),
                  old.goal_node(), new.extent)
        t_old: list[float] = []
        t_new: list[float] = []
        shares = []
        for _ in range(args.runs):  # alternate, so both see the same machine
            a, sa = bench(base, world, 1)
            b, sb = bench(sensed, world, 1)
            t_old += a
            t_new += b
            shares += [sa, sb]
        row = {
            "points": len(new.critical_points()),
            "baseline_ms_min": 1e3 * min(t_old),
            "baseline_ms_median": 1e3 * statistics.median(t_old),
            "new_ms_min": 1e3 * min(t_new), "new_ms_median": 1e3 * statistics.median(t_new),
            "cpu_share": min(shares), "same": ok,
        }
        row["ratio_min"] = row["baseline_ms_min"] / row["new_ms_min"]
        row["ratio_median"] = row["baseline_ms_median"] / row["new_ms_median"]
        figures["scenes"][name] = {k: round(v, 3) if isinstance(v, float) else v
                                   for k, v in row.items()}
        print(f"{name:32s} {row['points']:6d} {row['baseline_ms_min']:8.1f} "
              f"{row['baseline_ms_median']:8.1f} {row['new_ms_min']:7.1f} "
              f"{row['new_ms_median']:7.1f} {row['ratio_min']:5.1f} {row['ratio_median']:5.1f} "
              f"{row['cpu_share']:9.2f} {ok}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
