"""Independent formulations used as oracles by the tests (not part of the library).

``implicit_contact_rates`` differentiates the contact conditions themselves (coincident
points, opposite normals, the definition of psi) in a common frame, without any of the
Montana formulas, and solves for ``Udot``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from casroll.contact import c2_R_c1


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def relative_pose(contact, U):
    """Pose (R, d) of body 1 in body 2's frame that realises contact coordinates U."""
    s1 = contact.effector.evaluate(U[0], U[1])
    s2 = contact.obj.evaluate(U[2], U[3])
    C1, C2 = s1["frame"], s2["frame"]
    R = C2 @ np.array(c2_R_c1(U[4])) @ C1.T
    d = s2["p"].ravel() - R @ s1["p"].ravel()
    return R, d


def implicit_contact_rates(contact, U, V, omega):
    """Udot from the time derivative of the contact conditions (least squares, 6 x 5).

    Returns ``(Udot, residual)``; the residual is zero only if the motion keeps contact.
    """
    U = np.asarray(U, float)
    R0, d0 = relative_pose(contact, U)
    C2 = contact.obj.evaluate(U[2], U[3])["frame"]
    p1 = contact.effector.evaluate(U[0], U[1])["p"].ravel()
    w_w = C2 @ np.asarray(omega, float)
    V_w = C2 @ np.asarray(V, float)
    Rdot = skew(w_w) @ R0
    ddot = V_w - np.cross(w_w, R0 @ p1)

    Us = ca.SX.sym("U", 5)
    t = ca.SX.sym("t")
    R = ca.DM(R0) + t * ca.DM(Rdot)
    d = ca.DM(d0) + t * ca.DM(ddot)
    a1 = contact.effector.symbolic(Us[0], Us[1])
    a2 = contact.obj.symbolic(Us[2], Us[3])
    phi1 = R @ a1["p"] + d - a2["p"]
    Rn1 = R @ a1["n"]
    Re1 = R @ a1["e1"]
    phi2 = ca.vertcat(ca.dot(Rn1, a2["e1"]), ca.dot(Rn1, a2["e2"]))
    phi3 = ca.sin(Us[4]) * ca.dot(Re1, a2["e1"]) + ca.cos(Us[4]) * ca.dot(Re1, a2["e2"])
    phi = ca.vertcat(phi1, phi2, phi3)
    jf = ca.Function("j", [Us, t], [ca.jacobian(phi, Us), ca.jacobian(phi, t), phi])
    JU, Jt, ph = (np.array(x) for x in jf(U, 0))
    assert np.max(np.abs(ph)) < 1e-10, "relative_pose does not satisfy the contact"
    Ud, *_ = np.linalg.lstsq(JU, -Jt.ravel(), rcond=None)
    res = JU @ Ud + Jt.ravel()
    return Ud, res


# --------------------------------------------------------------------------------------
# World-frame rigid-body kinematics of an ellipsoid rolling on the fixed plane z = 0.
# Uses none of casroll: only the support point of the ellipsoid and rigid-body kinematics.


def _sx_skew(w):
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def ellipsoid_lowest_point(axes, R):
    """Body-frame point of the ellipsoid ``x^2/a^2 + y^2/b^2 + z^2/c^2 = 1`` lowest in world.

    Its outward normal is ``R^T (-e_z)``; ``R`` (3x3 casadi SX or DM) is the body
    orientation in the world.
    """
    D2 = ca.diag(ca.DM([a**2 for a in axes]))
    d = -ca.reshape(R[2, :], 3, 1)
    return D2 @ d / ca.sqrt(ca.dot(d, D2 @ d))


def ellipsoid_rolling_world_rhs(axes, c, R, omega):
    """``(c', R')`` for pure rolling without spin on the fixed plane z = 0.

    ``c`` (3) is the body centre and ``R`` (3x3) its orientation in the world, ``omega`` (3)
    the world angular velocity of the body (``omega_z = 0``: no spin about the normal). The
    material point at the contact has zero velocity: ``c' + omega x (p - c) = 0``.
    """
    r = R @ ellipsoid_lowest_point(axes, R)  # contact point relative to the centre, world
    return -_sx_skew(omega) @ r, _sx_skew(omega) @ R


def ellipsoid_chart_inverse(axes, x):
    """``(u, v)`` of a body point ``x`` in the chart ``(a su cv, b su sv, c cu)``."""
    a, b, c = axes
    return np.arccos(np.clip(x[2] / c, -1, 1)), np.arctan2(x[1] / b, x[0] / a)


def ellipsoid_tangent_frame(axes, u, v):
    """``(e1, e2)`` of the ellipsoid chart, by hand: ``e1 = x_u/|x_u|``, ``e2 = n x e1``."""
    a, b, c = axes
    xu = np.array([a * np.cos(u) * np.cos(v), b * np.cos(u) * np.sin(v), -c * np.sin(u)])
    p = np.array([a * np.sin(u) * np.cos(v), b * np.sin(u) * np.sin(v), c * np.cos(u)])
    n = p / np.array(axes) ** 2
    n /= np.linalg.norm(n)
    e1 = xu / np.linalg.norm(xu)
    return e1, np.cross(n, e1)


def wrap_angle(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(a, float)))
