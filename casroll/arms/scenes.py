"""Ready-made scenes with real arms: the paper's ball and plates held by URDF arms.

* :func:`ur5_pair`: two UR5s (URDF shipped in ``casroll/data/urdf``) facing each other
  across the ball, each carrying the paper's 1 kg plate on its flange;
* :func:`puma_pair`: two PUMA-like :class:`~casroll.arms.joint.JointArm`;
* :func:`panda_ur5`: a 7-DOF Panda on side 1 (redundant) and a UR5 on side 2.

Bases are placed so that both paper tasks (:mod:`casroll.scenario.tasks`) are reachable away from
singularities and joint limits (the smallest manipulability along the runs is reported by
``SimResult.meta['min_arm_measures']``).
"""

from __future__ import annotations

import math

from casroll.arms.joint import JointArm
from casroll.arms.spec import SCENES, ArmSpec, resolve_urdf
from casroll.arms.urdf import URDFArm
from casroll.base.errors import ConfigError
from casroll.model.rigid import RigidBody
from casroll.model.system import TwoArmSystem, paper_system

__all__ = [
    "ARMS",
    "PLATE",
    "arms_system",
    "named_specs",
    "panda_ur5",
    "puma_pair",
    "ur5_pair",
]

#: The plate's thickness [m]: the effector frame sits this far out along the flange's z.
PLATE_THICKNESS = 0.01
#: The paper's effector plate (1 kg, 0.2 x 0.2 x 0.01 m, face = its frame's z = 0 plane).
PLATE = RigidBody.box(1.0, 0.2, 0.2, PLATE_THICKNESS, com=(0.0, 0.0, -PLATE_THICKNESS / 2))

#: UR5 bases: height [m] (level with the ball) and distance from its vertical line [m].
UR5_BASE_Z = 0.5
#: UR5 bases: distance from the ball's vertical line [m].
UR5_BASE_Y = 0.8
#: A start of the numerical IK near the scene's configurations (elbow up, wrist down).
UR5_HOME = (0.3, -2.8, -1.4, -1.5, -1.3, -0.2)


def ur5_spec(side: int, name: str | None = None) -> ArmSpec:
    """One UR5 of the pair as a spec: ``side`` +1 sits at ``y = +UR5_BASE_Y`` (arm 1), -1
    at ``-y``, facing the ball; the payload is the system's effector body (the plate)."""
    yaw = -math.pi / 2 if side > 0 else math.pi / 2
    return ArmSpec(
        "casroll:ur5_robot.urdf",
        tip="tool0",
        root="base_link",
        base_position=(0.0, side * UR5_BASE_Y, UR5_BASE_Z),
        base_rpy=(0.0, 0.0, yaw + math.pi),
        effector_xyz=(0.0, 0.0, PLATE_THICKNESS),
        home=UR5_HOME,
        name=name or ("ur5_1" if side > 0 else "ur5_2"),
    )


def ur5(side: int, plate: RigidBody = PLATE, name: str | None = None, **kw) -> URDFArm:
    """One UR5 of the pair (:func:`ur5_spec`) carrying ``plate``; keywords go to
    :class:`~casroll.arms.urdf.URDFArm` (``home``, ``joint_limits``, ...)."""
    s = ur5_spec(side, name)
    return URDFArm(
        resolve_urdf(s.urdf),
        tip=s.tip,
        root=s.root,
        base_position=s.base_position,
        base_rpy=s.base_rpy,
        payload=plate,
        effector_xyz=s.effector_xyz,
        home=kw.pop("home", s.home),
        name=s.name,
        **kw,
    )


def _payloads(kw: dict) -> tuple[RigidBody, RigidBody]:
    """The effectors' bodies (the plates) the arms carry: ``effector1_body`` /
    ``effector2_body`` of ``kw`` (kept there for :func:`paper_system`), or the paper's
    plate of ``effector_mass`` (default 1 kg)."""
    m = kw.get("effector_mass") or 1.0
    return tuple(kw.get(f"effector{k}_body") or plate(m) for k in (1, 2))


def ur5_pair(name: str = "ur5", **kw) -> TwoArmSystem:
    """The paper's ball (2 kg, r = 0.1 m) and plates held by two UR5s facing each other.

    Keywords go to :func:`casroll.model.system.paper_system` (``object_mass``, ``gravity``,
    surfaces, the effector bodies that the arms carry, ...).
    """
    p1, p2 = _payloads(kw)
    return paper_system(name=name, arm1=ur5(+1, p1), arm2=ur5(-1, p2), **kw)


def plate(mass: float = 1.0) -> RigidBody:
    """The paper's effector plate of ``mass`` [kg] (0.2 x 0.2 x 0.01 m, face at z = 0)."""
    return RigidBody.box(mass, 0.2, 0.2, PLATE_THICKNESS, com=(0.0, 0.0, -PLATE_THICKNESS / 2))


def puma_pair(name: str = "puma", **kw) -> TwoArmSystem:
    """Two PUMA-like JointArms on a table at z = 0.3 m, bases at y = +-0.6 m."""
    payloads = _payloads(kw)
    arms = [
        JointArm.puma_like(
            (0.0, s * 0.6, 0.3),
            (0.0, 0.0, -s * math.pi / 2),
            wrist_flip=True,
            effector=payloads[k - 1],
            name=f"puma{k}",
        )
        for k, s in ((1, 1), (2, -1))
    ]
    return paper_system(name=name, arm1=arms[0], arm2=arms[1], **kw)


def panda_ur5(name: str = "panda_ur5", **kw) -> TwoArmSystem:
    """A Panda (7 joints, one degree of redundancy) on side 1 and a UR5 on side 2."""
    from casroll.arms.panda import panda

    p1, p2 = _payloads(kw)
    return paper_system(name=name, arm1=panda(+1, p1), arm2=ur5(-1, p2), **kw)


#: ``model.arms`` choices of the configuration (:func:`arms_system`; ``scene``: the arms
#: of ``[model.arm1]`` and ``[model.arm2]`` tables, :func:`scene_system`).
ARMS = ("free", "puma", "ur5", "panda", "scene")


def scene_system(spec1: ArmSpec, spec2: ArmSpec, name: str = "scene", **kw) -> TwoArmSystem:
    """The system of two :class:`~casroll.arms.spec.ArmSpec` (a scene of your own); keywords
    go to :func:`~casroll.model.system.paper_system`. A spec whose payload is the effector's
    body carries ``effector1_body`` / ``effector2_body`` of ``kw`` (default: the paper's
    plate of ``effector_mass``), as :func:`ur5_pair` does."""
    p1, p2 = _payloads(kw)
    return paper_system(name=name, arm1=spec1.arm(p1), arm2=spec2.arm(p2), **kw)


def arms_system(arms: str, **kw) -> TwoArmSystem:
    """The system for a ``model.arms`` choice: ``free`` (the paper's effectors), ``puma``,
    ``ur5`` or ``panda`` (a Panda and a UR5); keywords as :func:`paper_system`."""
    if arms == "ur5":
        return ur5_pair(**kw)
    if arms == "puma":
        return puma_pair(**kw)
    if arms == "panda":
        return panda_ur5(**kw)
    if arms == "free":
        return paper_system(**kw)
    if arms == "scene":
        raise ValueError(
            "model.arms = 'scene' takes its arms from [model.arm1] and [model.arm2] "
            "tables: use scene_system(spec1, spec2, ...)"
        )
    raise ValueError(f"unknown arms {arms!r}; choose one of {', '.join(ARMS)}")


__all__ += [
    "PLATE_THICKNESS",
    "UR5_BASE_Y",
    "UR5_BASE_Z",
    "UR5_HOME",
    "plate",
    "scene_system",
    "ur5",
    "ur5_spec",
]


def named_specs(name: str) -> tuple[ArmSpec, ArmSpec]:
    """The two arms of a named URDF scene as specs: ``ur5``
    (:func:`ur5_pair`) or ``panda``
    (:func:`panda_ur5`); their payload is :data:`~casroll.arms.spec.EFFECTOR`."""
    if name == "ur5":
        return ur5_spec(+1), ur5_spec(-1)
    if name == "panda":
        from casroll.arms.panda import panda_spec

        return panda_spec(+1), ur5_spec(-1)
    raise ConfigError(f"no named URDF scene {name!r}; named: {', '.join(SCENES)}")
