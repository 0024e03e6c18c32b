"""The global (quaternion) system's forward dynamics in twist coordinates: the lean plant.

:class:`~casroll.model.global_system.GlobalSystem` forms ``nu' = (S1^T M S1)^-1 S1^T (E
tau - M S1' nu - V - G)`` and ``lambda = (A A^T)^-1 A (E tau - V - G - M xi')`` from the
general kinematics (``S1`` and ``S1' nu`` by differentiation, a 10 x 10 and an 8 x 8
solve): 11.4k SX instructions for ``x'`` of the paper's set-up, 14.0k for the contact
forces. This module forms the same equations as the RPY lean plant
(:mod:`casroll.codegen.plant`) does, on the quaternion state:

* each effector's world twist ``(v, omega) = A_k V_o + B_k u_k`` from the object's
  twist ``V_o = (X2', R2 w2)`` and the contact rate ``u_k`` (``U1'`` or ``U3'``); its
  rate at ``nu' = 0`` in closed form from the rolling kinematics
  (:meth:`~casroll.model.contact.Contact.rolling_rates_sym` with the surfaces' closed
  forms: the contact frame's rate, ``omega``'s rate, the contact point's velocity). The
  object's world angular acceleration at ``w2' = 0`` is zero (``d/dt (R2 w2) = R2 w2'``),
  so no attitude map appears: an effector's input is its world wrench, the object's
  angular rows are ``w2' = R2^T`` of its world angular acceleration;
* the mass matrix in ``xi = (V_o, U1', U3')`` from the bodies' spatial inertias moved to
  ``X2``, the effectors' 6 x 2 couplings and 2 x 2 rolling blocks; the rolling blocks are
  eliminated in closed form and the 6 x 6 Schur complement solved by an ``L D L^T`` factor;
* the contact forces from each effector's Newton-Euler at the solved motion: the wrench
  the effector passes on (its input minus its inertial wrench) moved to the contact
  point, in the object's contact frame (force and normal moment; the tangential moments
  vanish by the rolling rows);
* ``q'`` from the twists (``Q' = 1/2 [0, omega] (x) Q``, equal to ``1/2 Q (x) [0,
  R^T omega]`` at any scale of ``Q``), ``U'`` from the rolling.

Equal to :attr:`~casroll.model.global_system.GlobalSystem.xdot` and
:attr:`~casroll.model.global_system.GlobalSystem.contact_forces` to round-off
(``tests/test_global_plant.py`` holds ``1e-12`` relative at random states in every chart
assignment of the ball's atlas, quaternions off unit length included). The global
simulator's step (:meth:`~casroll.sim.global_sim.GlobalSimulator.step_function`) is built
on it: 2.7k-3.2k SX instructions for the paper's set-up (by chart assignment), against
11.4k for the general ``x'`` and 14.0k for its contact forces.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from casroll.codegen.plant import _inv2_spd, _spatial_inertia, _world_inertia
from casroll.model.attitude import quat_multiply, quat_rotation
from casroll.model.global_system import GlobalSystem, _closed_form_contacts
from casroll.model.layout import TWIST
from casroll.model.rigid import skew
from casroll.model.symbolic import ldl_solve

__all__ = ["GlobalPlant", "global_plant", "global_plant_function"]


@dataclass(frozen=True, eq=False)
class GlobalPlant:
    """The lean plant of a :class:`~casroll.model.global_system.GlobalSystem`, SX in
    ``g.sym.x`` and ``g.sym.tau`` (shapes in brackets).

    Attributes
    ----------
    xdot : (41) the state's rate, as ``GlobalSystem.xdot``
    lam : (8) the contact forces, as ``GlobalSystem.contact_forces``
    xi : (18) the bodies' speeds ``[v1, w1, v2, w2, v3, w3]`` (``GlobalSystem.speeds``:
        frame-origin velocities in the world, angular velocities in body axes), ``S1 nu``
    twists : ((v, omega), (v, omega), (v, omega)) world twists of effector 1, the object
        and effector 2 (``v`` of the frame origin)
    """

    xdot: ca.SX
    lam: ca.SX
    xi: ca.SX
    twists: tuple


def _quat_rate_world(Q, w):
    """``Q' = 1/2 [0, w] (x) Q`` for the world angular velocity ``w``."""
    return 0.5 * quat_multiply(ca.vertcat(0, w), Q)


def global_plant(g: GlobalSystem) -> GlobalPlant:
    """The lean plant of ``g`` (module doc): ``x'``, the contact forces and the speeds in
    twist coordinates, with the surfaces' closed forms."""
    s, L, X = g.sym, g.layout, g.state_layout
    tau = s.tau
    q, U, nu = s.q, s.U, s.nu
    grav = ca.DM(g.gravity)
    (_, Q1), (X2, Q2), (_, Q3) = g.poses(q)
    R2 = quat_rotation(Q2)
    X2d, w2b = nu[L.nu["X2d"]], nu[L.nu["w2"]]
    w2 = R2 @ w2b
    # The object as the third body: twist (X2', w2), rate (0, 0) at nu' = 0.
    ob = g.obj_body
    co, Io = R2 @ ca.DM(ob.com), _world_inertia(ob, R2)
    Fo = ob.mass * (ca.cross(w2, ca.cross(w2, co)) - grav)
    To = ca.cross(w2, Io @ w2) + ca.cross(co, Fo)
    S = _spatial_inertia(ob.mass, Io, co)
    fo = -ca.vertcat(Fo, To)
    eff = []
    for k, kin in enumerate(_closed_form_contacts(g, q, U, nu, X2, R2, w2)):
        b, body, pa, Ra, r, r2 = kin["b"], kin["body"], kin["pa"], kin["Ra"], kin["r"], kin["r2"]
        C, w, v, wd, vd, G, rr = (kin[n] for n in ("C", "w", "v", "wd", "vd", "G", "rr"))
        m, c = body.mass, Ra @ ca.DM(body.com)
        Ic = _world_inertia(body, Ra)
        F = m * (vd + ca.cross(wd, c) + ca.cross(w, ca.cross(w, c)) - grav)
        T = Ic @ wd + ca.cross(w, Ic @ w) + ca.cross(c, F)  # Newton-Euler about p_k
        fv = tau[L.tau[f"arm{k + 1}_force"]] - F  # input minus inertial wrench, about p_k
        fw = tau[L.tau[f"arm{k + 1}_torque"]] - T
        d = pa - X2
        S += _spatial_inertia(m, Ic, c + d)  # the centre of mass seen from X2
        fo += ca.vertcat(fv, ca.cross(d, fv) + fw)
        H = skew(r - c) @ G
        top = m * H
        bot = Ic @ G + m * skew(c) @ H
        eff.append(
            {
                "b": b, "Q": q[X[f"Q{b}"]], "v": v, "w": w, "vd": vd, "wd": wd, "G": G,
                "C": C, "r": r, "r2": r2, "m": m, "c": c, "Ic": Ic, "fv": fv, "fw": fw,
                "cross": ca.vertcat(top, skew(d) @ top + bot),
                "uu": (skew(r) @ G).T @ top + G.T @ bot,
                "ru": G.T @ (fw - ca.cross(r, fv)), "Udot": rr.Udot,
            }
        )  # fmt: skip
    A, rhs = S, fo
    Dinv = [_inv2_spd(e["uu"]) for e in eff]
    for e, Di in zip(eff, Dinv, strict=True):
        CD = e["cross"] @ Di
        A = A - CD @ e["cross"].T
        rhs = rhs - CD @ e["ru"]
    y = ldl_solve(A, rhs)  # the object's twist rate [X2''; world angular acceleration]
    X2dd, alpha = y[TWIST["v"]], y[TWIST["w"]]
    nud = ca.SX(L.nnu, 1)
    nud[L.nu["X2d"]] = X2dd
    nud[L.nu["w2"]] = R2.T @ alpha
    lam = []
    for k, (e, Di) in enumerate(zip(eff, Dinv, strict=True)):
        ud = Di @ (e["ru"] - e["cross"].T @ y)
        nud[L.nu["U1d" if k == 0 else "U3d"]] = ud
        # the effector's twist rate at the solved motion, its Newton-Euler, and the wrench
        # it passes on to the object moved to the contact point
        Gu = e["G"] @ ud
        wk = e["wd"] + alpha + Gu
        vk = e["vd"] + X2dd + ca.cross(alpha, e["r2"]) - ca.cross(alpha + Gu, e["r"])
        m, c, Ic, w = e["m"], e["c"], e["Ic"], e["w"]
        F = m * (vk + ca.cross(wk, c) + ca.cross(w, ca.cross(w, c)) - grav)
        T = Ic @ wk + ca.cross(w, Ic @ w) + ca.cross(c, F)
        f = tau[L.tau[f"arm{k + 1}_force"]] - F
        mom = tau[L.tau[f"arm{k + 1}_torque"]] - T - ca.cross(e["r"], f)
        lam.append(ca.vertcat(e["C"].T @ f, ca.dot(e["C"][:, 2], mom)))
    e1, e3 = eff
    qdot = ca.vertcat(
        e1["v"], _quat_rate_world(Q1, e1["w"]),
        X2d, _quat_rate_world(Q2, w2),
        e3["v"], _quat_rate_world(Q3, e3["w"]),
    )  # fmt: skip
    xdot = ca.vertcat(qdot, e1["Udot"], e3["Udot"], nud)
    R1, R3 = quat_rotation(Q1), quat_rotation(Q3)
    xi = ca.vertcat(e1["v"], R1.T @ e1["w"], X2d, w2b, e3["v"], R3.T @ e3["w"])
    twists = ((e1["v"], e1["w"]), (X2d, w2), (e3["v"], e3["w"]))
    assert xdot.numel() == L.nx and ca.vertcat(*lam).numel() == L.nlam
    return GlobalPlant(xdot, ca.vertcat(*lam), xi, twists)


def global_plant_function(g: GlobalSystem) -> ca.Function:
    """``(x, tau) -> (xdot (41), lambda (8), xi (18))``: :func:`global_plant` of ``g`` as a
    named Function (``<g.name>_lean_plant``)."""
    s, p = g.sym, global_plant(g)
    return ca.Function(
        f"{g.name}_lean_plant",
        [s.x, s.tau],
        [p.xdot, p.lam, p.xi],
        ["x", "tau"],
        ["xdot", "lambda", "xi"],
    )
