"""Arms in their own coordinates, behind one interface (:class:`Arm`).

An arm owns ``n`` coordinates ``theta`` (its joint angles, or for the free effector its
pose) and the two-arm system sees it through what it supplies (all SX, world frame)::

    effector_pose(theta)              -> (p (3), R (3x3))  the effector frame (the body
                                         whose surface touches the object)
    effector_twist(theta, theta')     -> (v (3), w (3))    velocity of the frame origin and
                                         angular velocity, J(theta) theta'
    coordinate_rates(theta, v, w, s)  -> theta' (n)        a right inverse of the twist map
                                         (plus ``s``, the self-motion rates of a redundant
                                         arm, ``n - 6`` of them)
    terms(theta, theta', g)           -> (M (n x n), V (n), G (n))
                                         M theta'' + V + G = E tau - J^T (forces on it)
    input_map(theta)                  -> E (n x n), or None for the identity
    inverse_dynamics(theta, theta', theta'', g) -> M theta'' + V + G (n)
    energy(theta, theta', g)          -> (kinetic, potential) [J]

and, for numbers, ``inverse_kinematics(p, R)``, ``check(theta)`` (limits and
singularities, raising a ``ValueError`` that names the joint) and ``singularity_measures``.

:class:`RigidEffector`, the paper's default, is a free rigid body (the effector link) whose
coordinates are its pose ``(X, Phi)`` (origin [m], roll-pitch-yaw [rad]) and whose inputs
are the 6 generalised forces conjugate to them (``E = I``): ``tau[:3]`` the force on the
frame origin [N], ``tau[3:]`` the generalised torque conjugate to the RPY rates [N m]
(``= W(Phi)^T`` times the world torque about the frame origin). Joint-space arms
(:class:`casroll.arms.joint.JointArm`, :class:`casroll.arms.urdf.URDFArm`) have joint angles
as coordinates and joint torques as inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from casroll.model.layout import ARM_POSE
from casroll.model.rigid import PITCH_LIMIT, RigidBody, W_inv, W_rpy, rot_rpy, rpy_from_matrix

__all__ = ["PATH_PITCH_MIN", "Arm", "ArmLimitError", "RigidEffector"]

#: The free effector's position and angles in its coordinates (``casroll.model.layout.ARM_POSE``).
_X, _PHI = ARM_POSE["X"], ARM_POSE["Phi"]
_PITCH = ARM_POSE.index("pitch")

#: A free effector whose ``|cos pitch|`` falls below this along a simulation stops it.
PATH_PITCH_MIN = 1e-3


class ArmLimitError(ValueError):
    """A configuration violates a joint limit or is (near) singular; the message names it.

    ``index``: for a path check, the index of the first offending state (else None).
    """

    def __init__(self, message: str, index: int | None = None) -> None:
        super().__init__(message)
        self.index = index


@runtime_checkable
class Arm(Protocol):
    """What the two-arm system needs of an arm (module docstring for the shapes)."""

    name: str

    @property
    def n(self) -> int: ...

    @property
    def redundancy(self) -> int: ...

    @property
    def coordinate_names(self) -> tuple[str, ...]: ...

    @property
    def coordinate_units(self) -> tuple[str, ...]: ...

    def effector_pose(self, theta) -> tuple[ca.SX, ca.SX]: ...

    def effector_twist(self, theta, thetad) -> tuple[ca.SX, ca.SX]: ...

    def coordinate_rates(self, theta, v, w, s=None) -> ca.SX: ...

    def terms(self, theta, thetad, gravity) -> tuple[ca.SX, ca.SX, ca.SX]: ...

    def input_map(self, theta) -> ca.SX | None: ...

    def inverse_dynamics(self, theta, thetad, thetadd, gravity) -> ca.SX: ...

    def energy(self, theta, thetad, gravity) -> tuple[ca.SX, ca.SX]: ...

    def inverse_kinematics(self, p, R, guess=None) -> np.ndarray: ...

    def singularity_measures(self, theta) -> tuple[ca.SX, tuple[str, ...]]: ...

    def check(self, theta, t: float | None = None) -> None: ...

    def check_path(self, theta, measures, t, before=None) -> None: ...


@dataclass(frozen=True)
class RigidEffector:
    """The default arm: the effector is a rigid body pushed by a 6-D generalised force.

    Coordinates ``theta = (X, Phi)``; the effector frame is the body frame. Singular at
    pitch +-pi/2 (roll-pitch-yaw gimbal lock), where ``coordinate_rates`` blows up.

    Parameters
    ----------
    body : RigidBody
        Mass properties of the effector (mass [kg], inertia about the COM [kg m^2], COM in
        the effector frame [m]).
    name : str
        Used in messages.
    """

    body: RigidBody
    name: str = "effector"

    n = 6
    redundancy = 0
    #: The path check's least singularity measure (:meth:`check_path`).
    path_min = PATH_PITCH_MIN

    def coordinate_names_for(self, k: int) -> tuple[str, ...]:
        """Names of the coordinates when the arm is arm ``k`` (1 or 2: bodies 1 and 3)."""
        b = 1 if k == 1 else 3
        return tuple(f"{c}{b}" for c in ("x", "y", "z", "roll", "pitch", "yaw"))

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return ("x", "y", "z", "roll", "pitch", "yaw")

    @property
    def coordinate_units(self) -> tuple[str, ...]:
        return ("m",) * 3 + ("rad",) * 3

    # ------------------------------------------------------------------ kinematics
    def effector_pose(self, theta):
        return theta[_X], rot_rpy(theta[_PHI])

    def effector_twist(self, theta, thetad):
        return thetad[_X], W_rpy(theta[_PHI]) @ thetad[_PHI]

    def coordinate_rates(self, theta, v, w, s=None):
        return ca.vertcat(v, W_inv(theta[_PHI]) @ w)

    # ------------------------------------------------------------------ dynamics
    def terms(self, theta, thetad, gravity):
        return self.body.lagrange_terms(theta[_X], theta[_PHI], thetad[_X], thetad[_PHI], gravity)

    def input_map(self, theta):
        return None

    def inverse_dynamics(self, theta, thetad, thetadd, gravity):
        P, Pd = theta[_PHI], thetad[_PHI]
        return self.body.newton_euler(P, Pd, thetadd[_X], thetadd[_PHI], gravity)

    def energy(self, theta, thetad, gravity):
        X, P = theta[_X], theta[_PHI]
        return (
            self.body.kinetic(X, P, thetad[_X], thetad[_PHI]),
            self.body.potential(X, P, gravity),
        )

    # ------------------------------------------------------------------ numbers
    def inverse_kinematics(self, p, R, guess=None) -> np.ndarray:
        """``(X, Phi)`` of the pose (closed form); ``ValueError`` at pitch +-pi/2."""
        Phi = rpy_from_matrix(R, self.name)
        return np.concatenate([np.asarray(p, float).reshape(3), Phi])

    def singularity_measures(self, theta):
        """``(|cos pitch|,)``: 0 at the roll-pitch-yaw singularity."""
        return ca.vertcat(ca.fabs(ca.cos(theta[_PITCH]))), ("|cos pitch|",)

    def check(self, theta, t: float | None = None) -> None:
        th = np.asarray(theta, float)
        if abs(np.cos(th[_PITCH])) < PITCH_LIMIT:
            when = "" if t is None else f" at t = {t:.4g} s"
            raise ArmLimitError(
                f"{self.name}: pitch is +-pi/2, the roll-pitch-yaw singularity{when}"
            )

    def check_path(self, theta, measures, t, before=None) -> None:
        """``ArmLimitError`` at the first of the states ``theta`` (K, 6) (at times ``t``)
        whose ``|cos pitch|`` (``measures`` (K, 1)) is below ``PATH_PITCH_MIN`` (``before``,
        the state preceding them, is not needed: the pitch cannot jump past +-pi/2 without
        a small ``|cos|`` on the way at a step that resolves the motion)."""
        bad = np.nonzero(np.asarray(measures)[:, 0] < PATH_PITCH_MIN)[0]
        if bad.size:
            raise ArmLimitError(
                f"{self.name} reached pitch +-pi/2 (roll-pitch-yaw singularity) at "
                f"t = {np.atleast_1d(t)[bad[0]]:.4g} s",
                int(bad[0]),
            )

    @property
    def torque_limits(self) -> None:
        """No actuator limits (a free effector)."""
        return None
