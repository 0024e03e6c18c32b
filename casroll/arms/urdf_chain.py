"""Reading a URDF for :class:`~casroll.arms.urdf.URDFArm`: the chain from ``root`` to ``tip``.

:func:`parse_chain` validates the file (missing, malformed, unknown links, prismatic joints
on the chain, fewer than 6 revolute joints: :class:`URDFError` naming the file, the frame or
the joint) and writes the reduced URDF adam is given: the chain's links (inertials only) and
joints, the payload and the effector frame. :func:`data_file` finds the URDFs shipped in
``casroll/data/urdf``.
"""

from __future__ import annotations

import copy
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

__all__ = ["URDFError", "data_file", "joint_origin", "parse_chain"]

_DATA = Path(__file__).resolve().parent.parent / "data" / "urdf"


class URDFError(ValueError):
    """A URDF file, frame or chain cannot be used; the message names it."""


def data_file(name: str) -> Path:
    """A URDF shipped with casroll (``casroll/data/urdf``, licences beside them)."""
    p = _DATA / name
    if not p.is_file():
        avail = sorted(f.name for f in _DATA.glob("*.urdf"))
        raise URDFError(f"no shipped URDF {name!r}; shipped: {', '.join(avail)}")
    return p


def _floats(text: str | None, n: int, where: str) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    try:
        v = np.array([float(t) for t in text.split()])
    except ValueError:
        raise URDFError(f"{where}: not {n} numbers: {text!r}") from None
    if v.shape != (n,):
        raise URDFError(f"{where}: expected {n} numbers, got {text!r}")
    return v


def _origin(el, where):
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.zeros(3), np.zeros(3)
    return _floats(o.get("xyz"), 3, where), _floats(o.get("rpy"), 3, where)


def joint_origin(el, where):
    """``(xyz, rpy)`` of an element's ``<origin>`` (zeros when absent)."""
    return _origin(el, where)


def parse_chain(arm) -> dict:
    """Parse ``arm.urdf`` for the chain ``arm.root -> arm.tip`` (a :class:`URDFArm`'s
    fields): ``{"joints": names, "info": (name, lower, upper, effort) per joint, "reduced":
    the reduced URDF text, "frame": the effector link's name}``."""
    path = arm.urdf
    if not path.is_file():
        raise URDFError(f"URDF file {path} does not exist")
    try:
        tree = ET.parse(path)
    except ET.ParseError as err:
        raise URDFError(f"URDF file {path} is not valid XML: {err}") from None
    robot = tree.getroot()
    if robot.tag != "robot":
        raise URDFError(f"URDF file {path}: the root element is <{robot.tag}>, not <robot>")
    links = {lk.get("name"): lk for lk in robot.findall("link")}
    joints = robot.findall("joint")
    for frame in (arm.root, arm.tip):
        if frame not in links:
            raise URDFError(
                f"URDF file {path} has no link {frame!r}; links: {', '.join(sorted(links))}"
            )
    parent_joint = {}
    for j in joints:
        c, p = j.find("child"), j.find("parent")
        if c is None or p is None:
            raise URDFError(f"URDF file {path}: joint {j.get('name')!r} lacks parent/child")
        parent_joint[c.get("link")] = j
    chain, link = [], arm.tip
    while link != arm.root:
        j = parent_joint.get(link)
        if j is None:
            raise URDFError(
                f"URDF file {path}: link {arm.tip!r} is not below {arm.root!r} "
                f"(no chain from {arm.root!r} to {arm.tip!r})"
            )
        chain.append(j)
        link = j.find("parent").get("link")
    chain.reverse()
    moving, info = [], []
    for j in chain:
        kind = j.get("type")
        if kind in ("revolute", "continuous"):
            moving.append(j.get("name"))
            lim = j.find("limit")
            lo = (
                -math.inf
                if kind == "continuous" or lim is None
                else float(lim.get("lower", "-inf"))
            )
            hi = math.inf if kind == "continuous" or lim is None else float(lim.get("upper", "inf"))
            effort = None if lim is None or lim.get("effort") is None else float(lim.get("effort"))
            info.append((j.get("name"), lo, hi, effort))
        elif kind != "fixed":
            raise URDFError(
                f"URDF file {path}: joint {j.get('name')!r} on the chain {arm.root!r} -> "
                f"{arm.tip!r} is {kind}; only revolute, continuous and fixed joints are "
                f"supported (adam-robotics 0.5 mishandles prismatic joints)"
            )
    if len(moving) < 6:
        raise URDFError(
            f"URDF file {path}: the chain {arm.root!r} -> {arm.tip!r} has {len(moving)} "
            f"revolute joints ({', '.join(moving) or 'none'}): it cannot move its effector "
            f"in 6 DOF; the two-arm system needs at least 6"
        )
    if arm.joint_limits:
        names = [i[0] for i in info]
        for jn in arm.joint_limits:
            if jn not in names:
                raise URDFError(f"joint_limits: no joint {jn!r} on the chain; joints: {names}")
        info = [(n, *(arm.joint_limits.get(n, (lo, hi))), e) for n, lo, hi, e in info]
    # The reduced URDF: the chain's links and joints, payload and effector frame.
    keep = {arm.root} | {j.find("child").get("link") for j in chain}
    out = ET.Element("robot", {"name": robot.get("name", "robot")})
    for ln in [arm.root] + [j.find("child").get("link") for j in chain]:
        out.append(_strip_link(links[ln]))
    for j in chain:
        out.append(_strip_joint(j))
    eff = f"{arm.name}_effector"
    if eff in keep:  # pragma: no cover - name collision
        raise URDFError(f"URDF file {path} already has a link {eff!r}")
    el = ET.SubElement(out, "link", {"name": eff})
    if arm.payload is not None:
        b = arm.payload
        inert = ET.SubElement(el, "inertial")
        ET.SubElement(inert, "origin", {"xyz": " ".join(map(repr, b.com)), "rpy": "0 0 0"})
        ET.SubElement(inert, "mass", {"value": repr(b.mass)})
        I = b.inertia
        ET.SubElement(
            inert,
            "inertia",
            {
                "ixx": repr(I[0][0]),
                "ixy": repr(I[0][1]),
                "ixz": repr(I[0][2]),
                "iyy": repr(I[1][1]),
                "iyz": repr(I[1][2]),
                "izz": repr(I[2][2]),
            },
        )
    fj = ET.SubElement(out, "joint", {"name": f"{eff}_joint", "type": "fixed"})
    ET.SubElement(fj, "parent", {"link": arm.tip})
    ET.SubElement(fj, "child", {"link": eff})
    ET.SubElement(
        fj,
        "origin",
        {
            "xyz": " ".join(map(repr, arm.effector_xyz)),
            "rpy": " ".join(map(repr, arm.effector_rpy)),
        },
    )
    return {
        "joints": tuple(moving),
        "info": tuple(info),
        "reduced": ET.tostring(out, encoding="unicode"),
        "frame": eff,
    }


def _strip_link(link: ET.Element) -> ET.Element:
    """A copy of a URDF link with its inertial only (no visual or collision meshes)."""
    out = ET.Element("link", {"name": link.get("name")})
    inert = link.find("inertial")
    if inert is not None:
        m = inert.find("mass")
        if m is not None and float(m.get("value", "0")) > 0:
            out.append(inert)
    return out


def _strip_joint(joint: ET.Element) -> ET.Element:
    """A copy of a URDF joint whose ``<dynamics>`` keeps only the standard ``damping`` and
    ``friction`` (the Panda's extra ``D``, ``K``, ``mu_coulomb``, ``mu_viscous`` made
    adam's parser print one warning line per joint and attribute)."""
    out = copy.deepcopy(joint)
    for dyn in out.findall("dynamics"):
        for key in [k for k in dyn.attrib if k not in ("damping", "friction")]:
            del dyn.attrib[key]
    return out
