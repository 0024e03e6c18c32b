"""The two-arm rolling system with global attitude: quaternions for every free body.

A variant of :class:`~casroll.model.system.TwoArmSystem` (whose roll-pitch-yaw state,
order and numbers are unchanged) for the paper's free effectors
(:class:`~casroll.model.effector.RigidEffector`): the object and both effectors carry
their orientation as unit quaternions (:mod:`casroll.model.attitude`), their angular
velocity in body axes, so no pose is singular (pitch +-pi/2 included). The contacts are
the same Montana kinematics on one chart per surface; which chart of an atlas
(:mod:`casroll.model.atlas`) a contact uses is a construction argument (one system per
chart assignment; the global simulator switches between them).

Vector layout (:attr:`GlobalSystem.layout`, every block named)
--------------------------------------------------------------
::

    q   = [X1 (3), Q1 (4), X2 (3), Q2 (4), X3 (3), Q3 (4)]     poses (21); blocks arm1,
                                                               object, arm2 group them
    U   = [U1, U2, psi1, U3, U4, psi2]                          as the RPY system (10)
    nu  = [X2' (3), w2 (3, object body axes), U1' (2), U3' (2)] independent speeds (10)
    x   = [q, U, nu]                                            (41)
    tau = [F1 (3), T1 (3), F3 (3), T3 (3)]                      each effector's world force
                                                               through its frame origin and
                                                               world torque about it (12)
    lam = as the RPY system (force and normal moment of each arm on the object, in the
          object's contact frame)

The generalised speeds of the three bodies are ``xi = [v1, w1, v2, w2, v3, w3]`` (18,
:attr:`GlobalSystem.speeds`): each body's frame-origin velocity (world) and angular
velocity (body axes); ``xi = S1 nu``, ``q' = Sq nu`` (``Sq = P(q) S1``, ``P`` the
quaternion rate map), ``U' = S2 nu``, ``A xi = 0`` with ``A S1 = 0`` exactly.

Dynamics (Kane / projected Newton-Euler, the same structure as the RPY system's)::

    M xi' + V + G = E tau - A^T lambda,     M = diag(M_1, M_2, M_3)  (attitude.twist_terms)
    nu' = (S1^T M S1)^-1 (S1^T E tau - S1^T (M S1' nu + V + G)) = f3 + g3 tau
    x'  = f(x) + g(x) tau,   f = [Sq nu; S2 nu; f3],   g = [0; 0; g3]
    lambda = (A A^T)^-1 A (E tau - V - G - M xi')

``E`` maps the world wrenches to the speeds' conjugate forces (``[F; R^T T]``), so the
multipliers are the physical contact forces, as in the RPY system. ``|Q| = 1`` is an
invariant of the exact flow; :attr:`GlobalSystem.residuals` reports ``|Q|^2 - 1`` (row
``unit``) with the contact residuals, and the rotation ``R(Q)`` is exact at any scale
(:func:`~casroll.model.attitude.quat_rotation`), so the simulator's projection after each
step changes no physical quantity.

Maps to and from the RPY system (checked to round-off in the tests):
:meth:`GlobalSystem.from_rpy` (a state ``x`` of the RPY system to this one's),
:meth:`GlobalSystem.to_rpy` (the other way, away from pitch +-pi/2),
:meth:`GlobalSystem.tau_from_rpy` (the RPY generalised forces to wrenches).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.attitude import (
    QUAT_NAMES,
    body_rate_from_rpy,
    normalized,
    quat_from_matrix,
    quat_from_rpy,
    quat_rate,
    quat_rotation,
    rpy_rate_from_body,
    twist_energy,
    twist_terms,
)
from casroll.model.contact import Contact, c2_R_c1
from casroll.model.effector import RigidEffector
from casroll.model.geometry import Surface, check_name
from casroll.model.layout import (
    ARM_POSE,
    LAMBDA,
    Layout,
    Vector,
    _params,
    contact_vector,
    vector,
)
from casroll.model.rigid import PITCH_LIMIT, RigidBody, W_rpy, rpy_from_matrix
from casroll.model.system import ContactFrames, TwoArmSystem

__all__ = ["GlobalDynamics", "GlobalKinematics", "GlobalSystem"]


@dataclass(frozen=True, eq=False)
class GlobalKinematics:
    """The kinematic block of a :class:`GlobalSystem` (SX; shapes in brackets).

    Attributes
    ----------
    contacts : two :class:`~casroll.model.system.ContactFrames`
    xi : (18) the bodies' generalised speeds ``S1 nu``
    qdot : (21) ``Sq nu``; Udot : (10) ``S2 nu``
    S1 : (18 x 10); Sq : (21 x 10); S2 : (10 x 10)
    A : (8 x 18) constraint matrix in the speeds, ``A xi = 0``; A3 : (10 x 18) ``U' = A3 xi``
    """

    contacts: tuple[ContactFrames, ContactFrames]
    xi: ca.SX
    qdot: ca.SX
    Udot: ca.SX
    S1: ca.SX
    Sq: ca.SX
    S2: ca.SX
    A: ca.SX
    A3: ca.SX


@dataclass(frozen=True, eq=False)
class GlobalDynamics:
    """The dynamic block of a :class:`GlobalSystem` (SX in ``x`` and ``tau``).

    Attributes
    ----------
    M : (18 x 18); V, G : (18); E : (18 x 12) wrench map
    S1dnu : (18) ``S1' nu``; Meff : (10 x 10) ``S1^T M S1``
    f3 : (10); g3 : (10 x 12); nud : (10) ``nu'``; xid : (18) ``xi'``; lam : (8)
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
    xid: ca.SX
    lam: ca.SX
    kinetic: ca.SX
    potential: ca.SX


def _pose_block(b: int) -> list[tuple[str, tuple[str, ...], tuple[str, ...]]]:
    return [
        (f"X{b}", (f"x{b}", f"y{b}", f"z{b}"), ("m",) * 3),
        (f"Q{b}", tuple(f"{n}{b}" for n in QUAT_NAMES), ("",) * 4),
    ]


def _speeds() -> Vector:
    parts = []
    for b in (1, 2, 3):
        parts += [
            (f"v{b}", (f"vx{b}", f"vy{b}", f"vz{b}"), ("m/s",) * 3),
            (f"w{b}", (f"wx{b}", f"wy{b}", f"wz{b}"), ("rad/s",) * 3),
        ]
    return vector("xi", parts, groups=[(f"body{b}", f"v{b}", f"w{b}") for b in (1, 2, 3)])


@dataclass(frozen=True, eq=False)
class GlobalSystem:
    """Two free effectors rolling an object, every attitude a quaternion (module doc).

    Parameters
    ----------
    effector1, effector2 : Surface
        The effectors' surfaces (charts in use), in their body frames.
    obj1, obj2 : Surface
        The chart of the object's surface used at contact 1 and at contact 2 (two charts
        of one atlas, or the same surface twice).
    obj_body, effector1_body, effector2_body : RigidBody
        Mass properties.
    gravity : 3-tuple [m/s^2]
    name : str
        Prefix of every Function name.

    Build one from an RPY system with :meth:`of`.
    """

    effector1: Surface
    obj1: Surface
    obj2: Surface
    effector2: Surface
    obj_body: RigidBody
    effector1_body: RigidBody
    effector2_body: RigidBody
    gravity: tuple = (0.0, 0.0, -9.81)
    name: str = "global"

    def __post_init__(self) -> None:
        check_name(self.name, "GlobalSystem")
        for label in ("effector1", "obj1", "obj2", "effector2"):
            if not isinstance(getattr(self, label), Surface):
                raise ValueError(f"GlobalSystem: {label} must be a casroll Surface")
        for label in ("obj_body", "effector1_body", "effector2_body"):
            if not isinstance(getattr(self, label), RigidBody):
                raise ValueError(f"GlobalSystem: {label} must be a casroll RigidBody")
        g = tuple(float(v) for v in self.gravity)
        if len(g) != 3 or not all(math.isfinite(v) for v in g):
            raise ValueError(f"GlobalSystem: gravity must be 3 finite numbers, got {self.gravity}")
        object.__setattr__(self, "gravity", g)

    @staticmethod
    def of(
        system: TwoArmSystem,
        obj_charts: tuple[Surface, Surface] | None = None,
        effector_charts: tuple[Surface, Surface] | None = None,
        name: str | None = None,
    ) -> GlobalSystem:
        """The global variant of an RPY system with free effectors.

        ``obj_charts``: the object's chart at contact 1 and 2 (default: the system's
        object surface at both); ``effector_charts`` likewise for the effectors.

        Raises ``ValueError`` if an arm is not a free effector (a joint-space arm has no
        attitude coordinates of its own to replace).
        """
        bodies = []
        for k, arm in enumerate(system.arms):
            if not isinstance(arm, RigidEffector):
                raise ValueError(
                    f"GlobalSystem.of: arm {k + 1} is a {type(arm).__name__}; the global "
                    f"system takes free effectors (RigidEffector) only"
                )
            bodies.append(arm.body)
        o1, o2 = obj_charts if obj_charts is not None else (system.obj, system.obj)
        e1, e2 = (
            effector_charts if effector_charts is not None else (system.effector1, system.effector2)
        )
        return GlobalSystem(
            effector1=e1,
            obj1=o1,
            obj2=o2,
            effector2=e2,
            obj_body=system.obj_body,
            effector1_body=bodies[0],
            effector2_body=bodies[1],
            gravity=system.gravity,
            name=name if name is not None else f"{system.name}_quat",
        )

    # ------------------------------------------------------------------ layout
    @cached_property
    def layout(self) -> Layout:
        """Names, slices and labels of ``q, U, nu, x, tau, lambda`` (module doc)."""

        def units(s: Surface) -> tuple[str, str]:
            return {"plane": ("m", "m"), "cylinder": ("rad", "m")}.get(s.name, ("rad", "rad"))

        q = vector(
            "q",
            _pose_block(1) + _pose_block(2) + _pose_block(3),
            groups=[("arm1", "X1", "Q1"), ("object", "X2", "Q2"), ("arm2", "X3", "Q3")],
        )
        Uu = (*units(self.effector1), *units(self.obj1), "rad")
        Uu += (*units(self.effector2), *units(self.obj2), "rad")
        U = contact_vector(Uu)
        nu = vector(
            "nu",
            [
                ("X2d", ("x2'", "y2'", "z2'"), ("m/s",) * 3),
                ("w2", ("wx2", "wy2", "wz2"), ("rad/s",) * 3),
                ("U1d", ("u1'", "v1'"), tuple(f"{u}/s" for u in Uu[0:2])),
                ("U3d", ("u3'", "v3'"), tuple(f"{u}/s" for u in Uu[5:7])),
                ("self1", (), ()),
                ("self3", (), ()),
            ],
            groups=[("object_d", "X2d", "w2")],
        )
        tau = vector(
            "tau",
            [
                ("arm1_force", ("F1x", "F1y", "F1z"), ("N",) * 3),
                ("arm1_torque", ("T1x", "T1y", "T1z"), ("N m",) * 3),
                ("arm2_force", ("F3x", "F3y", "F3z"), ("N",) * 3),
                ("arm2_torque", ("T3x", "T3y", "T3z"), ("N m",) * 3),
            ],
            groups=[("arm1", "arm1_force", "arm1_torque"), ("arm2", "arm2_force", "arm2_torque")],
        )
        y = vector("y", [("y", tuple(f"y{i}" for i in range(nu.size)), ("",) * nu.size)])
        return Layout(q, U, nu, tau, LAMBDA, y, _params(y))

    @cached_property
    def state_layout(self) -> Vector:
        """``layout.x``, built once (the layout builds it on every access)."""
        return self.layout.x

    @cached_property
    def speeds(self) -> Vector:
        """The layout of the generalised speeds ``xi`` (18): blocks ``v1, w1, v2, w2, v3,
        w3`` and ``body1..body3``."""
        return _speeds()

    @cached_property
    def contacts(self) -> tuple[Contact, Contact]:
        return (
            Contact(self.effector1, self.obj1, f"{self.name}_c1"),
            Contact(self.effector2, self.obj2, f"{self.name}_c2"),
        )

    @property
    def bodies(self) -> tuple[RigidBody, RigidBody, RigidBody]:
        """Effector 1, the object, effector 2."""
        return (self.effector1_body, self.obj_body, self.effector2_body)

    @cached_property
    def sym(self):
        """SX symbols ``q, U, nu, x, tau`` and ``xi`` (a free 18-vector of speeds)."""
        L = self.layout
        q, U, nu = ca.SX.sym("q", L.nq), ca.SX.sym("U", L.nU), ca.SX.sym("nu", L.nnu)
        return _Sym(q, U, nu, ca.vertcat(q, U, nu), ca.SX.sym("tau", L.ntau), ca.SX.sym("xi", 18))

    def poses(self, q) -> list[tuple[ca.SX, ca.SX]]:
        """``[(X1, Q1), (X2, Q2), (X3, Q3)]`` of a vector with the layout of ``q``."""
        L = self.layout.q
        return [(q[L[f"X{b}"]], q[L[f"Q{b}"]]) for b in (1, 2, 3)]

    # ------------------------------------------------------------------ kinematics
    def contact_frames(self, q, U, k: int) -> ContactFrames:
        """World quantities at contact ``k`` (0 or 1) for SX ``q``, ``U``."""
        Uc = U[self.layout.U[f"contact{k + 1}"]]
        poses = self.poses(q)
        X2, Q2 = poses[1]
        pa, Qa = poses[0] if k == 0 else poses[2]
        R2, Ra = quat_rotation(Q2), quat_rotation(Qa)
        eff = self.effector1 if k == 0 else self.effector2
        obj = self.obj1 if k == 0 else self.obj2
        so = obj.symbolic(Uc[2], Uc[3])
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
    def kinematics(self) -> GlobalKinematics:
        """The kinematic block (:class:`GlobalKinematics`)."""
        s, L = self.sym, self.layout
        q, U, nu = s.q, s.U, s.nu
        v2, w2b = nu[L.nu["X2d"]], nu[L.nu["w2"]]
        poses = self.poses(q)
        X2, Q2 = poses[1]
        R2 = quat_rotation(Q2)
        w2 = R2 @ w2b
        geos = tuple(self.contact_frames(q, U, k) for k in range(2))
        twists, Udot = [], []
        for k in range(2):
            geo = geos[k]
            U1d = nu[L.nu["U1d" if k == 0 else "U3d"]]
            w_rel, Ucd = self.contacts[k].rolling_from_effector_sym(geo.U, U1d)
            wa = w2 + geo.C_obj @ w_rel
            pc = geo.p_obj
            va = v2 + ca.cross(w2, pc - X2) - ca.cross(wa, pc - geo.p_arm)
            twists.append((va, geo.R_arm.T @ wa))
            Udot.append(Ucd)
        xi = ca.vertcat(*twists[0], v2, w2b, *twists[1])
        Sp = self.speeds
        qdot = ca.vertcat(
            *(
                ca.vertcat(xi[Sp[f"v{b}"]], quat_rate(poses[b - 1][1], xi[Sp[f"w{b}"]]))
                for b in (1, 2, 3)
            )
        )
        Udot = ca.vertcat(*Udot)
        S1 = ca.jacobian(xi, nu)
        Sq = ca.jacobian(qdot, nu)
        S2 = ca.jacobian(Udot, nu)
        # Constraint rows from free speeds (contact-point relative velocity and spin).
        xs = s.xi
        v2f, w2f = xs[Sp["v2"]], R2 @ xs[Sp["w2"]]
        rows, A3_rows = [], []
        for k in range(2):
            geo = geos[k]
            b = 1 if k == 0 else 3
            wa = geo.R_arm @ xs[Sp[f"w{b}"]]
            pc = geo.p_obj
            va = xs[Sp[f"v{b}"]] + ca.cross(wa, pc - geo.p_arm)
            vo = v2f + ca.cross(w2f, pc - X2)
            C = geo.C_obj
            Vrel = C.T @ (va - vo)
            wrel = C.T @ (wa - w2f)
            rows += [Vrel, wrel[2]]
            Ucd, _ = self.contacts[k].first_order_sym(geo.U, Vrel, wrel)
            A3_rows.append(Ucd)
        A = ca.jacobian(ca.vertcat(*rows), xs)
        A3 = ca.jacobian(ca.vertcat(*A3_rows), xs)
        return GlobalKinematics(geos, xi, qdot, Udot, S1, Sq, S2, A, A3)

    # ------------------------------------------------------------------ dynamics
    @cached_property
    def dynamics(self) -> GlobalDynamics:
        """The dynamic block (:class:`GlobalDynamics`)."""
        s, Sp = self.sym, self.speeds
        q, U, nu, tau = s.q, s.U, s.nu, s.tau
        kin = self.kinematics
        S1, S2 = kin.S1, kin.S2
        xi = S1 @ nu
        Ms, Vs, Gs, Es = [], [], [], []
        T, Pot = 0.0, 0.0
        for b, (body, (X, Q)) in enumerate(zip(self.bodies, self.poses(q), strict=True), start=1):
            vb, wb = xi[Sp[f"v{b}"]], xi[Sp[f"w{b}"]]
            M, V, G = twist_terms(body, Q, wb, self.gravity)
            Ms.append(M)
            Vs.append(V)
            Gs.append(G)
            Tk, Pk = twist_energy(body, X, Q, vb, wb, self.gravity)
            T, Pot = T + Tk, Pot + Pk
            if b != 2:
                R = quat_rotation(Q)
                Es.append(ca.diagcat(ca.SX.eye(3), R.T))
        M, V, G = ca.diagcat(*Ms), ca.vertcat(*Vs), ca.vertcat(*Gs)
        z = ca.SX.zeros(6, 6)
        E = ca.vertcat(ca.horzcat(Es[0], z), ca.horzcat(z, z), ca.horzcat(z, Es[1]))
        S1dnu = ca.jtimes(S1 @ nu, ca.vertcat(q, U), ca.vertcat(kin.Sq @ nu, S2 @ nu))
        Meff = S1.T @ M @ S1
        sol = ca.solve(Meff, ca.horzcat(-S1.T @ (M @ S1dnu + V + G), S1.T @ E))
        f3, g3 = sol[:, 0], sol[:, 1:]
        nud = f3 + g3 @ tau
        xid = S1 @ nud + S1dnu
        A = kin.A
        lam = ca.solve(A @ A.T, A @ (E @ tau - V - G - M @ xid))
        return GlobalDynamics(M, V, G, E, S1dnu, Meff, f3, g3, nud, xid, lam, T, Pot)

    # ------------------------------------------------------------------ Functions
    def _fn(self, label, ins, outs, names_in, names_out) -> ca.Function:
        return ca.Function(f"{self.name}_{label}", ins, outs, names_in, names_out)

    @cached_property
    def A(self) -> ca.Function:
        """``(q, U) -> A``: constraint matrix (8 x 18) in the speeds, ``A xi = 0``."""
        s = self.sym
        return self._fn("A", [s.q, s.U], [self.kinematics.A], ["q", "U"], ["A"])

    @cached_property
    def S1(self) -> ca.Function:
        """``(q, U) -> S1``: 18 x 10, ``xi = S1 nu``, ``A S1 = 0``."""
        s = self.sym
        return self._fn("S1", [s.q, s.U], [self.kinematics.S1], ["q", "U"], ["S1"])

    @cached_property
    def Sq(self) -> ca.Function:
        """``(q, U) -> Sq``: 21 x 10, ``q' = Sq nu``."""
        s = self.sym
        return self._fn("Sq", [s.q, s.U], [self.kinematics.Sq], ["q", "U"], ["Sq"])

    @cached_property
    def S2(self) -> ca.Function:
        """``(q, U) -> S2``: 10 x 10, ``U' = S2 nu``."""
        s = self.sym
        return self._fn("S2", [s.q, s.U], [self.kinematics.S2], ["q", "U"], ["S2"])

    @cached_property
    def f(self) -> ca.Function:
        """``x -> f`` (41): drift of ``x' = f(x) + g(x) tau``."""
        s, k, d = self.sym, self.kinematics, self.dynamics
        out = ca.vertcat(k.Sq @ s.nu, k.S2 @ s.nu, d.f3)
        return self._fn("f", [s.x], [out], ["x"], ["f"])

    @cached_property
    def g(self) -> ca.Function:
        """``x -> g`` (41 x 12): input matrix of ``x' = f(x) + g(x) tau``."""
        s, d, L = self.sym, self.dynamics, self.layout
        out = ca.vertcat(ca.SX.zeros(L.nq + L.nU, L.ntau), d.g3)
        return self._fn("g", [s.x], [out], ["x"], ["g"])

    @cached_property
    def xdot(self) -> ca.Function:
        """``(x, tau) -> xdot`` (41)."""
        s, k, d = self.sym, self.kinematics, self.dynamics
        out = ca.vertcat(k.Sq @ s.nu, k.S2 @ s.nu, d.nud)
        return self._fn("xdot", [s.x, s.tau], [out], ["x", "tau"], ["xdot"])

    @cached_property
    def contact_forces(self) -> ca.Function:
        """``(x, tau) -> (lambda (8), xid (18))``: forces of the arms on the object, ``xi'``."""
        s, d = self.sym, self.dynamics
        return self._fn(
            "contact_forces", [s.x, s.tau], [d.lam, d.xid], ["x", "tau"], ["lambda", "xid"]
        )

    @cached_property
    def energy(self) -> ca.Function:
        """``x -> (kinetic, potential)`` [J] of the three bodies."""
        s, d = self.sym, self.dynamics
        return self._fn("energy", [s.x], [d.kinetic, d.potential], ["x"], ["kinetic", "potential"])

    def momenta_of(self, q, xi) -> tuple[ca.SX, ca.SX]:
        """``(P (3), L (3))`` of :attr:`momenta` for SX poses ``q`` and speeds ``xi`` (18)."""
        Sp = self.speeds
        P, Lm = ca.SX.zeros(3), ca.SX.zeros(3)
        for b, (body, (X, Q)) in enumerate(zip(self.bodies, self.poses(q), strict=True), start=1):
            R = quat_rotation(Q)
            wb = xi[Sp[f"w{b}"]]
            xc = X + R @ ca.DM(body.com)
            vc = xi[Sp[f"v{b}"]] + R @ ca.cross(wb, ca.DM(body.com))
            p = body.mass * vc
            P += p
            Lm += ca.cross(xc, p) + R @ (ca.DM(body.inertia) @ wb)
        return P, Lm

    def energy_of(self, q, xi) -> tuple[ca.SX, ca.SX]:
        """``(kinetic, potential)`` of :attr:`energy` for SX poses ``q`` and speeds ``xi``."""
        Sp = self.speeds
        T, Pot = 0.0, 0.0
        for b, (body, (X, Q)) in enumerate(zip(self.bodies, self.poses(q), strict=True), start=1):
            Tk, Pk = twist_energy(body, X, Q, xi[Sp[f"v{b}"]], xi[Sp[f"w{b}"]], self.gravity)
            T, Pot = T + Tk, Pot + Pk
        return T, Pot

    @cached_property
    def momenta(self) -> ca.Function:
        """``x -> (P (3), L (3))``: total linear momentum [kg m/s] and angular momentum
        about the world origin [kg m^2/s] of the three bodies."""
        s = self.sym
        P, Lm = self.momenta_of(s.q, self.kinematics.S1 @ s.nu)
        return self._fn("momenta", [s.x], [P, Lm], ["x"], ["P", "L"])

    def external_of(self, q, tau, xi) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``(power, force (3), torque (3))`` of :attr:`external` for SX poses ``q``,
        wrenches ``tau`` and speeds ``xi``."""
        Sp, L = self.speeds, self.layout
        poses = self.poses(q)
        power, F, T = 0.0, ca.SX.zeros(3), ca.SX.zeros(3)
        for k, b in ((1, 1), (2, 3)):
            Fk, Tk = tau[L.tau[f"arm{k}_force"]], tau[L.tau[f"arm{k}_torque"]]
            X, Q = poses[b - 1]
            w = quat_rotation(Q) @ xi[Sp[f"w{b}"]]
            power += ca.dot(Fk, xi[Sp[f"v{b}"]]) + ca.dot(Tk, w)
            F += Fk
            T += Tk + ca.cross(X, Fk)
        gw = ca.DM(self.gravity)
        for body, (X, Q) in zip(self.bodies, poses, strict=True):
            xc = X + quat_rotation(Q) @ ca.DM(body.com)
            F += body.mass * gw
            T += ca.cross(xc, body.mass * gw)
        return power, F, T

    @cached_property
    def external(self) -> ca.Function:
        """``(x, tau) -> (power, force (3), torque (3))``: the power of the effector wrenches
        [W] (gravity's is in the potential energy) and the total external force [N] and
        torque about the world origin [N m], gravity included (the rates of
        :attr:`energy`'s sum, and of :attr:`momenta`)."""
        s = self.sym
        power, F, T = self.external_of(s.q, s.tau, self.kinematics.S1 @ s.nu)
        return self._fn(
            "external", [s.x, s.tau], [power, F, T], ["x", "tau"], ["power", "force", "torque"]
        )

    def residuals_of(self, q, U, xi) -> list[ca.SX]:
        """The outputs of :attr:`residuals` for SX ``q``, ``U`` and speeds ``xi`` (18)."""
        Sp = self.speeds
        poses = self.poses(q)
        R2 = quat_rotation(poses[1][1])
        w2 = R2 @ xi[Sp["w2"]]
        gap, nrm, psi, slip, spin = [], [], [], [], []
        for k in range(2):
            geo = self.contact_frames(q, U, k)
            b = 1 if k == 0 else 3
            Co, Ce = geo.C_obj, geo.C_eff
            gap.append(geo.p_eff - geo.p_obj)
            nrm.append(Ce[:, 2] + Co[:, 2])
            ps = geo.U[4]
            psi.append(
                ca.vertcat(
                    ca.cos(ps) - ca.dot(Ce[:, 0], Co[:, 0]),
                    ca.sin(ps) + ca.dot(Ce[:, 0], Co[:, 1]),
                )
            )
            wa = geo.R_arm @ xi[Sp[f"w{b}"]]
            va = xi[Sp[f"v{b}"]] + ca.cross(wa, geo.p_eff - geo.p_arm)
            vo = xi[Sp["v2"]] + ca.cross(w2, geo.p_obj - geo.X2)
            slip.append(va - vo)
            spin.append(ca.dot(wa - w2, Co[:, 2]))
        unit = ca.vertcat(*(ca.dot(Q, Q) - 1 for _, Q in poses))
        return [ca.vertcat(*v) for v in (gap, nrm, psi, slip, spin)] + [unit]

    @cached_property
    def residuals(self) -> ca.Function:
        """``x -> (gap[6], normal[6], psi[4], slip[6], spin[2], unit[3])``: as
        :attr:`TwoArmSystem.residuals`, plus ``|Q|^2 - 1`` of the three quaternions."""
        s = self.sym
        outs = self.residuals_of(s.q, s.U, self.kinematics.S1 @ s.nu)
        return self._fn(
            "residuals", [s.x], outs, ["x"], ["gap", "normal", "psi", "slip", "spin", "unit"]
        )

    @cached_property
    def singularity_measures(self) -> ca.Function:
        """``x -> (chart[4], curvature[2])``: the regularity of the charts in use at U1..U4
        (:meth:`Surface.regularity`) and ``|det(H1~ + H2)|`` per contact; no attitude
        measure, for no attitude is singular."""
        s, L = self.sym, self.layout
        U = s.U
        surfs = [
            (self.effector1, "U1"),
            (self.obj1, "U2"),
            (self.effector2, "U3"),
            (self.obj2, "U4"),
        ]
        reg = [srf.regularity(U[L.U[b]][0], U[L.U[b]][1]) for srf, b in surfs]
        curv = [
            ca.fabs(self.contacts[k].relative_curvature_det(U[L.U[f"contact{k + 1}"]]))
            for k in range(2)
        ]
        return self._fn(
            "singularity_measures",
            [s.x],
            [ca.vertcat(*reg), ca.vertcat(*curv)],
            ["x"],
            ["chart", "curvature"],
        )

    @cached_property
    def contact_world(self) -> ca.Function:
        """``x -> (p1, C1, p2, C2)``: each contact point [m] and the object's contact frame
        (3x3, world) from the object's chart."""
        s = self.sym
        out = []
        for k in range(2):
            geo = self.contact_frames(s.q, s.U, k)
            out += [geo.p_obj, geo.C_obj]
        return self._fn("contact_world", [s.x], out, ["x"], ["p1", "C1", "p2", "C2"])

    # ------------------------------------------------------------------ states
    def consistent_state(self, X2, Q2, Uc1, Uc2, nu=None) -> np.ndarray:
        """A state with both contacts touching and normals opposed, at any attitude.

        ``Q2``: the object's quaternion (normalised here); the effector poses follow from
        the contacts (their quaternions in the hemisphere of ``[1, 0, 0, 0]``).
        ``ValueError`` if a contact sits at a singular chart point.
        """
        L = self.layout
        X2 = np.asarray(X2, float).reshape(3)
        Q2 = normalized(np.asarray(Q2, float).reshape(4))
        R2 = np.array(quat_rotation(Q2))
        U = np.zeros(L.nU)
        U[L.U["contact1"]] = np.asarray(Uc1, float).reshape(5)
        U[L.U["contact2"]] = np.asarray(Uc2, float).reshape(5)
        q = np.zeros(L.nq)
        q[L.q["X2"]], q[L.q["Q2"]] = X2, Q2
        for k, (eff, obj) in enumerate(((self.effector1, self.obj1), (self.effector2, self.obj2))):
            Uc = U[L.U[f"contact{k + 1}"]]
            for srf, (a, b) in ((obj, (Uc[2], Uc[3])), (eff, (Uc[0], Uc[1]))):
                srf.check_regular(a, b)
            po, Fo = np.array(obj.point(Uc[2], Uc[3])).ravel(), np.array(obj.frame(Uc[2], Uc[3]))
            pe, Fe = np.array(eff.point(Uc[0], Uc[1])).ravel(), np.array(eff.frame(Uc[0], Uc[1]))
            pc = X2 + R2 @ po
            Ra = R2 @ Fo @ np.array(c2_R_c1(Uc[4])) @ Fe.T
            b = 1 if k == 0 else 3
            q[L.q[f"X{b}"]] = pc - Ra @ pe
            q[L.q[f"Q{b}"]] = quat_from_matrix(Ra, sign_of=[1.0, 0.0, 0.0, 0.0])
        nu = np.zeros(L.nnu) if nu is None else L.nu.check(nu, "nu")
        return np.concatenate([q, U, nu])

    def consistency(self, x) -> dict[str, float]:
        """Max-abs of each residual of :attr:`residuals` at ``x``."""
        out = self.residuals(x=np.asarray(x, float))
        return {k: float(np.max(np.abs(np.array(v)))) for k, v in out.items()}

    def normalize(self, x) -> np.ndarray:
        """``x`` with its three quaternions scaled to unit length (no physical change:
        ``R(Q)`` does not depend on the scale)."""
        x = np.array(x, float)
        X = self.state_layout
        for b in (1, 2, 3):
            x[X[f"Q{b}"]] = normalized(x[X[f"Q{b}"]])
        return x

    # ------------------------------------------------------------------ RPY maps
    def _check_rpy(self, rpy: TwoArmSystem) -> None:
        if rpy.layout.nq != 18 or rpy.layout.nx != 38:
            raise ValueError(
                "GlobalSystem: the RPY system must have two free effectors (q of 18, x of 38), "
                f"got q of {rpy.layout.nq}"
            )

    def from_rpy_function(self, rpy: TwoArmSystem) -> ca.Function:
        """``x_rpy (38) -> x (41)``: an RPY state as this system's (the contact block
        unchanged; each pose's quaternion by :func:`~casroll.model.attitude.quat_from_rpy`;
        the object's body rates ``R^T W Phi'``). SX, so its Jacobian maps rates too."""
        self._check_rpy(rpy)
        Lr, L = rpy.layout, self.layout
        xr = ca.SX.sym("x_rpy", Lr.nx)
        qr = xr[Lr.x["q"]]
        parts = []
        for blk in ("arm1", None, "arm2"):
            if blk is None:
                X, P = qr[Lr.q["X2"]], qr[Lr.q["Phi2"]]
            else:
                th = qr[Lr.q[blk]]
                X, P = th[ARM_POSE["X"]], th[ARM_POSE["Phi"]]
            parts += [X, quat_from_rpy(P)]
        q = ca.vertcat(*parts)
        U = xr[Lr.x["U"]]
        Phi2, Phi2d = qr[Lr.q["Phi2"]], xr[Lr.x["Phi2d"]]
        nu = ca.vertcat(
            xr[Lr.x["X2d"]],
            body_rate_from_rpy(Phi2, Phi2d),
            xr[Lr.x["U1d"]],
            xr[Lr.x["U3d"]],
        )
        out = ca.vertcat(q, U, nu)
        assert out.numel() == L.nx
        return ca.Function(f"{self.name}_from_rpy", [xr], [out], ["x_rpy"], ["x"])

    def from_rpy(self, rpy: TwoArmSystem, x_rpy) -> np.ndarray:
        """An RPY system's state as this system's state (numbers)."""
        return np.array(self.from_rpy_function(rpy)(np.asarray(x_rpy, float)), float).ravel()

    def tau_from_rpy(self, rpy: TwoArmSystem, x_rpy, tau_rpy) -> np.ndarray:
        """The RPY system's inputs (force, generalised RPY torque ``W^T T``) as wrenches
        (force, world torque ``W^-T`` of it) at the RPY state ``x_rpy``."""
        self._check_rpy(rpy)
        Lr, L = rpy.layout, self.layout
        x, t = np.asarray(x_rpy, float), np.asarray(tau_rpy, float)
        out = np.zeros(L.ntau)
        for k in (1, 2):
            th = x[Lr.x[f"arm{k}"]]
            W = np.array(W_rpy(th[ARM_POSE["Phi"]]), float)
            out[L.tau[f"arm{k}_force"]] = t[Lr.tau[f"arm{k}_force"]]
            out[L.tau[f"arm{k}_torque"]] = np.linalg.solve(W.T, t[Lr.tau[f"arm{k}_torque"]])
        return out

    def to_rpy(self, rpy: TwoArmSystem, x) -> np.ndarray:
        """This system's state as the RPY system's (numbers); ``ValueError`` where a body
        has pitch +-pi/2 (roll-pitch-yaw is singular there; this system is not)."""
        self._check_rpy(rpy)
        Lr, X = rpy.layout, self.state_layout
        x = np.asarray(x, float)
        xr = np.zeros(Lr.nx)
        names = {1: "effector 1", 2: "object", 3: "effector 2"}
        Phis = {}
        for b in (1, 2, 3):
            R = np.array(quat_rotation(x[X[f"Q{b}"]]), float)
            Phis[b] = rpy_from_matrix(R, names[b])
        for k, b in ((1, 1), (2, 3)):
            xr[Lr.x[f"arm{k}"]] = np.concatenate([x[X[f"X{b}"]], Phis[b]])
        xr[Lr.x["X2"]], xr[Lr.x["Phi2"]] = x[X["X2"]], Phis[2]
        xr[Lr.x["U"]] = x[X["U"]]
        if abs(math.cos(Phis[2][1])) < PITCH_LIMIT:  # pragma: no cover - caught above
            raise ValueError("object: pitch +-pi/2, the roll-pitch-yaw singularity")
        xr[Lr.x["X2d"]] = x[X["X2d"]]
        xr[Lr.x["Phi2d"]] = np.array(rpy_rate_from_body(Phis[2], x[X["w2"]]), float).ravel()
        xr[Lr.x["U1d"]], xr[Lr.x["U3d"]] = x[X["U1d"]], x[X["U3d"]]
        return xr


@dataclass(frozen=True, eq=False)
class _Sym:
    q: ca.SX
    U: ca.SX
    nu: ca.SX
    x: ca.SX
    tau: ca.SX
    xi: ca.SX

    def __getitem__(self, key: str) -> ca.SX:
        return getattr(self, key)


def _closed_form_contacts(g: GlobalSystem, q, U, nu, X2, R2, w2) -> list[dict]:
    """Per contact of ``g`` (effector 1 then effector 2), the closed-form contact
    kinematics the lean plant (:mod:`casroll.codegen.global_plant`) and the global law
    (:mod:`casroll.control.global_law`) are built on, at the SX ``q``, ``U``, ``nu``, the
    object's position ``X2``, attitude ``R2`` and world angular velocity ``w2``: ``b`` the
    effector's body number, ``body`` its rigid body, ``pa``, ``Ra`` its pose, ``C``, ``pc``
    the contact frame and point on the object (world), ``r2 = pc - X2``, ``r = pc - pa``,
    ``Ukd`` the effector-side contact rates' slice of ``nu`` and ``rr`` the rolling rates
    (:meth:`~casroll.model.contact.Contact.rolling_rates_sym`, closed forms), ``wr`` the
    relative angular velocity, the effector's world angular velocity ``w`` and its origin's
    velocity ``v``, and its angular and linear accelerations ``wd``, ``vd`` at ``nu' = 0``
    with the object's ``w2' = 0``; ``G = d wr / d Ukd``."""
    L, X = g.layout, g.state_layout
    out = []
    for k, (b, obj, body) in enumerate(
        ((1, g.obj1, g.effector1_body), (3, g.obj2, g.effector2_body))
    ):
        Uc = U[L.U[f"contact{k + 1}"]]
        pa, Ra = q[X[f"X{b}"]], quat_rotation(q[X[f"Q{b}"]])
        so = obj.symbolic(Uc[2], Uc[3], closed_form=True)  # index-ok: the object's (u, v)
        C, pc = R2 @ so["frame"], X2 + R2 @ so["p"]
        Ukd = L.nu["U1d" if k == 0 else "U3d"]
        rr = g.contacts[k].rolling_rates_sym(Uc, nu[Ukd], closed_form=True)
        r2, r = pc - X2, pc - pa
        wr = C @ rr.omega
        w = w2 + wr
        v = nu[L.nu["X2d"]] + ca.cross(w2, r2) - ca.cross(w, r)
        wd = ca.cross(w2, wr) + C @ (ca.cross(rr.frame_rate, rr.omega) + rr.omega_rate)
        Ct = C[:, 0:2] @ rr.tangent  # index-ok: the contact frame's tangent columns
        vd = ca.cross(w2, ca.cross(w2, r2) + Ct)
        vd = vd - ca.cross(wd, r) - ca.cross(w, ca.cross(w, r) + Ct)
        out.append(
            {
                "b": b, "body": body, "pa": pa, "Ra": Ra, "C": C, "pc": pc, "r2": r2, "r": r,
                "Ukd": Ukd, "rr": rr, "wr": wr, "w": w, "v": v, "wd": wd, "vd": vd,
                "G": ca.jacobian(wr, nu[Ukd]),
            }
        )  # fmt: skip
    return out
