"""Row (d)'s compiled period (casroll.mpc.est_step) against its Python path.

The same short closed loop of the robustness scenario (the tuned model mass, a push at
0.1 s, measurement noise) runs twice on the true plant: with the MPC's (d) period on the
Python path (numpy Kalman filter, numpy QP data, daqp through ``conic``, numpy least
squeeze) and as one compiled C function (the filter, the robust cone, the QP and the least
squeeze in CasADi's generated code). The torques of every period and the filter's read-outs
must agree to 1e-10 (relative to their scale); a single period in CasADi's virtual machine
equals the C one.
"""

from __future__ import annotations

import numpy as np
import pytest

SHORT = {"T": 1.2, "move_time": 1.0, "push_start": 0.5, "replan": False}
DURATION = 0.3  # s: 300 periods, the push (50 ms) from 0.1 s


@pytest.fixture(scope="module")
def setup():
    from casroll.control.law import Tracker
    from casroll.mpc import TruePlant
    from ocp.compare import plan_reference
    from ocp.robustness import Scenario, _scenario_problem, problem_output
    from ocp.solve import GraspPlanner

    sc = Scenario(**SHORT, seed=1)
    model, true_body, problem = _scenario_problem(sc)
    plan = GraspPlanner(problem, quiet=True).solve()
    ref = plan_reference(plan, model, dt=sc.control_period)
    tracker = Tracker(model, problem_output())
    plant = TruePlant(model, sc.control_period, body=true_body)
    return sc, problem, plan, ref, tracker, plant


def _controller(setup, fast):
    from ocp.robustness import ESTIMATED, scenario_controller

    sc, problem, plan, ref, tracker, _ = setup
    ctrl, _, _ = scenario_controller(sc, ESTIMATED, tracker, ref, problem, plan, record=True)
    ctrl.fast = fast
    return ctrl


SNAPSHOT_EVERY = 29  # C periods between the inputs and outputs kept for the former graph


def _snapshots(ctrl, keep: list):
    """Wrap the compiled period's trigger: every ``SNAPSHOT_EVERY``-th call's inputs and
    outputs copied into ``keep``."""
    step = ctrl._step
    buf, trigger, names = step._buf
    F = step.function
    count = [0]

    def kept():
        ins = [names[n].copy() for n in F.name_in()]
        trigger()
        if count[0] % SNAPSHOT_EVERY == 0:
            keep.append((ins, {n: names[n].copy() for n in F.name_out()}))
        count[0] += 1

    step.__dict__["_buf"] = (buf, kept, names)


@pytest.fixture(scope="module")
def loops(setup):
    from casroll.mpc import MeasurementNoise, Push, run_episode

    sc, _, plan, _, _, plant = setup
    out = {}
    for fast in (False, True):
        ctrl = _controller(setup, fast)
        keep: list = []
        if fast:
            _snapshots(ctrl, keep)
        noise = MeasurementNoise(sc.noise_contact, sc.noise_position, sc.noise_angle, sc.seed)
        push = Push(sc.push_force, 0.1, sc.push_duration)
        ep = run_episode(ctrl, plant, plan.X[0], DURATION, push=push, noise=noise)
        ctrl.snapshots = keep
        out[fast] = (ep, ctrl)
    return out


def test_the_compiled_period_equals_the_python_path(loops):
    (ep_py, c_py), (ep_c, c_c) = loops[False], loops[True]
    assert c_py._step is None
    n = len(ep_c.tau)
    # every period but the first (no prediction to update yet) ran in C
    assert c_c._step.c_calls >= n - 1
    scale = 1 + np.abs(ep_py.tau).max()
    assert np.abs(ep_c.tau - ep_py.tau).max() <= 1e-10 * scale
    for key in ("wrench", "lam_pred", "tightening", "squeeze", "nis", "mass", "lam_cov"):
        a = np.array([np.ravel(e[key]) for e in c_py.estimates[1:]], float)
        b = np.array([np.ravel(e[key]) for e in c_c.estimates[1:]], float)
        assert np.abs(a - b).max() <= 1e-10 * (1 + np.abs(a).max()), key
    post_a = np.array([e["posterior"][0] for e in c_py.estimates[1:]])
    post_b = np.array([e["posterior"][0] for e in c_c.estimates[1:]])
    assert np.abs(post_a - post_b).max() <= 1e-10 * (1 + np.abs(post_a).max())
    # the push was seen: the estimated wrench moved by more than 1 N while it acted
    w = np.array([e["wrench"] for e in c_c.estimates])
    assert np.abs(w - w[0]).max() > 1.0


def test_one_period_in_the_virtual_machine_equals_the_c_one(setup, loops):
    """The Function the C is generated from, evaluated by CasADi, from the filter state of
    the C loop's end: the same outputs (1e-10)."""
    import copy

    from casroll.mpc.est_step import FastEstimatedStep

    ep, ctrl = loops[True]
    est = ctrl.estimator
    x = ep.x_measured[-1]
    R = ctrl._ref.sample(ep.t[-1] + ctrl._horizon)
    xi = ctrl.integral.xi
    inputs = est.noise_inputs(x, ctrl._tau_prev)
    outs = []
    for compiled in (True, False):
        e = copy.deepcopy(est)
        e.__dict__.pop("functions", None)  # the copy loads its own library
        step = FastEstimatedStep(ctrl.qp, ctrl.tracker, e, ctrl.confidence, compiled=compiled)
        step.reset()
        o = step(x, R, xi, ctrl._s_ref, ctrl._tau_prev, inputs)
        assert o["ok"]
        outs.append({k: np.array(v, float).copy() for k, v in o.items() if k not in ("ok",)})
    keys = ("tau", "s_next", "P_next", "tightening", "force_offset", "nu_next", "G_next")
    for k in (*keys, "acc_cov_next"):
        a, b = outs[0][k], outs[1][k]
        assert np.abs(a - b).max() <= 1e-10 * (1 + np.abs(a).max()), k
    # the next update's pose-noise covariance computed in C equals the Python path's (the
    # estimator's compiled secant and numpy), and is a covariance
    C = est.noise_cov(inputs)
    Cc = outs[0]["acc_cov_next"].reshape(C.shape, order="F")
    assert np.abs(Cc - C).max() <= 1e-10 * np.abs(C).max()
    assert np.linalg.eigvalsh(0.5 * (Cc + Cc.T)).min() >= -1e-12 * np.abs(C).max()


def test_the_lean_period_equals_the_former_graph(setup, loops):
    """The compiled lean period (the default: the secant along the coordinates the
    accelerations depend on, the forces' wrench Jacobian alone, the QP matrix's zeros not
    stored, the KKT residual without transposed copies) against the former graph
    (``lean=False``) in CasADi's virtual machine, from the inputs of every 29th period of
    the closed loop above (the push included): every output equal (the same operations on
    the same numbers; measured bitwise equal, asserted to 1e-12 relative)."""
    import casadi as ca

    from casroll.mpc.est_step import estimated_step_function

    _, ctrl = loops[True]
    assert ctrl._step.lean and len(ctrl.snapshots) >= 10
    old = estimated_step_function(
        ctrl.qp, ctrl.tracker, ctrl.estimator, ctrl.confidence, lean=False
    )
    lean = ctrl._step.function
    assert lean.sparsity_out("w").size1() == old.sparsity_out("w").size1()
    worst = 0.0
    for ins, outs in ctrl.snapshots:
        ref = old.call([ca.DM(old.sparsity_in(i), a) for i, a in enumerate(ins)])
        for j, name in enumerate(old.name_out()):
            a = np.array(ca.densify(ref[j])).ravel(order="F")
            b = outs[name]
            worst = max(worst, np.abs(a - b).max() / (1 + np.abs(a).max()))
    assert worst <= 1e-12, worst
