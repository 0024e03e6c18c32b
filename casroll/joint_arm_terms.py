"""A :class:`~casroll.joint_arm.JointArm`'s operational-space terms and its URDF.

:func:`energy_function` and :func:`lagrange_function` are the arm's energy and
Euler-Lagrange terms in the effector pose ``x = (X, Phi)`` (through its closed-form IK and
Jacobian); :func:`joint_arm_urdf` writes the arm as a URDF (the independent check of the
URDF path: adam's terms of it equal the arm's own).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from casroll.rigid import PITCH_LIMIT, rot_rpy

__all__ = [
    "check_pose",
    "energy_function",
    "finite",
    "joint_arm_urdf",
    "joint_energy",
    "lagrange_function",
]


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
