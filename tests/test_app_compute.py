"""The compute pool: frames from worker processes equal the inline ones, every tab gets its
turn, a dead worker is replaced and its tab redraws, a tab that leaves leaves nothing, a
stale request is abandoned where it is, and a killed server's workers end with it."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from app.sandbox.compute import (
    MIN_VERTICES,
    ComputePool,
    FieldRequest,
    Superseded,
    Ticket,
    compute_frame,
)
from app.sandbox.server import SandboxServer
from app.sandbox.trace import TRACE_IDLE, TraceSpec
from app.sandbox.wire import WireClient, has_surface
from qhcore.scene import Scene, resolve_scene
from tests.limit_corners import CORNERS, corner_bounds, corner_id, corner_scene
from tests.test_sensed import wall_scene


def _request(k_t: float = 0.5, n: int = 2500) -> FieldRequest:
    scene = resolve_scene("fig4_holonomic_go_round")
    scene = scene.with_updates(field={**scene.field.model_dump(), "k_t": k_t})
    return FieldRequest(scene, n, "phi", 1.0, 6)


@pytest.fixture(scope="module")
def pool() -> ComputePool:
    p = ComputePool(workers=2)
    p.start()
    yield p  # type: ignore[misc]
    p.close()


def test_a_worker_frame_is_the_inline_frame(pool: ComputePool) -> None:
    req = _request()
    a, b = compute_frame(req), pool.compute(req)
    assert a.surface_glb == b.surface_glb
    assert np.array_equal(a.line_points, b.line_points)
    assert [(c.kind, c.position) for c in a.critical] == [(c.kind, c.position)
                                                          for c in b.critical]
    assert len(set(pool.worker_pids()) - {os.getpid()}) == 2


def test_every_tab_gets_its_turn(pool: ComputePool) -> None:
    """Six tabs asking as fast as they can through two workers: first come, first served,
    one request in flight per tab, so nobody is starved."""
    served: Counter[int] = Counter()
    stop = time.monotonic() + 4.0

    def tab(i: int) -> None:
        while time.monotonic() < stop:
            pool.compute(_request(0.1 * i), tab=i)
            served[i] += 1

    threads = [threading.Thread(target=tab, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    counts = [served[i] for i in range(6)]
    assert min(counts) >= 3 and max(counts) <= 2 * min(counts) + 2, counts


def test_budget_is_coarser_for_everybody_while_many_are_busy() -> None:
    p = ComputePool(workers=2)
    assert p.budget(14400, 8, busy=1) == (14400, 8)
    assert p.budget(14400, 8, busy=4) == (14400, 8)
    v10, d10 = p.budget(14400, 8, busy=10)
    v29, d29 = p.budget(14400, 8, busy=29)
    assert MIN_VERTICES <= v29 < v10 < 14400 and 4 <= d29 <= d10 < 8
    assert p.budget(14400, 0, busy=29)[1] == 0  # streamlines off stay off


def test_killed_workers_are_replaced() -> None:
    p = ComputePool(workers=2)
    try:
        p.compute(_request())
        before = p.worker_pids()
        for pid in before:
            os.kill(pid, signal.SIGKILL)
        for k_t in (0.7, 0.8):  # each request meets a dead worker and repairs it
            assert p.compute(_request(k_t)).critical
        after = p.worker_pids()
        assert p.restarts == 2 and set(after).isdisjoint(before) and len(after) == 2
    finally:
        p.close()
    assert p.worker_pids() == []


def test_a_scene_the_core_cannot_draw_is_an_error_not_a_dead_worker() -> None:
    p = ComputePool(workers=1)
    try:
        bad = FieldRequest(resolve_scene("fig4_holonomic_go_round"), -5, "phi", 1.0, 4)
        with pytest.raises(RuntimeError, match="could not be computed"):
            p.compute(bad)
        assert p.compute(_request()).critical and p.restarts == 0
    finally:
        p.close()


def test_a_tab_redraws_after_its_worker_dies() -> None:
    srv = SandboxServer(port=0, workers=1)
    c = WireClient(srv.url)
    try:
        c.hello()
        c.until(has_surface)
        c.drain(0.5)
        for pid in srv.pool.worker_pids():
            os.kill(pid, signal.SIGKILL)
        c.set_gui("k_t (vortex)", 0.75)
        c.until(has_surface, timeout=60)
        (sb,) = srv.sandboxes.values()
        assert sb.state.scene.field.k_t == 0.75 and sb.state.message == ""
        assert srv.pool.restarts >= 1
    finally:
        c.close()
        srv.stop()


def _loops() -> list[str]:
    return [t.name for t in threading.enumerate() if t.name.startswith("qh-sandbox-loop")]


def test_a_tab_that_leaves_mid_update_leaves_nothing_behind() -> None:
    srv = SandboxServer(port=0, workers=1)
    try:
        for _ in range(3):
            c = WireClient(srv.url)
            c.hello()
            c.until(has_surface)
            c.set_gui("k_t (vortex)", 1.5)  # an update is on its way ...
            c.close()                      # ... and the tab is gone
        t0 = time.monotonic()
        while (srv.sandboxes or _loops()) and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        assert srv.sandboxes == {} and _loops() == []
        assert srv.pool.busy_tabs(time.monotonic() + 10) == 0
        assert srv.pool._last_request == {}
        assert srv.server.get_clients() == {}
    finally:
        srv.stop()


# --- what a frame shows ------------------------------------------------------------------


def test_the_robots_view_shows_the_trap_the_scenes_field_has_not() -> None:
    scene = wall_scene()
    robot = compute_frame(FieldRequest(scene, 3600, "robot", 1.0, 6))
    traps = [c for c in robot.critical if c.trap]
    assert len(traps) == 1 and traps[0].kind == "stable node"
    assert math.dist(traps[0].position, (0.0, 1.5)) == pytest.approx(2.3, abs=0.02)
    shown = compute_frame(FieldRequest(scene, 3600, "log_speed", 1.0, 6))
    assert not any(c.trap for c in shown.critical)
    assert min(math.dist(c.position, traps[0].position) for c in shown.critical) > 0.1
    assert robot.surface_glb != shown.surface_glb and robot.probe.sensed is not None
    # while a drag lasts the robot's view skips its critical points (drawn on release)
    quick = compute_frame(FieldRequest(scene, 3600, "robot", 1.0, 6, critical=False))
    assert quick.critical == [] and not quick.critical_done


def test_the_human_is_in_the_field_shown_where_it_walks() -> None:
    """human_walks_back has no obstacles: its field used to be a flat plane."""
    scene = resolve_scene("human_walks_back")
    at_start = compute_frame(FieldRequest(scene, 3600, "phi", 1.0, 6))
    assert np.ptp(at_start.height.values) > 0.1  # a well and a hill, not a plane
    (ring,) = at_start.rest_annuli
    assert ring.center == pytest.approx(scene.human.position)  # type: ignore[union-attr]
    walked = compute_frame(FieldRequest(scene, 3600, "phi", 1.0, 6,
                                        human=((5.0, 1.0), (1.2, 0.0), 0)))
    assert walked.surface_glb != at_start.surface_glb
    # the field shown is the command relative to the human (no speed-matching term): its
    # rest ring (the middle of the follow band) goes where the human goes
    assert walked.critical == [] and [r.center for r in walked.rest_annuli] == [(5.0, 1.0)]


def test_arrows_follow_the_shown_field() -> None:
    scene = wall_scene()
    a = compute_frame(FieldRequest(scene, 1600, "log_speed", 1.0, 0, arrows=True))
    b = compute_frame(FieldRequest(scene, 1600, "robot", 1.0, 0, arrows=True,
                                   critical=False))
    assert a.arrow_points.shape[1:] == (2, 3) and len(a.arrow_points) > 100
    assert not np.allclose(a.arrow_points, b.arrow_points)
    assert compute_frame(FieldRequest(scene, 1600, "phi", 1.0, 0)).arrow_points.size == 0


@pytest.mark.parametrize("corner", CORNERS, ids=corner_id)
def test_every_corner_of_the_bounds_limits_draws(corner: tuple[str, int, int]) -> None:
    """Any scene inside the limits draws: the smallest and largest sides, the aspect ratio
    at its limit both ways, a corner as far from the origin as allowed. A 3 x 300 corridor
    raised ValueError (a streamline step longer than the grid's padding) and 2e-3-wide
    bounds far out ZeroDivisionError; both now have limits, and inside them every layer
    draws, in the scene's and in the robot's view, with a car following a human too."""
    bounds = corner_bounds(*corner)
    scene = corner_scene(bounds, car=corner[2] != 0)
    (x0, y0), (x1, y1) = bounds
    # the panel's default, and the least a busy server gives every tab (its budget)
    for surface, vertices, density in (("phi", 25600, 8), ("robot", 25600, 8),
                                       ("phi", MIN_VERTICES, 4), ("robot", MIN_VERTICES, 4)):
        frame = compute_frame(FieldRequest(scene, vertices, surface, 1.0, density,
                                           arrows=True))
        aspect = max(x1 - x0, y1 - y0) / min(x1 - x0, y1 - y0)
        # (square cells and at least 8 across: a corridor may need more than asked)
        assert frame.nx * frame.ny <= 1.1 * max(vertices, 64 * aspect)
        assert min(frame.nx, frame.ny) >= 8
        assert frame.surface_glb[:4] == b"glTF"
        assert np.isfinite(frame.height.values).all()
        assert frame.height.spacing[0] > 0 and frame.height.spacing[1] > 0
        assert len(frame.line_points) > 0, "streamlines drawn"
        xy = frame.line_points[..., :2].astype(np.float64)
        slack = 0.02 * scene.extent  # float32 rounding far out, half a cell at the edges
        assert (xy[..., 0] >= x0 - slack).all() and (xy[..., 0] <= x1 + slack).all()
        assert (xy[..., 1] >= y0 - slack).all() and (xy[..., 1] <= y1 + slack).all()
        assert len(frame.arrow_points) > 0
        for c in frame.critical:
            assert x0 <= c.position[0] <= x1 and y0 <= c.position[1] <= y1


# --- a newer edit abandons a stale compute -------------------------------------------------

def _compute_in_thread(p: ComputePool, req: FieldRequest, ticket: Ticket
                       ) -> tuple[threading.Thread, dict[str, object]]:
    out: dict[str, object] = {}

    def run() -> None:
        try:
            out["frame"] = p.compute(req, ticket=ticket)
        except Superseded as stop:
            out["stop"] = stop

    t = threading.Thread(target=run)
    t.start()
    return t, out


def _wait_for_stage(p: ComputePool, stage: str, timeout: float = 60.0) -> None:
    t_end = time.monotonic() + timeout
    while p.progress()[0][1] != stage:
        assert time.monotonic() < t_end, p.progress()
        time.sleep(0.002)


def test_a_cancelled_request_stops_where_it_is_and_frees_its_worker() -> None:
    """Cancelled in a trace (checked after every step) and in the middle of one long
    stage (the grid of a million vertices: only the signal stops it there; the next check
    would say "critical"), the request ends where it was and the worker answers the next
    one at once: the same worker, not a replacement."""
    scene = resolve_scene("fig4_holonomic_go_round")
    p = ComputePool(workers=1)
    try:
        p.compute(_request())
        pid = p.worker_pids()
        trace = FieldRequest(scene, 2500, "phi", 1.0, 4, trace=TraceSpec(100_000, 1))
        ticket = Ticket()
        t, out = _compute_in_thread(p, trace, ticket)
        _wait_for_stage(p, "trace")
        while p.progress()[0][2] < 3:  # a few steps in
            time.sleep(0.002)
        ticket.cancel()
        t.join(60)
        stop = out["stop"]
        assert isinstance(stop, Superseded) and stop.stage == "trace"
        assert 3 <= stop.steps < 100_000  # abandoned early, not run to its end

        ticket = Ticket()
        t, out = _compute_in_thread(p, FieldRequest(scene, 1_000_000, "phi", 1.0, 4), ticket)
        _wait_for_stage(p, "grid")
        ticket.cancel()
        t.join(60)
        stop = out["stop"]
        assert isinstance(stop, Superseded) and stop.stage == "grid"

        assert p.compute(_request(0.9)).critical  # free at once: the same worker
        assert p.worker_pids() == pid and p.restarts == 0
        assert p.superseded == Counter({"trace": 1, "grid": 1})
        late = Ticket()
        late.cancel()  # cancelled before it is sent: never sent
        with pytest.raises(Superseded, match="queued"):
            p.compute(_request(), ticket=late)
    finally:
        p.close()


def crowded_scene(n: int = 30) -> Scene:
    """The Fig. 4 scene with ``n`` obstacles (rows across its lower part): its k_t trace
    takes most of a second."""
    s = resolve_scene("fig4_holonomic_go_round")
    (x0, y0), (x1, _y1) = s.bounds
    proto = s.obstacles[0].model_dump()
    obs: list[object] = list(s.obstacles)
    for i in range(n - len(obs)):
        r, c = divmod(i, 6)
        obs.append({**proto, "position": (x0 + (c + 0.5) * (x1 - x0) / 6, y0 + 0.8 + 0.35 * r)})
    return s.with_updates(obstacles=obs)


def test_a_newer_edit_abandons_the_stale_frame_and_draws_the_new_one() -> None:
    """A tab traces k_t in a scene of 30 obstacles (a second of its worker); while the trace
    runs, the k_t slider moves: that frame is abandoned mid-trace, never drawn, and the
    frame drawn next is the new k_t's."""
    srv = SandboxServer(port=0, workers=1)
    c = WireClient(srv.url)
    try:
        c.hello()
        c.until(has_surface)
        (sb,) = srv.sandboxes.values()
        sb.state.load_scene(crowded_scene(), "crowded")
        c.until(has_surface)
        c.drain(0.5)
        drawn = sb.loop.stats.updates
        c.set_gui("Trace k_t", True)
        _wait_for_stage(srv.pool, "trace")
        c.set_gui("k_t (vortex)", 0.8)
        c.until(has_surface, timeout=60)
        stats = sb.loop.stats
        assert srv.pool.superseded == Counter({"trace": 1}) and stats.abandoned == 1
        assert srv.pool.superseded_steps[-1] < TRACE_IDLE.steps  # left early
        assert stats.updates == drawn + 1  # the stale frame was not drawn ...
        assert stats.drawn_version == sb.state.scene_version  # ... the newest was
        assert sb.state.scene.field.k_t == 0.8 and stats.trace_branches > 0
    finally:
        c.close()
        srv.stop()


HELPER = """
import threading, time
from app.sandbox.compute import ComputePool, FieldRequest
from app.sandbox.trace import TraceSpec
from qhcore.scene import Scene, resolve_scene

if __name__ == "__main__":
    pool = ComputePool(workers=1)
    req = FieldRequest(resolve_scene("fig4_holonomic_go_round"), 400, "phi", 1.0, 0,
                       trace=TraceSpec(10**6, 1))  # hours of work
    threading.Thread(target=pool.compute, args=(req,), daemon=True).start()
    while pool.progress()[0][1] != "trace":
        time.sleep(0.01)
    print(pool.worker_pids()[0], flush=True)
    time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def test_a_busy_worker_ends_with_its_killed_parent(tmp_path: Path) -> None:
    """SIGKILL gives the server no chance to stop its workers, and a worker only reads the
    EOF of its pipe between requests: one in the middle of a long compute ends anyway."""
    script = tmp_path / "helper.py"
    script.write_text(HELPER)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                              text=True, cwd=Path(__file__).resolve().parents[1])
    worker = 0
    try:
        assert parent.stdout is not None
        worker = int(parent.stdout.readline())
        assert _alive(worker)
        parent.kill()
        parent.wait()
        t_end = time.monotonic() + 10
        while _alive(worker) and time.monotonic() < t_end:
            time.sleep(0.05)
        assert not _alive(worker)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        if worker and _alive(worker):
            os.kill(worker, signal.SIGKILL)
