"""A 6-DOF revolute arm (PUMA-like) in joint space, behind the :class:`~casroll.model.effector.Arm`
interface.

:class:`JointArm` is a 6R arm with a spherical wrist (PUMA-like, without shoulder or elbow
offsets). Its coordinates in the two-arm system are its six **joint angles** ``theta``
[rad] and its inputs the six **joint torques** [N m] (:class:`~casroll.model.effector.Arm`: FK of
link 6, the geometric Jacobian, the joint-space Lagrangian terms, inverse dynamics). Its
closed-form IK builds initial states (``consistent_state``). The operational-space form
(effector pose ``x = (X, Phi)`` as coordinates, ``JinvT = J^-T``) is kept as
:meth:`JointArm.operational_terms`, an independent check of the joint-space terms.

Kinematics (all frames body-to-world rotations; ``Rz``, ``Ry`` elementary rotations)
------------------------------------------------------------------------------------
Base frame ``B``: origin ``base_position``, rotation ``R_B = rot_rpy(base_rpy)``. Link ``i``
has frame ``(p_i, R_i)``::

    link 1 (column)    p_1 = p_B                           R_1 = R_B Rz(theta1)
    link 2 (upper arm) p_2 = p_B + d1 R_B e_z  (shoulder)  R_2 = R_1 Ry(theta2)
    link 3 (forearm)   p_3 = p_2 + a2 R_2 e_z  (elbow)     R_3 = R_2 Ry(theta3)
    link 4             p_4 = p_3 + a3 R_3 e_z  (wrist w)   R_4 = R_3 Rz(theta4)
    link 5             p_5 = w                             R_5 = R_4 Ry(theta5)
    link 6 (effector)  p_6 = w + d6 R_6 e_z                R_6 = R_5 Rz(theta6)

Link 6's frame *is* the effector frame of the two-arm system (the effector's contact
surface is given in it). At ``theta = 0`` the arm stands straight up. The wrist is a ZYZ
(Euler) wrist: ``R_3^T R_6 = Rz(theta4) Ry(theta5) Rz(theta6)``.

Inverse kinematics (closed form, one branch)
--------------------------------------------
The wrist centre ``w = X - d6 R(Phi) e_z`` fixes ``theta1 = atan2(w_y, w_x)`` (in the base
frame, relative to the shoulder; the wrist centre in front of the shoulder), then
``theta3`` by the law of cosines and ``theta2`` by atan2; the wrist angles follow from
``R_3^T R(Phi)``. Branches: ``elbow_up`` (``sin theta3 > 0``: the elbow above the
shoulder-wrist line when reaching forward) and ``wrist_flip`` (``sin theta5 < 0``); the
shoulder branch is fixed (the wrist centre in front of joint 1's axis, ``theta1`` from
atan2). No solution: the wrist centre farther from the shoulder than ``a2 + a3`` or
closer than ``|a2 - a3|``. Singular: ``sin theta3 = 0`` (elbow stretched or folded, at
those two distances), the wrist centre on the axis of joint 1 (shoulder singularity) and
``sin theta5 = 0`` (wrist singularity: axes 4 and 6 aligned). Expressions are SX and
cannot raise; :meth:`JointArm.check_pose` raises a ``ValueError`` naming each case.

Dynamics in operational coordinates
-----------------------------------
The joint-space Lagrangian ``L = T - P`` is built from the links' rigid-body energies
(each link frame by forward kinematics); expressed in ``x`` by ``theta = IK(x)`` and
``theta' = J(theta)^-1 x'`` (a linear solve), with ``J = d(X, Phi)/d theta``::

    T(x, x') = 1/2 theta'^T M_theta(theta) theta',   P(x) = P_theta(IK(x))

``M, V, G`` are its Euler-Lagrange terms in ``x`` (derived on fresh symbols and inlined,
like :meth:`RigidBody.lagrange_function`) and ``JinvT = J^-T``: the arm obeys
``M x'' + V + G = J^-T tau - Q lambda``, i.e. the joint-space equations
``M_theta theta'' + C_theta + G_theta = tau - J^T Q lambda`` mapped by ``J^-T``.

Joint space (what the two-arm system uses)
------------------------------------------
``M_theta, V, G`` are the Euler-Lagrange terms of ``L(theta, theta') = T - P`` (the links'
rigid-body energies by FK, derived on fresh symbols and inlined); the effector twist is
``[v; w] = J_g(theta) theta'`` with ``J_g = [d p_6 / d theta; z_1, y_2, y_3, z_4, y_5,
z_6]`` (the joint axes in the world); ``coordinate_rates`` solves ``J_g theta' = [v; w]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.effector import ArmLimitError
from casroll.model.layout import TWIST
from casroll.model.rigid import PITCH_LIMIT, RigidBody, rot_rpy, rpy_from_matrix, rpy_of

__all__ = ["PATH_MIN", "SINGULAR_TOL", "JointArm"]


# ---- operational-space terms (energy, Euler-Lagrange), pose check, URDF writer


def energy_function(arm) -> ca.Function:
    """``(X, Phi, Xd, Phid, gravity) -> (kinetic [J], potential [J])`` in ``x``."""
    s = arm._sym
    args = [s[k] for k in ("X", "Phi", "Xd", "Phid", "gravity")]
    th, thd, _ = arm._operational(*args)
    T, P = arm.joint_energy(th, thd, s["gravity"])
    return ca.Function(
        f"{arm.name}_energy",
        args,
        [T, P],
        ["X", "Phi", "Xd", "Phid", "gravity"],
        ["kinetic", "potential"],
    )


def lagrange_function(arm) -> ca.Function:
    """``(X, Phi, Xd, Phid, gravity) -> (M, V, G, JinvT)``: operational-space terms.

    ``M`` (6x6) [kg, kg m, kg m^2], ``V`` (6) and ``G`` (6) the Euler-Lagrange terms of
    ``L(x, x') = T - P`` in ``x = (X, Phi)`` (forces [N] / generalised torques [N m]
    conjugate to ``X`` / ``Phi``) and ``JinvT = J(IK(x))^-T`` (6x6), so that ``JinvT
    tau`` is the generalised force of the joint torques ``tau`` [N m].
    """
    s = arm._sym
    X, Phi, Xd, Phid, g = (s[k] for k in ("X", "Phi", "Xd", "Phid", "gravity"))
    q, qd = ca.vertcat(X, Phi), ca.vertcat(Xd, Phid)
    th, thd, J = arm._operational(X, Phi, Xd, Phid, g)
    T, P = arm.joint_energy(th, thd, g)
    p = ca.gradient(T, qd)
    M = ca.jacobian(p, qd)
    # (dp/dq) q' as one directional derivative (same value, far fewer nodes).
    V = ca.jtimes(p, q, qd) - ca.gradient(T, q)
    G = ca.gradient(P, q)
    JinvT = ca.solve(J.T, ca.SX.eye(6))
    return ca.Function(
        f"{arm.name}_lagrange",
        [X, Phi, Xd, Phid, g],
        [M, V, G, JinvT],
        ["X", "Phi", "Xd", "Phid", "gravity"],
        ["M", "V", "G", "JinvT"],
    )


def joint_arm_urdf(arm, name: str = "joint_arm") -> str:
    """``arm`` as a URDF text (:meth:`JointArm.to_urdf`)."""
    axes = ("0 0 1", "0 1 0", "0 1 0", "0 0 1", "0 1 0", "0 0 1")
    offsets = ((0, 0, 0), (0, 0, arm.d1), (0, 0, arm.a2), (0, 0, arm.a3), (0, 0, 0))
    offsets += ((0, 0, arm.d6),)
    lines = ['<?xml version="1.0"?>', f'<robot name="{name}">', '  <link name="base"/>']
    for i, body in enumerate(arm.links):
        I = body.inertia
        lines += [
            f'  <link name="link{i + 1}">',
            "    <inertial>",
            f'      <origin xyz="{" ".join(map(repr, body.com))}" rpy="0 0 0"/>',
            f'      <mass value="{body.mass!r}"/>',
            f'      <inertia ixx="{I[0][0]!r}" ixy="{I[0][1]!r}" ixz="{I[0][2]!r}" '
            f'iyy="{I[1][1]!r}" iyz="{I[1][2]!r}" izz="{I[2][2]!r}"/>',
            "    </inertial>",
            "  </link>",
            f'  <joint name="joint{i + 1}" type="revolute">',
            f'    <parent link="{"base" if i == 0 else f"link{i}"}"/>',
            f'    <child link="link{i + 1}"/>',
            f'    <origin xyz="{" ".join(map(repr, map(float, offsets[i])))}" rpy="0 0 0"/>',
            f'    <axis xyz="{axes[i]}"/>',
            '    <limit lower="-10" upper="10" effort="1000" velocity="10"/>',
            "  </joint>",
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def _unskew(W):
    return ca.vertcat(W[2, 1], W[0, 2], W[1, 0])


def finite(value, what: str, shape=None) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if shape is not None and a.shape != shape:
        raise ValueError(f"JointArm: {what} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"JointArm: {what} must be finite, got {value!r}")
    return a


def joint_energy(arm) -> ca.Function:
    """The arm's ``joint_energy`` Function (:attr:`JointArm.joint_energy`)."""
    s = arm._sym
    th, thd, g = s["theta"], s["thetad"], s["gravity"]
    T, P = 0.0, 0.0
    for body, (p, R) in zip(arm.links, arm.link_frames(th), strict=True):
        c = p + R @ ca.DM(body.com)
        v = ca.jtimes(c, th, thd)
        Rd = ca.reshape(ca.jtimes(ca.vec(R), th, thd), 3, 3)
        wb = _unskew(R.T @ Rd)
        T = T + 0.5 * body.mass * ca.dot(v, v) + 0.5 * ca.dot(wb, ca.DM(body.inertia) @ wb)
        P = P - body.mass * ca.dot(g, c)
    return ca.Function(
        f"{arm.name}_joint_energy",
        [th, thd, g],
        [T, P],
        ["theta", "thetad", "gravity"],
        ["kinetic", "potential"],
    )


def check_pose(arm, X, Phi, tol: float) -> np.ndarray:
    """:meth:`JointArm.check_pose`: the joint angles of the pose, or a ``ValueError``."""
    X = finite(X, "X", (3,))
    Phi = finite(Phi, "Phi", (3,))
    who = f"arm {arm.name!r}"
    if abs(math.cos(Phi[1])) < PITCH_LIMIT:
        raise ValueError(f"{who}: effector pitch is +-pi/2 (roll-pitch-yaw singularity)")
    RB = np.array(rot_rpy(ca.DM(arm.base_rpy)))
    Re = np.array(rot_rpy(ca.DM(Phi)))
    w = X - arm.d6 * Re[:, 2]
    wl = RB.T @ (w - np.asarray(arm.base_position)) - np.array([0, 0, arm.d1])
    dist = float(np.linalg.norm(wl))
    if dist > arm.reach:
        raise ValueError(
            f"{who}: pose out of reach: the wrist centre {w.round(4).tolist()} m is "
            f"{dist:.4g} m from the shoulder, {dist - arm.reach:.4g} m beyond the reach "
            f"a2 + a3 = {arm.reach:.4g} m. Move the base closer or the pose in."
        )
    if dist < abs(arm.a2 - arm.a3):
        raise ValueError(
            f"{who}: pose too close: the wrist centre is {dist:.4g} m from the shoulder, "
            f"{abs(arm.a2 - arm.a3) - dist:.4g} m inside the inner limit |a2 - a3| = "
            f"{abs(arm.a2 - arm.a3):.4g} m."
        )
    th = np.array(arm.ik(X, Phi)).ravel()
    if math.hypot(wl[0], wl[1]) < tol * arm.reach:
        raise ValueError(
            f"{who}: shoulder singularity: the wrist centre is on the axis of joint 1 "
            f"(distance {math.hypot(wl[0], wl[1]):.3g} m), theta1 is undetermined."
        )
    if abs(math.sin(th[2])) < tol:
        raise ValueError(
            f"{who}: elbow singularity: the arm is stretched or folded (theta3 = "
            f"{th[2]:.6g} rad, wrist centre {dist:.6g} m from the shoulder, "
            f"reach {arm.reach:.6g} m)."
        )
    if abs(math.sin(th[4])) < tol:
        raise ValueError(
            f"{who}: wrist singularity: theta5 = {th[4]:.3g} rad (axes 4 and 6 aligned), "
            f"theta4 and theta6 are undetermined. Tilt the effector relative to the "
            f"forearm."
        )
    if not np.all(np.isfinite(th)):  # pragma: no cover - guarded above
        raise ValueError(f"{who}: inverse kinematics failed at X={X}, Phi={Phi}")
    return th


_finite = finite

#: ``|sin theta3|``, ``|sin theta5|`` or shoulder radius / reach below this is reported
#: as a singularity by :meth:`JointArm.check_pose`.
SINGULAR_TOL = 1e-6
#: Along a simulation, a singularity measure below this stops the run (``check_path``).
PATH_MIN = 2e-2


def _rz(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def _ry(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


@dataclass(frozen=True, eq=False)
class JointArm:
    """A 6R arm with a spherical (ZYZ) wrist, seen in operational coordinates.

    Parameters
    ----------
    links : tuple of 6 RigidBody
        Mass properties of links 1..6, each in its link frame (see the module docstring):
        mass [kg], inertia about the COM [kg m^2], COM [m]. Link 6 carries the effector
        and its frame is the effector frame.
    d1 : float
        Height of the shoulder (joint 2) above the base along the base z axis [m], >= 0.
    a2 : float
        Upper-arm length, shoulder to elbow [m], > 0.
    a3 : float
        Forearm length, elbow to wrist centre [m], > 0.
    d6 : float
        Wrist centre to the effector frame origin along the effector z axis [m], >= 0.
    base_position : 3-tuple
        Base frame origin in the world [m].
    base_rpy : 3-tuple
        Base frame roll-pitch-yaw angles [rad] (``R_B = rot_rpy(base_rpy)``).
    elbow_up : bool
        IK branch ``sin theta3 > 0`` (``False``: ``sin theta3 < 0``).
    wrist_flip : bool
        IK branch ``sin theta5 < 0`` (``False``: ``sin theta5 > 0``).
    name : str
        Prefix of every casadi Function name (a valid identifier).

    Raises
    ------
    ValueError
        On invalid link data (not 6 RigidBody, non-positive lengths, non-finite base pose,
        a name casadi cannot use).
    """

    links: tuple
    d1: float = 0.3
    a2: float = 0.4
    a3: float = 0.4
    d6: float = 0.1
    base_position: tuple = (0.0, 0.0, 0.0)
    base_rpy: tuple = (0.0, 0.0, 0.0)
    elbow_up: bool = True
    wrist_flip: bool = False
    name: str = "joint_arm"

    def __post_init__(self) -> None:
        links = tuple(self.links)
        if len(links) != 6 or not all(isinstance(b, RigidBody) for b in links):
            raise ValueError(
                f"JointArm: links must be 6 RigidBody (links 1..6), got "
                f"{len(links)} item(s) of types {sorted({type(b).__name__ for b in links})}"
            )
        object.__setattr__(self, "links", links)
        for what, lo, strict in (("d1", 0.0, False), ("a2", 0.0, True), ("a3", 0.0, True)):
            v = float(_finite(getattr(self, what), what))
            if not (v > lo if strict else v >= lo):
                raise ValueError(
                    f"JointArm: {what} must be {'> 0' if strict else '>= 0'} [m], got {v!r}"
                )
            object.__setattr__(self, what, v)
        d6 = float(_finite(self.d6, "d6"))
        if d6 < 0:
            raise ValueError(f"JointArm: d6 must be >= 0 [m], got {d6!r}")
        object.__setattr__(self, "d6", d6)
        p = _finite(self.base_position, "base_position", (3,))
        r = _finite(self.base_rpy, "base_rpy", (3,))
        object.__setattr__(self, "base_position", tuple(p.tolist()))
        object.__setattr__(self, "base_rpy", tuple(r.tolist()))
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise ValueError(f"JointArm: name must be a valid identifier, got {self.name!r}")

    # ------------------------------------------------------------------ factory
    @staticmethod
    def puma_like(
        base_position=(0.0, 0.0, 0.0),
        base_rpy=(0.0, 0.0, 0.0),
        elbow_up: bool = True,
        wrist_flip: bool = False,
        effector: RigidBody | None = None,
        name: str = "puma",
    ) -> JointArm:
        """A small PUMA-like arm: ``d1 = 0.3, a2 = a3 = 0.4, d6 = 0.1`` m, 12.2 kg in all.

        Links are homogeneous boxes along their axes (column 5 kg, upper arm 3 kg,
        forearm 2 kg, wrist links 0.5 kg each); link 6 is a 0.2 kg flange 0.1 m long
        behind the effector frame plus ``effector`` (default the paper's 1 kg plate,
        0.2 x 0.2 x 0.01 m, contact face the frame's z = 0 plane), combined into one
        rigid body about link 6's frame.
        """
        d1, a2, a3, d6 = 0.3, 0.4, 0.4, 0.1
        plate = effector or RigidBody.box(1.0, 0.2, 0.2, 0.01, com=(0.0, 0.0, -0.005))
        flange = RigidBody.box(0.2, 0.05, 0.05, d6, com=(0.0, 0.0, -d6 / 2))
        links = (
            RigidBody.box(5.0, 0.12, 0.12, d1, com=(0.0, 0.0, d1 / 2)),
            RigidBody.box(3.0, 0.08, 0.08, a2, com=(0.0, 0.0, a2 / 2)),
            RigidBody.box(2.0, 0.06, 0.06, a3, com=(0.0, 0.0, a3 / 2)),
            RigidBody.box(0.5, 0.06, 0.06, 0.06),
            RigidBody.box(0.5, 0.06, 0.06, 0.06),
            _combine(flange, plate),
        )
        return JointArm(
            links,
            d1,
            a2,
            a3,
            d6,
            base_position=tuple(base_position),
            base_rpy=tuple(base_rpy),
            elbow_up=elbow_up,
            wrist_flip=wrist_flip,
            name=name,
        )

    # ------------------------------------------------------------------ URDF
    def to_urdf(self, name: str = "joint_arm") -> str:
        """This arm as a URDF (base link ``base``, links ``link1`` .. ``link6``, revolute
        joints ``joint1`` .. ``joint6`` without limits; ``link6``'s frame is the effector
        frame). The base pose is not part of it (give it to the URDF arm)."""
        return joint_arm_urdf(self, name)

    # ------------------------------------------------------------------ geometry
    @property
    def reach(self) -> float:
        """Largest shoulder-to-wrist-centre distance ``a2 + a3`` [m]."""
        return self.a2 + self.a3

    @property
    def total_mass(self) -> float:
        """Sum of the link masses [kg]."""
        return sum(b.mass for b in self.links)

    def link_frames(self, theta) -> list[tuple[ca.SX, ca.SX]]:
        """World frames ``[(p_i (3), R_i (3x3)) for i = 1..6]`` of the links at ``theta``.

        ``theta`` (6) [rad] may be SX, DM or numpy; the result is SX. ``(p_6, R_6)`` is the
        effector frame.
        """
        th = ca.SX(ca.DM(theta)) if not isinstance(theta, ca.SX) else theta
        pB, RB = ca.DM(self.base_position), rot_rpy(ca.DM(self.base_rpy))
        R1 = RB @ _rz(th[0])
        p2 = pB + RB @ ca.DM([0, 0, self.d1])
        R2 = R1 @ _ry(th[1])
        p3 = p2 + self.a2 * R2[:, 2]
        R3 = R2 @ _ry(th[2])
        w = p3 + self.a3 * R3[:, 2]
        R4 = R3 @ _rz(th[3])
        R5 = R4 @ _ry(th[4])
        R6 = R5 @ _rz(th[5])
        p6 = w + self.d6 * R6[:, 2]
        return [(ca.SX(pB), R1), (p2, R2), (p3, R3), (w, R4), (w, R5), (p6, R6)]

    @cached_property
    def _sym(self) -> dict[str, ca.SX]:
        return {
            "theta": ca.SX.sym("theta", 6),
            "thetad": ca.SX.sym("thetad", 6),
            "X": ca.SX.sym("X", 3),
            "Phi": ca.SX.sym("Phi", 3),
            "Xd": ca.SX.sym("Xd", 3),
            "Phid": ca.SX.sym("Phid", 3),
            "gravity": ca.SX.sym("gravity", 3),
        }

    @cached_property
    def fk(self) -> ca.Function:
        """``theta (6) [rad] -> (X (3) [m], Phi (3) [rad])``: forward kinematics."""
        th = self._sym["theta"]
        p6, R6 = self.link_frames(th)[-1]
        return ca.Function(f"{self.name}_fk", [th], [p6, rpy_of(R6)], ["theta"], ["X", "Phi"])

    @cached_property
    def jacobian(self) -> ca.Function:
        """``theta (6) -> J (6x6)``: ``J = d(X, Phi)/d theta`` (analytic Jacobian)."""
        th = self._sym["theta"]
        X, Phi = self.fk(th)
        J = ca.jacobian(ca.vertcat(X, Phi), th)
        return ca.Function(f"{self.name}_jacobian", [th], [J], ["theta"], ["J"])

    def _ik_expr(self, X, Phi):
        """Closed-form IK of the chosen branch as an SX expression (6,)."""
        pB, RB = ca.DM(self.base_position), rot_rpy(ca.DM(self.base_rpy))
        Re = rot_rpy(Phi)
        w = X - self.d6 * Re[:, 2]
        wl = RB.T @ (w - pB) - ca.DM([0, 0, self.d1])
        th1 = ca.atan2(wl[1], wl[0])
        r = ca.cos(th1) * wl[0] + ca.sin(th1) * wl[1]
        z = wl[2]
        a2, a3 = self.a2, self.a3
        c3 = (r**2 + z**2 - a2**2 - a3**2) / (2 * a2 * a3)
        s3 = ca.sqrt(1 - c3**2) * (1 if self.elbow_up else -1)
        th3 = ca.atan2(s3, c3)
        th2 = ca.atan2(r, z) - ca.atan2(a3 * s3, a2 + a3 * c3)
        R3 = RB @ _rz(th1) @ _ry(th2 + th3)
        W = R3.T @ Re
        sg = -1 if self.wrist_flip else 1
        s5 = sg * ca.sqrt(W[0, 2] ** 2 + W[1, 2] ** 2)
        th5 = ca.atan2(s5, W[2, 2])
        th4 = ca.atan2(sg * W[1, 2], sg * W[0, 2])
        th6 = ca.atan2(sg * W[2, 1], -sg * W[2, 0])
        return ca.vertcat(th1, th2, th3, th4, th5, th6)

    @cached_property
    def ik(self) -> ca.Function:
        """``(X (3) [m], Phi (3) [rad]) -> theta (6) [rad]``: closed-form IK, chosen branch.

        Angles come from atan2 (in ``(-pi, pi]``; ``theta2`` may leave it by up to
        ``pi``). Off the workspace or at a singularity the result is NaN or meaningless:
        use :meth:`check_pose` on numbers.
        """
        s = self._sym
        th = self._ik_expr(s["X"], s["Phi"])
        return ca.Function(f"{self.name}_ik", [s["X"], s["Phi"]], [th], ["X", "Phi"], ["theta"])

    # ------------------------------------------------------------------ checks
    def check_pose(self, X, Phi, tol: float = SINGULAR_TOL) -> np.ndarray:
        """Joint angles (6,) [rad] of the pose, or a ``ValueError`` naming the problem.

        Parameters
        ----------
        X : (3,) effector frame origin [m]; Phi : (3,) its roll-pitch-yaw angles [rad].
        tol : a singularity is reported when ``|sin theta3|``, ``|sin theta5|`` or the
            wrist centre's distance from the axis of joint 1 divided by the reach is
            below ``tol``.

        Raises
        ------
        ValueError
            Pose out of reach (by how much), too close to the shoulder, at an elbow,
            shoulder or wrist singularity, or at the roll-pitch-yaw singularity.
        """
        return check_pose(self, X, Phi, tol)

    @cached_property
    def pose_singularity_measures(self) -> ca.Function:
        """``(X, Phi) -> (reach_margin [m], sin3, sin5, shoulder [m])`` of an effector pose.

        ``reach_margin = a2 + a3 - |w - shoulder|`` (negative: out of reach), ``sin3 =
        |sin theta3|`` (0: elbow singularity), ``sin5 = |sin theta5|`` (0: wrist
        singularity) and ``shoulder`` the wrist centre's distance from the axis of joint 1.
        """
        s = self._sym
        X, Phi = s["X"], s["Phi"]
        RB = rot_rpy(ca.DM(self.base_rpy))
        w = X - self.d6 * rot_rpy(Phi)[:, 2]
        wl = RB.T @ (w - ca.DM(self.base_position)) - ca.DM([0, 0, self.d1])
        th = self._ik_expr(X, Phi)
        return ca.Function(
            f"{self.name}_singularity_measures",
            [X, Phi],
            [
                self.reach - ca.norm_2(wl),
                ca.fabs(ca.sin(th[2])),
                ca.fabs(ca.sin(th[4])),
                ca.sqrt(wl[0] ** 2 + wl[1] ** 2),
            ],
            ["X", "Phi"],
            ["reach_margin", "sin3", "sin5", "shoulder"],
        )

    # ------------------------------------------------------------------ joint space
    @cached_property
    def joint_energy(self) -> ca.Function:
        """``(theta, thetad, gravity) -> (kinetic [J], potential [J])`` in joint space.

        ``kinetic = sum_i 1/2 m_i |v_ci|^2 + 1/2 w_i^T I_i w_i`` (COM velocity ``v_ci`` and
        body angular velocity ``w_i`` of each link from its frame by forward kinematics:
        ``skew(w_i) = R_i^T R_i'``), ``potential = -sum_i m_i gravity . c_i`` with the COM
        ``c_i`` [m]; ``gravity`` (3) [m/s^2].
        """
        return joint_energy(self)

    # ------------------------------------------------------------------ operational space
    def _operational(self, X, Phi, Xd, Phid, g):
        """``(theta, thetad, J)`` as SX expressions of the operational state."""
        th = self._ik_expr(X, Phi)
        J = self.jacobian(th)
        thd = ca.solve(J, ca.vertcat(Xd, Phid))
        return th, thd, J

    @cached_property
    def energy_function(self) -> ca.Function:
        """``(X, Phi, Xd, Phid, gravity) -> (kinetic [J], potential [J])`` in ``x``."""
        return energy_function(self)

    def operational_energy(self, X, Phi, Xd, Phid, gravity):
        """Kinetic and potential energy [J] of the arm at the operational state.

        Parameters
        ----------
        X, Phi, Xd, Phid : (3,) each, SX or numbers -- pose [m, rad] and its rates
            [m/s, rad/s]. gravity : (3,) [m/s^2].

        Returns
        -------
        (kinetic, potential) : SX (or DM for numeric arguments), scalars [J].
        """
        return self.energy_function(X, Phi, Xd, Phid, _vec3(gravity))

    @cached_property
    def lagrange_function(self) -> ca.Function:
        """``(X, Phi, Xd, Phid, gravity) -> (M, V, G, JinvT)``: operational-space terms.

        ``M`` (6x6) [kg, kg m, kg m^2], ``V`` (6) and ``G`` (6) the Euler-Lagrange terms of
        ``L(x, x') = T - P`` in ``x = (X, Phi)`` (forces [N] / generalised torques [N m]
        conjugate to ``X`` / ``Phi``) and ``JinvT = J(IK(x))^-T`` (6x6), so that ``JinvT
        tau`` is the generalised force of the joint torques ``tau`` [N m].
        """
        return lagrange_function(self)

    def operational_terms(self, X, Phi, Xd, Phid, gravity):
        """``(M[6x6], V[6], G[6], JinvT[6x6])`` at the effector pose and rates.

        The operational-space form (``M x'' + V + G = J^-T tau - ...`` in ``x = (X,
        Phi)``); arguments are SX expressions (or numbers), ``gravity`` a 3-vector
        [m/s^2]. ``tau`` are joint torques [N m].
        """
        return self.lagrange_function(X, Phi, Xd, Phid, _vec3(gravity))

    # ------------------------------------------------------------------ Arm interface
    n = 6
    redundancy = 0
    #: The path check's least singularity measure (:meth:`check_path`).
    path_min = PATH_MIN

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(f"theta{i + 1}" for i in range(6))

    @property
    def coordinate_units(self) -> tuple[str, ...]:
        return ("rad",) * 6

    @property
    def torque_limits(self) -> None:
        """No actuator limits are modelled."""
        return None

    @property
    def joint_limits(self) -> None:
        """No joint position limits are modelled."""
        return None

    def effector_pose(self, theta):
        """``(p_6 (3), R_6 (3x3))``: the effector frame (link 6) at ``theta``."""
        return self.link_frames(theta)[-1]

    @cached_property
    def geometric_jacobian(self) -> ca.Function:
        """``theta -> J_g (6x6)``: ``[v; w] = J_g theta'``, world velocity of the effector
        frame origin and angular velocity."""
        th = self._sym["theta"]
        frames = self.link_frames(th)
        Jv = ca.jacobian(frames[-1][0], th)
        axes = [frames[0][1][:, 2], frames[1][1][:, 1], frames[2][1][:, 1]]
        axes += [frames[3][1][:, 2], frames[4][1][:, 1], frames[5][1][:, 2]]
        J = ca.vertcat(Jv, ca.horzcat(*axes))
        return ca.Function(f"{self.name}_geometric_jacobian", [th], [J], ["theta"], ["J"])

    def effector_twist(self, theta, thetad):
        J = self.geometric_jacobian(theta)
        t = J @ thetad
        return t[TWIST["v"]], t[TWIST["w"]]

    def coordinate_rates(self, theta, v, w, s=None):
        return ca.solve(self.geometric_jacobian(theta), ca.vertcat(v, w))

    @cached_property
    def joint_lagrange(self) -> ca.Function:
        """``(theta, thetad, gravity) -> (M, V, G)``: joint-space Euler-Lagrange terms."""
        s = self._sym
        th, thd, g = s["theta"], s["thetad"], s["gravity"]
        T, P = self.joint_energy(th, thd, g)
        p = ca.gradient(T, thd)
        M = ca.jacobian(p, thd)
        V = ca.jtimes(p, th, thd) - ca.gradient(T, th)
        G = ca.gradient(P, th)
        return ca.Function(
            f"{self.name}_joint_lagrange",
            [th, thd, g],
            [M, V, G],
            ["theta", "thetad", "gravity"],
            ["M", "V", "G"],
        )

    def terms(self, theta, thetad, gravity):
        """``(M_theta (6x6), V (6), G (6))`` in joint space (:attr:`joint_lagrange`)."""
        return self.joint_lagrange(theta, thetad, _vec3(gravity))

    def input_map(self, theta):
        return None  # joint torques act on the joint coordinates directly

    def inverse_dynamics(self, theta, thetad, thetadd, gravity):
        M, V, G = self.terms(theta, thetad, gravity)
        return M @ thetadd + V + G

    def energy(self, theta, thetad, gravity):
        """``(kinetic, potential)`` [J] at the joint state (:attr:`joint_energy`)."""
        return self.joint_energy(theta, thetad, _vec3(gravity))

    def inverse_kinematics(self, p, R, guess=None) -> np.ndarray:
        """Joint angles of the effector frame ``(p, R)`` by the closed form (this arm's
        branch); ``ArmLimitError`` naming the problem if out of reach or singular."""
        Phi = rpy_from_matrix(np.asarray(R, float), f"arm {self.name!r}")
        try:
            return self.check_pose(np.asarray(p, float).reshape(3), Phi)
        except ValueError as err:
            raise ArmLimitError(str(err)) from None

    def singularity_measures(self, theta):
        """``(|sin theta3|, |sin theta5|, shoulder)`` with ``shoulder`` the wrist centre's
        distance from the axis of joint 1 over the reach: 0 at the elbow, wrist and
        shoulder singularities."""
        frames = self.link_frames(theta)
        w = frames[3][0]
        RB = rot_rpy(ca.DM(self.base_rpy))
        wl = RB.T @ (w - ca.DM(self.base_position))
        out = ca.vertcat(
            ca.fabs(ca.sin(theta[2])),
            ca.fabs(ca.sin(theta[4])),
            ca.sqrt(wl[0] ** 2 + wl[1] ** 2) / self.reach,
        )
        return out, ("|sin theta3| (elbow)", "|sin theta5| (wrist)", "shoulder/reach")

    def check(self, theta, t: float | None = None) -> None:
        """``ArmLimitError`` if ``theta`` is singular (measures below ``SINGULAR_TOL``)."""
        m, names = self.singularity_measures(ca.DM(np.asarray(theta, float)))
        m = np.ravel(np.array(ca.evalf(m)))
        when = "" if t is None else f" at t = {t:.4g} s"
        for v, name in zip(m, names, strict=True):
            if v < SINGULAR_TOL:
                raise ArmLimitError(f"arm {self.name!r} is singular{when}: {name} = {v:.3g}")

    def check_path(self, theta, measures, t, before=None) -> None:
        """``ArmLimitError`` at the first state whose singularity measure is below
        :data:`PATH_MIN`, or that left the arm's IK branch (``sin theta3``, ``sin theta5``
        of the other sign: the step jumped across the elbow or wrist singularity), naming
        the measure (elbow, wrist, shoulder) and the time."""
        m = np.array(measures, dtype=float)
        th = np.asarray(theta, float)
        _, names = self.singularity_measures(ca.SX.sym("th", 6))
        s3, s5 = np.sin(th[:, 2]), np.sin(th[:, 4])
        off = (s3 < 0) if self.elbow_up else (s3 > 0)
        m[off, 0] = 0.0  # crossed the elbow singularity
        off5 = (s5 > 0) if self.wrist_flip else (s5 < 0)
        m[off5, 1] = 0.0  # crossed the wrist singularity
        bad = np.argwhere(m < PATH_MIN)
        if bad.size:
            k, i = bad[np.argmin(bad[:, 0])]
            what = (
                f"{names[i]} = {m[k, i]:.3g} < {PATH_MIN:g}"
                if m[k, i] > 0
                else f"crossed it ({names[i]} changed sign within one step)"
            )
            raise ArmLimitError(
                f"arm {self.name!r} reached a singularity at t = {np.atleast_1d(t)[k]:.4g} s: "
                f"{what}",
                int(k),
            )


def _vec3(g):
    """A gravity vector as DM (numbers) or as is (casadi expressions)."""
    if isinstance(g, (ca.SX, ca.MX, ca.DM)):
        return g
    return ca.DM(np.asarray(g, dtype=float).reshape(3))


def _combine(a: RigidBody, b: RigidBody) -> RigidBody:
    """Two rigid bodies in the same frame as one (parallel-axis theorem)."""
    m = a.mass + b.mass
    ca_, cb = np.asarray(a.com), np.asarray(b.com)
    c = (a.mass * ca_ + b.mass * cb) / m
    eye = np.eye(3)

    def shift(body, cc):
        d = cc - c
        return np.asarray(body.inertia) + body.mass * (d @ d * eye - np.outer(d, d))

    return RigidBody(m, shift(a, ca_) + shift(b, cb), tuple(c))
