"""casroll's scene as a MuJoCo model (MJCF): geoms from the surfaces, the same masses.

Bodies (each MuJoCo body frame is the casroll body frame)
---------------------------------------------------------
* ``object``: a free joint; the object's mass, centre of mass and inertia
  (``TwoArmSystem.obj_body``).
* ``effector1``: three slides (world x, y, z) then three hinges about z, y, x, so that its
  joint coordinates are casroll's ``[X1, yaw1, pitch1, roll1]`` exactly
  (``R = Rz(yaw) Ry(pitch) Rx(roll)``). The joints carry a large armature: the replay
  sets their positions and velocities at every step and their acceleration through
  ``qfrc_applied`` (a prescribed motion the contact cannot push).
* ``effector2_carrier`` (the same six prescribed joints, negligible mass) and its child
  ``effector2``, which has a slide along and a hinge about effector 2's contact normal at
  its initial contact point: the two directions of the internal forces (squeeze and
  twist). They are left free and pushed by the recorded arm wrench.

Geoms from surfaces (:func:`geom_for`)
--------------------------------------
A built-in surface becomes a MuJoCo primitive only after checking, at points of the
chart, that it *is* that primitive with an outward normal (a chart that merely carries
the name is not trusted): ``Sphere`` -> sphere, ``Ellipsoid`` -> ellipsoid (a user's chart
too when it is one: semi-axes fitted at the chart's points, then checked), ``Cylinder``
-> cylinder (finite: long enough for the contact loci), ``Plane`` -> a box whose top face
is the plane (large enough for the loci). Any other chart (a torus, a user's surface)
becomes a mesh sampled from the chart over the region its contacts cover, *if* the surface
is convex there: MuJoCo collides a mesh by its convex hull, so a surface that is not
convex where it touches cannot be represented and is refused, naming the surface.

Joint-space arms (:class:`~casroll.arms.urdf.URDFArm`: ``ur5``, ``panda``, a scene's
``[model.armK]``; the PUMA-like :class:`~casroll.arms.joint.JointArm`, ``puma``): the arm
is its URDF chain (:func:`arm_chain_xml`, from the chain casroll itself reads,
:attr:`~casroll.arms.urdf.URDFArm.reduced_urdf`, or
:meth:`~casroll.arms.joint.JointArm.to_urdf`, whose link 6 is the effector): the root link
fixed at the base pose, one body per link at its joint's ``<origin>``, a hinge about each revolute
joint's ``<axis>`` named ``armK_<joint>`` (prescribed like the free effectors' joints,
with the same armature), fixed joints as rigid children, and the effector frame (the
tip plus the effector offset) holding the body ``effectorK`` with the payload's mass
properties and the effector's geom. Arm 2's ``effectorK`` again has the slide along and
the hinge about its contact normal (its internal-force directions, pushed by the wrench
the arm exerts on the payload). The links carry placeholder masses: their joints are
prescribed, so their inertia does not act. The chain is checked on the first sample:
MuJoCo's effector frames must equal casroll's forward kinematics (:data:`FK_TOL`).

Contacts: explicit ``<pair>`` elements between each effector and the object only (all
other collisions off) with the settings of :class:`ContactSettings`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from casroll.model.geometry import Surface
from casroll.model.system import TwoArmSystem
from casroll.scenario.config import ConfigError

__all__ = [
    "FK_TOL",
    "ContactSettings",
    "Geom",
    "SceneError",
    "arm_chain_xml",
    "arm_joint_names",
    "arm_kind",
    "geom_for",
    "payload_of",
    "scene_xml",
]

#: Relative tolerance of the primitive checks (implicit equation and normal).
_PRIM_TOL = 1e-9
#: Margin around the contact loci for finite geoms and mesh patches [m].
LOCI_MARGIN = 0.05
#: Facet size of meshes sampled from a chart [m].
MESH_STEP = 1e-3
#: Most vertices in a sampled mesh (MuJoCo hulls it; keep compile time reasonable).
MESH_MAX_VERTICES = 40000
#: Largest difference [m, and rad as a rotation-matrix entry] between MuJoCo's effector
#: frames and casroll's forward kinematics at the first sample of a joint-space arm.
FK_TOL = 1e-9
#: The placeholder inertial of a link body (prescribed joints: it does not act).
_PLACEHOLDER = '<inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>'


class SceneError(ConfigError):
    """casroll's scene cannot be written as an MJCF (names the surface and why)."""


@dataclass(frozen=True)
class ContactSettings:
    """MuJoCo settings of the replay; see ``docs/crosscheck.md`` for why each is chosen.

    dt : time step [s]; time_constant, damping_ratio : ``solref`` of the contacts [s, -];
    impratio : ratio of frictional to normal impedance; solimp : ``(dmin, dmax, width,
    midpoint, power)``; cone : ``"elliptic"`` or ``"pyramidal"``; condim : 3, 4 or 6;
    friction : Coulomb coefficient; torsional : torsional friction [m] (spin moment per
    newton of normal force); armature : of the prescribed joints [kg, kg m^2];
    iterations, tolerance : of the Newton solver; noslip_iterations : MuJoCo's noslip
    post-processing (0 = off); ccd_tolerance, ccd_iterations : of MuJoCo's convex
    collision (an ellipsoid's contacts need it tight); settle : seconds the contacts are
    loaded at the first pose before the motion (only recordings that start in
    equilibrium; 0 = off, and the force errors skip the first ten time constants).
    """

    dt: float = 1e-4
    time_constant: float = 5e-4
    damping_ratio: float = 1.0
    impratio: float = 100.0
    solimp: tuple = (0.9, 0.95, 0.001, 0.5, 2.0)
    cone: str = "elliptic"
    condim: int = 4
    friction: float = 0.5
    torsional: float = 0.05
    armature: float = 1e7
    iterations: int = 100
    tolerance: float = 1e-12
    noslip_iterations: int = 0
    ccd_tolerance: float = 1e-12
    ccd_iterations: int = 500
    warmstart: bool = True
    settle: float = 0.0

    def __post_init__(self) -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ConfigError(f"crosscheck: {what}")

        need(self.dt > 0 and math.isfinite(self.dt), f"dt must be positive, got {self.dt}")
        need(
            self.time_constant >= 2 * self.dt * (1 - 1e-12),
            f"time_constant ({self.time_constant:g} s) must be at least 2 dt "
            f"({2 * self.dt:g} s): MuJoCo would silently stiffen-limit it otherwise; lower dt",
        )
        need(self.damping_ratio > 0, "damping_ratio must be positive")
        need(self.impratio >= 1, f"impratio must be >= 1, got {self.impratio}")
        si = tuple(float(v) for v in self.solimp)
        need(
            len(si) in (2, 3, 5) and 0 < si[0] <= si[1] < 1,
            f"solimp needs 0 < dmin <= dmax < 1 (2, 3 or 5 values), got {list(self.solimp)}",
        )
        object.__setattr__(self, "solimp", si)
        need(self.cone in ("elliptic", "pyramidal"), "cone must be 'elliptic' or 'pyramidal'")
        need(self.condim in (3, 4, 6), f"condim must be 3, 4 or 6, got {self.condim}")
        need(self.friction > 0, "friction must be positive")
        need(self.torsional >= 0, "torsional friction must be >= 0")
        need(self.armature > 0, "armature must be positive")
        need(self.settle >= 0, f"settle must be >= 0 s, got {self.settle}")

    @property
    def solref(self) -> tuple[float, float]:
        return (self.time_constant, self.damping_ratio)


@dataclass(frozen=True, eq=False)
class Geom:
    """A MuJoCo geom in its body's frame: ``kind`` sphere | ellipsoid | cylinder | box |
    mesh, MJCF ``size`` [m], ``pos`` [m]; ``vertices`` (n, 3) [m] and ``faces`` (m, 3) of a
    mesh; ``note`` says how the surface was represented."""

    kind: str
    size: tuple = ()
    pos: tuple = (0.0, 0.0, 0.0)
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    note: str = ""
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------- primitives
def _samples(surface: Surface, patch, n: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit normals (n*n, 3) of ``surface`` on a grid inside ``patch``."""
    (u0, u1), (v0, v1) = patch
    uu, vv = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    u, v = uu.ravel(), vv.ravel()
    p = np.array(surface.point.map(u.size)(u, v)).T
    nrm = np.array(surface.basis.map(u.size)(u, v)[2]).T
    return p, nrm


def _is(points, normals, implicit_grad, value, scale) -> bool:
    """``value(p) == 0`` and the normal is the outward gradient at every sample."""
    ok_surface = np.all(np.abs(value(points)) <= _PRIM_TOL * max(scale, 1.0))
    g = implicit_grad(points)
    g = g / np.linalg.norm(g, axis=1, keepdims=True)
    return bool(ok_surface and np.all(np.abs(g - normals) <= 1e-7))


def _fitted_ellipsoid(points, normals) -> np.ndarray | None:
    """The semi-axes of the ellipsoid ``sum (x_i / a_i)^2 = 1`` (centred, body axes) through
    ``points`` by least squares, if it is that ellipsoid there (points and outward normals
    to :data:`_PRIM_TOL`); else None."""
    w, *_ = np.linalg.lstsq(points**2, np.ones(len(points)), rcond=None)
    if not np.all(w > 0):
        return None
    # Rounded to 12 digits (far inside the check's tolerance): a chart written with the
    # numbers of a built-in gets the built-in's geom exactly, not one 1e-17 m off.
    ax = np.array([float(f"{v:.12g}") for v in 1.0 / np.sqrt(w)])
    if _is(points, normals, lambda x: x / ax**2, lambda x: ((x / ax) ** 2).sum(1) - 1, 1.0):
        return ax
    return None


def _primitive(surface: Surface, patch, loci_points) -> Geom | None:
    name, prm = surface.name, surface.params
    p, n = _samples(surface, patch)
    if name == "sphere" and "radius" in prm:
        r = prm["radius"]
        if _is(p, n, lambda x: x, lambda x: (x**2).sum(1) / r - r, r):
            return Geom("sphere", (r,), note=f"sphere geom r = {r:g} m")
    if name == "ellipsoid" and {"a", "b", "c"} <= prm.keys():
        ax = np.array([prm["a"], prm["b"], prm["c"]])
        if _is(p, n, lambda x: x / ax**2, lambda x: ((x / ax) ** 2).sum(1) - 1, 1.0):
            return Geom("ellipsoid", tuple(ax), note=f"ellipsoid geom {ax.tolist()} m")
    if name not in ("sphere", "ellipsoid", "cylinder", "plane", "torus"):
        ax = _fitted_ellipsoid(p, n)  # a user's chart of a ball or an ellipsoid
        if ax is not None and np.ptp(ax) <= 1e-12 * ax.max():
            r = float(ax[0])
            return Geom("sphere", (r,), note=f"sphere geom r = {r:.12g} m (fitted to the chart)")
        if ax is not None:
            return Geom(
                "ellipsoid",
                tuple(float(v) for v in ax),
                note=f"ellipsoid geom {ax.tolist()} m (fitted to the chart)",
            )
    if name == "cylinder" and "radius" in prm:
        r = prm["radius"]

        def grad(x):
            return x * [1.0, 1.0, 0.0]

        if _is(p, n, grad, lambda x: (x[:, :2] ** 2).sum(1) / r - r, r):
            z = loci_points[:, 2]
            half = max(0.5 * np.ptp(z) + LOCI_MARGIN, r)
            mid = 0.5 * (z.max() + z.min())
            # A capsule: its side is the cylinder where the contacts move, and MuJoCo's
            # capsule collisions are closed-form (its sphere-cylinder contact drops out).
            return Geom(
                "capsule",
                (r, half),
                (0.0, 0.0, mid),
                note=f"capsule geom r = {r:g} m, cylindrical part {2 * half:.3g} m long "
                f"(casroll's cylinder is infinite)",
            )

    def up(x):
        return np.tile([0.0, 0.0, 1.0], (len(x), 1))

    if name == "plane" and _is(p, n, up, lambda x: x[:, 2], 1.0):
        xy = loci_points[:, :2]
        mid = 0.5 * (xy.max(0) + xy.min(0))
        half = np.maximum(0.5 * np.ptp(xy, axis=0) + LOCI_MARGIN, 0.1)
        return Geom(
            "box",
            (half[0], half[1], 0.005),
            (mid[0], mid[1], -0.005),
            note=f"box geom {2 * half[0]:.3g} x {2 * half[1]:.3g} m, top face = the plane",
        )
    return None


# ---------------------------------------------------------------------- charts -> mesh
def _mesh(surface: Surface, patch, what: str) -> Geom:
    """A mesh sampled from the chart over ``patch``, if the surface is convex there."""
    (u0, u1), (v0, v1) = patch
    # Chart resolution from the size of the basis vectors at a few points.
    uu, vv = np.meshgrid(np.linspace(u0, u1, 5), np.linspace(v0, v1, 5), indexing="ij")
    xu, xv = (np.array(a).T for a in surface.basis.map(25)(uu.ravel(), vv.ravel())[:2])
    nu = int(np.ceil((u1 - u0) * np.linalg.norm(xu, axis=1).max() / MESH_STEP)) + 1
    nv = int(np.ceil((v1 - v0) * np.linalg.norm(xv, axis=1).max() / MESH_STEP)) + 1
    scale = math.sqrt(MESH_MAX_VERTICES / max(nu * nv, 1))
    if scale < 1:
        nu, nv = max(3, int(nu * scale)), max(3, int(nv * scale))
    uu, vv = np.meshgrid(np.linspace(u0, u1, nu), np.linspace(v0, v1, nv), indexing="ij")
    u, v = uu.ravel(), vv.ravel()
    L = np.array(surface.second_form.map(u.size)(u, v)[0]).reshape(2, u.size, 2)
    # Paper's sign: a convex body has L negative definite (L11 < 0 and det L > 0).
    l11, l12, l22 = L[0, :, 0], L[0, :, 1], L[1, :, 1]
    bad = ~((l11 < 0) & (l11 * l22 - l12 * l12 > 0))
    if bad.any():
        i = int(np.argmax(bad))
        raise SceneError(
            f"cannot write surface {surface!r} ({what}) as an MJCF: it is not convex where "
            f"its contacts move (at (u, v) = ({u[i]:.3g}, {v[i]:.3g})), and MuJoCo collides "
            f"a mesh by its convex hull; use a convex surface there or another simulator"
        )
    pts = np.array(surface.point.map(u.size)(u, v)).T
    idx = np.arange(u.size).reshape(nu, nv)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    step = max(np.ptp(pts, axis=0).max() / max(nu, nv), 1e-9)
    return Geom(
        "mesh",
        vertices=pts,
        faces=faces,
        note=(
            f"mesh of {pts.shape[0]} vertices sampled from the chart on u in [{u0:.3g}, "
            f"{u1:.3g}], v in [{v0:.3g}, {v1:.3g}] (facets ~{1e3 * step:.2g} mm; convex there)"
        ),
    )


def geom_for(surface: Surface, uv: np.ndarray, what: str) -> Geom:
    """The MuJoCo geom of ``surface`` for contacts at chart points ``uv`` (K, 2).

    ``what`` names the surface's role in messages (e.g. ``"the object"``).

    Raises
    ------
    SceneError
        The surface is no verified primitive and not convex where its contacts move.
    """
    uv = np.asarray(uv, float).reshape(-1, 2)
    loci = np.array(surface.point.map(uv.shape[0])(uv[:, 0], uv[:, 1])).T
    lo, hi = uv.min(0), uv.max(0)
    # Chart margin: LOCI_MARGIN of arc length, from the basis vectors at the loci.
    xu, xv = (np.array(a).T for a in surface.basis.map(uv.shape[0])(uv[:, 0], uv[:, 1])[:2])
    mu = LOCI_MARGIN / max(np.linalg.norm(xu, axis=1).min(), 1e-9)
    mv = LOCI_MARGIN / max(np.linalg.norm(xv, axis=1).min(), 1e-9)
    du, dv = surface.domain if surface.domain else ((-np.inf, np.inf), (-np.inf, np.inf))
    patch = (
        (max(lo[0] - mu, du[0] + 1e-3), min(hi[0] + mu, du[1] - 1e-3)),
        (max(lo[1] - mv, dv[0] + 1e-3), min(hi[1] + mv, dv[1] - 1e-3)),
    )
    # The primitive check looks at the whole patch (a sphere chart only near its loci
    # would pass a chart that is a sphere only there).
    prim = _primitive(surface, patch, loci)
    if prim is not None:
        return prim
    return _mesh(surface, patch, what)


# ---------------------------------------------------------------------- MJCF
def _f(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(values))


def _inertial(body) -> str:
    I = np.asarray(body.inertia, float)
    full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    return f'<inertial pos="{_f(body.com)}" mass="{body.mass!r}" fullinertia="{_f(full)}"/>'


def _geom_xml(name: str, g: Geom) -> tuple[str, str]:
    """``(asset, geom)`` MJCF elements of ``g``."""
    common = f'name="{name}" contype="0" conaffinity="0" pos="{_f(g.pos)}"'
    if g.kind == "mesh":
        asset = (
            f'<mesh name="{name}_mesh" vertex="{_f(g.vertices)}" '
            f'face="{" ".join(str(int(i)) for i in np.ravel(g.faces))}"/>'
        )
        return asset, f'<geom {common} type="mesh" mesh="{name}_mesh"/>'
    return "", f'<geom {common} type="{g.kind}" size="{_f(g.size)}"/>'


def _prescribed_joints(prefix: str, armature: float) -> str:
    axes = (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1"))
    out = [
        f'<joint name="{prefix}_{a}" type="slide" axis="{v}" armature="{armature!r}"/>'
        for a, v in axes
    ]
    for a, v in (("yaw", "0 0 1"), ("pitch", "0 1 0"), ("roll", "1 0 0")):
        out.append(f'<joint name="{prefix}_{a}" type="hinge" axis="{v}" armature="{armature!r}"/>')
    return "".join(out)


def arm_kind(arm, label: str) -> str:
    """``"free"`` for a rigid effector (its pose is its coordinates), ``"urdf"`` for a URDF
    chain, ``"joint"`` for the PUMA-like :class:`~casroll.arms.joint.JointArm` (its chain
    from :meth:`~casroll.arms.joint.JointArm.to_urdf`); other arms are refused
    (:class:`SceneError` naming ``label``)."""
    body = getattr(arm, "body", None)
    if body is not None and hasattr(body, "inertia"):
        return "free"
    if isinstance(getattr(arm, "reduced_urdf", None), str):
        return "urdf"
    if callable(getattr(arm, "to_urdf", None)) and len(getattr(arm, "links", ())) == 6:
        return "joint"
    raise SceneError(
        f"cannot write {label} as an MJCF: its arm ({type(arm).__name__}) is neither a rigid "
        f"effector nor a joint-space arm with a URDF; the cross-check builds free effectors "
        f"(RigidEffector), URDF arms (URDFArm: model.arms = ur5, panda or a scene) and the "
        f"PUMA-like JointArm (model.arms = puma)"
    )


def arm_joint_names(arm) -> tuple[str, ...]:
    """The arm's joints in the order of its coordinates (the URDF's names)."""
    names = getattr(arm, "joint_names", None)
    return tuple(names) if names else tuple(f"joint{i + 1}" for i in range(6))


def payload_of(arm, label: str):
    """The rigid body at the effector frame: a free effector's body, a URDF arm's payload,
    a PUMA-like arm's link 6 (it carries the effector; its frame is the effector frame)."""
    kind = arm_kind(arm, label)
    if kind == "free":
        return arm.body
    if kind == "joint":
        return arm.links[-1]
    if arm.payload is None:
        raise SceneError(
            f"cannot write {label} as an MJCF: its arm {arm.name} carries no payload (payload "
            f'= "none"), and the cross-check needs a body with mass at the effector (its '
            f'contact surface); give the arm a payload (payload = "effector" or a table)'
        )
    return arm.payload


def _quat(rpy) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (URDF's rpy)."""
    r, p, y = (0.5 * float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def arm_chain_xml(arm, prefix: str, armature: float, effector_body: str) -> str:
    """The MJCF bodies of a URDF arm's chain (module docstring), with ``effector_body``
    (an MJCF ``<body>``) inside its effector frame; joints named ``{prefix}_{joint}``."""
    import xml.etree.ElementTree as ET

    from casroll.arms.urdf_chain import joint_origin

    joint_arm = arm_kind(arm, prefix) == "joint"
    urdf = ET.fromstring(arm.to_urdf() if joint_arm else arm.reduced_urdf)
    children: dict[str, list] = {}
    for j in urdf.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)
    # The effector frame: a URDF arm's own link; a PUMA-like arm's link 6 (the leaf), whose
    # mass (link 6 with the effector) moves to the effector body.
    below = {j.find("child").get("link") for j in urdf.findall("joint")}
    root = next(lk.get("name") for lk in urdf.findall("link") if lk.get("name") not in below)
    leaves = [lk.get("name") for lk in urdf.findall("link") if lk.get("name") not in children]
    frame = leaves[0] if joint_arm else f"{arm.name}_effector"

    def body(link: str, head: str) -> str:
        inner = "".join(child(j) for j in children.get(link, []))
        if link == frame:
            inner += effector_body
        return f"{head}{_PLACEHOLDER}{inner}</body>"

    def child(j) -> str:
        xyz, rpy = joint_origin(j, f"{arm.name}: joint {j.get('name')!r}")
        name = j.find("child").get("link")
        head = f'<body name="{prefix}_{name}" pos="{_f(xyz)}" quat="{_f(_quat(rpy))}">'
        if j.get("type") in ("revolute", "continuous"):
            ax = j.find("axis")
            axis = (
                np.array([float(a) for a in ax.get("xyz").split()])
                if ax is not None
                else [1.0, 0, 0]
            )
            head += (
                f'<joint name="{prefix}_{j.get("name")}" type="hinge" axis="{_f(axis)}" '
                f'armature="{armature!r}"/>'
            )
        return body(name, head)

    head = (
        f'<body name="{prefix}_{root}" pos="{_f(arm.base_position)}" '
        f'quat="{_f(_quat(arm.base_rpy))}">'
    )
    return body(root, head)


def _effector_bodies(system: TwoArmSystem, xml: dict, s, point, axis) -> tuple[str, str]:
    """The MJCF of effector 1 and effector 2 (with its carrier or its arm)."""
    b1, b2 = payload_of(system.arm1, "effector 1"), payload_of(system.arm2, "effector 2")
    free2 = (
        f'<joint name="effector2_normal" type="slide" pos="{_f(point)}" axis="{_f(axis)}"/>'
        f'<joint name="effector2_twist" type="hinge" pos="{_f(point)}" axis="{_f(axis)}"/>'
    )
    if arm_kind(system.arm1, "effector 1") == "free":
        e1 = f"""<body name="effector1">
      {_prescribed_joints("effector1", s.armature)}
      {_inertial(b1)}
      {xml["effector1"]}
    </body>"""
    else:
        inner = f'<body name="effector1">{_inertial(b1)}{xml["effector1"]}</body>'
        e1 = arm_chain_xml(system.arm1, "arm1", s.armature, inner)
    if arm_kind(system.arm2, "effector 2") == "free":
        e2 = f"""<body name="effector2_carrier">
      {_prescribed_joints("effector2", s.armature)}
      <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>
      <body name="effector2">
        {free2}
        {_inertial(b2)}
        {xml["effector2"]}
      </body>
    </body>"""
    else:
        inner = f'<body name="effector2">{free2}{_inertial(b2)}{xml["effector2"]}</body>'
        e2 = arm_chain_xml(system.arm2, "arm2", s.armature, inner)
    return e1, e2


def scene_xml(
    system: TwoArmSystem,
    geoms: dict[str, Geom],
    settings: ContactSettings,
    free_axis: tuple[np.ndarray, np.ndarray],
) -> str:
    """The MJCF of the scene (module docstring).

    ``geoms`` maps ``"object"``, ``"effector1"``, ``"effector2"`` to their :class:`Geom`;
    ``free_axis = (point, direction)`` is effector 2's free slide/hinge axis in its frame.
    """
    assets, xml = {}, {}
    for name, g in geoms.items():
        assets[name], xml[name] = _geom_xml(name, g)
    s = settings
    point, axis = (np.asarray(a, float) for a in free_axis)
    axis = axis / np.linalg.norm(axis)
    solref = f'solref="{_f(s.solref)}" solimp="{_f(s.solimp)}"'
    fr = f'friction="{_f([s.friction, s.friction, s.torsional, 0.0, 0.0])}"'
    pairs = "".join(
        f'<pair name="contact{k}" geom1="effector{k}" geom2="object" condim="{s.condim}" '
        f"{fr} {solref}/>"
        for k in (1, 2)
    )
    asset = "".join(a for a in assets.values() if a)
    e1, e2 = _effector_bodies(system, xml, s, point, axis)
    return f"""<mujoco model="casroll_crosscheck">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{s.dt!r}" gravity="{_f(system.gravity)}" cone="{s.cone}"
          impratio="{s.impratio!r}" solver="Newton" iterations="{s.iterations}"
          tolerance="{s.tolerance!r}" noslip_iterations="{s.noslip_iterations}"
          ccd_tolerance="{s.ccd_tolerance!r}" ccd_iterations="{s.ccd_iterations}"
          integrator="Euler" jacobian="dense">
    <flag warmstart="{"enable" if s.warmstart else "disable"}"/>
  </option>
  <size memory="20M"/>
  <asset>{asset}</asset>
  <worldbody>
    <body name="object">
      <freejoint name="object"/>
      {_inertial(system.obj_body)}
      {xml["object"]}
    </body>
    {e1}
    {e2}
  </worldbody>
  <contact>{pairs}</contact>
</mujoco>
"""
