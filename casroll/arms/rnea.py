"""A serial chain's inverse dynamics by the recursive Newton-Euler algorithm, in CasADi SX.

:func:`read_chain` reads a chain from URDF text (the reduced URDF
:func:`casroll.arms.urdf_chain.parse_chain` writes: the links and joints from the root to
the effector frame, the payload on it) into one :class:`ChainLink` per revolute or
continuous joint: the joint's fixed placement in the previous moving link's frame (the
fixed joints before it composed in), its unit axis, and the mass properties of every body
that moves with it (its link, the fixed links after it, the payload) lumped into one
inertia about one centre of mass. Bodies before the first moving joint never move and are
left out.

:func:`rnea` is ``tau = M(theta) theta'' + C(theta, theta') theta' + G(theta)`` as SX in
O(n): velocities and accelerations outward in each link's own frame, with the base
accelerating at ``-g`` for gravity, and each subtree's wrench inward, ``tau_i = a_i . n_i``.
It never forms the mass matrix, so a law that needs ``tau`` for a known ``theta''`` (the
twist form of :mod:`casroll.control.law`) costs a few hundred operations per arm instead
of the ~1.9k of a composite-rigid-body ``M`` and a separate bias. Rotations about a
coordinate axis are written in closed form (``cos``, ``sin`` where they belong, no
Rodrigues terms that cancel).

Checked (``tests/test_urdf_rnea.py``) against adam's ``M theta'' + h`` and the numpy
reference there to 1e-12.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Chain", "ChainLink", "kinematics", "read_chain", "rnea"]


@dataclass(frozen=True, eq=False)
class ChainLink:
    """One moving link of a serial chain (all in the frame of the previous moving link,
    or of the root for the first, and the link's own frame after its joint).

    Attributes
    ----------
    R, p : numpy arrays (3, 3), (3,)
        The joint frame in the previous frame at ``theta = 0``: ``x_prev = R x + p``
        before the joint's rotation.
    axis : numpy array (3,)
        The joint's unit axis in the joint frame (``x_prev = R Rot(axis, theta) x + p``).
    mass : float
        The mass moving with the joint and with no later one [kg].
    com : numpy array (3,)
        Its centre of mass in the link frame [m].
    inertia : numpy array (3, 3)
        Its inertia about ``com``, link axes [kg m^2].
    name : str
        The joint's name.
    """

    R: np.ndarray
    p: np.ndarray
    axis: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    name: str


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (f(a) for a in (r, p, y) for f in (math.cos, math.sin))
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _vec(el, attr: str, default: tuple) -> np.ndarray:
    text = None if el is None else el.get(attr)
    return np.array([float(v) for v in text.split()] if text else default, float)


def _origin(el) -> tuple[np.ndarray, np.ndarray]:
    o = None if el is None else el.find("origin")
    return _rpy(*_vec(o, "rpy", (0.0, 0.0, 0.0))), _vec(o, "xyz", (0.0, 0.0, 0.0))


def _body(link) -> tuple[float, np.ndarray, np.ndarray] | None:
    """``(m, c, I)`` of a link's inertial in the link frame (I about c), or None."""
    inert = link.find("inertial")
    if inert is None:
        return None
    m = float(inert.find("mass").get("value"))
    if m == 0.0:
        return None
    R, c = _origin(inert)
    el = inert.find("inertia")
    i = {k: float(el.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    Ic = np.array(
        [
            [i["ixx"], i["ixy"], i["ixz"]],
            [i["ixy"], i["iyy"], i["iyz"]],
            [i["ixz"], i["iyz"], i["izz"]],
        ]
    )
    return m, c, R @ Ic @ R.T


def _lump(parts: list[tuple[float, np.ndarray, np.ndarray]]):
    """One body of the rigidly joined ``(m, c, I about c)``: total mass, centre, inertia."""
    m = sum(b[0] for b in parts)
    if m == 0.0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = sum(b[0] * b[1] for b in parts) / m
    inertia = np.zeros((3, 3))
    for mk, ck, Ik in parts:
        d = ck - c
        inertia += Ik + mk * (d @ d * np.eye(3) - np.outer(d, d))
    return m, c, inertia


@dataclass(frozen=True, eq=False)
class Chain:
    """A serial chain read by :func:`read_chain`.

    Attributes
    ----------
    links : tuple of ChainLink
        The moving links, root to tip.
    tip_R, tip_p : numpy arrays (3, 3), (3,)
        The chain's last frame (the effector frame of a reduced URDF) in the last moving
        link's frame.
    """

    links: tuple[ChainLink, ...]
    tip_R: np.ndarray
    tip_p: np.ndarray


def read_chain(urdf_text: str, root: str) -> Chain:
    """The chain from ``root`` in ``urdf_text`` (a serial chain: every link has at most
    one child joint there), root to tip: its moving links and its last frame."""
    robot = ET.fromstring(urdf_text)
    links = {lk.get("name"): lk for lk in robot.findall("link")}
    child_joint = {j.find("parent").get("link"): j for j in robot.findall("joint")}
    R, p = np.eye(3), np.zeros(3)  # the current frame in the last moving link's frame
    pending = None  # (joint name, R, p, axis) of the last moving joint
    parts: list = []  # bodies moving with it, in its frame
    out: list[ChainLink] = []
    link = root
    while link in child_joint:
        j = child_joint[link]
        Ro, po = _origin(j)
        p, R = p + R @ po, R @ Ro
        link = j.find("child").get("link")
        if j.get("type") in ("revolute", "continuous"):
            if pending is not None:
                out.append(ChainLink(*pending[1:], *_lump(parts), name=pending[0]))
            axis = _vec(j.find("axis"), "xyz", (1.0, 0.0, 0.0))
            pending = (j.get("name"), R, p, axis / np.linalg.norm(axis))
            R, p, parts = np.eye(3), np.zeros(3), []
        body = _body(links[link])
        if body is not None and pending is not None:
            m, c, inertia = body
            parts.append((m, p + R @ c, R @ inertia @ R.T))
    if pending is not None:
        out.append(ChainLink(*pending[1:], *_lump(parts), name=pending[0]))
    return Chain(tuple(out), R, p)


def _rotation(axis: np.ndarray, c, s) -> ca.SX:
    """``Rot(axis, theta)`` from ``c = cos theta``, ``s = sin theta``: closed form about a
    coordinate axis (either sign), Rodrigues' formula otherwise."""
    for k in range(3):
        if abs(abs(axis[k]) - 1.0) == 0.0:
            sk = s if axis[k] > 0 else -s
            i, j = (k + 1) % 3, (k + 2) % 3
            Rm = ca.SX.zeros(3, 3)
            Rm[k, k] = 1.0
            Rm[i, i], Rm[j, j] = c, c
            Rm[j, i], Rm[i, j] = sk, -sk
            return Rm
    K = ca.skew(ca.DM(axis))
    return ca.DM.eye(3) + s * K + (1 - c) * (K @ K)


def rnea(chain: Chain, theta, thetad, thetadd, gravity_base) -> ca.SX:
    """``tau`` (n) of the chain at ``theta, theta', theta''`` with gravity
    ``gravity_base`` (3, in the root's axes) as SX (module docstring)."""
    chain = chain.links
    w, wd = ca.SX.zeros(3), ca.SX.zeros(3)  # the previous link's, in its axes
    vd = ca.SX(-ca.DM(np.asarray(gravity_base, float).reshape(3)))  # its origin's, with -g
    Rs, F, N = [], [], []
    for i, lk in enumerate(chain):
        Ri = ca.DM(lk.R) @ _rotation(lk.axis, ca.cos(theta[i]), ca.sin(theta[i]))
        p, a, c = ca.DM(lk.p), ca.DM(lk.axis), ca.DM(lk.com)
        RiT = Ri.T
        vd = RiT @ (vd + ca.cross(wd, p) + ca.cross(w, ca.cross(w, p)))
        wp = RiT @ w
        qd = a * thetad[i]
        w = wp + qd
        wd = RiT @ wd + a * thetadd[i] + ca.cross(wp, qd)
        vc = vd + ca.cross(wd, c) + ca.cross(w, ca.cross(w, c))
        inertia = ca.DM(lk.inertia)
        Rs.append(Ri)
        F.append(lk.mass * vc)
        N.append(inertia @ wd + ca.cross(w, inertia @ w))
    tau = [None] * len(chain)
    f, m = ca.SX.zeros(3), ca.SX.zeros(3)  # the next link's wrench, in its axes
    for i in reversed(range(len(chain))):
        lk = chain[i]
        if i + 1 < len(chain):
            Rn, pn = Rs[i + 1], ca.DM(chain[i + 1].p)
            fn = Rn @ f
            m = Rn @ m + ca.cross(pn, fn)
            f = fn
        m = N[i] + m + ca.cross(ca.DM(lk.com), F[i])
        f = F[i] + f
        tau[i] = ca.dot(ca.DM(lk.axis), m)
    return ca.vertcat(*tau)


def kinematics(chain: Chain, theta, thetad, base_R, base_p) -> tuple[ca.SX, ...]:
    """``(p, R, J, J' theta')`` of the chain's last frame in the world, the root at
    ``(base_R, base_p)``: its origin and axes, the geometric Jacobian ``[v; w] = J theta'``
    (``[z_i x (p - o_i); z_i]``) and the velocity product ``J' theta'``: the frame's
    acceleration ``[a; alpha]`` at ``theta'' = 0``, by one outward recursion."""
    R, o = ca.DM(base_R), ca.DM(np.asarray(base_p, float).reshape(3))
    w, al, acc = ca.SX.zeros(3), ca.SX.zeros(3), ca.SX.zeros(3)  # of the previous link
    zs, os_ = [], []
    for i, lk in enumerate(chain.links):
        d = R @ ca.DM(lk.p)  # o_i - o_{i-1}, fixed in the previous link
        acc = acc + ca.cross(al, d) + ca.cross(w, ca.cross(w, d))
        o = o + d
        R0 = R @ ca.DM(lk.R)
        z = R0 @ ca.DM(lk.axis)
        R = R0 @ _rotation(lk.axis, ca.cos(theta[i]), ca.sin(theta[i]))
        wz = z * thetad[i]
        al = al + ca.cross(w, wz)
        w = w + wz
        zs.append(z)
        os_.append(o)
    d = R @ ca.DM(chain.tip_p)
    p = o + d
    acc = acc + ca.cross(al, d) + ca.cross(w, ca.cross(w, d))
    J = ca.horzcat(*(ca.vertcat(ca.cross(z, p - oi), z) for z, oi in zip(zs, os_, strict=True)))
    return p, R @ ca.DM(chain.tip_R), J, ca.vertcat(acc, al)
