"""The plant's forward dynamics in twist coordinates, for free (rigid) effectors.

:func:`casroll.codegen.functions.forward_dynamics` evaluates ``nu' = Meff^-1 S1^T (E tau
- M S1' nu - V - G)`` with ``Meff = S1^T M S1``. When both arms are
:class:`~casroll.arms.RigidEffector` (the paper's set-up), the effector rows of ``M``,
``S1`` and ``S1' nu`` are in roll-pitch-yaw rates, and ``W(Phi)``, its inverse and their
time derivatives cancel in every product. :func:`twist_terms` forms the same ``Meff``
and right-hand side from each effector's world twist ``(v, omega)`` of its frame origin
instead (the expressions the kinematics already build before mapping them to RPY rates):

* each effector's twist is ``(v, omega) = A_k V_o + B_k u_k``: ``V_o = (X2', omega2)``
  the object's twist at its origin, ``A_k`` the transfer from ``X2`` to the effector's
  origin ``p_k``, ``B_k = [[r]x G_k; G_k]`` the rolling (``G_k`` maps the contact rate
  ``u_k = U1'`` or ``U3'`` to the relative angular velocity, ``r = contact - p_k``); so
  ``Meff`` is assembled from the effectors' spatial inertias moved to ``X2`` (a parallel
  axis shift), their 6 x 2 couplings ``A_k^T Mt_k B_k`` and 2 x 2 blocks ``B_k^T Mt_k B_k``,
  then ``V_o = diag(I, W(Phi2)) (X2', Phi2')`` (the object's own ``M``, ``V + G`` as in
  the RPY form: its rates are entries of ``nu``);
* ``S1' nu`` becomes each effector's twist rate at ``nu' = 0`` (``d(v, omega)/dt`` along
  ``(q', U')``) and ``M S1' nu + V + G`` its Newton-Euler wrench about ``p_k``;
* an effector's generalised force ``tau_k`` (conjugate to its pose and RPY rates) is the
  world wrench ``(f, W^-T tau_Phi)``; wrenches enter the right-hand side moved to ``X2``
  (object rows) and to the contact point (``G_k^T`` of the moment, rolling rows).

The same quantities, fewer operations: 3.2k instead of 4.1k SX instructions for the
paper's plant, about 1.25x faster sampled-data rollouts (four evaluations per period).
Equal to the RPY formulation to round-off (the tests hold it to 1e-12 against
:attr:`TwoArmSystem.xdot`). Other arms (joint arms, URDF chains) keep the general form.
"""

from __future__ import annotations

import casadi as ca

from casroll.arms import RigidEffector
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
    W2 = W_rpy(P2)
    w2 = W2 @ P2d
    qU, qUd = ca.vertcat(q, U), ca.vertcat(kin.qdot, kin.Udot)
    gravity = ca.DM(system.gravity)
    zero = ca.SX.zeros(3)
    a_obj = system.obj_body.newton_euler(P2, P2d, zero, zero, system.gravity)
    M_obj = system.obj_body.lagrange_terms(X2, P2, X2d, P2d, system.gravity)[0]
    S = ca.SX.zeros(6, 6)  # the effectors' spatial inertias about X2 (V_o coordinates)
    fo = ca.SX.zeros(6)  # their wrenches about X2
    cross, uu, ru = [], [], []  # A^T Mt B, B^T Mt B, B^T (wrench) of each effector
    for k in range(2):
        geo, arm = kin.contacts[k], system.arms[k]
        U1d = nu[L.nu["U1d" if k == 0 else "U3d"]]
        w_rel, _ = system.contacts[k].rolling_from_effector_sym(geo.U, U1d)
        wr = geo.C_obj @ w_rel
        w = w2 + wr
        v = X2d + ca.cross(w2, geo.p_obj - X2) - ca.cross(w, geo.p_obj - geo.p_arm)
        twist = ca.vertcat(v, w)
        rate = ca.jtimes(twist, qU, qUd)  # d(v, omega)/dt at nu' = 0
        vd, wd = rate[0:3], rate[3:6]
        G = ca.jacobian(wr, U1d)  # rolling: U1' -> relative angular velocity
        body, R = arm.body, geo.R_arm
        m, c = body.mass, R @ ca.DM(body.com)
        Ic = R @ ca.DM(body.inertia) @ R.T
        F = m * (vd + ca.cross(wd, c) + ca.cross(w, ca.cross(w, c)) - gravity)
        T = Ic @ wd + ca.cross(w, Ic @ w) + ca.cross(c, F)  # Newton-Euler about p_k
        tk = tau[L.tau[f"arm{k + 1}"]]
        theta = system.arm_coordinates(q, k + 1)
        fv = tk[0:3] - F  # input minus inertial wrench, world axes, about p_k
        fw = W_inv(theta[3:6]).T @ tk[3:6] - T
        d = geo.p_arm - X2
        r = geo.p_obj - geo.p_arm
        Cp = _skew(c + d)  # the centre of mass seen from X2
        S += ca.blockcat([[m * ca.SX.eye(3), -m * Cp], [m * Cp, Ic - m * Cp @ Cp]])
        fo += ca.vertcat(fv, ca.cross(d, fv) + fw)
        H = _skew(r - c) @ G
        top = m * H
        bot = Ic @ G + m * _skew(c) @ H
        cross.append(ca.vertcat(top, _skew(d) @ top + bot))
        uu.append((_skew(r) @ G).T @ top + G.T @ bot)
        ru.append(G.T @ (fw - ca.cross(r, fv)))
    # Assemble in nu = [X2', Phi2', U1', U3']: V_o = diag(I, W2) (X2', Phi2').
    Svv, Svw, Sww = S[0:3, 0:3], S[0:3, 3:6], S[3:6, 3:6]
    blocks = {("o", "o"): ca.blockcat([[Svv, Svw @ W2], [W2.T @ Svw.T, W2.T @ Sww @ W2]]) + M_obj}
    parts = {"o": -a_obj + ca.vertcat(fo[0:3], W2.T @ fo[3:6])}
    for k, u in enumerate(("U1d", "U3d")):
        C = cross[k]
        blocks["o", u] = ca.vertcat(C[0:3, :], W2.T @ C[3:6, :])
        blocks[u, u] = uu[k]
        parts[u] = ru[k]
    index = {"o": [*_rows(L.nu["X2d"]), *_rows(L.nu["Phi2d"])]}
    index.update(U1d=_rows(L.nu["U1d"]), U3d=_rows(L.nu["U3d"]))
    Meff, rhs = ca.SX(L.nnu, L.nnu), ca.SX(L.nnu, 1)
    for (a, b), blk in blocks.items():
        for i, r in enumerate(index[a]):
            for j, c in enumerate(index[b]):
                Meff[r, c] = blk[i, j]
                if a != b:
                    Meff[c, r] = blk[i, j]
    for a, part in parts.items():
        for i, r in enumerate(index[a]):
            rhs[r] = part[i]
    return Meff, rhs


def _rows(block: slice) -> list[int]:
    return list(range(block.start, block.stop))
