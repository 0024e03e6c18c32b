"""The two-arm rolling system of Sarkar, Yun & Kumar (1997), Secs. IV-V, in CasADi SX.

Bodies: 1 = effector of arm 1, 2 = the object, 3 = effector of arm 2. Contact 1 is between
effector 1 and the object, contact 2 between effector 2 and the object.

Vector layout
-------------
Named by :attr:`TwoArmSystem.layout` (:class:`casroll.model.layout.Layout`: every block and
element, with slices and labels); ``n1``, ``n3`` are the arms' coordinates::

    q   = [theta1 (n1), X2 (3), Phi2 (3), theta3 (n3)]   arm coordinates, object pose
    U   = [U1 (2), U2 (2), psi1, U3 (2), U4 (2), psi2]   contact coordinates (10)
    nu  = [X2' (3), Phi2' (3), U1' (2), U3' (2), s1, s3] independent velocities
    x   = [q, U, nu]
    tau = [tau1 (n1), tau3 (n3)]                          the arms' inputs
    lam = [F1x, F1y, F1z, M1z, F2x, F2y, F2z, M2z]

For the paper's free effectors (:class:`~casroll.model.effector.RigidEffector`, the default) the arm
coordinates are the effector poses, ``q = [X1, Phi1, X2, Phi2, X3, Phi3]`` (18), ``nu``
has 10 entries and ``x`` 38. ``U1`` lies on effector 1, ``U2`` on the object at contact 1,
``U3`` on effector 2, ``U4`` on the object at contact 2. ``s1``, ``s3`` are the self-motion
rates of redundant arms (none for 6-DOF arms). ``lambda`` (8) holds the force [N] and
moment about the normal [N m] *of each arm on the object*, in the object's contact frame
(``c2`` at contact 1, ``c4`` at contact 2); its z axis is the object's outward normal, so
a pushing (compressive) contact has ``Fz < 0``; the normal force is ``fn = -Fz``.

Model
-----
* Each arm supplies its effector frame ``FK(theta)``, the frame's twist ``J(theta)
  theta'`` and a right inverse of that map (:mod:`casroll.model.effector`).
* Constraints (pure rolling, no spin): for each contact the velocity of the effector's
  material point at the contact relative to the object's, in the object's contact frame
  (3 rows: the normal one keeps contact, the tangential ones forbid slip) and the relative
  spin about the normal (1 row). Stacked: ``A(q, U) q' = 0``, ``A`` 8 x nq. Built from the
  relative velocity of the contact points so that its multipliers ``lambda`` are the
  physical contact forces (the paper's ``A4 = A2 A3`` has the same null space, not the
  same multipliers).
* ``q' = S1 nu`` and ``U' = S2 nu`` by composing the pure-rolling contact kinematics
  (:meth:`Contact.rolling_from_effector_sym`) with rigid-body velocity transfer to the
  effector frame and the arm's inverse twist map: ``A S1 = 0`` exactly.
  ``S2 = A3 S1`` with ``A3`` the first-order contact map.
* Dynamics ``M q'' + V + G = E tau - A^T lambda`` (eq. 37; ``G`` gravity kept apart
  from the paper's ``V``), projected with ``S1^T``::

      nu' = (S1^T M S1)^-1 (S1^T E tau - S1^T (M S1' nu + V + G))
      x'  = f(x) + g(x) tau,  f = [S1 nu; S2 nu; f3],  g = [0; 0; g3]     (eq. 45)

  with ``S1' nu`` by symbolic differentiation along ``(q', U') = (S1 nu, S2 nu)``.
* Contact forces: ``A^T lambda = E tau - V - G - M q''`` has an exact solution because
  its left side lies in the range of ``A^T`` (``S1^T`` annihilates it):
  ``lambda = (A A^T)^-1 A (E tau - V - G - M q'')``.

The symbolic pieces are public, frozen objects (:attr:`TwoArmSystem.sym`,
:attr:`~TwoArmSystem.kinematics`, :attr:`~TwoArmSystem.dynamics`), consumed by the
controller, the planner and code generation.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.model import solids
from casroll.model.contact import Contact
from casroll.model.effector import Arm, RigidEffector
from casroll.model.geometry import Plane, Sphere, Surface, check_name
from casroll.model.layout import Layout
from casroll.model.rigid import RigidBody, W_rpy, rot_rpy
from casroll.model.states import check_state, consistent_state, residual_function

__all__ = [
    "NLAM",
    "NNU",
    "NQ",
    "NTAU",
    "NU",
    "NX",
    "ContactFrames",
    "Dynamics",
    "Kinematics",
    "Symbols",
    "TwoArmSystem",
    "paper_system",
]


# ---- the system's public, typed, frozen blocks (SX): symbols, contact frames,
# kinematic and dynamic blocks (documented shapes); TwoArmSystem makes them


@dataclass(frozen=True, eq=False)
class Symbols:
    """The system's SX symbols (sizes from the layout).

    ``q`` (nq), ``U`` (10), ``nu`` (nnu), ``x = [q, U, nu]`` (nx), ``tau`` (ntau) and
    ``qd`` a free nq-vector for ``q'`` (the constraint matrices are its Jacobians).
    ``sym["x"]`` works too.
    """

    q: ca.SX
    U: ca.SX
    nu: ca.SX
    x: ca.SX
    tau: ca.SX
    qd: ca.SX

    def __getitem__(self, key: str) -> ca.SX:
        return getattr(self, key)


@dataclass(frozen=True, eq=False)
class ContactFrames:
    """World quantities at one contact, SX in the system's ``q`` and ``U`` (shapes first).

    Attributes
    ----------
    U : (5) this contact's ``[u_eff, v_eff, u_obj, v_obj, psi]``.
    p_arm, R_arm : (3), (3x3) the effector frame (origin, rotation) by the arm's FK.
    X2, R2 : (3), (3x3) the object frame.
    p_obj, C_obj : (3), (3x3) the contact point and contact frame from the object's chart.
    p_eff, C_eff : (3), (3x3) the same from the effector's chart (equal on a consistent
        state, opposite normals).
    """

    U: ca.SX
    p_arm: ca.SX
    R_arm: ca.SX
    X2: ca.SX
    R2: ca.SX
    p_obj: ca.SX
    C_obj: ca.SX
    p_eff: ca.SX
    C_eff: ca.SX


@dataclass(frozen=True, eq=False)
class Kinematics:
    """The kinematic block (SX in ``q, U, nu``; ``A``, ``A3`` are Jacobians in ``qd``).

    Attributes (shapes)
    -------------------
    contacts : two :class:`ContactFrames`
    qdot : (nq) ``S1 nu``; Udot : (10) ``S2 nu``
    S1 : (nq x nnu); S2 : (10 x nnu)
    A : (8 x nq) constraint matrix, ``A q' = 0``; A3 : (10 x nq) ``U' = A3 q'``
    """

    contacts: tuple[ContactFrames, ContactFrames]
    qdot: ca.SX
    Udot: ca.SX
    S1: ca.SX
    S2: ca.SX
    A: ca.SX
    A3: ca.SX


@dataclass(frozen=True, eq=False)
class Dynamics:
    """The dynamic block along the constrained motion (SX in ``x`` and ``tau``).

    Attributes (shapes)
    -------------------
    M : (nq x nq); V, G : (nq); E : (nq x ntau) input map
    S1dnu : (nq) ``S1' nu``; Meff : (nnu x nnu) ``S1^T M S1``
    f3 : (nnu); g3 : (nnu x ntau) ``nu' = f3 + g3 tau``; nud : (nnu) that ``nu'``
    qdd : (nq) ``q''``; lam : (8) contact forces
    kinetic, potential : scalars [J]
    """

    M: ca.SX
    V: ca.SX
    G: ca.SX
    E: ca.SX
    S1dnu: ca.SX
    Meff: ca.SX
    f3: ca.SX
    g3: ca.SX
    nud: ca.SX
    qdd: ca.SX
    lam: ca.SX
    kinetic: ca.SX
    potential: ca.SX


#: Sizes of the paper's set-up (free effectors); other systems: ``system.layout``.
NQ, NU, NNU, NX, NTAU, NLAM = 18, 10, 10, 38, 12, 8

_CHART_UNITS = {"plane": ("m", "m"), "cylinder": ("rad", "m")}


def constrained_dynamics(system, qd: ca.SX, M: ca.SX, V: ca.SX, G: ca.SX, E: ca.SX) -> Dynamics:
    """The constrained motion of a rolling system from its bodies' Lagrangian terms: with
    ``q' = S1 nu`` (``qd``, built once by the caller so the expression graph is shared),
    ``nu' = f3 + g3 tau`` from ``S1^T (M q'' + V + G - E tau) = 0``, and the contact forces
    ``lam`` as the least-squares multipliers of ``A^T lam = E tau - V - G - M q''``.

    ``system`` is a :class:`TwoArmSystem` or a K-contact system: anything with ``sym``
    (``q, U, nu, tau``), ``kinematics`` (``S1, S2, A``), ``_bodies(q, qd)``, ``obj_body``
    and ``gravity``. One place for the solve, so the two systems cannot drift apart."""
    s = system.sym
    q, U, nu, tau = s.q, s.U, s.nu, s.tau
    kin = system.kinematics
    S1, S2 = kin.S1, kin.S2
    # S1' nu along the motion: differentiate S1 nu (nu held) along (q', U').
    S1dnu = ca.jtimes(S1 @ nu, ca.vertcat(q, U), ca.vertcat(qd, S2 @ nu))
    Meff = S1.T @ M @ S1
    rhs_f = -S1.T @ (M @ S1dnu + V + G)
    rhs_g = S1.T @ E
    sol = ca.solve(Meff, ca.horzcat(rhs_f, rhs_g))
    f3, g3 = sol[:, 0], sol[:, 1:]
    nud = f3 + g3 @ tau
    qdd = S1 @ nud + S1dnu
    A = kin.A
    r = E @ tau - V - G - M @ qdd
    lam = ca.solve(A @ A.T, A @ r)
    # Energies (for conservation checks).
    T = 0.0
    Pot = 0.0
    for model, th, thd in system._bodies(q, qd):
        if model is None:
            Tk = system.obj_body.kinetic(*th, *thd)
            Pk = system.obj_body.potential(*th, system.gravity)
        else:
            Tk, Pk = model.energy(th, thd, system.gravity)
        T, Pot = T + Tk, Pot + Pk
    return Dynamics(M, V, G, E, S1dnu, Meff, f3, g3, nud, qdd, lam, T, Pot)


def _units(surface: Surface) -> tuple[str, str]:
    return _CHART_UNITS.get(surface.name, ("rad", "rad"))


# ====================================================================== the system
@dataclass(frozen=True, eq=False)
class TwoArmSystem:
    """Two arms rolling a passive object (any smooth effector and object surfaces).

    Parameters
    ----------
    effector1, obj, effector2 : Surface
        Surfaces of effector 1, the object and effector 2, each in its body frame (the
        effector frames are the arms' effector frames). The object frame's origin should
        be its centre of mass (set ``obj_body.com`` otherwise).
    obj_body : RigidBody
        Mass properties of the object.
    arm1, arm2 : Arm
        The arms (:mod:`casroll.model.effector`; default in :func:`paper_system`:
        :class:`RigidEffector`).
    gravity : 3-tuple
        Gravity vector in the inertial frame [m/s^2].
    name : str
        Prefix of every Function name (and of generated code).

    All exported quantities are named ``casadi.Function`` attributes; the layout of
    ``q, U, nu, x, tau, lambda`` is :attr:`layout`.
    """

    effector1: Surface
    obj: Surface
    effector2: Surface
    obj_body: RigidBody
    arm1: Arm
    arm2: Arm
    gravity: tuple = (0.0, 0.0, -9.81)
    name: str = "two_arm"

    def __post_init__(self) -> None:
        for k, arm in ((1, self.arm1), (2, self.arm2)):
            if not isinstance(arm, Arm):
                raise TypeError(
                    f"TwoArmSystem: arm{k} must be an arm (casroll.model.effector.Arm: "
                    f"RigidEffector, "
                    f"JointArm, URDFArm), got {type(arm).__name__}"
                )

    @property
    def arms(self) -> tuple[Arm, Arm]:
        return (self.arm1, self.arm2)

    # ------------------------------------------------------------------ layout
    @cached_property
    def layout(self) -> Layout:
        """Names, slices and labels of every vector (:class:`casroll.model.layout.Layout`)."""

        def coords(arm, k):
            named = getattr(arm, "coordinate_names_for", None)
            names = named(k) if named else tuple(f"arm{k}.{c}" for c in arm.coordinate_names)
            return names, arm.coordinate_units

        U_units = (*_units(self.effector1), *_units(self.obj), "rad")
        U_units += (*_units(self.effector2), *_units(self.obj), "rad")
        return Layout.build(
            coords(self.arm1, 1),
            coords(self.arm2, 2),
            U_units,
            (self.arm1.redundancy, self.arm2.redundancy),
        )

    # ------------------------------------------------------------------ contacts
    @cached_property
    def contacts(self) -> tuple[Contact, Contact]:
        return (
            Contact(self.effector1, self.obj, f"{self.name}_c1"),
            Contact(self.effector2, self.obj, f"{self.name}_c2"),
        )

    # ------------------------------------------------------------------ symbols
    @cached_property
    def sym(self) -> Symbols:
        """The SX symbols ``q, U, nu, x, tau, qd`` (:class:`Symbols`)."""
        L = self.layout
        q, U, nu = ca.SX.sym("q", L.nq), ca.SX.sym("U", L.nU), ca.SX.sym("nu", L.nnu)
        return Symbols(
            q, U, nu, ca.vertcat(q, U, nu), ca.SX.sym("tau", L.ntau), ca.SX.sym("qd", L.nq)
        )

    def arm_coordinates(self, q, k: int):
        """``theta`` of arm ``k`` (1 or 2) in a vector with the layout of ``q``."""
        return q[self.layout.q[f"arm{k}"]]

    def object_pose(self, q):
        """``(X2, Phi2)`` of the object in a vector with the layout of ``q``."""
        L = self.layout.q
        return q[L["X2"]], q[L["Phi2"]]

    # ------------------------------------------------------------------ kinematics
    def contact_frames(self, q, U, k: int) -> ContactFrames:
        """World quantities at contact ``k`` (0 or 1) for SX ``q``, ``U``."""
        Uc = U[self.layout.U[f"contact{k + 1}"]]
        arm = self.arms[k]
        X2, P2 = self.object_pose(q)
        pa, Ra = arm.effector_pose(self.arm_coordinates(q, k + 1))
        R2 = rot_rpy(P2)
        eff = self.effector1 if k == 0 else self.effector2
        so = self.obj.symbolic(Uc[2], Uc[3])
        se = eff.symbolic(Uc[0], Uc[1])
        return ContactFrames(
            U=Uc,
            p_arm=pa,
            R_arm=Ra,
            X2=X2,
            R2=R2,
            p_obj=X2 + R2 @ so["p"],
            C_obj=R2 @ so["frame"],
            p_eff=pa + Ra @ se["p"],
            C_eff=Ra @ se["frame"],
        )

    @cached_property
    def kinematics(self) -> Kinematics:
        """The kinematic block (:class:`Kinematics`)."""
        s, L = self.sym, self.layout
        q, U, nu = s.q, s.U, s.nu
        X2d, P2d = nu[L.nu["X2d"]], nu[L.nu["Phi2d"]]
        X2, P2 = self.object_pose(q)
        w2 = W_rpy(P2) @ P2d
        geos = tuple(self.contact_frames(q, U, k) for k in range(2))
        arm_rates, Udot = [], []
        for k in range(2):
            geo = geos[k]
            U1d = nu[L.nu["U1d" if k == 0 else "U3d"]]
            w_rel, Ucd = self.contacts[k].rolling_from_effector_sym(geo.U, U1d)
            wa = w2 + geo.C_obj @ w_rel
            pc = geo.p_obj
            va = X2d + ca.cross(w2, pc - X2) - ca.cross(wa, pc - geo.p_arm)
            theta = self.arm_coordinates(q, k + 1)
            s_self = nu[L.nu["self1" if k == 0 else "self3"]]
            arm_rates.append(self.arms[k].coordinate_rates(theta, va, wa, s_self))
            Udot.append(Ucd)
        qdot = ca.vertcat(arm_rates[0], X2d, P2d, arm_rates[1])
        Udot = ca.vertcat(*Udot)
        S1 = ca.jacobian(qdot, nu)
        S2 = ca.jacobian(Udot, nu)
        # Constraint rows from a free q' (contact-point relative velocity and spin).
        qd = s.qd
        X2dq, P2dq = self.object_pose(qd)
        rows, A3_rows = [], []
        for k in range(2):
            geo = geos[k]
            arm = self.arms[k]
            va0, wa = arm.effector_twist(
                self.arm_coordinates(q, k + 1), self.arm_coordinates(qd, k + 1)
            )
            w2f = W_rpy(P2) @ P2dq
            pc = geo.p_obj
            va = va0 + ca.cross(wa, pc - geo.p_arm)
            v2 = X2dq + ca.cross(w2f, pc - X2)
            C = geo.C_obj
            Vrel = C.T @ (va - v2)
            wrel = C.T @ (wa - w2f)
            rows += [Vrel, wrel[2]]
            Ucd, _ = self.contacts[k].first_order_sym(geo.U, Vrel, wrel)
            A3_rows.append(Ucd)
        A = ca.jacobian(ca.vertcat(*rows), qd)
        A3 = ca.jacobian(ca.vertcat(*A3_rows), qd)
        return Kinematics(geos, qdot, Udot, S1, S2, A, A3)

    # ------------------------------------------------------------------ dynamics
    def _bodies(self, q, qd):
        """``(model, coordinates, rates)`` of arm 1, the object (model None: its pose
        ``(X2, Phi2)`` and rates as pairs) and arm 2."""
        return (
            (self.arm1, self.arm_coordinates(q, 1), self.arm_coordinates(qd, 1)),
            (None, self.object_pose(q), self.object_pose(qd)),
            (self.arm2, self.arm_coordinates(q, 2), self.arm_coordinates(qd, 2)),
        )

    @cached_property
    def dynamics(self) -> Dynamics:
        """The dynamic block (:class:`Dynamics`)."""
        s = self.sym
        q, nu = s.q, s.nu
        qd = self.kinematics.S1 @ nu
        blocks, E_arm = [], []
        for model, th, thd in self._bodies(q, qd):
            if model is None:
                M, V, G = self.obj_body.lagrange_terms(*th, *thd, self.gravity)
            else:
                M, V, G = model.terms(th, thd, self.gravity)
                Ek = model.input_map(th)
                E_arm.append(ca.SX.eye(model.n) if Ek is None else Ek)
            blocks.append((M, V, G))
        M = ca.diagcat(*[b[0] for b in blocks])
        V = ca.vertcat(*[b[1] for b in blocks])
        G = ca.vertcat(*[b[2] for b in blocks])
        n1, n3 = self.arm1.n, self.arm2.n
        E = ca.vertcat(
            ca.horzcat(E_arm[0], ca.SX.zeros(n1, n3)),
            ca.SX.zeros(6, n1 + n3),
            ca.horzcat(ca.SX.zeros(n3, n1), E_arm[1]),
        )
        return constrained_dynamics(self, qd, M, V, G, E)

    # ------------------------------------------------------------------ Functions
    def _fn(self, label, ins, outs, names_in, names_out) -> ca.Function:
        return ca.Function(f"{self.name}_{label}", ins, outs, names_in, names_out)

    @cached_property
    def A(self) -> ca.Function:
        """``(q, U) -> A``: constraint matrix (8 x nq), ``A q' = 0``."""
        s = self.sym
        return self._fn("A", [s.q, s.U], [self.kinematics.A], ["q", "U"], ["A"])

    @cached_property
    def A3(self) -> ca.Function:
        """``(q, U) -> A3``: first-order contact map (10 x nq), ``U' = A3 q'`` (eq. 32)."""
        s = self.sym
        return self._fn("A3", [s.q, s.U], [self.kinematics.A3], ["q", "U"], ["A3"])

    @cached_property
    def S1(self) -> ca.Function:
        """``(q, U) -> S1``: nq x nnu, ``q' = S1 nu``, ``A S1 = 0``."""
        s = self.sym
        return self._fn("S1", [s.q, s.U], [self.kinematics.S1], ["q", "U"], ["S1"])

    @cached_property
    def S2(self) -> ca.Function:
        """``(q, U) -> S2``: 10 x nnu, ``U' = S2 nu``."""
        s = self.sym
        return self._fn("S2", [s.q, s.U], [self.kinematics.S2], ["q", "U"], ["S2"])

    @cached_property
    def effector_poses(self) -> ca.Function:
        """``q -> (p1 (3), R1 (3x3), p3, R3)``: the two effector frames by the arms' FK."""
        q = self.sym.q
        out = []
        for k, arm in enumerate(self.arms):
            out += list(arm.effector_pose(self.arm_coordinates(q, k + 1)))
        return self._fn("effector_poses", [q], out, ["q"], ["p1", "R1", "p3", "R3"])

    @cached_property
    def dynamics_terms(self) -> ca.Function:
        """``x -> (M[nq x nq], V[nq], G[nq], E[nq x ntau])`` along the constrained motion."""
        s, d = self.sym, self.dynamics
        return self._fn("dynamics_terms", [s.x], [d.M, d.V, d.G, d.E], ["x"], ["M", "V", "G", "E"])

    @cached_property
    def f(self) -> ca.Function:
        """``x -> f``: drift (nx) of ``x' = f(x) + g(x) tau``."""
        s, k, d = self.sym, self.kinematics, self.dynamics
        out = ca.vertcat(k.S1 @ s.nu, k.S2 @ s.nu, d.f3)
        return self._fn("f", [s.x], [out], ["x"], ["f"])

    @cached_property
    def g(self) -> ca.Function:
        """``x -> g``: input matrix (nx x ntau) of ``x' = f(x) + g(x) tau``."""
        s, d, L = self.sym, self.dynamics, self.layout
        out = ca.vertcat(ca.SX.zeros(L.nq + L.nU, L.ntau), d.g3)
        return self._fn("g", [s.x], [out], ["x"], ["g"])

    @cached_property
    def xdot(self) -> ca.Function:
        """``(x, tau) -> xdot`` (nx): the full state derivative."""
        s, k, d = self.sym, self.kinematics, self.dynamics
        out = ca.vertcat(k.S1 @ s.nu, k.S2 @ s.nu, d.nud)
        return self._fn("xdot", [s.x, s.tau], [out], ["x", "tau"], ["xdot"])

    @cached_property
    def contact_forces(self) -> ca.Function:
        """``(x, tau) -> (lambda[8], qdd[nq])``: forces of the arms on the object, ``q''``."""
        s, d = self.sym, self.dynamics
        return self._fn(
            "contact_forces", [s.x, s.tau], [d.lam, d.qdd], ["x", "tau"], ["lambda", "qdd"]
        )

    @cached_property
    def energy(self) -> ca.Function:
        """``x -> (kinetic, potential)`` [J] of the arms and the object."""
        s, d = self.sym, self.dynamics
        return self._fn("energy", [s.x], [d.kinetic, d.potential], ["x"], ["kinetic", "potential"])

    @cached_property
    def residuals(self) -> ca.Function:
        """``x -> (gap[6], normal[6], psi[4], slip[6], spin[2])``: consistency residuals.

        Computed with each body's own chart point, so they measure drift: ``gap`` is the
        world vector between the effector and object contact points [m], ``normal`` the sum
        of the two unit normals, ``psi`` the mismatch of ``(cos psi, sin psi)`` with the
        frame angle, ``slip`` the relative velocity of the two material points [m/s] and
        ``spin`` the relative angular velocity about the normal [rad/s].
        """
        return residual_function(self)

    @cached_property
    def singularity_measures(self) -> ca.Function:
        """``x -> (chart[4], pitch[1], curvature[2], arm1[k1], arm2[k3])``: 0 at a singularity.

        ``chart``: regularity (:meth:`Surface.regularity`) at U1, U2, U3, U4; ``pitch``:
        ``|cos(pitch)|`` of the object; ``curvature``: ``|det(H1~ + H2)|`` per contact
        [1/m^2] (0 where the surfaces conform); ``arm1``, ``arm2``: each arm's own
        measures (:meth:`Arm.singularity_measures`; names in :attr:`arm_measure_names`).
        """
        s, L = self.sym, self.layout
        q, U = s.q, s.U
        surfs = [(self.effector1, "U1"), (self.obj, "U2"), (self.effector2, "U3"), (self.obj, "U4")]
        reg = []
        for srf, b in surfs:
            uv = U[L.U[b]]
            reg.append(srf.regularity(uv[0], uv[1]))
        pitch = ca.fabs(ca.cos(self.object_pose(q)[1][1]))
        curv = [
            ca.fabs(self.contacts[k].relative_curvature_det(U[L.U[f"contact{k + 1}"]]))
            for k in range(2)
        ]
        arm_m = [
            self.arms[k].singularity_measures(self.arm_coordinates(q, k + 1))[0] for k in range(2)
        ]
        return self._fn(
            "singularity_measures",
            [s.x],
            [ca.vertcat(*reg), pitch, ca.vertcat(*curv), arm_m[0], arm_m[1]],
            ["x"],
            ["chart", "pitch", "curvature", "arm1", "arm2"],
        )

    @property
    def arm_measure_names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Names of the ``arm1`` and ``arm2`` outputs of :attr:`singularity_measures`."""
        s = self.sym
        return tuple(
            self.arms[k].singularity_measures(self.arm_coordinates(s.q, k + 1))[1] for k in range(2)
        )

    # ------------------------------------------------------------------ states
    def consistent_state(self, X2, Phi2, Uc1, Uc2, nu=None, guess=None) -> np.ndarray:
        """A state ``x`` with both contacts touching and normals opposed.

        The object pose ``(X2, Phi2)`` and the contact coordinates ``Uc1`` (``U`` block
        ``contact1``), ``Uc2`` (``contact2``) are chosen; the effector frames follow, and
        each arm's coordinates by its inverse kinematics (closed form for the free
        effector and :class:`~casroll.arms.joint.JointArm`, numerical for URDF arms, started from
        ``guess[k]`` if given). ``nu`` defaults to 0.

        Raises
        ------
        ValueError
            If a contact sits at a singular chart point, the object's pitch is +-pi/2, or
            an arm cannot reach its effector pose (the message names the arm, the IK
            residual and the nearest joint limit) or reaches it at a singularity.
        """
        return consistent_state(self, X2, Phi2, Uc1, Uc2, nu, guess)

    def consistency(self, x) -> dict[str, float]:
        """Max-abs of each residual of :attr:`residuals` at ``x``."""
        out = self.residuals(x=np.asarray(x, float))
        return {k: float(np.max(np.abs(np.array(v)))) for k, v in out.items()}

    def check_state(self, x, tol: float = 1e-8) -> None:
        """Raise ``ValueError`` naming the cause if ``x`` is not a consistent state."""
        check_state(self, x, tol)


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
    arm1: Arm | None = None,
    arm2: Arm | None = None,
) -> TwoArmSystem:
    """The paper's set-up (Sec. VII): a ball of radius 0.1 m between two flat effectors.

    Masses (the paper gives none): the object is a homogeneous 2 kg ball; each effector a
    1 kg plate 0.2 x 0.2 x 0.01 m whose contact face is its frame's z = 0 plane (centre of
    mass 5 mm behind it). Any surface can replace the defaults, and the mass properties
    follow the surfaces given (:mod:`casroll.model.solids`): the uniform solid of
    ``object_mass`` / ``effector_mass`` a built-in sphere, ellipsoid or torus bounds, the
    plate ``plate`` [m] behind a plane effector. Where no solid is implied (a cylinder, a
    plane object, a user chart) pass ``obj_body`` / ``effector1_body`` /
    ``effector2_body``; a mass given with a body must equal the body's.

    ``arm1``, ``arm2`` replace the free effectors by other arms (e.g. URDF arms:
    :mod:`casroll.arms.scenes`); the effectors' surfaces stay those given here.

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
        elif effector_mass is not None and effector_mass != body.mass:
            raise ValueError(
                f"paper_system: effector_mass = {effector_mass} kg contradicts "
                f"effector{k + 1}_body.mass = {body.mass} kg; give one of them"
            )
        if solids.builtin_kind(eff) == "plane" and eff.domain is None:
            # The contact must stay on the plate's face (also with a body given, as the
            # configuration's are: its plane effectors had no plate to check).
            lx, ly = 0.5 * float(plate[0]), 0.5 * float(plate[1])
            eff = dataclasses.replace(eff, domain=((-lx, lx), (-ly, ly)))
        effectors.append(eff)
        bodies.append(body)
    return TwoArmSystem(
        effector1=effectors[0],
        obj=obj,
        effector2=effectors[1],
        obj_body=obj_body,
        arm1=arm1 if arm1 is not None else RigidEffector(bodies[0], "effector 1"),
        arm2=arm2 if arm2 is not None else RigidEffector(bodies[1], "effector 2"),
        gravity=g,
        name=name,
    )
