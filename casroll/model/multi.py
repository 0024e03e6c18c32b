"""K effectors rolling on one object: the K-contact system (K >= 2), in CasADi SX.

The same constrained equations as :class:`~casroll.model.system.TwoArmSystem` (pure
rolling, no spin at every contact; Montana's kinematics per contact; ``A(q, U)``, ``S1``,
``S2``, ``f``, ``g`` and the contact forces ``lambda``), for any number ``K >= 2`` of
contacts. Each contact :class:`ContactSpec` has its own effector surface, its own friction
coefficient and its own body: a free rigid effector or a joint-space arm (any
:class:`~casroll.model.effector.Arm`) or a :class:`FixedSupport` (a table: a body with a
fixed pose, no coordinates and no inputs).

Bodies: the effector of contact 1 is body 1, the object body 2, the effector of contact
``k >= 2`` body ``k + 1`` (so that ``K = 2`` keeps the paper's numbering 1, 2, 3).

Vector layout (:attr:`MultiContactSystem.layout`, every block named)
---------------------------------------------------------------------
::

    q   = [arm1 (n1), X2 (3), Phi2 (3), arm2 (n2), ..., armK (nK)]   (a support: n = 0)
    U   = [contact1 (5), ..., contactK (5)],  contact k = [U_eff (2), U_obj (2), psi]
    nu  = [X2' (3), Phi2' (3), U_eff' of every contact (2 each), self-motion rates]
          (no support), or
          [U_eff' of the support's contact (2), U_eff' of every other contact, self rates]
          (one support: the object rolls on it, its twist follows)
    x   = [q, U, nu]
    tau = [arm1, arm2, ..., armK]     the moving arms' inputs (a support has none)
    lam = [F1x, F1y, F1z, M1z, ..., FKx, FKy, FKz, MKz]  force and normal moment of each
          effector on the object, in the object's contact frame (``Fz < 0`` pushes)

Contact ``k``'s blocks have two names: the paper's (``U{2k-1}`` the effector's chart
point, ``U{2k}`` the object's, ``psi{k}``, ``contact{k}``; in ``nu`` ``U{2k-1}d``; in
``lambda`` ``Ft{k}``, ``Fn{k}``, ``Mz{k}``, ``contact{k}``) and per contact
(``contact{k}.U_eff``, ``contact{k}.U_obj``, ``contact{k}.psi``, ``contact{k}.U_effd``;
in ``q`` and ``tau`` ``arm{k}``). With ``K = 2`` and no support the state order, the
names and every Function's numbers are those of
:class:`~casroll.model.system.TwoArmSystem` (checked to 1e-12 in the tests).

A support pins the object's motion to rolling on it: its contact's 4 constraints leave
the object 2 of its 6 velocities, which the support contact's chart rate ``U_eff'``
parametrises (pure rolling on the fixed body: the object's angular velocity is minus the
relative one of Montana's map, and its material point at the contact is at rest). At most
one support: two rolling contacts on fixed bodies leave the object no motion in general
(8 constraints on 6 velocities).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.contact import Contact, c2_R_c1
from casroll.model.effector import Arm, ArmLimitError
from casroll.model.geometry import Surface, check_name
from casroll.model.layout import POSE_UNITS, Layout, Vector, vector
from casroll.model.rigid import PITCH_LIMIT, RigidBody, W_inv, W_rpy, rot_rpy, skew
from casroll.model.states import StartUnreachableError
from casroll.model.system import (
    ContactFrames,
    Dynamics,
    Kinematics,
    Symbols,
    constrained_dynamics,
)

__all__ = ["ContactSpec", "FixedSupport", "MultiContactSystem", "lambda_vector", "multi_layout"]

_CHART_UNITS = {"plane": ("m", "m"), "cylinder": ("rad", "m")}


def _units(surface: Surface) -> tuple[str, str]:
    return _CHART_UNITS.get(surface.name, ("rad", "rad"))


def _force_unit(coordinate_unit: str) -> str:
    return {"m": "N", "rad": "N m"}.get(coordinate_unit, "")


@dataclass(frozen=True)
class FixedSupport:
    """A fixed body (a table, a wall): a surface at a constant pose, no coordinates, no inputs.

    Parameters
    ----------
    position : 3 floats
        Origin of the support's surface frame in the inertial frame [m].
    rpy : 3 floats
        Its orientation, roll-pitch-yaw [rad] (:func:`~casroll.model.rigid.rot_rpy`).
    name : str
        Used in messages.
    """

    position: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    name: str = "support"

    n = 0
    redundancy = 0

    def __post_init__(self) -> None:
        for label in ("position", "rpy"):
            v = getattr(self, label)
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                a = np.zeros(0)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f"FixedSupport: {label} must be 3 finite numbers, got {v!r}")
            object.__setattr__(self, label, tuple(float(c) for c in a))

    @property
    def rotation(self) -> np.ndarray:
        """The support frame's rotation (3x3, body to world)."""
        return np.array(rot_rpy(ca.DM(self.rpy)), dtype=float)

    def effector_pose(self, theta=None) -> tuple[ca.DM, ca.DM]:
        """``(p, R)`` of the support frame (constants)."""
        return ca.DM(self.position), ca.DM(self.rotation)


@dataclass(frozen=True)
class ContactSpec:
    """One contact of a :class:`MultiContactSystem`.

    Parameters
    ----------
    effector : Surface
        The surface of the body touching the object, in that body's frame (the arm's
        effector frame, or the support's frame).
    body : Arm or FixedSupport
        A free effector or joint-space arm (:class:`~casroll.model.effector.Arm`), or a
        :class:`FixedSupport`.
    mu : float
        This contact's friction coefficient (> 0; the internal-force distribution's cone).
    """

    effector: Surface
    body: Arm | FixedSupport
    mu: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.effector, Surface):
            raise TypeError(
                "ContactSpec: effector must be a casroll Surface, got "
                f"{type(self.effector).__name__}"
            )
        if not isinstance(self.body, (Arm, FixedSupport)):
            raise TypeError(
                "ContactSpec: body must be an arm (casroll.model.effector.Arm: RigidEffector, "
                f"JointArm, URDFArm) or a FixedSupport, got {type(self.body).__name__}"
            )
        mu = self.mu
        if isinstance(mu, bool) or not (isinstance(mu, (int, float)) and math.isfinite(mu)):
            raise ValueError(f"ContactSpec: mu must be a finite number > 0, got {mu!r}")
        if mu <= 0:
            raise ValueError(f"ContactSpec: mu must be > 0, got {mu!r}")
        object.__setattr__(self, "mu", float(mu))

    @property
    def fixed(self) -> bool:
        """True for a :class:`FixedSupport`."""
        return isinstance(self.body, FixedSupport)


def _body_number(k: int) -> int:
    """Body number of contact ``k``'s effector (1-based): 1, then 3, 4, ... (object: 2)."""
    return 1 if k == 1 else k + 1


def _coordinates(spec: ContactSpec, k: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
    if spec.fixed:
        return (), ()
    arm = spec.body
    if k <= 2:
        named = getattr(arm, "coordinate_names_for", None)
        if named is not None:
            return tuple(named(k)), tuple(arm.coordinate_units)
    elif hasattr(arm, "coordinate_names_for"):  # a free effector: x4, y4, ..., yaw4
        b = _body_number(k)
        return tuple(f"{c}{b}" for c in arm.coordinate_names), tuple(arm.coordinate_units)
    return tuple(f"arm{k}.{c}" for c in arm.coordinate_names), tuple(arm.coordinate_units)


def lambda_vector(K: int) -> Vector:
    """The contact forces' layout for ``K`` contacts: ``[F{k}x, F{k}y, F{k}z, M{k}z]`` per
    contact (blocks ``Ft{k}``, ``Fn{k}``, ``Mz{k}``, ``contact{k}``); for ``K = 2``
    :data:`~casroll.model.layout.LAMBDA`."""
    parts, groups = [], []
    for i in range(1, K + 1):
        parts += [
            (f"Ft{i}", (f"F{i}x", f"F{i}y"), ("N", "N")),
            (f"Fn{i}", (f"F{i}z",), ("N",)),
            (f"Mz{i}", (f"M{i}z",), ("N m",)),
        ]
        groups.append((f"contact{i}", f"Ft{i}", f"Mz{i}"))
    return vector("lambda", parts, groups=groups)


def multi_layout(obj: Surface, contacts: Sequence[ContactSpec]) -> Layout:
    """The :class:`~casroll.model.layout.Layout` of a K-contact system (module docstring).

    With two contacts and no support it has every block and element of
    :meth:`Layout.build <casroll.model.layout.Layout.build>` at the same place (plus the
    per-contact aliases).
    """
    K = len(contacts)
    coords = [_coordinates(c, k + 1) for k, c in enumerate(contacts)]
    q_parts = []
    for k in range(K):
        names, units = coords[k]
        q_parts.append((f"arm{k + 1}", names, units))
        if k == 0:
            q_parts += [
                ("X2", ("x2", "y2", "z2"), ("m",) * 3),
                ("Phi2", ("roll2", "pitch2", "yaw2"), ("rad",) * 3),
            ]
    q = vector("q", q_parts, groups=[("object", "X2", "Phi2")])
    U_parts, U_groups = [], []
    for k, spec in enumerate(contacts):
        i = k + 1
        ue, uo = f"U{2 * i - 1}", f"U{2 * i}"
        U_parts += [
            (ue, (f"u{2 * i - 1}", f"v{2 * i - 1}"), _units(spec.effector)),
            (uo, (f"u{2 * i}", f"v{2 * i}"), _units(obj)),
            (f"psi{i}", (f"psi{i}",), ("rad",)),
        ]
        U_groups += [
            (f"contact{i}", ue, f"psi{i}"),
            (f"contact{i}.U_eff", ue, ue),
            (f"contact{i}.U_obj", uo, uo),
            (f"contact{i}.psi", f"psi{i}", f"psi{i}"),
        ]
    U = vector("U", U_parts, groups=U_groups)
    support = [k for k, c in enumerate(contacts) if c.fixed]
    nu_parts, nu_groups = [], []
    if not support:
        nu_parts += [
            ("X2d", ("x2'", "y2'", "z2'"), ("m/s",) * 3),
            ("Phi2d", ("roll2'", "pitch2'", "yaw2'"), ("rad/s",) * 3),
        ]
        nu_groups.append(("object_d", "X2d", "Phi2d"))
    order = support + [k for k in range(K) if k not in support]
    for k in order:
        i = k + 1
        b = f"U{2 * i - 1}d"
        units = tuple(f"{u}/s" for u in _units(contacts[k].effector))
        nu_parts.append((b, (f"u{2 * i - 1}'", f"v{2 * i - 1}'"), units))
        nu_groups.append((f"contact{i}.U_effd", b, b))
    for k, spec in enumerate(contacts):
        r = 0 if spec.fixed else spec.body.redundancy
        b = _body_number(k + 1)
        nu_parts.append((f"self{b}", tuple(f"s{b}_{j}" for j in range(r)), ("rad/s",) * r))
    nu = vector("nu", nu_parts, groups=nu_groups)
    tau_parts, tau_groups = [], []
    for k in range(K):
        arm = f"arm{k + 1}"
        names, units = coords[k]
        tn, tu = tuple(f"tau[{n}]" for n in names), tuple(_force_unit(u) for u in units)
        if tuple(units) == POSE_UNITS:  # a free effector: force, then RPY torque
            tau_parts += [(f"{arm}_force", tn[:3], tu[:3]), (f"{arm}_torque", tn[3:], tu[3:])]
            tau_groups.append((arm, f"{arm}_force", f"{arm}_torque"))
        else:
            tau_parts.append((arm, tn, tu))
    tau = vector("tau", tau_parts, groups=tau_groups)
    lam = lambda_vector(K)
    ny = nu.size
    y0 = vector("y", [("y", (), ())])
    draft = Layout(q, U, nu, tau, lam, y0, y0)
    return draft.with_outputs(tuple(f"y{i}" for i in range(ny)), ("",) * ny)


# ====================================================================== the system
@dataclass(frozen=True, eq=False)
class MultiContactSystem:
    """K effectors (arms, free bodies or fixed supports) rolling on one passive object.

    Parameters
    ----------
    obj : Surface
        The object's surface in its body frame (origin at its centre of mass unless
        ``obj_body.com`` says otherwise).
    obj_body : RigidBody
        Mass properties of the object.
    contacts : sequence of ContactSpec
        ``K >= 2`` contacts, at most one of them on a :class:`FixedSupport`.
    gravity : 3-tuple
        Gravity in the inertial frame [m/s^2].
    name : str
        Prefix of every Function name.

    The Functions (``A``, ``A3``, ``S1``, ``S2``, ``f``, ``g``, ``xdot``,
    ``contact_forces``, ``energy``, ``dynamics_terms``, ``residuals``, ``grasp_map``) have
    the inputs and outputs of :class:`~casroll.model.system.TwoArmSystem`'s, sized by
    :attr:`layout` (``A``: 4K x nq, ``S2``: 5K x nnu, ``lambda``: 4K).
    """

    obj: Surface
    obj_body: RigidBody
    contacts: tuple[ContactSpec, ...]
    gravity: tuple = (0.0, 0.0, -9.81)
    name: str = "multi"

    def __post_init__(self) -> None:
        check_name(self.name, "MultiContactSystem")
        if not isinstance(self.obj, Surface):
            raise TypeError(f"MultiContactSystem: obj must be a Surface, got {self.obj!r}")
        if not isinstance(self.obj_body, RigidBody):
            raise TypeError(
                f"MultiContactSystem: obj_body must be a RigidBody, got {self.obj_body!r}"
            )
        specs = tuple(self.contacts)
        if len(specs) < 2:
            raise ValueError(
                f"MultiContactSystem: needs at least 2 contacts, got {len(specs)} "
                "(one effector alone cannot hold the object)"
            )
        for k, c in enumerate(specs):
            if not isinstance(c, ContactSpec):
                raise TypeError(
                    f"MultiContactSystem: contact {k + 1} must be a ContactSpec, "
                    f"got {type(c).__name__}"
                )
        n_fixed = sum(c.fixed for c in specs)
        if n_fixed > 1:
            raise ValueError(
                f"MultiContactSystem: {n_fixed} fixed supports; at most one is supported "
                "(rolling on two fixed bodies leaves the object no motion: 8 constraints "
                "on its 6 velocities)"
            )
        if n_fixed == len(specs):
            raise ValueError("MultiContactSystem: every contact is fixed; give an arm")
        try:
            g = tuple(float(v) for v in self.gravity)
        except (TypeError, ValueError):
            g = ()
        if len(g) != 3 or not all(math.isfinite(v) for v in g):
            raise ValueError(
                f"MultiContactSystem: gravity must be 3 finite numbers [m/s^2], got "
                f"{self.gravity!r}"
            )
        object.__setattr__(self, "contacts", specs)
        object.__setattr__(self, "gravity", g)

    # ------------------------------------------------------------------ structure
    @property
    def K(self) -> int:
        """The number of contacts."""
        return len(self.contacts)

    @property
    def support(self) -> int | None:
        """Index (0-based) of the contact on the fixed support, or None."""
        for k, c in enumerate(self.contacts):
            if c.fixed:
                return k
        return None

    @property
    def mu(self) -> tuple[float, ...]:
        """The contacts' friction coefficients."""
        return tuple(c.mu for c in self.contacts)

    @cached_property
    def layout(self) -> Layout:
        """Names, slices and labels of every vector (:func:`multi_layout`)."""
        return multi_layout(self.obj, self.contacts)

    @cached_property
    def contact_models(self) -> tuple[Contact, ...]:
        """Montana's kinematics per contact (:class:`~casroll.model.contact.Contact`)."""
        return tuple(
            Contact(c.effector, self.obj, f"{self.name}_c{k + 1}")
            for k, c in enumerate(self.contacts)
        )

    @cached_property
    def sym(self) -> Symbols:
        """The SX symbols ``q, U, nu, x, tau, qd`` (:class:`~casroll.model.system.Symbols`)."""
        L = self.layout
        q, U, nu = ca.SX.sym("q", L.nq), ca.SX.sym("U", L.nU), ca.SX.sym("nu", L.nnu)
        return Symbols(
            q, U, nu, ca.vertcat(q, U, nu), ca.SX.sym("tau", L.ntau), ca.SX.sym("qd", L.nq)
        )

    def arm_coordinates(self, q, k: int):
        """``theta`` of the effector of contact ``k`` (1-based; empty for a support)."""
        return q[self.layout.q[f"arm{k}"]]

    def object_pose(self, q):
        """``(X2, Phi2)`` of the object in a vector with the layout of ``q``."""
        L = self.layout.q
        return q[L["X2"]], q[L["Phi2"]]

    def _pose(self, q, k: int):
        spec = self.contacts[k]
        if spec.fixed:
            return spec.body.effector_pose()
        return spec.body.effector_pose(self.arm_coordinates(q, k + 1))

    def _twist(self, q, qd, k: int):
        spec = self.contacts[k]
        if spec.fixed:
            return ca.DM.zeros(3), ca.DM.zeros(3)
        return spec.body.effector_twist(
            self.arm_coordinates(q, k + 1), self.arm_coordinates(qd, k + 1)
        )

    # ------------------------------------------------------------------ kinematics
    def contact_frames(self, q, U, k: int) -> ContactFrames:
        """World quantities at contact ``k`` (0-based) for SX ``q``, ``U``."""
        Uc = U[self.layout.U[f"contact{k + 1}"]]
        X2, P2 = self.object_pose(q)
        pa, Ra = self._pose(q, k)
        R2 = rot_rpy(P2)
        so = self.obj.symbolic(Uc[2], Uc[3])
        se = self.contacts[k].effector.symbolic(Uc[0], Uc[1])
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
        """The kinematic block (:class:`~casroll.model.system.Kinematics`; ``contacts``
        holds K frames, ``A`` is 4K x nq, ``A3`` 5K x nq)."""
        s, L = self.sym, self.layout
        q, U, nu = s.q, s.U, s.nu
        X2, P2 = self.object_pose(q)
        geos = tuple(self.contact_frames(q, U, k) for k in range(self.K))
        Ucd = [None] * self.K
        j = self.support
        if j is None:
            X2d, P2d = nu[L.nu["X2d"]], nu[L.nu["Phi2d"]]
            w2 = W_rpy(P2) @ P2d
        else:
            # The object rolls on the fixed support: its twist follows the support rate.
            geo = geos[j]
            Ud = nu[L.nu[f"contact{j + 1}.U_effd"]]
            w_rel, Ucd[j] = self.contact_models[j].rolling_from_effector_sym(geo.U, Ud)
            w2 = -geo.C_obj @ w_rel
            X2d = ca.cross(geo.p_obj - X2, w2)
            P2d = W_inv(P2) @ w2
        arm_rates = []
        for k in range(self.K):
            spec = self.contacts[k]
            if spec.fixed:
                arm_rates.append(ca.SX(0, 1))
                continue
            geo = geos[k]
            U1d = nu[L.nu[f"contact{k + 1}.U_effd"]]
            w_rel, Ucd[k] = self.contact_models[k].rolling_from_effector_sym(geo.U, U1d)
            wa = w2 + geo.C_obj @ w_rel
            pc = geo.p_obj
            va = X2d + ca.cross(w2, pc - X2) - ca.cross(wa, pc - geo.p_arm)
            theta = self.arm_coordinates(q, k + 1)
            s_self = nu[L.nu[f"self{_body_number(k + 1)}"]]
            arm_rates.append(spec.body.coordinate_rates(theta, va, wa, s_self))
        qdot = ca.vertcat(arm_rates[0], X2d, P2d, *arm_rates[1:])
        Udot = ca.vertcat(*Ucd)
        S1 = ca.jacobian(qdot, nu)
        S2 = ca.jacobian(Udot, nu)
        # Constraint rows from a free q' (contact-point relative velocity and spin).
        qd = s.qd
        X2dq, P2dq = self.object_pose(qd)
        rows, A3_rows = [], []
        for k in range(self.K):
            geo = geos[k]
            va0, wa = self._twist(q, qd, k)
            w2f = W_rpy(P2) @ P2dq
            pc = geo.p_obj
            va = va0 + ca.cross(wa, pc - geo.p_arm)
            v2 = X2dq + ca.cross(w2f, pc - X2)
            C = geo.C_obj
            Vrel = C.T @ (va - v2)
            wrel = C.T @ (wa - w2f)
            rows += [Vrel, wrel[2]]
            Ucd_k, _ = self.contact_models[k].first_order_sym(geo.U, Vrel, wrel)
            A3_rows.append(Ucd_k)
        A = ca.jacobian(ca.vertcat(*rows), qd)
        A3 = ca.jacobian(ca.vertcat(*A3_rows), qd)
        return Kinematics(geos, qdot, Udot, S1, S2, A, A3)

    # ------------------------------------------------------------------ dynamics
    def _bodies(self, q, qd):
        """``(model, coordinates, rates)`` in ``q``'s order: the object's model is None
        (its pose and rates as pairs); supports are left out."""
        out = []
        for k, spec in enumerate(self.contacts):
            if not spec.fixed:
                out.append(
                    (spec.body, self.arm_coordinates(q, k + 1), self.arm_coordinates(qd, k + 1))
                )
            if k == 0:
                out.append((None, self.object_pose(q), self.object_pose(qd)))
        return out

    @cached_property
    def dynamics(self) -> Dynamics:
        """The dynamic block (:class:`~casroll.model.system.Dynamics`; ``lam`` 4K)."""
        s, L = self.sym, self.layout
        q, nu = s.q, s.nu
        qd = self.kinematics.S1 @ nu
        blocks, E_rows = [], []
        ntau = L.ntau
        col = 0
        for model, th, thd in self._bodies(q, qd):
            if model is None:
                M, V, G = self.obj_body.lagrange_terms(*th, *thd, self.gravity)
                E_rows.append(ca.SX.zeros(6, ntau))
            else:
                M, V, G = model.terms(th, thd, self.gravity)
                Ek = model.input_map(th)
                Ek = ca.SX.eye(model.n) if Ek is None else Ek
                E_rows.append(
                    ca.horzcat(
                        ca.SX.zeros(model.n, col), Ek, ca.SX.zeros(model.n, ntau - col - model.n)
                    )
                )
                col += model.n
            blocks.append((M, V, G))
        M = ca.diagcat(*[b[0] for b in blocks])
        V = ca.vertcat(*[b[1] for b in blocks])
        G = ca.vertcat(*[b[2] for b in blocks])
        E = ca.vertcat(*E_rows)
        return constrained_dynamics(self, qd, M, V, G, E)

    # ------------------------------------------------------------------ Functions
    def _fn(self, label, ins, outs, names_in, names_out) -> ca.Function:
        return ca.Function(f"{self.name}_{label}", ins, outs, names_in, names_out)

    @cached_property
    def A(self) -> ca.Function:
        """``(q, U) -> A``: constraint matrix (4K x nq), ``A q' = 0``."""
        s = self.sym
        return self._fn("A", [s.q, s.U], [self.kinematics.A], ["q", "U"], ["A"])

    @cached_property
    def A3(self) -> ca.Function:
        """``(q, U) -> A3``: first-order contact map (5K x nq), ``U' = A3 q'``."""
        s = self.sym
        return self._fn("A3", [s.q, s.U], [self.kinematics.A3], ["q", "U"], ["A3"])

    @cached_property
    def S1(self) -> ca.Function:
        """``(q, U) -> S1``: nq x nnu, ``q' = S1 nu``, ``A S1 = 0``."""
        s = self.sym
        return self._fn("S1", [s.q, s.U], [self.kinematics.S1], ["q", "U"], ["S1"])

    @cached_property
    def S2(self) -> ca.Function:
        """``(q, U) -> S2``: 5K x nnu, ``U' = S2 nu``."""
        s = self.sym
        return self._fn("S2", [s.q, s.U], [self.kinematics.S2], ["q", "U"], ["S2"])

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
        """``(x, tau) -> (lambda[4K], qdd[nq])``: forces of the effectors on the object."""
        s, d = self.sym, self.dynamics
        return self._fn(
            "contact_forces", [s.x, s.tau], [d.lam, d.qdd], ["x", "tau"], ["lambda", "qdd"]
        )

    @cached_property
    def energy(self) -> ca.Function:
        """``x -> (kinetic, potential)`` [J] of the moving bodies."""
        s, d = self.sym, self.dynamics
        return self._fn("energy", [s.x], [d.kinetic, d.potential], ["x"], ["kinetic", "potential"])

    @cached_property
    def grasp_map(self) -> ca.Function:
        """``x -> G`` (6 x 4K): ``G lambda`` is the net force (world) and moment about the
        object's centre of mass (world) of the contact forces on the object.

        Columns per contact: the force ``C [Fx, Fy, Fz]`` (``C`` the object's contact
        frame) at the contact point, and the moment ``Mz`` about the normal.
        """
        s = self.sym
        X2, P2 = self.object_pose(s.q)
        com = X2 + rot_rpy(P2) @ ca.DM(self.obj_body.com)
        cols = []
        for geo in self.kinematics.contacts:
            C = geo.C_obj
            cols += [ca.vertcat(C, skew(geo.p_obj - com) @ C), ca.vertcat(ca.SX.zeros(3), C[:, 2])]
        return self._fn("grasp_map", [s.x], [ca.horzcat(*cols)], ["x"], ["G"])

    @cached_property
    def residuals(self) -> ca.Function:
        """``x -> (gap[3K], normal[3K], psi[2K], slip[3K], spin[K])``: consistency
        residuals, as
        :attr:`TwoArmSystem.residuals <casroll.model.system.TwoArmSystem.residuals>`."""
        s = self.sym
        q, U, nu = s.q, s.U, s.nu
        qd = self.kinematics.S1 @ nu
        X2d, P2d = self.object_pose(qd)
        gap, nrm, psi, slip, spin = [], [], [], [], []
        for k in range(self.K):
            geo = self.contact_frames(q, U, k)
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
            va0, wa = self._twist(q, qd, k)
            w2 = W_rpy(self.object_pose(q)[1]) @ P2d
            va = va0 + ca.cross(wa, geo.p_eff - geo.p_arm)
            v2 = X2d + ca.cross(w2, geo.p_obj - geo.X2)
            slip.append(va - v2)
            spin.append(ca.dot(wa - w2, Co[:, 2]))
        outs = [ca.vertcat(*v) for v in (gap, nrm, psi, slip, spin)]
        return self._fn("residuals", [s.x], outs, ["x"], ["gap", "normal", "psi", "slip", "spin"])

    def consistency(self, x) -> dict[str, float]:
        """Max-abs of each residual of :attr:`residuals` at ``x``."""
        out = self.residuals(x=np.asarray(x, float))
        return {k: float(np.max(np.abs(np.array(v)))) for k, v in out.items()}

    # ------------------------------------------------------------------ construction
    @staticmethod
    def from_two_arm(
        system, mu: tuple[float, float] = (0.5, 0.5), extra: tuple = (), name: str | None = None
    ) -> MultiContactSystem:
        """The K-contact system of a :class:`~casroll.model.system.TwoArmSystem`: its two
        contacts (friction ``mu``) first, then the contacts ``extra`` (``ContactSpec``)."""
        specs = (
            ContactSpec(system.effector1, system.arm1, mu[0]),
            ContactSpec(system.effector2, system.arm2, mu[1]),
            *extra,
        )
        return MultiContactSystem(
            system.obj,
            system.obj_body,
            specs,
            system.gravity,
            system.name if name is None else name,
        )

    def check_state(self, x, tol: float = 1e-8) -> None:
        """Raise ``ValueError`` naming the cause if ``x`` is not a consistent state (its
        size, finiteness, the object's pitch, every arm's limits, every chart point's
        regularity, then the residuals of :attr:`residuals` against ``tol``)."""
        L = self.layout
        x = np.asarray(x, dtype=float)
        if x.shape != (L.nx,):
            raise ValueError(
                f"state must have shape ({L.nx},) = [q({L.nq}), U({L.nU}), nu({L.nnu})], "
                f"got {x.shape}"
            )
        if not np.all(np.isfinite(x)):
            raise ValueError("state has non-finite entries")
        X = L.x
        if abs(np.cos(x[X.index("pitch2")])) < PITCH_LIMIT:
            raise ValueError("object: pitch is +-pi/2, the roll-pitch-yaw singularity")
        for k, spec in enumerate(self.contacts):
            if not spec.fixed:
                try:
                    spec.body.check(x[X[f"arm{k + 1}"]])
                except ArmLimitError as err:
                    raise ValueError(f"arm {k + 1}: {err}") from None
            for srf, b in ((spec.effector, "U_eff"), (self.obj, "U_obj")):
                uv = x[X[f"contact{k + 1}.{b}"]]
                try:
                    srf.check_regular(uv[0], uv[1])
                except ValueError as err:
                    raise ValueError(f"contact {k + 1} coordinates {b}: {err}") from None
        bad = {k: v for k, v in self.consistency(x).items() if v > tol}
        if bad:
            msg = "; ".join(f"{k} {v:.3g} > {tol:g}" for k, v in bad.items())
            raise ValueError(
                f"inconsistent state ({msg}). Build states with "
                "MultiContactSystem.consistent_state."
            )

    # ------------------------------------------------------------------ states
    def consistent_state(self, X2, Phi2, Uc: Sequence, nu=None, guess=None) -> np.ndarray:
        """A state ``x`` with every contact touching and its normals opposed.

        ``Phi2`` (the object's orientation) and ``Uc`` (K contact coordinates, each the
        ``U`` block ``contact{k}``) are chosen; the effector frames follow, each arm's
        coordinates by its inverse kinematics (``guess[k]`` its start if given). With a
        support, its contact's point on the support (``U_eff``) is kept, and the object
        point, ``psi`` and the object position ``X2`` are solved for (``U_obj`` of ``Uc``
        starts the search): ``X2`` must then be None or that position.

        Raises
        ------
        ValueError
            A contact at a singular chart point, the object's pitch at +-pi/2, a support
            contact that cannot be made (no object point whose normal opposes the
            support's), a given ``X2`` that contradicts the support, or an arm that cannot
            reach its effector pose (:class:`~casroll.model.states.StartUnreachableError`).
        """
        L = self.layout
        if len(Uc) != self.K:
            raise ValueError(f"consistent_state: Uc needs {self.K} contact blocks, got {len(Uc)}")
        Phi2 = np.asarray(Phi2, float).reshape(3)
        if abs(np.cos(Phi2[1])) < PITCH_LIMIT:
            raise ValueError("object: pitch +-pi/2 is the roll-pitch-yaw singularity")
        R2 = np.array(rot_rpy(ca.DM(Phi2)), float)
        U = np.zeros(L.nU)
        for k in range(self.K):
            U[L.U[f"contact{k + 1}"]] = np.asarray(Uc[k], float).reshape(5)
        j = self.support
        if j is not None:
            X2_s = self._rest_on_support(R2, U, j)
            if X2 is not None and np.max(np.abs(np.asarray(X2, float) - X2_s)) > 1e-9:
                raise ValueError(
                    f"consistent_state: X2 = {np.asarray(X2, float).tolist()} contradicts the "
                    f"support, on which the object rests at X2 = {X2_s.tolist()}; pass X2=None"
                )
            X2 = X2_s
        elif X2 is None:
            raise ValueError(
                "consistent_state: X2 (the object's position) is needed: no support fixes it"
            )
        X2 = np.asarray(X2, float).reshape(3)
        q = np.zeros(L.nq)
        q[L.q["X2"]], q[L.q["Phi2"]] = X2, Phi2
        for k, spec in enumerate(self.contacts):
            Uk = U[L.U[f"contact{k + 1}"]]
            so = _point_frame(self.obj, Uk[2], Uk[3])
            se = _point_frame(spec.effector, Uk[0], Uk[1])
            if spec.fixed:
                continue
            pc = X2 + R2 @ so[0]
            Ceff = R2 @ so[1] @ np.array(c2_R_c1(Uk[4]))
            Ra = Ceff @ se[1].T
            pa = pc - Ra @ se[0]
            g = None if guess is None else guess[k]
            try:
                q[L.q[f"arm{k + 1}"]] = spec.body.inverse_kinematics(pa, Ra, g)
            except ArmLimitError as err:
                raise StartUnreachableError(f"arm {k + 1}: {err}") from None
        nu = np.zeros(L.nnu) if nu is None else L.nu.check(nu, "nu")
        return np.concatenate([q, U, nu])

    def _rest_on_support(self, R2: np.ndarray, U: np.ndarray, j: int) -> np.ndarray:
        """Solve the support contact's object point and psi (in ``U``, in place) for the
        object orientation ``R2``; return the object position ``X2``."""
        L, spec = self.layout, self.contacts[j]
        blk = L.U[f"contact{j + 1}"]
        Uk = U[blk]
        ps, Rs = np.array(spec.body.position, float), spec.body.rotation
        se = _point_frame(spec.effector, Uk[0], Uk[1])
        n_s = Rs @ se[1][:, 2]  # the support's outward normal (world)
        t1, t2 = Rs @ se[1][:, 0], Rs @ se[1][:, 1]
        uv = np.array(Uk[2:4], float)
        frame = self.obj.frame
        for _ in range(50):  # Newton on the tangential parts of R2 n_obj + n_s
            n_o = R2 @ np.array(frame(*uv), float)[:, 2]
            r = np.array([t1 @ n_o, t2 @ n_o])
            if np.max(np.abs(r)) < 1e-14 and n_o @ n_s < 0:
                break
            h = 1e-7
            Jm = np.zeros((2, 2))
            for i in range(2):
                d = np.zeros(2)
                d[i] = h
                n_p = R2 @ np.array(frame(*(uv + d)), float)[:, 2]
                n_m = R2 @ np.array(frame(*(uv - d)), float)[:, 2]
                Jm[:, i] = [t1 @ (n_p - n_m), t2 @ (n_p - n_m)]
            Jm /= 2 * h
            try:
                uv = uv - np.linalg.solve(Jm, r)
            except np.linalg.LinAlgError:
                break
        n_o = R2 @ np.array(frame(*uv), float)[:, 2]
        if np.max(np.abs([t1 @ n_o, t2 @ n_o])) > 1e-10 or n_o @ n_s > 0:
            raise ValueError(
                f"consistent_state: no object point near U_obj = {Uk[2:4].tolist()} whose "
                "normal opposes the support's; start U_obj of the support contact nearer "
                "the object's lowest point"
            )
        so = _point_frame(self.obj, uv[0], uv[1])
        Co = R2 @ so[1]
        e1 = Rs @ se[1][:, 0]  # psi: cos = e1_eff . e1_obj, sin = -e1_eff . e2_obj
        psi = math.atan2(-(e1 @ Co[:, 1]), e1 @ Co[:, 0])
        Uk = np.array([Uk[0], Uk[1], uv[0], uv[1], psi])
        U[blk] = Uk
        pc = ps + Rs @ se[0]
        return pc - R2 @ so[0]


def _point_frame(srf: Surface, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    srf.check_regular(u, v)
    return np.array(srf.point(u, v), float).ravel(), np.array(srf.frame(u, v), float)
