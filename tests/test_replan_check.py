"""The re-plan's plan check of the full window (ocp.replan.Replanner.check): a converged
window passes; a window with a moved collocation state or a force outside its friction
cone is refused, named, and never handed to the controller."""

from __future__ import annotations

import numpy as np
import pytest

from casroll import paper_system
from casroll.model.layout import LAMBDA
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.replan import Replanner
from casroll.ocp.solve import GraspPlanner


@pytest.fixture(scope="module")
def window():
    system = paper_system()
    problem = grasp_adaptation_problem(system, shift=0.05, move_time=0.5, T=0.6, N=12)
    plan = GraspPlanner(problem, quiet=True).solve()
    # the full window's check (the reduced window's: tests/test_replan_reduced.py)
    rp = Replanner(problem, plan, 1e-3, period=0.05, window=0.3, N=6, max_iter=100, reduced="off")
    x = plan.state([0.05])[0]
    rp.replan(0.05, x)
    return rp, rp.bounds(0.05, rp.consistent(x))


def test_converged_window_passes(window):
    rp, (lbx, ubx) = window
    assert rp.last.meta["status"] == "Solve_Succeeded"
    assert rp.check(rp.last.V, lbx, ubx) is None


def test_moved_state_is_a_defect(window):
    rp, (lbx, ubx) = window
    tr = rp.planner.transcription
    X, Xc, W = tr.unpack(rp.last.V)
    Xc = Xc.copy()
    u2 = rp.problem.system.layout.x.index("u2")
    Xc[u2, 4] += 1e-3  # index-ok: Xc is (nx, K): u2 at interval 2, point 2
    name, viol = rp.check(tr.pack(X, Xc, W), lbx, ubx)
    assert "collocation defect" in name and viol > 1e-5


def test_force_outside_cone_is_refused(window):
    rp, (lbx, ubx) = window
    tr = rp.planner.transcription
    X, Xc, W = tr.unpack(rp.last.V)
    W = W.copy()
    i = LAMBDA.indices(("F1x",))[0]
    W[i, 7] += 50.0  # far outside the friction cone (and not an effect of any state)
    name, viol = rp.check(tr.pack(X, Xc, W), lbx, ubx)
    assert viol > 1.0 and name  # named: whichever row is worst
    lbg, ubg = rp.planner._g_bounds
    g = np.array(
        rp.planner._nlp["derivatives"]["jac_g"](tr.pack(X, Xc, W), rp.planner.parameters())[0]
    ).ravel()
    names = [n for n, _ in rp.planner.violations(g, lbg, ubg, top=20)]
    assert any("friction" in n for n in names)
    assert rp.check(np.full_like(rp.last.V, np.nan), lbx, ubx)[1] == np.inf
