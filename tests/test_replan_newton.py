"""The re-planner's warm Newton steps (ocp.window_newton.WindowNewton).

Checked against independent references:

* small NLPs with closed-form solutions: an equality-constrained quadratic with an active
  upper bound, an inactive nonlinear row and a fixed variable (the solution, the row's
  and the bound's multipliers from the KKT conditions by hand); a concave objective whose
  KKT matrix has the wrong inertia at the start (the Hessian shift must be used) and
  whose solution is at a bound;
* a warm re-plan window solved by the Newton steps and by IPOPT (its warm solve with the
  re-planner's stop at the check, and on to its tolerance) from the same start: both pass
  the plan check, the same cost, the same handed-over reference to well within the
  window's stated suboptimality;
* the fallback: Newton steps that cannot reach the stop hand the window to IPOPT, which
  solves it (counted, named in the plan's meta);
* the refusals (bad options).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casroll import paper_system
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.reduced import NEWTON_STATUS
from casroll.ocp.replan import Replanner
from casroll.ocp.solve import GraspPlanner
from casroll.ocp.window_newton import WindowNewton

INF = np.inf


def _derivatives(v, f, g, p=None):
    """The three Functions WindowNewton takes, for SX expressions ``f(v)``, ``g(v)``."""
    p = ca.SX.sym("p", 1) if p is None else p
    lf, lg = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
    H = ca.triu(ca.hessian(lf * f + ca.dot(lg, g), v)[0])
    return {
        "jac_g": ca.Function("jac_g", [v, p], [g, ca.jacobian(g, v)]),
        "grad_f": ca.Function("grad_f", [v, p], [f, ca.gradient(f, v)]),
        "hess_lag": ca.Function("hess_lag", [v, p, lf, lg], [H]),
    }


def test_closed_form_quadratic_with_an_active_bound():
    """min (x0-1)^2 + (x1-2)^2 + x2^2, x0 + x1 + x2 = 1, x0^2 + x1^2 <= 4, 0 <= x1 <= 0.8,
    x2 = 0.1 (fixed): x = (0.1, 0.8, 0.1); the equality row's multiplier 1.8, the bound's
    0.6, the fixed variable's -(2 x2 + 1.8) = -2.0 (CasADi's signs)."""
    v = ca.SX.sym("v", 3)
    v0, v1, v2 = ca.vertsplit(v)
    f = (v0 - 1) ** 2 + (v1 - 2) ** 2 + v2**2
    g = ca.vertcat(v0 + v1 + v2, v0**2 + v1**2)
    wn = WindowNewton(_derivatives(v, f, g), mu=1e-8, tol=1e-9, max_iter=30)
    res = wn.solve(
        x0=[0.3, 0.5, 0.1],
        lam_x0=np.zeros(3),
        lam_g0=np.zeros(2),
        lbx=[-INF, 0.0, 0.1],
        ubx=[INF, 0.8, 0.1],
        lbg=[1.0, -INF],
        ubg=[1.0, 4.0],
        p=[0.0],
    )
    assert res.passed, res.reason
    np.testing.assert_allclose(res.x, [0.1, 0.8, 0.1], atol=1e-6)
    np.testing.assert_allclose(res.lam_g, [1.8, 0.0], atol=1e-6)
    np.testing.assert_allclose(res.lam_x, [0.0, 0.6, -2.0], atol=1e-5)
    assert abs(res.f - (0.81 + 1.44 + 0.01)) < 1e-6


def test_wrong_inertia_is_corrected():
    """min -x0^2 s.t. x0^2 - x1 = 0, -1 <= x0 <= 2, from x0 = 1.5 (the row violated): the
    Hessian is negative there, so the first KKT matrix has the wrong inertia (two negative
    pivots for one row). With the shift the step is a descent step (the unshifted Newton
    step would go to the stationary point x0 = 0, the maximum); the stop is the row
    satisfied, with x0 inside its bounds."""
    v = ca.SX.sym("v", 2)
    v0, v1 = ca.vertsplit(v)
    wn = WindowNewton(_derivatives(v, -(v0**2), v0**2 - v1), mu=1e-8, tol=1e-9, max_iter=40)
    res = wn.solve([1.5, 2.0], [0.0, 0.0], [0.0], [-1.0, -INF], [2.0, INF], [0.0], [0.0], [0.0])
    assert res.passed, res.reason
    assert res.delta_w[0] > 0.0  # the inertia correction was needed
    w0, w1 = res.x
    assert 1.5 < w0 <= 2.0 and res.f < -2.25
    assert abs(w0**2 - w1) <= 1e-9


def test_bad_options_are_refused():
    v = ca.SX.sym("v", 1)
    d = _derivatives(v, v**2, v)
    for kw, word in (({"mu": 0.0}, "mu"), ({"tol": np.nan}, "tol"), ({"max_iter": 0}, "max_iter")):
        args = {"mu": 1e-6, "tol": 1e-7, **kw}
        with pytest.raises(ValueError, match=word):
            WindowNewton(d, **args)


@pytest.fixture(scope="module")
def windows():
    system = paper_system()
    problem = grasp_adaptation_problem(system, shift=0.05, move_time=0.5, T=0.6, N=12)
    plan = GraspPlanner(problem, quiet=True).solve()
    x1 = plan.state([0.05])[0].copy()
    x1[system.layout.x["X2"]] += [0.4e-3, -0.3e-3, 0.2e-3]
    x2 = plan.state([0.1])[0].copy()
    x2[system.layout.x["X2"]] += [-0.2e-3, 0.3e-3, 0.1e-3]
    rp = Replanner(problem, plan, 1e-3, period=0.05, window=0.3, N=6)
    rp.replan(0.05, x1)  # cold: IPOPT either way
    return rp, x2


def test_newton_window_equals_ipopt_window(windows):
    """The same warm window (the same start, primal and dual) by the Newton steps and by
    IPOPT's warm solve (the re-planner's, with its stop at the check; and on to its
    tolerance), then the re-planner's hand-over both ways."""
    rp, x2 = windows
    args, warm = rp.window_args(0.1, x2)
    assert warm
    red = rp.window_nlp
    iv, ig = red.var_index, red.row_index
    r = {"x0": args["x0"][iv], "lam_x0": args["lam_x0"][iv], "lam_g0": args["lam_g0"][ig]}
    r.update(lbx=args["lbx"][iv], ubx=args["ubx"][iv], p=args["p"])
    r.update(lbg=args["lbg"][ig], ubg=args["ubg"][ig])
    res = red.newton.solve(**r)
    assert res.passed and res.iterations >= 1
    S = red.warm_solver[0]
    out = {}
    for label, min_iter in (("stop", 1), ("tol", 10**6)):  # 10**6: the stop never fires
        rp._stop.arm()
        rp._stop.min_iter = min_iter
        sol = S(**r)
        out[label] = (np.array(sol["x"]).ravel(), float(sol["f"]), S.stats())
    rp._stop.min_iter = 1
    assert out["tol"][2]["return_status"] == "Solve_Succeeded"
    for V, f, st in out.values():
        assert red.check(V, r["lbx"], r["ubx"], r["p"], rp.feas_tol) is None
        assert res.iterations <= st["iter_count"]
        assert abs(res.f - f) <= 1e-5 * abs(f)  # measured 1.9e-7 (stop), 1e-6 (tol)
        assert np.abs(res.x - V).max() < 1e-3  # measured 1.1e-4
    assert red.check(res.x, r["lbx"], r["ubx"], r["p"], rp.feas_tol) is None
    # the re-planner's own path, from the same previous window: Newton, then IPOPT alone
    prev, newton = rp.last, red.newton
    ref_n = rp.replan(0.1, x2)
    assert rp.last.meta["warm_method"] == "newton" and rp.last.meta["stopped_at_check"]
    assert rp.last.meta["status"] == "Stopped_At_Check"
    assert rp.stats.as_dict()["replans_newton"] == 1
    rp.last, red.newton = prev, None
    try:
        ref_i = rp.replan(0.1, x2)
    finally:
        red.newton = newton
    assert rp.last.meta["warm_method"] == "ipopt" and rp.stats.newton == 1
    assert np.abs(np.asarray(ref_n.y) - np.asarray(ref_i.y)).max() < 1e-4  # measured 2e-5


def test_newton_fallback_to_ipopt(windows):
    """Newton steps capped below what the window needs: IPOPT solves it from the same start."""
    rp, x2 = windows
    newton = rp.window_nlp.newton
    before = rp.stats.newton_fallback
    cap = newton.max_iter
    newton.max_iter, newton.tol = 1, 1e-15  # a stop no iterate reaches
    try:
        rp.replan(0.15, x2)
    finally:
        newton.max_iter, newton.tol = cap, 0.5 * rp.feas_tol
    meta = rp.last.meta
    assert meta["warm_method"] == "ipopt" and "Newton steps" in meta["newton_fallback"]
    assert meta["status"] != NEWTON_STATUS
    assert rp.stats.newton_fallback == before + 1


def test_replanner_refuses_a_bad_newton_flag(windows):
    rp, _ = windows
    with pytest.raises(ValueError, match="newton must be True or False"):
        Replanner(rp.problem, rp.plan, 1e-3, period=0.05, window=0.3, N=6, newton="yes")


def test_measured_state_by_the_lift_is_consistent_state(windows):
    """The re-planner's projection of a measurement through the window's lift (one call)
    is TwoArmSystem.consistent_state's state to round-off; at the object's pitch +-pi/2 the
    lift hands over to consistent_state, which refuses it with its own message."""
    rp, x2 = windows
    system = rp.problem.system
    L = system.layout.x
    xm = x2 + np.random.default_rng(3).normal(0.0, 1e-3, x2.size)  # noise on every entry
    lifted = rp.window_nlp.lift_measured(xm)
    ref = system.consistent_state(
        xm[L["X2"]], xm[L["Phi2"]], xm[L["contact1"]], xm[L["contact2"]], nu=xm[L["nu"]]
    )
    assert lifted is not None and np.abs(lifted - ref).max() < 1e-12
    assert np.array_equal(rp.consistent(xm), lifted)
    bad = xm.copy()
    bad[L["Phi2"]] = [0.1, 0.5 * np.pi, 0.0]
    assert rp.window_nlp.lift_measured(bad) is None
    with pytest.raises(ValueError, match="pitch"):
        rp.consistent(bad)


def test_window_bounds_by_index_are_the_packed_ones(windows):
    """Replanner.bounds (the initial state and the path's poses written at their variables)
    against the bounds unpacked by node and point, set and packed again."""
    rp, x2 = windows
    x0 = rp.consistent(x2)
    for t in (0.1, 0.37):
        fast, packed = rp.bounds(t, x0), rp._bounds_packed(t, x0)
        assert all(np.array_equal(a, b) for a, b in zip(fast, packed, strict=True))
