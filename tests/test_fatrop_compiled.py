"""fatrop with the planner's derivatives (ocp.fatrop, through nlpsol's cache): the same
optimum as IPOPT's on a small grasp plan, and bad options refused.

fatrop's planner is evaluated in the SX VM here (``evaluation="vm"``): the cache
mechanism is what is tested, and the stage layout's compiled library would cost a cold CI
run ~30 s of gcc; the compiled per-interval Functions equal the SX ones to 1e-12
(tests/test_ocp_compiled.py) and benchmarks/bench_ocp.py runs fatrop compiled."""

from __future__ import annotations

import numpy as np
import pytest

from casroll import paper_system
from casroll.ocp.fatrop import FatropPlanner
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.solve import GraspPlanner


@pytest.fixture(scope="module")
def problem():
    system = paper_system()
    return grasp_adaptation_problem(system, shift=0.05, move_time=0.5, T=0.6, N=10)


@pytest.mark.slow
def test_fatrop_compiled_matches_ipopt(problem):
    """fatrop (stage layout, separate node states, the planner's jac/grad/Hessian permuted
    into its order) and IPOPT (the planner's layout) reach the same optimum: cost to 1e-6
    relative, states to 1e-5."""
    ip = GraspPlanner(problem, quiet=True).solve()
    fp = FatropPlanner(problem, evaluation="vm")
    assert fp.derivatives == "planner"  # the default
    plan = fp.solve()
    assert plan.meta["status"] == "Solve_Succeeded"
    assert plan.meta["fatrop_derivatives"] == "planner"
    assert abs(plan.cost - ip.cost) <= 1e-6 * abs(ip.cost)
    assert np.abs(plan.X - ip.X).max() < 1e-5


def test_fatrop_bad_options(problem):
    with pytest.raises(ValueError, match="derivatives must be one of"):
        FatropPlanner(problem, derivatives="exact")
    from casroll.ocp.collocation import Collocation

    with pytest.raises(ValueError, match="Radau collocation only"):
        FatropPlanner(problem, Collocation(3, "legendre"))
