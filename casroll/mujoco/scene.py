"""casroll's scene as a MuJoCo *plant* (``mujoco.MjSpec``): the arms, a free object.

Unlike the replay's scene (:mod:`casroll.crosscheck.scene`, where the effectors are
prescribed), every body here moves and MuJoCo integrates all of them:

* ``object``: a free joint; mass, centre of mass and inertia of the *plant's* object
  (:class:`PlantModel`: the model's by default, or scaled -- the plant may differ from
  the controller's model).
* ``effector1``, ``effector2``: free joints with the effectors' rigid bodies
  (``RigidEffector.body``), driven only by ``xfrc_applied`` (the law's wrenches) and
  gravity; or the effector frames at the end of joint-space arms (below).

MuJoCo's body frames are casroll's body frames (free-joint ``qpos`` is the frame origin and
its orientation; the inertial frame carries the centre of mass). The geoms are the
replay's (:func:`casroll.crosscheck.scene.geom_for`: verified primitives, or a convex mesh
sampled from the chart); contacts are two explicit pairs (effector k -- object), every
other collision is off, with the friction and ``solref``/``solimp`` of
:class:`~casroll.crosscheck.scene.ContactSettings` (``docs/mujoco_loop.md`` says why).

Joint-space arms (:class:`~casroll.arms.urdf.URDFArm`, :class:`~casroll.arms.joint.JointArm`)
become a kinematic tree instead of a free effector: the chain casroll's model is made of
(the URDF arm's reduced URDF -- the links and joints from ``root`` to ``tip``, the payload
and the effector frame --, or the PUMA-like arm's own URDF,
:meth:`~casroll.arms.joint.JointArm.to_urdf`), one MuJoCo body per link (``armK_<link>``;
the last, the effector frame, is ``effectorK``), the root welded to the world at the
arm's base pose, a hinge per revolute joint (its origin and axis), fixed joints welded,
every link's inertial as given (rotated by its ``<origin rpy>``), and a torque motor per
hinge (gear 1, no control range). No joint limits, damping, armature or friction:
casroll's arm model (adam's ``M`` and bias, or the closed form) has none, so the plant
has none (``docs/mujoco_loop.md``). :class:`PlantDrive` reads the bodies' states and
applies the law's inputs, for both kinds of arm.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from casroll.crosscheck.scene import ContactSettings, Geom, SceneError, geom_for
from casroll.model.rigid import RigidBody
from casroll.model.system import TwoArmSystem
from casroll.mujoco.state import _W, rpy_near, twist_to_rpy_rates

__all__ = [
    "ArmChain",
    "ChainLink",
    "PlantDrive",
    "PlantModel",
    "arm_chain",
    "build_model",
    "build_spec",
    "plant_body",
]

BODIES = ("effector1", "object", "effector2")
#: The contact pairs' margin (= gap) with a joint-space arm [m]: MuJoCo reports a contact
#: up to this far apart, with no force (see :func:`build_spec`).
START_GAP = 1e-9


@dataclass(frozen=True)
class PlantModel:
    """How MuJoCo's plant differs from the controller's model (defaults: not at all).

    object_mass_scale : the object's mass *and* inertia scaled by this (a uniform density
        error; the centre of mass kept). friction_scale : MuJoCo's Coulomb and torsional
        friction are the settings' times this.
    """

    object_mass_scale: float = 1.0
    friction_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("object_mass_scale", "friction_scale"):
            s = getattr(self, name)
            ok = isinstance(s, (int, float)) and not isinstance(s, bool)
            if not (ok and math.isfinite(s) and s > 0):
                raise ValueError(f"PlantModel: {name} must be a finite number > 0, got {s!r}")


def plant_body(system: TwoArmSystem, plant: PlantModel) -> RigidBody:
    """The plant's object body (the model's, scaled by ``plant.object_mass_scale``)."""
    b = system.obj_body
    s = float(plant.object_mass_scale)
    return RigidBody(b.mass * s, np.asarray(b.inertia, float) * s, np.asarray(b.com, float))


def _is_free(arm) -> bool:
    """A free effector (:class:`~casroll.model.effector.RigidEffector`: one rigid body)."""
    return hasattr(getattr(arm, "body", None), "inertia")


def _effector_body(system: TwoArmSystem, k: int) -> RigidBody:
    arm = system.arms[k]
    if not _is_free(arm):
        raise SceneError(
            f"cannot build the MuJoCo plant: arm {k + 1} ({type(arm).__name__}) is not a free "
            f"effector"
        )
    return arm.body


@dataclass(frozen=True)
class ChainLink:
    """One link of an arm's chain: ``name``, ``parent`` (None: the root), the joint from
    the parent (``joint`` name, ``kind`` ``"hinge"`` or ``"fixed"``, ``xyz`` / ``rpy`` of
    its origin in the parent's frame, unit ``axis`` in the link's frame) and the link's
    ``body`` (mass properties in its frame, None: massless)."""

    name: str
    parent: str | None
    joint: str | None = None
    kind: str = "fixed"
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (0.0, 0.0, 1.0)
    body: RigidBody | None = None


@dataclass(frozen=True)
class ArmChain:
    """A joint-space arm as a chain of links from its root (welded at ``base_position``,
    ``base_rpy``) to its effector frame (the last link); ``joints``: the hinges in the
    order of the arm's coordinates."""

    links: tuple
    base_position: tuple
    base_rpy: tuple
    joints: tuple


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _vec(text: str | None, default: str) -> tuple:
    return tuple(float(v) for v in (text or default).split())


def _link_body(link: ET.Element) -> RigidBody | None:
    """The link's inertial as a RigidBody in the link's frame (the inertia rotated by the
    inertial's ``<origin rpy>``); None without one or with mass 0."""
    inert = link.find("inertial")
    if inert is None or inert.find("mass") is None:
        return None
    m = float(inert.find("mass").get("value"))
    if m == 0:
        return None
    o = inert.find("origin")
    xyz = _vec(None if o is None else o.get("xyz"), "0 0 0")
    rpy = _vec(None if o is None else o.get("rpy"), "0 0 0")
    i = {k: float(inert.find("inertia").get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    I = np.array(
        [
            [i["ixx"], i["ixy"], i["ixz"]],
            [i["ixy"], i["iyy"], i["iyz"]],
            [i["ixz"], i["iyz"], i["izz"]],
        ]
    )
    R = _rpy_matrix(rpy)
    return RigidBody(m, R @ I @ R.T, xyz)


def arm_chain(arm, k: int = 1) -> ArmChain:
    """The chain of a joint-space arm (module docstring): a
    :class:`~casroll.arms.urdf.URDFArm` from its reduced URDF (the one adam is given), a
    :class:`~casroll.arms.joint.JointArm` from :meth:`~casroll.arms.joint.JointArm.to_urdf`.

    Raises
    ------
    SceneError
        An arm of another kind (no kinematic tree to build), or a chain whose hinges are
        not the arm's coordinates (named).
    """
    kind = type(arm).__name__
    if hasattr(arm, "reduced_urdf"):
        text = arm.reduced_urdf
    elif hasattr(arm, "to_urdf") and hasattr(arm, "link_frames"):
        text = arm.to_urdf()
    else:
        raise SceneError(
            f"cannot build the MuJoCo plant: arm {k} ({kind}) is neither a free effector nor "
            f"a URDF or PUMA-like joint arm; the MuJoCo plant has no kinematic tree for it"
        )
    robot = ET.fromstring(text)
    links = {lk.get("name"): lk for lk in robot.findall("link")}
    joints = robot.findall("joint")
    children = {j.find("child").get("link") for j in joints}
    roots = [n for n in links if n not in children]
    parents = {j.find("parent").get("link") for j in joints}
    leaves = [n for n in links if n not in parents]
    if len(roots) != 1 or len(leaves) != 1:
        raise SceneError(
            f"cannot build the MuJoCo plant: arm {k} ({kind}): its URDF is not one chain "
            f"(roots {roots}, leaves {leaves})"
        )
    out = [ChainLink(roots[0], None, body=_link_body(links[roots[0]]))]
    hinges = []
    by_parent = {j.find("parent").get("link"): j for j in joints}
    name = roots[0]
    while name in by_parent:
        j = by_parent[name]
        child = j.find("child").get("link")
        o = j.find("origin")
        jkind = j.get("type")
        if jkind not in ("revolute", "continuous", "fixed"):
            raise SceneError(
                f"cannot build the MuJoCo plant: arm {k} ({kind}): joint {j.get('name')!r} is "
                f"{jkind}; the plant has hinges and welds only"
            )
        axis = np.array(
            _vec(None if j.find("axis") is None else j.find("axis").get("xyz"), "1 0 0")
        )
        out.append(
            ChainLink(
                child,
                name,
                j.get("name"),
                "fixed" if jkind == "fixed" else "hinge",
                _vec(None if o is None else o.get("xyz"), "0 0 0"),
                _vec(None if o is None else o.get("rpy"), "0 0 0"),
                tuple((axis / np.linalg.norm(axis)).tolist()),
                _link_body(links[child]),
            )
        )
        if jkind != "fixed":
            hinges.append(j.get("name"))
        name = child
    want = tuple(getattr(arm, "joint_names", None) or (f"joint{i + 1}" for i in range(arm.n)))
    if tuple(hinges) != want:
        raise SceneError(
            f"cannot build the MuJoCo plant: arm {k} ({kind}): the chain's hinges {hinges} are "
            f"not the arm's coordinates {list(want)}"
        )
    return ArmChain(tuple(out), tuple(arm.base_position), tuple(arm.base_rpy), tuple(hinges))


def _add_chain(mj, spec, k: int, chain: ArmChain):
    """The chain's bodies, hinges and motors under the world; returns the effector body."""
    bodies = {}
    for link in chain.links:
        parent = spec.worldbody if link.parent is None else bodies[link.parent]
        b = parent.add_body()
        last = link is chain.links[-1]
        b.name = f"effector{k}" if last else f"arm{k}_{link.name}"
        if link.parent is None:
            b.pos = np.asarray(chain.base_position, float)
            b.quat = _quat_of(mj, _rpy_matrix(chain.base_rpy))
        else:
            b.pos = np.asarray(link.xyz, float)
            b.quat = _quat_of(mj, _rpy_matrix(link.rpy))
        if link.body is not None:
            _inertial(mj, b, link.body)
        if link.kind == "hinge":
            j = b.add_joint()
            j.name = f"arm{k}_{link.joint}"
            j.type = mj.mjtJoint.mjJNT_HINGE
            j.axis = np.asarray(link.axis, float)
            j.pos = np.zeros(3)
            j.limited = mj.mjtLimited.mjLIMITED_FALSE
            j.damping = np.zeros(3)
            j.armature = 0.0
            j.frictionloss = 0.0
            a = spec.add_actuator()
            a.name = f"arm{k}_{link.joint}"
            a.target = j.name
            a.trntype = mj.mjtTrn.mjTRN_JOINT
            a.set_to_motor()
            a.gear = [1.0, 0, 0, 0, 0, 0]
            a.ctrllimited = mj.mjtLimited.mjLIMITED_FALSE
        bodies[link.name] = b
    return b


def _quat_of(mj, R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mj.mju_mat2Quat(q, np.ascontiguousarray(R, float).ravel())
    return q


def _inertial(mj, body_spec, body: RigidBody) -> None:
    I = np.asarray(body.inertia, float)
    body_spec.mass = float(body.mass)
    body_spec.ipos = np.asarray(body.com, float)
    body_spec.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    body_spec.explicitinertial = True


_KIND = {
    "sphere": "mjGEOM_SPHERE",
    "ellipsoid": "mjGEOM_ELLIPSOID",
    "capsule": "mjGEOM_CAPSULE",
    "cylinder": "mjGEOM_CYLINDER",
    "box": "mjGEOM_BOX",
    "mesh": "mjGEOM_MESH",
}


def _add_geom(mj, spec, body_spec, name: str, g: Geom) -> None:
    geom = body_spec.add_geom()
    geom.name = name
    geom.type = getattr(mj.mjtGeom, _KIND[g.kind])
    geom.pos = np.asarray(g.pos, float)
    geom.contype = 0
    geom.conaffinity = 0
    if g.kind == "mesh":
        mesh = spec.add_mesh()
        mesh.name = f"{name}_mesh"
        mesh.uservert = np.asarray(g.vertices, float).ravel().tolist()
        mesh.userface = np.asarray(g.faces, int).ravel().tolist()
        geom.meshname = mesh.name
    else:
        size = np.zeros(3)
        size[: len(g.size)] = g.size
        geom.size = size


def _new_spec(mj, settings, gravity, name: str):
    """An empty ``mujoco.MjSpec`` named ``name`` with the loop's options: ``settings``'
    step, cone, solver tolerances and warm start, Newton's solver, Euler's integrator, a
    dense Jacobian, ``gravity``. Every casroll scene (two contacts or K) starts from it."""
    spec = mj.MjSpec()
    spec.modelname = name
    s = settings
    o = spec.option
    o.timestep = float(s.dt)
    o.gravity = np.asarray(gravity, float)
    o.cone = mj.mjtCone.mjCONE_ELLIPTIC if s.cone == "elliptic" else mj.mjtCone.mjCONE_PYRAMIDAL
    o.impratio = float(s.impratio)
    o.solver = mj.mjtSolver.mjSOL_NEWTON
    o.iterations = int(s.iterations)
    o.tolerance = float(s.tolerance)
    o.noslip_iterations = int(s.noslip_iterations)
    o.ccd_tolerance = float(s.ccd_tolerance)
    o.ccd_iterations = int(s.ccd_iterations)
    o.integrator = mj.mjtIntegrator.mjINT_EULER
    o.jacobian = mj.mjtJacobian.mjJAC_DENSE
    if not s.warmstart:
        o.disableflags |= int(mj.mjtDisableBit.mjDSBL_WARMSTART)
    return spec


def build_spec(
    system: TwoArmSystem,
    loci: dict[str, np.ndarray],
    settings: ContactSettings,
    plant: PlantModel | None = None,
):
    """``(spec, geoms)``: the plant's ``mujoco.MjSpec`` and the :class:`Geom` of each body.

    ``loci`` maps ``"effector1"``, ``"object"``, ``"effector2"`` to chart points (K, 2) the
    contacts are expected to cover (the geoms are sized for them).

    Raises
    ------
    SceneError
        An arm that is neither a free effector nor a URDF / PUMA-like joint arm, or a
        surface MuJoCo cannot represent (named).
    """
    import mujoco as mj

    plant = plant or PlantModel()
    chains = {
        f"effector{k + 1}": None if _is_free(arm) else arm_chain(arm, k + 1)
        for k, arm in enumerate(system.arms)
    }
    bodies = {
        "effector1": None if chains["effector1"] else _effector_body(system, 0),
        "object": plant_body(system, plant),
        "effector2": None if chains["effector2"] else _effector_body(system, 1),
    }
    surf = {"effector1": system.effector1, "object": system.obj, "effector2": system.effector2}
    what = {"effector1": "effector 1", "object": "the object", "effector2": "effector 2"}
    geoms = {k: geom_for(surf[k], loci[k], what[k]) for k in BODIES}
    s = settings
    spec = _new_spec(mj, settings, system.gravity, "casroll_mujoco_loop")
    for name in BODIES:
        if chains.get(name) is not None:  # a joint-space arm: its chain ends at the effector
            b = _add_chain(mj, spec, int(name[-1]), chains[name])
        else:
            b = spec.worldbody.add_body()
            b.name = name
            j = b.add_freejoint()
            j.name = name
            _inertial(mj, b, bodies[name])
        _add_geom(mj, spec, b, name, geoms[name])
    mu = s.friction * plant.friction_scale
    tors = s.torsional * plant.friction_scale
    for k in (1, 2):
        p = spec.add_pair()
        p.name = f"contact{k}"
        p.geomname1 = f"effector{k}"
        p.geomname2 = "object"
        p.condim = int(s.condim)
        p.friction = [mu, mu, tors, 0.0, 0.0]
        p.solref = list(s.solref)
        p.solimp = list(s.solimp)
        if any(c is not None for c in chains.values()):
            # An arm's effector is placed by its forward kinematics, whose rounding leaves
            # the start's contacts up to ~1e-16 m apart, where MuJoCo (margin 0) reports
            # none. A margin equal to the gap reports contacts up to START_GAP apart without
            # changing the physics (a contact acts below margin - gap = 0, as with none).
            p.margin = START_GAP
            p.gap = START_GAP
    return spec, geoms


def build_model(system, loci, settings, plant=None):
    """``(MjModel, spec, geoms)`` compiled from :func:`build_spec`."""
    spec, geoms = build_spec(system, loci, settings, plant)
    return spec.compile(), spec, geoms


@dataclass(eq=False)
class PlantDrive:
    """How the loop reads and drives the plant's bodies (:func:`build_model`'s model).

    For each of the three blocks (arm 1, the object, arm 2): ``free`` (a free joint: a
    free effector or the object) or a joint-space arm (``hinges``: its hinge joints in the
    order of the arm's coordinates, ``actuators``: their motors). ``qadr`` / ``vadr``: the
    first ``qpos`` / ``qvel`` address of each block; ``bid``: the body ids of
    ``effector1``, ``object``, ``effector2`` (the effector frames); ``coms``: the free
    effectors' centres of mass in their frames (None for an arm).
    """

    model: object
    system: TwoArmSystem
    free: tuple = field(init=False)
    qadr: list = field(init=False)
    vadr: list = field(init=False)
    bid: list = field(init=False)
    hinges: list = field(init=False)
    actuators: list = field(init=False)
    coms: list = field(init=False)

    def __post_init__(self) -> None:
        m, sysm = self.model, self.system
        self.free = (_is_free(sysm.arm1), True, _is_free(sysm.arm2))
        self.bid = [m.body(n).id for n in BODIES]
        self.qadr, self.vadr, self.hinges, self.actuators, self.coms = [], [], [], [], []
        for i, name in enumerate(BODIES):
            if self.free[i]:
                j = m.joint(name)
                self.qadr.append(int(j.qposadr[0]))
                self.vadr.append(int(j.dofadr[0]))
                self.hinges.append(None)
                self.actuators.append(None)
                arm = None if name == "object" else sysm.arms[0 if i == 0 else 1]
                self.coms.append(None if arm is None else np.asarray(arm.body.com, float))
                continue
            arm = sysm.arms[0 if i == 0 else 1]
            k = 1 if i == 0 else 2
            chain = arm_chain(arm, k)
            js = [m.joint(f"arm{k}_{n}") for n in chain.joints]
            self.hinges.append(
                (
                    np.array([int(j.qposadr[0]) for j in js]),
                    np.array([int(j.dofadr[0]) for j in js]),
                )
            )
            self.actuators.append(np.array([m.actuator(f"arm{k}_{n}").id for n in chain.joints]))
            self.qadr.append(int(js[0].qposadr[0]))
            self.vadr.append(int(js[0].dofadr[0]))
            self.coms.append(None)

    @property
    def joint_space(self) -> bool:
        """Whether an arm is a joint-space arm."""
        return not (self.free[0] and self.free[2])

    # ------------------------------------------------------------------ state
    def set_state(self, mj, data, x: np.ndarray) -> None:
        """``qpos``, ``qvel`` from casroll's state ``x`` (``q' = S1 nu``)."""
        sysm = self.system
        L = sysm.layout
        X = L.x
        q = x[X["q"]]
        qd = np.array(sysm.S1(q, x[X["U"]])) @ x[X["nu"]]
        for i, blk in enumerate(("arm1", "object", "arm2")):
            sl = L.q[blk]
            if not self.free[i]:
                qa, va = self.hinges[i]
                data.qpos[qa] = q[sl]
                data.qvel[va] = qd[sl]
                continue
            qa, va = self.qadr[i], self.vadr[i]
            pos, phi = q[sl][:3], q[sl][3:]
            R = _rpy_matrix(phi)
            data.qpos[qa : qa + 3] = pos
            data.qpos[qa + 3 : qa + 7] = _quat_of(mj, R)
            data.qvel[va : va + 3] = qd[sl][:3]
            data.qvel[va + 3 : va + 6] = R.T @ (_W(phi) @ qd[sl][3:])

    def read(self, mj, data) -> tuple[list, list, list]:
        """``(poses, twists, joints)`` of the three blocks: frame origin and rotation
        (world; an arm's effector frame by MuJoCo's kinematics of the current ``qpos``),
        origin velocity and world angular velocity (None for an arm: its rates are the
        joints'), and per block ``(theta, theta')`` of an arm's hinges (None otherwise)."""
        poses, twists, joints = [], [], []
        if self.joint_space:
            mj.mj_kinematics(self.model, data)
        for i in range(3):
            if self.free[i]:
                qa, va = self.qadr[i], self.vadr[i]
                Rb = _quat_mat(data.qpos[qa + 3 : qa + 7])
                poses.append((data.qpos[qa : qa + 3].copy(), Rb))
                twists.append((data.qvel[va : va + 3].copy(), Rb @ data.qvel[va + 3 : va + 6]))
                joints.append(None)
            else:
                b = self.bid[i]
                qa, va = self.hinges[i]
                poses.append((data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()))
                twists.append(None)
                joints.append((data.qpos[qa].copy(), data.qvel[va].copy()))
        return poses, twists, joints

    def arm_measurement(self, data, k: int, prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arm ``k``'s (0, 1) coordinates and their rates as its encoders give them: the
        joint angles and rates, or a free effector's pose (RPY the branch nearest ``prev``,
        the arm's previous coordinates) and its rates."""
        i = 0 if k == 0 else 2
        if not self.free[i]:
            qa, va = self.hinges[i]
            return data.qpos[qa].copy(), data.qvel[va].copy()
        qa, va = self.qadr[i], self.vadr[i]
        R = _quat_mat(data.qpos[qa + 3 : qa + 7])
        phi = rpy_near(R, prev[3:6])
        w = R @ data.qvel[va + 3 : va + 6]
        return (
            np.r_[data.qpos[qa : qa + 3], phi],
            np.r_[data.qvel[va : va + 3], twist_to_rpy_rates(phi, w)],
        )

    # ------------------------------------------------------------------ inputs
    def apply(self, data, tau: np.ndarray, x: np.ndarray) -> None:
        """Hold the law's ``tau`` over the next period: a joint-space arm's joint torques
        on its motors (``ctrl``); a free effector's force on its frame origin and RPY
        generalised torque ``g`` as ``xfrc_applied`` at its centre of mass (world force
        ``F``, torque ``W(Phi)^-T g - (R c) x F``, ``Phi`` the effector's measured angles
        in ``x``)."""
        L = self.system.layout
        for i, blk in ((0, "arm1"), (2, "arm2")):
            tb = tau[L.tau[blk]]
            if not self.free[i]:
                data.ctrl[self.actuators[i]] = tb
                continue
            b = self.bid[i]
            Fw, g = tb[:3], tb[3:6]
            phi = x[L.q[blk]][3:6]
            Rb = data.xmat[b].reshape(3, 3)
            torque = np.linalg.solve(_W(phi).T, g) - np.cross(Rb @ self.coms[i], Fw)
            data.xfrc_applied[b, :3] = Fw
            data.xfrc_applied[b, 3:] = torque


def _quat_mat(quat: np.ndarray) -> np.ndarray:
    """The rotation of a unit quaternion ``(w, x, y, z)`` (numpy)."""
    w, x, y, z = np.asarray(quat, float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
