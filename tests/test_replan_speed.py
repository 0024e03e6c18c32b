"""The re-plan's defaults and warm start (issue 13, re-plan speed): a window solved with
the default (looser) IPOPT settings passes the plan check and is within the stated
suboptimality of the same window solved to tol 1e-8; the integrated warm-start tail has
smaller defects than the repeated last interval, and follows the model's kinematics
(checked against scipy's solve_ivp); the handed-over reference equals
``plan_reference`` of the window plan."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from casroll import paper_system
from casroll.base.defaults import DEFAULTS
from casroll.ocp.compare import plan_reference
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.replan import Replanner
from casroll.ocp.solve import GraspPlanner

#: The stated suboptimality of a default window against the tol-1e-8 optimum (relative
#: cost; benchmarks/bench_mpc.py measures 5e-4 at most on the paper-sized windows).
SUBOPTIMALITY = 1e-3


@pytest.fixture(scope="module")
def windows():
    system = paper_system()
    problem = grasp_adaptation_problem(system, shift=0.05, move_time=0.5, T=0.6, N=12)
    plan = GraspPlanner(problem, quiet=True).solve()
    rp = Replanner(problem, plan, 1e-3, period=0.05, window=0.3, N=6)
    x1 = plan.state([0.05])[0].copy()
    x1[6:9] += [0.4e-3, -0.3e-3, 0.2e-3]
    rp.replan(0.05, x1)  # cold
    x2 = plan.state([0.1])[0].copy()
    x2[6:9] += [-0.2e-3, 0.3e-3, 0.1e-3]
    return rp, x2, rp.last


@pytest.mark.slow
def test_default_window_passes_check_and_is_near_optimal(windows):
    rp, x2, first = windows
    rp.last = first
    assert rp.tol == DEFAULTS["mpc"]["replan_tol"] > 1e-8  # the looser window tol
    previous = rp.last
    ref = rp.replan(0.1, x2)  # warm, default settings
    warm = rp.last
    assert warm is not previous and warm.meta["warm_solver"]
    lbx, ubx = rp.bounds(0.1, rp.consistent(x2))
    assert rp.check(warm.V, lbx, ubx) is None
    best = rp.optimum(0.1, x2)  # the same window to tol 1e-8, warm from it
    assert best.meta["status"] == "Solve_Succeeded"
    gap = (warm.cost - best.cost) / abs(best.cost)
    assert -1e-7 <= gap <= SUBOPTIMALITY
    # the handed-over reference: plan_reference of the window plan (its own sampling of
    # the state polynomial, in the VM), the object pose from the offline path
    direct = plan_reference(warm, rp.problem.system, dt=rp.control_period)
    for a, b in ((ref.y, direct.y), (ref.yd, direct.yd), (ref.ydd, direct.ydd)):
        assert np.abs(np.asarray(a)[6:] - np.asarray(b)[6:]).max() < 1e-9
    assert np.allclose(ref.t, direct.t + 0.1, atol=1e-12)


def _defect(rp, V) -> float:
    """Largest violation of the window's equality rows (defects, continuity) at ``V``."""
    lbg, ubg = rp.planner._g_bounds
    g = np.array(rp._g(V, rp.planner.parameters())).ravel()
    eq = lbg == ubg
    return float(np.abs(g[eq] - lbg[eq]).max())


@pytest.mark.slow
def test_integrated_tail_has_smaller_defects(windows):
    rp, x2, first = windows
    rp.last = first  # the warm start at 0.1 s from the window of 0.05 s
    rp.tail = "repeat"
    old, _ = rp.window_args(0.1, x2)
    rp.tail = "integrate"
    new, _ = rp.window_args(0.1, x2)
    d_old, d_new = _defect(rp, old["x0"]), _defect(rp, new["x0"])
    assert d_new < 0.2 * d_old, (d_new, d_old)
    # the tail itself against an independent integration of x' = (S1 nu, S2 nu, a)
    prev = rp.last
    m = rp._shift
    h = rp.window / rp.N
    X, _, _ = rp._tail(prev.X[-1], prev.a[-1], prev.lam[-1], m)
    rates = rp.planner.model.rates
    a = prev.a[-1]

    def f(_, x):
        return np.array(rates(x, a)).ravel()

    sol = solve_ivp(
        f, (0, m * h), prev.X[-1], rtol=1e-11, atol=1e-12, t_eval=h * np.arange(1, m + 1)
    )
    assert np.abs(X - sol.y).max() < 1e-7


def test_replanner_bad_settings(windows):
    rp, _, _ = windows
    for kw, msg in (
        ({"tail": "extrapolate"}, "tail must be one of"),
        ({"tol": 0.0}, "tol must be a finite number > 0"),
        ({"feas_tol": float("nan")}, "feas_tol must be a finite number > 0"),
        ({"collocation": 2}, "collocation must be an ocp.Collocation"),
    ):
        with pytest.raises(ValueError, match=msg):
            Replanner(rp.problem, rp.plan, 1e-3, period=0.05, window=0.3, N=6, **kw)
