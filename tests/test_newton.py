"""qhcore._newton: the complex Newton step and the scene's field in complex form."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qhcore import _newton as nw
from qhcore.field import CompiledField, compile_field, jacobian, singular_points, velocity
from qhcore.scene import parse_scene, resolve_scene

finite = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=200)
@given(vx=finite, vy=finite, ar=finite, ai=finite, br=finite, bi=finite)
def test_the_step_solves_j_d_equals_minus_v(vx: float, vy: float, ar: float, ai: float,
                                            br: float, bi: float) -> None:
    alpha, beta = np.array([complex(ar, ai)]), np.array([complex(br, bi)])
    v = np.array([complex(vx, vy)])
    jac = nw.jacobian_matrix(alpha, beta)[0]
    d = nw.newton_step(v, alpha, beta)[0]
    det = abs(alpha[0]) ** 2 - abs(beta[0]) ** 2
    assert np.linalg.det(jac) == pytest.approx(det, rel=1e-9, abs=1e-9)
    if abs(det) < 1e-6 * (abs(alpha[0]) + abs(beta[0])) ** 2 or abs(det) < 1e-9:
        return  # (nearly) singular: no meaningful step to compare
    expected = np.linalg.solve(jac, [-vx, -vy])
    np.testing.assert_allclose([d.real, d.imag], expected, rtol=1e-6,
                               atol=1e-9 * np.abs(expected).max())


def test_a_singular_jacobian_gives_no_step_and_real_alpha_is_read_as_complex() -> None:
    v = np.array([1.0 + 1j, 2.0 - 1j])
    assert np.all(nw.newton_step(v, np.array([1.0 + 0j, 0j]), np.array([1.0 + 0j, 0j])) == 0)
    alpha, beta = np.array([-2.0, 0.5]), np.array([0.3 - 1j, 0.1j])
    np.testing.assert_array_equal(nw.newton_step(v, alpha, beta),
                                  nw.newton_step(v, alpha + 0j, beta))


def test_stable_means_trace_negative_and_determinant_positive() -> None:
    assert nw.is_stable(-1.0 + 0j, 0.5 + 0j)  # a stable node
    assert not nw.is_stable(-1.0 + 0j, 2.0 + 0j)  # a saddle
    assert not nw.is_stable(1.0 + 0j, 0j)  # an unstable node


def scene_with_everything() -> CompiledField:
    return compile_field(parse_scene({
        "name": "all", "bounds": [[-2, -2], [2, 2]],
        "field": {"k_t": 0.7, "uniform_speed": 0.2, "uniform_angle_deg": 30},
        "goal": {"position": [0.3, 1.2], "k": 3.0},
        "obstacles": [{"position": [-0.4, 0.0], "q": 0.3},
                      {"position": [0.5, -0.2], "q": 0.2, "circulation": -1}],
        "human": {"position": [-1.0, 1.0], "follow_distance": 0.6, "safety_distance": 0.3}}))


def test_newton_gives_the_field_and_steps_towards_its_zeros() -> None:
    """v is the field's; near a zero one step lands quadratically closer; ``near`` is the
    distance to the nearest singular point; the scales are positive."""
    field = scene_with_everything()
    h = nw.holo(field, 3.0)
    rng = np.random.default_rng(5)
    p = rng.uniform(-1.8, 1.8, (200, 2))
    z = p[:, 0] + 1j * p[:, 1]
    v, _, scale, near, kscale = nw.newton(field, h, z, with_k=True)
    ref = velocity(field, p)
    np.testing.assert_allclose(np.stack((v.real, v.imag), -1), ref, rtol=1e-12, atol=1e-12)
    sing = singular_points(field)
    np.testing.assert_allclose(near, np.hypot(*(p[:, None] - sing[None]).transpose(2, 0, 1))
                               .min(axis=1), rtol=1e-12)
    assert kscale is not None and np.all(scale > 0) and np.all(kscale > 0)
    # Quadratic convergence from 1e-3 off a zero of the field.
    from qhcore.critical import find_critical_points

    cps = find_critical_points(field, ((-2, -2), (2, 2)))
    assert len(cps) >= 2
    for cp in cps:
        z0 = complex(*cp.position) + 1e-3 * (1 + 1j)
        v0, d0, _, _, _ = nw.newton(field, h, np.array([z0]))
        v1, _, _, _, _ = nw.newton(field, h, z0 + d0)
        assert abs(v1[0]) < 1e-2 * abs(v0[0])


def test_a_field_without_singular_points_steps_by_minus_j_inverse_v() -> None:
    field = compile_field(parse_scene({"name": "g", "bounds": [[-1, -1], [1, 1]],
                                       "field": {"uniform_speed": 0.3},
                                       "goal": {"position": [0.2, 0.1], "k": 2.0}}))
    h = nw.holo(field)
    p = np.array([[0.5, -0.4], [-0.7, 0.2]])
    _, delta, _, near, _ = nw.newton(field, h, p[:, 0] + 1j * p[:, 1])
    assert np.all(np.isinf(near))
    for i in range(2):
        d = np.linalg.solve(jacobian(field, p[i:i + 1])[0], -velocity(field, p[i]))
        np.testing.assert_allclose([delta[i].real, delta[i].imag], d, rtol=1e-10)


def test_holo_at_another_k_t_is_holo_of_that_field() -> None:
    field = compile_field(resolve_scene("fig4_holonomic_go_round"))
    base = nw.holo(field, 2.0)
    other = field.with_(k_t=1.3)
    a, b = nw.holo_at_k_t(base, other, 2.0), nw.holo(other, 2.0)
    for name in ("z", "a", "abs_a", "sing", "rounding"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.w0 == b.w0


def test_coincident_poles_merge_and_cancelling_ones_vanish() -> None:
    z = np.array([0j, 1e-20 + 0j, 1 + 1j, 1 + 1j])
    a = np.array([1.0 + 0j, 2.0 + 0j, 0.5 + 0j, -0.5 + 0j])
    zm, am = nw.merged_poles(z, a, 1.0)
    assert zm.size == 1 and am[0] == 3.0 and abs(zm[0]) < 1e-19
    zs, as_ = nw.merged_poles(z[:1], a[:1], 1.0)
    assert zs.size == as_.size == 1
