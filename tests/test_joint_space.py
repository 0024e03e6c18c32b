"""Joint-space arms in the two-arm system: two PUMA-like JointArms (casroll.arms.joint).

The arms' coordinates in ``q`` are their joint angles and ``tau`` their joint torques.
Oracles: the joint-space model of ``tests/test_joint_arm.py`` (geometric Jacobians,
Christoffel Coriolis, ``-sum m J^T g`` gravity; none of the arm's Lagrangian code), energy
conservation of the passive system, and the closed-form error dynamics.
"""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_joint_arm import JointModel

from casroll.arms.joint import PATH_MIN, JointArm
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.geometry import Plane, Sphere
from casroll.model.rigid import RigidBody, rot_rpy
from casroll.model.system import TwoArmSystem
from casroll.scenario.tasks import centering_task
from casroll.sim.checks import SimulationError
from casroll.sim.simulator import Simulator


def _np(v):
    return np.array(v, dtype=float)


def _puma_pair(gravity=(0.0, 0.0, -9.81), name="puma"):
    arm1 = JointArm.puma_like((0.0, 0.6, 0.3), (0.0, 0.0, -math.pi / 2), wrist_flip=True, name="a1")
    arm2 = JointArm.puma_like((0.0, -0.6, 0.3), (0.0, 0.0, math.pi / 2), wrist_flip=True, name="a2")
    return TwoArmSystem(
        Plane(), Sphere(0.1), Plane(), RigidBody.solid_sphere(2.0, 0.1), arm1, arm2, gravity, name
    )


@pytest.fixture(scope="module")
def run():
    system = _puma_pair()
    task = centering_task(system)
    tracker = Tracker(system, OUTPUT_I)
    result = Simulator(tracker, dt=1e-3).run(task.x0, task.reference, 1.0, every=50)
    return system, task, tracker, result


def test_layout_names_the_joints(run):
    system = run[0]
    L = system.layout
    assert L.q.names[L.q["arm1"]] == tuple(f"arm1.theta{i}" for i in range(1, 7))
    assert L.tau.names[L.tau["arm2"]][0] == "tau[arm2.theta1]"
    assert (L.nq, L.nnu, L.nx, L.ntau) == (18, 10, 38, 12)


def test_initial_state_is_the_closed_form_ik(run):
    system, task = run[0], run[1]
    x0 = task.x0
    L = system.layout.x
    poses = system.effector_poses(x0[L["q"]])
    for k, arm in enumerate(system.arms):
        th = x0[L[f"arm{k + 1}"]]
        p, _R = (_np(v) for v in arm.fk(th))
        assert_allclose(p.ravel(), _np(poses[2 * k]).ravel(), atol=1e-14)
    assert max(system.consistency(x0).values()) < 1e-12


def test_tracker_closes_the_loop_with_joint_torques(run):
    system, _, _tracker, result = run
    L = system.layout
    for name, value in result.max_residuals().items():
        assert value <= 1e-9, name
    assert np.abs(result.error[-1]).max() < 5e-3
    oracles = [JointModel(system.arm1), JointModel(system.arm2)]
    for k in (0, len(result.t) // 2, len(result.t) - 1):
        x, tau = result.x[k], result.tau[k]
        lam, qdd = (_np(v).ravel() for v in system.contact_forces(x, tau))
        q, U, nu = x[L.x["q"]], x[L.x["U"]], x[L.x["nu"]]
        qd = _np(system.S1(q, U)) @ nu
        geo = system.contact_frames
        for c, (arm, oracle) in enumerate(zip(system.arms, oracles, strict=True)):
            blk = L.q[f"arm{c + 1}"]
            th, thd, thdd = q[blk], qd[blk], qdd[blk]
            Mt, Ct, Gt, _ = oracle(th, thd)
            # The object's force on the effector at the contact point, by numbers.
            fr = geo(ca.DM(q), ca.DM(U), c)
            C, pc = _np(ca.evalf(fr.C_obj)), _np(ca.evalf(fr.p_obj)).ravel()
            lc = lam[L.lam[f"contact{c + 1}"]]
            f = -C @ lc[:3]
            m_n = -lc[3] * C[:, 2]
            # The effector's geometric Jacobian by finite differences of the FK (oracle).
            Jv, Jw = _fd_jacobians(arm, th)
            p6 = _np(arm.fk(th)[0]).ravel()
            tau_ext = Jv.T @ f + Jw.T @ (np.cross(pc - p6, f) + m_n)
            expect = Mt @ thdd + Ct.ravel() + Gt.ravel() - tau_ext
            tau_c = tau[L.tau[f"arm{c + 1}"]]
            assert_allclose(tau_c, expect, rtol=0, atol=2e-6 * np.abs(tau_c).max())


def _fd_jacobians(arm, th, h=1e-6):
    """Jv, Jw (3x6 each) of link 6 by central differences of the link frames."""
    Jv, Jw = np.zeros((3, 6)), np.zeros((3, 6))
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        pp, Rp = (_np(ca.evalf(v)) for v in arm.link_frames(th + d)[-1])
        pm, Rm = (_np(ca.evalf(v)) for v in arm.link_frames(th - d)[-1])
        Jv[:, i] = (pp - pm).ravel() / (2 * h)
        W = (Rp - Rm) / (2 * h) @ _np(ca.evalf(arm.link_frames(th)[-1][1])).T
        Jw[:, i] = [W[2, 1], W[0, 2], W[1, 0]]
    return Jv, Jw


def test_error_dynamics_are_the_designed_linear_ones(run):
    """e'' + Kd e' + Kp e = 0 along the closed loop, from the tracker's own y, y', y''."""
    system, task, tracker, result = run
    P = tracker.layout.params
    p = tracker.params()
    kp, kd = p[P["Kp"]], p[P["Kd"]]
    x = result.x[10]
    t = result.t[10]
    yd, yd1, yd2 = task.reference.at(t)
    xdot = _np(tracker.closed_loop(x, yd, yd1, yd2, p)).ravel()
    y, y1 = (_np(v).ravel() for v in tracker.output_fn(x))
    # y'' by a directional derivative of y' along xdot (the closed-loop vector field).
    xs = ca.SX.sym("x", system.layout.nx)
    ydot_fn = ca.Function("yd", [xs], [tracker.output_fn(xs)[1]])
    y2 = _np(ca.Function("y2", [xs], [ca.jtimes(ydot_fn(xs), xs, ca.DM(xdot))])(x)).ravel()
    e, e1, e2 = yd - y, yd1 - y1, yd2 - y2
    assert_allclose(e2 + kd * e1 + kp * e, 0.0, atol=1e-8)


def _passive(system, x0, T, n):
    L = system.layout
    x = ca.SX.sym("x", L.nx)
    grid = np.linspace(0.0, T, n)
    opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 50000}
    ode = system.xdot(x, ca.DM.zeros(L.ntau))
    F = ca.integrator("passive", "cvodes", {"x": x, "ode": ode}, 0.0, grid[1:], opts)
    return np.hstack([x0[:, None], _np(F(x0=x0)["xf"])])


@pytest.mark.slow
def test_passive_joint_space_system_conserves_energy():
    """tau = 0: with gravity over 0.3 s (the unpowered arms then collapse into the elbow
    singularity), without over 2 s; drift of the contact constraints <= 1e-9."""
    for g, T in (((0.0, 0.0, -9.81), 0.3), ((0.0, 0.0, 0.0), 2.0)):
        system = _puma_pair(g, name="passive")
        x0 = centering_task(system).x0
        L = system.layout.x
        x0[L["nu"]] = 0.1 * np.random.default_rng(1).standard_normal(system.layout.nnu)
        X = _passive(system, x0, T, 7)
        E = np.array([[float(e) for e in system.energy(X[:, k])] for k in range(7)])
        tot = E.sum(axis=1)
        assert E[:, 0].max() > 0.02
        assert_allclose(tot, tot[0], rtol=0, atol=1e-8 * np.abs(E).max())
        assert max(max(system.consistency(X[:, k]).values()) for k in range(7)) < 1e-9


def _wrist_margin(arm, w):
    """Reach margin ``a2 + a3 - |wrist centre - shoulder|`` [m], the shoulder ``d1`` above
    the base along the base z axis (by hand, not from the arm's measures)."""
    RB = _np(ca.evalf(rot_rpy(ca.DM(arm.base_rpy))))
    shoulder = np.asarray(arm.base_position) + RB @ [0.0, 0.0, arm.d1]
    return arm.a2 + arm.a3 - np.linalg.norm(np.asarray(w) - shoulder)


@pytest.mark.slow
def test_simulator_stops_at_an_arm_singularity(run):
    """Lifting the ball 0.9 m stretches the arms (reach a2 + a3 = 0.8 m): the run stops at
    the first step where an arm's elbow measure falls below PATH_MIN or leaves its branch,
    naming the arm and the time -- not before its reach margin (by hand from the link
    frames) is under 1 cm.

    (In joint coordinates the rigid-rise prediction of the operational test does not hold
    here: near full stretch the contacts on the ball, zero dynamics of output I, roll and
    turn the plates, so the wrist centres stop rising with the ball; the stop is located
    on an unchecked run of the same loop instead.)
    """
    system = run[0]
    task = centering_task(system, lift=0.9, T=2.0, move_time=2.0)
    sim = Simulator(Tracker(system, OUTPUT_I), dt=1e-3)
    free = sim.run(task.x0, task.reference, 1.45, every=1, check=False)
    L = system.layout.x
    # Elbow-up arms: sin(theta3) > 0 on their branch; an RK4 step can jump across the
    # stretched configuration (theta3 ~ sqrt(margin) moves fast there), so leaving the
    # branch counts as reaching the singularity.
    s3 = np.stack([np.sin(free.x[:, L[f"arm{k}"]][:, 2]) for k in (1, 2)], axis=1)
    hit = s3 < PATH_MIN
    first = int(np.argmax(np.any(hit, axis=1)))
    assert first > 0 and np.all(np.isfinite(free.x[: first + 1]))
    k_arm = int(np.argmax(hit[first]))
    arm = system.arms[k_arm]
    w = _np(ca.evalf(arm.link_frames(free.x[first, L[f"arm{k_arm + 1}"]])[3][0])).ravel()
    assert _wrist_margin(arm, w) < 1e-2  # really near full stretch
    with pytest.raises(SimulationError, match=r"t = ") as err:
        sim.run(task.x0, task.reference, task.T)
    msg = str(err.value)
    t_stop = float(re.findall(r"t = ([-+0-9.eE]+) s", msg)[0])
    assert t_stop == pytest.approx(free.t[first], abs=1e-9), msg
    assert f"arm {k_arm + 1}: arm '{arm.name}' reached a singularity" in msg
    assert "elbow" in msg
