"""Independent formulations used as oracles by the tests (not part of the library).

``implicit_contact_rates`` differentiates the contact conditions themselves (coincident
points, opposite normals, the definition of psi) in a common frame, without any of the
Montana formulas, and solves for ``Udot``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from casroll.model.contact import c2_R_c1

#: The paper's layout of the system's vectors, restated here on purpose rather than read
#: from ``casroll.model.layout``: the oracles index the state by this table, so a wrong
#: casroll layout is caught, and ``tests/test_no_index_literals.py`` checks that the two
#: statements agree (``paper_system().layout``). Sarkar, Yun & Kumar's order: ``x = [q, U,
#: nu]``; ``q = [arm 1 pose (6), object X2 (3), Phi2 (3), arm 2 pose (6)]``, a pose being
#: ``[origin (3), roll-pitch-yaw (3)]``; ``U = [contact 1 (5), contact 2 (5)]``, a contact
#: being ``[u, v on the effector, u, v on the object, psi]``; ``nu = [object rates (6),
#: U1' (2), U3' (2)]``; ``tau = [arm 1 (6), arm 2 (6)]``, each ``[force (3), torque (3)]``;
#: ``lambda = [contact 1 (4), contact 2 (4)]``, each ``[Fx, Fy, Fz, Mz]``. Blocks are slices,
#: single elements integers.
PAPER_LAYOUT = {
    "x": {"q": slice(0, 18), "U": slice(18, 28), "nu": slice(28, 38)},
    "q": {"arm1": slice(0, 6), "X2": slice(6, 9), "Phi2": slice(9, 12), "arm2": slice(12, 18)},
    "U": {"contact1": slice(0, 5), "contact2": slice(5, 10)},
    "nu": {"object_d": slice(0, 6), "U1d": slice(6, 8), "U3d": slice(8, 10)},
    "tau": {"arm1": slice(0, 6), "arm2": slice(6, 12), "tau[z1]": 2},
    "lam": {
        "contact1": slice(0, 4),
        "contact2": slice(4, 8),
        **{"F1z": 2, "M1z": 3, "F2z": 6, "M2z": 7},
    },
}
_X, _Q = PAPER_LAYOUT["x"], PAPER_LAYOUT["q"]
_U, _TAU, _LAM = PAPER_LAYOUT["U"], PAPER_LAYOUT["tau"], PAPER_LAYOUT["lam"]
_ARMS = ("arm1", "arm2")
_CONTACTS = ("contact1", "contact2")


def _in_x(block):
    """The slice of ``x`` holding ``block`` of ``q`` or of ``U`` (paper's layout)."""
    if block in _Q:
        return _Q[block]
    u = _U[block]
    return slice(_X["U"].start + u.start, _X["U"].start + u.stop)


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def relative_pose(contact, U):
    """Pose (R, d) of body 1 in body 2's frame that realises contact coordinates U."""
    s1 = contact.effector.evaluate(U[0], U[1])  # index-ok: U is one contact's 5-vector
    s2 = contact.obj.evaluate(U[2], U[3])  # index-ok: U is one contact's 5-vector
    C1, C2 = s1["frame"], s2["frame"]
    R = C2 @ np.array(c2_R_c1(U[4])) @ C1.T  # index-ok: one contact's psi
    d = s2["p"].ravel() - R @ s1["p"].ravel()
    return R, d


def implicit_contact_rates(contact, U, V, omega):
    """Udot from the time derivative of the contact conditions (least squares, 6 x 5).

    Returns ``(Udot, residual)``; the residual is zero only if the motion keeps contact.
    """
    U = np.asarray(U, float)
    R0, d0 = relative_pose(contact, U)
    C2 = contact.obj.evaluate(U[2], U[3])["frame"]  # index-ok: one contact's 5-vector
    p1 = contact.effector.evaluate(U[0], U[1])["p"].ravel()  # index-ok: the same
    w_w = C2 @ np.asarray(omega, float)
    V_w = C2 @ np.asarray(V, float)
    Rdot = skew(w_w) @ R0
    ddot = V_w - np.cross(w_w, R0 @ p1)

    Us = ca.SX.sym("U", 5)
    t = ca.SX.sym("t")
    R = ca.DM(R0) + t * ca.DM(Rdot)
    d = ca.DM(d0) + t * ca.DM(ddot)
    a1 = contact.effector.symbolic(Us[0], Us[1])
    a2 = contact.obj.symbolic(Us[2], Us[3])
    phi1 = R @ a1["p"] + d - a2["p"]
    Rn1 = R @ a1["n"]
    Re1 = R @ a1["e1"]
    phi2 = ca.vertcat(ca.dot(Rn1, a2["e1"]), ca.dot(Rn1, a2["e2"]))
    phi3 = ca.sin(Us[4]) * ca.dot(Re1, a2["e1"]) + ca.cos(Us[4]) * ca.dot(Re1, a2["e2"])
    phi = ca.vertcat(phi1, phi2, phi3)
    jf = ca.Function("j", [Us, t], [ca.jacobian(phi, Us), ca.jacobian(phi, t), phi])
    JU, Jt, ph = (np.array(x) for x in jf(U, 0))
    assert np.max(np.abs(ph)) < 1e-10, "relative_pose does not satisfy the contact"
    Ud, *_ = np.linalg.lstsq(JU, -Jt.ravel(), rcond=None)
    res = JU @ Ud + Jt.ravel()
    return Ud, res


# --------------------------------------------------------------------------------------
# World-frame rigid-body kinematics of an ellipsoid rolling on the fixed plane z = 0.
# Uses none of casroll: only the support point of the ellipsoid and rigid-body kinematics.


def _sx_skew(w):
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def ellipsoid_lowest_point(axes, R):
    """Body-frame point of the ellipsoid ``x^2/a^2 + y^2/b^2 + z^2/c^2 = 1`` lowest in world.

    Its outward normal is ``R^T (-e_z)``; ``R`` (3x3 casadi SX or DM) is the body
    orientation in the world.
    """
    D2 = ca.diag(ca.DM([a**2 for a in axes]))
    d = -ca.reshape(R[2, :], 3, 1)
    return D2 @ d / ca.sqrt(ca.dot(d, D2 @ d))


def ellipsoid_rolling_world_rhs(axes, c, R, omega):
    """``(c', R')`` for pure rolling without spin on the fixed plane z = 0.

    ``c`` (3) is the body centre and ``R`` (3x3) its orientation in the world, ``omega`` (3)
    the world angular velocity of the body (``omega_z = 0``: no spin about the normal). The
    material point at the contact has zero velocity: ``c' + omega x (p - c) = 0``.
    """
    r = R @ ellipsoid_lowest_point(axes, R)  # contact point relative to the centre, world
    return -_sx_skew(omega) @ r, _sx_skew(omega) @ R


def ellipsoid_chart_inverse(axes, x):
    """``(u, v)`` of a body point ``x`` in the chart ``(a su cv, b su sv, c cu)``."""
    a, b, c = axes
    px, py, pz = x[0], x[1], x[2]  # index-ok: x is a body point (3)
    return np.arccos(np.clip(pz / c, -1, 1)), np.arctan2(py / b, px / a)


def ellipsoid_tangent_frame(axes, u, v):
    """``(e1, e2)`` of the ellipsoid chart, by hand: ``e1 = x_u/|x_u|``, ``e2 = n x e1``."""
    a, b, c = axes
    xu = np.array([a * np.cos(u) * np.cos(v), b * np.cos(u) * np.sin(v), -c * np.sin(u)])
    p = np.array([a * np.sin(u) * np.cos(v), b * np.sin(u) * np.sin(v), c * np.cos(u)])
    n = p / np.array(axes) ** 2
    n /= np.linalg.norm(n)
    e1 = xu / np.linalg.norm(xu)
    return e1, np.cross(n, e1)


def wrap_angle(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(a, float)))


# --------------------------------------------------------------------------------------
# Christoffel symbols from finite differences of the metric (no second derivatives of the
# chart, no G^-1 shortcut): Gamma^k_ij = 1/2 g^kl (d_i g_jl + d_j g_il - d_l g_ij).

#: Five-point central stencils (error O(h^4)) of the first and second derivative.
D1_5 = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
D2_5 = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0


def christoffel_from_metric(metric, u, v, h=1e-3):
    """``(Gamma1, Gamma2)`` (2x2 each, ``GammaK[i, j] = Gamma^k_ij``) at ``(u, v)``.

    ``metric(u, v) -> G`` (2x2). Derivatives of ``G`` by five-point central differences.
    """

    def G(a, b):
        return np.asarray(metric(a, b), dtype=float).reshape(2, 2)

    steps = (np.arange(5) - 2) * h
    dG = [
        sum(c * G(u + s, v) for c, s in zip(D1_5, steps, strict=True)) / h,
        sum(c * G(u, v + s) for c, s in zip(D1_5, steps, strict=True)) / h,
    ]
    Ginv = np.linalg.inv(G(u, v))
    gam = np.zeros((2, 2, 2))  # gam[k, i, j]
    for k in range(2):
        for i in range(2):
            for j in range(2):
                gam[k, i, j] = 0.5 * sum(
                    Ginv[k, m] * (dG[i][j, m] + dG[j][i, m] - dG[m][i, j]) for m in range(2)
                )
    return gam[0], gam[1]


# --------------------------------------------------------------------------------------
# Rigid-body motion and Newton-Euler in world coordinates, numpy only (no casroll dynamics,
# no casroll rotation maps): accelerations by finite differences of sampled poses.


def rot_rpy_np(P):
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for ``P = [roll, pitch, yaw]``."""
    r, p, y = P
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def vee(S):
    """The vector of the antisymmetric part of a 3x3 matrix."""
    A = 0.5 * (S - S.T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def rpy_torque_map(P):
    """``W(P)`` with world angular velocity ``W Phi'``, from ``R' R^T`` by hand.

    For ``R = Rz(y) Ry(p) Rx(r)``: ``omega = r' Rz Ry e_x + p' Rz e_y + y' e_z``.
    """
    _, p, y = P
    ex = rot_rpy_np([0.0, p, y]) @ np.array([1.0, 0.0, 0.0])
    ey = rot_rpy_np([0.0, 0.0, y]) @ np.array([0.0, 1.0, 0.0])
    return np.column_stack([ex, ey, [0.0, 0.0, 1.0]])


def body_motion_fd(X, Phi, h, com=(0.0, 0.0, 0.0)):
    """World motion of a rigid body at the middle of five samples ``h`` apart.

    ``X`` (5, 3) frame origin, ``Phi`` (5, 3) RPY angles. Returns ``(c, a, R, omega,
    omegadot)``: centre of mass and its acceleration, orientation, angular velocity and
    acceleration, from ``R' = [omega] R`` and ``R'' = [omega'] R + [omega]^2 R``.
    """
    Rs = [rot_rpy_np(P) for P in Phi]
    cs = [np.asarray(x) + R @ np.asarray(com) for x, R in zip(X, Rs, strict=True)]
    a = sum(c * x for c, x in zip(D2_5, cs, strict=True)) / h**2
    Rd = sum(c * R for c, R in zip(D1_5, Rs, strict=True)) / h
    Rdd = sum(c * R for c, R in zip(D2_5, Rs, strict=True)) / h**2
    R = Rs[2]
    Om = Rd @ R.T
    omega = vee(Om)
    Om = 0.5 * (Om - Om.T)
    omegadot = vee(Rdd @ R.T - Om @ Om)
    return cs[2], a, R, omega, omegadot


def world_contacts(system, x, lam):
    """Per contact: world point, force of the arm on the object, moment about the normal and
    the normal (object's outward), from the object's chart and the state (numpy)."""
    q, U = x[_X["q"]], x[_X["U"]]
    R2 = rot_rpy_np(q[_Q["Phi2"]])
    out = []
    for contact in _CONTACTS:
        Uk, lk = U[_U[contact]], lam[_LAM[contact]]  # [u, v, u_obj, v_obj, psi], [F, Mz]
        so = system.obj.evaluate(Uk[2], Uk[3])
        C = R2 @ so["frame"]
        pc = q[_Q["X2"]] + R2 @ so["p"].ravel()
        out.append((pc, C @ lk[:3], lk[3], C[:, 2]))
    return out


def newton_euler_residuals(system, xs, tau, lam, h):
    """Newton-Euler residuals of the three bodies at the middle of five states ``xs``.

    ``xs`` (5, 38) consecutive states ``h`` apart, ``tau`` (12) and ``lam`` (8) at the middle
    one. Body motions by finite differences of the poses in ``q`` (:func:`body_motion_fd`),
    the forces: gravity, the contact forces ``lam`` (and their reaction on the effectors),
    and the arms' generalised forces ``tau = [f, W^T m]`` at each effector frame origin
    (``casroll.model.effector``; only rigid effectors). Returns ``{body: (force_res, moment_res)}``
    [N, N m] (zero for the true motion) and a force scale.
    """
    xs = np.asarray(xs, float)
    x = xs[2]
    g = np.asarray(system.gravity, float)
    contacts = world_contacts(system, x, np.asarray(lam, float))
    out = {}
    # The object.
    body = system.obj_body
    c, a, R, w, wd = body_motion_fd(xs[:, _Q["X2"]], xs[:, _Q["Phi2"]], h, body.com)
    Iw = R @ np.asarray(body.inertia) @ R.T
    force = body.mass * g + sum(F for _, F, _, _ in contacts)
    moment = sum(np.cross(pc - c, F) + Mz * n for pc, F, Mz, n in contacts)
    out["object"] = (body.mass * a - force, Iw @ wd + np.cross(w, Iw @ w) - moment)
    # The effectors: the reaction of the contact, gravity and the arm's generalised force.
    for k, arm in enumerate((system.arm1, system.arm2)):
        poses, pose = xs[:, _Q[_ARMS[k]]], x[_Q[_ARMS[k]]]  # [origin (3), RPY (3)]
        tau_k = np.asarray(tau[_TAU[_ARMS[k]]], float)  # [force (3), RPY torque (3)]
        body = arm.body
        c, a, R, w, wd = body_motion_fd(poses[:, :3], poses[:, 3:], h, body.com)
        Iw = R @ np.asarray(body.inertia) @ R.T
        pc, F, Mz, n = contacts[k]
        f_arm = tau_k[:3]
        m_arm = np.linalg.solve(rpy_torque_map(pose[3:]).T, tau_k[3:])
        force = body.mass * g - F + f_arm
        moment = np.cross(pc - c, -F) - Mz * n + m_arm + np.cross(pose[:3] - c, f_arm)
        out[f"effector {k + 1}"] = (body.mass * a - force, Iw @ wd + np.cross(w, Iw @ w) - moment)
    scale = max(np.abs(lam).max(), np.abs(tau).max(), system.obj_body.mass * np.linalg.norm(g))
    return out, scale


# --------------------------------------------------------------------------------------
# Internal forces of a two-contact grasp and the law's force choices (numpy and scipy).


def grasp_map(system, x):
    """6x8 map from ``lambda`` to the net force and moment (about the centre of mass) on the
    object, in world coordinates."""
    q = np.asarray(x, float)[_X["q"]]
    c = q[_Q["X2"]] + rot_rpy_np(q[_Q["Phi2"]]) @ np.asarray(system.obj_body.com)
    Gm = np.zeros((6, 8))
    for j in range(8):
        e = np.eye(8)[j]
        for pc, F, Mz, n in world_contacts(system, x, e):
            Gm[:3, j] += F
            Gm[3:, j] += np.cross(pc - c, F) + Mz * n
    return Gm


def internal_forces(system, x):
    """Orthonormal basis (8x2) of the internal forces: ``lambda`` with no net wrench."""
    from scipy.linalg import null_space

    N = null_space(grasp_map(system, x))
    assert N.shape == (8, 2), N.shape
    return N


def squeeze_direction(system, x):
    """Unit internal force with no moment about either normal, oriented to compress."""
    N = internal_forces(system, x)
    _, sv, Vt = np.linalg.svd(N[[_LAM["M1z"], _LAM["M2z"]], :])
    assert sv[1] < 1e-10 * sv[0], sv  # the moments of the internal forces span a line
    s = N @ Vt[1]
    return s if -s[_LAM["F1z"]] - s[_LAM["F2z"]] > 0 else -s


def contact_violations(lam, mu, fn_min):
    """``(lam.shape[:-1], 4)`` per contact: ``fn_min - fn`` and ``|Ft| - mu fn`` (<= 0: ok)."""
    lam = np.asarray(lam, float)
    L = lam.reshape(*lam.shape[:-1], 2, 4)
    fn = -L[..., 2]
    ft = np.hypot(L[..., 0], L[..., 1])
    return np.concatenate([fn_min - fn, ft - mu * fn], axis=-1)


def rk4_flow(F, x, h: float, n: int = 8) -> np.ndarray:
    """``n`` RK4 steps of total length ``h`` (may be negative) of ``x' = F(x)``."""
    x = np.array(x, float)
    dt = h / n
    for _ in range(n):
        k1 = F(x)
        k2 = F(x + dt / 2 * k1)
        k3 = F(x + dt / 2 * k2)
        k4 = F(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


# --------------------------------------------------------------------------------------
# Tracking error under model error: the linear error dynamics with a disturbance.
#
# The law makes y'' = v on its model; on the plant y'' = v + d with the model-mismatch
# acceleration d = (Lf2h_plant - Lf2h_model) + (D_plant - D_model) tau. With e = y_ref - y
# and v = y_ref'' + Kd e' + Kp e: e'' + Kd e' + Kp e = -d, so (superposition)
#     |e(t)| <= |e_hom(t)| + ||g||_1 sup_{s <= t} |d(s)|
# with g the impulse response of 1 / (s^2 + Kd s + Kp) and e_hom the free response from
# e(0), e'(0).


def pd_free_response(t, e0, e0dot, kp, kd):
    """Solution of ``e'' + kd e' + kp e = 0`` (underdamped) at times ``t`` (K,) -> (K, n)."""
    t = np.asarray(t, float)[:, None]
    a = 0.5 * kd
    wd = np.sqrt(kp - a * a)
    c = np.exp(-a * t)
    return c * (e0 * np.cos(wd * t) + (e0dot + a * e0) / wd * np.sin(wd * t))


def pd_impulse_l1(kp, kd, n=200001):
    """``int_0^inf |g|`` of ``g = exp(-a t) sin(wd t) / wd``, the impulse response."""
    a = 0.5 * kd
    wd = math.sqrt(kp - a * a)
    t = np.linspace(0.0, 40.0 / a, n)
    g = np.abs(np.exp(-a * t) * np.sin(wd * t) / wd)
    return float(np.sum(0.5 * (g[1:] + g[:-1]) * np.diff(t)))


def model_error_bound(model_tracker, plant, res, kp, kd):
    """``(d, bound)`` (K, 10): the model-mismatch acceleration along the run ``res`` and
    the bound on ``|y_ref - y|`` it implies (see above)."""
    from casroll.control.law import Tracker

    plant_tracker = Tracker(plant, model_tracker.output)
    K = len(res.t)
    _, Dm, Lm = (np.array(a) for a in model_tracker.lie.map(K)(res.x.T))
    _, Dp, Lp = (np.array(a) for a in plant_tracker.lie.map(K)(res.x.T))
    dD = (Dp - Dm).reshape(10, K, -1).transpose(1, 0, 2)
    d = (Lp - Lm).T + np.einsum("kij,kj->ki", dD, res.tau)
    e0 = res.y_ref[0] - res.y[0]
    e0d = res.ydot_ref[0] - res.ydot[0]
    free = np.abs(pd_free_response(res.t - res.t[0], e0, e0d, kp, kd))
    return d, free + pd_impulse_l1(kp, kd) * np.maximum.accumulate(np.abs(d), axis=0)


def _cumtrapz(f, t):
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])


def effector_locus_bound(system, t, X_sim, X_plan, k):
    """Bound (K,) [m] on the distance between tracked and planned contact points on a flat
    effector (contact ``k`` = 0 or 1), from the rolling kinematics.

    Pure rolling of a plane (``B1 = I``) on the object: ``U1' = R_psi(psi) w`` with
    ``w = B2 U2'`` the contact-point velocity on the object (``casroll.model.contact``: equal
    speeds on both bodies). So ``U1_s - U1_p = dU1(0) + int R(psi_s) w_s - R(psi_p) w_p``,
    and ``|R(a) - R(b)| = 2 |sin((a - b) / 2)|``: the effector locus error is at most the
    initial one plus ``int |w_s - w_p| + 2 |sin(dpsi / 2)| |w_p| dt`` -- the drift of these
    uncontrolled coordinates (zero dynamics) is fed only by the errors of the controlled
    ones. Evaluated along both motions (trapezoid rule on ``t``); the defect of the rolling
    relation under that rule (``U1`` against the integral of its rate) is added for each.
    """
    assert (system.effector1, system.effector2)[k].name == "plane"
    o = _in_x(_CONTACTS[k]).start  # then [u, v, u_obj, v_obj, psi] of the contact
    W, defects = [], []
    for X in (X_sim, X_plan):
        w = []
        for x in X:
            Ud = np.asarray(system.S2(x[_X["q"]], x[_X["U"]])) @ x[_X["nu"]]
            B = np.asarray(system.obj.metric(x[o + 2], x[o + 3])[1])
            w.append(B @ Ud[_U[_CONTACTS[k]]][2:4])
        w = np.array(w)
        c, s = np.cos(X[:, o + 4]), np.sin(X[:, o + 4])
        v = np.column_stack([c * w[:, 0] - s * w[:, 1], -s * w[:, 0] - c * w[:, 1]])
        rolled = np.column_stack([_cumtrapz(v[:, 0], t), _cumtrapz(v[:, 1], t)])
        defects.append(np.linalg.norm(X[:, o : o + 2] - X[0, o : o + 2] - rolled, axis=1))
        W.append(w)
    dpsi = X_sim[:, o + 4] - X_plan[:, o + 4]
    rate = np.linalg.norm(W[0] - W[1], axis=1)
    rate += 2 * np.abs(np.sin(dpsi / 2)) * np.linalg.norm(W[1], axis=1)
    e0 = np.linalg.norm(X_sim[0, o : o + 2] - X_plan[0, o : o + 2])
    return e0 + _cumtrapz(rate, t) + defects[0] + defects[1]


def locus_error_bounds(plan, sim, model_tracker, plant, kp, kd):
    """Bounds [mm] on the four contact-locus errors of a plan -> track run (``ocp.compare``
    labels) on a sphere between flat effectors, and the model-mismatch acceleration ``d``
    and error bound (K, 10) of :func:`model_error_bound` (output II)."""
    d, bound = model_error_bound(model_tracker, plant, sim, kp, kd)
    rho = plant.obj.params["radius"]
    X_plan = plan.state(sim.t)
    # On the ball the chord is at most the arc, at most rho |(du, dv)| (metric <= rho^2 I).
    mm = {
        "U2 (object, contact 1)": 1e3 * rho * np.hypot(bound[:, 6], bound[:, 7]).max(),
        "U4 (object, contact 2)": 1e3 * rho * np.hypot(bound[:, 8], bound[:, 9]).max(),
        "U1 (effector 1)": 1e3 * effector_locus_bound(plant, sim.t, sim.x, X_plan, 0).max(),
        "U3 (effector 2)": 1e3 * effector_locus_bound(plant, sim.t, sim.x, X_plan, 1).max(),
    }
    return mm, d, bound
