"""The sandbox's pure parts: grid sizing, height map, colour map, GLB encoding."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from app.sandbox.surface import (
    build_surface,
    colormap,
    encode_glb,
    grid_shape,
    local_surface,
    strip_indices,
    surface_glb,
)
from qhcore.field import compile_field, inside_obstacles, velocity
from qhcore.scene import resolve_scene


def _glb_json(glb: bytes) -> dict:
    magic, version, total = struct.unpack_from("<III", glb, 0)
    assert (magic, version, total) == (0x46546C67, 2, len(glb))
    n, kind = struct.unpack_from("<II", glb, 12)
    assert kind == 0x4E4F534A
    return json.loads(glb[20:20 + n])


def test_grid_follows_aspect() -> None:
    nx, ny = grid_shape(((-1.5, -2.0), (1.5, 1.5)), 25600)
    assert abs(nx * ny - 25600) < 400
    assert abs((3.0 / (nx - 1)) - (3.5 / (ny - 1))) < 0.002  # square-ish cells
    wide = grid_shape(((0, 0), (10, 1)), 10000)
    assert wide[0] > 5 * wide[1]


def test_strip_covers_every_cell_once() -> None:
    nx, ny = 5, 4
    s = strip_indices(nx, ny)
    tris = {tuple(sorted(s[i:i + 3])) for i in range(len(s) - 2) if len(set(s[i:i + 3])) == 3}
    assert len(tris) == 2 * (nx - 1) * (ny - 1)


def test_surface_mesh_and_glb() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    f = compile_field(scene)
    mesh = build_surface(f, scene.bounds, n_vertices=4000)
    assert mesh.vertices.shape == (mesh.nx * mesh.ny, 3)
    assert np.isfinite(mesh.vertices).all()
    z = mesh.vertices[:, 2]
    assert z.min() >= 0 and z.max() <= mesh.height.z_extent * 1.0001
    glb = surface_glb(mesh)
    doc = _glb_json(glb)
    prim = doc["meshes"][0]["primitives"][0]
    assert prim["mode"] == 5 and "COLOR_0" in prim["attributes"]
    assert doc["accessors"][0]["count"] == mesh.nx * mesh.ny
    assert "KHR_materials_unlit" in doc["extensionsUsed"]
    # the default view's update stays well under 1 MB
    assert len(surface_glb(build_surface(f, scene.bounds))) < 600_000


def test_height_scale_and_log_speed() -> None:
    scene = resolve_scene("fig4_holonomic_go_round")
    f = compile_field(scene)
    a = build_surface(f, scene.bounds, n_vertices=2000, height_scale=1.0)
    b = build_surface(f, scene.bounds, n_vertices=2000, height_scale=2.0)
    assert np.allclose(2 * a.vertices[:, 2], b.vertices[:, 2], atol=1e-5)
    s = build_surface(f, scene.bounds, n_vertices=2000, mode="log_speed")
    assert s.height.mode == "log_speed" and np.isfinite(s.vertices).all()


def test_fig3_close_up_resolves_the_saddle() -> None:
    """The inspect close-up of the paper's k_t = 1 saddle (0.0025 off the axis): the
    smallest speed of the fine grid lies off the axis, on the saddle's side."""
    scene = resolve_scene("fig3_two_obstacles_kt1")
    f = compile_field(scene)
    from app.sandbox.analysis import critical_points

    points, _ = critical_points(f, scene.bounds)
    saddle = min(points, key=lambda c: abs(c.position[0]))
    assert saddle.kind == "saddle" and 0.001 < abs(saddle.position[0]) < 0.004
    local = local_surface(lambda p: velocity(f, p), lambda p: inside_obstacles(f, p),
                          saddle.position, 0.01, n=81)
    lowest = local.vertices[np.argmin(local.vertices[:, 2])]
    assert abs(lowest[0] - saddle.position[0]) < 0.001


def test_heights_are_the_drawn_surface() -> None:
    """Objects, markers and lines stand on the surface as drawn: at the mesh's nodes the
    height map gives the nodes' heights, between them the bilinear blend."""
    scene = resolve_scene("fig4_holonomic_go_round")
    f = compile_field(scene)
    mesh = build_surface(f, scene.bounds, n_vertices=2000)
    hm = mesh.height
    nodes = mesh.vertices[:, :2].astype(np.float64)
    np.testing.assert_allclose(hm.z_at(nodes), mesh.vertices[:, 2], atol=1e-5)
    v = mesh.vertices.reshape(mesh.ny, mesh.nx, 3)
    mid = 0.25 * (v[3, 5] + v[3, 6] + v[4, 5] + v[4, 6])  # the centre of a cell
    z_mid = hm.z(np.array([0.25 * (hm.values[3, 5] + hm.values[3, 6] + hm.values[4, 5]
                                   + hm.values[4, 6])]))[0]
    assert hm.z_at(mid[None, :2].astype(np.float64))[0] == pytest.approx(z_mid, abs=1e-5)
    assert np.isnan(hm.z_at(np.array([[np.nan, 0.0]]))[0])


def test_colormap_and_plain_glb() -> None:
    rgb = colormap(np.array([0.0, 0.5, 1.0, np.nan]))
    assert rgb.dtype == np.uint8
    assert tuple(rgb[0]) == (68, 1, 84) and tuple(rgb[2]) == (253, 231, 37)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    glb = encode_glb(v, np.zeros((3, 3), np.uint8), np.array([[0, 1, 2]], np.uint32))
    assert _glb_json(glb)["meshes"][0]["primitives"][0]["mode"] == 4
    assert len(glb) % 4 == 0
