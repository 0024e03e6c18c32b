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
