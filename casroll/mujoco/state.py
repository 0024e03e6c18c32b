"""casroll's state ``x = [q, U, nu]`` from body poses and twists (MuJoCo's, or measured).

* ``q``: each body's frame origin and roll-pitch-yaw angles (``R = Rz Ry Rx``), each angle
  unwrapped to the branch nearest the previous state's (a whole turn is the same pose but
  not the same output).
* ``U``: for each contact, the chart points on the effector and on the object where the
  two surfaces face each other -- the normals opposed and the separation along them:
  ``n_obj . e_i = 0`` and ``(p_eff - p_obj) . e_i = 0`` for the effector's tangents
  ``e_1, e_2`` (4 equations in ``(u_eff, v_eff, u_obj, v_obj)``, Newton from the previous
  solution, the Jacobian symbolic). For convex bodies this is the closest (or deepest)
  point pair, which is where MuJoCo's contact sits. ``psi`` from the two contact frames:
  ``C_obj^T C_eff = c2_R_c1(psi)``.
* ``nu``: the least-squares solution of ``q' = S1(q, U) nu`` (the measured rates of all
  the coordinates; exact when the bodies roll without slip).
* A joint-space arm's coordinates are its joint angles and rates as measured; its
  effector frame's pose (the plant's kinematics of those angles) enters the contact fit.

The state so built is consistent up to MuJoCo's penetration (the ``gap`` residual, ~1 um)
and its slip (``slip``): :attr:`TwoArmSystem.residuals` of it measure both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.codegen.loader import DirectFunction
from casroll.model.geometry import Surface
from casroll.model.system import TwoArmSystem

__all__ = [
    "ContactFit",
    "StateReader",
    "contact_fit_function",
    "rpy_near",
    "solve_contact_fit",
    "twist_to_rpy_rates",
    "world_twist_rates",
]

#: Newton iterations of the contact-coordinate fit, and its tolerance [m or rad].
NEWTON_ITERATIONS = 20
NEWTON_TOL = 1e-13


def rpy_near(R: np.ndarray, prev: np.ndarray | None = None) -> np.ndarray:
    """Roll-pitch-yaw of ``R`` (``Rz(yaw) Ry(pitch) Rx(roll)``), each angle the 2 pi
    branch nearest ``prev``; ``ValueError`` at pitch +-pi/2."""
    cth = math.hypot(R[0, 0], R[1, 0])
    if cth < 1e-9:
        raise ValueError("a body's pitch is +-pi/2 (roll-pitch-yaw gimbal lock)")
    phi = np.array(
        [math.atan2(R[2, 1], R[2, 2]), math.atan2(-R[2, 0], cth), math.atan2(R[1, 0], R[0, 0])]
    )
    if prev is not None:
        phi = phi + 2 * np.pi * np.round((prev - phi) / (2 * np.pi))
    return phi


def _W(phi: np.ndarray) -> np.ndarray:
    """``W(Phi)`` (world angular velocity = W Phi'), numerically."""
    th, ps = phi[1], phi[2]
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    return np.array([[ct * cp, -sp, 0.0], [ct * sp, cp, 0.0], [-st, 0.0, 1.0]])


def twist_to_rpy_rates(phi: np.ndarray, w_world: np.ndarray) -> np.ndarray:
    """``Phi' = W(Phi)^-1 w`` for a world angular velocity ``w``."""
    return np.linalg.solve(_W(phi), w_world)


@dataclass(frozen=True)
class ContactFit:
    """The fit at one contact: chart points ``uv`` (4: effector u, v, object u, v), ``psi``,
    the signed ``gap`` along the object's normal [m] (< 0: penetration), ``iterations``."""

    uv: np.ndarray
    psi: float
    gap: float
    iterations: int


def contact_fit_function(effector: Surface, obj: Surface, name: str) -> ca.Function:
    """The contact fit's equations for an effector surface and an object surface (the
    charts in use): ``(w (4), pa, Ra, X2, R2) -> (res (4), J (4x4), M (3x3), gap)`` with
    ``w = (u_eff, v_eff, u_obj, v_obj)``, the effector's and the object's frame origin and
    rotation (world); ``res`` = ``n_obj . e_i`` and ``(p_eff - p_obj) . e_i`` for the
    effector's tangents ``e_1, e_2``, ``J`` its Jacobian in ``w``, ``M = C_obj^T C_eff``,
    ``gap`` the separation along the object's normal [m]. Shared by every state reader
    (two contacts, K contacts, the global system's charts)."""
    w = ca.SX.sym("w", 4)
    pa, Ra = ca.SX.sym("pa", 3), ca.SX.sym("Ra", 3, 3)
    X2, R2 = ca.SX.sym("X2", 3), ca.SX.sym("R2", 3, 3)
    se, so = effector.symbolic(w[0], w[1]), obj.symbolic(w[2], w[3])
    Ce, Co = Ra @ se["frame"], R2 @ so["frame"]
    pe, po = pa + Ra @ se["p"], X2 + R2 @ so["p"]
    no = Co[:, 2]
    d = pe - po
    res = ca.vertcat(
        ca.dot(no, Ce[:, 0]), ca.dot(no, Ce[:, 1]), ca.dot(d, Ce[:, 0]), ca.dot(d, Ce[:, 1])
    )
    return ca.Function(
        name,
        [w, pa, Ra, X2, R2],
        [res, ca.jacobian(res, w), Co.T @ Ce, ca.dot(d, no)],
        ["w", "pa", "Ra", "X2", "R2"],
        ["res", "J", "M", "gap"],
    )


def solve_contact_fit(
    fn: DirectFunction, k: int, pa, Ra, X2, R2, guess: np.ndarray, psi_prev: float
) -> ContactFit:
    """Newton on :func:`contact_fit_function`'s equations (``fn`` on buffers) from
    ``guess`` (4), then ``psi`` from ``M`` on the 2 pi branch nearest ``psi_prev``.
    ``ValueError`` (naming contact ``k + 1``) when Newton does not converge or the
    surfaces do not face each other."""
    ins = fn.in_np
    ins[1][:] = np.ravel(pa)
    ins[2][:] = np.ravel(np.asarray(Ra, float), order="F")
    ins[3][:] = np.ravel(X2)
    ins[4][:] = np.ravel(np.asarray(R2, float), order="F")
    outs = fn.out_np
    res_, gap_ = outs[0], outs[3]
    w = np.array(guess, float)
    it = 0
    while it < NEWTON_ITERATIONS:
        it += 1
        ins[0][:] = w
        fn.call()
        step = np.linalg.solve(_dense(fn, 1), res_.copy())
        w = w - step
        if np.max(np.abs(step)) < NEWTON_TOL:
            break
    else:
        raise ValueError(
            f"contact {k + 1}: the contact coordinates did not converge from the bodies' "
            f"poses (last step {np.max(np.abs(step)):.3g}); the bodies may have separated"
        )
    ins[0][:] = w
    fn.call()
    M, gap = _dense(fn, 2), float(gap_[0])
    if M[2, 2] > -0.5:
        raise ValueError(
            f"contact {k + 1}: the surfaces do not face each other (normals at "
            f"{math.degrees(math.acos(max(-1.0, min(1.0, -M[2, 2])))):.3g} deg from opposed)"
        )
    psi = math.atan2(-M[1, 0], M[0, 0])
    psi += 2 * np.pi * round((psi_prev - psi) / (2 * np.pi))
    return ContactFit(w, psi, gap, it)


@dataclass(frozen=True, eq=False)
class StateReader:
    """Builds casroll states from body poses and twists (module docstring)."""

    system: TwoArmSystem
    _cache: dict = field(default_factory=dict, repr=False)

    @cached_property
    def _fit_fns(self) -> tuple[ca.Function, ca.Function]:
        sysm = self.system
        return tuple(
            contact_fit_function(eff, sysm.obj, f"{sysm.name}_contact_fit{k + 1}")
            for k, eff in enumerate((sysm.effector1, sysm.effector2))
        )

    @cached_property
    def _fit_direct(self) -> tuple[DirectFunction, DirectFunction]:
        # the same SX functions on preallocated buffers: the same numbers, without the
        # DM conversions of a casadi call (4 inputs, 4 outputs, ~8 calls a state)
        return tuple(DirectFunction(f) for f in self._fit_fns)

    def fit_contact(self, k: int, pa, Ra, X2, R2, guess: np.ndarray, psi_prev: float) -> ContactFit:
        """The chart points and ``psi`` of contact ``k`` (0, 1) for the given body frames."""
        return solve_contact_fit(self._fit_direct[k], k, pa, Ra, X2, R2, guess, psi_prev)

    @cached_property
    def _S1(self) -> DirectFunction:
        return DirectFunction(self.system.S1)

    def state(
        self, poses, twists, prev: np.ndarray, joints=None
    ) -> tuple[np.ndarray, list[ContactFit]]:
        """``(x, fits)`` from ``poses`` = three ``(p (3), R (3x3))`` (effector 1, object,
        effector 2: frame origins and rotations, world) and ``twists`` = three ``(v, w)``
        (origin velocity, world angular velocity); ``prev`` is the previous state (for the
        angle branches and the Newton start). ``joints`` (optional): per block ``(theta,
        theta')`` of a joint-space arm (its coordinates and rates: the effector's pose
        serves the contact fit only, its twist may be None), None for a free body."""
        sysm = self.system
        L = sysm.layout
        blocks = ("arm1", "object", "arm2")
        q, qd = np.zeros(L.nq), np.zeros(L.nq)
        qprev = prev[L.x["q"]]
        joints = joints or (None, None, None)
        for b, (p, R), tw, jt in zip(blocks, poses, twists, joints, strict=True):
            sl = L.q[b]
            if jt is not None:
                q[sl], qd[sl] = jt
                continue
            v, w = tw
            phi = rpy_near(np.asarray(R), qprev[sl][3:6])
            q[sl] = np.concatenate([p, phi])
            qd[sl] = np.concatenate([v, twist_to_rpy_rates(phi, np.asarray(w))])
        U = np.zeros(L.nU)
        Uprev = prev[L.x["U"]]
        fits = []
        (pa1, Ra1), (X2, R2), (pa3, Ra3) = poses
        for k, (pa, Ra) in enumerate(((pa1, Ra1), (pa3, Ra3))):
            sl = L.U[f"contact{k + 1}"]
            g = Uprev[sl]
            fit = self.fit_contact(k, pa, Ra, X2, R2, g[:4], float(g[4]))
            U[sl] = np.concatenate([fit.uv, [fit.psi]])
            fits.append(fit)
        S1 = self._S1.matrices(q, U)[0]
        nu = np.linalg.lstsq(S1, qd, rcond=None)[0]
        return np.concatenate([q, U, nu]), fits


def _dense(fn: DirectFunction, j: int) -> np.ndarray:
    """Output ``j`` of the last call of ``fn`` as a dense matrix (a copy)."""
    nrow, ncol, colind, row = fn.sparsity_out[j]
    buf = fn.out_np[j]
    if colind is None:
        return buf.reshape(ncol, nrow).T.copy()
    out = np.zeros((nrow, ncol))
    for c in range(ncol):
        out[row[colind[c] : colind[c + 1]], c] = buf[colind[c] : colind[c + 1]]
    return out


def world_twist_rates(phi: np.ndarray, phid: np.ndarray) -> np.ndarray:
    """``W(Phi) Phi'`` as numbers (the world angular velocity of RPY rates)."""
    return _W(np.asarray(phi, float)) @ np.asarray(phid, float)
