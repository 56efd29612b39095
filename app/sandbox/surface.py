"""The height surface: grid sizing, height mapping, colour map and a raw GLB encoder.

Pure numpy (no viser): the loop computes a :class:`SurfaceMesh` off the event loop and the
draw layer sends its GLB bytes. Heights are display units: a value ``s`` (Phi or log10 |v|)
maps to ``z = height_scale * z_extent * (clip(s) - lo) / (hi - lo)``, where ``lo``/``hi`` are
robust percentiles of the values outside obstacle bodies, so the infinite hills at sources
and the pit at a harmonic goal are clipped instead of flattening the rest.

>>> nx, ny = grid_shape(((0.0, 0.0), (2.0, 1.0)), 20000)
>>> nx, ny
(200, 100)
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from qhcore.field import (
    CompiledField,
    GridSample,
    inside_obstacles,
    sample_grid,
)
from qhcore.types import Bounds

SurfaceMode = Literal["phi", "log_speed"]

# viridis at 9 stops (matplotlib's data); linear interpolation between them is close enough
# for a display colour map and keeps matplotlib out of the runtime dependencies.
_VIRIDIS = np.array(
    [
        [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
        [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37],
    ],
    dtype=np.float32,
)
_OBSTACLE_RGB = np.array([40, 40, 40], dtype=np.uint8)


def _viridis_lut(n: int = 1024) -> NDArray[np.uint8]:
    """(n, 3) uint8: the 9 stops linearly interpolated at n evenly spaced t."""
    x = np.linspace(0.0, len(_VIRIDIS) - 1, n)
    rgb = np.stack([np.interp(x, np.arange(len(_VIRIDIS)), _VIRIDIS[:, c]) for c in range(3)],
                   axis=-1)
    lut = rgb.astype(np.uint8)
    lut.flags.writeable = False
    return lut


_VIRIDIS_LUT = _viridis_lut()


def colormap(t: NDArray[np.floating]) -> NDArray[np.uint8]:
    """viridis RGB (..., 3) uint8 of t in [0, 1] (clipped; NaN is 0), from a 1024-entry
    table (one gather instead of per-vertex interpolation)."""
    x = np.asarray(t, dtype=np.float32) * np.float32(len(_VIRIDIS_LUT) - 1)
    np.clip(x, 0.0, len(_VIRIDIS_LUT) - 1, out=x)
    idx = np.nan_to_num(x, nan=0.0).astype(np.intp)
    return _VIRIDIS_LUT.take(idx, axis=0)


def hot_colours(t: NDArray[np.floating]) -> NDArray[np.uint8]:
    """Black-red-yellow-white of t in [0, 1]: streamlines stand out on the viridis surface."""
    tc = 0.15 + 0.85 * np.clip(t, 0.0, 1.0)
    rgb = np.stack([np.clip(3 * tc, 0, 1), np.clip(3 * tc - 1, 0, 1), np.clip(3 * tc - 2, 0, 1)],
                   axis=-1)
    return (rgb * 255).astype(np.uint8)


def grid_shape(bounds: Bounds, n_vertices: int) -> tuple[int, int]:
    """(nx, ny) with about ``n_vertices`` points and square-ish cells for the bounds' aspect."""
    (x0, y0), (x1, y1) = bounds
    aspect = (x1 - x0) / (y1 - y0)
    ny = max(8, round(math.sqrt(n_vertices / aspect)))
    nx = max(8, round(n_vertices / ny))
    return int(nx), int(ny)


@dataclass(frozen=True)
class HeightMap:
    """How a field value becomes a display height (z), shared by every layer on the surface.

    It keeps the surface's own grid of values, so everything placed on the surface (objects,
    markers, streamlines, the robot and its trail) takes its height from the surface as
    drawn (bilinear between the grid's nodes), whichever field the surface shows.
    """

    mode: SurfaceMode
    lo: float
    hi: float
    z_extent: float
    """Height of the full value range at height_scale 1, display units."""
    height_scale: float
    values: NDArray[np.float32] = field(default_factory=lambda: np.zeros((2, 2), np.float32))
    """(ny, nx) the surface quantity (Phi or log10 |v|) at the grid's nodes, finite."""
    origin: tuple[float, float] = (0.0, 0.0)
    """(x, y) of node [0, 0], units."""
    spacing: tuple[float, float] = (1.0, 1.0)
    """(dx, dy) between nodes, units."""
    quantiles: tuple[float, ...] = ()
    """Values at evenly spaced quantiles of the grid (outside bodies), lo..hi."""

    def value_at(self, pts: NDArray[np.floating]) -> NDArray[np.float64]:
        """The surface quantity at points (..., 2), bilinear between the grid's nodes
        (clamped to the grid)."""
        p = np.asarray(pts, dtype=np.float64)
        v = self.values
        ny, nx = v.shape
        fx = np.clip((p[..., 0] - self.origin[0]) / self.spacing[0], 0.0, nx - 1.0)
        fy = np.clip((p[..., 1] - self.origin[1]) / self.spacing[1], 0.0, ny - 1.0)
        bad = np.isnan(fx) | np.isnan(fy)  # no robot yet: a nan pose has no height
        if bad.any():
            fx, fy = np.where(bad, 0.0, fx), np.where(bad, 0.0, fy)
        ix = np.minimum(fx.astype(np.intp), nx - 2)
        iy = np.minimum(fy.astype(np.intp), ny - 2)
        tx, ty = fx - ix, fy - iy
        out = ((v[iy, ix] * (1 - tx) + v[iy, ix + 1] * tx) * (1 - ty)
               + (v[iy + 1, ix] * (1 - tx) + v[iy + 1, ix + 1] * tx) * ty)
        return np.where(bad, np.nan, out) if bad.any() else out

    def z(self, values: NDArray[np.floating]) -> NDArray[np.float32]:
        """Display height of values (clipped to the map's range)."""
        span = max(self.hi - self.lo, 1e-12)
        t = (np.clip(values, self.lo, self.hi) - self.lo) / span
        return (t * (self.height_scale * self.z_extent)).astype(np.float32)

    def z_at(self, pts: NDArray[np.floating]) -> NDArray[np.float32]:
        """Height of the surface as drawn at points (..., 2), display units."""
        return self.z(self.value_at(pts))

    def t(self, values: NDArray[np.floating]) -> NDArray[np.float32]:
        """Colour-map coordinate in [0, 1]: the value's quantile, so a skewed Phi still
        uses the whole colour map (heights stay linear)."""
        if len(self.quantiles) > 1:
            q = np.asarray(self.quantiles, dtype=np.float64)
            u = np.linspace(0.0, 1.0, len(q))
            return np.interp(values, q, u).astype(np.float32)
        span = max(self.hi - self.lo, 1e-12)
        return ((np.clip(values, self.lo, self.hi) - self.lo) / span).astype(np.float32)


@dataclass(frozen=True)
class SurfaceMesh:
    vertices: NDArray[np.float32]
    """(V, 3) x, y, z; x/y in scene units, z display units."""
    colors: NDArray[np.uint8]
    """(V, 3) RGB."""
    faces: NDArray[np.uint32]
    """(F, 3) vertex indices."""
    height: HeightMap
    nx: int
    ny: int


def strip_indices(nx: int, ny: int) -> NDArray[np.uint32]:
    """One triangle strip over the grid, rows joined by degenerate triangles.

    About a third of the indices of a triangle list, which is most of the GLB's saving.
    """
    idx = np.arange(nx * ny, dtype=np.uint32).reshape(ny, nx)
    rows = np.empty((ny - 1, 2 * nx + 2), dtype=np.uint32)
    rows[:, 0:2 * nx:2] = idx[:-1]
    rows[:, 1:2 * nx:2] = idx[1:]
    rows[:, 2 * nx] = idx[1:, -1]  # repeat the row's last index ...
    rows[:, 2 * nx + 1] = np.r_[idx[1:-1, 0], idx[-1, 0]]  # ... and the next row's first
    return rows.ravel()[:-2]


def _faces(nx: int, ny: int) -> NDArray[np.uint32]:
    idx = np.arange(nx * ny, dtype=np.uint32).reshape(ny, nx)
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    # counter-clockwise seen from +z so the lit side faces up
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], axis=0)


def build_surface(
    field: CompiledField | None,
    bounds: Bounds,
    *,
    mode: SurfaceMode = "phi",
    height_scale: float = 1.0,
    n_vertices: int = 25600,
    clip_percentiles: tuple[float, float] = (2.0, 98.0),
    sample: GridSample | None = None,
) -> SurfaceMesh:
    """The coloured height mesh over the bounds (from ``sample`` when given, which must
    cover the same bounds; else from a new grid of about ``n_vertices``)."""
    if sample is None:
        if field is None:
            raise ValueError("build_surface: give a field or a sample")
        nx, ny = grid_shape(bounds, n_vertices)
        g = sample_grid(field, bounds, nx, ny)
    else:
        g = sample
        nx, ny = len(g.xs), len(g.ys)
    vals = g.potential if mode == "phi" else np.log10(np.maximum(g.speed, 1e-12))
    finite = np.isfinite(vals) & ~g.inside
    ref = vals[finite] if finite.any() else np.zeros(1, dtype=np.float32)
    # One selection pass gives the clip limits (the first and last) and the colour quantiles.
    qs = np.percentile(ref, np.linspace(clip_percentiles[0], clip_percentiles[1], 17))
    lo, hi = float(qs[0]), float(qs[-1])
    if hi - lo < 1e-9:
        hi = lo + 1.0
    (x0, y0), (x1, y1) = bounds
    extent = max(x1 - x0, y1 - y0)
    qs = np.maximum.accumulate(qs + np.arange(len(qs)) * 1e-12 * max(abs(hi - lo), 1e-12))
    vals = np.where(np.isfinite(vals), vals, hi).astype(np.float32)
    hm = HeightMap(mode=mode, lo=lo, hi=hi, z_extent=0.25 * extent, height_scale=height_scale,
                   values=vals, origin=(float(g.xs[0]), float(g.ys[0])),
                   spacing=(float(g.xs[1] - g.xs[0]), float(g.ys[1] - g.ys[0])),
                   quantiles=tuple(float(v) for v in qs))
    z = hm.z(vals)
    verts = np.empty((ny, nx, 3), dtype=np.float32)
    verts[..., 0] = g.xs[None, :]
    verts[..., 1] = g.ys[:, None]
    verts[..., 2] = z
    rgb = colormap(hm.t(vals))
    rgb[g.inside] = _OBSTACLE_RGB
    return SurfaceMesh(
        vertices=verts.reshape(-1, 3), colors=rgb.reshape(-1, 3), faces=_faces(nx, ny),
        height=hm, nx=nx, ny=ny,
    )


def local_surface(
    velocity_fn: Callable[[NDArray[np.floating]], NDArray[np.floating]],
    inside_fn: Callable[[NDArray[np.floating]], NDArray[np.bool_]],
    centre: tuple[float, float], half_width: float, n: int = 61,
) -> SurfaceMesh:
    """A fine close-up of log10 |v| around a point (the paper's Fig. 3), its own height
    map, for the field ``velocity_fn`` ((..., 2) float64 points -> velocities) shows."""
    cx, cy = centre
    b: Bounds = ((cx - half_width, cy - half_width), (cx + half_width, cy + half_width))
    xs = np.linspace(b[0][0], b[1][0], n)
    ys = np.linspace(b[0][1], b[1][1], n)
    pts = np.stack(np.meshgrid(xs, ys), axis=-1)
    v = np.asarray(velocity_fn(pts), dtype=np.float64)
    g = GridSample(xs=xs, ys=ys, velocity=v, speed=np.hypot(v[..., 0], v[..., 1]),
                   potential=np.zeros((n, n)), inside=inside_fn(pts))
    return build_surface(None, b, mode="log_speed", sample=g, clip_percentiles=(0.0, 100.0))


def _srgb_to_linear(rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """glTF vertex colours are linear; the colour map is sRGB (else the surface looks pale)."""
    c = rgb.astype(np.float32) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.round(lin * 255.0).astype(np.uint8)


def surface_glb(mesh: SurfaceMesh) -> bytes:
    """The mesh as GLB bytes, drawn as one triangle strip."""
    return encode_glb(mesh.vertices, mesh.colors, strip_indices(mesh.nx, mesh.ny), strip=True)


def _pad4(b: bytes, fill: bytes = b"\x00") -> bytes:
    return b + fill * (-len(b) % 4)


def encode_glb(vertices: NDArray[np.float32], colors: NDArray[np.uint8],
               faces: NDArray[np.uint32], strip: bool = False) -> bytes:
    """A minimal binary glTF 2.0: one mesh, per-vertex RGB (normalised uint8), no normals.

    Unlit (KHR_materials_unlit), so the colours are the colour map's; no normals needed.
    uint16 indices when they fit and an optional triangle strip keep the payload small.
    """
    pos = np.ascontiguousarray(vertices, dtype=np.float32)
    col = np.ascontiguousarray(np.concatenate(
        [_srgb_to_linear(colors), np.full((len(colors), 1), 255, np.uint8)], axis=1))
    use16 = len(pos) < 65536
    idx = np.ascontiguousarray(faces, dtype=np.uint16 if use16 else np.uint32)
    blobs = [pos.tobytes(), col.tobytes(), idx.tobytes()]
    offsets, buf = [], b""
    for blob in blobs:
        offsets.append(len(buf))
        buf += _pad4(blob)
    gltf = {
        "asset": {"version": "2.0", "generator": "qh-sandbox"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{
            "attributes": {"POSITION": 0, "COLOR_0": 1}, "indices": 2, "material": 0,
            "mode": 5 if strip else 4,
        }]}],
        # unlit: the colour map is the message; scene lights would wash it out
        "extensionsUsed": ["KHR_materials_unlit"],
        "materials": [{
            "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0,
                                     "roughnessFactor": 1.0},
            "extensions": {"KHR_materials_unlit": {}},
            "doubleSided": True,
        }],
        "buffers": [{"byteLength": len(buf)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": offsets[0], "byteLength": len(blobs[0]),
             "target": 34962},
            {"buffer": 0, "byteOffset": offsets[1], "byteLength": len(blobs[1]),
             "target": 34962},
            {"buffer": 0, "byteOffset": offsets[2], "byteLength": len(blobs[2]),
             "target": 34963},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
             "min": pos.min(axis=0).tolist() if len(pos) else [0, 0, 0],
             "max": pos.max(axis=0).tolist() if len(pos) else [0, 0, 0]},
            {"bufferView": 1, "componentType": 5121, "normalized": True, "count": len(col),
             "type": "VEC4"},
            {"bufferView": 2, "componentType": 5123 if use16 else 5125, "count": idx.size,
             "type": "SCALAR"},
        ],
    }
    js = _pad4(json.dumps(gltf, separators=(",", ":")).encode(), b" ")
    total = 12 + 8 + len(js) + 8 + len(buf)
    return b"".join([
        struct.pack("<III", 0x46546C67, 2, total),
        struct.pack("<II", len(js), 0x4E4F534A), js,
        struct.pack("<II", len(buf), 0x004E4942), buf,
    ])


def mask_inside(field: CompiledField, pts: NDArray[np.floating]) -> NDArray[np.bool_]:
    """True where points lie inside an obstacle body (re-exported for the layers)."""
    return inside_obstacles(field, pts)
