"""The ball between two moving plates: casroll's model against the closed form.

Plate 1 touches the ball (radius r) on its +y side, plate 2 on its -y side (the paper's
set-up, ``casroll.scenario.tasks``). The plates slide along world z by ``z1(t)`` and ``z2(t)``
without turning. Rolling without slip at both contacts gives, for the centre velocity
``v`` and the angular velocity ``w``::

    v + w x ( r e_y) = z1' e_z,     v + w x (-r e_y) = z2' e_z
    =>  v = (z1' + z2') / 2 e_z,    w = (z1' - z2') / (2 r) e_x

so the centre follows the plates' mean and the ball turns about +x by
``(dz1 - dz2) / (2 r)``. (With plate 1 on the -y side instead, the same motion is a turn
by ``-(dz1 - dz2) / (2 r)`` about +x: the sign is that of the side plate 1 is on.) The
contact points: on plate 1 the contact slides by ``(dz2 - dz1) / 2`` along z (plate 1's
chart v axis); on the ball ``u2 = pi/2 + theta`` and ``u4 = pi/2 - theta``.

Forces (Newton-Euler of the ball, I = 2/5 m r^2): with ``a = (z1'' + z2'') / 2`` and
``alpha = (z1'' - z2'') / (2 r)`` the vertical forces of the plates on the ball are
``F1z + F2z = m (a + g)`` and ``r (F1z - F2z) = I alpha``; the squeeze (normal force)
and the twist about the y axis are free (casroll's two spare inputs).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

import casroll as cr
from casroll.scenario.tasks import EQUATOR_U, START_X2

R, M, G = 0.1, 2.0, 9.81


def plates(t):
    """``(z, z', z'')`` of both plates at time t: (2,) each [m, m/s, m/s^2]."""
    w1, w2 = 2 * np.pi, 3 * np.pi
    z = np.array([0.05 * np.sin(w1 * t), -0.03 * np.sin(w2 * t) + 0.01 * t])
    zd = np.array([0.05 * w1 * np.cos(w1 * t), -0.03 * w2 * np.cos(w2 * t) + 0.01])
    zdd = np.array([-0.05 * w1**2 * np.sin(w1 * t), 0.03 * w2**2 * np.sin(w2 * t)])
    return z, zd, zdd


@pytest.fixture(scope="module")
def system():
    return cr.paper_system(radius=R, object_mass=M)


def nu_for(system, q, U, zd):
    """The independent velocities that move the plates by ``zd`` (12 rows, 10 unknowns)."""
    S1 = np.array(system.S1(q, U))
    rows = np.r_[0:6, 12:18]
    b = np.zeros(12)
    b[2], b[8] = zd
    nu, *_ = np.linalg.lstsq(S1[rows], b, rcond=None)
    assert np.abs(S1[rows] @ nu - b).max() < 1e-12  # the plate motion is a rolling motion
    return nu


def test_ball_between_moving_plates_follows_the_closed_form(system):
    x0 = system.consistent_state(START_X2, np.zeros(3), EQUATOR_U[:5], EQUATOR_U[5:])
    X = system.layout.x
    q, U = x0[X["q"]].copy(), x0[X["U"]].copy()

    def rate(t, q, U):
        nu = nu_for(system, q, U, plates(t)[1])
        return np.array(system.S1(q, U)) @ nu, np.array(system.S2(q, U)) @ nu

    T, h = 0.8, 2e-3
    for k in range(int(round(T / h))):  # RK4 on (q, U)
        t = k * h
        k1 = rate(t, q, U)
        k2 = rate(t + h / 2, q + h / 2 * k1[0], U + h / 2 * k1[1])
        k3 = rate(t + h / 2, q + h / 2 * k2[0], U + h / 2 * k2[1])
        k4 = rate(t + h, q + h * k3[0], U + h * k3[1])
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        U = U + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    (dz1, dz2), _, _ = plates(T)
    theta = (dz1 - dz2) / (2 * R)
    assert abs(theta) > 0.1  # a real turn, not a round-off
    Q, Uv = system.layout.q, system.layout.U
    assert_allclose(q[Q["X2"]], np.array(START_X2) + [0, 0, (dz1 + dz2) / 2], atol=1e-9)
    assert_allclose(q[Q["Phi2"]], [theta, 0, 0], atol=1e-9)  # about +x, plate 1 on +y
    p1, p3 = X.indices(["x1", "y1", "z1"]), X.indices(["x3", "y3", "z3"])
    assert_allclose(q[p1], x0[p1] + [0, 0, dz1], atol=1e-9)  # the plates as prescribed
    assert_allclose(q[p3], x0[p3] + [0, 0, dz2], atol=1e-9)
    assert_allclose(U[Uv["U1"]], [0.0, (dz2 - dz1) / 2], atol=1e-9)  # on plate 1 (v = world z)
    assert_allclose(U[Uv["U2"]], [np.pi / 2 + theta, np.pi / 2], atol=1e-9)
    assert_allclose(U[Uv["U4"]], [np.pi / 2 - theta, -np.pi / 2], atol=1e-9)
    assert system.consistency(np.concatenate([q, U, np.zeros(10)]))["gap"] < 1e-9


@pytest.mark.parametrize("t", [0.13, 0.41])
def test_ball_between_moving_plates_forces_follow_newton_euler(system, t):
    """casroll's contact forces for the plates' motion against the ball's Newton-Euler."""
    x0 = system.consistent_state(START_X2, np.zeros(3), EQUATOR_U[:5], EQUATOR_U[5:])
    _, zd, zdd = plates(t)
    x = x0.copy()
    X = system.layout.x
    x[X["nu"]] = nu_for(system, x0[X["q"]], x0[X["U"]], zd)
    tau = ca.SX.sym("tau", 12)
    lam, qdd = system.contact_forces(x, tau)
    # Arm forces that give the plates their accelerations, squeeze with 40 N and no twist.
    Lam = system.layout.lam
    fn1, twist = -lam[Lam.index("F1z")], lam[Lam.index("M1z")]
    rows = ca.vertcat(qdd[2], qdd[14], qdd[[0, 1, 3, 4, 5, 12, 13, 15, 16, 17]], fn1, twist)
    rhs = np.r_[zdd, np.zeros(10), 40.0, 0.0]
    A = np.array(ca.Function("A", [tau], [ca.jacobian(rows, tau)])(0))
    b0 = np.array(ca.Function("b", [tau], [rows])(0)).ravel()
    sol, *_ = np.linalg.lstsq(A, rhs - b0, rcond=None)
    assert np.abs(A @ sol + b0 - rhs).max() < 1e-9  # consistent: 14 conditions of rank 12
    lam_n, qdd_n = (np.array(v).ravel() for v in system.contact_forces(x, sol))
    a, alpha = (zdd[0] + zdd[1]) / 2, (zdd[0] - zdd[1]) / (2 * R)
    assert_allclose(qdd_n[8], a, atol=1e-9)  # the centre follows the plates' mean
    assert_allclose(qdd_n[9], alpha, atol=1e-9)  # and turns about x
    # World forces on the ball: contact frames at the equator (casroll.scenario.tasks): on the
    # object e1 = -z, n = +y (contact 1) and n = -y (contact 2).
    F1z, F2z = -lam_n[0], -lam_n[4]
    assert_allclose(F1z + F2z, M * (a + G), rtol=1e-10)
    assert_allclose(R * (F1z - F2z), 0.4 * M * R**2 * alpha, rtol=1e-10, atol=1e-12)
    assert_allclose(-lam_n[[2, 6]], [40.0, 40.0], rtol=1e-10)  # the squeeze, both sides
    assert_allclose(lam_n[[1, 5]], 0.0, atol=1e-9)  # nothing along x
    assert_allclose(lam_n[[3, 7]], 0.0, atol=1e-9)  # no twist


def test_static_ball_tangential_force_is_half_the_weight(system):
    """Plates at rest: each carries exactly half the weight (as MuJoCo found)."""
    x = system.consistent_state(START_X2, np.zeros(3), EQUATOR_U[:5], EQUATOR_U[5:])
    tau = ca.SX.sym("tau", 12)
    lam, qdd = system.contact_forces(x, tau)
    Lam = system.layout.lam
    rows = ca.vertcat(qdd, -lam[Lam.index("F1z")], lam[Lam.index("M1z")])
    A = np.array(ca.Function("A", [tau], [ca.jacobian(rows, tau)])(0))
    b0 = np.array(ca.Function("b", [tau], [rows])(0)).ravel()
    sol, *_ = np.linalg.lstsq(A, np.r_[np.zeros(18), 40.0, 0.0] - b0, rcond=None)
    lam_n = np.array(system.contact_forces(x, sol)[0]).ravel()
    assert_allclose(-lam_n[[0, 4]], [M * G / 2] * 2, rtol=1e-12)
