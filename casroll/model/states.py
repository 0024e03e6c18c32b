"""States of a :class:`~casroll.model.system.TwoArmSystem`: building consistent ones, measuring
and checking their consistency.

:func:`consistent_state` (contacts touching, normals opposed, each arm's coordinates by its
IK), :func:`residual_function` (gap, normal, psi, slip and spin residuals as a Function of
``x``) and :func:`check_state` (a ``ValueError`` naming the cause). The system's methods of
the same names call these.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from casroll.base.files import InputError
from casroll.model.contact import c2_R_c1
from casroll.model.effector import ArmLimitError
from casroll.model.rigid import PITCH_LIMIT, W_rpy, rot_rpy

__all__ = ["StartUnreachableError", "check_state", "consistent_state", "residual_function"]


class StartUnreachableError(ArmLimitError, InputError):
    """An arm's IK cannot reach the effector pose of a state being built: the scene (its
    bases, arms or task) is bad input (the CLI exits 2); the message names the arm, the
    residual, the nearest joint limit and the fix."""


def residual_function(system) -> ca.Function:
    """The consistency residuals as a Function of ``x``
    (:attr:`~casroll.model.system.TwoArmSystem.residuals`)."""
    s = system.sym
    q, U, nu = s.q, s.U, s.nu
    qd = system.kinematics.S1 @ nu
    X2d, P2d = system.object_pose(qd)
    gap, nrm, psi, slip, spin = [], [], [], [], []
    for k in range(2):
        geo = system.contact_frames(q, U, k)
        Co, Ce = geo.C_obj, geo.C_eff
        gap.append(geo.p_eff - geo.p_obj)
        nrm.append(Ce[:, 2] + Co[:, 2])
        ps = geo.U[4]
        psi.append(
            ca.vertcat(
                ca.cos(ps) - ca.dot(Ce[:, 0], Co[:, 0]), ca.sin(ps) + ca.dot(Ce[:, 0], Co[:, 1])
            )
        )
        va0, wa = system.arms[k].effector_twist(
            system.arm_coordinates(q, k + 1), system.arm_coordinates(qd, k + 1)
        )
        w2 = W_rpy(system.object_pose(q)[1]) @ P2d
        va = va0 + ca.cross(wa, geo.p_eff - geo.p_arm)
        v2 = X2d + ca.cross(w2, geo.p_obj - geo.X2)
        slip.append(va - v2)
        spin.append(ca.dot(wa - w2, Co[:, 2]))
    return system._fn(
        "residuals",
        [s.x],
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


def _point_frame(srf, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    """``(p (3,), frame (3, 3))`` of a surface at a chart point, checked regular first."""
    srf.check_regular(u, v)
    return np.array(srf.point(u, v), float).ravel(), np.array(srf.frame(u, v), float)


def consistent_state(system, X2, Phi2, Uc1, Uc2, nu=None, guess=None) -> np.ndarray:
    """A state with both contacts touching
    (:meth:`~casroll.model.system.TwoArmSystem.consistent_state`)."""
    L = system.layout
    X2 = np.asarray(X2, float).reshape(3)
    Phi2 = np.asarray(Phi2, float).reshape(3)
    U = np.zeros(L.nU)
    U[L.U["contact1"]] = np.asarray(Uc1, float).reshape(5)
    U[L.U["contact2"]] = np.asarray(Uc2, float).reshape(5)
    if abs(np.cos(Phi2[1])) < PITCH_LIMIT:
        raise ValueError("object: pitch +-pi/2 is the roll-pitch-yaw singularity")
    R2 = np.array(rot_rpy(Phi2))
    thetas = []
    for k, eff in enumerate((system.effector1, system.effector2)):
        Uc = U[L.U[f"contact{k + 1}"]]
        so, se = _point_frame(system.obj, Uc[2], Uc[3]), _point_frame(eff, Uc[0], Uc[1])
        pc = X2 + R2 @ so[0]
        Ceff = R2 @ so[1] @ np.array(c2_R_c1(Uc[4]))
        Ra = Ceff @ se[1].T
        pa = pc - Ra @ se[0]
        g = None if guess is None else guess[k]
        try:
            thetas.append(system.arms[k].inverse_kinematics(pa, Ra, g))
        except ArmLimitError as err:  # the scene cannot start: bad input, not a failed run
            raise StartUnreachableError(f"arm {k + 1}: {err}") from None
    q = np.zeros(L.nq)
    q[L.q["arm1"]], q[L.q["X2"]], q[L.q["Phi2"]], q[L.q["arm2"]] = (
        thetas[0],
        X2,
        Phi2,
        thetas[1],
    )
    nu = np.zeros(L.nnu) if nu is None else L.nu.check(nu, "nu")
    return np.concatenate([q, U, nu])


def check_state(system, x, tol: float = 1e-8) -> None:
    """``ValueError`` naming why ``x`` is not consistent
    (:meth:`~casroll.model.system.TwoArmSystem.check_state`)."""
    L = system.layout
    x = np.asarray(x, dtype=float)
    if x.shape != (L.nx,):
        raise ValueError(
            f"state must have shape ({L.nx},) = [q({L.nq}), U({L.nU}), nu({L.nnu})], got {x.shape}"
        )
    if not np.all(np.isfinite(x)):
        raise ValueError("state has non-finite entries")
    X = L.x
    q = x[X["q"]]
    if abs(np.cos(system.object_pose(q)[1][1])) < PITCH_LIMIT:
        raise ValueError("object: pitch is +-pi/2, the roll-pitch-yaw singularity")
    for k in range(2):
        try:
            system.arms[k].check(system.arm_coordinates(q, k + 1))
        except ArmLimitError as err:
            raise ValueError(f"arm {k + 1}: {err}") from None
    for srf, b in (
        (system.effector1, "U1"),
        (system.obj, "U2"),
        (system.effector2, "U3"),
        (system.obj, "U4"),
    ):
        uv = x[X[b]]
        try:
            srf.check_regular(uv[0], uv[1])
        except ValueError as err:
            raise ValueError(f"contact coordinates {b}: {err}") from None
    res = system.consistency(x)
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
