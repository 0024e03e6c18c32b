"""The plant's forward dynamics in twist coordinates, for free (rigid) effectors.

:func:`casroll.codegen.functions.forward_dynamics` evaluates ``nu' = Meff^-1 S1^T (E tau
- M S1' nu - V - G)`` with ``Meff = S1^T M S1``. When both arms are
:class:`~casroll.model.effector.RigidEffector` (the paper's set-up), the effector rows of ``M``,
``S1`` and ``S1' nu`` are in roll-pitch-yaw rates, and ``W(Phi)``, its inverse and their
time derivatives cancel in every product. This module forms the same equations from each
body's world twist instead:

* each effector's twist is ``(v, omega) = A_k V_o + B_k u_k``: ``V_o = (X2', omega2)``
  the object's twist at its origin, ``A_k`` the transfer from ``X2`` to the effector's
  origin ``p_k``, ``B_k = [[r]x G_k; G_k]`` the rolling (``G_k`` maps the contact rate
  ``u_k = U1'`` or ``U3'`` to the relative angular velocity, ``r = contact - p_k``); so
  the mass matrix in ``xi = (V_o, U1', U3')`` is assembled from the bodies' spatial
  inertias moved to ``X2`` (a parallel axis shift; the object is the third body), the
  effectors' 6 x 2 couplings ``A_k^T Mt_k B_k`` and 2 x 2 blocks ``B_k^T Mt_k B_k``;
* ``S1' nu`` becomes each body's twist rate at ``nu' = 0`` and ``M S1' nu + V + G`` its
  Newton-Euler wrench (about ``p_k``, the object's about ``X2``);
* an effector's generalised force ``tau_k`` (conjugate to its pose and RPY rates) is the
  world wrench ``(f, W^-T tau_Phi)``; wrenches enter the right-hand side moved to ``X2``
  (object rows) and to the contact point (``G_k^T`` of the moment, rolling rows).

**Twist rates in closed form** (``rates="analytic"``, the default). With ``C`` the object's
contact frame, ``w_rel`` the relative angular velocity in it, ``t`` the contact point's
velocity over the surfaces (in ``C``), ``r2 = contact - X2`` and ``r = contact - p_k``::

    omega' = w2' + w2 x C w_rel + C (frame_rate x w_rel + w_rel')
    v'     = w2' x r2 + w2 x (w2 x r2 + C t) - omega' x r - omega x (omega x r + C t)

(``C' = [w2]x C + C [frame_rate]x``; ``r2' = w2 x r2 + C t``; ``r' = omega x r + C t``
since the effector origin moves at ``v``), where ``frame_rate`` (the object's curvature
form along ``t`` and its torsion form) and ``w_rel'`` (from the charts' ``H``, ``B`` and
their rates, ``R_psi'``) are :meth:`casroll.model.contact.Contact.rolling_rates_sym`. Surfaces
declared ``constant_curvature`` (plane, sphere, cylinder) have ``H' = 0`` exactly, and
the sphere's frame, metric factor, curvature and torsion forms are in closed form
(:attr:`casroll.model.geometry.Surface.closed_form`); the plant then builds its own
kinematics (``q'`` from the twists, ``U'`` from the rolling) from them.
``rates="ad"`` is the previous formulation (the twist rates by ``casadi.jtimes`` of the
twist, the object by its Lagrangian ``M`` and Newton-Euler, ``Meff`` in RPY rates and a
10 x 10 Cholesky), kept for comparison (``benchmarks/bench_codegen.py``).

**Solve** (:func:`twist_state_rates`): ``Ms xi' = r`` with the effectors' 2 x 2 rolling
blocks eliminated in closed form (they do not couple) and an ``L D L^T`` factor of the
6 x 6 Schur complement (no square roots, one reciprocal per pivot); ``Phi2'' =
W(Phi2)^-1`` of the object's angular part.

Paper plant: 2058 SX instructions (43 divisions) against 3174 (159) for the previous
form; the 3 s sampled-data rollout at 1 kHz about 1.35x faster (four plant evaluations
per period; numbers: ``generated/README.md``). Equal to :attr:`TwoArmSystem.xdot` to
round-off (the tests hold it to 1e-12). Other arms (joint arms, URDF chains) keep the
general form.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from casroll.model.effector import RigidEffector
from casroll.model.layout import TWIST
from casroll.model.rigid import RigidBody, W_inv, W_rpy, rot_rpy, skew
from casroll.model.symbolic import ldl_solve
from casroll.model.system import ContactFrames, TwoArmSystem

__all__ = ["TWIST_RATES", "twist_state_rates", "twist_terms"]

#: How :func:`twist_terms` gets the effectors' twist rates: ``"analytic"`` (closed form
#: from the rolling kinematics, the default) or ``"ad"`` (forward-mode differentiation
#: of the twist, ``casadi.jtimes``: the previous formulation, kept for comparison).
TWIST_RATES = ("analytic", "ad")


def _world_inertia(body: RigidBody, R) -> ca.SX:
    """``R I R^T``: the body's inertia about its centre of mass in world axes (``k I`` for
    an isotropic ``I = k 1``, exactly so since ``R R^T = 1``)."""
    I = np.asarray(body.inertia, float)
    if np.array_equal(I, I[0, 0] * np.eye(3)):
        return ca.SX(I[0, 0] * ca.DM.eye(3))
    return R @ ca.DM(body.inertia) @ R.T


def _spatial_inertia(m: float, Ic, cp) -> ca.SX:
    """6x6 inertia of a body of mass ``m`` and central inertia ``Ic`` about a point from
    which its centre of mass is at ``cp`` (world axes; twist ``(v, omega)`` of that point)."""
    C = skew(cp)
    return ca.blockcat([[m * ca.SX.eye(3), -m * C], [m * C, Ic - m * C @ C]])


def _frames(system: TwoArmSystem, k: int, closed: bool) -> ContactFrames:
    """World quantities at contact ``k``: the kinematics' (``closed`` False) or the same
    from the surfaces' closed forms where they have them."""
    if not closed:
        return system.kinematics.contacts[k]
    s, L = system.sym, system.layout
    Uc = s.U[L.U[f"contact{k + 1}"]]
    X2, P2 = system.object_pose(s.q)
    pa, Ra = system.arms[k].effector_pose(system.arm_coordinates(s.q, k + 1))
    R2 = rot_rpy(P2)
    eff = system.effector1 if k == 0 else system.effector2
    so = system.obj.symbolic(Uc[2], Uc[3], closed_form=True)
    se = eff.symbolic(Uc[0], Uc[1], closed_form=True)
    return ContactFrames(
        Uc, pa, Ra, X2, R2, X2 + R2 @ so["p"], R2 @ so["frame"], pa + Ra @ se["p"], Ra @ se["frame"]
    )


def _effector_twist(system, k, geo, w2, w2d, rates):
    """``(v, omega, v', omega', G, U')`` of effector ``k`` (contact frames ``geo``): its
    world twist ``(v, omega)`` (``v`` of its frame origin), the twist's rate at ``nu' =
    0``, ``G = d omega / d U1'`` and the contact's coordinate rates."""
    s, L = system.sym, system.layout
    kin = system.kinematics
    X2 = system.object_pose(s.q)[0]
    X2d = s.nu[L.nu["X2d"]]
    U1d = s.nu[L.nu["U1d" if k == 0 else "U3d"]]
    C, pc, pa = geo.C_obj, geo.p_obj, geo.p_arm
    r2, r = pc - X2, pc - pa  # the contact point from the object's and the effector's origin
    if rates == "ad":
        w_rel, Ud = system.contacts[k].rolling_from_effector_sym(geo.U, U1d)
        wr = C @ w_rel
        w = w2 + wr
        v = X2d + ca.cross(w2, r2) - ca.cross(w, r)
        qU, qUd = ca.vertcat(s.q, s.U), ca.vertcat(kin.qdot, kin.Udot)
        rate = ca.jtimes(ca.vertcat(v, w), qU, qUd)  # d(v, omega)/dt at nu' = 0
        return v, w, rate[0:3], rate[3:6], ca.jacobian(wr, U1d), Ud
    # Closed form. omega = w2 + C w_rel with C' = [w2]x C + C [frame_rate]x, so omega' =
    # w2' + w2 x C w_rel + C (frame_rate x w_rel + w_rel'). v = X2' + w2 x r2 - omega x r,
    # with r2' = w2 x r2 + C t and r' = omega x r + C t (t: the contact point's velocity
    # over the surfaces, in c2; the effector origin moves at v, the object's at X2').
    rr = system.contacts[k].rolling_rates_sym(geo.U, U1d, closed_form=True)
    wr = C @ rr.omega
    w = w2 + wr
    v = X2d + ca.cross(w2, r2) - ca.cross(w, r)
    wd = w2d + ca.cross(w2, wr) + C @ (ca.cross(rr.frame_rate, rr.omega) + rr.omega_rate)
    Ct = C[:, 0:2] @ rr.tangent
    vd = ca.cross(w2d, r2) + ca.cross(w2, ca.cross(w2, r2) + Ct)
    vd -= ca.cross(wd, r) + ca.cross(w, ca.cross(w, r) + Ct)
    return v, w, vd, wd, ca.jacobian(wr, U1d), rr.Udot


@dataclass(frozen=True)
class _Blocks:
    """The twist form's pieces: ``Ms xi' = r`` in ``xi = (V_o, U1', U3')``."""

    S: ca.SX  # 6x6 spatial inertia of the bodies about X2 (V_o coordinates)
    fo: ca.SX  # 6: their wrenches about X2
    cross: list  # 6x2 per effector: A^T Mt B
    uu: list  # 2x2 per effector: B^T Mt B
    ru: list  # 2 per effector: B^T (wrench)
    W2: ca.SX  # V_o = diag(I, W2) (X2', Phi2')
    obj: tuple | None  # "ad": the object's (M, a0) in (X2, Phi2) coordinates
    twists: list  # (v, omega) per effector
    Udot: list  # the contact coordinates' rates, per contact


def _blocks(system: TwoArmSystem, rates: str) -> _Blocks:
    s, L = system.sym, system.layout
    q, nu, tau = s.q, s.nu, s.tau
    frames = [_frames(system, k, rates == "analytic") for k in range(2)]
    X2, P2 = system.object_pose(q)
    X2d, P2d = nu[L.nu["X2d"]], nu[L.nu["Phi2d"]]
    W2 = W_rpy(P2)
    w2 = W2 @ P2d
    w2d = ca.jtimes(w2, P2, P2d)  # the object's angular acceleration at Phi2'' = 0
    gravity = ca.DM(system.gravity)
    S = ca.SX.zeros(6, 6)  # spatial inertias about X2 (V_o coordinates)
    fo = ca.SX.zeros(6)  # wrenches about X2
    ob = system.obj_body
    obj = None
    if rates == "ad":
        zero = ca.SX.zeros(3)
        a_obj = ob.newton_euler(P2, P2d, zero, zero, system.gravity)
        M_obj = ob.lagrange_terms(X2, P2, X2d, P2d, system.gravity)[0]
        obj = (M_obj, a_obj)
    else:  # the object as a third body: its twist (X2', w2), rate (0, w2') at nu' = 0
        R2 = frames[0].R2
        co, Io = R2 @ ca.DM(ob.com), _world_inertia(ob, R2)
        Fo = ob.mass * (ca.cross(w2d, co) + ca.cross(w2, ca.cross(w2, co)) - gravity)
        To = Io @ w2d + ca.cross(w2, Io @ w2) + ca.cross(co, Fo)
        S += _spatial_inertia(ob.mass, Io, co)
        fo -= ca.vertcat(Fo, To)
    cross, uu, ru, twists, Udot = [], [], [], [], []
    for k in range(2):
        geo, arm = frames[k], system.arms[k]
        v, w, vd, wd, G, Ud = _effector_twist(system, k, geo, w2, w2d, rates)
        twists.append((v, w))
        Udot.append(Ud)
        body, R = arm.body, geo.R_arm
        m, c = body.mass, R @ ca.DM(body.com)
        Ic = R @ ca.DM(body.inertia) @ R.T if rates == "ad" else _world_inertia(body, R)
        F = m * (vd + ca.cross(wd, c) + ca.cross(w, ca.cross(w, c)) - gravity)
        T = Ic @ wd + ca.cross(w, Ic @ w) + ca.cross(c, F)  # Newton-Euler about p_k
        tk = tau[L.tau[f"arm{k + 1}"]]
        theta = system.arm_coordinates(q, k + 1)
        fv = tk[0:3] - F  # input minus inertial wrench, world axes, about p_k
        fw = W_inv(theta[3:6]).T @ tk[3:6] - T
        d = geo.p_arm - X2
        r = geo.p_obj - geo.p_arm
        S += _spatial_inertia(m, Ic, c + d)  # the centre of mass seen from X2
        fo += ca.vertcat(fv, ca.cross(d, fv) + fw)
        H = skew(r - c) @ G
        top = m * H
        bot = Ic @ G + m * skew(c) @ H
        cross.append(ca.vertcat(top, skew(d) @ top + bot))
        uu.append((skew(r) @ G).T @ top + G.T @ bot)
        ru.append(G.T @ (fw - ca.cross(r, fv)))
    return _Blocks(S, fo, cross, uu, ru, W2, obj, twists, Udot)


def _check(system: TwoArmSystem, rates: str, what: str) -> bool:
    if rates not in TWIST_RATES:
        raise ValueError(f"{what}: rates must be one of {TWIST_RATES}, got {rates!r}")
    return all(type(arm) is RigidEffector for arm in system.arms)


def twist_terms(system: TwoArmSystem, rates: str = "analytic") -> tuple[ca.SX, ca.SX] | None:
    """``(Meff, rhs)`` (SX in ``system.sym.x`` and ``tau``) with ``nu' = Meff^-1 rhs``, from
    the twist form; ``None`` unless both arms are free effectors.

    ``rates`` (:data:`TWIST_RATES`): the effectors' twist rates in closed form
    (``"analytic"``) or by forward-mode differentiation (``"ad"``, the previous
    formulation: also the object's terms from its Lagrangian ``M`` and Newton-Euler).
    """
    if not _check(system, rates, "twist_terms"):
        return None
    L = system.layout
    b = _blocks(system, rates)
    W2, S, fo = b.W2, b.S, b.fo
    # Assemble in nu = [X2', Phi2', U1', U3']: V_o = diag(I, W2) (X2', Phi2').
    Svv, Svw, Sww = S[0:3, 0:3], S[0:3, 3:6], S[3:6, 3:6]
    blocks = {("o", "o"): ca.blockcat([[Svv, Svw @ W2], [W2.T @ Svw.T, W2.T @ Sww @ W2]])}
    parts = {"o": ca.vertcat(fo[0:3], W2.T @ fo[3:6])}
    if b.obj is not None:
        blocks["o", "o"] += b.obj[0]
        parts["o"] = -b.obj[1] + parts["o"]
    for k, u in enumerate(("U1d", "U3d")):
        C = b.cross[k]
        blocks["o", u] = ca.vertcat(C[0:3, :], W2.T @ C[3:6, :])
        blocks[u, u] = b.uu[k]
        parts[u] = b.ru[k]
    index = {"o": [*_rows(L.nu["X2d"]), *_rows(L.nu["Phi2d"])]}
    index.update(U1d=_rows(L.nu["U1d"]), U3d=_rows(L.nu["U3d"]))
    Meff, rhs = ca.SX(L.nnu, L.nnu), ca.SX(L.nnu, 1)
    for (a, c), blk in blocks.items():
        for i, r in enumerate(index[a]):
            for j, cc in enumerate(index[c]):
                Meff[r, cc] = blk[i, j]
                if a != c:
                    Meff[cc, r] = blk[i, j]
    for a, part in parts.items():
        for i, r in enumerate(index[a]):
            rhs[r] = part[i]
    return Meff, rhs


def _inv2_spd(D: ca.SX) -> ca.SX:
    a, b, d = D[0, 0], D[0, 1], D[1, 1]
    k = 1 / (a * d - b * b)
    return ca.vertcat(ca.horzcat(d * k, -b * k), ca.horzcat(-b * k, a * k))


def twist_state_rates(system: TwoArmSystem) -> tuple[ca.SX, ca.SX, ca.SX] | None:
    """``(q', U', nu')`` (SX in ``system.sym.x`` and ``tau``): the state's rates, with
    ``nu'`` solved in twist coordinates ``xi = (V_o, U1', U3')`` and the kinematics from
    the effectors' twists and the surfaces' closed forms; ``None`` unless both arms are
    free effectors.

    ``Ms xi' = r`` is solved by eliminating each effector's 2 x 2 rolling block in closed
    form and an ``L D L^T`` factor of the 6 x 6 Schur complement (the two rolling blocks do
    not couple); then ``Phi2'' = W(Phi2)^-1`` of the object's angular part (the twist
    rates are those at ``nu' = 0``, so ``xi' - (0, W' Phi2', 0, 0) = diag(I, W, I) nu'``).
    """
    if not _check(system, "analytic", "twist_state_rates"):
        return None
    s, L = system.sym, system.layout
    b = _blocks(system, "analytic")
    A, r = b.S, b.fo
    Dinv = [_inv2_spd(D) for D in b.uu]
    for C, Di, ru in zip(b.cross, Dinv, b.ru, strict=True):
        CD = C @ Di
        A = A - CD @ C.T
        r = r - CD @ ru
    y = ldl_solve(A, r)
    P2 = system.object_pose(s.q)[1]
    nud = ca.SX(L.nnu, 1)
    nud[_rows(L.nu["X2d"])] = y[TWIST["v"]]  # y: the object's twist rate [v'; w']
    nud[_rows(L.nu["Phi2d"])] = W_inv(P2) @ y[TWIST["w"]]
    for k, u in enumerate(("U1d", "U3d")):
        nud[_rows(L.nu[u])] = Dinv[k] @ (b.ru[k] - b.cross[k].T @ y)
    qdot = ca.SX(L.nq, 1)
    qdot[_rows(L.q["X2"])] = s.nu[L.nu["X2d"]]
    qdot[_rows(L.q["Phi2"])] = s.nu[L.nu["Phi2d"]]
    for k, (v, w) in enumerate(b.twists):
        theta = system.arm_coordinates(s.q, k + 1)
        qdot[_rows(L.q[f"arm{k + 1}"])] = system.arms[k].coordinate_rates(theta, v, w)
    return qdot, ca.vertcat(*b.Udot), nud


def _rows(block: slice) -> list[int]:
    return list(range(block.start, block.stop))
