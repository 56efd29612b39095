"""qhcore._seeds: Newton's seeds from a sampled grid (sign changes and local minima)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from qhcore._seeds import grid_seeds, local_min_seeds, sign_change_seeds, thin


def linear_grid(x0: float, y0: float, n: int = 9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs = ys = np.linspace(-1.0, 1.0, n)
    gx, gy = np.meshgrid(xs, ys)
    return xs, ys, np.stack((gx - x0, gy - y0), axis=-1)


@settings(max_examples=100)
@given(x0=st.floats(-0.99, 0.99), y0=st.floats(-0.99, 0.99))
def test_a_zero_inside_a_cell_seeds_that_cell(x0: float, y0: float) -> None:
    xs, ys, v = linear_grid(x0, y0)
    seeds = sign_change_seeds(xs, ys, v)
    cell = xs[1] - xs[0]
    assert len(seeds) >= 1
    assert np.all(np.abs(seeds - [x0, y0]).max(axis=1) <= cell / 2 + 1e-12)


def test_a_zero_beyond_the_grid_seeds_nothing() -> None:
    xs, ys, v = linear_grid(1.5, 0.0)
    assert grid_seeds(xs, ys, v).shape == (0, 2)


def test_two_roots_in_one_cell_show_as_a_local_minimum() -> None:
    xs = ys = np.linspace(-1.0, 1.0, 9)
    gx, gy = np.meshgrid(xs, ys)
    # v = ((x - 0.01)^2 - 1e-6, y): two zeros 0.002 apart, no sign change of v_x between
    # any two nodes; |v| is smallest at the node (0, 0).
    v = np.stack(((gx - 0.01) ** 2 - 1e-6, gy), axis=-1)
    assert local_min_seeds(xs, ys, v).tolist() == [[0.0, 0.0]]


def test_no_node_on_the_edge_is_a_local_minimum() -> None:
    rng = np.random.default_rng(2)
    ring = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], bool)
    for _ in range(200):
        ny, nx = rng.integers(2, 9, 2)
        v = rng.standard_normal((ny, nx, 2)).astype(rng.choice([np.float32, np.float64]))
        xs, ys = np.arange(nx, dtype=float), np.arange(ny, dtype=float)
        seeds = local_min_seeds(xs, ys, v)
        assert np.all((seeds[:, 0] > 0) & (seeds[:, 0] < nx - 1))
        assert np.all((seeds[:, 1] > 0) & (seeds[:, 1] < ny - 1))
        # The rule the robot's view used (minimum_filter's "nearest" edges, no explicit
        # drop) gives the same nodes: an edge node is its own mirrored neighbour.
        sp2 = v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]
        jy, jx = np.nonzero(sp2 < ndimage.minimum_filter(sp2, footprint=ring, mode="nearest"))
        assert seeds.tolist() == np.stack((xs[jx], ys[jy]), -1).tolist()


def test_float32_grids_give_float64_seeds_and_thin_keeps_the_last_index() -> None:
    xs, ys, v = linear_grid(0.1, -0.3)
    assert grid_seeds(xs.astype(np.float32), ys.astype(np.float32),
                      v.astype(np.float32)).dtype == np.float64
    assert thin(10, 4).tolist() == [0, 4, 8, 9] and thin(9, 4).tolist() == [0, 4, 8]
