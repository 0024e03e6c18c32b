"""The MPC's force maps and torque bounds with joint-space arms (a UR5 pair).

* The affine maps (``casroll.mpc.maps.affine_maps``: the law's joint torques and contact
  forces as affine maps of the commanded output acceleration and the squeeze) are the law:
  ``law(x, y, y', v) = (tau_c + Tv v + s t_s, lam_c + Lv v + s e_s)`` at the law's squeeze
  (1e-9), at random consistent states of the pair (IK from the scene's home angles).
* The squeeze's torques are the contact forces mapped through the arms' Jacobians: a
  squeeze moves nothing, so ``t_s`` of arm k is ``J_p(theta)^T F + J_w(theta)^T M`` for the
  squeeze's force ``F`` and normal moment ``M`` (world axes) of arm k on the object at the
  contact point, with ``J_p``, ``J_w`` central finite differences of the arm's forward
  kinematics (the effector's material point at the contact, its rotation) -- not the
  system's constraint matrix the maps are built from (1e-6 relative).
* The scenario's MPC bounds the joint torques by the arms' own limits (the URDF's efforts),
  as the plan does, not by the free effectors' 100 N / 20 N m.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("adam")

from casroll.arms import scenes
from casroll.control.law import OUTPUT_II, Tracker
from casroll.model.layout import LAMBDA
from casroll.model.rigid import rot_rpy
from casroll.mpc.maps import affine_maps
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.robustness import Scenario, scenario_controller
from casroll.scenario.tasks import grasp_adaptation_task


@pytest.fixture(scope="module")
def ur5():
    system = scenes.ur5_pair()
    task = grasp_adaptation_task(system)
    tracker = Tracker(system, OUTPUT_II)
    return system, task, tracker, affine_maps(tracker)


def _states(system, task, n, seed=0):
    rng = np.random.default_rng(seed)
    X = system.layout.x
    out = []
    for _ in range(n):
        x0 = task.x0
        c1 = x0[X["contact1"]] + np.r_[rng.uniform(-0.02, 0.02, 2), rng.uniform(0, 0.3, 2), 0]
        c2 = x0[X["contact2"]] + np.r_[rng.uniform(-0.02, 0.02, 2), rng.uniform(0, 0.3, 2), 0]
        Phi2 = x0[X["Phi2"]] + rng.uniform(-0.1, 0.1, 3)
        x = system.consistent_state(x0[X["X2"]], Phi2, c1, c2)
        x[X["nu"]] = rng.normal(0, 0.1, X.size_of("nu"))
        out.append(x)
    return out


def _maps(fn, x):
    return [np.array(m) for m in fn(x)]


def test_affine_maps_are_the_law_for_arms(ur5):
    system, task, tr, maps_fn = ur5
    rng = np.random.default_rng(4)
    p = Tracker.params()
    for x in _states(system, task, 3):
        lam_c, Lv, e_s, tau_c, Tv, t_s = _maps(maps_fn, x)
        assert Tv.shape == (12, 10) and tau_c.size == 12  # the 12 joint torques
        y, y1 = (np.array(o).ravel() for o in tr.output_fn(x))
        v = rng.normal(0, 2.0, 10)
        tau, lam, _ = (np.array(o).ravel() for o in tr.law(x, y, y1, v, p))
        la, ta = lam_c.ravel() + Lv @ v, tau_c.ravel() + Tv @ v
        s = float(np.dot(lam - la, e_s.ravel()) / np.dot(e_s.ravel(), e_s.ravel()))
        assert np.abs(la + s * e_s.ravel() - lam).max() < 1e-9 * (1 + np.abs(lam).max())
        assert np.abs(ta + s * t_s.ravel() - tau).max() < 1e-9 * (1 + np.abs(tau).max())


def _fd_jacobians(arm, theta, pc, h=1e-6):
    """``(J_p (3, n), J_w (3, n))`` of the effector's material point at ``pc`` and of its
    rotation, by central differences of the arm's forward kinematics."""
    p0, R0 = (np.array(a) for a in arm.fk(theta))
    r = R0.T @ (pc - p0.ravel())  # the contact point in the effector's frame
    Jp, Jw = np.zeros((3, arm.n)), np.zeros((3, arm.n))
    for i in range(arm.n):
        e = np.zeros(arm.n)
        e[i] = h
        (pa, Ra), (pb, Rb) = ([np.array(a) for a in arm.fk(theta + s * e)] for s in (1, -1))
        Jp[:, i] = ((pa.ravel() + Ra @ r) - (pb.ravel() + Rb @ r)) / (2 * h)
        W = (Ra - Rb) / (2 * h) @ R0.T  # skew(w)
        Jw[:, i] = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
    return Jp, Jw


def test_squeeze_torques_are_the_contact_jacobians_transposed(ur5):
    system, task, _, maps_fn = ur5
    X = system.layout.x
    for x in _states(system, task, 2, seed=1):
        e_s, t_s = (np.ravel(m) for m in np.array(_maps(maps_fn, x), dtype=object)[[2, 5]])
        R2 = np.array(rot_rpy(x[X["Phi2"]]))
        for k, (arm, b_obj) in enumerate(zip(system.arms, ("U2", "U4"), strict=True), start=1):
            u, v = x[X[b_obj]]
            pc_local = np.array(system.obj.point(u, v), float).ravel()
            C = R2 @ np.array(system.obj.frame(u, v), float)  # the object's contact frame
            pc = x[X["X2"]] + R2 @ pc_local
            F = C @ e_s[LAMBDA.indices((f"F{k}x", f"F{k}y", f"F{k}z"))]
            M = C[:, 2] * e_s[LAMBDA.index(f"M{k}z")]
            Jp, Jw = _fd_jacobians(arm, x[X[f"arm{k}"]], pc)
            want = Jp.T @ F + Jw.T @ M
            got = t_s[6 * (k - 1) : 6 * k]
            assert np.abs(got - want).max() < 1e-6 * (1 + np.abs(want).max()), (k, got, want)


def test_scenario_mpc_bounds_the_arms_joint_torques(ur5):
    system, _, tracker, _ = ur5
    problem = grasp_adaptation_problem(system, N=4, T=0.4, move_time=0.3, shift=0.03)
    sc = replace(Scenario(), replan=False)
    ctrl, _, _ = scenario_controller(sc, "mpc+replan", tracker, None, problem, None)
    limits = np.array([a.torque_limits for a in system.arms]).ravel()
    assert np.array_equal(np.array(ctrl.qp.tau_max), limits)
    assert tuple(problem.tau_max) == tuple(limits)
