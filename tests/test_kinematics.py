"""Tip model (eq. 6-8) against closed forms and EQUATIONS.md §1, §7."""

import math

import numpy as np
import pytest

from ccs_mj.needle import kinematics as kin

K = 3e-3  # mm^-2, Table 1


def _run_exact(q0, vx, T, n):
    q = np.array(q0, float)
    path = [q.copy()]
    for _ in range(n):
        q = kin.exact_step(q, vx, K, T / n)
        path.append(q.copy())
    return np.array(path)


def _circle_fit_radius(p):
    """Radius of the least-squares circle through 3-D points (plane fitted first)."""
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c)
    u, w = vt[0], vt[1]
    a, b = (p - c) @ u, (p - c) @ w
    A = np.column_stack([a, b, np.ones_like(a)])
    sol, *_ = np.linalg.lstsq(A, a**2 + b**2, rcond=None)
    return np.sqrt(sol[2] + (sol[0] / 2) ** 2 + (sol[1] / 2) ** 2), np.abs((p - c) @ vt[2]).max()


def test_pure_pitch_is_planar_circle_of_radius_one_over_k_delta():
    delta = 4.0
    path = _run_exact([0, 0, 0, 0, 0, delta, 0], 1.0, 100.0, 200)
    r, off_plane = _circle_fit_radius(path[:, :3])
    assert r == pytest.approx(1 / (K * delta), rel=1e-9)
    assert off_plane < 1e-9
    # closed form: bending toward -z_t, i.e. -z at beta = 0
    s = 100.0
    R = 1 / (K * delta)
    np.testing.assert_allclose(path[-1, :3], [R * np.sin(s / R), 0, -R * (1 - np.cos(s / R))], atol=1e-9)


def test_pure_yaw_at_beta_zero_is_horizontal_circle():
    delta = 2.5
    path = _run_exact([0, 0, 0, 0, 0, 0, delta], 1.0, 150.0, 300)
    R = 1 / (K * delta)
    s = 150.0
    np.testing.assert_allclose(path[-1, :3], [R * np.sin(s / R), R * (1 - np.cos(s / R)), 0], atol=1e-9)


def test_general_offsets_match_true_curvature_and_helix():
    # pure yaw offset at beta0 != 0: helix with curvature k d_off cos(beta), torsion -k d_off sin(beta)
    d_off, beta0 = 3.0, 0.3
    q0 = [0, 0, 0, beta0, 0, 0, d_off]
    path = _run_exact(q0, 1.0, 60.0, 600)
    p = path[:, :3]
    h = 0.1
    d1 = np.gradient(p, h, axis=0, edge_order=2)
    d2 = np.gradient(d1, h, axis=0, edge_order=2)
    kappa = np.linalg.norm(np.cross(d1, d2), axis=1) / np.linalg.norm(d1, axis=1) ** 3
    np.testing.assert_allclose(kappa[5:-5], K * d_off * np.cos(beta0), rtol=1e-5)
    np.testing.assert_allclose(kin.curvature_true(path, K), K * d_off * np.cos(beta0), rtol=1e-12)
    # torsion
    d3 = np.gradient(d2, h, axis=0, edge_order=2)
    c12 = np.cross(d1, d2)
    tau = np.einsum("ij,ij->i", c12, d3) / np.einsum("ij,ij->i", c12, c12)
    np.testing.assert_allclose(tau[10:-10], -K * d_off * np.sin(beta0), rtol=1e-3)
    # general mix: curvature from the sheet's formula
    q0 = np.array([0, 0, 0, 0.2, -0.1, 1.5, 2.0])
    rates = kin.tip_rates(q0, np.array([1.0, 0, 0]), K)
    t = kin.tangent(q0[3], q0[4])
    eps = 1e-6
    t2 = kin.tangent(q0[3] + eps * rates[3], q0[4] + eps * rates[4])
    assert np.linalg.norm((t2 - t) / eps) == pytest.approx(kin.curvature_true(q0, K), rel=1e-5)


def test_speed_is_insertion_velocity():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (50, 7))
    v = rng.uniform(-1, 1, (50, 3))
    qd = kin.tip_rates(q, v, K)
    np.testing.assert_allclose(np.linalg.norm(qd[:, :3], axis=1), np.abs(v[:, 0]), rtol=1e-12)


def test_rk4_is_fourth_order_and_agrees_with_exact():
    q0 = np.array([0, 0, 0, 0.1, 0.2, 2.0, -3.0])
    v = np.array([1.0, 0.0, 0.0])
    T = 20.0
    ref = _run_exact(q0, 1.0, T, 1)[-1]
    errs = []
    for n in (5, 10, 20, 40):
        q = q0.copy()
        for _ in range(n):
            q = kin.rk4_step(q, v, K, T / n)
        errs.append(np.linalg.norm(q - ref))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), orders
    assert errs[-1] < 1e-8


def test_exact_step_is_step_size_independent():
    q0 = np.array([1, 2, 3, -0.2, 0.4, -1.0, 2.0])
    one = _run_exact(q0, 0.7, 30.0, 1)[-1]
    many = _run_exact(q0, 0.7, 30.0, 3000)[-1]
    np.testing.assert_allclose(one, many, atol=1e-10)


def test_ramped_offsets_rk4_converges():
    q0 = np.array([0, 0, 0, 0, 0, 0.0, 0.0])
    v = np.array([[1.0, 0.05, -0.03]] * 10)
    a = kin.integrate(q0, v, K, 1.0, substeps=4)[-1]
    b = kin.integrate(q0, v, K, 1.0, substeps=64)[-1]
    assert np.linalg.norm(a - b) < 1e-9


def test_joint_map_round_trip_and_rates():
    rng = np.random.default_rng(1)
    delta = rng.uniform(0.1, 8, 100)
    theta = rng.uniform(-np.pi, np.pi, 100)
    d_in, d_off = kin.offsets_from_joints(delta, theta)
    d2, t2 = kin.joints_from_offsets(d_in, d_off)
    np.testing.assert_allclose(d2, delta, rtol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (t2 - theta))), 0, atol=1e-12)
    dd, dt = rng.normal(size=100), rng.normal(size=100)
    wy, wz = kin.offset_rates(delta, theta, dd, dt)
    dd2, dt2 = kin.joint_rates(d_in, d_off, wy, wz)
    np.testing.assert_allclose(dd2, dd, atol=1e-10)
    np.testing.assert_allclose(dt2, dt, atol=1e-10)
    # numerical derivative of the map
    h = 1e-6
    d_p, t_p = kin.joints_from_offsets(d_in + h * wy, d_off + h * wz)
    np.testing.assert_allclose((d_p - d2) / h, dd, atol=1e-4)
    # singular point: finite, theta rate zero
    dd0, dt0 = kin.joint_rates(0.0, 0.0, 0.3, 0.4)
    assert dd0 == pytest.approx(0.5) and dt0 == 0.0


def test_rotation_columns_and_angles_round_trip():
    rng = np.random.default_rng(2)
    b, g = rng.uniform(-1.2, 1.2, 20), rng.uniform(-3, 3, 20)
    R = kin.rotation(b, g)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(R[..., :, 0], kin.tangent(b, g), atol=1e-12)
    np.testing.assert_allclose(R[..., 2, 1], 0.0, atol=1e-15)  # y_t horizontal
    b2, g2 = kin.angles_from_tangent(kin.tangent(b, g))
    np.testing.assert_allclose(b2, b, atol=1e-12)
    np.testing.assert_allclose(g2, g, atol=1e-12)


def test_sinc_integrals_closed_form_float_and_array_paths_agree():
    # ∫₀ʰ (cos, sin)(c0 + w t) dt: closed form (w ≠ 0), h (cos, sin) c0 (w = 0); floats (math) = arrays (numpy)
    rng = np.random.default_rng(0)
    c0, h = rng.uniform(-3, 3, 300), rng.uniform(0.1, 40, 300)
    w = np.concatenate([rng.uniform(-0.05, 0.05, 200), [0.0] * 50, 10 ** rng.uniform(-14, -7, 50)])
    ci, si = kin._sinc_int(c0, w, h)
    safe = np.where(w == 0, 1.0, w)
    want_c = np.where(w == 0, h * np.cos(c0), (np.sin(c0 + w * h) - np.sin(c0)) / safe)
    want_s = np.where(w == 0, h * np.sin(c0), (np.cos(c0) - np.cos(c0 + w * h)) / safe)
    big = np.abs(w * h) > 1e-4  # the closed form cancels for small wh; there compare with the limit
    np.testing.assert_allclose(ci[big], want_c[big], atol=1e-10)
    np.testing.assert_allclose(si[big], want_s[big], atol=1e-10)
    np.testing.assert_allclose(ci[~big], (h * np.cos(c0 + 0.5 * w * h))[~big], atol=1e-12)
    scalar = np.array([kin._sinc_int(float(a), float(b), float(c), math) for a, b, c in zip(c0, w, h, strict=True)])
    np.testing.assert_allclose(scalar[:, 0], ci, rtol=0, atol=1e-13)
    np.testing.assert_allclose(scalar[:, 1], si, rtol=0, atol=1e-13)


def test_rk4_on_floats_is_rk4_on_arrays_bit_for_bit():
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.uniform(-3, 3, 7) * [30, 30, 30, 0.3, 0.3, 2, 2]
        v = (float(rng.uniform(0, 3)), float(rng.normal()), float(rng.normal()))
        k, dt = float(rng.uniform(1e-3, 5e-3)), float(rng.uniform(0.001, 0.5))
        a = kin.rk4_step(q, np.array(v), k, dt)
        b = kin.rk4_step_floats(q.tolist(), v, k, dt)
        assert a.tolist() == b
