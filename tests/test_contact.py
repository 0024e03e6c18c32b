"""Contact kinematics (issue #2): closed forms, an implicit oracle and world-frame rolling.

``U = [u1, v1, u2, v2, psi]``; body 1 is the effector, body 2 the object; ``(V, omega)`` is
the motion of body 1 relative to body 2 in the object's contact frame ``c2``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from charts import saddle, sheared_sphere
from numpy.testing import assert_allclose
from oracles import (
    ellipsoid_chart_inverse,
    ellipsoid_lowest_point,
    ellipsoid_rolling_world_rhs,
    ellipsoid_tangent_frame,
    implicit_contact_rates,
    relative_pose,
    wrap_angle,
)

from casroll import Contact, Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus

TIGHT = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000}


def _coords(surface, rng):
    """A random regular chart point of a built-in surface, away from chart poles."""
    if surface.name in ("sphere", "ellipsoid", "sheared_sphere"):
        return rng.uniform(0.4, math.pi - 0.4), rng.uniform(-math.pi, math.pi)
    if surface.name == "cylinder":
        return rng.uniform(-math.pi, math.pi), rng.uniform(-1.0, 1.0)
    if surface.name.startswith("torus"):
        return rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)
    return rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)


def _random_states(contact, n, seed):
    """``n`` random contact states with a well-conditioned relative curvature."""
    rng = np.random.default_rng(seed)
    states = []
    while len(states) < n:
        U = np.array(
            [*_coords(contact.effector, rng), *_coords(contact.obj, rng), rng.uniform(-3, 3)]
        )
        if abs(float(contact.relative_curvature_det(U))) > 0.5:
            states.append(U)
    return states


def _vec(x):
    return np.asarray(x, dtype=float).ravel()


def _textbook_torus(R, r):
    """The textbook torus chart (inward cross product), with its normal flipped."""
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    chart = ca.vertcat(
        (R + r * ca.cos(u)) * ca.cos(v), (R + r * ca.cos(u)) * ca.sin(v), r * ca.sin(u)
    )
    return Surface(chart, u, v, "torus_textbook", flip_normal=True)


PAIRS = {
    "plane/sphere": (Plane(), Sphere(0.3)),
    "torus/ellipsoid": (Torus(0.5, 0.2), Ellipsoid(0.3, 0.45, 0.6)),
    "cylinder/ellipsoid": (Cylinder(0.2), Ellipsoid(0.35, 0.25, 0.5)),
    "sphere/torus": (Sphere(0.15), Torus(0.6, 0.2)),
    "ellipsoid/ellipsoid": (Ellipsoid(0.2, 0.3, 0.4), Ellipsoid(0.5, 0.3, 0.6)),
    "flipped_torus/ellipsoid": (_textbook_torus(0.6, 0.2), Ellipsoid(0.3, 0.4, 0.5)),
    # Off-diagonal second fundamental form (L12 != 0) and metric, on either side.
    "sphere/saddle": (Sphere(0.15), saddle()),
    "saddle/sheared_sphere": (saddle(), sheared_sphere(0.3)),
}


@pytest.fixture(scope="module", params=sorted(PAIRS))
def contact(request):
    return Contact(*PAIRS[request.param], name=request.param.replace("/", "_"))


# ---------------------------------------------------------------------- closed form (61)


def test_sphere_on_plane_rolling_matches_paper_eq_61():
    rng = np.random.default_rng(61)
    for rho in (0.1, 0.35, 2.0):
        roll = Contact(Plane(), Sphere(rho)).rolling
        for _ in range(5):
            u1, v1 = rng.uniform(-1, 1, 2)
            u2, v2, psi = rng.uniform(0.3, math.pi - 0.3), *rng.uniform(-math.pi, math.pi, 2)
            wx, wy = rng.normal(size=2)
            expected = [
                rho * (wy * math.cos(psi) + wx * math.sin(psi)),
                rho * (-wy * math.sin(psi) + wx * math.cos(psi)),
                wy,
                -wx / math.sin(u2),
                -wx / math.tan(u2),
            ]
            got = _vec(roll([u1, v1, u2, v2, psi], [wx, wy]))
            assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------- implicit oracle


def test_first_order_matches_implicit_oracle(contact):
    rng = np.random.default_rng(4)
    for U in _random_states(contact, 4, seed=11):
        V = np.array([*rng.normal(size=2), 0.0])
        omega = rng.normal(size=3)
        Udot, Vz = contact.first_order(U, V, omega)
        expected, residual = implicit_contact_rates(contact, U, V, omega)
        assert_allclose(_vec(Udot), expected, rtol=1e-10, atol=1e-10)
        assert_allclose(residual, np.zeros(6), rtol=0, atol=1e-10)
        assert float(Vz) == 0.0
        # Not trivially zero: the contact moves.
        assert np.linalg.norm(expected) > 1e-3


def test_leaving_the_contact_is_reported_not_absorbed(contact):
    rng = np.random.default_rng(5)
    for U in _random_states(contact, 2, seed=12):
        V = np.array([*rng.normal(size=2), 0.7])
        omega = rng.normal(size=3)
        _, Vz = contact.first_order(U, V, omega)
        assert_allclose(float(Vz), V[2], rtol=0, atol=0)
        _, residual = implicit_contact_rates(contact, U, V, omega)
        # A normal velocity cannot be realised by moving the contact coordinates.
        assert np.linalg.norm(residual) > 0.1 * abs(V[2])


def test_rolling_is_first_order_without_slip_and_spin(contact):
    rng = np.random.default_rng(6)
    for U in _random_states(contact, 3, seed=13):
        wxy = rng.normal(size=2)
        Udot, _ = contact.first_order(U, [0, 0, 0], [*wxy, 0])
        assert_allclose(_vec(contact.rolling(U, wxy)), _vec(Udot), rtol=1e-14, atol=1e-14)


def test_rolling_from_effector_is_consistent_with_rolling(contact):
    rng = np.random.default_rng(7)
    for U in _random_states(contact, 4, seed=14):
        U1dot = rng.normal(size=2)
        omega, Udot = (_vec(x) for x in contact.rolling_from_effector(U, U1dot))
        assert omega[2] == 0.0
        assert_allclose(Udot[:2], U1dot, rtol=0, atol=1e-15)  # index-ok: one contact's
        assert_allclose(_vec(contact.rolling(U, omega[:2])), Udot, rtol=1e-12, atol=1e-12)
        expected, residual = implicit_contact_rates(contact, U, np.zeros(3), omega)
        assert_allclose(Udot, expected, rtol=1e-10, atol=1e-10)
        assert_allclose(residual, np.zeros(6), rtol=0, atol=1e-10)


def test_conforming_surfaces_have_singular_relative_curvature():
    det = Contact(Plane(), Plane()).relative_curvature_det
    assert_allclose(float(det([0.1, 0.2, -0.3, 0.4, 0.5])), 0.0, rtol=0, atol=1e-15)
    U = [1.0, 0.2, 1.3, 0.4, 0.5]
    # Two balls touching from outside are not conforming ...
    ball = Sphere(0.5)
    assert_allclose(float(Contact(ball, ball).relative_curvature_det(U)), 16.0, rtol=1e-12, atol=0)
    # ... but a ball in a spherical socket (concave: inward chart normal) of its radius is.
    socket = Surface(ball.chart, ball.u, ball.v, "socket", flip_normal=True)
    det = float(Contact(ball, socket).relative_curvature_det(U))
    assert_allclose(det, 0.0, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- world frame


def _roll_on_plane_in_world(obj, axes, U0, omega_world, t_end, n_out):
    """Integrate rigid-body rolling in the world and the contact kinematics together.

    The plane (body 1) is the world ``z = 0`` plane; ``obj`` (body 2) is an ellipsoid with
    semi-axes ``axes`` whose chart is the casroll one. Returns, per output time on
    ``[0, t_end]``, the body centre ``c``, its orientation ``R`` (world) and ``U``.
    """
    contact = Contact(Plane(), obj)
    R_rel, d_rel = relative_pose(contact, U0)  # plane (= world) in the body frame
    R0, c0 = R_rel.T, -R_rel.T @ d_rel

    t = ca.SX.sym("t")
    c, Rv, U = ca.SX.sym("c", 3), ca.SX.sym("R", 9), ca.SX.sym("U", 5)
    R = ca.reshape(Rv, 3, 3)
    w = omega_world(t)
    cdot, Rdot = ellipsoid_rolling_world_rhs(axes, c, R, w)
    # Plane relative to the object = minus the object's angular velocity, in c2.
    c2 = R @ obj.frame(U[2], U[3])  # index-ok: one contact's 5-vector
    w_rel = -c2.T @ w
    Udot = contact.rolling(U, w_rel[:2])
    x = ca.vertcat(c, Rv, U)
    grid = np.linspace(0.0, t_end, n_out)
    F = ca.integrator(
        "roll",
        "cvodes",
        {"t": t, "x": x, "ode": ca.vertcat(cdot, ca.vec(Rdot), Udot)},
        0.0,
        grid[1:],
        TIGHT,
    )
    x0 = np.concatenate([c0, R0.ravel(order="F"), U0])
    X = np.column_stack([x0, np.asarray(F(x0=x0)["xf"])])
    cs = X[0:3].T
    Rs = [X[3:12, k].reshape(3, 3, order="F") for k in range(n_out)]
    return cs, Rs, X[12:17].T


def _check_world_rolling(obj, axes, U0, omega_world, t_end=2.0, n_out=41):
    cs, Rs, Us = _roll_on_plane_in_world(obj, axes, U0, omega_world, t_end, n_out)
    uv2_world, psi_world, p_world = [], [], []
    for c, R in zip(cs, Rs, strict=True):
        x_body = _vec(ellipsoid_lowest_point(axes, ca.DM(R)))
        p_world.append(c + R @ x_body)
        u2, v2 = ellipsoid_chart_inverse(axes, x_body)
        uv2_world.append((u2, v2))
        e1, e2 = ellipsoid_tangent_frame(axes, u2, v2)
        ex = np.array([1.0, 0.0, 0.0])  # e1 of the plane chart, in the world
        psi_world.append(math.atan2(-ex @ (R @ e2), ex @ (R @ e1)))
    p_world, uv2_world = np.array(p_world), np.array(uv2_world)
    # Sanity of the world integration: R stays a rotation, the body stays on the plane.
    for R in Rs:
        assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=1e-9)
    assert_allclose(p_world[:, 2], 0.0, rtol=0, atol=1e-9)
    # Keep clear of the chart poles and make the motion non-trivial.
    assert np.all((uv2_world[:, 0] > 0.5) & (uv2_world[:, 0] < 2.6))
    assert np.ptp(uv2_world, axis=0).sum() > 0.3
    assert np.ptp(p_world[:, :2], axis=0).sum() > 0.02
    # psi initialised consistently with the definition in the world frame.
    assert_allclose(wrap_angle(psi_world[0] - U0[4]), 0.0, rtol=0, atol=1e-12)
    # The contact kinematics reproduce the world-frame traces.
    assert_allclose(Us[:, 0:2], p_world[:, 0:2], rtol=0, atol=1e-8)
    assert_allclose(Us[:, 2], uv2_world[:, 0], rtol=0, atol=1e-8)
    assert_allclose(wrap_angle(Us[:, 3] - uv2_world[:, 1]), 0.0, rtol=0, atol=1e-8)
    assert_allclose(wrap_angle(Us[:, 4] - np.array(psi_world)), 0.0, rtol=0, atol=1e-8)
    return cs


def _omega_world(t):
    return ca.vertcat(0.8 * ca.cos(1.7 * t) + 0.3, 0.6 * ca.sin(1.1 * t) - 0.4, 0)


def test_sphere_rolling_on_plane_matches_world_frame_kinematics():
    rho = 0.1
    U0 = np.array([0.2, -0.1, 1.4, 0.4, 0.7])
    cs = _check_world_rolling(Sphere(rho), (rho, rho, rho), U0, _omega_world)
    # The centre stays at height rho above the plane.
    assert_allclose(cs[:, 2], rho, rtol=0, atol=1e-10)


@pytest.mark.parametrize("U0", [[0.0, 0.0, 1.2, 0.7, -0.4], [0.3, 0.1, 1.9, -2.0, 2.5]])
def test_triaxial_ellipsoid_rolling_on_plane_matches_world_frame_kinematics(U0):
    axes = (0.12, 0.2, 0.15)
    obj = Ellipsoid(*axes)
    q = obj.evaluate(U0[2], U0[3])
    assert abs(q["G"][0, 1]) > 1e-3  # really a non-orthogonal chart point
    _check_world_rolling(obj, axes, np.array(U0), _omega_world)


# ---------------------------------------------------------------------- second order


def _trajectory(rhs, U0, times):
    """Integrate ``U' = rhs(U, t)`` (SX) to the given output times."""
    t, U = ca.SX.sym("t"), ca.SX.sym("U", 5)
    F = ca.integrator("traj", "cvodes", {"t": t, "x": U, "ode": rhs(U, t)}, 0.0, list(times), TIGHT)
    return np.asarray(F(x0=U0)["xf"]).T


def _fd_check(rate, accel, rhs, U0, t_checks, h=2e-3):
    """Five-point central difference of ``rate(U(t), t)`` against ``accel(U(t), t)``."""
    offsets = np.array([-2, -1, 1, 2]) * h
    times = np.concatenate([tc + np.concatenate([[0.0], offsets]) for tc in t_checks])
    order = np.argsort(times)
    Us = np.empty((times.size, 5))
    Us[order] = _trajectory(rhs, U0, times[order])
    for k, tc in enumerate(t_checks):
        block = Us[5 * k : 5 * k + 5]
        r = [rate(block[j], tc + off) for j, off in enumerate([0.0, *offsets])]
        fd = (r[1] - 8 * r[2] + 8 * r[3] - r[4]) / (12 * h)
        acc = accel(block[0], tc)
        assert np.linalg.norm(acc) > 1e-2
        assert_allclose(acc, fd, rtol=1e-6, atol=1e-7)


# Smooth time-varying relative motion, as components in c2 (numpy and SX versions).
def _V(t, m=np):
    return [0.05 * m.sin(2 * t), 0.03 * m.cos(3 * t) + 0.01, 0 * t]


def _Vdot(t, m=np):
    return [0.1 * m.cos(2 * t), -0.09 * m.sin(3 * t), 0 * t]


def _w(t, m=np):
    return [0.4 * m.cos(t) + 0.1, 0.3 * m.sin(1.5 * t) - 0.2, 0.2 * m.cos(0.7 * t)]


def _wdot(t, m=np):
    return [-0.4 * m.sin(t), 0.45 * m.cos(1.5 * t), -0.14 * m.sin(0.7 * t)]


SECOND_ORDER_PAIRS = ["torus/ellipsoid", "plane/sphere", "ellipsoid/ellipsoid", "sphere/saddle"]


@pytest.mark.parametrize("pair", SECOND_ORDER_PAIRS)
def test_second_order_matches_finite_difference(pair):
    contact = Contact(*PAIRS[pair])
    U0 = _random_states(contact, 1, seed=21)[0]
    f1, f2 = contact.first_order, contact.second_order

    def rhs(U, t):
        return f1(U, ca.vertcat(*_V(t, ca)), ca.vertcat(*_w(t, ca)))[0]

    def rate(U, t):
        return _vec(f1(U, _V(t), _w(t))[0])

    def accel(U, t):
        return _vec(f2(U, _V(t), _w(t), _Vdot(t), _wdot(t)))

    _fd_check(rate, accel, rhs, U0, t_checks=[0.3, 0.8])


@pytest.mark.parametrize("pair", SECOND_ORDER_PAIRS)
def test_rolling_second_order_matches_finite_difference(pair):
    contact = Contact(*PAIRS[pair])
    U0 = _random_states(contact, 1, seed=22)[0]
    f1, f2 = contact.rolling, contact.rolling_second_order

    def rhs(U, t):
        return f1(U, ca.vertcat(*_w(t, ca)[:2]))

    def rate(U, t):
        return _vec(f1(U, _w(t)[:2]))

    def accel(U, t):
        return _vec(f2(U, _w(t)[:2], _wdot(t)[:2]))

    _fd_check(rate, accel, rhs, U0, t_checks=[0.3, 0.8])


# ---------------------------------------------------------------------- API


def test_contact_rejects_non_surfaces():
    with pytest.raises(ValueError, match=r"obj must be a casroll Surface"):
        Contact(Plane(), 3.0)
    with pytest.raises(ValueError, match=r"effector must be a casroll Surface"):
        Contact("plane", Sphere(1.0))


def test_contact_rejects_a_name_casadi_cannot_use():
    with pytest.raises(ValueError, match=r"name"):
        Contact(Plane(), Sphere(1.0), name="plane-sphere")


def test_contact_function_names_and_signatures():
    c = Contact(Plane(), Sphere(1.0), name="c1")
    expected = {
        "first_order": (["U", "V", "omega"], ["Udot", "Vz"]),
        "rolling": (["U", "omega_xy"], ["Udot"]),
        "rolling_from_effector": (["U", "U1dot"], ["omega", "Udot"]),
        "second_order": (["U", "V", "omega", "Vdot", "omegadot"], ["Uddot"]),
        "rolling_second_order": (["U", "omega_xy", "omegadot_xy"], ["Uddot"]),
        "relative_curvature_det": (["U"], ["det"]),
    }
    for attr, (ins, outs) in expected.items():
        fun = getattr(c, attr)
        assert fun.name() == f"c1_{attr}"
        assert fun.name_in() == ins, attr
        assert fun.name_out() == outs, attr
    assert c.first_order(U=[0, 0, 1, 0, 0], V=[0, 0, 0], omega=[0, 0, 0])["Udot"].shape == (
        5,
        1,
    )
