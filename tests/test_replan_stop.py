"""The re-plan's stop at the first IPOPT iterate that passes the plan check (CheckStop).

Against the same window solved on to IPOPT's tolerance (``stop_at_check=False``) and to the
offline planner's 1e-8 (``Replanner.optimum``): the stopped window passes the plan check,
takes no more iterations (fewer on the paper-sized windows: ``benchmarks/bench_mpc.py``),
and its cost is within the stated suboptimality of the optimum; the callback itself stops
exactly when every row is inside its bounds to its tolerance.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casroll import paper_system
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.replan import CheckStop, Replanner
from casroll.ocp.solve import GraspPlanner

#: As tests/test_replan_speed.py: the window's stated suboptimality (relative cost).
SUBOPTIMALITY = 1e-3


@pytest.fixture(scope="module")
def pair():
    system = paper_system()
    problem = grasp_adaptation_problem(system, shift=0.05, move_time=0.5, T=0.6, N=12)
    plan = GraspPlanner(problem, quiet=True).solve()
    x1 = plan.state([0.05])[0].copy()
    x1[system.layout.x["X2"]] += [0.4e-3, -0.3e-3, 0.2e-3]
    x2 = plan.state([0.1])[0].copy()
    x2[system.layout.x["X2"]] += [-0.2e-3, 0.3e-3, 0.1e-3]
    out = {}
    for stop in (True, False):
        rp = Replanner(problem, plan, 1e-3, period=0.05, window=0.3, N=6, stop_at_check=stop)
        rp.replan(0.05, x1)  # cold: no callback
        assert not rp.last.meta["stopped_at_check"]
        rp.replan(0.1, x2)  # warm
        out[stop] = rp
    return out, x2


@pytest.mark.slow
def test_stopped_window_passes_the_check_and_is_near_optimal(pair):
    rps, x2 = pair
    stop, full = rps[True], rps[False]
    assert stop.last.meta["stopped_at_check"] and stop.last.meta["status"] == "Stopped_At_Check"
    assert not full.last.meta["stopped_at_check"]
    assert full.last.meta["status"] == "Solve_Succeeded"
    assert 1 <= stop.last.meta["iterations"] <= full.last.meta["iterations"]
    lbx, ubx = stop.bounds(0.1, stop.consistent(x2))
    assert stop.check(stop.last.V, lbx, ubx) is None
    best = full.optimum(0.1, x2)
    gap = (stop.last.cost - best.cost) / abs(best.cost)
    assert -1e-7 <= gap <= SUBOPTIMALITY
    assert stop.stats.as_dict()["replans_stopped_at_check"] == 1


def test_check_stop_stops_when_the_rows_pass():
    """The callback's decision on hand-made rows: not before ``min_iter``, not with a row
    outside its bounds by more than ``tol``, and yes once all are inside."""
    lbg, ubg = np.array([0.0, -np.inf, 1.0]), np.array([0.0, 2.0, 1.0])
    cb = CheckStop(2, 3, 1, lbg, ubg, tol=1e-6, min_iter=1)
    names = ca.nlpsol_out()

    def call(g):
        args = [np.zeros(cb.get_sparsity_in(i).shape) for i in range(len(names))]
        args[names.index("g")] = np.asarray(g, float)
        return cb.eval(args)[0]

    cb.arm()
    assert call([0.0, 0.0, 1.0]) == 0  # iteration 0: the initial point is not handed over
    assert call([2e-6, 0.0, 1.0]) == 0 and not cb.stopped  # an equality row off by 2e-6
    assert call([0.0, 2.0 + 2e-6, 1.0]) == 0  # an upper bound exceeded
    assert call([5e-7, -1e9, 1.0 - 5e-7]) == 1 and cb.stopped
    cb.arm()
    assert cb.iter == 0 and not cb.stopped
