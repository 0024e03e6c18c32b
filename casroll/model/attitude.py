"""Attitude without singularities: unit quaternions and rigid bodies in twist coordinates.

A body's orientation is a quaternion ``Q = [w, x, y, z]`` (scalar first, Hamilton
product, body to world), its angular velocity the *body-frame* vector ``w_b``. The
kinematics are global and polynomial::

    R(Q) = ((w^2 - v.v) I + 2 v v^T + 2 w [v]x) / |Q|^2,     v = (x, y, z)
    Q'   = 1/2 Q (x) [0, w_b]                                 (quat_rate)

``R(Q)`` is divided by ``|Q|^2``, so it is an exact rotation for any non-zero ``Q``: a
quaternion that has drifted off the unit sphere still describes an exact orientation
(the drift only changes the scale, which :func:`normalized` removes after each step).
``Q' . Q = 0`` for the exact flow, so ``|Q|`` is an invariant and its drift is the
integrator's error only; it is reported as a residual (``unit``) by the global system.

Why quaternions (rather than a rotation matrix with a local 3-parameter increment): the
state stays a plain vector with a smooth ODE ``x' = f(x) + g(x) tau``, which the RK4
rollouts, the collocation planner and generated C all take as they are; a matrix with a
local increment needs a Lie-group integrator and re-centred charts in every one of them.
Four numbers instead of nine, one invariant (``|Q| = 1``) instead of six.

Rigid bodies: :func:`twist_terms` gives ``M(Q) xi' + b(Q, xi) = [F; tau_b]`` for the
generalised speeds ``xi = [v, w_b]`` (velocity of the body frame's origin in the world,
angular velocity in the body frame), with ``F`` the world force through the origin and
``tau_b`` the torque about the origin in body axes -- the Newton-Euler equations, with no
angle anywhere, so no singular pose. ``b`` splits into ``V`` (velocity terms) and ``G``
(gravity), like :meth:`RigidBody.lagrange_terms` does in roll-pitch-yaw coordinates.

Maps to and from roll-pitch-yaw (``casroll.model.rigid``; readable output):
:func:`quat_from_rpy`, :func:`rpy_from_quat`, :func:`quat_from_matrix`, and the rates
``w_b = R^T W(Phi) Phi'`` (:func:`body_rate_from_rpy`).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from casroll.model.rigid import RigidBody, W_rpy, rot_rpy, rpy_of, skew

__all__ = [
    "QUAT_NAMES",
    "body_rate_from_rpy",
    "normalized",
    "quat_conj",
    "quat_from_matrices",
    "quat_from_matrix",
    "quat_from_rpy",
    "quat_multiply",
    "quat_rate",
    "quat_rotation",
    "quat_rotations",
    "rpy_from_quat",
    "rpy_rate_from_body",
    "twist_energy",
    "twist_inverse_dynamics",
    "twist_terms",
]

#: Element names of a quaternion block (scalar first).
QUAT_NAMES = ("qw", "qx", "qy", "qz")


def _np_or_sx(Q):
    return Q if isinstance(Q, (ca.SX, ca.MX)) else ca.DM(np.asarray(Q, float).reshape(-1, 1))


def quat_rotation(Q):
    """Rotation matrix (3x3, body to world) of a quaternion ``Q`` (4), any scale ``|Q| > 0``
    (SX in, SX out; numbers give a numpy array)."""
    if not isinstance(Q, (ca.SX, ca.MX)):
        w, x, y, z = np.asarray(Q, float).reshape(4)
        return np.array(
            [
                [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
            ]
        ) / (w * w + x * x + y * y + z * z)
    Q = _np_or_sx(Q)
    w, x, y, z = Q[0], Q[1], Q[2], Q[3]
    n2 = w * w + x * x + y * y + z * z
    return (
        ca.vertcat(
            ca.horzcat(w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)),
            ca.horzcat(2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)),
            ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z),
        )
        / n2
    )


def quat_rotations(Q) -> np.ndarray:
    """:func:`quat_rotation` of each row of ``Q`` (K, 4): (K, 3, 3), the same operations,
    vectorised."""
    w, x, y, z = np.asarray(Q, float).reshape(-1, 4).T
    R = np.stack(
        [
            np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], -1),
        ],
        1,
    )
    return R / (w * w + x * x + y * y + z * z)[:, None, None]


def quat_multiply(a, b):
    """Hamilton product ``a (x) b`` of two quaternions (4 each, scalar first)."""
    a, b = _np_or_sx(a), _np_or_sx(b)
    aw, av = a[0], a[1:4]
    bw, bv = b[0], b[1:4]
    return ca.vertcat(aw * bw - ca.dot(av, bv), aw * bv + bw * av + ca.cross(av, bv))


def quat_conj(a):
    """Conjugate ``[w, -v]`` (the inverse rotation of a unit quaternion)."""
    a = _np_or_sx(a)
    return ca.vertcat(a[0], -a[1:4])


def quat_rate(Q, w_body):
    """``Q' = 1/2 Q (x) [0, w_body]`` (4): the quaternion rate of a body-frame angular velocity."""
    Q = _np_or_sx(Q)
    w = _np_or_sx(w_body)
    return 0.5 * quat_multiply(Q, ca.vertcat(0, w))


def quat_from_rpy(Phi):
    """Unit quaternion of roll-pitch-yaw angles (``R = Rz(yaw) Ry(pitch) Rx(roll)``,
    :func:`casroll.model.rigid.rot_rpy`); SX in, SX out; numbers give a ``(4,)`` array."""
    numeric = not isinstance(Phi, (ca.SX, ca.MX))
    P = _np_or_sx(Phi)
    cr, sr = ca.cos(P[0] / 2), ca.sin(P[0] / 2)
    cp, sp = ca.cos(P[1] / 2), ca.sin(P[1] / 2)
    cy, sy = ca.cos(P[2] / 2), ca.sin(P[2] / 2)
    Q = ca.vertcat(
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    )
    return np.array(Q, float).ravel() if numeric else Q


def rpy_from_quat(Q):
    """Roll-pitch-yaw angles (3) of a quaternion (SX or numbers; numbers give ``(3,)``;
    at pitch +-pi/2 roll and yaw are not unique and one pair is returned)."""
    numeric = not isinstance(Q, (ca.SX, ca.MX))
    if numeric:
        R = np.array(quat_rotation(Q), float)
        cth = math.hypot(R[0, 0], R[1, 0])
        return np.array(
            [
                math.atan2(R[2, 1], R[2, 2]),
                math.atan2(-R[2, 0], cth),
                math.atan2(R[1, 0], R[0, 0]),
            ]
        )
    return rpy_of(quat_rotation(Q))


def quat_from_matrix(R, sign_of=None) -> np.ndarray:
    """Unit quaternion ``(4,)`` of a rotation matrix (Shepperd's method: the largest of the
    four squared components first, so no cancellation). ``sign_of``: a quaternion whose
    hemisphere the result takes (``Q`` and ``-Q`` are the same rotation).

    Raises ``ValueError`` if ``R`` is not a rotation matrix (to 1e-9).
    """
    R = np.asarray(R, float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"quat_from_matrix: need a finite 3x3 rotation matrix, got {R!r}")
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
        raise ValueError(f"quat_from_matrix: not a rotation matrix (R R^T != I or det < 0): {R!r}")
    t = np.trace(R)
    d = np.array([t, R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(d))
    if k == 0:
        w = 0.5 * math.sqrt(max(1.0 + t, 0.0))
        q = np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                      (R[1, 0] - R[0, 1]) / (4 * w)])  # fmt: skip
    else:
        i = k - 1
        j, m = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[m, m], 0.0))
        v = np.zeros(3)
        v[i] = 0.5 * s
        v[j] = (R[j, i] + R[i, j]) / (2 * s)
        v[m] = (R[m, i] + R[i, m]) / (2 * s)
        w = (R[m, j] - R[j, m]) / (2 * s)
        q = np.concatenate([[w], v])
    q = q / np.linalg.norm(q)
    if sign_of is not None and float(np.dot(q, np.asarray(sign_of, float))) < 0:
        q = -q
    return q


def quat_from_matrices(R, sign_of=None) -> np.ndarray:
    """:func:`quat_from_matrix` of a stack of rotation matrices ``R`` (K, 3, 3): (K, 4),
    the same method and operations row by row, vectorised (no Python loop).

    Raises ``ValueError`` naming the first matrix that is not a rotation (to 1e-9).
    """
    R = np.asarray(R, float)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(
            f"quat_from_matrices: need finite rotation matrices (K, 3, 3), got shape {R.shape}"
        )
    K = R.shape[0]
    orth = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2)) if K else np.zeros(0)
    bad = (orth > 1e-9) | (np.linalg.det(R) < 0) if K else np.zeros(0, bool)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"quat_from_matrices: matrix {i} is not a rotation matrix (R R^T != I or det < 0): "
            f"{R[i]!r}"
        )
    t = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    d = np.stack([t, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    k = np.argmax(d, axis=1)
    q = np.empty((K, 4))
    rows = k == 0
    if rows.any():
        Rk = R[rows]
        w = 0.5 * np.sqrt(np.maximum(1.0 + t[rows], 0.0))
        q[rows] = np.stack([w, (Rk[:, 2, 1] - Rk[:, 1, 2]) / (4 * w),
                            (Rk[:, 0, 2] - Rk[:, 2, 0]) / (4 * w),
                            (Rk[:, 1, 0] - Rk[:, 0, 1]) / (4 * w)], axis=1)  # fmt: skip
    for i in range(3):
        rows = k == i + 1
        if not rows.any():
            continue
        Rk = R[rows]
        j, m = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(np.maximum(1.0 + Rk[:, i, i] - Rk[:, j, j] - Rk[:, m, m], 0.0))
        v = np.empty((Rk.shape[0], 3))
        v[:, i] = 0.5 * s
        v[:, j] = (Rk[:, j, i] + Rk[:, i, j]) / (2 * s)
        v[:, m] = (Rk[:, m, i] + Rk[:, i, m]) / (2 * s)
        q[rows, 0] = (Rk[:, m, j] - Rk[:, j, m]) / (2 * s)  # index-ok: a quaternion's scalar part
        q[rows, 1:] = v  # index-ok: its vector part
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    if sign_of is not None:
        q[q @ np.asarray(sign_of, float) < 0] *= -1.0
    return q


def normalized(Q) -> np.ndarray:
    """``Q / |Q|`` (numbers); ``ValueError`` for a zero or non-finite quaternion."""
    Q = np.asarray(Q, float)
    n = float(np.linalg.norm(Q))
    if not (math.isfinite(n) and n > 1e-12):
        raise ValueError(f"quaternion {Q.tolist()} cannot be normalised (|Q| = {n:.3g})")
    return Q / n


def body_rate_from_rpy(Phi, Phid):
    """Body-frame angular velocity ``R(Phi)^T W(Phi) Phi'`` (3) of roll-pitch-yaw rates."""
    P, Pd = _np_or_sx(Phi), _np_or_sx(Phid)
    return rot_rpy(P).T @ (W_rpy(P) @ Pd)


def rpy_rate_from_body(Phi, w_body):
    """Roll-pitch-yaw rates ``W^-1 R w_b`` (3) of a body-frame angular velocity (singular
    at pitch +-pi/2, like every roll-pitch-yaw rate)."""
    P, w = _np_or_sx(Phi), _np_or_sx(w_body)
    return ca.solve(W_rpy(P), rot_rpy(P) @ w)


# ---------------------------------------------------------------------- rigid bodies
def twist_inverse_dynamics(body: RigidBody, Q, w_b, vd, w_bd, gravity):
    """``[F (3, world); tau_b (3, body)]`` that gives a body the accelerations ``(vd, w_bd)``.

    ``vd``: rate of the world velocity of the frame origin; ``w_bd``: rate of the body-frame
    angular velocity ``w_b``. ``F`` is the world force through the frame origin and
    ``tau_b`` the torque about the origin in body axes that the body needs besides gravity
    (Newton-Euler about the centre of mass, moved to the origin).
    """
    R = quat_rotation(Q)
    c, Ib = ca.DM(body.com), ca.DM(body.inertia)
    acb = R.T @ (vd - ca.DM(gravity)) + ca.cross(w_bd, c) + ca.cross(w_b, ca.cross(w_b, c))
    Fb = body.mass * acb
    tb = Ib @ w_bd + ca.cross(w_b, Ib @ w_b) + ca.cross(c, Fb)
    return ca.vertcat(R @ Fb, tb)


def twist_terms(body: RigidBody, Q, w_b, gravity):
    """``(M (6x6), V (6), G (6))`` with ``M [v'; w_b'] + V + G = [F; tau_b]``
    (:func:`twist_inverse_dynamics` split into its acceleration, velocity and gravity
    parts; ``M`` is constant but for the centre of mass's offset).

    ``M = [[m I, -m R [c]x], [m [c]x R^T, I_o]]`` with ``I_o`` the inertia about the frame
    origin; symmetric positive definite.
    """
    R = quat_rotation(Q)
    m, c, Ic = body.mass, ca.DM(body.com), ca.DM(body.inertia)
    C = skew(c)
    Io = Ic - m * (C @ C)
    M = ca.vertcat(ca.horzcat(m * ca.DM.eye(3), -m * R @ C), ca.horzcat(m * C @ R.T, Io))
    V = ca.vertcat(
        m * R @ ca.cross(w_b, ca.cross(w_b, c)),
        ca.cross(w_b, Io @ w_b),
    )
    gw = ca.DM(gravity)
    G = ca.vertcat(-m * gw, -m * ca.cross(c, R.T @ gw))
    return M, V, G


def twist_energy(body: RigidBody, X, Q, v, w_b, gravity):
    """``(kinetic, potential)`` [J] of a body at pose ``(X, Q)`` with twist ``(v, w_b)``."""
    R = quat_rotation(Q)
    c, Ib = ca.DM(body.com), ca.DM(body.inertia)
    vc = v + R @ ca.cross(w_b, c)
    T = 0.5 * body.mass * ca.dot(vc, vc) + 0.5 * ca.dot(w_b, Ib @ w_b)
    Pot = -body.mass * ca.dot(ca.DM(gravity), X + R @ c)
    return T, Pot
