"""A first law for the global (quaternion) system, tracking chart-free outputs.

:class:`GlobalTracker` is the paper's output I (object pose and the effectors' contact
points) written for :class:`~casroll.model.global_system.GlobalSystem`, with outputs that
do not depend on the object's chart, so they stay smooth when a contact switches chart:

* the object's position ``X2`` (3) and its attitude, as the body-frame rotation vector
  ``e_R = log(R2^T R_ref)`` of the attitude error (3; no angle chart, no singular pose);
* each effector's contact point ``U1``, ``U3`` in the effector's own chart (2 + 2): for
  an effector whose atlas is one chart (a plane, a cylinder: the built-ins) these never
  switch either.

Their rates are exactly the independent speeds ``nu = [X2', w2 (body), U1', U3']``, so the
law is a computed acceleration in ``nu``::

    nu'_des = nu'_ref + Kd (nu_ref - nu) + Kp e
    e = [X2_ref - X2, e_R, U1_ref - U1, U3_ref - U3]

(the reference's body rates and accelerations turned into the current body frame by
``R2^T R_ref``), realised by the wrench ``tau`` (12) that solves, with the dynamics
``nu' = f3 + g3 tau`` and the contact forces ``lambda = lambda0 + Lambda tau``,

    g3 tau = nu'_des - f3,    fn1 + fn2 = 2 fn_target,    M1z = 0

(10 + 2 equations: the two left over directions of the 12 inputs are the internal squeeze
along the line between the contacts and the internal twist about it; the squeeze is set by
the sum of the normal forces, the twist by contact 1's normal moment). The law is evaluated
numerically at each control sample (a sampled-data law for
:class:`~casroll.sim.global_sim.GlobalSimulator`), from one Function per chart assignment.
Friction cones are not enforced; the forces are returned for checking.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from casroll.control.squeeze import internal_basis, internal_force
from casroll.model.attitude import quat_from_matrix, quat_rotation
from casroll.model.global_system import GlobalSystem

__all__ = ["GlobalReference", "GlobalTracker", "rotation_vector"]


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """``log(R)`` (3,): the axis times the angle in ``[0, pi]`` of a rotation matrix."""
    w, *v = quat_from_matrix(np.asarray(R, float), sign_of=[1.0, 0.0, 0.0, 0.0])
    v = np.array(v)
    s = float(np.linalg.norm(v))
    if s < 1e-300:
        return np.zeros(3)
    return 2.0 * math.atan2(s, w) * v / s


@dataclass(frozen=True)
class GlobalReference:
    """The outputs' reference at one time: ``X2`` (3), ``R2`` (3x3) the object's attitude,
    ``U1``, ``U3`` (2 each) the effectors' contact points; ``nu`` (10) and ``nud`` (10)
    their rates and accelerations in the layout of ``nu`` (the reference's own body frame
    for the angular parts)."""

    X2: np.ndarray
    R2: np.ndarray
    U1: np.ndarray
    U3: np.ndarray
    nu: np.ndarray
    nud: np.ndarray


class GlobalTracker:
    """The computed-acceleration law on the chart-free outputs (module doc).

    Parameters
    ----------
    reference : callable ``t -> GlobalReference``
    kp, kd : float
        Gains [1/s^2], [1/s] of every output (e.g. ``wn^2`` and ``2 zeta wn``).
    fn_target : float
        ``squeeze="target"``: each contact's normal force the squeeze aims at [N] (their
        sum is ``2 fn_target``).
    squeeze : ``"target"`` or ``"cone"``
        ``"cone"``: the internal forces of the RPY law
        (:func:`~casroll.control.squeeze.internal_force` on
        :func:`~casroll.control.squeeze.internal_basis`): the twist cancels the normal
        moments, the squeeze is the smallest that keeps both contacts at
        ``fn >= fn_min`` inside the cone ``|Ft| <= mu fn``, or the least-bad one
        (``cone_failures`` records the times it had to be).
    fn_min, mu : float
        The ``"cone"`` squeeze's least normal force [N] and design friction coefficient.
    """

    def __init__(
        self,
        reference: Callable[[float], GlobalReference],
        kp: float = 150.0,
        kd: float = 20.0,
        fn_target: float = 20.0,
        squeeze: str = "target",
        fn_min: float = 1.0,
        mu: float = 0.5,
    ) -> None:
        for label, v in (("kp", kp), ("kd", kd), ("fn_target", fn_target), ("fn_min", fn_min),
                         ("mu", mu)):  # fmt: skip
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"GlobalTracker: {label} must be a positive number, got {v!r}")
        if squeeze not in ("target", "cone"):
            raise ValueError(f"GlobalTracker: squeeze must be 'target' or 'cone', got {squeeze!r}")
        self.reference = reference
        self.kp, self.kd, self.fn_target = float(kp), float(kd), float(fn_target)
        self.squeeze, self.fn_min, self.mu = squeeze, float(fn_min), float(mu)
        #: Times [s] at which the "cone" squeeze found no force inside both cones.
        self.cone_failures: list[float] = []
        self._terms: dict[str, ca.Function] = {}
        self._internal: dict[str, ca.Function] = {}

    def terms(self, g: GlobalSystem) -> ca.Function:
        """``x -> (f3 (10), g3 (10 x 12), lambda0 (8), Lambda (8 x 12))`` of a system:
        ``nu' = f3 + g3 tau`` and ``lambda = lambda0 + Lambda tau`` (cached per system)."""
        if g.name not in self._terms:
            s, d = g.sym, g.dynamics
            lam0 = ca.substitute(d.lam, s.tau, ca.DM.zeros(s.tau.shape))
            Lam = ca.jacobian(d.lam, s.tau)
            self._terms[g.name] = ca.Function(
                f"{g.name}_law_terms",
                [s.x],
                [d.f3, d.g3, lam0, Lam],
                ["x"],
                ["f3", "g3", "lambda0", "Lambda"],
            )
        return self._terms[g.name]

    def errors(self, t: float, x: np.ndarray, g: GlobalSystem) -> tuple[np.ndarray, np.ndarray]:
        """``(e (10), e_dot (10))``: the output errors (reference minus state) and the
        speed errors, in the layout of ``nu`` (attitude in the body frame)."""
        L, X = g.layout, g.state_layout
        r = self.reference(t)
        R2 = quat_rotation(x[X["Q2"]])
        Rb = R2.T @ r.R2  # the reference's body frame in the current one
        e = np.zeros(L.nnu)
        e[L.nu["X2d"]] = r.X2 - x[X["X2"]]
        e[L.nu["w2"]] = rotation_vector(Rb)
        e[L.nu["U1d"]] = r.U1 - x[X["U1"]]
        e[L.nu["U3d"]] = r.U3 - x[X["U3"]]
        nu_ref = np.array(r.nu, float)
        nu_ref[L.nu["w2"]] = Rb @ r.nu[L.nu["w2"]]
        return e, nu_ref - x[X["nu"]]

    def __call__(self, t: float, x: np.ndarray, g: GlobalSystem) -> np.ndarray:
        """The wrench ``tau`` (12) at ``(t, x)`` for the system ``g`` (the law of
        :class:`~casroll.sim.global_sim.GlobalSimulator`)."""
        L = g.layout
        e, ed = self.errors(t, x, g)
        r = self.reference(t)
        R2 = quat_rotation(x[g.state_layout["Q2"]])
        nud_ref = np.array(r.nud, float)
        nud_ref[L.nu["w2"]] = R2.T @ r.R2 @ r.nud[L.nu["w2"]]
        nud_des = nud_ref + self.kd * ed + self.kp * e
        f3, g3, lam0, Lam = (np.array(a, float) for a in self.terms(g)(x))
        f3, lam0 = f3.ravel(), lam0.ravel()
        if self.squeeze == "cone":
            return self._cone(t, x, g, nud_des - f3, g3, lam0, Lam)
        i1, i2, m1 = L.lam.index("F1z"), L.lam.index("F2z"), L.lam.index("M1z")
        M = np.vstack([g3, Lam[i1] + Lam[i2], Lam[m1]])
        rhs = np.concatenate(
            [nud_des - f3, [-2.0 * self.fn_target - lam0[i1] - lam0[i2], -lam0[m1]]]
        )
        return np.linalg.solve(M, rhs)

    def internal(self, g: GlobalSystem) -> ca.Function:
        """``(x, lam_p (8), fn_min, mu) -> (z_t, s_sq, cone_ok, e_s (8), e_t (8))``: the
        RPY law's twist and squeeze on forces ``lam_p`` (cached per system)."""
        if g.name not in self._internal:
            s = g.sym
            lam_p = ca.SX.sym("lam_p", g.layout.nlam)
            fn_min, mu = ca.SX.sym("fn_min"), ca.SX.sym("mu")
            e_s, e_t = internal_basis(g)  # reads only g.kinematics.contacts
            r = internal_force(lam_p, e_s, e_t, fn_min, mu)
            self._internal[g.name] = ca.Function(
                f"{g.name}_internal",
                [s.x, lam_p, fn_min, mu],
                [r["z_t"], r["s_sq"], r["cone_ok"], e_s, e_t],
                ["x", "lam_p", "fn_min", "mu"],
                ["z_t", "s_sq", "cone_ok", "e_s", "e_t"],
            )
        return self._internal[g.name]

    def _cone(self, t, x, g, rhs, g3, lam0, Lam) -> np.ndarray:
        """The minimum-norm wrench for ``g3 tau = rhs`` plus the internal force of
        :meth:`internal` through the two null-space directions of ``g3``."""
        tau_p, *_ = np.linalg.lstsq(g3, rhs, rcond=None)
        N = np.linalg.svd(g3)[2][-2:].T  # 12 x 2: squeeze and twist inputs
        lam_p = lam0 + Lam @ tau_p
        z_t, s_sq, ok, e_s, e_t = (
            np.array(a, float).ravel() for a in self.internal(g)(x, lam_p, self.fn_min, self.mu)
        )
        want = z_t[0] * e_t + s_sq[0] * e_s
        LN = Lam @ N
        z, *_ = np.linalg.lstsq(LN, want, rcond=None)
        miss = float(np.abs(LN @ z - want).max())
        if miss > 1e-8 * (1.0 + float(np.abs(want).max())):
            raise ValueError(
                f"GlobalTracker: the inputs' null space does not reach the internal forces "
                f"(miss {miss:.3g} N at t = {t:.4g} s)"
            )
        if not ok[0]:
            self.cone_failures.append(float(t))
        return tau_p + N @ z
