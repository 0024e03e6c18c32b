"""The planning model: rolling kinematics, object Newton-Euler, inverse dynamics (SX).

Why not the full dynamics ``nu' = (S1^T M S1)^-1 (...)``: that inverse is badly conditioned
and its derivatives are large. The planner instead treats the accelerations ``a = nu'`` and
the contact forces ``lambda`` as free variables and ties them together with the parts of
``M q'' + V + G = E tau - A^T lambda`` (paper eq. 37) that matter:

* the state ``z = [q (18), U (10), nu (10)]`` (38, the layout of ``casroll.system``) moves
  by the rolling kinematics ``q' = S1(q, U) nu``, ``U' = S2(q, U) nu``, ``nu' = a``;
* ``q'' = S1 a + S1' nu``;
* object rows 6:12 (no arm acts on the object, ``E[6:12] = 0``): the object's
  Newton-Euler equations ``(M q'' + V + G + A^T lambda)[6:12] = 0`` (6 equations for the
  8 entries of ``lambda``; the 2 free directions are the internal force);
* arm rows 0:6 and 12:18: the arm forces by inverse dynamics,
  ``tau = E_arm^-1 (M q'' + V + G + A^T lambda)[arm rows]`` -- used only for torque bounds.

``lambda = [F1x, F1y, F1z, M1z, F2x, F2y, F2z, M2z]`` are the forces [N] and normal moments
[N m] of the arms on the object in the object's contact frames (outward normal ``z``), so
the compressive normal force is ``fn_k = -F_kz``.

All Functions take ``z`` (38), ``a`` (10) and ``lam`` (8).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.system import NLAM, NNU, TwoArmSystem

__all__ = ["ARM_ROWS", "OBJECT_ROWS", "PlanningModel"]

#: Rows of q (and of the dynamics) that belong to the object and to the two arms.
OBJECT_ROWS = list(range(6, 12))
ARM_ROWS = list(range(0, 6)) + list(range(12, 18))

#: Indices of the output-II components of U (u2, v2, u4, v4) and of the effector loci.
U_OBJECT = [2, 3, 7, 8]
U_EFFECTOR = [0, 1, 5, 6]


@dataclass(frozen=True, eq=False)
class PlanningModel:
    """Symbolic pieces of the planner for one :class:`~casroll.system.TwoArmSystem`.

    Named Functions (shapes in brackets):

    * ``rates``: ``(z[38], a[10]) -> zdot[38]`` = ``[S1 nu; S2 nu; a]``
    * ``newton_euler``: ``(z, a, lam[8]) -> r[6]`` object residual [N, generalised N m]
    * ``arm_forces``: ``(z, a, lam) -> tau[12]`` inverse dynamics of the arms
    * ``output_ii``: ``(z, a) -> (y[10], yd[10], ydd[10])``: ``y = [X2, Phi2, u2, v2, u4,
      v4]`` and its first two time derivatives along ``nu`` and ``a``
    * ``contact_rates``: ``(z) -> Ud[10]`` = ``S2 nu``
    """

    system: TwoArmSystem

    @cached_property
    def sym(self) -> dict[str, ca.SX]:
        s = self.system.sym
        return {
            "x": s["x"],
            "q": s["q"],
            "U": s["U"],
            "nu": s["nu"],
            "a": ca.SX.sym("a", NNU),
            "lam": ca.SX.sym("lam", NLAM),
        }

    @cached_property
    def _expr(self) -> dict[str, ca.SX]:
        sys_ = self.system
        kin, dyn = sys_._kin, sys_._dyn
        s = self.sym
        z, q, U, nu, a, lam = s["x"], s["q"], s["U"], s["nu"], s["a"], s["lam"]
        S1, S2 = kin["S1"], kin["S2"]
        zdot = ca.vertcat(S1 @ nu, S2 @ nu, a)
        qdd = S1 @ a + dyn["S1dnu"]
        M, V, G, E, A = dyn["M"], dyn["V"], dyn["G"], dyn["E"], kin["A"]
        r = M @ qdd + V + G + A.T @ lam
        ne = r[OBJECT_ROWS]
        E_arm = E[ARM_ROWS, :]
        if E_arm.is_constant() and np.allclose(np.array(ca.DM(E_arm)), np.eye(12)):
            tau = r[ARM_ROWS]
        else:
            tau = ca.solve(E_arm, r[ARM_ROWS])
        Ud = S2 @ nu
        # Output II: y = [q[6:12], U[2:4], U[7:9]]; y' and y'' along (q', U', nu') = zdot.
        y = ca.vertcat(q[6:12], U[U_OBJECT])
        yd = ca.vertcat(nu[0:6], Ud[U_OBJECT])
        ydd = ca.jtimes(yd, z, zdot)
        return {"zdot": zdot, "ne": ne, "tau": tau, "y": y, "yd": yd, "ydd": ydd, "Ud": Ud}

    def _fn(self, label: str, ins: list[str], outs: list[str]) -> ca.Function:
        s, e = self.sym, self._expr
        return ca.Function(
            f"{self.system.name}_plan_{label}",
            [s[k] for k in ins],
            [e[k] for k in outs],
            ["z" if k == "x" else k for k in ins],
            outs,
        )

    @cached_property
    def rates(self) -> ca.Function:
        return self._fn("rates", ["x", "a"], ["zdot"])

    @cached_property
    def newton_euler(self) -> ca.Function:
        return self._fn("newton_euler", ["x", "a", "lam"], ["ne"])

    @cached_property
    def arm_forces(self) -> ca.Function:
        return self._fn("arm_forces", ["x", "a", "lam"], ["tau"])

    @cached_property
    def output_ii(self) -> ca.Function:
        return self._fn("output_ii", ["x", "a"], ["y", "yd", "ydd"])

    @cached_property
    def contact_rates(self) -> ca.Function:
        return self._fn("contact_rates", ["x"], ["Ud"])

    @property
    def weight(self) -> float:
        """Weight of the object ``m |g|`` [N] (the force scale of costs and constraints)."""
        return float(self.system.obj_body.mass * np.linalg.norm(self.system.gravity))

    @staticmethod
    def normal_forces(lam) -> np.ndarray:
        """``fn`` (..., 2) [N] from ``lam`` (..., 8)."""
        lam = np.asarray(lam, dtype=float)
        return -lam[..., [2, 6]]
