"""The planning model: rolling kinematics, object Newton-Euler, inverse dynamics (SX).

Why not the full dynamics ``nu' = (S1^T M S1)^-1 (...)``: that inverse is badly conditioned
and its derivatives are large. The planner instead treats the accelerations ``a = nu'`` and
the contact forces ``lambda`` as free variables and ties them together with the parts of
``M q'' + V + G = E tau - A^T lambda`` (paper eq. 37) that matter:

* the state ``z = [q, U, nu]`` (the layout of the system, ``system.layout.x``; 38 for the
  paper's set-up) moves by the rolling kinematics ``q' = S1(q, U) nu``,
  ``U' = S2(q, U) nu``, ``nu' = a``;
* ``q'' = S1 a + S1' nu``;
* object rows (block ``object`` of ``q``; no arm acts on the object, ``E_obj = 0``): the
  object's Newton-Euler equations ``(M q'' + V + G + A^T lambda)_obj = 0`` (6 equations
  for the 8 entries of ``lambda``; the 2 free directions are the internal force);
* arm rows (blocks ``arm1``, ``arm2``): the arms' inputs by inverse dynamics,
  ``tau = E_arm^-1 (M q'' + V + G + A^T lambda)_arm`` -- joint torques for joint-space
  arms -- used for the torque bounds.

``lambda = [F1x, F1y, F1z, M1z, F2x, F2y, F2z, M2z]`` are the forces [N] and normal moments
[N m] of the arms on the object in the object's contact frames (outward normal ``z``), so
the compressive normal force is ``fn_k = -F_kz``.

All Functions take ``z`` (nx), ``a`` (nnu) and ``lam`` (8); ``newton_euler`` also the
object's mass properties ``theta = [m, Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` (7; kg, kg m^2 about
the centre of mass in body axes, :func:`casroll.sim.plants.theta_of`).

The object's mass and inertia are an *input* (``parametric=True``, the default): its
Newton-Euler rows are those of :class:`casroll.sim.plants.ParametricPlant` (the same
equations on a symbolic body; the object's rows of ``M q'' + V + G`` involve no other
body), so the generated C of the planner does not contain them and one compiled library
serves every object mass. ``parametric=False`` keeps the model's numbers as constants
(the former build; ``theta`` is then ignored): the reference the parametric build is
checked against.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.control.law import OUTPUT_II, Tracker
from casroll.model.layout import LAMBDA, Layout
from casroll.model.system import TwoArmSystem
from casroll.sim.plants import N_THETA, ParametricPlant, theta_of

__all__ = ["PlanningModel"]


@dataclass(frozen=True, eq=False)
class PlanningModel:
    """Symbolic pieces of the planner for one :class:`~casroll.model.system.TwoArmSystem`.

    Named Functions (shapes in brackets, from :attr:`layout`):

    * ``rates``: ``(z[nx], a[nnu]) -> zdot[nx]`` = ``[S1 nu; S2 nu; a]``
    * ``newton_euler``: ``(z, a, lam[8], theta[7]) -> r[6]`` object residual [N,
      generalised N m] of an object of mass properties ``theta``
    * ``arm_forces``: ``(z, a, lam) -> tau[ntau]`` inverse dynamics of the arms
    * ``output_ii``: ``(z, a) -> (y, yd, ydd)``: ``y = [X2, Phi2, u2, v2, u4, v4]`` (plus
      the posture outputs of redundant arms) and its first two time derivatives along
      ``nu`` and ``a``
    * ``contact_rates``: ``(z) -> Ud[10]`` = ``S2 nu``
    """

    system: TwoArmSystem
    #: The object's mass properties as the input ``theta`` (module docstring).
    parametric: bool = True

    @property
    def theta(self) -> np.ndarray:
        """``theta`` (7) of the system's own object (the value of the input for this model)."""
        return theta_of(self.system.obj_body)

    def weight_of(self, theta) -> ca.SX | float:
        """The object's weight ``m |g|`` [N] for the mass properties ``theta`` (SX when
        :attr:`parametric`, else the model's :attr:`weight`)."""
        if not self.parametric:
            return self.weight
        return theta[0] * float(np.linalg.norm(self.system.gravity))

    @property
    def layout(self) -> Layout:
        return self.system.layout

    @cached_property
    def sym(self) -> dict[str, ca.SX]:
        s, L = self.system.sym, self.layout
        return {
            "x": s.x,
            "q": s.q,
            "U": s.U,
            "nu": s.nu,
            "a": ca.SX.sym("a", L.nnu),
            "lam": ca.SX.sym("lam", LAMBDA.size),
            "theta": ca.SX.sym("theta", N_THETA),
        }

    @cached_property
    def _expr(self) -> dict[str, ca.SX]:
        sys_, L = self.system, self.layout
        kin, dyn = sys_.kinematics, sys_.dynamics
        s = self.sym
        z, q, U, nu, a, lam = s["x"], s["q"], s["U"], s["nu"], s["a"], s["lam"]
        S1, S2 = kin.S1, kin.S2
        zdot = ca.vertcat(S1 @ nu, S2 @ nu, a)
        qdd = S1 @ a + dyn.S1dnu
        M, V, G, A = dyn.M, dyn.V, dyn.G, kin.A
        r = M @ qdd + V + G + A.T @ lam
        obj = L.q["object"]
        if self.parametric:  # the object's rows on the symbolic body (ParametricPlant's)
            _, P2 = sys_.object_pose(q)
            _, P2d = sys_.object_pose(S1 @ nu)
            X2dd, P2dd = sys_.object_pose(qdd)
            ne_obj = ParametricPlant(sys_)._object_newton_euler
            ne = ne_obj(P2, P2d, X2dd, P2dd, s["theta"]) + (A.T @ lam)[obj]
        else:
            ne = r[obj]
        taus = []
        for k, arm in enumerate(sys_.arms):
            rk = r[L.q[f"arm{k + 1}"]]
            Ek = arm.input_map(sys_.arm_coordinates(q, k + 1))
            taus.append(rk if Ek is None else ca.solve(Ek, rk))
        tau = ca.vertcat(*taus)
        Ud = S2 @ nu
        # Output II and the posture outputs: y' and y'' along (q', U', nu') = zdot.
        h = Tracker(sys_, OUTPUT_II)._h()
        qU, qUd = ca.vertcat(q, U), ca.vertcat(kin.qdot, kin.Udot)
        y = h
        yd = ca.jtimes(h, qU, qUd)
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
        return self._fn("newton_euler", ["x", "a", "lam", "theta"], ["ne"])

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
        return -lam[..., LAMBDA.indices(("F1z", "F2z"))]
