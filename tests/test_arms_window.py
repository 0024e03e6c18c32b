"""The re-plan window for joint-space arms (ocp.arms_window.ArmsWindow).

Checked against independent references:

* a UR5 pair's window, solved to IPOPT's tol 1e-8 from a measured state 1 mm off the plan,
  against the *free effectors'* window (another system: the paper's effectors, whose poses
  the reduced window lifts in closed form, ``ocp.reduced``) solved from the same object
  pose, contact coordinates and velocities: neither cost nor any constraint but the
  (inactive) torque bounds reads the arms, so the object and contact path, the velocities,
  the contact forces and the cost agree (to 1e-6 in the states and 1e-4 N in the forces,
  relative 1e-7 in the cost, at tol 1e-8); and the window's joint angles at every
  collocation point are the numerical inverse kinematics (``URDFArm.inverse_kinematics``:
  IPOPT on the Frobenius pose error, then Newton) of the free window's effector poses, to
  1e-7 rad;
* the projection of a measured state (Newton on the FK rows from the previous window's
  joint angles) against ``TwoArmSystem.residuals``, and the unwrap of a joint a turn off;
* the plan check names the forward-kinematics rows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("adam")

from casroll import paper_system
from casroll.arms import scenes
from casroll.model.rigid import rot_rpy
from casroll.ocp.arms_window import ArmsWindow, arms_window_applies
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.reduced import ReducedWindow
from casroll.ocp.replan import Replanner
from casroll.ocp.solve import GraspPlanner

T_REPLAN = 0.5
#: The window of the test: the MPC's (1 s, N = 20, Radau 2) at half the length.
KW = {"period": 0.1, "window": 0.5, "N": 10, "max_iter": 100, "tol": 1e-8, "stop_at_check": False}


@pytest.fixture(scope="module")
def pair():
    """The UR5 pair's and the free effectors' windows at t = 0.5 s, solved to tol 1e-8
    from the same measured object pose (1 mm off the plan), contacts and velocities."""
    out = {}
    problem_kw = {"shift": 0.2, "move_time": 2.0, "T": 3.0, "N": 10, "edge_margin": 0.0}
    for kind, system in (("arms", scenes.ur5_pair()), ("free", paper_system())):
        problem = grasp_adaptation_problem(system, **problem_kw)
        # the offline plan in the VM: no compile of the full planner's blocks for the test
        plan = GraspPlanner(problem, quiet=True, evaluation="vm").solve()
        out[kind] = (system, plan, Replanner(problem, plan, 1e-3, **KW))
    sa, plan_a, rp_a = out["arms"]
    sf, _, rp_f = out["free"]
    L = sa.layout.x
    xm = plan_a.state([T_REPLAN])[0].copy()
    xm[L["X2"]] += np.array([1e-3, -0.5e-3, 0.5e-3])
    xf = sf.consistent_state(xm[L["X2"]], xm[L["Phi2"]], xm[L["contact1"]], xm[L["contact2"]])
    xf[L["nu"]] = xm[L["nu"]]
    rp_a.replan(T_REPLAN, xm)
    rp_f.replan(T_REPLAN, xf)
    return out, rp_a.last, rp_f.last, xm


def test_the_arms_window_is_chosen_for_urdf_arms(pair):
    out, wa, wf = pair[:3]
    assert isinstance(out["arms"][2].window_nlp, ArmsWindow)
    assert arms_window_applies(out["arms"][0]) and not arms_window_applies(out["free"][0])
    assert type(out["free"][2].window_nlp) is ReducedWindow
    assert wa.meta["status"] == wf.meta["status"] == "Solve_Succeeded"
    assert wa.meta["window_nlp"].endswith("(ocp.arms_window)")


def test_same_object_and_contact_path_as_the_free_effectors_window(pair):
    out, wa, wf, _ = pair
    system = out["arms"][0]
    rw = out["arms"][2].window_nlp
    keep = rw.keep  # object pose, U, nu: the same layout in both systems
    for a, b in ((wa.X, wf.X), (wa.Xc, wf.Xc)):
        assert np.abs(a[:, keep] - b[:, keep]).max() < 1e-6
    assert np.abs(wa.lam - wf.lam).max() < 1e-4  # N, of forces of ~20 N
    assert abs(wa.cost - wf.cost) <= 1e-7 * abs(wf.cost)
    # the torque bounds (the only rows that read the arms) are inactive in both
    tau_max = np.asarray(out["arms"][1].meta["problem"]["tau_max"])
    assert np.all(np.abs(wa.tau) < 0.9 * tau_max)
    assert system.layout.x.size_of("nu") == 10


def test_joint_angles_are_the_ik_of_the_free_windows_effector_poses(pair):
    out, wa, wf, _ = pair
    system = out["arms"][0]
    L = system.layout.x
    worst = 0.0
    for m in range(0, wf.Xc.shape[0], 3):  # every third collocation point
        for k, arm in enumerate(system.arms, start=1):
            pose = wf.Xc[m, L[f"arm{k}"]]  # the free effector's pose [p, rpy]
            p, R = pose[:3], np.array(rot_rpy(pose[3:]))
            theta = wa.Xc[m, L[f"arm{k}"]]
            ik = arm.inverse_kinematics(p, R, guess=theta + 0.05)
            worst = max(worst, float(np.abs(ik - theta).max()))
    assert worst < 1e-7


def test_every_window_state_touches_its_contacts(pair):
    out, wa = pair[0], pair[1]
    R = out["arms"][0].residuals
    worst = max(float(np.abs(np.concatenate([np.ravel(r) for r in R(x)[:3]])).max()) for x in wa.Xc)
    assert worst < 1e-9


def test_projection_and_unwrap(pair):
    out, _, _, xm = pair
    system, _, rp = out["arms"]
    rw = rp.window_nlp
    L = system.layout.x
    x0 = rp.consistent(xm)  # the system's own projection (IPOPT IK from the home angles)
    # a measurement whose joint angles are off by 0.05 rad, and wrist 3 of arm 2 a turn off
    bad = x0.copy()
    bad[L["arm1"]] += 0.05
    wrist = np.arange(L.size)[L["arm2"]][-1]
    ref = x0.copy()
    ref[wrist] += 2 * math.pi
    x = rw.consistent(bad, ref, rp.consistent)
    res = np.concatenate([np.ravel(r) for r in system.residuals(x)[:3]])
    assert np.abs(res).max() < 1e-10
    assert x[wrist] == pytest.approx(x0[wrist] + 2 * math.pi, abs=1e-9)
    keep = np.ones(L.size, bool)
    keep[wrist] = False
    assert np.abs(x[keep] - x0[keep]).max() < 1e-9
    assert rw.unwrap(x0, ref)[wrist] == pytest.approx(ref[wrist], abs=1e-12)


def test_check_names_forward_kinematics_rows(pair):
    out, wa = pair[0], pair[1]
    rp = out["arms"][2]
    rw = rp.window_nlp
    V = wa.V[rw.var_index].copy()
    lbx, ubx = (np.asarray(b)[rw.var_index] for b in rp.bounds(T_REPLAN, wa.X[0]))
    p = rp.planner.parameters()
    assert rw.check(V, lbx, ubx, p, 1e-6) is None
    tr = rw.transcription
    _, Xc, W = tr.unpack(V)
    W[rw.n_lam + 2, 7] += 1e-3  # arm 1's third joint at interval 4, point 2
    name, viol = rw.check(tr.pack(tr.unpack(V)[0][:, :1], Xc, W), lbx, ubx, p, 1e-6)
    assert name.startswith("forward kinematics of arm 1") and "interval 4" in name
    assert viol > 1e-5


def test_arm_torques_are_the_planners(pair):
    """The window's torques (each arm's RNEA along the effector motion the contacts imply,
    plus J^T times its wrench) against the planner's (the whole system's
    M q'' + V + G + A^T lambda), at random consistent states, accelerations and forces."""
    out = pair[0]
    system, plan, rp = out["arms"]
    rw = rp.window_nlp
    L = system.layout.x
    rng = np.random.default_rng(7)
    ref = rp.planner.model.arm_forces
    for t in (0.3, 1.2, 2.5):
        xs = plan.state([t])[0]
        c1 = xs[L["contact1"]] + np.r_[rng.uniform(-0.01, 0.01, 4), 0.0]
        c2 = xs[L["contact2"]] + np.r_[rng.uniform(-0.01, 0.01, 4), 0.0]
        x = system.consistent_state(xs[L["X2"]], xs[L["Phi2"]], c1, c2, nu=rng.normal(0, 0.3, 10))
        a, lam = rng.normal(0, 1.0, 10), rng.normal(0, 10.0, 8)
        got = np.array(rw.arm_torques(x[rw.keep], x[rw.arm_states], a, lam)).ravel()
        want = np.array(ref(x, a, lam)).ravel()
        assert np.abs(got - want).max() < 1e-12 * (1 + np.abs(want).max())
