"""Rigid bodies in roll-pitch-yaw coordinates: rotations, angular velocity maps, dynamics.

Orientation ``Phi = [roll, pitch, yaw] = [zeta, theta, phi]`` (paper Sec. IV-A, after
R. P. Paul): ``R = Rz(phi) Ry(theta) Rx(zeta)``, body-to-world. The world angular velocity
is ``omega = W(Phi) Phi'`` with::

    W = [[cos th cos ph, -sin ph, 0],
         [cos th sin ph,  cos ph, 0],
         [-sin th,        0,      1]]        det W = cos(theta)

so the chart is singular at pitch ``theta = +-pi/2`` (gimbal lock).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = [
    "INERTIA_RTOL",
    "PITCH_LIMIT",
    "RigidBody",
    "W_inv",
    "W_rpy",
    "check_inertia",
    "rot_rpy",
    "rpy_from_matrix",
    "rpy_of",
    "skew",
]

#: ``|cos(pitch)|`` below this is reported as the RPY singularity.
PITCH_LIMIT = 1e-6
#: The triangle inequality of the principal moments holds to this relative round-off
#: (a body whose mass lies in a plane, e.g. a thin plate, has ``Izz = Ixx + Iyy``).
INERTIA_RTOL = 1e-12


def check_inertia(inertia, where: str, fix: str = "", given=None) -> np.ndarray:
    """The one rule for an inertia tensor about the centre of mass [kg m^2]; returns it
    as a float (3, 3) array, else ``ValueError`` whose message starts with ``where``.

    It must be a finite symmetric 3x3 matrix (to 1e-9 of its largest entry), positive
    definite, and its principal moments ``I1 <= I2 <= I3`` (eigenvalues) must satisfy the
    triangle inequality ``I1 + I2 >= I3`` (to :data:`INERTIA_RTOL`): ``I1 + I2 - I3 = 2
    int z^2 dm`` along the principal axis of ``I3``, so no mass distribution violates it. ``fix`` is
    appended to the message (how to correct the input where it came from); ``given`` is
    the value the message quotes (default the matrix).
    """
    tail = f"; {fix}" if fix else ""
    try:
        I = np.asarray(inertia, dtype=float)
    except (TypeError, ValueError):
        msg = f"{where} must be a 3x3 matrix of numbers, got {inertia!r}{tail}"
        raise ValueError(msg) from None
    if I.shape != (3, 3) or not np.all(np.isfinite(I)):
        raise ValueError(f"{where} must be a finite 3x3 matrix [kg m^2], got {I.tolist()!r}{tail}")
    if np.abs(I - I.T).max() > 1e-9 * np.abs(I).max():
        raise ValueError(f"{where} must be symmetric, got {I.tolist()!r}{tail}")
    e = np.linalg.eigvalsh(0.5 * (I + I.T))  # ascending
    shown = I.tolist() if given is None else given
    if e[0] <= 0:
        raise ValueError(
            f"{where} must be positive definite (every principal moment > 0), got "
            f"{shown!r} with principal moments {[float(f'{x:.6g}') for x in e]}{tail}"
        )
    if e[0] + e[1] < e[2] * (1 - INERTIA_RTOL):
        raise ValueError(
            f"{where} must be moments a mass distribution can have (the two smaller "
            f"principal moments add up to at least the largest), got {shown!r}: "
            f"{e[0]:.6g} + {e[1]:.6g} < {e[2]:.6g}{tail}"
        )
    return I


def skew(w):
    """Skew-symmetric matrix (3x3) of a 3-vector, ``skew(a) b = a x b``."""
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def rot_rpy(Phi):
    """Rotation matrix (3x3, body to world) of roll-pitch-yaw angles ``Phi`` [rad]."""
    cz, sz = ca.cos(Phi[0]), ca.sin(Phi[0])
    ct, st = ca.cos(Phi[1]), ca.sin(Phi[1])
    cp, sp = ca.cos(Phi[2]), ca.sin(Phi[2])
    return ca.vertcat(
        ca.horzcat(cp * ct, cp * st * sz - sp * cz, cp * st * cz + sp * sz),
        ca.horzcat(sp * ct, sp * st * sz + cp * cz, sp * st * cz - cp * sz),
        ca.horzcat(-st, ct * sz, ct * cz),
    )


def rpy_of(R):
    """Roll-pitch-yaw angles (3,) of an SX rotation matrix (inverse of :func:`rot_rpy`;
    pitch in ``[-pi/2, pi/2]``, roll and yaw in ``(-pi, pi]``)."""
    return ca.vertcat(
        ca.atan2(R[2, 1], R[2, 2]),
        ca.atan2(-R[2, 0], ca.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2)),
        ca.atan2(R[1, 0], R[0, 0]),
    )


def W_rpy(Phi):
    """``W(Phi)`` (3x3) with world angular velocity ``omega = W Phi'``."""
    ct, st = ca.cos(Phi[1]), ca.sin(Phi[1])
    cp, sp = ca.cos(Phi[2]), ca.sin(Phi[2])
    return ca.vertcat(
        ca.horzcat(ct * cp, -sp, 0),
        ca.horzcat(ct * sp, cp, 0),
        ca.horzcat(-st, 0, 1),
    )


def W_inv(Phi):
    """Closed-form inverse of :func:`W_rpy` (singular at pitch +-pi/2)."""
    ct, st = ca.cos(Phi[1]), ca.sin(Phi[1])
    cp, sp = ca.cos(Phi[2]), ca.sin(Phi[2])
    return ca.vertcat(
        ca.horzcat(cp / ct, sp / ct, 0),
        ca.horzcat(-sp, cp, 0),
        ca.horzcat(cp * st / ct, sp * st / ct, 1),
    )


def rpy_from_matrix(R: np.ndarray, what: str = "body") -> np.ndarray:
    """Roll-pitch-yaw angles of a rotation matrix; ``ValueError`` at pitch +-pi/2."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9):
        raise ValueError(f"{what}: not a rotation matrix: {R!r}")
    cth = math.hypot(R[0, 0], R[1, 0])
    if cth < PITCH_LIMIT:
        raise ValueError(
            f"{what}: its orientation has pitch +-pi/2, where roll-pitch-yaw angles are "
            f"singular (gimbal lock). Rotate the set-up (e.g. put the contacts on the "
            f"object's +-y sides instead of +-x) or change the contact angle psi."
        )
    return np.array(
        [math.atan2(R[2, 1], R[2, 2]), math.atan2(-R[2, 0], cth), math.atan2(R[1, 0], R[0, 0])]
    )


@dataclass(frozen=True)
class RigidBody:
    """Mass properties of a rigid body.

    Parameters
    ----------
    mass : float
        [kg], positive.
    inertia : array (3, 3)
        Inertia tensor about the centre of mass, in body axes [kg m^2]: symmetric positive
        definite, its principal moments satisfying the triangle inequality
        (:func:`check_inertia`, the one rule the config and the URDF reader share).
    com : array (3,)
        Centre of mass in the body frame [m] (the body frame origin is the point whose
        position ``X`` is a coordinate).
    """

    mass: float
    inertia: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    com: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        m = self.mass
        if isinstance(m, bool) or not (isinstance(m, numbers.Real) and math.isfinite(m) and m > 0):
            raise ValueError(f"RigidBody: mass must be positive and finite [kg], got {m!r}")
        object.__setattr__(self, "mass", float(m))
        try:
            com = np.asarray(self.com, dtype=float)
        except (TypeError, ValueError):
            com = None
        if com is None or com.shape != (3,) or not np.all(np.isfinite(com)):
            raise ValueError(f"RigidBody: com must be a finite 3-vector [m], got {self.com!r}")
        I = check_inertia(
            self.inertia,
            "RigidBody: inertia (about the centre of mass [kg m^2])",
            "the closed forms RigidBody.box / solid_sphere / solid_ellipsoid / solid_cylinder / "
            "solid_torus give consistent ones",
        )
        object.__setattr__(self, "inertia", tuple(map(tuple, I.tolist())))
        object.__setattr__(self, "com", tuple(float(c) for c in com))

    # Uniform-density solids (closed forms; checked against quadrature over the solid in
    # tests/test_mass_properties.py). Inertia about the centre of mass, in body axes.
    @staticmethod
    def solid_sphere(mass: float, radius: float) -> RigidBody:
        """Homogeneous ball of radius ``r`` centred at the origin: ``I = 2/5 m r^2``."""
        i = 0.4 * mass * radius**2
        return RigidBody(mass, ((i, 0, 0), (0, i, 0), (0, 0, i)))

    @staticmethod
    def solid_ellipsoid(mass: float, a: float, b: float, c: float) -> RigidBody:
        """Homogeneous ellipsoid, semi-axes ``a, b, c`` along x, y, z:
        ``I = m/5 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2)``."""
        k = 0.2 * mass
        return RigidBody(
            mass, ((k * (b**2 + c**2), 0, 0), (0, k * (a**2 + c**2), 0), (0, 0, k * (a**2 + b**2)))
        )

    @staticmethod
    def solid_torus(mass: float, R: float, r: float) -> RigidBody:
        """Homogeneous ring torus about the z axis (tube radius ``r`` at distance ``R``):
        ``Izz = m (R^2 + 3/4 r^2)``, ``Ixx = Iyy = m (R^2/2 + 5/8 r^2)``."""
        ia = mass * (R**2 + 0.75 * r**2)
        ie = mass * (0.5 * R**2 + 0.625 * r**2)
        return RigidBody(mass, ((ie, 0, 0), (0, ie, 0), (0, 0, ia)))

    @staticmethod
    def solid_cylinder(mass: float, radius: float, length: float, com=(0.0, 0.0, 0.0)) -> RigidBody:
        """Homogeneous circular cylinder about the z axis: ``Izz = m r^2 / 2``,
        ``Ixx = Iyy = m (3 r^2 + L^2) / 12``."""
        ia = 0.5 * mass * radius**2
        ie = mass * (3 * radius**2 + length**2) / 12.0
        return RigidBody(mass, ((ie, 0, 0), (0, ie, 0), (0, 0, ia)), com)

    @staticmethod
    def box(mass: float, lx: float, ly: float, lz: float, com=(0.0, 0.0, 0.0)) -> RigidBody:
        """Homogeneous box of side lengths ``lx, ly, lz`` [m]."""
        k = mass / 12.0
        I = ((k * (ly**2 + lz**2), 0, 0), (0, k * (lx**2 + lz**2), 0), (0, 0, k * (lx**2 + ly**2)))
        return RigidBody(mass, I, com)

    # ---------------------------------------------------------------- energies (SX)
    def kinetic(self, X, Phi, Xd, Phid):
        """Kinetic energy [J] as an SX expression of pose and coordinate rates."""
        R = rot_rpy(Phi)
        w = W_rpy(Phi) @ Phid
        c = ca.DM(self.com)
        vc = Xd + ca.cross(w, R @ c)
        wb = R.T @ w
        return 0.5 * self.mass * ca.dot(vc, vc) + 0.5 * ca.dot(wb, ca.DM(self.inertia) @ wb)

    def potential(self, X, Phi, gravity):
        """Potential energy ``-m g . x_com`` [J] for a gravity vector ``gravity`` [m/s^2]."""
        xc = X + rot_rpy(Phi) @ ca.DM(self.com)
        return -self.mass * ca.dot(ca.DM(gravity), xc)

    def lagrange_terms(self, X, Phi, Xd, Phid, gravity):
        """``(M, V, G)`` with ``M(q) q'' + V(q, q') + G(q)`` the Lagrangian forces (6 each).

        ``q = [X, Phi]``; ``M`` is the 6x6 mass matrix, ``V`` the Coriolis/centrifugal
        forces, ``G`` the gravity forces (generalised, conjugate to ``q``). The arguments
        may be any SX expressions: the terms are derived on fresh symbols and inlined.
        """
        return self.lagrange_function(tuple(float(g) for g in gravity))(X, Phi, Xd, Phid)

    def lagrange_function(self, gravity: tuple) -> ca.Function:
        """``(X, Phi, Xd, Phid) -> (M, V, G)`` as a named Function (see lagrange_terms)."""
        X, Phi = ca.SX.sym("X", 3), ca.SX.sym("Phi", 3)
        Xd, Phid = ca.SX.sym("Xd", 3), ca.SX.sym("Phid", 3)
        q = ca.vertcat(X, Phi)
        qd = ca.vertcat(Xd, Phid)
        T = self.kinetic(X, Phi, Xd, Phid)
        p = ca.gradient(T, qd)
        M = ca.jacobian(p, qd)
        V = ca.jacobian(p, q) @ qd - ca.gradient(T, q)
        G = ca.gradient(self.potential(X, Phi, gravity), q)
        return ca.Function(
            "rigid_body_lagrange",
            [X, Phi, Xd, Phid],
            [M, V, G],
            ["X", "Phi", "Xd", "Phid"],
            ["M", "V", "G"],
        )

    def newton_euler(self, Phi, Phid, Xdd, Phidd, gravity):
        """Generalised force (6) ``M q'' + V + G`` of the body, by Newton-Euler.

        ``q = [X, Phi]`` (frame origin, roll-pitch-yaw); equal to :meth:`lagrange_terms`
        contracted with ``q''`` but ~3x cheaper: the force on the origin
        ``F = m (a_com - g)`` and ``W^T`` times the moment about the origin. The
        arguments may be any SX expressions (derived on fresh symbols, then inlined).
        """
        return self.newton_euler_function(tuple(float(g) for g in gravity))(Phi, Phid, Xdd, Phidd)

    def newton_euler_function(self, gravity: tuple) -> ca.Function:
        """``(Phi, Phid, Xdd, Phidd) -> Q``: the Function behind :meth:`newton_euler`."""
        P, Pd, Xdd, Pdd = (ca.SX.sym(n, 3) for n in ("Phi", "Phid", "Xdd", "Phidd"))
        R, W = rot_rpy(P), W_rpy(P)
        w = W @ Pd
        wd = W @ Pdd + ca.jtimes(w, P, Pd)
        wb, wdb = R.T @ w, R.T @ wd  # body axes
        c, Ib = ca.DM(self.com), ca.DM(self.inertia)
        acb = R.T @ (Xdd - ca.DM(gravity)) + ca.cross(wdb, c) + ca.cross(wb, ca.cross(wb, c))
        Fb = self.mass * acb
        tb = Ib @ wdb + ca.cross(wb, Ib @ wb) + ca.cross(c, Fb)
        return ca.Function(
            "rigid_body_newton_euler",
            [P, Pd, Xdd, Pdd],
            [ca.vertcat(R @ Fb, W.T @ (R @ tb))],
            ["Phi", "Phid", "Xdd", "Phidd"],
            ["Q"],
        )
