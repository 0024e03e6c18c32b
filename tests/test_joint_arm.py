"""Tests of the 6R arm (casroll.arms.joint): kinematics, IK and its operational-space form.

The arm in the two-arm system (joint space) is tested in ``tests/test_joint_space.py``.

The oracles use none of the arm's operational-space code: the joint-space model below is
built from the link frames with *geometric* Jacobians (world joint axes for the angular
velocities, ``d c_i / d theta`` for the COM velocities), the Coriolis terms from the
Christoffel formula and gravity as ``-sum m_i J_vi^T g``. Only the link frames (forward
kinematics) are shared, and they are checked separately against hand-computed poses.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.arms.joint import JointArm
from casroll.model.rigid import RigidBody, rot_rpy

G0 = (0.0, 0.0, -9.81)
BRANCHES = [(True, False), (True, True), (False, False), (False, True)]


def _wrap(a):
    """Angles wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(a, float)))


def _np(v):
    return np.array(v, dtype=float)


def _arm(elbow_up=True, wrist_flip=False, **kw):
    kw.setdefault("base_position", (0.1, -0.2, 0.3))
    kw.setdefault("base_rpy", (0.2, -0.1, 0.7))
    return JointArm.puma_like(elbow_up=elbow_up, wrist_flip=wrist_flip, **kw)


def _on_branch(arm, th, margin=0.15) -> bool:
    """theta is on the arm's IK branch, away from every singularity."""
    s3, s5 = math.sin(th[2]), math.sin(th[4])
    r = arm.a2 * math.sin(th[1]) + arm.a3 * math.sin(th[1] + th[2])
    _, Phi = (_np(v).ravel() for v in arm.fk(th))
    return (
        (s3 > margin if arm.elbow_up else s3 < -margin)
        and (s5 < -margin if arm.wrist_flip else s5 > margin)
        and r > margin * arm.reach
        and abs(math.cos(Phi[1])) > margin
    )


def _branch_thetas(arm, rng, n):
    out = []
    while len(out) < n:
        th = rng.uniform(-math.pi, math.pi, 6)
        if _on_branch(arm, th):
            out.append(th)
    return out


# ------------------------------------------------------------------ independent model
class JointModel:
    """Joint-space dynamics of an arm from geometric Jacobians (the oracle)."""

    def __init__(self, arm: JointArm, gravity=G0):
        th, thd = ca.SX.sym("th", 6), ca.SX.sym("thd", 6)
        frames = arm.link_frames(th)
        R = [f[1] for f in frames]
        # World joint axes: z of R_1 (= base z), y of R_1, y of R_2, z of R_3, y of R_4, z of R_5.
        axes = [R[0][:, 2], R[0][:, 1], R[1][:, 1], R[2][:, 2], R[3][:, 1], R[4][:, 2]]
        g = ca.DM(gravity)
        M = ca.SX.zeros(6, 6)
        G = ca.SX.zeros(6, 1)
        for i, (body, (p, Ri)) in enumerate(zip(arm.links, frames, strict=True)):
            c = p + Ri @ ca.DM(body.com)
            Jv = ca.jacobian(c, th)
            Jw = ca.horzcat(*axes[: i + 1], ca.SX.zeros(3, 5 - i))
            Iw = Ri @ ca.DM(body.inertia) @ Ri.T
            M += body.mass * Jv.T @ Jv + Jw.T @ Iw @ Jw
            G -= body.mass * Jv.T @ g
        C = ca.jtimes(M, th, thd) @ thd - 0.5 * ca.gradient(ca.dot(thd, M @ thd), th)
        Jw6 = ca.horzcat(*axes)
        self.f = ca.Function(
            "oracle", [th, thd], [M, C, G, Jw6], ["th", "thd"], ["M", "C", "G", "Jw"]
        )
        J = arm.jacobian(th)
        self.jdot = ca.Function("jdot", [th, thd], [ca.jtimes(J @ thd, th, thd)])

    def __call__(self, th, thd):
        return [_np(a) for a in self.f(th, thd)]


def _operational_sample(arm, rng):
    """A random on-branch operational state: theta, x, xd, J."""
    th = _branch_thetas(arm, rng, 1)[0]
    X, Phi = (_np(v).ravel() for v in arm.fk(th))
    J = _np(arm.jacobian(th))
    xd = rng.standard_normal(6)
    return th, X, Phi, xd, J


# ------------------------------------------------------------------ kinematics
def test_forward_kinematics_of_known_configurations():
    arm = JointArm.puma_like(base_position=(0.1, 0.2, 0.3), base_rpy=(0.0, 0.0, 0.5))
    RB = _np(rot_rpy([0.0, 0.0, 0.5]))
    d1, a2, a3, d6 = arm.d1, arm.a2, arm.a3, arm.d6
    # Straight up.
    X, Phi = (_np(v).ravel() for v in arm.fk(np.zeros(6)))
    assert_allclose(X, [0.1, 0.2, 0.3 + d1 + a2 + a3 + d6], rtol=0, atol=1e-15)
    assert_allclose(Phi, [0.0, 0.0, 0.5], rtol=0, atol=1e-15)
    # Shoulder at pi/2: the arm points along the base x axis, the effector z along it too.
    X, Phi = (_np(v).ravel() for v in arm.fk([0, math.pi / 2, 0, 0, 0, 0]))
    assert_allclose(X, [0.1, 0.2, 0.3 + d1] + RB[:, 0] * (a2 + a3 + d6), rtol=0, atol=1e-15)
    assert_allclose(_np(rot_rpy(Phi))[:, 2], RB[:, 0], rtol=0, atol=1e-15)
    # Elbow at -pi/2 with the upper arm up: forearm and effector along -x_B.
    X, _ = (_np(v).ravel() for v in arm.fk([0, 0, -math.pi / 2, 0, 0, 0]))
    assert_allclose(X, [0.1, 0.2, 0.3 + d1 + a2] - RB[:, 0] * (a3 + d6), rtol=0, atol=1e-15)
    # Wrist: theta5 tilts the effector about the forearm's y axis by theta5.
    X, Phi = (_np(v).ravel() for v in arm.fk([0, 0, 0, 0, 0.3, 0]))
    w = np.array([0.1, 0.2, 0.3 + d1 + a2 + a3])
    z6 = RB @ [math.sin(0.3), 0, math.cos(0.3)]
    assert_allclose(X, w + d6 * z6, rtol=0, atol=1e-15)


@pytest.mark.parametrize(("elbow_up", "wrist_flip"), BRANCHES)
def test_ik_inverts_fk_on_the_branch(elbow_up, wrist_flip):
    arm = _arm(elbow_up, wrist_flip)
    rng = np.random.default_rng(0)
    for th in _branch_thetas(arm, rng, 50):
        X, Phi = arm.fk(th)
        th_ik = _np(arm.ik(X, Phi)).ravel()
        assert_allclose(_wrap(th_ik - th), 0.0, rtol=0, atol=1e-10)
        assert_allclose(arm.check_pose(_np(X).ravel(), _np(Phi).ravel()), th_ik, rtol=0, atol=0)


@pytest.mark.parametrize(("elbow_up", "wrist_flip"), BRANCHES)
def test_fk_inverts_ik_at_random_reachable_poses(elbow_up, wrist_flip):
    """Poses drawn in the workspace (not from joint angles): FK(IK(x)) = x."""
    arm = _arm(elbow_up, wrist_flip)
    rng = np.random.default_rng(1)
    RB = _np(rot_rpy(arm.base_rpy))
    shoulder = np.asarray(arm.base_position) + RB @ [0, 0, arm.d1]
    n = 0
    while n < 50:
        Phi = rng.uniform([-3.0, -1.4, -3.0], [3.0, 1.4, 3.0])
        d = rng.standard_normal(3)
        w = shoulder + rng.uniform(0.1, 0.95) * arm.reach * d / np.linalg.norm(d)
        X = w + arm.d6 * _np(rot_rpy(Phi))[:, 2]
        try:
            arm.check_pose(X, Phi, tol=0.05)
        except ValueError:
            continue
        n += 1
        Xf, Phif = (_np(v).ravel() for v in arm.fk(arm.ik(X, Phi)))
        assert_allclose(Xf, X, rtol=0, atol=1e-10)
        assert_allclose(_wrap(Phif - Phi), 0.0, rtol=0, atol=1e-10)


def test_jacobian_matches_finite_differences():
    arm = _arm()
    rng = np.random.default_rng(2)
    t = ca.SX.sym("t", 6)
    fk = ca.Function("fk6", [t], [ca.vertcat(*arm.fk(t))])
    h = 1e-6
    for th in _branch_thetas(arm, rng, 5):
        J = _np(arm.jacobian(th))
        Jfd = np.column_stack(
            [(_np(fk(th + h * e)) - _np(fk(th - h * e))).ravel() / (2 * h) for e in np.eye(6)]
        )
        assert_allclose(J, Jfd, rtol=0, atol=1e-8)


# ------------------------------------------------------------------ dynamics
def test_operational_mass_matrix_is_J_invT_M_theta_J_inv():
    arm = _arm()
    oracle = JointModel(arm)
    th_s, thd_s = ca.SX.sym("th", 6), ca.SX.sym("thd", 6)
    T, _ = arm.joint_energy(th_s, thd_s, ca.DM(G0))
    M_hess = ca.Function("M_hess", [th_s], [ca.hessian(T, thd_s)[0]])
    rng = np.random.default_rng(3)
    for _ in range(10):
        th, X, Phi, xd, J = _operational_sample(arm, rng)
        M_theta = oracle(th, np.zeros(6))[0]
        # The library's joint-space kinetic energy has the oracle's mass matrix.
        assert_allclose(_np(M_hess(th)), M_theta, rtol=0, atol=1e-12)
        M = _np(arm.operational_terms(X, Phi, xd[:3], xd[3:], G0)[0])
        Jinv = np.linalg.inv(J)
        expect = Jinv.T @ M_theta @ Jinv
        assert_allclose(M, expect, rtol=1e-10, atol=1e-10 * np.abs(expect).max())
        assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 0
        # And kinetic energy = 1/2 x'^T M x' = 1/2 theta'^T M_theta theta'.
        kin = float(arm.operational_energy(X, Phi, xd[:3], xd[3:], G0)[0])
        thd = np.linalg.solve(J, xd)
        assert_allclose(kin, 0.5 * xd @ M @ xd, rtol=1e-12)
        assert_allclose(kin, 0.5 * thd @ M_theta @ thd, rtol=1e-10)


@pytest.mark.parametrize(("elbow_up", "wrist_flip"), [(True, False), (False, True)])
def test_operational_equations_are_the_joint_space_equations(elbow_up, wrist_flip):
    """M x'' + V + G - J^-T tau = J^-T (M_th th'' + C_th + G_th - tau) at random states."""
    arm = _arm(elbow_up, wrist_flip)
    oracle = JointModel(arm)
    rng = np.random.default_rng(4)
    for _ in range(10):
        th, X, Phi, xd, J = _operational_sample(arm, rng)
        xdd = rng.standard_normal(6)
        tau = 20.0 * rng.standard_normal(6)
        M, V, G, JinvT = (_np(a) for a in arm.operational_terms(X, Phi, xd[:3], xd[3:], G0))
        lhs = M @ xdd + V.ravel() + G.ravel() - JinvT @ tau
        thd = np.linalg.solve(J, xd)
        thdd = np.linalg.solve(J, xdd - _np(oracle.jdot(th, thd)).ravel())
        Mt, Ct, Gt, _ = oracle(th, thd)
        rhs = np.linalg.solve(J.T, Mt @ thdd + Ct.ravel() + Gt.ravel() - tau)
        assert_allclose(JinvT, np.linalg.inv(J).T, rtol=0, atol=1e-10 * np.abs(JinvT).max())
        assert_allclose(lhs, rhs, rtol=0, atol=1e-8 * max(1.0, np.abs(rhs).max()))
        # Gravity alone: G = J^-T G_theta, and the potential matches -sum m g . c.
        assert_allclose(G.ravel(), np.linalg.solve(J.T, Gt.ravel()), rtol=0, atol=1e-9)


def _hanging_arm() -> tuple[JointArm, np.ndarray]:
    """A wall-mounted arm hanging near its (non-singular) stable equilibrium.

    The base's z axis is horizontal (roll pi/2) and the forearm carries its mass 0.35 m
    off its axis (a counterweight), so the arm hangs with the elbow bent (theta3 ~ -0.5)
    and the wrist tilted (theta5 ~ 0.47), far from every singularity. A free arm started
    anywhere else falls through the shoulder, elbow or wrist singularity within a second,
    where operational coordinates break down.
    """
    links = list(JointArm.puma_like().links)
    links[2] = RigidBody.box(2.0, 0.06, 0.06, 0.4, com=(0.35, 0.0, 0.2))
    links[3] = RigidBody.box(0.5, 0.06, 0.06, 0.06, com=(0.0, 0.04, 0.0))
    arm = JointArm(
        tuple(links),
        base_position=(0.0, 0.0, 1.2),
        base_rpy=(math.pi / 2, 0.0, 0.0),
        elbow_up=False,
        wrist_flip=False,
        name="hanging",
    )
    equilibrium = np.array([-math.pi / 2, math.pi / 2, -0.5004, -0.4006, 0.4665, 0.1])
    return arm, equilibrium


def test_passive_arm_conserves_energy():
    """tau = 0, gravity on, integrated in x = (X, Phi) by CVODES for 2 s."""
    arm, eq = _hanging_arm()
    rng = np.random.default_rng(0)
    th0 = eq + 0.1 * rng.uniform(-1, 1, 6)
    thd0 = 0.3 * rng.uniform(-1, 1, 6)
    z = ca.SX.sym("z", 12)
    M, V, G, _ = arm.operational_terms(z[:3], z[3:6], z[6:9], z[9:12], G0)
    ode = ca.vertcat(z[6:12], ca.solve(M, -V - G))
    X, Phi = (_np(v).ravel() for v in arm.fk(th0))
    z0 = np.concatenate([X, Phi, _np(arm.jacobian(th0)) @ thd0])
    grid = np.linspace(0.0, 2.0, 41)
    opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 20000}
    F = ca.integrator("free_arm", "cvodes", {"x": z, "ode": ode}, 0.0, grid[1:], opts)
    Z = np.hstack([z0[:, None], _np(F(x0=z0)["xf"])])
    E = np.array(
        [[float(e) for e in arm.operational_energy(*np.split(Z[:, k], 4), G0)] for k in range(41)]
    )
    tot = E.sum(axis=1)
    # A real motion: kinetic energy up to ~0.2 J traded with the potential.
    assert E[:, 0].max() > 0.1 and np.ptp(E[:, 1]) > 0.1
    assert_allclose(tot, tot[0], rtol=0, atol=1e-8 * np.abs(E).max())
    # Stricter: relative to the energy exchanged, not to the (arbitrary) potential level.
    assert_allclose(tot, tot[0], rtol=0, atol=1e-8 * np.ptp(E[:, 1]))
    # It stayed clear of the singularities (else the check above would be meaningless).
    sm = arm.pose_singularity_measures.map(41)(Z[:3], Z[3:6])
    assert min(float(np.min(_np(v))) for v in sm[1:]) > 0.3


# ------------------------------------------------------------------ errors
def test_check_pose_errors():
    arm = _arm()
    RB = _np(rot_rpy(arm.base_rpy))
    shoulder = np.asarray(arm.base_position) + RB @ [0, 0, arm.d1]
    Phi = np.array([0.3, 0.2, -0.5])
    z6 = _np(rot_rpy(Phi))[:, 2]
    d = np.array([0.6, 0.0, 0.8])
    X = shoulder + 0.9 * d + arm.d6 * z6
    with pytest.raises(ValueError, match=r"out of reach.* 0\.1 m beyond the reach"):
        arm.check_pose(X, Phi)
    # Stretched arm, wrist singularity and shoulder singularity from joint angles.
    for th, what in (
        ([0.3, 0.5, 1e-7, 0.2, 0.6, 0.1], "elbow singularity"),
        ([0.3, 0.5, 1.0, 0.2, 0.0, 0.1], "wrist singularity"),
        ([0.3, 0.5, -1.0, 0.2, 0.6, 0.1], "shoulder singularity"),
    ):
        X, Phi = (_np(v).ravel() for v in arm.fk(th))
        with pytest.raises(ValueError, match=what):
            arm.check_pose(X, Phi)
    with pytest.raises(ValueError, match="roll-pitch-yaw"):
        arm.check_pose(X, [0.0, math.pi / 2, 0.0])
    short = JointArm(arm.links, a2=0.4, a3=0.2)
    with pytest.raises(ValueError, match="too close"):
        short.check_pose([0.0, 0.0, 0.35], [0.0, 0.0, 0.0])


def test_invalid_link_data():
    links = JointArm.puma_like().links
    with pytest.raises(ValueError, match="6 RigidBody"):
        JointArm(links[:5])
    with pytest.raises(ValueError, match="6 RigidBody"):
        JointArm((*links[:5], "plate"))
    with pytest.raises(ValueError, match="a2 must be > 0"):
        JointArm(links, a2=0.0)
    with pytest.raises(ValueError, match="d1 must be >= 0"):
        JointArm(links, d1=-0.1)
    with pytest.raises(ValueError, match="d6 must be finite"):
        JointArm(links, d6=math.nan)
    with pytest.raises(ValueError, match="base_position must have shape"):
        JointArm(links, base_position=(0.0, 0.0))
    with pytest.raises(ValueError, match="name"):
        JointArm(links, name="arm 1")
    with pytest.raises(ValueError, match="inertia"):
        RigidBody(1.0, ((1, 0, 0), (0, -1, 0), (0, 0, 1)))


def test_function_names():
    arm = JointArm.puma_like(name="left")
    expect = {
        "fk": ("left_fk", ["theta"], ["X", "Phi"]),
        "ik": ("left_ik", ["X", "Phi"], ["theta"]),
        "jacobian": ("left_jacobian", ["theta"], ["J"]),
        "joint_energy": (
            "left_joint_energy",
            ["theta", "thetad", "gravity"],
            ["kinetic", "potential"],
        ),
        "energy_function": (
            "left_energy",
            ["X", "Phi", "Xd", "Phid", "gravity"],
            ["kinetic", "potential"],
        ),
        "lagrange_function": (
            "left_lagrange",
            ["X", "Phi", "Xd", "Phid", "gravity"],
            ["M", "V", "G", "JinvT"],
        ),
        "pose_singularity_measures": (
            "left_singularity_measures",
            ["X", "Phi"],
            ["reach_margin", "sin3", "sin5", "shoulder"],
        ),
    }
    for attr, (name, ins, outs) in expect.items():
        fn = getattr(arm, attr)
        assert (fn.name(), fn.name_in(), fn.name_out()) == (name, ins, outs)
