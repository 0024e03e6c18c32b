"""The Franka Panda (7 joints) as a URDF arm: redundant by one degree of freedom.

The stock ``panda.urdf`` (shipped in ``casroll/data/urdf``) has prismatic finger joints,
which adam-robotics 0.5.0 mishandles (CRBA size error). :class:`~casroll.arms.urdf.URDFArm`
keeps only the chain ``panda_link0 -> panda_link8`` (the flange): the hand and fingers are
off the chain and dropped, and the paper's plate is mounted on the flange instead (so the
hand's 0.73 kg and the fingers' 2 x 0.015 kg are not modelled: the plate replaces them).

Redundancy: 7 joints for the 6-DOF effector frame. The self-motion rate ``s`` is one more
independent velocity (``nu`` gets a block ``self1``), ``theta' = J^+ [v; w] + n s`` with
``n`` the unit vector spanning ``null(J)`` (signed 6x6 minors of ``J``: the generalised
cross product). The posture output that keeps the decoupling matrix square (11 x 13, rank
11) is one joint angle held at its start: ``panda_joint7`` (:data:`PANDA_POSTURE`; its
self-motion component ``|n_7|`` is about 0.39 here, so the 11th row of ``Lg Lf h`` stays
independent of the other 10). ``y_p = theta_k`` is a function of ``q`` only and cheap (no
symbolic inverse kinematics).

Why this start and this output (measured, ``--set model.arms=panda``): the IK branch of
the former home (``panda_joint5`` at -2.61 rad, 0.29 rad from its limit) with
``panda_joint1`` held crossed ``panda_joint5``'s lower limit at t = 0.108 s of centering:
rolling a contact 4 cm across the plate turns the plate about 0.4 rad, and with joint 1
held the wrist takes it. Over the three IK branches of the start and the seven one-joint
postures, tracking the free-effector runs' effector paths, the branch of
:data:`PANDA_HOME` (``panda_joint5`` at +2.39) with ``panda_joint7`` held is the one that
keeps both tasks inside the limits (worst margins along the runs: 0.40 rad centering,
0.20 rad grasp adaptation; holding ``panda_joint1`` gives 0.48 / -0.31).

Torques: grasp adaptation peaks at 0.42 of the limits. Centering with the paper's 2 kg ball
exceeds ``panda_joint6``'s 12 N m (peak 21.7 N m at t = 0.34 s, 15.8 N m at rest): the
squeeze peaks at 169 N (the contacts' overshoot) and ends at 118 N (the contacts end above
the ball's equator), and the 0.088 m offset between joint 6's axis and the flange axis
turns the normal force alone into 0.088 fn about joint 6 (14.9 N m at the peak, 10.4 N m
at rest) in every posture; only the tangential force's moment can offset part of it, and
none of the starts and postures tried does (holding joints 1, 2 or 3: 1.9x the limit as
well). With a 1 kg ball (``--set model.object_mass=1``; peak squeeze 85 N) the run stays
inside every limit (peak 0.93 of it, joint 6).
"""

from __future__ import annotations

import math

from casroll.arms.spec import ArmSpec, resolve_urdf
from casroll.arms.urdf import URDFArm
from casroll.model.rigid import RigidBody

__all__ = ["PANDA_BASE_Y", "PANDA_BASE_Z", "PANDA_HOME", "PANDA_POSTURE", "panda", "panda_spec"]

#: The Panda's base: distance from the ball's vertical line [m] and height [m].
PANDA_BASE_Y = 0.5
#: The Panda's base: height [m].
PANDA_BASE_Z = 0.5
#: A start of the numerical IK near the scene's configurations.
PANDA_HOME = (0.254, -1.157, -2.42, -2.504, 2.394, 1.814, -0.716)
#: The posture output's weights: ``panda_joint7`` (the flange rotation) held at its start.
PANDA_POSTURE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def panda_spec(side: int, name: str | None = None) -> ArmSpec:
    """The Panda of :func:`panda` as a spec (the payload: the system's effector body)."""
    yaw = 0.0 if side > 0 else math.pi
    return ArmSpec(
        "casroll:panda.urdf",
        tip="panda_link8",
        root="panda_link0",
        base_position=(0.0, side * PANDA_BASE_Y, PANDA_BASE_Z),
        base_rpy=(0.0, 0.0, yaw),
        effector_xyz=(0.0, 0.0, 0.01),
        effector_rpy=(0.0, 0.0, math.pi / 2),
        home=PANDA_HOME,
        posture=PANDA_POSTURE,
        name=name or ("panda_1" if side > 0 else "panda_2"),
    )


def panda(side: int, plate: RigidBody, name: str | None = None, **kw) -> URDFArm:
    """A Panda on side ``side`` (+1: ``y = +PANDA_BASE_Y``, arm 1) carrying ``plate`` on
    its flange (the effector frame 1 cm out along the flange axis)."""
    s = panda_spec(side, name)
    return URDFArm(
        resolve_urdf(s.urdf),
        tip=s.tip,
        root=s.root,
        base_position=s.base_position,
        base_rpy=s.base_rpy,
        payload=plate,
        effector_xyz=s.effector_xyz,
        effector_rpy=s.effector_rpy,
        home=kw.pop("home", s.home),
        posture=kw.pop("posture", s.posture),
        name=s.name,
        **kw,
    )
