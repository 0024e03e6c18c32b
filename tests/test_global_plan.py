"""The planner over the quaternion system (ocp.global_plan), against independent references.

* its point function against the roll-pitch-yaw system: at random RPY states driven by
  random wrenches, the RPY forward dynamics mapped to the global state satisfy the
  planner's kinematic defects and object Newton-Euler rows to round-off, and its inverse
  dynamics return the wrench that drove them;
* the guess path (straight rolls) against its own closed form: the product of the rolls is
  the goal rotation, the contacts come back, every state is consistent;
* the minimum-effort rolling of a ball on a plane (Jurdjevic 1993): the planned contact
  path on the plate is an Euler elastica -- its curvature an affine function of position,
  its speed constant;
* a reorientation planned, then re-simulated by the global simulator: open loop with the
  plan's own wrenches (the forward dynamics reproduce the plan), and tracked by the
  chart-free law (final attitude error < 1 mrad, contacts within 1 mm, forces in the cones).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from casroll.control.global_law import rotation_vector
from casroll.model.attitude import quat_rotation
from casroll.model.layout import LAMBDA
from casroll.model.system import paper_system
from casroll.ocp.global_plan import (
    GlobalPlanner,
    GlobalPlanProblem,
    axis_angle_matrix,
    rolling_path,
    track_plan,
    wrench_at,
)
from casroll.ocp.jobs_reorient import planner_unit_drift, reorient_summary
from casroll.sim.global_sim import GlobalSimulator

RPY_STATE_SEEDS = range(3)


def _random_rpy_state(rpy, rng):
    L = rpy.layout
    Phi = rng.uniform([-1.0, -1.0, -2.0], [1.0, 1.0, 2.0])
    uc1 = [*rng.uniform(-0.05, 0.05, 2), rng.uniform(0.8, 2.3), rng.uniform(-3, 3), 0.0]
    uc2 = [*rng.uniform(-0.05, 0.05, 2), rng.uniform(0.8, 2.3), rng.uniform(-3, 3), 0.0]
    uc1[4] = math.pi / 2 + rng.uniform(-0.4, 0.4)
    uc2[4] = -math.pi / 2 + rng.uniform(-0.4, 0.4)
    return rpy.consistent_state(rng.normal(size=3) * 0.1, Phi, uc1, uc2, rng.normal(size=L.nnu))


@pytest.fixture(scope="module")
def point_planner():
    rpy = paper_system(gravity=(0.3, -0.2, -9.81), name="gptest")
    pb = GlobalPlanProblem(rpy, axis_angle_matrix([0, 1, 0], 0.5), rolls=4)
    return rpy, GlobalPlanner(pb, object_chart=0, evaluation="vm")


@pytest.mark.parametrize("seed", RPY_STATE_SEEDS)
def test_point_function_agrees_with_the_rpy_dynamics(point_planner, seed):
    rpy, pl = point_planner
    g = pl.gsys
    X = g.state_layout
    rng = np.random.default_rng(seed)
    x = _random_rpy_state(rpy, rng)
    tau = rng.normal(size=rpy.layout.ntau) * 3
    xg = g.from_rpy(rpy, x)
    F = g.from_rpy_function(rpy)
    xs = ca.SX.sym("x", rpy.layout.nx)
    J = np.array(ca.Function("J", [xs], [ca.jacobian(F(xs), xs)])(x), float)
    xgd = J @ np.array(rpy.xdot(x, tau), float).ravel()  # the global state's rate
    lam = np.array(rpy.contact_forces(x, tau)[0], float).ravel()
    res, _, gp, _ = pl.point(xg, xgd, lam, 0.0, ca.DM.zeros(0, 1), pl.parameters)
    scale = 1 + np.abs(xgd).max()
    assert np.abs(np.array(res)).max() < 1e-10 * scale  # q' = Sq nu, U' = S2 nu
    assert np.abs(np.array(gp)[0:6]).max() < 1e-10 * scale  # index-ok: the object's NE rows
    got = np.array(pl.wrench(xg, xgd, lam), float).ravel()
    want = g.tau_from_rpy(rpy, x, tau)
    assert np.abs(got - want).max() < 1e-9 * (1 + np.abs(want).max())
    # a state whose plates turn is seen by the "plates not turning" rows
    assert np.abs(np.array(gp)[8:]).max() > 1e-3  # index-ok: the 5 plate-rotation rows
    assert X["Q2"].stop - X["Q2"].start == 4


def test_guess_path_is_exact_rolling():
    R_goal = axis_angle_matrix([1, 1, 0], math.pi / 2)
    path = rolling_path(R_goal, 0.1, rolls=12, trials=20)
    assert np.abs(path.final - R_goal).max() < 1e-7
    n = path.normal
    S_end = path.at(path.T)[1]
    assert np.abs(0.1 * np.cross(S_end, n)).max() < 1e-9  # the contacts come back
    for t in np.linspace(0, path.T, 50):
        S = path.at(t)[1]
        assert np.abs(0.1 * np.cross(S, n)).max() <= 0.085 + 1e-9
        assert abs(path.at(t)[2] @ n) < 1e-12  # no turn about the plates' normal
    with pytest.raises(ValueError, match="no rolling path"):
        rolling_path(axis_angle_matrix([1, 0, 0], math.pi), 0.1, rolls=3, trials=2)


@pytest.fixture(scope="module")
def quarter_turn():
    """A 90-degree turn about the plates' normal (the plate-ball's holonomy), planned."""
    rpy = paper_system()
    pb = GlobalPlanProblem(rpy, axis_angle_matrix([0, 1, 0], math.pi / 2), rolls=4,
                           intervals_per_roll=5)  # fmt: skip
    pl = GlobalPlanner(pb, evaluation="vm")
    return pl, pl.solve()


def test_guess_states_are_consistent(quarter_turn):
    pl, _ = quarter_turn
    for t in np.linspace(0.0, pl.problem.path.T, 7):
        x = pl.guess_state(t)
        c = pl.gsys.consistency(x)
        assert max(c.values()) < 1e-12, c


def test_reorientation_plan_meets_its_goal(quarter_turn):
    pl, plan = quarter_turn
    g, X = pl.gsys, pl.gsys.state_layout
    assert plan.success
    xT = plan.X[-1]
    R_goal = pl.problem.rotation @ quat_rotation(plan.X[0][X["Q2"]])
    drift = planner_unit_drift(plan, pl)
    assert drift < 1e-3  # |Q|^2 = 1 is imposed at the start only
    # three components of Q2(T) are fixed: the attitude misses the goal by the drift only
    err = np.linalg.norm(rotation_vector(quat_rotation(xT[X["Q2"]]).T @ R_goal))
    assert err < 1e-5 and err <= 2 * drift + 1e-9
    assert np.abs(xT[X["U1"]] - pl.problem.U1_0).max() < 1e-9
    assert plan.fn.min() >= pl.problem.fn_min - 1e-6
    assert plan.cone_margin(pl.problem.mu).min() > -1e-5
    # the plates do not turn
    for b in ("Q1", "Q3"):
        assert np.abs(plan.X[:, X[b]] - plan.X[0, X[b]]).max() < 1e-6
    # every node is a consistent state of the system
    for x in plan.X[:: max(1, plan.N // 6)]:
        c = g.consistency(x)
        assert max(v for k, v in c.items() if k != "unit") < 1e-6, c


def test_plan_replayed_open_loop_by_the_global_simulator(quarter_turn):
    """The simulator's forward dynamics ``nu' = f3 + g3 tau`` at the plan's collocation
    states and wrenches give the plan's accelerations (which the planner read off its
    polynomial, with the forces as free variables tied by Newton-Euler) and its contact
    forces; and the plan's own wrenches, interpolated and applied open loop from the start,
    drive the global simulator along the plan over 0.4 s (measured on the 180-degree plan:
    0.8 mrad, 0.05 mm; the open loop drifts beyond)."""
    pl, plan = quarter_turn
    g = pl.gsys
    X = g.state_layout
    for m in range(0, len(plan.t_colloc), 3):
        xd = np.array(g.xdot(plan.Xc[m], plan.tau[m]), float).ravel()
        assert np.abs(xd[X["nu"]] - plan.a[m]).max() < 1e-8 * (1 + np.abs(plan.a[m]).max())
        lam = np.array(g.contact_forces(plan.Xc[m], plan.tau[m])[0], float).ravel()
        assert np.abs(lam - plan.lam[m]).max() < 1e-8 * (1 + np.abs(lam).max())
    sim = GlobalSimulator(pl.problem.system, dt=1e-3)
    c = pl.chart
    run = sim.run(plan.X[0], 0.4, lambda t, x, gs: wrench_at(plan, t + 0.5e-3),
                  charts=(0, c, 0, c))  # fmt: skip
    ref = plan.state(run.t)
    att = max(
        np.linalg.norm(rotation_vector(quat_rotation(a[X["Q2"]]).T @ quat_rotation(b[X["Q2"]])))
        for a, b in zip(run.x, ref, strict=True)
    )
    dU = np.abs(run.x[:, X["U1"]] - ref[:, X["U1"]]).max()
    assert att < 2e-3 and dU < 2e-4, (att, dU)


def test_reorientation_tracked_by_the_global_law(quarter_turn):
    pl, plan = quarter_turn
    run, law = track_plan(plan, pl, dt=4e-3, settle=0.3)
    s = reorient_summary(run, plan, pl, pl.problem.mu)
    assert s["attitude_error_mrad"] < 1.0
    assert max(s["contact_error_mm"]) < 1.0
    assert s["least_cone_margin_N"] > 0  # the law designs for 0.9 mu
    assert not law.cone_failures
    fn = -run.lam[:, LAMBDA.indices(("F1z", "F2z"))]
    assert fn.min() > 0
    assert s["residuals"]["slip"] < 1e-4 and s["unit_drift"] < 1e-10
    assert s["ok"]


@pytest.mark.parametrize("bad", [np.eye(3) * 2, np.zeros((2, 2))])
def test_bad_rotation_is_refused(bad):
    with pytest.raises(ValueError, match="rotation"):
        GlobalPlanProblem(paper_system(), bad)


def test_jurdjevic_minimum_effort_rolling_is_an_elastica():
    """Kinematic plate-ball (centre held, plates not turning, no gravity, cost the squared
    rolling speed, speeds free at both ends): Pontryagin's conditions make the plate
    contact path an Euler elastica (Jurdjevic 1993): constant speed, and a curvature that is
    an affine function of position, ``kappa = c0 + c1 u + c2 v`` (the spatial costate's
    normal part is the curvature; its rate is linear in the velocity). Tolerances at
    N = 16 Radau intervals, degree 3, at the collocation points after the first interval
    (whose node speeds are free), from the discretisation error's convergence: the fit's
    residual falls as h^2 (measured 7.7 % of the curvature's range at N = 16, 2.0 % at
    N = 32), so under 12 % (the 3 % this test asked at N = 32, times 4); the speed's
    spread falls faster (0.42 % at N = 16, 0.057 % at N = 32): constant to 1 %. 0.5 m
    plates, so that no plate bound is active."""
    rpy = paper_system(gravity=(0.0, 0.0, 0.0), plate=(0.5, 0.5, 0.01))
    pb = GlobalPlanProblem(
        rpy,
        axis_angle_matrix([0, 1, 0], 1.0),
        U1_T=(0.03, 0.02),
        rolls=4,
        intervals_per_roll=4,
        weights={"w_force": 1e-6, "w_effort": 0.0, "w_accel": 0.0, "w_roll": 1.0},
        hold_centre=True,
        rest=False,
    )
    pl = GlobalPlanner(pb, evaluation="vm")
    plan = pl.solve()
    assert plan.N == 16
    g = pl.gsys
    X, L = g.state_layout, g.layout
    d = plan.collocation.d
    xc, acc = plan.Xc[d:], plan.a[d:, L.nu["U1d"]]
    p, v = xc[:, X["U1"]], xc[:, X["U1d"]]
    sp = np.linalg.norm(v, axis=1)
    assert np.ptp(sp) / sp.mean() < 1e-2
    kap = (v[:, 0] * acc[:, 1] - v[:, 1] * acc[:, 0]) / sp**3
    A = np.column_stack([np.ones(len(p)), p])
    coef, *_ = np.linalg.lstsq(A, kap, rcond=None)
    assert np.abs(kap - A @ coef).max() < 0.12 * np.ptp(kap)
    # a curve, not a line or a circle: the affine fit has something to fit
    assert np.ptp(kap) > 0.5 * np.abs(kap).max()
    # the ball rolled about its fixed centre
    assert np.abs(plan.X[-1][X["X2"]] - pb.X2_0).max() < 1e-8


def test_cli_refuses_a_bad_rotation_before_any_work(tmp_path):
    """``casroll simulate reorient`` with a zero axis: exit 2, one line naming the key,
    no results folder left."""
    from cli_run import run_cli

    out = tmp_path / "run"
    p = run_cli(["simulate", "reorient", "--out", out, "--set", "task.rotation=[0,0,0,90]"],
                tmp_path, timeout=300)  # fmt: skip
    assert p.returncode == 2, p.stderr
    assert "task.rotation" in p.stderr
    assert not out.exists() or not any(out.iterdir())
