"""Benchmark of ``qh-sandbox sweep`` (by hand: ``python benchmarks/bench_sweep.py``; not a test).

Needs the ``study`` extra. One workload, three ways in the same run:

1. serial: the study's tasks in this process (``app.cli.sweep.run_serial``, the reference);
2. a LocalCluster of one worker process, then of two (``run_dask``; cluster start-up timed
   apart); robot-steps per second of each and their ratios to serial;
3. per-task overhead: 200 no-op tasks submitted at once and 50 one after the other (a
   round trip each) on the one-worker cluster, and
   ``(wall x workers - sum of task times) / tasks`` of the study runs; and the spread of the
   tasks' own times (the plan aims at >= 0.2 s of work each).

``*_cpu_share`` is CPU time over wall time inside the tasks: below 1 the cores were shared
with other processes (then the ratios say more about the machine than about Dask).

The workload is the first ``--scenes`` scenes of ``static_scenes/studies/two_obstacles_random.toml``
with the 0.9 m sensor range only (11 k_t values x 20 starts per scene). Every mode must give
the same rows; the benchmark checks it. The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from typing import Any

import numpy as np

from app.cli.sweep import local_cluster, run_dask, run_serial
from qhcore import study as st

STUDY = "two_obstacles_random"


def workload(scenes: int) -> st.Plan:
    s, _ = st.resolve_study(STUDY)
    assert s.family is not None
    s = s.model_copy(update={
        "family": s.family.model_copy(update={"scenes": scenes}),
        "parameters": {**s.parameters, "robot.sensor_range": [0.9]},
    })
    return st.plan_study(s, STUDY, None)


def rows(results: list[st.TaskResult]) -> list[tuple[Any, ...]]:
    out = []
    for r in results:
        c = r.columns
        out += list(zip(c["scene"].tolist(), c["point"].tolist(), c["start"].tolist(),
                        c["outcome"], c["time"].tolist(), strict=True))
    return sorted(out)


def timed_serial(plan: st.Plan) -> tuple[float, list[st.TaskResult]]:
    t0 = time.perf_counter()
    results = list(run_serial(plan.tasks))
    return time.perf_counter() - t0, results


def timed_cluster(plan: st.Plan, workers: int) -> dict[str, Any]:
    from dask.distributed import Client

    t0 = time.perf_counter()
    cluster = local_cluster(workers)
    client = Client(cluster)
    startup = time.perf_counter() - t0
    try:
        client.submit(abs, -1, pure=False).result()  # warm the connection
        out: dict[str, Any] = {"startup_s": round(startup, 2)}
        if workers == 1:
            n = 200
            t1 = time.perf_counter()
            for f in client.map(abs, range(-n, 0), pure=False):
                f.result()
            out["noop_task_ms"] = round(1e3 * (time.perf_counter() - t1) / n, 3)
            t1 = time.perf_counter()
            for i in range(50):
                client.submit(abs, -i, pure=False).result()
            out["noop_round_trip_ms"] = round(1e3 * (time.perf_counter() - t1) / 50, 3)
        t1 = time.perf_counter()
        results = list(run_dask(list(plan.tasks), client, plan.hash))
        out["wall_s"] = time.perf_counter() - t1
        out["results"] = results
        return out
    finally:
        client.close()
        cluster.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=12, help="family scenes (default 12)")
    args = ap.parse_args()
    plan = workload(args.scenes)
    figures: dict[str, Any] = {
        "python": platform.python_version(), "numpy": np.__version__,
        "cpus": os.cpu_count(), "load_avg_1min_start": round(os.getloadavg()[0], 2),
        "scenes": args.scenes, "runs": plan.n_runs, "tasks": len(plan.tasks),
    }
    print(f"workload: {plan.n_runs} runs in {len(plan.tasks)} tasks "
          f"({args.scenes} scenes x {len(plan.points)} points x 20 starts)")
    wall, serial = timed_serial(plan)
    steps = sum(r.robot_steps for r in serial)
    task_s = np.array([r.seconds for r in serial])
    reference = rows(serial)
    figures["robot_steps"] = steps
    figures["serial_s"] = round(wall, 2)
    figures["serial_robot_steps_per_s"] = round(steps / wall)
    figures["task_s_min_median_max"] = [round(float(v), 3) for v in
                                        (task_s.min(), np.median(task_s), task_s.max())]
    figures["serial_cpu_share"] = round(sum(r.cpu_seconds for r in serial) / task_s.sum(), 3)
    print(f"serial: {wall:.2f} s, {steps / wall:.3g} robot-steps/s; task times "
          f"min/median/max {figures['task_s_min_median_max']} s")
    for workers in (1, 2):
        res = timed_cluster(plan, workers)
        results = res.pop("results")
        assert rows(results) == reference, "a Dask run gave other rows than the serial one"
        busy = sum(r.seconds for r in results)
        key = f"workers_{workers}"
        # CPU time / wall time inside the tasks: 1.0 unless other processes took the cores.
        figures[f"{key}_cpu_share"] = round(sum(r.cpu_seconds for r in results) / busy, 3)
        figures[f"{key}_startup_s"] = res["startup_s"]
        figures[f"{key}_s"] = round(res["wall_s"], 2)
        figures[f"{key}_robot_steps_per_s"] = round(steps / res["wall_s"])
        figures[f"{key}_vs_serial"] = round(wall / res["wall_s"], 3)
        figures[f"{key}_overhead_per_task_ms"] = round(
            1e3 * (res["wall_s"] * workers - busy) / len(plan.tasks), 2)
        if "noop_task_ms" in res:
            figures["noop_task_pipelined_ms"] = res["noop_task_ms"]
            figures["noop_task_round_trip_ms"] = res["noop_round_trip_ms"]
        print(f"{workers} worker(s): {res['wall_s']:.2f} s (+{res['startup_s']:.1f} s start-up), "
              f"{steps / res['wall_s']:.3g} robot-steps/s, x{wall / res['wall_s']:.2f} serial, "
              f"overhead {figures[f'{key}_overhead_per_task_ms']} ms/task")
    figures["load_avg_1min_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
