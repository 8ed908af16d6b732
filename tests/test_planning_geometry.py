"""Arc geometry (EQUATIONS §6): steering, exact sinusoid bounds, rotation and plane angle."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ccs_mj.needle import kinematics as kin
from ccs_mj.planning import geometry as g

finite = st.floats(-1.0, 1.0)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@settings(max_examples=60, deadline=None)
@given(st.tuples(finite, finite, finite), st.tuples(st.floats(5, 100), st.floats(-30, 30), st.floats(-30, 30)))
def test_steer_passes_through_target_with_consistent_fields(tv, dv):
    t = _unit(np.array(tv) + np.array([2.0, 0, 0]))
    p = np.array([1.0, 2.0, -3.0])
    q = p + np.array(dv)
    a = g.steer(p.tolist(), t.tolist(), q.tolist())
    if a is None:
        assert np.linalg.norm(np.cross(t, q - p)) <= 1e-12
        return
    rho, phi, L, td, n, b, tq = a
    n, b, tq = np.array(n), np.array(b), np.array(tq)
    if rho < 1e-4:  # near-straight: n = perp/|perp| carries ~eps |d|/|perp| error (planner ρ ≥ ρ_min = 1.5e-3)
        return
    end, tan = g.arc_end(p, t, n, rho, L)
    assert np.allclose(end, q, atol=1e-8)
    assert np.allclose(tan, tq, atol=1e-9)
    assert abs(n @ t) < 1e-12 and abs(np.linalg.norm(n) - 1) < 1e-12
    assert np.allclose(b, np.cross(t, n), atol=1e-15)
    assert math.isclose(L, phi / rho, rel_tol=1e-12)
    assert math.isclose(td, float(t @ (q - p)), rel_tol=1e-12, abs_tol=1e-12)
    # closed form: the circle through p tangent to t has radius |d|²/(2|t × d|) and centre p + n/ρ
    d = q - p
    assert math.isclose(1 / rho, (d @ d) / (2 * np.linalg.norm(np.cross(t, d))), rel_tol=1e-12)
    assert math.isclose(np.linalg.norm(q - (p + n / rho)), 1 / rho, rel_tol=1e-9)


def test_steer_float_path_equals_array_path():
    # one formula: N arcs on arrays (numpy) give exactly the N per-arc results on floats (math)
    rng = np.random.default_rng(2)
    P = rng.uniform(-20, 20, (300, 3))
    T = np.column_stack([np.ones(300), rng.uniform(-0.6, 0.6, (300, 2))])
    T /= np.linalg.norm(T, axis=1)[:, None]
    q = np.array([60.0, 5.0, -4.0])
    T[7] = _unit(q - P[7])  # a straight one: None as floats, ρ ≈ 0 as arrays
    rho, phi, L, td, n, b, tq = g.steer(P.T, T.T, q, np)
    assert rho[7] < 1e-15 and g.steer(P[7].tolist(), T[7].tolist(), q.tolist()) is None
    for i in range(300):
        if i == 7:
            continue
        one = g.steer(P[i].tolist(), T[i].tolist(), q.tolist())
        assert (one[0], one[3]) == (rho[i], td[i])
        assert math.isclose(one[1], phi[i], rel_tol=1e-15) and math.isclose(one[2], L[i], rel_tol=1e-15)  # atan2
        for got, want in zip(one[4:], (n, b, tq), strict=True):
            assert got == tuple(c[i] for c in want)


def test_rotation_angle_float_path_equals_array_path():
    rng = np.random.default_rng(3)
    t = _unit(rng.normal(size=3))
    b1, b2 = rng.normal(size=(2, 40, 3))
    want = np.arctan2(np.cross(b1, b2) @ t, np.sum(b1 * b2, axis=1))
    got = g.rotation_angle(b1.T, b2.T, t, np)
    np.testing.assert_allclose(got, want, atol=1e-15)
    for i in range(40):
        assert math.isclose(g.rotation_angle(b1[i].tolist(), b2[i].tolist(), t.tolist()), got[i], abs_tol=1e-15)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0, 2 * math.pi))
def test_sinusoid_max_is_exact(A, B, phi):
    a = np.linspace(0, phi, 20001)
    dense = float(np.max(A * np.cos(a) + B * np.sin(a)))
    exact = float(g.sinusoid_max(np.float64(A), np.float64(B), phi))
    assert exact >= dense - 1e-12
    assert exact <= dense + 1e-6
    assert exact == float(g.sinusoid_max(np.array([A]), np.array([B]), np.array([phi]))[0])  # float φ = array φ


def test_rotation_angle_is_right_handed_about_tangent():
    t = np.array([1.0, 0, 0])
    b1 = np.array([0, 1.0, 0])
    b2 = np.array([0, 0, 1.0])  # +90 deg about +x
    assert math.isclose(g.rotation_angle(b1, b2, t), math.pi / 2)
    assert math.isclose(g.rotation_angle(b2, b1, t), -math.pi / 2)


@settings(max_examples=50, deadline=None)
@given(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-math.pi + 1e-6, math.pi - 1e-6))
def test_plane_angle_inverts_ideal_stylet_map(beta, gamma, theta):
    R = kin.rotation(beta, gamma)
    x_t, y_t, z_t = R[:, 0], R[:, 1], R[:, 2]
    n = math.cos(theta) * (-z_t) + math.sin(theta) * y_t  # θ from −z_t towards +y_t
    assert math.isclose(float(g.plane_angle(x_t, n)), theta, abs_tol=1e-9)


def test_segment_checker_and_render_evaluate_the_one_arc_formula():
    # Segment.point/tangent, the checker's resampling and the render polyline all give the circle
    from ccs_mj.planning.checker import _resample
    from ccs_mj.planning.result import Segment
    from ccs_mj.render.paths import arc_points

    p, t, q = np.array([1.0, 2.0, -3.0]), _unit([1.0, 0.2, -0.1]), np.array([80.0, 20.0, 5.0])
    rho, phi, L, _td, n, _b, tq = g.steer(p.tolist(), t.tolist(), q.tolist())
    n, tq = np.array(n), np.array(tq)
    seg = Segment(p, t, q, tq, n, rho, float(g.plane_angle(t, n)), L)
    s = np.linspace(0.0, L, 41)
    c = p + n / rho  # centre; p(s) = c + (sin ρs t − cos ρs n)/ρ
    circle = c + (np.sin(rho * s)[:, None] * t - np.cos(rho * s)[:, None] * n) / rho
    np.testing.assert_allclose(seg.point(s), circle, atol=1e-10)
    np.testing.assert_allclose(seg.point(L), q, atol=1e-9)
    np.testing.assert_allclose(seg.tangent(L), tq, atol=1e-12)
    assert seg.point(3.0).shape == (3,) and seg.point(s).shape == (41, 3)
    pts, tans = _resample(p, t, n, rho, L, L / 40)
    np.testing.assert_allclose(pts, seg.point(s), atol=1e-12)
    np.testing.assert_allclose(tans, seg.tangent(s), atol=1e-15)
    np.testing.assert_allclose(arc_points(p, t, q, rho, L, L / 40), seg.point(s), atol=1e-12)
