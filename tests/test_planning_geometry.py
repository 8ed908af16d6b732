"""Arc geometry (EQUATIONS §6): steering, exact sinusoid bounds, rotation and plane angle."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ccs_mj import kinematics as kin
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
    a = g.steer(p, t, q)
    if a.rho < 1e-6:  # near-straight: n = perp/|perp| carries ~eps/ρ error (planner ρ ≥ ρ_min = 1.5e-3)
        return
    end, tan = g.arc_end(p, t, a.normal, float(a.rho), float(a.length))
    assert np.allclose(end, q, atol=1e-8)
    assert np.allclose(tan, a.end_tangent, atol=1e-9)
    assert abs(a.normal @ t) < 1e-12 and abs(np.linalg.norm(a.normal) - 1) < 1e-12
    assert math.isclose(float(a.length), float(a.phi) / float(a.rho), rel_tol=1e-12)
    s1 = g.steer1(p, t, q)
    assert s1 is not None and np.allclose(s1[6], a.end_tangent) and math.isclose(s1[2], float(a.length))


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0, 2 * math.pi))
def test_sinusoid_max_is_exact(A, B, phi):
    a = np.linspace(0, phi, 20001)
    dense = float(np.max(A * np.cos(a) + B * np.sin(a)))
    exact = float(g.sinusoid_max(np.float64(A), np.float64(B), np.float64(phi)))
    assert exact >= dense - 1e-12
    assert exact <= dense + 1e-6


def test_rotation_angle_is_right_handed_about_tangent():
    t = np.array([1.0, 0, 0])
    b1 = np.array([0, 1.0, 0])
    b2 = np.array([0, 0, 1.0])  # +90 deg about +x
    assert math.isclose(float(g.rotation_angle(b1, b2, t)), math.pi / 2)
    assert math.isclose(float(g.rotation_angle(b2, b1, t)), -math.pi / 2)


@settings(max_examples=50, deadline=None)
@given(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-math.pi + 1e-6, math.pi - 1e-6))
def test_plane_angle_inverts_ideal_stylet_map(beta, gamma, theta):
    R = kin.rotation(beta, gamma)
    x_t, y_t, z_t = R[:, 0], R[:, 1], R[:, 2]
    n = math.cos(theta) * (-z_t) + math.sin(theta) * y_t  # θ from −z_t towards +y_t
    assert math.isclose(float(g.plane_angle(x_t, n)), theta, abs_tol=1e-9)
