"""Reading a URDF for :class:`~casroll.arms.urdf.URDFArm`: the chain from ``root`` to ``tip``.

:func:`parse_chain` validates the file and writes the reduced URDF adam is given: the
chain's links (inertials only) and joints, the payload and the effector frame. Bad input
is a :class:`URDFError` naming the file, the link or the joint and the fix: a missing or
malformed file; an unknown root or tip; a joint naming a parent link the file does not
declare, a link with two parents, a loop; a prismatic joint on the chain; fewer than 6
revolute joints; a joint limit that is not a number, NaN, or with ``lower >= upper``
(also in ``joint_limits``); a negative or NaN effort; a non-finite ``<origin>``; and on
every link of the chain an ``<inertial>`` whose mass is not a positive finite number
(``0`` with zero inertia is a massless frame, dropped) or whose inertia fails the rule of
:func:`casroll.model.rigid.check_inertia` (symmetric positive definite, principal moments
satisfying the triangle inequality). Links off the chain are not modelled and not read;
those that carry mass are named, with their total mass, in one warning per model (logger
``casroll.arms.urdf_chain``). The parsed chain (``"content"``: joints, origins, axes,
effective limits, inertials, and its SHA-256) is what the arm's identity is made of, not
the file's path.
:func:`data_file` finds the URDFs shipped in ``casroll/data/urdf``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from casroll.model.rigid import check_inertia

__all__ = ["URDFError", "data_file", "joint_origin", "parse_chain"]

log = logging.getLogger(__name__)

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
    if not np.all(np.isfinite(v)):
        raise URDFError(f"{where}: every number must be finite, got {text!r}")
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
    """Parse ``arm.urdf`` for the chain ``arm.root -> arm.tip`` (fields of a
    :class:`~casroll.arms.urdf.URDFArm`): ``{"joints": names, "info": (name, lower, upper,
    effort) per joint, "reduced": the reduced URDF text, "frame": the effector link's
    name}``."""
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
    for tag, elements in (("link", robot.findall("link")), ("joint", joints)):
        names = [el.get("name") for el in elements]
        twice = sorted({n for n in names if names.count(n) > 1}, key=str)
        if twice:  # a dict would keep the last silently; URDF names are unique
            raise URDFError(
                f"URDF file {path}: {len(twice)} {tag} name(s) declared more than once: "
                f"{', '.join(map(repr, twice))}; each <{tag} name=...> must be unique: "
                f"remove or rename the copies"
            )
    for frame in (arm.root, arm.tip):
        if frame not in links:
            raise URDFError(
                f"URDF file {path} has no link {frame!r}; links: {', '.join(sorted(links))}"
            )
    parent_joint: dict = {}
    for j in joints:
        c, p = j.find("child"), j.find("parent")
        if c is None or p is None or c.get("link") is None or p.get("link") is None:
            raise URDFError(
                f"URDF file {path}: joint {j.get('name')!r} lacks parent/child "
                f"(<parent link=...> and <child link=...>)"
            )
        child = c.get("link")
        if child in parent_joint:
            raise URDFError(
                f"URDF file {path}: link {child!r} is the child of two joints "
                f"({parent_joint[child].get('name')!r}, {j.get('name')!r}); a URDF is a tree, "
                f"each link has at most one parent joint: remove or rename one"
            )
        parent_joint[child] = j
    chain, link, seen = [], arm.tip, set()
    while link != arm.root:
        j = parent_joint.get(link)
        if j is None:
            raise URDFError(
                f"URDF file {path}: link {arm.tip!r} is not below {arm.root!r} "
                f"(no chain from {arm.root!r} to {arm.tip!r})"
            )
        seen.add(link)
        chain.append(j)
        link = j.find("parent").get("link")
        if link not in links:
            raise URDFError(
                f"URDF file {path}: joint {j.get('name')!r} names the parent link {link!r}, "
                f"which the file does not declare; add <link name={link!r}> or fix the "
                f"joint's <parent link=...> (links: {', '.join(sorted(links))})"
            )
        if link in seen:
            raise URDFError(
                f"URDF file {path}: the joints above {arm.tip!r} form a loop through link "
                f"{link!r} and never reach {arm.root!r}; a URDF is a tree: fix the joints' "
                f"<parent>/<child>"
            )
    chain.reverse()
    moving, info = [], []
    for j in chain:
        kind = j.get("type")
        joint_origin(j, f"URDF file {path}: joint {j.get('name')!r} <origin>")
        if kind in ("revolute", "continuous"):
            moving.append(j.get("name"))
            info.append((j.get("name"), *_limits(j, kind, path)))
        elif kind != "fixed":
            why = (
                "adam-robotics 0.5 mishandles prismatic joints"
                if kind == "prismatic"
                else "an arm is a fixed-base chain of 1-DOF joints; a floating or planar "
                "joint belongs below a mobile base: start the chain (root) after it"
                if kind in ("floating", "planar")
                else "it is not a URDF joint type"
            )
            raise URDFError(
                f"URDF file {path}: joint {j.get('name')!r} on the chain {arm.root!r} -> "
                f"{arm.tip!r} is {kind}; only revolute, continuous and fixed joints are "
                f"supported ({why})"
            )
    if len(moving) < 6:
        raise URDFError(
            f"URDF file {path}: the chain {arm.root!r} -> {arm.tip!r} has {len(moving)} "
            f"revolute joints ({', '.join(moving) or 'none'}): it cannot move its effector "
            f"in 6 DOF; the two-arm system needs at least 6"
        )
    names = [i[0] for i in info]
    given = {}
    for jn, val in (arm.joint_limits or {}).items():
        if jn not in names:
            raise URDFError(f"joint_limits: no joint {jn!r} on the chain; joints: {names}")
        given[jn] = _ordered(val, f"URDFArm {arm.name}: joint_limits[{jn!r}]", jn, path)
    info = [
        (n, *given[n], e)
        if n in given
        else (n, *_ordered((lo, hi), f"URDF file {path}: joint {n!r} <limit>", n, path), e)
        for n, lo, hi, e in info
    ]
    # The reduced URDF: the chain's links and joints, payload and effector frame.
    keep = {arm.root} | {j.find("child").get("link") for j in chain}
    out = ET.Element("robot", {"name": robot.get("name", "robot")})
    for ln in [arm.root] + [j.find("child").get("link") for j in chain]:
        out.append(_strip_link(links[ln], path))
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
    content = _chain_content(path, chain, info, [links[ln] for ln in sorted(keep)])
    _warn_dropped(path, arm, robot, keep, content["sha256"])
    return {
        "joints": tuple(moving),
        "info": tuple(info),
        "reduced": ET.tostring(out, encoding="unicode"),
        "frame": eff,
        "content": content,
    }


def _num(x: float) -> float | str:
    """A number for a JSON definition: ``-0.0`` as ``0.0``, infinities as strings."""
    x = float(x)
    return x + 0.0 if math.isfinite(x) else ("inf" if x > 0 else "-inf")


def _chain_content(path, chain: list, info: list, links: list) -> dict:
    """What the chain is made of, parsed (independent of the file's path, layout, comments
    and number spelling): every joint's type, parent, child, origin, axis and (effective)
    limits, every link's inertial, and the SHA-256 of that content (key ``sha256``)."""
    limits = {n: (lo, hi, e) for n, lo, hi, e in info}
    joints = {}
    for j in chain:
        name = j.get("name")
        xyz, rpy = joint_origin(j, f"URDF file {path}: joint {name!r} <origin>")
        d = {
            "type": j.get("type"),
            "parent": j.find("parent").get("link"),
            "child": j.find("child").get("link"),
            "origin": [_num(v) for v in (*xyz, *rpy)],
        }
        if name in limits:
            ax = j.find("axis")
            axis = _floats(
                "1 0 0" if ax is None else ax.get("xyz", "1 0 0"),
                3,
                f"URDF file {path}: joint {name!r} <axis xyz>",
            )
            if not np.linalg.norm(axis) > 0:
                raise URDFError(
                    f"URDF file {path}: joint {name!r} has the zero <axis xyz=...>; give "
                    f"the joint's rotation axis (a nonzero vector, e.g. '0 0 1')"
                )
            lo, hi, e = limits[name]
            d["axis"] = [_num(v) for v in axis]
            d["limit"] = [_num(lo), _num(hi), None if e is None else _num(e)]
        joints[name] = d
    masses = {}
    for link in links:
        inert = link.find("inertial")
        m_el = None if inert is None else inert.find("mass")
        m = 0.0 if m_el is None else float(m_el.get("value"))
        if m == 0:  # a massless frame (checked by _strip_link)
            masses[link.get("name")] = "massless"
            continue
        xyz, rpy = joint_origin(inert, "inertial")
        i_el = inert.find("inertia")
        masses[link.get("name")] = {
            "mass": _num(m),
            "origin": [_num(v) for v in (*xyz, *rpy)],
            "inertia": [_num(float(i_el.get(k))) for k in _INERTIA_KEYS],
        }
    body = {"joints": joints, "links": masses}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return {**body, "sha256": hashlib.sha256(text.encode()).hexdigest()}


#: The (file, root, tip, content) whose dropped links were already reported.
_REPORTED: set = set()


def _warn_dropped(path, arm, robot: ET.Element, keep: set, sha: str) -> None:
    """Log a warning, once per model, naming the links off the chain that carry mass (they
    are not modelled) and their total mass."""
    key = (str(path), arm.root, arm.tip, sha)
    if key in _REPORTED:
        return
    _REPORTED.add(key)
    dropped = []
    for link in robot.findall("link"):
        if link.get("name") in keep:
            continue
        m_el = link.find("inertial/mass")
        try:
            m = float(m_el.get("value")) if m_el is not None else 0.0
        except (TypeError, ValueError):
            m = math.nan  # off the chain: not read, but still reported
        if m != 0:
            dropped.append((link.get("name"), m))
    if dropped:
        total = sum(m for _, m in dropped)
        names = ", ".join(f"{n} ({m:g} kg)" for n, m in dropped)
        log.warning(
            "URDF file %s: %d link(s) off the chain %r -> %r carry mass and are not "
            "modelled: %s, %g kg in all; to carry them, give their mass as the arm's "
            "payload (URDFArm(payload=...), [model.armK.payload])",
            path,
            len(dropped),
            arm.root,
            arm.tip,
            names,
            total,
        )


def _limits(joint: ET.Element, kind: str, path) -> tuple[float, float, float | None]:
    """``(lower, upper, effort)`` of a revolute or continuous joint (``-inf, inf`` when
    continuous or not given; effort ``None`` when not given), checked to be numbers, the
    effort finite and ``>= 0``."""
    name = joint.get("name")
    where = f"URDF file {path}: joint {name!r}"
    lim = joint.find("limit")
    if lim is None:
        return -math.inf, math.inf, None
    vals = {}
    for key in ("lower", "upper", "effort"):
        text = lim.get(key)
        if text is None:
            vals[key] = None
            continue
        try:
            vals[key] = float(text)
        except ValueError:
            raise URDFError(
                f"{where}: <limit {key}={text!r}> is not a number; give it in "
                f"{'N m' if key == 'effort' else 'rad'}"
            ) from None
    effort = vals["effort"]
    if effort is not None and not (math.isfinite(effort) and effort >= 0):
        raise URDFError(
            f"{where}: <limit effort={effort!r}> must be a finite torque limit >= 0 [N m]; "
            f"fix it in the joint's <limit>"
        )
    if kind == "continuous":
        return -math.inf, math.inf, effort
    lo = -math.inf if vals["lower"] is None else vals["lower"]
    hi = math.inf if vals["upper"] is None else vals["upper"]
    return lo, hi, effort  # their order is checked after joint_limits (which may fix it)


def _ordered(val, where: str, name: str, path=None) -> tuple[float, float]:
    """A joint's ``(lower, upper)`` [rad]: two numbers, not NaN, ``lower < upper``."""
    try:
        lo, hi = (float(x) for x in val)
    except (TypeError, ValueError):
        raise URDFError(f"{where}: need (lower, upper) in rad, got {val!r}") from None
    if math.isnan(lo) or math.isnan(hi):
        raise URDFError(f"{where}: the limits must be numbers, got ({lo!r}, {hi!r}) rad")
    if not lo < hi:
        what = "equals" if lo == hi else "is above"
        raise URDFError(
            f"{where}: the lower limit {lo:g} rad {what} the upper limit {hi:g} rad, so joint "
            f"{name!r} cannot move; give lower < upper (swap them if reversed), or "
            f"URDFArm(joint_limits={{{name!r}: (lower, upper)}}) to override the file"
        )
    return lo, hi


_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _strip_link(link: ET.Element, path="URDF") -> ET.Element:
    """A copy of a URDF link with its inertial only (no visual or collision meshes), the
    inertial checked (module docstring); a massless link (mass 0 and zero inertia) gets
    none."""
    name = link.get("name")
    out = ET.Element("link", {"name": name})
    inert = link.find("inertial")
    if inert is None:
        return out
    where = f"URDF file {path}: link {name!r}"
    joint_origin(inert, f"{where}: <inertial> <origin>")
    m_el, i_el = inert.find("mass"), inert.find("inertia")
    if m_el is None or m_el.get("value") is None:
        raise URDFError(
            f"{where}: <inertial> has no <mass value=...>; give the link's mass [kg] (or "
            f"drop the <inertial> of a massless frame)"
        )
    try:
        m = float(m_el.get("value"))
    except ValueError:
        text = m_el.get("value")
        raise URDFError(f"{where}: <mass value={text!r}> is not a number [kg]") from None
    if not (math.isfinite(m) and m >= 0):
        raise URDFError(
            f"{where}: mass {m!r} kg must be a positive finite number (a massless frame: 0 "
            f"with zero inertia); fix the link's <mass value=...>"
        )
    missing = [k for k in _INERTIA_KEYS if i_el is None or i_el.get(k) is None]
    if missing:
        raise URDFError(
            f"{where}: <inertial> needs <inertia ixx= ixy= ixz= iyy= iyz= izz=> [kg m^2]; "
            f"missing: {', '.join(missing)}"
        )
    try:
        ixx, ixy, ixz, iyy, iyz, izz = (float(i_el.get(k)) for k in _INERTIA_KEYS)
    except ValueError:
        raise URDFError(
            f"{where}: <inertia> entries must be numbers, got {dict(i_el.attrib)!r}"
        ) from None
    inertia = ((ixx, ixy, ixz), (ixy, iyy, iyz), (ixz, iyz, izz))
    if m == 0:
        if any(x != 0 for x in (ixx, ixy, ixz, iyy, iyz, izz)):
            raise URDFError(
                f"{where}: mass 0 with a nonzero <inertia> (the inertia is the mass's second "
                f"moment, so a massless link has none); give the link's mass, or zero inertia"
            )
        return out
    try:
        check_inertia(
            inertia,
            f"{where}: <inertia> (about its centre of mass [kg m^2])",
            "fix the link's <inertial> (a CAD export's units or axes?)",
            given=" ".join(f"{k}={i_el.get(k)}" for k in _INERTIA_KEYS),
        )
    except ValueError as err:
        raise URDFError(str(err)) from None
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
