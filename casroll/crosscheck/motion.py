"""The recorded motion's own accelerations, and whether that motion follows from its forces.

The cross-check must not take casroll's answer for the recorded forces as the motion to
replay: the effectors are driven by the accelerations of the *recorded trajectory*
(:func:`recorded_motion`: the velocities ``q' = S1 nu`` of the recorded states,
differentiated in time by second-order finite differences on the recording's own grid),
and MuJoCo's object answers through its contacts with its own mass properties.

A recording whose motion does not follow from its forces is refused before anything runs
(:func:`motion_mismatch`): with the recording's model (masses, inertias, gravity), each
body's Newton-Euler equations in casroll's coordinates

    M(q) q'' + V(q, q') + G(q) = E tau - A(q, U)^T lambda

are evaluated with the recorded ``q''`` (finite differences), the recorded arm inputs
``tau`` and the recorded contact forces ``lambda``. For the object this is its recorded
acceleration against ``F / m`` (and the moments against ``I w' + w x I w``) of the recorded
contact forces and gravity; for each effector, its acceleration against the arm's force and
the contact's reaction. The residual is reported as an acceleration error (``M^-1`` of the
block's residual: m/s^2 for positions, rad/s^2 for the RPY angles) against
``MOTION_TOL`` of gravity. A clean run stays far below it (the finite differences' error,
``h^2/6 q''''``: ~1e-4 m/s^2 at 1 ms samples); a copy whose forces were made for a 10 %
lighter object, or with arm 2 pushing 10 % harder, is 0.1-1 m/s^2 off.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from casroll.io.recording import Recording, RecordingError
from casroll.model.rigid import rot_rpy
from casroll.model.system import TwoArmSystem

__all__ = [
    "ANGULAR_LENGTH",
    "MOTION_TOL",
    "check_motion",
    "effector_wrench",
    "motion_mismatch",
    "motion_residuals",
    "recorded_motion",
]

#: Largest acceleration error of a body (its recorded acceleration against what its
#: recorded forces give it under the model), relative to gravity (9.81 m/s^2; for the RPY
#: angles per ``ANGULAR_LENGTH``): 1e-3 g = 9.8 mm/s^2.
MOTION_TOL = 1e-3
#: The length [m] that turns an angular acceleration error into a linear one for the
#: tolerance (the paper's ball radius): 1e-3 g per 0.1 m = 0.098 rad/s^2.
ANGULAR_LENGTH = 0.1


def recorded_motion(system: TwoArmSystem, rec: Recording) -> dict[str, np.ndarray]:
    """``q, qd, qdd`` (K, nq) of the recorded trajectory itself.

    ``qd = S1(q, U) nu`` from the recorded states; ``qdd`` its time derivative by
    second-order finite differences on the recording's grid (``numpy.gradient``, one-sided
    second order at the ends); for a plan, the derivative of each interval's polynomial
    through its points -- not the model's dynamics under the recorded forces.
    """
    K = rec.t.size
    X = system.layout.x
    q, U, nu = rec.x[:, X["q"]], rec.x[:, X["U"]], rec.x[:, X["nu"]]
    S1 = np.array(system.S1.map(K)(q.T, U.T)).reshape(q.shape[1], K, -1).transpose(1, 0, 2)
    qd = np.einsum("kij,kj->ki", S1, nu)
    qdd = np.gradient(qd, rec.t, axis=0, edge_order=2 if K > 2 else 1)
    deg = int(rec.meta.get("degree", 0)) if rec.kind == "plan" else 0
    if deg >= 1 and (K - 1) % deg == 0:
        # A plan's points are its start and the collocation points of each interval: the
        # interval's polynomial through its d points and the one before (its start for
        # Radau) differentiated at its points -- the collocation's own accuracy, where
        # differences across the uneven points and the intervals' kinks are not.
        for i in range((K - 1) // deg):
            idx = np.arange(i * deg, (i + 1) * deg + 1)
            s = (rec.t[idx] - rec.t[idx[0]]) / (rec.t[idx[-1]] - rec.t[idx[0]])
            c = np.polyfit(s, qd[idx], deg)
            dc = (c[:-1] * np.arange(deg, 0, -1)[:, None]) / (rec.t[idx[-1]] - rec.t[idx[0]])
            pw = s[1:, None] ** np.arange(deg - 1, -1, -1)[None, :]
            qdd[idx[1:]] = pw @ dc
    return {"q": q, "qd": qd, "qdd": qdd}


def motion_residuals(system: TwoArmSystem, rec: Recording) -> dict[str, np.ndarray]:
    """Acceleration errors (K, n_block) of each body: recorded minus what its forces give.

    Keys ``arm1``, ``object``, ``arm2`` (blocks of ``q``): ``M_b^-1 r_b`` with
    ``r = E tau - A^T lambda - M q'' - V - G`` (module docstring), all recorded.
    """
    K = rec.t.size
    L = system.layout
    X = L.x
    mot = recorded_motion(system, rec)
    M, V, G, E = (np.array(a) for a in system.dynamics_terms.map(K)(rec.x.T))
    nq = mot["q"].shape[1]
    M = M.reshape(nq, K, nq).transpose(1, 0, 2)
    E = E.reshape(nq, K, -1).transpose(1, 0, 2)
    V, G = V.T, G.T
    A = np.array(system.A.map(K)(rec.x[:, X["q"]].T, rec.x[:, X["U"]].T))
    A = A.reshape(-1, K, nq).transpose(1, 0, 2)
    r = (
        np.einsum("kij,kj->ki", E, rec.tau)
        - np.einsum("kji,kj->ki", A, rec.lam)
        - np.einsum("kij,kj->ki", M, mot["qdd"])
        - V
        - G
    )
    out = {}
    for name in ("arm1", "object", "arm2"):
        sl = L.q[name] if name != "object" else np.r_[L.q["X2"], L.q["Phi2"]]
        idx = np.arange(nq)[sl]
        Mb = M[:, idx][:, :, idx]
        out[name] = -np.linalg.solve(Mb, r[:, idx, None])[:, :, 0]
    return out


def motion_mismatch(
    system: TwoArmSystem,
    rec: Recording,
    tol: float = MOTION_TOL,
    bodies: tuple[str, ...] = ("object",),
) -> str | None:
    """Why the recorded motion does not follow from the recorded forces (None if it does).

    The ``bodies`` (``"object"``, ``"arm1"``, ``"arm2"``) are checked at the samples from
    ``rec.exact`` on (a plan's first forces are extrapolated). Only the object by default:
    the effectors' accelerations jump where a zero-order-hold controller changes its input
    (every control period), which finite differences of the samples smear (a clean
    1 kHz run: 0.037 m/s^2 on effector 2 at its first sample, against 1.5e-4 m/s^2 on the
    object).
    """
    res = motion_residuals(system, rec)
    g = float(np.linalg.norm(system.gravity)) or 9.81
    size = ANGULAR_LENGTH
    worst = None
    labels = {"object": "the object", "arm1": "effector 1", "arm2": "effector 2"}
    for name in bodies:
        e = res[name][rec.exact :]
        lin = np.linalg.norm(e[:, :3], axis=1)
        ang = np.linalg.norm(e[:, 3:6], axis=1) * size if e.shape[1] >= 6 else 0 * lin
        err = np.fmax(lin, ang)
        k = int(np.argmax(err))
        if err[k] > tol * g and (worst is None or err[k] > worst[1]):
            kind = "linear" if lin[k] >= ang[k] else "angular"
            value = lin[k] if kind == "linear" else ang[k] / size
            unit = "m/s^2" if kind == "linear" else "rad/s^2"
            worst = (name, err[k], kind, value, unit, rec.t[rec.exact + k])
    if worst is None:
        return None
    name, _, kind, value, unit, t = worst
    what = "F/m" if kind == "linear" else "the moments (I w' + w x I w)"
    return (
        f"its motion does not follow from its forces: {labels[name]}'s recorded {kind} "
        f"acceleration differs from {what} of the recorded forces under this model by "
        f"{value:.3g} {unit} at t = {t:.4g} s (tolerance {tol * g:.3g} m/s^2)"
    )


def check_motion(system: TwoArmSystem, rec: Recording, tol: float = MOTION_TOL) -> None:
    """Raise :class:`RecordingError` (one line) when ``motion_mismatch`` finds a reason."""
    why = motion_mismatch(system, rec, tol)
    if why is not None:
        raise RecordingError(
            f"{rec.source or 'the recording'}: {why}; the cross-check replays the recorded "
            f"motion and compares the recorded forces, so they must belong together "
            f"(a run or plan as casroll wrote it)"
        )


def _effector_motion(arm, name: str) -> ca.Function:
    """``(theta, theta', theta'') -> (p, R, v, w, a, alpha)`` of an arm's effector frame
    (origin position, rotation, twist and its rate, world)."""
    n = arm.n if hasattr(arm, "n") else len(arm.coordinate_names)
    th, thd, thdd = (ca.SX.sym(k, n) for k in ("theta", "thetad", "thetadd"))
    p, R = arm.effector_pose(th)
    v, w = arm.effector_twist(th, thd)
    tw = ca.vertcat(v, w)
    acc = ca.jtimes(tw, th, thd) + ca.jtimes(tw, thd, thdd)
    return ca.Function(
        name, [th, thd, thdd], [p, R, v, w, acc[:3], acc[3:]],
        ["theta", "thetad", "thetadd"], ["p", "R", "v", "w", "a", "alpha"],
    )  # fmt: skip


def effector_wrench(system: TwoArmSystem, rec: Recording, k: int, body) -> dict:
    """The wrench arm ``k`` (1, 2) exerts on ``body`` (its effector: a free effector's body,
    a URDF arm's payload; mass properties in the effector frame) for the recorded motion.

    The effector frame's motion is the arm's forward kinematics of the recorded joint
    motion (:func:`recorded_motion`: ``theta, theta', theta''``; the twist's rate
    ``d/dt (J theta')`` exact for those), the contact force the recorded ``lambda``; the
    body's Newton-Euler equations then give the force ``F = m (a_c - g) - F_c`` and the
    torque about its centre of mass ``T = I w' + w x I w - (p - c) x F_c - M_c n`` (world;
    ``F_c`` the object's force on the effector at the contact point ``p``, ``M_c n`` its
    moment about the normal). For a free effector this is its recorded input ``tau`` (a
    second formulation, checked in ``tests/test_crosscheck_arms.py``).

    Returns ``{"force", "torque", "com", "R"}``: (K, 3) [N], (K, 3) [N m], the centre of
    mass (K, 3) [m] and the effector frame's rotation (K, 3, 3).
    """
    K = rec.t.size
    L = system.layout
    X, Lam = L.x, L.lam
    arm = system.arms[k - 1]
    mot = recorded_motion(system, rec)
    block = L.q[f"arm{k}"]
    f = _effector_motion(arm, f"effector{k}_motion").map(K)
    p, R, v, w, a, alpha = (
        np.array(o) for o in f(mot["q"][:, block].T, mot["qd"][:, block].T, mot["qdd"][:, block].T)
    )
    p, v, w, a, alpha = (o.T for o in (p, v, w, a, alpha))
    R = R.reshape(3, K, 3).transpose(1, 0, 2)
    com = np.asarray(body.com, float)
    I = np.asarray(body.inertia, float)
    r = np.einsum("kij,j->ki", R, com)  # origin -> centre of mass
    a_c = a + np.cross(alpha, r) + np.cross(w, np.cross(w, r))
    # The contact: the object's chart point and frame (its contact k), world.
    U = rec.x[:, X["U2" if k == 1 else "U4"]]
    sym = ca.SX.sym("phi", 3)
    Ro = np.array(ca.Function("R", [sym], [rot_rpy(sym)]).map(K)(rec.x[:, X["Phi2"]].T))
    Ro = Ro.reshape(3, K, 3).transpose(1, 0, 2)
    po = np.array(system.obj.point.map(K)(*U.T)).T
    Cl = np.array(system.obj.frame.map(K)(*U.T)).T.reshape(K, 3, 3).transpose(0, 2, 1)
    C = np.einsum("kij,kjl->kil", Ro, Cl)
    point = rec.x[:, X["X2"]] + np.einsum("kij,kj->ki", Ro, po)
    lam = rec.lam[:, Lam.indices((f"F{k}x", f"F{k}y", f"F{k}z"))]
    Fc = -np.einsum("kij,kj->ki", C, lam)  # on the effector
    Mc = -rec.lam[:, Lam.index(f"M{k}z")][:, None] * C[:, :, 2]
    m = float(body.mass)
    g = np.asarray(system.gravity, float)
    force = m * (a_c - g) - Fc
    Iw = np.einsum("kij,jl,kml->kim", R, I, R)
    Iw_w = np.einsum("kij,kj->ki", Iw, w)
    torque = (
        np.einsum("kij,kj->ki", Iw, alpha) + np.cross(w, Iw_w) - np.cross(point - (p + r), Fc) - Mc
    )
    return {"force": force, "torque": torque, "com": p + r, "R": R}
