"""The Franka Panda (7 joints) as a URDF arm: redundant by one degree of freedom.

The stock ``panda.urdf`` (shipped in ``casroll/data/urdf``) has prismatic finger joints,
which adam-robotics 0.5.0 mishandles (CRBA size error). :class:`~casroll.urdf_arm.URDFArm`
keeps only the chain ``panda_link0 -> panda_link8`` (the flange): the hand and fingers are
off the chain and dropped, and the paper's plate is mounted on the flange instead (so the
hand's 0.73 kg and the fingers' 2 x 0.015 kg are not modelled: the plate replaces them).

Redundancy: 7 joints for the 6-DOF effector frame. The self-motion rate ``s`` is one more
independent velocity (``nu`` gets a block ``self1``), ``theta' = J^+ [v; w] + n s`` with
``n`` the unit vector spanning ``null(J)`` (signed 6x6 minors of ``J``: the generalised
cross product). The posture output that keeps the decoupling matrix square (11 x 13, rank
11) is one joint angle, held at its start: the joint with the largest self-motion
component ``|n_k|`` at the arm's home configuration (:meth:`URDFArm.posture_weights`; for
this scene ``panda_joint3``, the upper-arm rotation that swings the elbow about the
shoulder-wrist line). Why this output: ``y_p = theta_k`` is a function of ``q`` only, its
rate ``theta_k' = (J^+ [v; w])_k + n_k s`` depends on the self-motion through ``n_k``, so
the 11th row of ``Lg Lf h`` is independent of the other 10 while ``n_k`` stays away from
0; it pins the elbow's swivel, the Panda's natural redundancy parameter, and it is cheap
(no symbolic inverse kinematics).
"""

from __future__ import annotations

import math

from casroll.rigid import RigidBody
from casroll.urdf_arm import URDFArm, data_file

__all__ = ["PANDA_BASE_Y", "PANDA_BASE_Z", "PANDA_HOME", "panda"]

#: The Panda's base: distance from the ball's vertical line [m] and height [m].
PANDA_BASE_Y = 0.5
PANDA_BASE_Z = 0.5
#: A start of the numerical IK near the scene's configurations.
PANDA_HOME = (-0.18, 1.41, -0.51, -2.03, -1.79, 1.49, 0.4)


def panda(side: int, plate: RigidBody, name: str | None = None, **kw) -> URDFArm:
    """A Panda on side ``side`` (+1: ``y = +PANDA_BASE_Y``, arm 1) carrying ``plate`` on
    its flange (the effector frame 1 cm out along the flange axis)."""
    yaw = 0.0 if side > 0 else math.pi
    return URDFArm(
        data_file("panda.urdf"),
        tip="panda_link8",
        root="panda_link0",
        base_position=(0.0, side * PANDA_BASE_Y, PANDA_BASE_Z),
        base_rpy=(0.0, 0.0, yaw),
        payload=plate,
        effector_xyz=(0.0, 0.0, 0.01),
        effector_rpy=(0.0, 0.0, math.pi / 2),
        home=kw.pop("home", PANDA_HOME),
        name=name or ("panda_1" if side > 0 else "panda_2"),
        **kw,
    )
