"""A self-contained 3-D HTML animation of a run or a plan (optional extra ``casroll[viewer]``).

:func:`write_html` draws, with meshcat's three.js viewer:

* the object and both effector surfaces (triangle meshes sampled from their charts; the
  effectors as patches around their contact loci), moving with their recorded poses;
* the contact points and their loci: the whole locus on each body drawn in that body's
  frame (so it moves with the body), the object's path in the world;
* the contact force of each arm on the object as an arrow ending at the contact point
  (length proportional to the force; the largest is ``arrow_length``);
* a URDF arm's links (:mod:`casroll.show.arm_geometry`): their visual boxes, cylinders
  and spheres (readable STL/OBJ meshes as their bounding boxes; other meshes skipped with
  a logged note) and every link's frame as a small triad, posed by the chain at the run's
  joint angles.

The file is laid out like meshcat's own ``Visualizer.static_html()`` -- meshcat's viewer
script inlined and the scene as base64 msgpack commands (``set_object``,
``set_transform``, ``set_property``, ``set_animation``) -- but built without starting
meshcat's server, and the commands are decoded and applied in order (static_html fetches
each from a ``data:`` URL, in no guaranteed order). Nothing is fetched when it is opened.
"""

from __future__ import annotations

import base64
import logging
import math
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.base.extras import require
from casroll.base.files import atomic_write
from casroll.io.recording import Recording
from casroll.model.geometry import Surface
from casroll.model.rigid import rot_rpy
from casroll.model.system import TwoArmSystem
from casroll.show.animate import surface_grid
from casroll.show.arm_geometry import arm_drawing

__all__ = ["require_meshcat", "scene_commands", "write_html"]

log = logging.getLogger(__name__)

_COLORS = {"object": 0xB0B0B0, "effector1": 0x1F77B4, "effector2": 0xFF7F0E}
_CONTACT_COLORS = (0x1F77B4, 0xFF7F0E)
_ARM_COLOR = 0x8C8C8C
#: Length [m] of the axis triad drawn at every link of a URDF arm.
LINK_TRIAD = 0.05

_TEMPLATE = """<!DOCTYPE html>
<html>
    <head> <meta charset=utf-8> <title>{title}</title> </head>
    <body>
        <div id="meshcat-pane">
        </div>
        <script>
            {mainminjs}
        </script>
        <script>
            var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
            var casroll_commands = [
{commands}
            ];
            // In order, synchronously: the animation must find the objects it moves.
            for (const c of casroll_commands) {{
                viewer.handle_command_bytearray(Uint8Array.from(atob(c), ch => ch.charCodeAt(0)));
            }}
        </script>
         <style>
            body {{margin: 0; }}
            #meshcat-pane {{
                width: 100vw;
                height: 100vh;
                overflow: hidden;
            }}
        </style>
        <script id="embedded-json"></script>
    </body>
</html>
"""


def require_meshcat():
    """meshcat, or :class:`~casroll.base.extras.MissingExtraError` naming casroll[viewer]."""
    return require("meshcat", "viewer", "the 3-D viewer (--viewer html)")


def _rot(phi) -> np.ndarray:
    return np.array(rot_rpy(ca.DM(np.asarray(phi, float))))


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _y_to(d: np.ndarray) -> np.ndarray:
    """A rotation taking the y axis to the unit vector ``d``."""
    y = np.array([0.0, 1.0, 0.0])
    v, c = np.cross(y, d), float(np.dot(y, d))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _patch(surface: Surface, uv: np.ndarray, margin: float, whole: bool):
    """Chart ranges to draw: the whole body (object) or a patch around the loci."""
    known = {
        "sphere": ((0.02, math.pi - 0.02), (0.0, 2 * math.pi)),
        "ellipsoid": ((0.02, math.pi - 0.02), (0.0, 2 * math.pi)),
        "torus": ((0.0, 2 * math.pi), (0.0, 2 * math.pi)),
    }
    if whole and surface.name in known:
        return known[surface.name]
    lo, hi = uv.min(0), uv.max(0)
    xu, xv = (np.array(a).T for a in surface.basis.map(len(uv))(uv[:, 0], uv[:, 1])[:2])
    mu = margin / max(np.linalg.norm(xu, axis=1).min(), 1e-9)
    mv = margin / max(np.linalg.norm(xv, axis=1).min(), 1e-9)
    (du, dv) = surface.domain or ((-np.inf, np.inf), (-np.inf, np.inf))
    u0, u1 = max(lo[0] - mu, du[0] + 1e-3), min(hi[0] + mu, du[1] - 1e-3)
    v0, v1 = max(lo[1] - mv, dv[0] + 1e-3), min(hi[1] + mv, dv[1] - 1e-3)
    if surface.name == "cylinder" and whole:
        u0, u1 = 0.0, 2 * math.pi
    return (u0, u1), (v0, v1)


def _mesh(g, surface: Surface, ranges, n: int):
    pts = surface_grid(surface, ranges, n).reshape(3, -1).T  # (n*n, 3), body frame
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return g.TriangularMeshGeometry(pts, faces)


def scene_commands(
    system: TwoArmSystem,
    rec: Recording,
    frames: int = 60,
    arrow_length: float = 0.15,
) -> list[dict]:
    """The meshcat commands (lowered dicts, in order) of the animated scene."""
    mc = require_meshcat()
    from meshcat import animation, commands
    from meshcat import geometry as g
    from meshcat.path import Path as MPath

    root = MPath(("meshcat", "casroll"))
    x, K = rec.x, rec.t.size
    X, LAM = system.layout.x, system.layout.lam
    position, rpy = x[:, X["X2"]], x[:, X["Phi2"]]  # the object's pose
    idx = np.unique(np.linspace(0, K - 1, max(2, int(frames))).round().astype(int))
    cmds: list = []

    def obj(path, geom, material=None, T=None):
        cmds.append(commands.SetObject(geom, material, root.append(path)))
        if T is not None:
            cmds.append(commands.SetTransform(T, root.append(path)))

    uv = {
        "effector1": x[:, X["U1"]],
        "object": np.vstack([x[:, X["U2"]], x[:, X["U4"]]]),
        "effector2": x[:, X["U3"]],
    }
    surf = {"object": system.obj, "effector1": system.effector1, "effector2": system.effector2}
    for name, s in surf.items():
        ranges = _patch(s, uv[name], 0.04 if name == "object" else 0.05, whole=name == "object")
        mat = g.MeshLambertMaterial(
            color=_COLORS[name], opacity=0.55 if name == "object" else 0.8, transparent=True
        )
        obj(f"{name}/surface", _mesh(g, s, ranges, 40 if name == "object" else 16), mat)
    # Loci in body frames (children of the bodies) and the object's path in the world.
    loci = (
        ("object/locus1", system.obj, x[:, X["U2"]], _CONTACT_COLORS[0]),
        ("object/locus2", system.obj, x[:, X["U4"]], _CONTACT_COLORS[1]),
        ("effector1/locus", system.effector1, x[:, X["U1"]], _CONTACT_COLORS[0]),
        ("effector2/locus", system.effector2, x[:, X["U3"]], _CONTACT_COLORS[1]),
    )
    for path, s, w, col in loci:
        pts = np.array(s.point.map(K)(w[:, 0], w[:, 1]))  # (3, K)
        obj(path, g.Line(g.PointsGeometry(pts), g.LineBasicMaterial(color=col, linewidth=3)))
        obj(f"{path}_points", g.PointsGeometry(pts), g.PointsMaterial(size=0.004, color=col))
    obj(
        "object_path",
        g.Line(g.PointsGeometry(position.T), g.LineBasicMaterial(color=0x000000)),
    )
    # Contact points and force arrows (unit length along y, scaled per frame).
    R2 = [_rot(rpy[k]) for k in range(K)]
    fw = np.zeros((K, 2, 3))
    pw = np.zeros((K, 2, 3))
    for c in range(2):
        u = x[:, X[f"U{2 * c + 2}"]]  # the contact point on the object: U2, U4
        force = rec.lam[:, LAM.indices([f"F{c + 1}{a}" for a in "xyz"])]  # contact frame
        po = np.array(system.obj.point.map(K)(u[:, 0], u[:, 1])).T
        fr = np.array(system.obj.frame.map(K)(u[:, 0], u[:, 1])).T.reshape(K, 3, 3)
        for k in range(K):
            pw[k, c] = position[k] + R2[k] @ po[k]
            fw[k, c] = R2[k] @ fr[k].T @ force[k]
        col = _CONTACT_COLORS[c]
        obj(f"contact{c + 1}", g.Sphere(0.006), g.MeshLambertMaterial(color=col))
        shaft = g.Cylinder(1.0, 0.0035)
        obj(
            f"force{c + 1}/shaft",
            shaft,
            g.MeshLambertMaterial(color=col),
            _pose(np.eye(3), [0, 0.5, 0]),
        )
    fmax = float(np.linalg.norm(fw, axis=2).max()) or 1.0
    # The bodies' frames: the effectors' by the arms' forward kinematics (a free
    # effector's coordinates are its pose; a joint arm's are its joint angles).
    p1, R1, p3, R3 = (np.array(v) for v in system.effector_poses.map(K)(x[:, X["q"]].T))

    def stack(R):  # (3, 3 K) of the map -> (K, 3, 3)
        return R.reshape(3, K, 3).transpose(1, 0, 2)

    frames = {
        "effector1": (stack(R1), p1.T),
        "object": (R2, position),
        "effector2": (stack(R3), p3.T),
    }
    arm_links = _arm_objects(system, x, obj, g)
    scale = arrow_length / fmax
    duration = max(rec.T, 1e-9)
    anim = animation.Animation(default_framerate=max(1, round((len(idx) - 1) / duration)))
    for i, k in enumerate(idx):

        def at(path, frame=i):
            return animation.AnimationFrameVisualizer(anim, root.append(path), frame)

        for name, (R, p) in frames.items():
            at(name).set_transform(_pose(R[k], p[k]))
        for path, poses in arm_links.items():
            at(path).set_transform(poses[k])
        for c in range(2):
            at(f"contact{c + 1}").set_transform(_pose(np.eye(3), pw[k, c]))
            f = fw[k, c]
            n = float(np.linalg.norm(f))
            d = f / n if n > 0 else np.array([0.0, 1.0, 0.0])
            a = at(f"force{c + 1}")
            a.set_transform(_pose(_y_to(d), pw[k, c] - scale * f))
            a.set_property("scale", "vector3", [1.0, max(scale * n, 1e-6), 1.0])
    # The scene centred on the object's mean position (meshcat's camera orbits the
    # origin); camera from the +x side, a little from -y and above (as the GIF's view).
    centre = position.mean(axis=0)
    cmds.insert(0, commands.SetTransform(_pose(np.eye(3), -centre), root))
    for hidden in ("Grid", "Axes"):
        cmds.append(commands.SetProperty("visible", False, MPath((hidden,))))
    cam = MPath(("Cameras", "default", "rotated", "<object>"))
    d = 0.25 + 0.5 * float(np.ptp(position, axis=0).max())
    view = np.array([0.88, -0.41, 0.21])  # world direction from the centre to the camera
    # meshcat's camera frame is three.js' (y up): world (x, y, z) = local (x, -z, y).
    cmds.append(commands.SetProperty("position", list(d * view[[0, 2, 1]] * [1, 1, -1]), cam))
    cmds.append(commands.SetAnimation(anim, play=True, repetitions=1000))
    del mc
    return [c.lower() for c in cmds]


def _link_path(arm: str, link: str) -> str:
    return f"{arm}/{link.replace('/', '_')}"


def _arm_objects(system, x, obj, g) -> dict[str, np.ndarray]:
    """Add the URDF arms' links (module docstring) to the scene; returns ``{path: (K, 4,
    4) link poses}`` for the animation."""
    X = system.layout.x
    out: dict[str, np.ndarray] = {}
    for k, arm in enumerate(system.arms, start=1):
        drawing = arm_drawing(arm)
        if drawing is None:
            continue
        for note in drawing.notes:
            log.info("viewer: %s", note)
        theta = x[:, X[f"arm{k}"]]
        poses = [drawing.link_poses(th) for th in theta]
        mat = g.MeshLambertMaterial(color=_ARM_COLOR, opacity=0.9, transparent=True)
        for link in drawing.links:
            path = _link_path(f"arm{k}", link)
            out[path] = np.array([P[link] for P in poses])
            obj(f"{path}/frame", g.triad(LINK_TRIAD), None)
        for i, s in enumerate(drawing.shapes):
            if s.kind == "box":
                geom, T = g.Box(list(s.size)), s.origin
            elif s.kind == "sphere":
                geom, T = g.Sphere(s.size[0]), s.origin
            else:  # a URDF cylinder is along z, meshcat's along y
                R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # y -> z
                geom, T = g.Cylinder(s.size[1], s.size[0]), s.origin @ _pose(R, np.zeros(3))
            obj(f"{_link_path(f'arm{k}', s.link)}/shape{i}", geom, mat, T)
    return out


def write_html(
    system: TwoArmSystem,
    rec: Recording,
    path,
    frames: int = 60,
    title: str = "casroll",
    arrow_length: float = 0.15,
) -> Path:
    """Write the animation (module docstring) to ``path`` (.html) atomically."""
    require_meshcat()
    import umsgpack
    from meshcat.servers.zmqserver import VIEWER_ROOT

    cmds = scene_commands(system, rec, frames, arrow_length)
    js = (Path(VIEWER_ROOT) / "main.min.js").read_text()
    blobs = ",\n".join(f'"{base64.b64encode(umsgpack.packb(c)).decode()}"' for c in cmds)
    html = _TEMPLATE.format(title=title, mainminjs=js, commands=blobs)
    path = Path(path).with_suffix(".html")
    atomic_write(path, lambda tmp: Path(tmp).write_text(html))
    log.info("wrote 3-D viewer %s (%d frames, %.2g MB)", path, frames, len(html) / 1e6)
    return path
