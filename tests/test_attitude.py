"""Tests of casroll.model.attitude: quaternions and rigid bodies in twist coordinates.

References: the roll-pitch-yaw rotation and rates of casroll.model.rigid (an independent
parametrisation), finite differences of rotation matrices, and the Lagrangian of
RigidBody in roll-pitch-yaw coordinates (a second formulation of the same dynamics).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.model.attitude import (
    body_rate_from_rpy,
    normalized,
    quat_conj,
    quat_from_matrix,
    quat_from_rpy,
    quat_multiply,
    quat_rate,
    quat_rotation,
    rpy_from_quat,
    rpy_rate_from_body,
    twist_energy,
    twist_inverse_dynamics,
    twist_terms,
)
from casroll.model.rigid import RigidBody, W_rpy, rot_rpy, skew

RNG = np.random.default_rng(7)
BODY = RigidBody(1.3, ((0.1, 0.01, 0.0), (0.01, 0.2, 0.02), (0.0, 0.02, 0.25)), (0.01, -0.02, 0.03))
GRAVITY = (0.4, -0.3, -9.81)


def _R(Q) -> np.ndarray:
    return np.array(quat_rotation(Q), float)


def test_rotation_matches_rpy_and_inverts():
    for _ in range(20):
        P = RNG.uniform([-3, -1.5, -3], [3, 1.5, 3])
        Q = quat_from_rpy(P)
        assert abs(np.linalg.norm(Q) - 1) < 1e-15
        assert_allclose(_R(Q), np.array(rot_rpy(P)), atol=1e-15)
        assert_allclose(rpy_from_quat(Q), P, atol=1e-12)
        # Shepperd's method: the same rotation, the hemisphere asked for
        q2 = quat_from_matrix(np.array(rot_rpy(P)), sign_of=Q)
        assert_allclose(q2, Q, atol=1e-14)


@pytest.mark.parametrize(
    "R",
    [
        np.diag([1.0, -1.0, -1.0]),  # half turn about x: trace -1
        np.diag([-1.0, 1.0, -1.0]),
        np.diag([-1.0, -1.0, 1.0]),
        np.array(rot_rpy([0.0, math.pi / 2, 0.0])),  # the RPY singularity
    ],
)
def test_quat_from_matrix_half_turns_and_gimbal_lock(R):
    assert_allclose(_R(quat_from_matrix(R)), R, atol=1e-15)


def test_rotation_is_exact_at_any_scale():
    Q = RNG.normal(size=4)
    R = _R(Q)
    assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert abs(np.linalg.det(R) - 1) < 1e-14
    assert_allclose(_R(3.7 * Q), R, atol=1e-15)
    assert_allclose(_R(normalized(Q)), R, atol=1e-15)


def test_product_is_composition():
    p, q = normalized(RNG.normal(size=4)), normalized(RNG.normal(size=4))
    pq = np.array(quat_multiply(p, q), float).ravel()
    assert_allclose(_R(pq), _R(p) @ _R(q), atol=1e-15)
    pc = np.array(quat_conj(p), float).ravel()
    assert_allclose(_R(pc), _R(p).T, atol=1e-15)


def test_quat_rate_is_body_angular_velocity():
    """dR/dt = R [w_b]x, by a central difference of R(Q + h Q')."""
    Q, w = normalized(RNG.normal(size=4)), RNG.normal(size=3)
    Qd = np.array(quat_rate(Q, w), float).ravel()
    assert abs(Qd @ Q) < 1e-15  # |Q| is an invariant of the flow
    h = 1e-6
    dR = (_R(Q + h * Qd) - _R(Q - h * Qd)) / (2 * h)
    assert_allclose(dR, _R(Q) @ np.array(skew(ca.DM(w))), atol=1e-9)


def test_body_rates_from_rpy_rates():
    """R^T dR/dt = [w_b]x along Phi + t Phi' (finite differences of rot_rpy)."""
    P, Pd = RNG.uniform(-1, 1, 3), RNG.normal(size=3)
    wb = np.array(body_rate_from_rpy(P, Pd), float).ravel()
    h = 1e-6
    dR = (np.array(rot_rpy(P + h * Pd)) - np.array(rot_rpy(P - h * Pd))) / (2 * h)
    assert_allclose(np.array(rot_rpy(P)).T @ dR, np.array(skew(ca.DM(wb))), atol=1e-9)
    assert_allclose(np.array(rpy_rate_from_body(P, wb), float).ravel(), Pd, atol=1e-12)


def test_twist_dynamics_equal_the_rpy_lagrangian():
    """M q'' + V + G of RigidBody in (X, Phi) equals [F; W^T R tau_b] of twist_terms with
    xi = [X', R^T W Phi'] and xi' its time derivative (a second formulation)."""
    X, P, Xd, Pd = (ca.SX.sym(n, 3) for n in ("X", "P", "Xd", "Pd"))
    Xdd, Pdd = ca.SX.sym("Xdd", 3), ca.SX.sym("Pdd", 3)
    Q = quat_from_rpy(P)
    wb = body_rate_from_rpy(P, Pd)
    wbd = ca.jtimes(wb, ca.vertcat(P, Pd), ca.vertcat(Pd, Pdd))
    M, V, G = twist_terms(BODY, Q, wb, GRAVITY)
    Fw = M @ ca.vertcat(Xdd, wbd) + V + G
    R = quat_rotation(Q)
    gen = ca.vertcat(Fw[0:3], W_rpy(P).T @ (R @ Fw[3:6]))
    Ml, Vl, Gl = BODY.lagrange_terms(X, P, Xd, Pd, GRAVITY)
    lag = Ml @ ca.vertcat(Xdd, Pdd) + Vl + Gl
    ID = twist_inverse_dynamics(BODY, Q, wb, Xdd, wbd, GRAVITY)
    f = ca.Function("f", [X, P, Xd, Pd, Xdd, Pdd], [gen, lag, Fw - ID, ca.vec(M - M.T)])
    for _ in range(5):
        args = [RNG.normal(size=3) for _ in range(6)]
        args[1] = RNG.uniform(-1.2, 1.2, 3)
        a, b, c, d = (np.array(v, float).ravel() for v in f(*args))
        assert_allclose(a, b, rtol=0, atol=1e-11 * (1 + np.abs(b).max()))
        assert np.abs(c).max() < 1e-12 and np.abs(d).max() < 1e-15


def test_twist_energy_equals_rpy_energy():
    P, X, Xd, Pd = RNG.uniform(-1, 1, 3), RNG.normal(size=3), RNG.normal(size=3), RNG.normal(size=3)
    T, V = twist_energy(BODY, X, quat_from_rpy(P), Xd, body_rate_from_rpy(P, Pd), GRAVITY)
    assert abs(float(T) - float(BODY.kinetic(X, P, Xd, Pd))) < 1e-13
    assert abs(float(V) - float(BODY.potential(X, P, GRAVITY))) < 1e-13
    # and 1/2 xi^T M xi
    wb = np.array(body_rate_from_rpy(P, Pd), float).ravel()
    M = np.array(twist_terms(BODY, quat_from_rpy(P), wb, GRAVITY)[0], float)
    xi = np.concatenate([Xd, wb])
    assert abs(0.5 * xi @ M @ xi - float(T)) < 1e-13


def test_bad_quaternions_are_refused():
    with pytest.raises(ValueError, match="cannot be normalised"):
        normalized([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not a rotation matrix"):
        quat_from_matrix(np.diag([1.0, 1.0, -1.0]))
