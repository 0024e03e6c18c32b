"""What the 3-D viewer draws of a URDF arm: its links' visual geometry, posed by the chain.

:func:`arm_drawing` reads the ``<visual>`` elements of every link on the chain of a
:class:`~casroll.arms.urdf.URDFArm` (root to tip) and returns an :class:`ArmDrawing`:

* the shapes: ``box`` (size), ``cylinder`` (radius, length; along the link's visual
  ``z``), ``sphere`` (radius), each with its ``<origin>`` in the link's frame; a
  ``<mesh>`` whose file can be read (a path relative to the URDF, or ``file://``; STL,
  binary or ASCII, or Wavefront OBJ) as the box bounding its vertices (times its
  ``scale``); any other mesh (``package://`` paths, COLLADA ``.dae``, a missing file) is
  skipped, with a note (:attr:`ArmDrawing.notes`, logged once by the viewer);
* the links' frames as small axis triads, drawn for every link (so an arm whose URDF
  has no usable visual geometry is still seen, as its chain of frames), and the links
  in world axes at joint angles ``theta`` by :meth:`ArmDrawing.link_poses`: the chain's
  joint origins and axes (the parsed chain of
  :meth:`~casroll.arms.urdf.URDFArm.definition`) composed in numpy from the arm's base
  pose, independently of adam's forward kinematics, which ``tests/test_viewer_arms.py``
  holds them to.
"""

from __future__ import annotations

import logging
import math
import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.model.rigid import rot_rpy

__all__ = ["ArmDrawing", "Shape", "arm_drawing", "mesh_bounds"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Shape:
    """One visual of a link: ``kind`` (``box``, ``cylinder``, ``sphere``), its
    ``size`` (box: 3 edge lengths; cylinder: radius, length; sphere: radius) and its
    pose in the link's frame (4 x 4, ``origin``); ``source`` says where it came from
    (``"box"``, ``"mesh bounds of NAME"``)."""

    link: str
    kind: str
    size: tuple[float, ...]
    origin: np.ndarray
    source: str


@dataclass(frozen=True)
class ArmDrawing:
    """The drawing of one arm (module docstring): its links root to tip, their shapes,
    the notes on what was skipped, and the chain to pose them."""

    name: str
    links: tuple[str, ...]
    shapes: tuple[Shape, ...]
    notes: tuple[str, ...]
    joints: tuple[dict, ...]
    base: np.ndarray
    n: int

    def link_poses(self, theta) -> dict[str, np.ndarray]:
        """``{link: 4 x 4 pose in the world}`` at joint angles ``theta`` (the arm's
        coordinates, moving joints in chain order)."""
        theta = np.asarray(theta, dtype=float).ravel()
        if theta.size != self.n:
            raise ValueError(f"arm {self.name}: {self.n} joint angles expected, got {theta.size}")
        out = {self.links[0]: self.base.copy()}
        k = 0
        for j in self.joints:
            T = out[j["parent"]] @ _origin(j["origin"])
            if j["type"] in ("revolute", "continuous"):
                T = T @ _homogeneous(_axis_angle(np.asarray(j["axis"], float), theta[k]))
                k += 1
            elif j["type"] != "fixed":  # pragma: no cover - refused by the chain's parser
                raise ValueError(f"arm {self.name}: cannot draw a {j['type']} joint")
            out[j["child"]] = T
        return out


def _homogeneous(R: np.ndarray, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _rpy(rpy) -> np.ndarray:
    return np.array(rot_rpy(ca.DM(np.asarray(rpy, float))))


def _origin(xyz_rpy) -> np.ndarray:
    v = [float(a) for a in xyz_rpy]
    return _homogeneous(_rpy(v[3:]), v[:3])


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _floats(text: str | None, n: int, default: str) -> list[float]:
    parts = (text if text is not None else default).split()
    vals = [float(p) for p in parts]
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"expected {n} finite numbers, got {text!r}")
    return vals


def mesh_bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` corners of the box bounding a mesh file's vertices (STL binary
    or ASCII, OBJ). ``ValueError`` for another format or an unreadable file."""
    suffix = path.suffix.lower()
    data = path.read_bytes()
    if suffix == ".stl":
        if data[:5] == b"solid" and b"facet" in data[:1000]:
            pts = [
                [float(v) for v in line.split()[1:4]]
                for line in data.decode(errors="replace").splitlines()
                if line.strip().startswith("vertex")
            ]
            V = np.array(pts, dtype=float)
        else:
            if len(data) < 84:
                raise ValueError(f"{path}: too short for a binary STL")
            (n,) = struct.unpack_from("<I", data, 80)
            if len(data) < 84 + 50 * n:
                raise ValueError(f"{path}: {n} triangles announced, the file is shorter")
            rec = np.frombuffer(data, dtype=np.uint8, count=50 * n, offset=84).reshape(n, 50)
            V = rec[:, 12:48].copy().view("<f4").reshape(-1, 3).astype(float)
    elif suffix == ".obj":
        pts = [
            [float(v) for v in line.split()[1:4]]
            for line in data.decode(errors="replace").splitlines()
            if line.startswith("v ")
        ]
        V = np.array(pts, dtype=float)
    else:
        raise ValueError(f"{path}: only STL and OBJ meshes are read (not {suffix or 'no suffix'})")
    if V.size == 0 or not np.all(np.isfinite(V)):
        raise ValueError(f"{path}: no finite vertices")
    return V.min(axis=0), V.max(axis=0)


def _mesh_shape(link: str, geom: ET.Element, origin: np.ndarray, urdf: Path):
    """A mesh visual as the box bounding its vertices, or ``(None, note)``."""
    fname = geom.get("filename", "")
    if fname.startswith("file://"):
        path = Path(fname[len("file://") :])
    elif "://" in fname:
        return None, f"link {link!r}: mesh {fname!r} not drawn (a {fname.split(':')[0]}:// path)"
    else:
        path = (urdf.parent / fname) if fname else Path()
    try:
        lo, hi = mesh_bounds(path)
        scale = np.array(_floats(geom.get("scale"), 3, "1 1 1"))
    except (OSError, ValueError) as err:
        return None, f"link {link!r}: mesh {fname!r} not drawn ({err})"
    a, b = np.sort(np.vstack([lo * scale, hi * scale]), axis=0)
    centre = _homogeneous(np.eye(3), 0.5 * (a + b))
    size = tuple(float(v) for v in np.maximum(b - a, 1e-6))
    return Shape(link, "box", size, origin @ centre, f"mesh bounds of {fname}"), None


def _shapes(link_el: ET.Element, urdf: Path) -> tuple[list[Shape], list[str]]:
    link = link_el.get("name")
    shapes, notes = [], []
    for vis in link_el.findall("visual"):
        o = vis.find("origin")
        try:
            xyz = _floats(None if o is None else o.get("xyz"), 3, "0 0 0")
            rpy = _floats(None if o is None else o.get("rpy"), 3, "0 0 0")
        except ValueError as err:
            notes.append(f"link {link!r}: a visual's origin not drawn ({err})")
            continue
        origin = _origin([*xyz, *rpy])
        geom = vis.find("geometry")
        el = None if geom is None else next(iter(geom), None)
        if el is None:
            notes.append(f"link {link!r}: a visual without geometry")
            continue
        try:
            if el.tag == "box":
                size = _floats(el.get("size"), 3, "")
                shapes.append(Shape(link, "box", tuple(size), origin, "box"))
            elif el.tag == "cylinder":
                r, length = float(el.get("radius")), float(el.get("length"))
                shapes.append(Shape(link, "cylinder", (r, length), origin, "cylinder"))
            elif el.tag == "sphere":
                shapes.append(Shape(link, "sphere", (float(el.get("radius")),), origin, "sphere"))
            elif el.tag == "mesh":
                shape, note = _mesh_shape(link, el, origin, urdf)
                shapes += [shape] if shape is not None else []
                notes += [note] if note is not None else []
            else:
                notes.append(f"link {link!r}: visual geometry <{el.tag}> not drawn")
        except (TypeError, ValueError) as err:
            notes.append(f"link {link!r}: visual <{el.tag}> not drawn ({err})")
    bad = [s for s in shapes if not all(math.isfinite(v) and v > 0 for v in s.size)]
    for s in bad:
        notes.append(f"link {link!r}: a {s.kind} of size {s.size} not drawn (sizes must be > 0)")
    return [s for s in shapes if s not in bad], notes


def arm_drawing(arm) -> ArmDrawing | None:
    """The :class:`ArmDrawing` of a URDF arm (anything with ``definition()["kind"] ==
    "URDFArm"``), else None (a free effector or a closed-form arm: nothing to draw)."""
    try:
        d = arm.definition()
    except AttributeError:
        return None
    if d.get("kind") != "URDFArm":
        return None
    joints = tuple(dict(j, name=n) for n, j in d["joints"].items())
    links = (d["root"], *(j["child"] for j in joints))
    urdf = Path(arm.urdf)
    shapes: list[Shape] = []
    notes: list[str] = []
    try:
        robot = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as err:  # read once already by the arm
        notes.append(f"{urdf}: visuals not read ({err})")
        robot = None
    if robot is not None:
        by_name = {lk.get("name"): lk for lk in robot.findall("link")}
        for link in links:
            if link in by_name:
                s, nt = _shapes(by_name[link], urdf)
                shapes += s
                notes += nt
    if not shapes:
        notes.append(f"arm {d['name']}: no drawable visual geometry: drawn as its link frames")
    base = _origin([*d["base_position"], *d["base_rpy"]])
    n = sum(j["type"] in ("revolute", "continuous") for j in joints)
    return ArmDrawing(d["name"], links, tuple(shapes), tuple(notes), joints, base, n)
