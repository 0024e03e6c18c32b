"""Sweeps with joint-space arms (issue 26, item 3): the compiled loop over the system's own
layout, the parametric plant of the PUMA pair, and the arms' joint limits and singularity
measures among the failure causes.

The references are independent of the sweep's loop: a single ``Simulator.run`` on a
``TwoArmSystem`` plant of the true mass (Lagrangian object terms, SX virtual machine) for
the run without a push, and a Python RK4 loop for the pushed run whose push enters through
the system's own ``M``, ``S1`` and ``A`` (``nu' += (S1^T M S1)^-1 S1^T Q_w``), not through
the parametric plant's Newton-Euler rows."""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import pytest

from casroll.control.forces import force_measures
from casroll.control.law import Tracker
from casroll.model.rigid import W_rpy, rot_rpy
from casroll.scenario.config import build_system
from casroll.sim.simulator import Simulator, reference_layout
from casroll.sweep import load_sweep, run_sweep
from casroll.sweep.loop import METRICS, ClosedLoop
from casroll.sweep.report import classify
from casroll.sweep.runs import Setup
from casroll.sweep.spec import _SUCCESS

T, PUSH_ON, PUSH_OFF = 0.05, 0.01, 0.03
SWEEP = {
    "sweep": {"task": "centering", "runs": 2, "seed": 3},
    "parameters": {
        "mass_error": {"dist": "uniform", "low": -0.2, "high": 0.3},
        "push_fy": {"dist": "grid", "values": [0.0, 8.0]},  # run 0 unpushed, run 1 pushed
    },
    "fixed": {"push_start": PUSH_ON, "push_duration": PUSH_OFF - PUSH_ON},
}


@pytest.fixture(scope="module")
def puma(tmp_path_factory):
    spec = load_sweep(SWEEP, overrides=["model.arms=puma", f"simulate.T={T}"])
    res = run_sweep(spec, tmp_path_factory.mktemp("puma"), executor="serial", figures=False)
    return spec, Setup(spec), res.rows


def _plant(spec, mass_error: float):
    cfg = copy.deepcopy(spec.config)
    cfg["model"]["object_mass"] = cfg["model"]["object_mass"] / (1 + mass_error)
    return build_system(cfg)


def _compare(row, lam, mu, err_end) -> None:
    fm = force_measures(lam, mu)  # the compiled metrics are at the step starts
    np.testing.assert_allclose(
        [row["min_cone_margin_1"], row["min_cone_margin_2"]],
        fm["cone_margin"].min(axis=0),
        atol=1e-8,
    )
    assert row["min_normal_force"] == pytest.approx(fm["normal"].min(), abs=1e-8)
    assert row["max_normal_force"] == pytest.approx(fm["normal"].max(), abs=1e-8)
    assert row["final_position_error"] == pytest.approx(np.linalg.norm(err_end), abs=1e-8)


def test_rows_are_joint_space_runs(puma):
    _spec, setup, rows = puma
    assert setup.model.layout.nx == setup.loop.nx and type(setup.model.arm1).__name__ == "JointArm"
    # the 8 N push and the mass errors may make a contact slip: a result, not a failure
    assert all(r["status"] in ("ok", "slip") for r in rows), [r["message"] for r in rows]
    for r in rows:
        assert np.isfinite(r["peak_arm_torque"]) and r["peak_arm_torque"] > 0
        assert r["min_joint_limit_margin"] == np.inf  # the PUMA models no joint limits
        assert 1 < r["min_arm_margin"] < np.inf


def test_unpushed_row_equals_a_single_simulator_run(puma):
    spec, setup, rows = puma
    row = rows[0]
    assert row["push_fy"] == 0.0
    output, x0, ref, T_task = setup._task
    tracker = Tracker(setup.model, output)
    res = Simulator(tracker, dt=setup.dt, plant=_plant(spec, row["mass_error"])).run(
        x0, ref, T_task, setup.law_params, every=1
    )
    _compare(row, res.lam[:-1], row["mu_true"], res.error[-1][:3])
    peak = np.abs(res.tau[:-1]).max()  # the law's tau at the step starts
    assert row["peak_arm_torque"] == pytest.approx(peak, rel=1e-8)


def test_pushed_row_equals_a_python_rk4_loop(puma):
    spec, setup, rows = puma
    row = rows[1]
    assert row["push_fy"] == 8.0
    s = _plant(spec, row["mass_error"])
    L = s.layout
    output, x0, ref, _ = setup._task
    law = Tracker(setup.model, output).law
    iy = reference_layout(setup.tracker.layout)[0]
    p = setup.law_params
    x = ca.SX.sym("x", L.nx)
    tau = ca.SX.sym("tau", L.ntau)
    w = ca.SX.sym("w", 6)
    q, U = x[L.x["q"]], x[L.x["U"]]
    M = s.dynamics_terms(x)[0]
    S1, A = s.S1(q, U), s.A(q, U)
    Q = L.q
    Phi = q[Q["Phi2"]]
    Qw = ca.SX.zeros(L.nq)
    Qw[Q["X2"]] = w[:3]
    com = ca.DM(s.obj_body.com)
    Qw[Q["Phi2"]] = W_rpy(Phi).T @ (w[3:] + ca.cross(rot_rpy(Phi) @ com, w[:3]))
    dnud = ca.solve(S1.T @ M @ S1, S1.T @ Qw)
    lam0, _ = s.contact_forces(x, tau)
    dlam = ca.solve(A @ A.T, A @ (Qw - M @ S1 @ dnud))
    f = ca.Function(
        "f",
        [x, tau, w],
        [s.xdot(x, tau) + ca.vertcat(ca.SX.zeros(L.nq + L.nU), dnud), lam0 + dlam],
    )
    h, N = setup.dt, setup.n_steps

    def u(xx, t):
        r = np.asarray(ref.sample(np.array([t])), float)[:, 0]
        n = r.size // 3
        return law(xx, r[:n], r[n : 2 * n], r[2 * n :], p)[0]

    xk, lams = np.asarray(x0, float), []
    for k in range(N):
        t = k * h
        on = (t >= PUSH_ON - h / 2) and (t < PUSH_OFF - h / 2)
        wk = np.array([0.0, 8.0 * on, 0, 0, 0, 0])
        tau1 = u(xk, t)
        k1, lam = f(xk, tau1, wk)
        lams.append(np.ravel(np.array(lam)))
        k2 = f(xk + h / 2 * k1, u(xk + h / 2 * k1, t + h / 2), wk)[0]
        k3 = f(xk + h / 2 * k2, u(xk + h / 2 * k2, t + h / 2), wk)[0]
        k4 = f(xk + h * k3, u(xk + h * k3, t + h), wk)[0]
        xk = np.ravel(np.array(xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)))
    y_end = np.ravel(np.array(setup.tracker.output_fn(xk)[0]))
    yd_end = np.asarray(ref.sample(np.array([N * h])), float)[iy, 0]
    _compare(row, np.array(lams), row["mu_true"], (yd_end - y_end)[:3])


def _row(**kw) -> dict:
    row = {k: v for k, (v, _) in METRICS.items()}
    row.update(
        t_first_slip=-1.0, t_first_singular=-1.0, t_first_nonfinite=-1.0,
        t_first_squeeze_lost=-1.0, t_first_off_domain=-1.0, min_cone_margin_1=1.0,
        min_cone_margin_2=1.0, min_normal_force=10.0, final_state_finite=True,
        min_chart_regularity=1.0, max_res_gap=0.0, max_res_normal=0.0, max_res_psi=0.0,
        max_res_slip=0.0, max_res_spin=0.0, final_position_error=0.0,
        final_angle_error=0.0, final_contact_error=0.0,
    )  # fmt: skip
    return {**row, **kw}


def test_singular_puma_state_is_flagged(puma):
    """A PUMA state at its elbow singularity, and one past it (the branch's sign flipped,
    which the |sin theta3| measure alone does not see), fail the loop's arm check."""
    _spec, setup, _ = puma
    loop, L = setup.loop, setup.model.layout
    x0 = np.asarray(setup._task[1], float)
    i3 = L.x["arm1"].start + 2
    names = list(METRICS)
    i_arm, i_sing = names.index("min_arm_margin"), names.index("t_first_singular")
    m0 = np.ravel(np.array(loop._measures(x0, np.zeros(L.ntau), loop.plant.theta_model,
                                          np.zeros(6), 0.5)))  # fmt: skip
    assert m0[i_arm] > 1 and m0[i_sing] == 0
    for th3 in (1e-3, -x0[i3]):  # at the singularity; across it (the other branch)
        x = x0.copy()
        x[i3] = th3
        m = np.ravel(np.array(loop._measures(x, np.zeros(L.ntau), loop.plant.theta_model,
                                             np.zeros(6), 0.5)))  # fmt: skip
        assert m[i_arm] < 1 and m[i_sing] == 1, th3
        status, msg = classify(_row(t_first_singular=0.01, min_arm_margin=m[i_arm]), _SUCCESS)
        assert status == "singular" and "an arm reached a singularity" in msg


def test_joint_limit_is_a_failure_cause():
    """A UR5 joint pushed past its URDF limit: the loop's joint-limit margin goes negative,
    the state is flagged, and the run is classified naming the joint limit. (The UR5
    pair's loop is only built symbolically here, not compiled.)"""
    spec = load_sweep({"sweep": {"task": "centering", "runs": 1}}, overrides=["model.arms=ur5"])
    setup = Setup(spec)
    loop = ClosedLoop(setup.tracker, setup.dt, 1)
    arm, L = setup.model.arm1, setup.model.layout
    x0 = np.asarray(setup._task[1], float)
    b = L.x["arm1"]
    th = x0[b]
    v0 = np.ravel(np.array(loop._validity(x0)))
    margin = np.minimum(th - arm.lower, arm.upper - th).min()
    assert v0[4] == pytest.approx(margin, abs=1e-12) and margin > 0
    x = x0.copy()
    x[b.start] = arm.upper[0] + 0.05
    v = np.ravel(np.array(loop._validity(x)))
    assert v[4] == pytest.approx(-0.05, abs=1e-12)
    names = list(METRICS)
    m = np.ravel(np.array(loop._measures(x, np.zeros(L.ntau), loop.plant.theta_model,
                                         np.zeros(6), 0.5)))  # fmt: skip
    assert m[names.index("t_first_singular")] == 1
    status, msg = classify(_row(t_first_singular=0.0, min_joint_limit_margin=v[4]), _SUCCESS)
    assert status == "singular" and "joint crossed its limit" in msg
