"""The robot's field analysed (qhcore.sensed_critical): its critical points, traps, the
goal's own node by continuation, and the analysis against a slow reference."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from scipy import ndimage

from qhcore import human as hm
from qhcore import robots as rb
from qhcore import sim
from qhcore.critical import KINDS, classify_many, critical_points_to_json
from qhcore.field import grid_points
from qhcore.scene import Robot, Scene, list_static_scenes, parse_scene, resolve_scene
from qhcore.sensed import THIN_FADE_FRACTION, SensedField
from tests.test_sensed import wall_scene


def _stable(cps: list[Any]) -> list[Any]:
    return [c for c in cps if c.kind in ("stable node", "stable focus")]


def test_fig4_default_has_one_stable_node_at_the_goal() -> None:
    world = sim.build_world(resolve_scene("fig4_holonomic_go_round"))
    sf = SensedField.from_world(world)
    cps = sf.critical_points()
    (node,) = _stable(cps)
    assert node.kind == "stable node" and not node.trap
    np.testing.assert_allclose(node.position, world.goal, atol=1e-12)
    assert not any(c.trap for c in cps)
    assert all(c.kind == "saddle" for c in cps if c is not node)
    np.testing.assert_allclose(sf.goal_node(), world.goal, atol=1e-12)
    rec = critical_points_to_json(cps)["critical_points"]
    assert all(set(r) >= {"position", "kind", "eigenvalues", "trap"} for r in rec)


def test_the_sensor_range_trap_is_where_a_simulated_robot_halts() -> None:
    world = sim.build_world(wall_scene())
    res = sim.simulate(world, 30.0, 0.01)
    out = sim.summary(world, res.final)
    assert out["outcome"] == "stuck"
    assert world.goal is not None
    assert math.dist(out["final_position"], world.goal) == pytest.approx(2.3, abs=0.01)
    sf = SensedField.from_world(world)
    traps = [c for c in sf.critical_points() if c.trap]
    assert len(traps) == 1 and traps[0].kind == "stable node"
    np.testing.assert_allclose(traps[0].position, out["final_position"], atol=1e-4)
    # It sits in the fade band of the nearest obstacle (0.7 to 0.9 m from its surface).
    f = world.field
    d = rb.surface_distance(f.centres, f.radii, f.square, traps[0].position).min()
    assert world.sensor_range - world.sensor_fade < d < world.sensor_range
    # The goal's own node is not a trap; without a range limit there is no trap at all.
    assert [c.trap for c in _stable(sf.critical_points())].count(False) == 1
    blind = sim.build_world(wall_scene(sensor_range=None))
    assert not any(c.trap for c in SensedField.from_world(blind).critical_points())


def test_a_hard_cutoff_is_analysed_as_a_thin_fade() -> None:
    """At a hard cut-off the robot chatters on the edge of the range: the analysis reports
    the equilibrium inside a band THIN_FADE_FRACTION * R wide, where the robot jitters."""
    world = sim.build_world(wall_scene(fade=0.0))
    assert world.sensor_fade == 0.0
    res = sim.simulate(world, 30.0, 0.01)
    sf = SensedField.from_world(world)
    assert sf.analysed().fade == pytest.approx(THIN_FADE_FRACTION * 0.9)
    assert sf.fade == 0.0, "the field itself stays the robot's (hard) one"
    traps = [c for c in sf.critical_points() if c.trap]
    assert len(traps) == 1
    tail = res.pose[-200:, :2]
    assert np.abs(tail - traps[0].position).max() < 5e-3, "the robot jitters round it"
    assert np.ptp(tail[:, 1]) > 0, "it does not come to rest (it chatters)"


def test_goal_node_by_continuation_shifted_and_lost() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    assert scene.robot is not None
    blind = scene.with_updates(robot=scene.robot.model_copy(update={"sensor_range": None}))
    world = sim.build_world(blind, k_t=0.5)
    sf = SensedField.from_world(world)
    node = sf.goal_node()
    assert node is not None and world.goal is not None
    # DESIGN.md: with every obstacle sensed the node sits about 0.3 from the goal.
    assert math.dist(node, world.goal) == pytest.approx(0.3, abs=0.01)
    (stable,) = _stable(sf.critical_points())
    np.testing.assert_allclose(stable.position, node, atol=1e-9)
    assert not stable.trap
    # ... and near k_t = 0.63 it meets the off-axis saddle: beyond, no node to continue.
    lost = SensedField.from_world(sim.build_world(blind, k_t=0.7))
    assert lost.goal_node() is None
    assert not _stable(lost.critical_points())


def test_human_runs_the_human_is_the_goal() -> None:
    world = sim.build_world(resolve_scene("human_walks_back"))
    sf = SensedField.from_world(world)
    assert sf.human is not None and world.human is not None
    cps = sf.critical_points()
    (node,) = _stable(cps)
    assert not node.trap
    # The walking human's own node: ahead of it where its pull equals its speed.
    ahead = node.position - sf.human.position
    assert ahead[1] == pytest.approx(0.0, abs=1e-9) and ahead[0] > world.human.follow_distance - (
        hm.SETTLE_FRACTION * (world.human.follow_distance - world.human.safety_distance))
    np.testing.assert_allclose(sf.goal_node(), node.position, atol=1e-9)
    # A standing human: the middle of the band is a ring of rest points, not reported.
    standing = replace(sf.human, velocity=np.zeros(2))
    sf2 = SensedField.from_world(world, standing)
    assert sf2.goal_node() is None
    assert not [c for c in sf2.critical_points() if c.kind == "degenerate"]


def test_kinds_are_from_classify_many() -> None:
    world = sim.build_world(wall_scene())
    for c in SensedField.from_world(world).critical_points():
        assert c.kind in KINDS
        assert np.all(np.isfinite(c.jacobian)) and c.residual < 1e-9


class _Reference:
    """The analysis as it was first written (qhcore/sensed.py before the one-pass
    evaluation), kept as the slow, obviously correct reference: the same seeds, damped
    Newton on a central-difference Jacobian with two velocity calls per iteration and no
    seed dropped early, the O(K^2) merge, and the goal's node followed in 64 equal steps
    of the scale, each a Newton solve from the last point. One change: a step that fails
    is looked at again in 64 substeps before the node counts as lost (the coarse steps
    alone lose it where it crosses a thin fade band: Newton cycles across the band).

    It uses only the field itself (:meth:`SensedField.velocity`)."""

    def __init__(self, sf: SensedField) -> None:
        self.sf = sf
        (x0, y0), (x1, y1) = sf.world.bounds
        self.extent = max(x1 - x0, y1 - y0)
        h = 1e-7 * self.extent
        for band in (sf.fade, sf.human_fade):
            if band > 0:
                h = min(h, 1e-3 * band)
        self.fd_step = h
        _, _, pts = grid_points(sf.world.bounds, 32, 32, np.float64)
        sp = np.hypot(*np.moveaxis(sf.velocity(pts), -1, 0))
        med = float(np.median(sp[np.isfinite(sp)])) if np.isfinite(sp).any() else 1.0
        self.speed_scale = med if med > 0 else 1.0

    def analysed(self) -> _Reference:
        sf = self.sf
        r = sf.world.sensor_range
        if not math.isfinite(r):
            return _Reference(sf)
        thin = THIN_FADE_FRACTION * r
        return _Reference(replace(sf, fade=max(sf.fade, thin),
                                  human_fade=thin if sf.human is not None else 0.0))

    def velocity(self, p: Any, obstacle_scale: float = 1.0) -> np.ndarray:
        return self.sf.velocity(p, obstacle_scale=obstacle_scale)

    def jacobian(self, p: Any) -> np.ndarray:
        pts = np.asarray(p, dtype=np.float64)
        h = self.fd_step
        e = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
        v = self.velocity(pts[..., None, :] + e)
        jac = np.empty((*pts.shape[:-1], 2, 2))
        jac[..., :, 0] = (v[..., 0, :] - v[..., 1, :]) / (2 * h)
        jac[..., :, 1] = (v[..., 2, :] - v[..., 3, :]) / (2 * h)
        return jac

    def singular_points(self) -> np.ndarray:
        f = self.sf.world.field
        pts = [f.centres]
        if f.goal is not None and f.goal_model == "harmonic":
            pts.append(np.asarray(f.goal, dtype=np.float64)[None])
        if self.sf.human is not None:
            pts.append(self.sf.human.position[None])
        return np.concatenate(pts, axis=0)

    def refine(self, seeds: np.ndarray, max_iter: int = 60, tol: float = 1e-11
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        base = np.array(seeds, dtype=np.float64).reshape(-1, 2)
        n = base.shape[0]
        conv = np.zeros(n, bool)
        res = np.full(n, np.inf)
        if n == 0:
            return base, conv, res
        sing = self.singular_points()
        target = tol * self.speed_scale
        max_step = 0.1 * self.extent
        step = np.zeros_like(base)
        best = np.full(n, np.inf)
        stall = np.zeros(n, np.int64)
        live = np.arange(n)
        for _ in range(max_iter):
            if live.size == 0:
                break
            trial = base[live] + step[live]
            v = self.velocity(trial)
            r = np.hypot(v[:, 0], v[:, 1])
            better = r < best[live]
            idx = live[better]
            base[idx] = trial[better]
            best[idx] = r[better]
            stall[idx] = 0
            stall[live[~better]] += 1
            step[live[~better]] *= 0.5
            done = best[live] <= target
            conv[live[done]] = True
            if better.any():
                p = base[idx]
                jac = self.jacobian(p)
                det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
                vb = v[better]
                ok = np.abs(det) > 1e-300
                sdet = np.where(ok, det, 1.0)
                dx = -(jac[:, 1, 1] * vb[:, 0] - jac[:, 0, 1] * vb[:, 1]) / sdet
                dy = -(-jac[:, 1, 0] * vb[:, 0] + jac[:, 0, 0] * vb[:, 1]) / sdet
                d = np.stack((dx, dy), -1)
                d[~ok] = 0.0
                length = np.hypot(d[:, 0], d[:, 1])
                lim = np.full(length.shape, max_step)
                if sing.shape[0]:
                    near = np.hypot(*(p[:, None, :] - sing[None]).transpose(2, 0, 1)).min(1)
                    lim = np.minimum(lim, 0.5 * near)
                d *= np.minimum(1.0, lim / np.maximum(length, 1e-300))[:, None]
                step[idx] = d
            keep = ~done & (stall[live] < 8) & np.isfinite(best[live])
            keep &= np.abs(step[live]).max(axis=1) > 1e-15 * self.extent
            live = live[keep]
        res[:] = best
        return base, conv, res

    def seeds(self, grid: int) -> np.ndarray:
        sf = self.sf
        (x0, y0), (x1, y1) = sf.world.bounds
        xs, ys, pts = grid_points(sf.world.bounds, grid, grid, np.float64)
        v = self.velocity(pts)
        vx, vy = v[..., 0], v[..., 1]

        def steady(pos: np.ndarray) -> np.ndarray:
            return pos[:-1, :-1] & pos[:-1, 1:] & pos[1:, :-1] & pos[1:, 1:]

        change = ~(steady(vx > 0) | steady(vx < 0) | steady(vy > 0) | steady(vy < 0))
        iy, ix = np.nonzero(change)
        out = [np.stack((0.5 * (xs[ix] + xs[ix + 1]), 0.5 * (ys[iy] + ys[iy + 1])), -1)]
        sp2 = vx * vx + vy * vy
        ring = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], bool)
        is_min = sp2 < ndimage.minimum_filter(sp2, footprint=ring, mode="nearest")
        jy, jx = np.nonzero(is_min)
        out.append(np.stack((xs[jx], ys[jy]), -1))
        cell = max((x1 - x0), (y1 - y0)) / (grid - 1)
        ang = 2 * np.pi * np.arange(6) / 6
        unit = np.stack((np.cos(ang), np.sin(ang)), -1)
        sing = self.singular_points()
        if sing.shape[0]:
            out.append((sing[:, None, :] + 0.3 * cell * unit).reshape(-1, 2))
        f = sf.world.field
        if f.goal is not None:
            out.append(np.asarray(f.goal, dtype=np.float64)[None])
        rng = sf.world.sensor_range
        if math.isfinite(rng) and f.n_obstacles:
            k = 96
            t = 2 * np.pi * np.arange(k) / k
            u = np.stack((np.cos(t), np.sin(t)), -1)
            for off in (rng - 0.5 * sf.fade, rng - 0.05 * sf.fade, rng - 0.95 * sf.fade):
                sq = u / np.abs(u).max(-1, keepdims=True)
                for c, rad, is_sq in zip(f.centres, f.radii, f.square, strict=True):
                    shape = rad * sq + off * u if is_sq else (rad + off) * u
                    out.append(c + shape)
        if sf.human is not None and math.isfinite(rng):
            k = 96
            t = 2 * np.pi * np.arange(k) / k
            out.append(sf.human.position + (rng - 0.5 * sf.human_fade) * np.stack(
                (np.cos(t), np.sin(t)), -1))
        seeds = np.concatenate(out, axis=0)
        pad = 0.05 * self.extent
        lo, hi = np.array([x0 - pad, y0 - pad]), np.array([x1 + pad, y1 + pad])
        return seeds[np.all((seeds >= lo) & (seeds <= hi), axis=1)]

    def rest_ring(self, p: np.ndarray) -> np.ndarray:
        hp, hs = self.sf.world.human, self.sf.human
        if hp is None or hs is None or np.any(hs.velocity != 0):
            return np.zeros(p.shape[0], bool)
        width = hp.follow_distance - hp.safety_distance
        d_r = hp.safety_distance + hm.SETTLE_FRACTION * width
        d_a = hp.follow_distance - hm.SETTLE_FRACTION * width
        r = np.hypot(p[:, 0] - hs.position[0], p[:, 1] - hs.position[1])
        return (r >= d_r * (1 - 1e-9)) & (r <= d_a * (1 + 1e-9))

    def critical_points(self, grid: int = 64) -> list[dict[str, Any]]:
        """(position, kind, trap, residual) of every zero, as the first version found them."""
        sf = self.analysed()
        pts, conv, res = sf.refine(sf.seeds(grid))
        pts, res = pts[conv], res[conv]
        (x0, y0), (x1, y1) = self.sf.world.bounds
        ok = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
        sing = sf.singular_points()
        if sing.shape[0] and pts.shape[0]:
            near = np.hypot(*(pts[:, None, :] - sing[None]).transpose(2, 0, 1)).min(1)
            ok &= near > 1e-7 * self.extent
        ok &= ~sf.rest_ring(pts)
        pts, res = pts[ok], res[ok]
        if pts.shape[0] == 0:
            return []
        order = np.argsort(res)
        pts, res = pts[order], res[order]
        close = np.hypot(*(pts[:, None, :] - pts[None]).transpose(2, 0, 1)) < 1e-6 * self.extent
        dup = np.triu(close, 1).any(axis=0)
        pts, res = pts[~dup], res[~dup]
        kinds, _ = classify_many(sf.jacobian(pts))
        node = sf.goal_node()
        trap = np.array([k in ("stable node", "stable focus") for k in kinds])
        if node is not None:
            trap &= np.hypot(pts[:, 0] - node[0], pts[:, 1] - node[1]) > 1e-6 * self.extent
        return [{"position": pts[i], "kind": kinds[i], "trap": bool(trap[i]),
                 "residual": float(res[i])} for i in range(pts.shape[0])]

    def goal_node(self, steps: int = 64) -> np.ndarray | None:
        sf = self.analysed()
        target = 1e-12 * sf.speed_scale
        p = sf.goal_only_zero(target)
        if p is None:
            return None
        grid = np.linspace(0.0, 1.0, steps + 1)
        for s0, s1 in itertools.pairwise(grid):
            q = sf.newton_at(p, float(s1), target)
            if q is None:  # a finer look
                q = p
                for s in np.linspace(s0, s1, 65)[1:]:
                    q = sf.newton_at(q, float(s), target)
                    if q is None:
                        return None
            p = q
        return p

    def goal_only_zero(self, target: float) -> np.ndarray | None:
        f = self.sf.world.field
        hp, hs = self.sf.world.human, self.sf.human
        if hp is not None and hs is not None:
            speed = float(np.hypot(*hs.velocity))
            if speed == 0.0:
                return None
            width = hp.follow_distance - hp.safety_distance
            d_a = hp.follow_distance - hm.SETTLE_FRACTION * width
            start = hs.position + hs.velocity * ((d_a + 1e-3 * width) / speed)
            return self.newton_at(start, 0.0, target)
        if f.goal is None or f.goal_model == "harmonic":
            return None
        goal = np.asarray(f.goal, dtype=np.float64)
        if f.uniform == (0.0, 0.0):
            return goal
        return self.newton_at(goal, 0.0, target)

    def newton_at(self, p: np.ndarray, s: float, target: float) -> np.ndarray | None:
        h = self.fd_step
        e = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])

        def jac_at(q: np.ndarray) -> np.ndarray:
            v = self.velocity(q + e, obstacle_scale=s)
            return np.stack(((v[0] - v[1]) / (2 * h), (v[2] - v[3]) / (2 * h)), axis=-1)

        start = p
        for _ in range(30):
            v = self.velocity(p, obstacle_scale=s)
            if float(np.hypot(*v)) <= target:
                jac = jac_at(p)
                return p if (np.trace(jac) < 0 and np.linalg.det(jac) > 0) else None
            try:
                d = -np.linalg.solve(jac_at(p), v)
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(d)):
                return None
            p = p + d
            if float(np.hypot(*(p - start))) > 0.1 * self.extent:
                return None
        return None


def random_scene(rng: np.random.Generator, i: int) -> Scene | None:
    """A random robot scene (None when the draw is not a valid scene): 1 to 5 circles and
    squares (a tenth of them sinks) near the middle, k_t in [0, 2], a quasi-harmonic goal
    (a tenth harmonic), sometimes a uniform flow; the range infinite, a hard cut-off, the
    default fade or a drawn one; in three draws of ten a human (a fifth of them
    standing). Lengths in metres or tens of metres."""
    length = float(rng.choice([1.0, 10.0]))
    obstacles = [{
        "position": [float(rng.uniform(-0.6, 0.6) * length),
                     float(rng.uniform(-0.5, 0.3) * length)],
        "q": float(rng.uniform(0.03, 0.3) * length) * (1 if rng.random() > 0.1 else -0.3),
        "circulation": float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0)),
        "radius": float(rng.uniform(0.02, 0.08) * length),
        "shape": "square" if rng.random() < 0.5 else "circle"}
        for _ in range(int(rng.integers(1, 6)))]
    with_human = rng.random() < 0.3
    robot: dict[str, Any] = {"position": [0.0, -1.4 * length], "max_speed": 0.3 * length}
    if rng.random() < 0.15:
        robot["sensor_range"] = None
    else:
        robot["sensor_range"] = float(rng.uniform(0.3, 1.5) * length)
        f = rng.random()
        if f < 0.3:
            robot["sensor_fade"] = 0.0
        elif f >= 0.5:
            robot["sensor_fade"] = float(rng.uniform(0.05, 0.6) * robot["sensor_range"])
    doc: dict[str, Any] = {
        "name": f"random {i}", "bounds": [[-1.5 * length, -2.0 * length],
                                          [1.5 * length, 1.5 * length]],
        "field": {"k_t": float(rng.uniform(0.0, 2.0))},
        "goal": {"position": [float(rng.uniform(-0.3, 0.3) * length),
                              float(rng.uniform(0.5, 1.1) * length)],
                 "model": "harmonic" if rng.random() < 0.1 else "quasi-harmonic",
                 "k": float(rng.uniform(1.0, 8.0) / length**2),
                 "k_g": float(rng.uniform(0.5, 1.5) * length)},
        "obstacles": obstacles, "robot": robot}
    if rng.random() < 0.15:
        doc["field"]["uniform_speed"] = float(rng.uniform(0.01, 0.2))
        doc["field"]["uniform_angle_deg"] = float(rng.uniform(0, 360))
    if with_human:
        fd = float(rng.uniform(0.2, 0.6) * length)
        doc["human"] = {
            "position": [float(rng.uniform(-1.0, 1.0) * length),
                         float(rng.uniform(0.5, 1.2) * length)],
            "speed": float(0.0 if rng.random() < 0.2 else rng.uniform(0.05, 0.3) * length),
            "waypoints": [[float(rng.uniform(-1.2, 1.2) * length),
                           float(rng.uniform(-1.5, 1.2) * length)]],
            "follow_distance": fd, "safety_distance": float(fd * rng.uniform(0.3, 0.7)),
            "attraction_gain": float(rng.uniform(0.2, 2.0) * length),
            "attraction_k": float(rng.uniform(1.0, 10.0) / length**2),
            "repulsion": float(rng.uniform(0.1, 1.0) * length)}
    try:
        return parse_scene(doc)
    except ValueError:  # a body on the goal, the robot or the human
        return None


def reference_worlds(n_random: int = 32, seed: int = 20240607) -> list[tuple[str, sim.World]]:
    """Every shipped scene (a robot added to those without one: blind, with the default
    fade at 0.3 x extent, with a hard cut-off there) and ``n_random`` random scenes."""
    out = []
    for path in list_static_scenes():
        sc = resolve_scene(str(path))
        if sc.robot is not None:
            out.append((path.stem, sim.build_world(sc)))
            continue
        (x0, y0), (x1, y1) = sc.bounds
        ext = max(x1 - x0, y1 - y0)
        for rng_, fade in ((None, None), (0.3 * ext, None), (0.3 * ext, 0.0)):
            robot = Robot(position=(x0 + 0.01 * ext, y0 + 0.01 * ext), sensor_range=rng_,
                          sensor_fade=fade)
            out.append((f"{path.stem} R={rng_} fade={fade}",
                        sim.build_world(sc.with_updates(robot=robot))))
    rng = np.random.default_rng(seed)
    i = 0
    while len(out) < len(list_static_scenes()) * 3 + n_random:
        i += 1
        sc = random_scene(rng, i)
        if sc is not None:
            out.append((sc.name, sim.build_world(sc)))
    return out


REFERENCE_WORLDS = reference_worlds()


@pytest.mark.parametrize("world", [w for _, w in REFERENCE_WORLDS],
                         ids=[name for name, _ in REFERENCE_WORLDS])
def test_critical_points_and_goal_node_match_the_reference(world: sim.World) -> None:
    """Every point the reference finds, at the same place (1e-9 x extent), of the same kind,
    with the same trap flag; the same goal node. A point the reference misses is allowed
    only if it is a zero of the field (|v| within the tolerance; the reference's Newton on
    central differences can stall just above it in a thin band)."""
    sf = SensedField.from_world(world)
    ext = sf.extent
    new = sf.critical_points()
    ref = _Reference(SensedField.from_world(world))
    old = ref.critical_points()
    node_new, node_old = sf.goal_node(), ref.goal_node()
    assert (node_new is None) == (node_old is None)
    if node_new is not None:
        assert math.dist(node_new, node_old) <= 1e-9 * ext
    pos = np.array([c.position for c in new]).reshape(-1, 2)
    matched = set()
    for c in old:
        d = np.hypot(*(pos - c["position"]).T) if pos.size else np.array([np.inf])
        i = int(np.argmin(d))
        assert d[i] <= 1e-9 * ext, f"lost {c['kind']} at {c['position']}"
        assert (new[i].kind, new[i].trap) == (c["kind"], c["trap"]), c["position"]
        matched.add(i)
    a = ref.analysed()
    for i, c in enumerate(new):
        if i not in matched:  # the field (not the analysis being tested) says it is a zero
            assert np.hypot(*a.velocity(c.position)) <= 1e-11 * a.speed_scale, c.position


def test_equilibria_near_the_critical_points() -> None:
    """From next to each critical point, Newton goes back to it and gives its kind."""
    for name in ("fig4_holonomic_go_round", "fig6_car_follows_human"):
        sf = SensedField.from_world(sim.build_world(resolve_scene(name)))
        cps = sf.critical_points()
        pts = np.array([c.position for c in cps])
        eq, conv, code = sf.equilibria_near(pts + 1e-5 * sf.extent)
        assert conv.all()
        np.testing.assert_allclose(eq, pts, atol=1e-9 * sf.extent)
        assert [KINDS[c] for c in code] == [c.kind for c in cps]


def test_the_fields_methods_are_this_modules_functions() -> None:
    from qhcore import sensed_critical as sc

    sf = SensedField.from_world(sim.build_world(wall_scene()))
    a, b = sf.critical_points(), sc.critical_points(sf)
    assert [(c.kind, c.trap, c.position.tolist()) for c in a] == [
        (c.kind, c.trap, c.position.tolist()) for c in b]
    assert np.array_equal(sf.goal_node(), sc.goal_node(sf))  # type: ignore[arg-type]
    pts = np.array([c.position for c in a]) + 1e-4
    for x, y in zip(sf.equilibria_near(pts), sc.equilibria_near(sf, pts), strict=True):
        assert np.array_equal(x, y)
