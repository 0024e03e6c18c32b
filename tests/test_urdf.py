"""URDF arms (casroll.arms.urdf, adam-robotics) and the two-UR5 scene (casroll.arms.scenes).

Independent references: casroll's own joint-space terms of JointArm (written out as a
URDF), the UR5's published DH parameters, conservation of energy of the passive system,
the designed linear error dynamics, and hand-made bad inputs.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

pytest.importorskip("adam.casadi")

from casroll.arms import scenes
from casroll.arms.joint import JointArm
from casroll.arms.urdf import URDFArm, URDFError, data_file
from casroll.control.law import OUTPUT_I, Tracker
from casroll.scenario.tasks import centering_task
from casroll.sim.checks import SimulationError
from casroll.sim.simulator import Simulator

G0 = (0.0, 0.0, -9.81)


def _np(v):
    return np.array(v, dtype=float)


# ------------------------------------------------------------------ the URDF path
def test_puma_written_as_urdf_gives_casroll_joint_space_terms(tmp_path):
    """JointArm.puma_like() as a URDF: adam's M, J, FK (and bias) equal casroll's own."""
    ja = JointArm.puma_like((0.1, -0.2, 0.3), (0.2, -0.1, 0.7))
    f = tmp_path / "puma.urdf"
    f.write_text(ja.to_urdf())
    ua = URDFArm(f, "link6", root="base", base_position=ja.base_position, base_rpy=ja.base_rpy)
    rng = np.random.default_rng(0)
    for _ in range(5):
        th, thd = rng.uniform(-3, 3, 6), rng.normal(size=6)
        M, V, G = (_np(v) for v in ja.terms(th, thd, G0))
        Mu, Vu, Gu = (_np(v) for v in ua.terms(th, thd, G0))
        assert_allclose(Mu, M, rtol=0, atol=1e-12)
        assert_allclose(_np(ua.jacobian(th)), _np(ja.geometric_jacobian(th)), rtol=0, atol=1e-12)
        p, R = (_np(ca.evalf(v)) for v in ja.effector_pose(ca.DM(th)))
        pu, Ru = (_np(v) for v in ua.fk(th))
        assert_allclose(pu, p, rtol=0, atol=1e-12)
        assert_allclose(Ru, R, rtol=0, atol=1e-12)
        assert_allclose(Vu, V, rtol=0, atol=1e-11)
        assert_allclose(Gu, G, rtol=0, atol=1e-11)
        Tk, _ = ja.energy(th, thd, G0)
        Tu, _ = ua.energy(th, thd, G0)
        assert float(Tu) == pytest.approx(float(Tk), rel=1e-12)


def _dh(q):
    """The UR5's published (standard) DH chain, base -> flange."""
    d = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
    a = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
    alpha = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
    T = np.eye(4)
    for i in range(6):
        ct, st, ca_, sa = math.cos(q[i]), math.sin(q[i]), math.cos(alpha[i]), math.sin(alpha[i])
        T = T @ np.array(
            [
                [ct, -st * ca_, st * sa, a[i] * ct],
                [st, ct * ca_, -ct * sa, a[i] * st],
                [0.0, sa, ca_, d[i]],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return T


def test_ur5_fk_matches_its_published_dh_parameters():
    """FK(base_link -> tool0) = Rz(pi) DH(q) to 1e-9 (the URDF writes pi/2 as 1.57079632679)."""
    arm = URDFArm(data_file("ur5_robot.urdf"), "tool0", name="ur5")
    Rz = np.diag([-1.0, -1.0, 1.0, 1.0])
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 6)
        T = Rz @ _dh(q)
        p, R = (_np(v) for v in arm.fk(q))
        assert_allclose(p.ravel(), T[:3, 3], rtol=0, atol=1e-9)
        assert_allclose(R, T[:3, :3], rtol=0, atol=1e-9)
    assert arm.torque_limits == (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
    assert arm.joint_names[2] == "elbow_joint"


def test_ur5_jacobian_is_the_derivative_of_fk():
    arm = scenes.ur5(+1)
    th = np.array(scenes.UR5_HOME)
    J = _np(arm.jacobian(th))
    h = 1e-6
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        (pp, Rp), (pm, Rm) = ((_np(v) for v in arm.fk(th + s * d)) for s in (1, -1))
        assert_allclose((pp - pm).ravel() / (2 * h), J[:3, i], atol=1e-8)
        W = (Rp - Rm) / (2 * h) @ _np(arm.fk(th)[1]).T
        assert_allclose([W[2, 1], W[0, 2], W[1, 0]], J[3:, i], atol=1e-8)


# ------------------------------------------------------------------ bad input
def test_bad_urdf_input_names_the_file_or_frame(tmp_path):
    ur5 = data_file("ur5_robot.urdf")
    with pytest.raises(URDFError, match=r"URDF file .*nope\.urdf does not exist"):
        URDFArm(tmp_path / "nope.urdf", "tool0")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(URDFError, match=r"bad\.urdf is not valid XML"):
        URDFArm(bad, "a")
    with pytest.raises(URDFError, match=r"has no link 'tool9'; links: .*tool0"):
        URDFArm(ur5, "tool9")
    with pytest.raises(URDFError, match=r"5 revolute joints .*cannot move its effector in 6 DOF"):
        URDFArm(ur5, "wrist_3_link", root="shoulder_link")
    with pytest.raises(URDFError, match=r"no shipped URDF 'kuka\.urdf'"):
        data_file("kuka.urdf")
    with pytest.raises(URDFError, match=r"joint_limits: no joint 'knee'"):
        URDFArm(ur5, "tool0", joint_limits={"knee": (0.0, 1.0)})


def test_unreachable_initial_state_reports_residual_and_nearest_limit():
    system = scenes.ur5_pair()
    with pytest.raises(
        ValueError,
        match=r"cannot reach the effector pose .*IK residual "
        r"[0-9.e+-]+ m in position, [0-9.e+-]+ rad in orientation; nearest "
        r"joint limit: \w+ [0-9.e+-]+ rad from its (lower|upper) limit",
    ):
        system.consistent_state(
            (0.0, 0.0, 1.9), (0, 0, 0), (0, 0, 1.57, 1.57, 1.57), (0, 0, 1.57, -1.57, -1.57)
        )


# ------------------------------------------------------------------ two UR5s
@pytest.fixture(scope="module")
def ur5_run():
    system = scenes.ur5_pair()
    task = centering_task(system)
    tracker = Tracker(system, OUTPUT_I)
    result = Simulator(tracker, dt=1e-3).run(task.x0, task.reference, 1.0, every=20)
    return system, task, tracker, result


def test_two_ur5s_track_the_centering_task(ur5_run):
    system, _, _tracker, result = ur5_run
    for name, value in result.max_residuals().items():
        assert value <= 1e-9, name
    tau = np.abs(result.tau)
    limits = np.array(system.arm1.torque_limits + system.arm2.torque_limits)
    assert np.all(tau.max(axis=0) < limits)
    m = result.meta["min_arm_measures"]
    assert min(m["arm1"]["manipulability"], m["arm2"]["manipulability"]) > 0.02
    assert result.meta["layout"]["tau"]["labels"][0] == "tau[arm1.shoulder_pan_joint] [N m]"


def test_ur5_error_dynamics_are_the_designed_linear_ones(ur5_run):
    """e'' + Kd e' + Kp e = 0 at sampled states of the closed loop (y'' by jtimes)."""
    system, task, tracker, result = ur5_run
    P = tracker.layout.params
    p = tracker.params()
    kp, kd = p[P["Kp"]], p[P["Kd"]]
    xs = ca.SX.sym("x", system.layout.nx)
    y1 = tracker.output_fn(xs)[1]
    for k in (5, 25, 45):
        x, t = result.x[k], result.t[k]
        yd, yd1, yd2 = task.reference.at(t)
        xdot = tracker.closed_loop(x, yd, yd1, yd2, p)
        y, yv = (_np(v).ravel() for v in tracker.output_fn(x))
        y2 = _np(ca.Function("y2", [xs], [ca.jtimes(y1, xs, ca.DM(xdot))])(x)).ravel()
        assert_allclose((yd2 - y2) + kd * (yd1 - yv) + kp * (yd - y), 0.0, atol=1e-8)


def test_joint_limit_crossing_stops_naming_the_joint_and_time():
    """A wrist joint limited to within 0.05 rad of its start: the run stops at it."""
    base = scenes.ur5_pair()
    th0 = centering_task(base).x0[base.layout.x["arm1"]]
    j = "wrist_1_joint"
    lim = {j: (th0[3] - 0.05, th0[3] + 0.05)}
    arm1 = scenes.ur5(+1, joint_limits=lim)
    system = scenes.paper_system(name="ur5lim", arm1=arm1, arm2=scenes.ur5(-1))
    task = centering_task(system)
    sim = Simulator(Tracker(system, OUTPUT_I), dt=1e-3)
    with pytest.raises(
        SimulationError,
        match=rf"arm 1: arm 'ur5_1': joint {j} crossed its "
        r"(lower|upper) limit [-0-9.]+ rad at t = [0-9.]+ s",
    ):
        sim.run(task.x0, task.reference, task.T)


def _passive(system, x0, T, n):
    L = system.layout
    x = ca.SX.sym("x", L.nx)
    grid = np.linspace(0.0, T, n)
    opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000}
    ode = system.xdot(x, ca.DM.zeros(L.ntau))
    F = ca.integrator("passive", "cvodes", {"x": x, "ode": ode}, 0.0, grid[1:], opts)
    return np.hstack([x0[:, None], _np(F(x0=x0)["xf"])])


def test_passive_two_ur5s_without_gravity_conserve_energy():
    """tau = 0, no gravity, 5 s from the centering start with small random velocities."""
    system = scenes.ur5_pair(gravity=(0.0, 0.0, 0.0), name="ur5_free")
    L = system.layout
    x0 = centering_task(system).x0
    x0[L.x["nu"]] = 0.03 * np.random.default_rng(1).standard_normal(L.nnu)
    X = _passive(system, x0, 5.0, 11)
    E = np.array([[float(e) for e in system.energy(X[:, k])] for k in range(11)])
    assert E[:, 0].min() > 1e-3
    assert_allclose(E[:, 0], E[0, 0], rtol=1e-8, atol=0)
    assert max(max(system.consistency(X[:, k]).values()) for k in range(11)) <= 1e-9


@pytest.mark.slow
def test_planner_bounds_ur5_joint_torques_and_they_drive_the_forward_dynamics():
    """The plan's joint torques (inverse dynamics, bounded by the URDF efforts) fed to the
    forward dynamics xdot(x, tau) reproduce the plan's accelerations nu' = a."""
    from ocp.problem import grasp_adaptation_problem
    from ocp.solve import GraspPlanner

    system = scenes.ur5_pair()
    pb = grasp_adaptation_problem(system, N=10)
    assert pb.tau_max == system.arm1.torque_limits + system.arm2.torque_limits
    # In CasADi's VM: 2.7 s, where compiling the UR5 pair's planner blocks cold took ~110 s
    # of CI (compiled = VM is held on the paper model, tests/test_ocp_compiled.py).
    plan = GraspPlanner(pb, quiet=True, evaluation="vm").solve()
    assert plan.success
    assert np.all(np.abs(plan.tau) <= np.array(pb.tau_max) * (1 + 1e-6))
    L = system.layout
    for k in (3, 15, 27):
        xdot = _np(system.xdot(plan.Xc[k], plan.tau[k])).ravel()
        assert_allclose(xdot[L.x["nu"]], plan.a[k], rtol=0, atol=1e-5)


def test_singularity_crossing_stops_naming_the_joint_and_time(ur5_run):
    """Lifting the ball 0.9 m stretches the UR5s: the run stops at the singularity."""
    system = ur5_run[0]
    task = centering_task(system, lift=0.9, T=2.0, move_time=2.0)
    sim = Simulator(Tracker(system, OUTPUT_I), dt=1e-3)
    with pytest.raises(
        SimulationError,
        match=r"arm [12]: arm 'ur5_[12]' reached a singularity at "
        r"t = [0-9.]+ s: manipulability .* mostly \w+_joint \(\d+ %\)",
    ):
        sim.run(task.x0, task.reference, task.T)


@pytest.mark.parametrize(("support", "T"), [(0.0, 1.0), (1.0, 2.0)])
def test_two_ur5s_under_gravity_compensation_conserve_energy(support, T):
    """Gravity on, arms gravity-compensated: tau = G_arm(theta) + J_z^T F (adam's RNEA
    gravity torques, plus with ``support = 1`` a vertical force F = m_o g / 2 on each
    effector through the Jacobian's z row). Both are gradients of potentials
    (P_arm(theta) and F z_eff(theta)), so their power is d/dt of them and the closed form
    is ``K + P - P_arm1 - P_arm2 - F (z_eff1 + z_eff2) = const``: without support the arms
    act weightless and only the ball's weight moves the system (it falls; 1 s before the
    arms near a singularity, 1.17 s); with support the pair floats (2 s, away from
    singularities). The check ties adam's gravity torques to the CoM potential and the
    Jacobian to FK. Constraint drift <= 1e-9 m."""
    system = scenes.ur5_pair(name="ur5_gc")
    L, g = system.layout, system.gravity
    arms = ((1, system.arm1), (2, system.arm2))
    F_up = support * 0.5 * system.obj_body.mass * float(np.linalg.norm(g))
    x = ca.SX.sym("x", L.nx)
    tau, W = [], 0
    for k, arm in arms:
        th = x[L.x[f"arm{k}"]]
        G = arm.terms(th, ca.SX.zeros(arm.n), g)[2]
        tau.append(G + arm.jacobian(th)[2, :].T * F_up)
        W += arm.energy(th, ca.SX.zeros(arm.n), g)[1] + F_up * arm.fk(th)[0][2]
    K, P = system.energy(x)
    conserved = ca.Function("conserved", [x], [K + P - W, K])
    x0 = centering_task(system).x0
    x0[L.x["nu"]] = 0.03 * np.random.default_rng(1).standard_normal(L.nnu)
    n = 11
    grid = np.linspace(0.0, T, n)
    opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000}
    ode = {"x": x, "ode": system.xdot(x, ca.vertcat(*tau))}
    F = ca.integrator("compensated", "cvodes", ode, 0.0, grid[1:], opts)
    X = np.hstack([x0[:, None], _np(F(x0=x0)["xf"])])
    E = np.array([[float(v) for v in conserved(X[:, k])] for k in range(n)])
    scale = max(abs(float(v)) for v in system.energy(x0))  # the largest energy term [J]
    assert np.ptp(E[:, 1]) > 1e-3 * E[0, 1]  # the motion is not trivial
    assert_allclose(E[:, 0], E[0, 0], rtol=0, atol=1e-8 * scale)
    assert max(max(system.consistency(X[:, k]).values()) for k in range(n)) <= 1e-9
    for k, arm in arms:  # away from singularities and joint limits all along
        for j in range(n):
            arm.check(X[L.x[f"arm{k}"], j])
