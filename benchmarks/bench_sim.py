"""Benchmark of qhcore.sim (run by hand: ``python benchmarks/bench_sim.py``; not a test).

1. Single-robot steps per second: the default scene (holonomic, 2 obstacles) and the Fig. 6
   scene (car + human, 9 obstacles), ``sim.step`` called in a Python loop as the sandbox does.
2. A 100 x 100 basin map of 2000 steps (dt = 0.01 s, 20 s) on the default scene at k_t = 0:
   all 10 000 robots stepped together (vectorised over robots, finished ones dropped every
   50 steps); and the same with no early drop-out (every robot for all 2000 steps).

The last line printed is one JSON object with the figures.
"""

from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from qhcore import sim
from qhcore.scene import resolve_scene


def steps_per_second(name: str, n: int, dt: float) -> float:
    world = sim.build_world(resolve_scene(name))
    state = sim.initial_state(world)
    for _ in range(50):  # warm up
        state = sim.step(world, state, dt)
    t0 = time.perf_counter()
    for _ in range(n):
        state = sim.step(world, state, dt)
    return n / (time.perf_counter() - t0)


def basin(resolution: int, n_steps: int, dt: float, k_t: float,
          chunk: int) -> tuple[float, dict[str, int]]:
    world = sim.build_world(resolve_scene("fig4_holonomic_go_round"), k_t=k_t)
    t0 = time.perf_counter()
    res = sim.basin_map(world, resolution, n_steps * dt, dt, chunk=chunk)
    return time.perf_counter() - t0, res.counts()


def main() -> None:
    figures: dict[str, object] = {
        "python": platform.python_version(), "numpy": np.__version__,
        "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
    }
    figures["steps_per_s_holonomic"] = round(steps_per_second("fig4_holonomic_go_round",
                                                              3000, 0.01))
    figures["steps_per_s_car_human"] = round(steps_per_second("fig6_car_follows_human",
                                                              3000, 0.02))
    print(f"single robot: {figures['steps_per_s_holonomic']} steps/s (holonomic), "
          f"{figures['steps_per_s_car_human']} steps/s (car + human, 9 obstacles)")
    secs, counts = basin(100, 2000, 0.01, 0.0, chunk=50)
    figures["basin_100x100_2000_steps_s"] = round(secs, 2)
    figures["basin_counts_k_t_0"] = counts
    print(f"basin 100x100, 2000 steps, k_t = 0: {secs:.2f} s  {counts}")
    secs_all, counts_all = basin(100, 2000, 0.01, 0.5, chunk=2000)
    figures["basin_100x100_2000_steps_no_dropout_s"] = round(secs_all, 2)
    figures["robot_steps_per_s_vectorised"] = round(100 * 100 * 2000 / secs_all)
    figures["basin_counts_k_t_0.5"] = counts_all
    print(f"basin 100x100, 2000 steps, k_t = 0.5, no drop-out: {secs_all:.2f} s "
          f"({figures['robot_steps_per_s_vectorised']:.3g} robot-steps/s)  {counts_all}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
