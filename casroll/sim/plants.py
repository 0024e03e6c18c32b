"""The true plant of a sweep: the system's dynamics with the object's mass properties and an
external push as *inputs* (so one compiled closed loop serves every run).

``ParametricPlant(system)`` keeps the system's geometry, arms and kinematics and replaces
the object's rigid-body terms by those of a body whose mass and inertia are symbols:

* ``theta`` (7) = ``[m, Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``: mass [kg] and inertia tensor about
  the centre of mass in body axes [kg m^2] of the *true* object (centre of mass where the
  model has it, ``system.obj_body.com``);
* ``wrench`` (6) = ``[F (3), T (3)]``: an external force [N] through the object's centre of
  mass and a torque [N m] about it, both in world axes (a push).

Dynamics (the same equations as :class:`~casroll.model.system.TwoArmSystem`, written in the
lean form of :mod:`casroll.control.law`; any arms, every size from ``system.layout``): with
``q' = S1 nu``, ``U' = S2 nu`` and the bias ``b = M S1' nu + V + G`` (the object's rows by
Newton-Euler on the symbolic body)::

    S1^T M S1 nu' = S1^T (E tau + Q_w - b)                     (nnu x nnu Cholesky)
    lambda = (A A^T)^-1 A (E tau + Q_w - b - M S1 nu')         (8x8 Cholesky)

with ``Q_w = [0; F; W(Phi2)^T (T + (R2 c) x F); 0]`` the generalised force of the push.
At ``theta`` of the model and no push these equal ``system.xdot`` and
``system.contact_forces`` (a second formulation: the tests hold them to 1e-10).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.rigid import RigidBody, W_rpy, rot_rpy
from casroll.model.symbolic import gram, reduced_solve, spd_solve
from casroll.model.system import TwoArmSystem

__all__ = ["N_THETA", "N_WRENCH", "ParametricPlant", "theta_of"]

#: Lengths of ``theta`` (mass, inertia tensor) and ``wrench`` (force, torque).
N_THETA, N_WRENCH = 7, 6


def theta_of(body: RigidBody) -> np.ndarray:
    """``[m, Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` of a :class:`RigidBody`."""
    inertia = np.asarray(body.inertia, float)
    return np.array(
        [
            body.mass,
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        ]
    )


def _inertia(theta) -> ca.SX:
    i = theta
    return ca.vertcat(
        ca.horzcat(i[1], i[4], i[5]), ca.horzcat(i[4], i[2], i[6]), ca.horzcat(i[5], i[6], i[3])
    )


@dataclass(frozen=True, eq=False)
class ParametricPlant:
    """``system`` with the object's mass properties and a push as inputs (module docstring).

    Functions: ``xdot(x, tau, theta, wrench) -> xdot`` and
    ``contact_forces(x, tau, theta, wrench) -> lambda`` (the true forces of the arms on the
    object, layout of ``casroll.control.forces``).
    """

    system: TwoArmSystem

    @property
    def theta_model(self) -> np.ndarray:
        """``theta`` of the model the system describes."""
        return theta_of(self.system.obj_body)

    @cached_property
    def _object_newton_euler(self) -> ca.Function:
        """``(Phi, Phid, Xdd, Phidd, theta) -> Q`` (6) of the symbolic object."""
        P, Pd, Xdd, Pdd = (ca.SX.sym(n, 3) for n in ("Phi", "Phid", "Xdd", "Phidd"))
        th = ca.SX.sym("theta", N_THETA)
        g = ca.DM(self.system.gravity)
        c = ca.DM(self.system.obj_body.com)
        R, W = rot_rpy(P), W_rpy(P)
        w = W @ Pd
        wd = W @ Pdd + ca.jtimes(w, P, Pd)
        wb, wdb = R.T @ w, R.T @ wd
        Ib = _inertia(th)
        acb = R.T @ (Xdd - g) + ca.cross(wdb, c) + ca.cross(wb, ca.cross(wb, c))
        Fb = th[0] * acb
        tb = Ib @ wdb + ca.cross(wb, Ib @ wb) + ca.cross(c, Fb)
        return ca.Function(
            "object_newton_euler",
            [P, Pd, Xdd, Pdd, th],
            [ca.vertcat(R @ Fb, W.T @ (R @ tb))],
            ["Phi", "Phid", "Xdd", "Phidd", "theta"],
            ["Q"],
        )

    @cached_property
    def _expr(self) -> dict:
        s = self.system
        L = s.layout  # the system's own sizes (joint-space arms: their joints and torques)
        x = ca.SX.sym("x", L.nx)
        tau = ca.SX.sym("tau", L.ntau)
        th = ca.SX.sym("theta", N_THETA)
        wr = ca.SX.sym("wrench", N_WRENCH)
        Q, P = L.q, L.pose  # the object's pose: in q, and on its own (X2, Phi2)
        q, U, nu = x[L.x["q"]], x[L.x["U"]], x[L.x["nu"]]
        S1, S2 = s.S1(q, U), s.S2(q, U)
        qd, Ud = S1 @ nu, S2 @ nu
        S1dnu = ca.jtimes(S1 @ nu, ca.vertcat(q, U), ca.vertcat(qd, Ud))
        M, V, G, E = s.dynamics_terms(x)
        obj = Q["object"]
        # The object's block of M is the Jacobian of its (affine) Newton-Euler in q''.
        ne = self._object_newton_euler
        qdd_sym = ca.SX.sym("qdd_obj", 6)
        Mo = ca.jacobian(
            ne(q[Q["Phi2"]], qd[Q["Phi2"]], qdd_sym[P["X2"]], qdd_sym[P["Phi2"]], th), qdd_sym
        )
        Mo = ca.substitute(Mo, qdd_sym, ca.DM.zeros(6))
        M = ca.SX(M)
        M[obj, obj] = Mo
        bias = M @ S1dnu + V + G  # arm rows as the system has them ...
        bias[obj] = ne(q[Q["Phi2"]], qd[Q["Phi2"]], S1dnu[Q["X2"]], S1dnu[Q["Phi2"]], th)  # here
        R2 = rot_rpy(q[Q["Phi2"]])
        F, T = wr[0:3], wr[3:6]
        Qw = ca.SX.zeros(L.nq)
        Qw[Q["X2"]] = F
        Qw[Q["Phi2"]] = W_rpy(q[Q["Phi2"]]).T @ (T + ca.cross(R2 @ ca.DM(s.obj_body.com), F))
        rhs = E @ tau + Qw - bias
        nud = reduced_solve(S1, M, rhs)  # S1^T M S1 nu' = S1^T rhs
        A = s.A(q, U)
        lam = spd_solve(gram(A.T), A @ (rhs - M @ (S1 @ nud)))  # (A A^T) lam = A r
        return {
            "x": x,
            "tau": tau,
            "theta": th,
            "wrench": wr,
            "xdot": ca.vertcat(qd, Ud, nud),
            "lam": lam,
        }

    def _fn(self, label: str, out: str) -> ca.Function:
        e = self._expr
        return ca.Function(
            f"{self.system.name}_plant_{label}",
            [e["x"], e["tau"], e["theta"], e["wrench"]],
            [e[out]],
            ["x", "tau", "theta", "wrench"],
            [label if out != "lam" else "lambda"],
        )

    @cached_property
    def xdot(self) -> ca.Function:
        """``(x, tau, theta, wrench) -> xdot`` (nx) of the true plant."""
        return self._fn("xdot", "xdot")

    @cached_property
    def contact_forces(self) -> ca.Function:
        """``(x, tau, theta, wrench) -> lambda`` (8): the true contact forces."""
        return self._fn("contact_forces", "lam")

    @cached_property
    def dynamics(self) -> ca.Function:
        """``(x, tau, theta, wrench) -> (xdot, lambda)`` (one Function, shared terms)."""
        e = self._expr
        return ca.Function(
            f"{self.system.name}_plant_dynamics",
            [e["x"], e["tau"], e["theta"], e["wrench"]],
            [e["xdot"], e["lam"]],
            ["x", "tau", "theta", "wrench"],
            ["xdot", "lambda"],
        )
