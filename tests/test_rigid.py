"""Rigid bodies in roll-pitch-yaw coordinates: two formulations of the dynamics agree."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.model.rigid import RigidBody, W_inv, W_rpy, rot_rpy, rpy_from_matrix


@pytest.mark.parametrize("seed", range(5))
def test_newton_euler_equals_the_lagrangian_terms(seed):
    """M q'' + V + G (Lagrange, symbolic derivatives of T and P) equals Newton-Euler."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    # Unit point masses at A's columns (plus a ball): a tensor a mass distribution has.
    S = A @ A.T
    body = RigidBody(
        1.7, np.trace(S) * np.eye(3) - S + np.eye(3) * 0.1, com=tuple(rng.normal(0, 0.05, 3))
    )
    g = (0.0, 0.0, -9.81)
    X, P, Xd, Pd, Xdd, Pdd = (rng.normal(size=3) for _ in range(6))
    P[1] = np.clip(P[1], -1.2, 1.2)
    M, V, G = (np.array(v) for v in body.lagrange_terms(X, P, Xd, Pd, g))
    lagrange = M @ np.concatenate([Xdd, Pdd]) + V.ravel() + G.ravel()
    ne = np.array(body.newton_euler(P, Pd, Xdd, Pdd, g)).ravel()
    assert_allclose(ne, lagrange, rtol=1e-12, atol=1e-12 * np.abs(lagrange).max())


def test_rpy_maps():
    rng = np.random.default_rng(3)
    P = np.array([0.3, -0.7, 2.1])
    assert_allclose(np.array(W_inv(P)) @ np.array(W_rpy(P)), np.eye(3), atol=1e-14)
    assert_allclose(rpy_from_matrix(np.array(rot_rpy(P))), P, atol=1e-14)
    # omega = W Phi': compare with the rotation's derivative R' R^T = skew(omega).
    Pd = rng.normal(size=3)
    Ps = ca.SX.sym("P", 3)
    Rdot = np.array(ca.Function("rd", [Ps], [ca.jtimes(rot_rpy(Ps), Ps, ca.DM(Pd))])(P))
    Om = Rdot @ np.array(rot_rpy(P)).T
    w = np.array([Om[2, 1], Om[0, 2], Om[1, 0]])
    assert_allclose(w, np.array(W_rpy(P)) @ Pd, atol=1e-14)
    with pytest.raises(ValueError, match="pitch"):
        rpy_from_matrix(np.array(rot_rpy([0.1, np.pi / 2, 0.2])))
    with pytest.raises(ValueError, match="positive"):
        RigidBody(-1.0)
