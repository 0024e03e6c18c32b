"""The plant's forward dynamics in twist coordinates, for free (rigid) effectors.

:func:`casroll.codegen.functions.forward_dynamics` evaluates ``nu' = Meff^-1 S1^T (E tau
- M S1' nu - V - G)`` with ``Meff = S1^T M S1``. When both arms are
:class:`~casroll.arms.RigidEffector` (the paper's set-up), the effector rows of ``M``,
``S1`` and ``S1' nu`` are in roll-pitch-yaw rates, and ``W(Phi)``, its inverse and their
time derivatives cancel in every product. :func:`twist_terms` forms the same ``Meff``
and right-hand side from each effector's world twist ``(v, omega)`` of its frame origin
instead (the expressions the kinematics already build before mapping them to RPY rates):

* ``Meff = M_obj + sum_k J_k^T Mt_k J_k``: ``J_k = d(v, omega)_k / d nu`` and ``Mt_k``
  the effector's spatial inertia about its frame origin in world axes;
* ``S1' nu`` becomes the twist rate at ``nu' = 0``, ``d(v, omega)_k/dt`` along ``(q', U')``,
  and ``M S1' nu + V + G`` the Newton-Euler wrench of that motion (about the origin);
* ``S1^T tau`` of an effector is ``J_k^T (f, W^-T tau_Phi)`` (its generalised force as a
  world wrench); the object's rows are unchanged (its rates are entries of ``nu``).

The same quantities, fewer operations: 3.5k instead of 4.1k SX instructions for the
paper's plant, 15-20 % faster in the sampled-data rollout (four evaluations per period).
Equal to the RPY formulation to round-off (the tests hold it to 1e-12 against
:attr:`TwoArmSystem.xdot`). Other arms (joint arms, URDF chains) keep the general form.
"""

from __future__ import annotations

import casadi as ca

from casroll.arms import RigidEffector
from casroll.control import _gram
from casroll.rigid import W_inv, W_rpy
from casroll.system import TwoArmSystem

__all__ = ["twist_terms"]


def _skew(a) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]), ca.horzcat(-a[1], a[0], 0)
    )


def twist_terms(system: TwoArmSystem) -> tuple[ca.SX, ca.SX] | None:
    """``(Meff, rhs)`` (SX in ``system.sym.x`` and ``tau``) with ``nu' = Meff^-1 rhs``, in
    twist coordinates; ``None`` unless both arms are free effectors."""
    if not all(type(arm) is RigidEffector for arm in system.arms):
        return None
    s, L = system.sym, system.layout
    q, U, nu, tau = s.q, s.U, s.nu, s.tau
    kin = system.kinematics
    X2, P2 = system.object_pose(q)
    X2d, P2d = nu[L.nu["X2d"]], nu[L.nu["Phi2d"]]
    w2 = W_rpy(P2) @ P2d
    qU, qUd = ca.vertcat(q, U), ca.vertcat(kin.qdot, kin.Udot)
    gravity = ca.DM(system.gravity)
    # The object: its rates are nu entries (identity rows of S1, no S1' nu).
    zero = ca.SX.zeros(3)
    a_obj = system.obj_body.newton_euler(P2, P2d, zero, zero, system.gravity)  # V + G
    M_obj = system.obj_body.lagrange_terms(X2, P2, X2d, P2d, system.gravity)[0]
    rows = [*range(L.nu["X2d"].start, L.nu["X2d"].stop)]
    rows += [*range(L.nu["Phi2d"].start, L.nu["Phi2d"].stop)]
    Meff = ca.SX(L.nnu, L.nnu)
    rhs = ca.SX(L.nnu, 1)
    for i, a in enumerate(rows):
        rhs[a] = -a_obj[i]
        for j, b in enumerate(rows):
            Meff[a, b] = M_obj[i, j]
    for k in range(2):
        geo, arm = kin.contacts[k], system.arms[k]
        U1d = nu[L.nu["U1d" if k == 0 else "U3d"]]
        w_rel, _ = system.contacts[k].rolling_from_effector_sym(geo.U, U1d)
        w = w2 + geo.C_obj @ w_rel  # as in TwoArmSystem.kinematics
        v = X2d + ca.cross(w2, geo.p_obj - X2) - ca.cross(w, geo.p_obj - geo.p_arm)
        twist = ca.vertcat(v, w)
        J = ca.jacobian(twist, nu)
        rate = ca.jtimes(twist, qU, qUd)  # d(v, omega)/dt at nu' = 0
        vd, wd = rate[0:3], rate[3:6]
        body, R = arm.body, geo.R_arm
        m, c = body.mass, R @ ca.DM(body.com)
        Ic = R @ ca.DM(body.inertia) @ R.T
        F = m * (vd + ca.cross(wd, c) + ca.cross(w, ca.cross(w, c)) - gravity)
        T = Ic @ wd + ca.cross(w, Ic @ w) + ca.cross(c, F)  # about the frame origin
        C = _skew(c)
        Mt = ca.blockcat([[m * ca.SX.eye(3), -m * C], [m * C, Ic - m * C @ C]])
        Meff += _gram(J, Mt @ J)
        tk = tau[L.tau[f"arm{k + 1}"]]
        theta = system.arm_coordinates(q, k + 1)
        wrench = ca.vertcat(tk[0:3], W_inv(theta[3:6]).T @ tk[3:6])  # (X, Phi) force -> world
        rhs += J.T @ (wrench - ca.vertcat(F, T))
    return Meff, rhs
