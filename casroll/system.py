"""The two-arm rolling system of Sarkar, Yun & Kumar (1997), Secs. IV-V, in CasADi SX.

Bodies: 1 = effector of arm 1, 2 = the object, 3 = effector of arm 2. Contact 1 is between
effector 1 and the object, contact 2 between effector 2 and the object.

Vector layout (opty-style; every index below is fixed)
------------------------------------------------------
``q`` (18): generalised coordinates, positions [m] and roll-pitch-yaw angles [rad]::

    q = [X1 (0:3), Phi1 (3:6), X2 (6:9), Phi2 (9:12), X3 (12:15), Phi3 (15:18)]

``U`` (10): contact coordinates [chart units, rad]::

    U = [U1 = (u1, v1) (0:2), U2 = (u2, v2) (2:4), psi1 (4),
         U3 = (u3, v3) (5:7), U4 = (u4, v4) (7:9), psi2 (9)]

  ``U1`` on effector 1, ``U2`` on the object at contact 1, ``U3`` on effector 2, ``U4`` on
  the object at contact 2 (so ``U[0:5]`` and ``U[5:10]`` are the ``U`` of each
  :class:`~casroll.contact.Contact`).
``nu`` (10): independent velocities ``[X2', Phi2', U1', U3']`` (paper eq. 46).
``x`` (38): state ``[q (0:18), U (18:28), nu (28:38)]``.
``tau`` (12): ``[tau1 (0:6), tau3 (6:12)]``, generalised forces of the arms (see
``casroll.arms``).
``lambda`` (8): ``[F1x, F1y, F1z, M1z, F2x, F2y, F2z, M2z]``: force [N] and moment about
the normal [N m] *of each arm on the object*, in the object's contact frame (``c2`` at
contact 1, ``c4`` at contact 2). The frame's z axis is the object's outward normal, so a
pushing (compressive) contact has ``Fz < 0``; the normal force is ``fn = -Fz``.

Model
-----
* Constraints (pure rolling, no spin): for each contact the velocity of the effector's
  material point at the contact relative to the object's, in the object's contact frame
  (3 rows: the normal one keeps contact, the tangential ones forbid slip) and the relative
  spin about the normal (1 row). Stacked: ``A(q, U) q' = 0``, ``A`` 8x18. Built from the
  relative velocity of the contact points so that its multipliers ``lambda`` are the
  physical contact forces (the paper's ``A4 = A2 A3`` has the same null space, not the
  same multipliers).
* ``q' = S1 nu`` and ``U' = S2 nu`` by composing the pure-rolling contact kinematics
  (:meth:`Contact.rolling_from_effector_sym`) with rigid-body velocity transfer:
  ``A S1 = 0`` exactly. ``S2 = A3 S1`` with ``A3`` the first-order contact map.
* Dynamics ``M q'' + V + G = E tau - A^T lambda`` (eq. 37; ``G`` gravity kept apart
  from the paper's ``V``), projected with ``S1^T``::

      nu' = (S1^T M S1)^-1 (S1^T E tau - S1^T (M S1' nu + V + G))
      x'  = f(x) + g(x) tau,  f = [S1 nu; S2 nu; f3],  g = [0; 0; g3]     (eq. 45)

  with ``S1' nu`` by symbolic differentiation along ``(q', U') = (S1 nu, S2 nu)``.
* Contact forces: ``A^T lambda = E tau - V - G - M q''`` has an exact solution because
  its left side lies in the range of ``A^T`` (``S1^T`` annihilates it):
  ``lambda = (A A^T)^-1 A (E tau - V - G - M q'')``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll import solids
from casroll.arms import OperationalArm, RigidEffector
from casroll.contact import Contact, c2_R_c1
from casroll.defaults import DEFAULTS
from casroll.geometry import Plane, Sphere, Surface, check_name
from casroll.rigid import PITCH_LIMIT, RigidBody, W_inv, W_rpy, rot_rpy, rpy_from_matrix

__all__ = ["NLAM", "NNU", "NQ", "NTAU", "NU", "NX", "TwoArmSystem", "paper_system"]

NQ, NU, NNU, NX, NTAU, NLAM = 18, 10, 10, 38, 12, 8

#: Slices of the state vector x.
Q, UU, NUV = slice(0, 18), slice(18, 28), slice(28, 38)


def _pose(q, body: int):
    """``(X, Phi)`` of body 1, 2 or 3 from ``q``."""
    k = 6 * (body - 1)
    return q[k : k + 3], q[k + 3 : k + 6]


@dataclass(frozen=True, eq=False)
class TwoArmSystem:
    """Two arms rolling a passive object (any smooth effector and object surfaces).

    Parameters
    ----------
    effector1, obj, effector2 : Surface
        Surfaces of effector 1, the object and effector 2, each in its body frame. The
        object frame's origin should be its centre of mass (set ``obj_body.com`` otherwise).
    obj_body : RigidBody
        Mass properties of the object.
    arm1, arm2 : OperationalArm
        Operational-space dynamics of the two arms (default :class:`RigidEffector`).
    gravity : 3-tuple
        Gravity vector in the inertial frame [m/s^2].
    name : str
        Prefix of every Function name (and of generated code).

    All exported quantities are named ``casadi.Function`` attributes; see the module
    docstring for the layout of ``q, U, nu, x, tau, lambda``.
    """

    effector1: Surface
    obj: Surface
    effector2: Surface
    obj_body: RigidBody
    arm1: OperationalArm
    arm2: OperationalArm
    gravity: tuple = (0.0, 0.0, -9.81)
    name: str = "two_arm"

    # ------------------------------------------------------------------ contacts
    @cached_property
    def contacts(self) -> tuple[Contact, Contact]:
        return (
            Contact(self.effector1, self.obj, f"{self.name}_c1"),
            Contact(self.effector2, self.obj, f"{self.name}_c2"),
        )

    # ------------------------------------------------------------------ symbols
    @cached_property
    def sym(self) -> dict[str, ca.SX]:
        """The SX symbols ``q, U, nu, x, tau, qd`` (``qd`` a free 18-vector for ``q'``)."""
        q, U, nu = ca.SX.sym("q", NQ), ca.SX.sym("U", NU), ca.SX.sym("nu", NNU)
        return {
            "q": q,
            "U": U,
            "nu": nu,
            "x": ca.vertcat(q, U, nu),
            "tau": ca.SX.sym("tau", NTAU),
            "qd": ca.SX.sym("qd", NQ),
        }

    # ------------------------------------------------------------------ kinematics
    def _contact_geometry(self, q, U, k: int):
        """World quantities at contact k (0 or 1) from the object's side and the effector's."""
        a = 1 if k == 0 else 3
        Uc = U[5 * k : 5 * k + 5]
        X2, P2 = _pose(q, 2)
        Xa, Pa = _pose(q, a)
        R2, Ra = rot_rpy(P2), rot_rpy(Pa)
        eff = self.effector1 if k == 0 else self.effector2
        so = self.obj.symbolic(Uc[2], Uc[3])
        se = eff.symbolic(Uc[0], Uc[1])
        return {
            "Uc": Uc,
            "Xa": Xa,
            "Pa": Pa,
            "Ra": Ra,
            "X2": X2,
            "P2": P2,
            "R2": R2,
            "p_obj": X2 + R2 @ so["p"],
            "C_obj": R2 @ so["frame"],
            "p_eff": Xa + Ra @ se["p"],
            "C_eff": Ra @ se["frame"],
        }

    @cached_property
    def _kin(self) -> dict[str, ca.SX]:
        s = self.sym
        q, U, nu = s["q"], s["U"], s["nu"]
        X2d, P2d = nu[0:3], nu[3:6]
        X2, P2 = _pose(q, 2)
        w2 = W_rpy(P2) @ P2d
        qdot = [None] * 6
        qdot[2], qdot[3] = X2d, P2d
        Udot = []
        for k in range(2):
            geo = self._contact_geometry(q, U, k)
            U1d = nu[6 + 2 * k : 8 + 2 * k]
            w_rel, Ucd = self.contacts[k].rolling_from_effector_sym(geo["Uc"], U1d)
            wa = w2 + geo["C_obj"] @ w_rel
            pc = geo["p_obj"]
            Xad = X2d + ca.cross(w2, pc - X2) - ca.cross(wa, pc - geo["Xa"])
            i = 0 if k == 0 else 4
            qdot[i], qdot[i + 1] = Xad, W_inv(geo["Pa"]) @ wa
            Udot.append(Ucd)
        qdot = ca.vertcat(*qdot)
        Udot = ca.vertcat(*Udot)
        S1 = ca.jacobian(qdot, nu)
        S2 = ca.jacobian(Udot, nu)
        # Constraint rows from a free q' (contact-point relative velocity and spin).
        qd = s["qd"]
        rows = []
        A3_rows = []
        for k in range(2):
            a = 1 if k == 0 else 3
            geo = self._contact_geometry(q, U, k)
            Xad, Pad = _pose(qd, a)
            wa = W_rpy(geo["Pa"]) @ Pad
            w2f = W_rpy(P2) @ qd[9:12]
            pc = geo["p_obj"]
            va = Xad + ca.cross(wa, pc - geo["Xa"])
            v2 = qd[6:9] + ca.cross(w2f, pc - X2)
            C = geo["C_obj"]
            Vrel = C.T @ (va - v2)
            wrel = C.T @ (wa - w2f)
            rows += [Vrel, wrel[2]]
            Ucd, _ = self.contacts[k].first_order_sym(geo["Uc"], Vrel, wrel)
            A3_rows.append(Ucd)
        A = ca.jacobian(ca.vertcat(*rows), qd)
        A3 = ca.jacobian(ca.vertcat(*A3_rows), qd)
        return {"S1": S1, "S2": S2, "qdot": qdot, "Udot": Udot, "A": A, "A3": A3}

    # ------------------------------------------------------------------ dynamics
    @cached_property
    def _dyn(self) -> dict[str, ca.SX]:
        s = self.sym
        q, U, nu, tau = s["q"], s["U"], s["nu"], s["tau"]
        kin = self._kin
        S1, S2 = kin["S1"], kin["S2"]
        qd = S1 @ nu
        blocks = []
        for b, model in ((1, self.arm1), (2, None), (3, self.arm2)):
            X, P = _pose(q, b)
            k = 6 * (b - 1)
            Xd, Pd = qd[k : k + 3], qd[k + 3 : k + 6]
            if model is None:
                M, V, G = self.obj_body.lagrange_terms(X, P, Xd, Pd, self.gravity)
                JT = ca.SX.zeros(6, 6)
            else:
                M, V, G, JT = model.terms(X, P, Xd, Pd, self.gravity)
            blocks.append((M, V, G, JT))
        M = ca.diagcat(*[b[0] for b in blocks])
        V = ca.vertcat(*[b[1] for b in blocks])
        G = ca.vertcat(*[b[2] for b in blocks])
        E = ca.vertcat(
            ca.horzcat(blocks[0][3], ca.SX.zeros(6, 6)),
            ca.SX.zeros(6, 12),
            ca.horzcat(ca.SX.zeros(6, 6), blocks[2][3]),
        )
        # S1' nu along the motion: differentiate S1 nu (nu held) along (q', U').
        S1dnu = ca.jtimes(S1 @ nu, ca.vertcat(q, U), ca.vertcat(qd, S2 @ nu))
        Meff = S1.T @ M @ S1
        rhs_f = -S1.T @ (M @ S1dnu + V + G)
        rhs_g = S1.T @ E
        sol = ca.solve(Meff, ca.horzcat(rhs_f, rhs_g))
        f3, g3 = sol[:, 0], sol[:, 1:]
        nud = f3 + g3 @ tau
        qdd = S1 @ nud + S1dnu
        A = kin["A"]
        r = E @ tau - V - G - M @ qdd
        lam = ca.solve(A @ A.T, A @ r)
        # Energies (for conservation checks).
        T = 0.0
        Pot = 0.0
        for b, arm in ((1, self.arm1), (2, None), (3, self.arm2)):
            X, P = _pose(q, b)
            k = 6 * (b - 1)
            if arm is None:
                Tk = self.obj_body.kinetic(X, P, qd[k : k + 3], qd[k + 3 : k + 6])
                Pk = self.obj_body.potential(X, P, self.gravity)
            else:
                Tk, Pk = arm.energy(X, P, qd[k : k + 3], qd[k + 3 : k + 6], self.gravity)
            T, Pot = T + Tk, Pot + Pk
        return {
            "M": M,
            "V": V,
            "G": G,
            "E": E,
            "S1dnu": S1dnu,
            "Meff": Meff,
            "f3": f3,
            "g3": g3,
            "nud": nud,
            "qdd": qdd,
            "lam": lam,
            "T": T,
            "Pot": Pot,
        }

    # ------------------------------------------------------------------ Functions
    def _fn(self, label, ins, outs, names_in, names_out) -> ca.Function:
        return ca.Function(f"{self.name}_{label}", ins, outs, names_in, names_out)

    @cached_property
    def A(self) -> ca.Function:
        """``(q, U) -> A``: constraint matrix (8x18), ``A q' = 0``."""
        s = self.sym
        return self._fn("A", [s["q"], s["U"]], [self._kin["A"]], ["q", "U"], ["A"])

    @cached_property
    def A3(self) -> ca.Function:
        """``(q, U) -> A3``: first-order contact map (10x18), ``U' = A3 q'`` (eq. 32)."""
        s = self.sym
        return self._fn("A3", [s["q"], s["U"]], [self._kin["A3"]], ["q", "U"], ["A3"])

    @cached_property
    def S1(self) -> ca.Function:
        """``(q, U) -> S1``: 18x10, ``q' = S1 nu``, ``A S1 = 0``."""
        s = self.sym
        return self._fn("S1", [s["q"], s["U"]], [self._kin["S1"]], ["q", "U"], ["S1"])

    @cached_property
    def S2(self) -> ca.Function:
        """``(q, U) -> S2``: 10x10, ``U' = S2 nu``."""
        s = self.sym
        return self._fn("S2", [s["q"], s["U"]], [self._kin["S2"]], ["q", "U"], ["S2"])

    @cached_property
    def dynamics_terms(self) -> ca.Function:
        """``x -> (M[18x18], V[18], G[18], E[18x12])`` along the constrained motion."""
        s, d = self.sym, self._dyn
        return self._fn(
            "dynamics_terms",
            [s["x"]],
            [d["M"], d["V"], d["G"], d["E"]],
            ["x"],
            ["M", "V", "G", "E"],
        )

    @cached_property
    def f(self) -> ca.Function:
        """``x -> f``: drift (38) of ``x' = f(x) + g(x) tau``."""
        s, k, d = self.sym, self._kin, self._dyn
        out = ca.vertcat(k["S1"] @ s["nu"], k["S2"] @ s["nu"], d["f3"])
        return self._fn("f", [s["x"]], [out], ["x"], ["f"])

    @cached_property
    def g(self) -> ca.Function:
        """``x -> g``: input matrix (38x12) of ``x' = f(x) + g(x) tau``."""
        s, d = self.sym, self._dyn
        out = ca.vertcat(ca.SX.zeros(NQ + NU, NTAU), d["g3"])
        return self._fn("g", [s["x"]], [out], ["x"], ["g"])

    @cached_property
    def xdot(self) -> ca.Function:
        """``(x, tau) -> xdot`` (38): the full state derivative."""
        s, k, d = self.sym, self._kin, self._dyn
        out = ca.vertcat(k["S1"] @ s["nu"], k["S2"] @ s["nu"], d["nud"])
        return self._fn("xdot", [s["x"], s["tau"]], [out], ["x", "tau"], ["xdot"])

    @cached_property
    def contact_forces(self) -> ca.Function:
        """``(x, tau) -> (lambda[8], qdd[18])``: forces of the arms on the object, ``q''``."""
        s, d = self.sym, self._dyn
        return self._fn(
            "contact_forces",
            [s["x"], s["tau"]],
            [d["lam"], d["qdd"]],
            ["x", "tau"],
            ["lambda", "qdd"],
        )

    @cached_property
    def energy(self) -> ca.Function:
        """``x -> (kinetic, potential)`` [J] of the three bodies."""
        s, d = self.sym, self._dyn
        return self._fn("energy", [s["x"]], [d["T"], d["Pot"]], ["x"], ["kinetic", "potential"])

    @cached_property
    def residuals(self) -> ca.Function:
        """``x -> (gap[6], normal[6], psi[4], slip[6], spin[2])``: consistency residuals.

        Computed with each body's own chart point, so they measure drift: ``gap`` is the
        world vector between the effector and object contact points [m], ``normal`` the sum
        of the two unit normals, ``psi`` the mismatch of ``(cos psi, sin psi)`` with the
        frame angle, ``slip`` the relative velocity of the two material points [m/s] and
        ``spin`` the relative angular velocity about the normal [rad/s].
        """
        s = self.sym
        q, U, nu = s["q"], s["U"], s["nu"]
        qd = self._kin["S1"] @ nu
        gap, nrm, psi, slip, spin = [], [], [], [], []
        for k in range(2):
            a = 1 if k == 0 else 3
            geo = self._contact_geometry(q, U, k)
            Co, Ce = geo["C_obj"], geo["C_eff"]
            gap.append(geo["p_eff"] - geo["p_obj"])
            nrm.append(Ce[:, 2] + Co[:, 2])
            ps = geo["Uc"][4]
            psi.append(
                ca.vertcat(
                    ca.cos(ps) - ca.dot(Ce[:, 0], Co[:, 0]), ca.sin(ps) + ca.dot(Ce[:, 0], Co[:, 1])
                )
            )
            Xad, Pad = _pose(qd, a)
            wa = W_rpy(geo["Pa"]) @ Pad
            w2 = W_rpy(geo["P2"]) @ qd[9:12]
            va = Xad + ca.cross(wa, geo["p_eff"] - geo["Xa"])
            v2 = qd[6:9] + ca.cross(w2, geo["p_obj"] - geo["X2"])
            slip.append(va - v2)
            spin.append(ca.dot(wa - w2, Co[:, 2]))
        return self._fn(
            "residuals",
            [s["x"]],
            [
                ca.vertcat(*gap),
                ca.vertcat(*nrm),
                ca.vertcat(*psi),
                ca.vertcat(*slip),
                ca.vertcat(*spin),
            ],
            ["x"],
            ["gap", "normal", "psi", "slip", "spin"],
        )

    @cached_property
    def singularity_measures(self) -> ca.Function:
        """``x -> (chart[4], pitch[3], curvature[2])``: all tend to 0 at a singularity.

        ``chart``: regularity (:meth:`Surface.regularity`) at U1, U2, U3, U4; ``pitch``:
        ``|cos(pitch)|`` of effector 1, the object, effector 2; ``curvature``:
        ``|det(H1~ + H2)|`` per contact [1/m^2] (0 where the surfaces conform).
        """
        s = self.sym
        q, U = s["q"], s["U"]
        surfs = [(self.effector1, 0), (self.obj, 2), (self.effector2, 5), (self.obj, 7)]
        reg = [srf.regularity(U[i], U[i + 1]) for srf, i in surfs]
        pitch = [ca.fabs(ca.cos(q[6 * b + 4])) for b in range(3)]
        curv = [
            ca.fabs(self.contacts[k].relative_curvature_det(U[5 * k : 5 * k + 5])) for k in range(2)
        ]
        return self._fn(
            "singularity_measures",
            [s["x"]],
            [ca.vertcat(*reg), ca.vertcat(*pitch), ca.vertcat(*curv)],
            ["x"],
            ["chart", "pitch", "curvature"],
        )

    # ------------------------------------------------------------------ states
    def consistent_state(self, X2, Phi2, Uc1, Uc2, nu=None) -> np.ndarray:
        """A state ``x`` (38,) with both contacts touching and normals opposed.

        The object pose ``(X2, Phi2)`` and the contact coordinates ``Uc1 = U[0:5]``,
        ``Uc2 = U[5:10]`` are chosen; the effector poses follow. ``nu`` defaults to 0.

        Raises
        ------
        ValueError
            If a contact sits at a singular chart point, or an effector's orientation has
            pitch +-pi/2 (choose another ``psi``).
        """
        X2 = np.asarray(X2, float).reshape(3)
        Phi2 = np.asarray(Phi2, float).reshape(3)
        U = np.concatenate([np.asarray(Uc1, float).reshape(5), np.asarray(Uc2, float).reshape(5)])
        if abs(np.cos(Phi2[1])) < PITCH_LIMIT:
            raise ValueError("object: pitch +-pi/2 is the roll-pitch-yaw singularity")
        R2 = np.array(rot_rpy(Phi2))
        poses = []
        for k, eff in enumerate((self.effector1, self.effector2)):
            Uc = U[5 * k : 5 * k + 5]
            so, se = self.obj.evaluate(Uc[2], Uc[3]), eff.evaluate(Uc[0], Uc[1])
            pc = X2 + R2 @ so["p"].ravel()
            Ceff = R2 @ so["frame"] @ np.array(c2_R_c1(Uc[4]))
            Ra = Ceff @ se["frame"].T
            Pa = rpy_from_matrix(Ra, f"effector {k + 1}")
            poses.append((pc - Ra @ se["p"].ravel(), Pa))
        q = np.concatenate([poses[0][0], poses[0][1], X2, Phi2, poses[1][0], poses[1][1]])
        nu = np.zeros(NNU) if nu is None else np.asarray(nu, float).reshape(NNU)
        return np.concatenate([q, U, nu])

    def consistency(self, x) -> dict[str, float]:
        """Max-abs of each residual of :attr:`residuals` at ``x`` (38,)."""
        out = self.residuals(x=np.asarray(x, float))
        return {k: float(np.max(np.abs(np.array(v)))) for k, v in out.items()}

    def check_state(self, x, tol: float = 1e-8) -> None:
        """Raise ``ValueError`` naming the cause if ``x`` is not a consistent state."""
        x = np.asarray(x, dtype=float)
        if x.shape != (NX,):
            raise ValueError(
                f"state must have shape ({NX},) = [q(18), U(10), nu(10)], got {x.shape}"
            )
        if not np.all(np.isfinite(x)):
            raise ValueError("state has non-finite entries")
        for b, label in ((0, "effector 1"), (1, "object"), (2, "effector 2")):
            if abs(np.cos(x[6 * b + 4])) < PITCH_LIMIT:
                raise ValueError(f"{label}: pitch is +-pi/2, the roll-pitch-yaw singularity")
        for srf, i, label in (
            (self.effector1, 18, "U1"),
            (self.obj, 20, "U2"),
            (self.effector2, 23, "U3"),
            (self.obj, 25, "U4"),
        ):
            try:
                srf.check_regular(x[i], x[i + 1])
            except ValueError as err:
                raise ValueError(f"contact coordinates {label}: {err}") from None
        res = self.consistency(x)
        what = {
            "gap": "effector and object contact points are apart [m]",
            "normal": "contact normals are not opposed",
            "psi": "psi does not match the angle between the contact frames",
            "slip": "relative velocity at a contact is not zero [m/s]",
            "spin": "relative spin about a contact normal is not zero [rad/s]",
        }
        bad = {k: v for k, v in res.items() if v > tol}
        if bad:
            msg = "; ".join(f"{what[k]} ({v:.3g} > {tol:g})" for k, v in bad.items())
            raise ValueError(
                f"inconsistent state: {msg}. Build states with TwoArmSystem.consistent_state."
            )


def paper_system(
    radius: float | None = None,
    object_mass: float | None = None,
    effector_mass: float | None = None,
    gravity: tuple = tuple(DEFAULTS["model"]["gravity"]),
    obj: Surface | None = None,
    obj_body: RigidBody | None = None,
    effector1: Surface | None = None,
    effector2: Surface | None = None,
    name: str = "paper",
    effector1_body: RigidBody | None = None,
    effector2_body: RigidBody | None = None,
    plate: tuple[float, float, float] = tuple(DEFAULTS["model"]["plate_size"]),
) -> TwoArmSystem:
    """The paper's set-up (Sec. VII): a ball of radius 0.1 m between two flat effectors.

    Masses (the paper gives none): the object is a homogeneous 2 kg ball; each effector a
    1 kg plate 0.2 x 0.2 x 0.01 m whose contact face is its frame's z = 0 plane (centre of
    mass 5 mm behind it). Any surface can replace the defaults, and the mass properties
    follow the surfaces given (:mod:`casroll.solids`): the uniform solid of
    ``object_mass`` / ``effector_mass`` a built-in sphere, ellipsoid or torus bounds, the
    plate ``plate`` [m] behind a plane effector. Where no solid is implied (a cylinder, a
    plane object, a user chart) pass ``obj_body`` / ``effector1_body`` /
    ``effector2_body``; a mass given with a body must equal the body's.

    Raises
    ------
    ValueError
        ``radius`` together with ``obj``; a mass that contradicts a given body; mass
        properties that cannot be derived; a sphere/ellipsoid/torus object whose normal
        points into it; a non-finite gravity vector.
    """
    defaults = DEFAULTS["model"]
    check_name(name, "paper_system")
    for label, v in (
        ("radius", radius),
        ("object_mass", object_mass),
        ("effector_mass", effector_mass),
    ):
        ok = v is None or (isinstance(v, numbers.Real) and not isinstance(v, bool))
        if not (ok and (v is None or (math.isfinite(v) and v > 0))):
            raise ValueError(f"paper_system: {label} must be a finite number > 0, got {v!r}")
    if radius is not None and obj is not None:
        raise ValueError(
            "paper_system: give either radius (a ball of that radius) or obj, not both"
        )
    obj = (
        obj if obj is not None else Sphere(defaults["object_size"][0] if radius is None else radius)
    )
    try:
        g = tuple(float(v) for v in gravity)
    except (TypeError, ValueError):
        g = ()
    if len(g) != 3 or not all(math.isfinite(v) for v in g):
        raise ValueError(f"paper_system: gravity must be 3 finite numbers [m/s^2], got {gravity!r}")
    solids.check_object_surface(obj)
    if obj_body is None:
        obj_body = solids.object_body(
            obj, defaults["object_mass"] if object_mass is None else object_mass
        )
    elif object_mass is not None and object_mass != obj_body.mass:
        raise ValueError(
            f"paper_system: object_mass = {object_mass} kg contradicts obj_body.mass = "
            f"{obj_body.mass} kg; give one of them"
        )
    effectors, bodies = [], []
    for k, (eff, body) in enumerate(((effector1, effector1_body), (effector2, effector2_body))):
        eff = eff if eff is not None else Plane()
        if body is None:
            m = defaults["effector_mass"] if effector_mass is None else effector_mass
            body = solids.effector_body(eff, m, plate, arg=f"effector{k + 1}_body")
            if solids.builtin_kind(eff) == "plane" and eff.domain is None:
                # The contact must stay on the plate's face.
                lx, ly = 0.5 * float(plate[0]), 0.5 * float(plate[1])
                eff = dataclasses.replace(eff, domain=((-lx, lx), (-ly, ly)))
        elif effector_mass is not None and effector_mass != body.mass:
            raise ValueError(
                f"paper_system: effector_mass = {effector_mass} kg contradicts "
                f"effector{k + 1}_body.mass = {body.mass} kg; give one of them"
            )
        effectors.append(eff)
        bodies.append(body)
    return TwoArmSystem(
        effector1=effectors[0],
        obj=obj,
        effector2=effectors[1],
        obj_body=obj_body,
        arm1=RigidEffector(bodies[0]),
        arm2=RigidEffector(bodies[1]),
        gravity=g,
        name=name,
    )
