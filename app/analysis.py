"""Adapters from qhcore's analysis to what the layers draw: critical points and streamlines.

Uses ``qhcore.critical`` / ``qhcore.streamlines`` when they are importable and falls back
to small vectorised versions here (kept so the sandbox works while the core grows; the
fallbacks are display-grade, not the core's reference implementations).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from qhcore.field import CompiledField, inside_obstacles, jacobian, singular_points, velocity

Bounds = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class CriticalPoint:
    position: tuple[float, float]
    """Scene units."""
    kind: str
    eigenvalues: tuple[complex, ...]


def _optional(module: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError:
        return None


def classify(jac: NDArray[np.float64], tol: float = 1e-9) -> tuple[str, tuple[complex, ...]]:
    """Kind of a stagnation point from its Jacobian (DESIGN.md's kind names)."""
    ev = np.linalg.eigvals(jac)
    re, im = ev.real, ev.imag
    scale = max(float(np.abs(ev).max()), 1e-300)
    if np.abs(re).min() <= tol * scale:
        kind = "center" if np.abs(im).max() > tol * scale and np.abs(re).max() <= tol * scale \
            else "degenerate"
    elif re[0] * re[1] < 0:
        kind = "saddle"
    elif np.abs(im).max() > tol * scale:
        kind = "stable focus" if re[0] < 0 else "unstable focus"
    else:
        kind = "stable node" if re.max() < 0 else "unstable node"
    return kind, tuple(complex(e) for e in ev)


def _fallback_critical(field: CompiledField, bounds: Bounds) -> list[CriticalPoint]:
    (x0, y0), (x1, y1) = bounds
    n = 120
    xs = np.linspace(x0, x1, n)
    ys = np.linspace(y0, y1, n)
    pts = np.stack(np.meshgrid(xs, ys), -1)
    sp = np.hypot(*np.moveaxis(velocity(field, pts), -1, 0))
    minima = (sp == ndimage.minimum_filter(sp, size=3, mode="nearest"))
    seeds = [pts[minima]]
    sing = singular_points(field)
    # close pairs of singularities hide saddles between grid nodes (the paper's Fig. 3)
    for i in range(len(sing)):
        for j in range(i + 1, len(sing)):
            mid = 0.5 * (sing[i] + sing[j])
            d = np.linalg.norm(sing[i] - sing[j])
            off = np.array([[0, 0], [d, 0], [-d, 0], [0, d], [0, -d]]) * 0.3
            seeds.append(mid + off)
    p = np.concatenate(seeds, 0)
    for _ in range(40):
        v = velocity(field, p)
        jac = jacobian(field, p)
        det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
        det = np.where(np.abs(det) < 1e-300, 1e-300, det)
        dx = (jac[:, 1, 1] * v[:, 0] - jac[:, 0, 1] * v[:, 1]) / det
        dy = (-jac[:, 1, 0] * v[:, 0] + jac[:, 0, 0] * v[:, 1]) / det
        step = np.stack([dx, dy], -1)
        lim = 0.05 * max(x1 - x0, y1 - y0)
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        p = p - step * np.minimum(1.0, lim / np.maximum(norm, 1e-300))
    v = np.linalg.norm(velocity(field, p), axis=1)
    vscale = float(np.median(sp)) if sp.size else 1.0
    ok = (v < 1e-7 * max(vscale, 1e-12)) & np.isfinite(p).all(1)
    ok &= (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
    if len(sing):
        dmin = np.min(np.linalg.norm(p[:, None] - sing[None], axis=2), axis=1)
        ok &= dmin > 1e-6 * max(x1 - x0, y1 - y0)
    ok &= ~inside_obstacles(field, p)
    out: list[CriticalPoint] = []
    for q in p[ok]:
        if any(np.hypot(q[0] - c.position[0], q[1] - c.position[1]) < 1e-6 for c in out):
            continue
        kind, ev = classify(jacobian(field, q))
        out.append(CriticalPoint((float(q[0]), float(q[1])), kind, ev))
    return out


def critical_points(field: CompiledField, bounds: Bounds) -> list[CriticalPoint]:
    """Every stagnation point inside the bounds (qhcore.critical when available)."""
    mod = _optional("qhcore.critical")
    if mod is not None and hasattr(mod, "find_critical_points"):
        found = mod.find_critical_points(field, bounds)
        return [
            CriticalPoint(
                (float(c.position[0]), float(c.position[1])), str(c.kind),
                tuple(complex(e) for e in np.asarray(c.eigenvalues).ravel()),
            )
            for c in found
        ]
    return _fallback_critical(field, bounds)


def seed_grid(bounds: Bounds, per_side: int) -> NDArray[np.float64]:
    """Evenly spread seeds (n, 2), cells square-ish for the bounds' aspect."""
    (x0, y0), (x1, y1) = bounds
    aspect = (x1 - x0) / (y1 - y0)
    nx = max(2, round(per_side * np.sqrt(aspect)))
    ny = max(2, round(per_side / np.sqrt(aspect)))
    xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    return np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)


def streamline_paths(
    field: CompiledField, bounds: Bounds, seeds: NDArray[np.float64], n_steps: int = 120,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Integrate every seed both ways with fixed arc-length RK2 steps (vectorised).

    Returns points (S, 2 * n_steps + 1, 2) ordered backward -> forward and ``alive``
    (S, 2 * n_steps) marking the valid segments between consecutive points.
    """
    (x0, y0), (x1, y1) = bounds
    ds = 1.2 * max(x1 - x0, y1 - y0) / n_steps / 2.0

    def direction(p: NDArray[np.float64]) -> NDArray[np.float64]:
        v = velocity(field, p)
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / np.maximum(n, 1e-300)

    # both directions at once: rows [0, S) go forward, rows [S, 2S) backward
    n_seeds = len(seeds)
    sign = np.concatenate([np.ones(n_seeds), -np.ones(n_seeds)])[:, None]
    p = np.concatenate([seeds, seeds]).astype(np.float64)
    alive = np.ones(len(p), dtype=bool)
    pts = [p.copy()]
    ok_seg = []
    goal = None if field.goal is None else np.asarray(field.goal)
    for _ in range(n_steps):
        k1 = direction(p)
        k2 = direction(p + sign * (0.5 * ds) * k1)
        nxt = p + sign * ds * k2
        # stop at a turn-back (stagnation) or where the step leaves the domain
        alive &= (k1 * k2).sum(-1) > 0.0
        alive &= (nxt[:, 0] >= x0) & (nxt[:, 0] <= x1) & (nxt[:, 1] >= y0) & (nxt[:, 1] <= y1)
        alive &= ~inside_obstacles(field, nxt)
        if goal is not None:
            alive &= np.hypot(nxt[:, 0] - goal[0], nxt[:, 1] - goal[1]) > ds
        p = np.where(alive[:, None], nxt, p)
        pts.append(p)
        ok_seg.append(alive.copy())
        if not alive.any():
            break
    both = np.stack(pts, 1)
    ok = np.stack(ok_seg, 1)
    fwd, bwd = both[:n_seeds], both[n_seeds:]
    path = np.concatenate([bwd[:, ::-1], fwd[:, 1:]], axis=1)
    alive_seg = np.concatenate([ok[n_seeds:, ::-1], ok[:n_seeds]], axis=1)
    return path, alive_seg


def streamline_segments(
    field: CompiledField, bounds: Bounds, per_side: int, n_steps: int = 80,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Segment endpoints (M, 2, 2) in the plane and speeds (M, 2) at both ends."""
    seeds = seed_grid(bounds, per_side)
    path, alive = streamline_paths(field, bounds, seeds, n_steps)
    a = path[:, :-1][alive]
    b = path[:, 1:][alive]
    seg = np.stack([a, b], 1)
    sp = np.linalg.norm(velocity(field, seg), axis=-1)
    return seg, sp
