"""Arm dynamics in operational space (paper eq. 35), behind a small interface.

An arm is seen by the two-arm system through its effector pose ``(X, Phi)`` (position of
the effector frame origin and its roll-pitch-yaw angles, 6 coordinates)::

    M(X, Phi) [X'', Phi''] + V(X, Phi, X', Phi') + G(X, Phi) = J^-T(X, Phi) tau - Q lambda

:class:`OperationalArm` is that interface. :class:`RigidEffector`, the default, is a free
rigid body (the effector link) driven directly by a 6-D generalised force ``tau``
(``J = I``): ``tau[:3]`` is the force on the frame origin [N] and ``tau[3:]`` the
generalised torque conjugate to the RPY rates [N m] (``= W(Phi)^T`` times the world torque
about the frame origin). Real 6-DOF arms plug in by providing the four terms below.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import casadi as ca

from casroll.rigid import RigidBody

__all__ = ["OperationalArm", "RigidEffector"]


class OperationalArm(Protocol):
    """What the two-arm system needs of an arm (all SX, shapes in brackets)."""

    def terms(self, X, Phi, Xd, Phid, gravity) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """``(M[6x6], V[6], G[6], JinvT[6x6])`` at the effector pose and rates."""
        ...

    def energy(self, X, Phi, Xd, Phid, gravity) -> tuple[ca.SX, ca.SX]:
        """``(kinetic, potential)`` [J] of the arm at the effector pose and rates."""
        ...


@dataclass(frozen=True)
class RigidEffector:
    """The default arm: the effector is a rigid body pushed by a 6-D generalised force.

    Parameters
    ----------
    body : RigidBody
        Mass properties of the effector (mass [kg], inertia about the COM [kg m^2], COM in
        the effector frame [m]).
    """

    body: RigidBody

    def terms(self, X, Phi, Xd, Phid, gravity):
        M, V, G = self.body.lagrange_terms(X, Phi, Xd, Phid, gravity)
        return M, V, G, ca.SX.eye(6)

    def energy(self, X, Phi, Xd, Phid, gravity):
        return self.body.kinetic(X, Phi, Xd, Phid), self.body.potential(X, Phi, gravity)
