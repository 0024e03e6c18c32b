"""User terms at one time (ocp.terms, ``at=``): a cost or a constraint of the named point at
a single time of the plan (a node, a time inside an interval, the final node), as rows of
their own in the NLP.

Independent references: a closed-form optimum (the pinned static hold of
``test_user_terms``: each collocation point's squeeze is independent, so a pull
``w ((fn1 - F*)/W)^2`` at the node t = 0.5 s moves only that point's squeeze, to
``fn = w F* / (2 q w_force + w)`` with ``q`` the point's quadrature weight, and leaves the
others on the cone); a state constraint at a time inside an interval checked with the
plan's own polynomial evaluation (``Plan.state``, another implementation of the
interpolation than the NLP's); hand-made bad terms.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

import casroll as cr
from casroll.scenario.tasks import EQUATOR_U
from ocp.problem import static_hold_problem
from ocp.solve import GraspPlanner
from ocp.terms import Constraint, CostTerm


@pytest.fixture(scope="module")
def system():
    return cr.paper_system()


def _pinned(system, **kw):
    return static_hold_problem(system, T=1.0, N=4, U_lower=EQUATOR_U, U_upper=EQUATOR_U, **kw)


def _fn(system, plan):
    return -plan.lam[:, system.layout.lam.indices(("F1z", "F2z"))]


def test_cost_at_a_node_moves_that_points_squeeze_to_its_closed_form(system):
    W = _pinned(system).weight
    w, target = 0.1, 4.0 * W  # below the planner's squeeze limit
    pull = CostTerm("pull", lambda pt: ((pt["contact1.fn"] - target) / W) ** 2, w, at=0.5)
    pb = _pinned(system, costs=(pull,))
    pl = GraspPlanner(pb, quiet=True, evaluation="vm", tol=1e-10)
    plan = pl.solve()
    assert plan.success
    tr = pl.transcription
    q = float(tr.collocation.B[-1]) * pb.T / pb.N  # the Radau node's quadrature weight
    expect = w * target / (2 * q * pb.weights.force + w)
    assert W / (2 * pb.mu) * 1.5 < expect < 0.9 * target  # neither on the cone nor the target
    fn = _fn(system, plan)
    at = int(np.argmin(np.abs(plan.t_colloc - 0.5)))
    assert abs(plan.t_colloc[at] - 0.5) < 1e-12
    assert_allclose(fn[at], expect, rtol=1e-6)
    others = np.delete(np.arange(fn.shape[0]), at)
    assert_allclose(fn[others], W / (2 * pb.mu), rtol=1e-5)  # on the cone, as without it
    terms = plan.meta["cost_terms"]
    assert terms["pull"] == pytest.approx(w * ((expect - target) / W) ** 2, rel=1e-6)
    assert sum(terms.values()) == pytest.approx(plan.cost, rel=1e-9)
    assert plan.meta["n_constraints"] == tr.n_con  # a cost adds no rows
    assert pb.describe()["user_costs"] == [{"name": "pull", "weight": w, "at": 0.5}]


def test_constraint_inside_an_interval_and_at_the_end(system):
    """Free static hold (T = 2 s, N = 8): u2 = 1.9 at t = 0.3 s (inside interval 2) and
    u2 <= pi/2 + 0.1 at the final node, where the free optimum is past it."""
    pb0 = static_hold_problem(system, T=2.0, N=8)
    L = system.layout.x
    u2 = L.index("u2")
    free = GraspPlanner(pb0, quiet=True, evaluation="vm").solve()
    cap = np.pi / 2 + 0.1
    assert free.X[-1, u2] > cap + 0.05 and abs(free.state([0.3])[0, u2] - 1.9) > 0.01
    place = Constraint("place", lambda pt: pt["u2"], lower=1.9, upper=1.9, at=0.3)
    end = Constraint("u2_end", lambda pt: pt["u2"], upper=cap, at="end")
    pb = replace(pb0, constraints=(place, end))
    pl = GraspPlanner(pb, quiet=True, evaluation="vm")
    plan = pl.solve()
    assert plan.success
    assert_allclose(plan.state([0.3])[0, u2], 1.9, atol=1e-8)
    assert_allclose(plan.X[-1, u2], cap, atol=1e-7)
    tr = pl.transcription
    lbg, _ubg = pl._g_bounds
    assert lbg.size == tr.n_con + 2 == plan.meta["n_constraints"]
    assert pl.constraint_name(tr.n_con) == "constraint 'place' at t = 0.3 s"
    assert pl.constraint_name(tr.n_con + 1) == "constraint 'u2_end' at t = 2 s"
    # A warm start from the plan of this very NLP keeps its multipliers.
    again = pl.solve(warm_start=plan)
    assert again.meta["warm_solver"] and again.success
    assert_allclose(again.cost, plan.cost, rtol=1e-7)


def test_terms_at_one_time_are_checked(system):
    pin = _pinned(system)
    W = pin.weight
    with pytest.raises(ValueError, match=r"at must be a time >= 0 \[s\] or 'end'"):
        CostTerm("c", lambda pt: pt["u2"], at=-1.0)
    with pytest.raises(ValueError, match="at must be a time"):
        Constraint("c", lambda pt: pt["u2"], upper=1.0, at=float("nan"))
    with pytest.raises(ValueError, match="at must be a time"):
        Constraint("c", lambda pt: pt["u2"], upper=1.0, at=True)
    late = CostTerm("late", lambda pt: pt["u2"], at=1.5)
    with pytest.raises(ValueError, match=r"'late': at = 1.5 s is after the horizon T = 1 s"):
        _pinned(system, costs=(late,))
    vec = CostTerm("vec", lambda pt: pt["X2"], at="end")
    with pytest.raises(ValueError, match="cost term 'vec' must be a scalar, got 3 entries"):
        _pinned(system, costs=(vec,))
    inf = Constraint("inf", lambda pt: 1 / (pt["contact1.fn"] - pin.fn_min - W), upper=1, at=0.0)
    with pytest.raises(ValueError, match=r"constraint 'inf' is -?inf at the plan's start"):
        _pinned(system, constraints=(inf,))
    bounds = Constraint("b", lambda pt: pt["X2"], lower=(0, 0), upper=1, at=0.2)
    with pytest.raises(ValueError, match="constraint 'b': lower has 2 entries"):
        _pinned(system, constraints=(bounds,))


def test_receding_and_fatrop_planners_refuse_them(system):
    """A re-plan window (its own time axis) and fatrop's stage structure cannot hold a term
    at one time: both say so by the term's name instead of dropping it."""
    from ocp.fatrop import FatropPlanner
    from ocp.problem import grasp_adaptation_problem
    from ocp.replan import Replanner

    end = CostTerm("terminal_height", lambda pt: pt["object.position"][2] ** 2, at="end")
    pb = grasp_adaptation_problem(system, N=4, costs=(end,))
    with pytest.raises(
        ValueError, match=r"Replanner: the problem has terms at one time \(terminal_height\)"
    ):
        Replanner(pb, None, 1e-3)
    with pytest.raises(ValueError, match=r"FatropPlanner: the problem has terms at one time"):
        FatropPlanner(pb)
