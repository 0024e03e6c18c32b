"""casroll's scene as a MuJoCo *plant* (``mujoco.MjSpec``): free effectors, a free object.

Unlike the replay's scene (:mod:`casroll.crosscheck.scene`, where the effectors are
prescribed), every body here is free and MuJoCo integrates all of them:

* ``object``: a free joint; mass, centre of mass and inertia of the *plant's* object
  (:class:`PlantModel`: the model's by default, or scaled -- the plant may differ from
  the controller's model).
* ``effector1``, ``effector2``: free joints with the effectors' rigid bodies
  (``RigidEffector.body``), driven only by ``xfrc_applied`` (the law's wrenches) and
  gravity. Joint-space arms are refused (:class:`SceneError`).

MuJoCo's body frames are casroll's body frames (free-joint ``qpos`` is the frame origin and
its orientation; the inertial frame carries the centre of mass). The geoms are the
replay's (:func:`casroll.crosscheck.scene.geom_for`: verified primitives, or a convex mesh
sampled from the chart); contacts are two explicit pairs (effector k -- object), every
other collision is off, with the friction and ``solref``/``solimp`` of
:class:`~casroll.crosscheck.scene.ContactSettings` (``docs/mujoco_loop.md`` says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from casroll.crosscheck.scene import ContactSettings, Geom, SceneError, geom_for
from casroll.model.rigid import RigidBody
from casroll.model.system import TwoArmSystem

__all__ = ["PlantModel", "build_model", "build_spec", "plant_body"]

BODIES = ("effector1", "object", "effector2")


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


def _effector_body(system: TwoArmSystem, k: int) -> RigidBody:
    arm = system.arms[k]
    body = getattr(arm, "body", None)
    if body is None or not hasattr(body, "inertia"):
        raise SceneError(
            f"cannot build the MuJoCo plant: arm {k + 1} ({type(arm).__name__}) is not a free "
            f"effector; the MuJoCo loop drives free effectors (RigidEffector) only"
        )
    return body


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
        A joint-space arm, or a surface MuJoCo cannot represent (named).
    """
    import mujoco as mj

    plant = plant or PlantModel()
    bodies = {
        "effector1": _effector_body(system, 0),
        "object": plant_body(system, plant),
        "effector2": _effector_body(system, 1),
    }
    surf = {"effector1": system.effector1, "object": system.obj, "effector2": system.effector2}
    what = {"effector1": "effector 1", "object": "the object", "effector2": "effector 2"}
    geoms = {k: geom_for(surf[k], loci[k], what[k]) for k in BODIES}
    s = settings
    spec = mj.MjSpec()
    spec.modelname = "casroll_mujoco_loop"
    o = spec.option
    o.timestep = float(s.dt)
    o.gravity = np.asarray(system.gravity, float)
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
    for name in BODIES:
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
    return spec, geoms


def build_model(system, loci, settings, plant=None):
    """``(MjModel, spec, geoms)`` compiled from :func:`build_spec`."""
    spec, geoms = build_spec(system, loci, settings, plant)
    return spec.compile(), spec, geoms
