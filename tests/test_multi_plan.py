"""The K-contact planner (casroll.ocp.multi_plan) on a short three-finger turn.

References, none of them the planner: the goal it must reach; at every node the
distribution of its own forces against InternalForceQP with the exact circular cone and
the least force norm (the internal forces change no motion, so the plan's forces must be
the pointwise optimum for the wrench its motion needs); the system's consistency
residuals along the plan; and the K-contact law tracking the plan to its goal.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.control.multi_force import InternalForceQP, wrench_forces
from casroll.model.multi import lambda_vector
from casroll.ocp.multi_plan import MultiPlanError, guess_from_run, plan_multi
from casroll.scenario.multi_tasks import three_finger_task
from casroll.sim.multi_sim import MultiSimulator

DURATION, N = 1.0, 10


@pytest.fixture(scope="module")
def planned():
    task = three_finger_task(duration=DURATION, t_final=DURATION)
    run = MultiSimulator(task.tracker, task.reference).run(task.x0, DURATION, 5e-3, task.params)
    guess = guess_from_run(run, np.linspace(0.0, DURATION, N + 1), task.system)
    plan = plan_multi(
        task.system,
        task.x0,
        task.X2_goal,
        task.Phi2_goal,
        DURATION,
        N=N,
        guess=guess,
        fn_min=0.5,
        smooth=1e-2,
        tol=1e-9,
    )
    law_cost = float(np.sum(guess[2] ** 2, axis=1) @ _trapezoid(N, DURATION / N))
    return task, plan, law_cost


def _trapezoid(n, h):
    w = np.full(n + 1, h)
    w[[0, n]] = 0.5 * h
    return w


def test_plan_reaches_the_goal_inside_every_cone(planned):
    """The goal pose at rest; every node's forces inside the circular design cone above
    fn_min with no normal moment; less internal force than the law's own run."""
    task, plan, law_cost = planned
    assert plan.stats["status"] == "Solve_Succeeded"
    assert plan.cost < law_cost
    sys_ = task.system
    L = sys_.layout
    xf = plan.x[-1]
    assert_allclose(xf[L.x["X2"]], task.X2_goal, atol=1e-8)
    assert_allclose(xf[L.x["Phi2"]], task.Phi2_goal, atol=1e-8)
    assert_allclose(xf[L.x["nu"]], 0.0, atol=1e-8)
    lv = lambda_vector(3)
    for lam in plan.lam:
        for k in range(1, 4):
            fn = -lam[lv.index(f"F{k}z")]
            assert fn >= 0.5 - 1e-7
            assert np.linalg.norm(lam[lv[f"Ft{k}"]]) <= 0.9 * sys_.mu[k - 1] * fn + 1e-7
            assert abs(lam[lv.index(f"M{k}z")]) < 1e-7


def test_plan_forces_are_the_pointwise_optimum(planned):
    """Given the plan's motion, its forces at every node are InternalForceQP's least-norm
    distribution in the exact circular cone for the wrench that motion needs."""
    task, plan, _law_cost = planned
    sys_ = task.system
    qp = InternalForceQP(3, 8, "exact")
    for x, lam in zip(plan.x, plan.lam, strict=True):
        G = np.array(sys_.grasp_map(x), float)
        ref = qp.solve(G, wrench_forces(G, G @ lam), 0.5, 0.9 * np.array(sys_.mu))
        assert ref.feasible
        assert_allclose(lam, ref.lam, rtol=0, atol=1e-5 * (1 + np.max(np.abs(lam))))


def test_plan_is_tracked_by_the_law(planned):
    """The plan's drift off the contacts (trapezoidal defects) stays below 1e-3, and the
    K-contact law tracking the plan's outputs ends within 1 mm / 1 mrad of the goal
    (measured: 2e-7 m, 3e-6 rad), every cone kept."""
    task, plan, _law_cost = planned
    sys_ = task.system
    L = sys_.layout
    drift = max(max(sys_.consistency(x).values()) for x in plan.x)
    assert drift < 1e-3  # trapezoidal defects: the plan's drift off the contacts
    ref = plan.reference(task.tracker)
    run = MultiSimulator(task.tracker, ref).run(task.x0, DURATION + 0.5, 5e-3, task.params)
    xf = run.x[-1]
    assert np.all(run.cone_ok == 1)
    assert np.max(np.abs(xf[L.x["X2"]] - task.X2_goal)) < 1e-3
    assert np.max(np.abs(xf[L.x["Phi2"]] - task.Phi2_goal)) < 1e-3


def test_plan_bad_input():
    task = three_finger_task()
    with pytest.raises(ValueError, match="N must be an integer >= 2"):
        plan_multi(task.system, task.x0, task.X2_goal, task.Phi2_goal, 1.0, N=1)
    with pytest.raises(ValueError, match="inconsistent state"):
        plan_multi(task.system, task.x0 + 1e-3, task.X2_goal, task.Phi2_goal, 1.0)
    assert issubclass(MultiPlanError, RuntimeError)
    with pytest.raises(ValueError, match="guess must be"):
        plan_multi(task.system, task.x0, task.X2_goal, task.Phi2_goal, 1.0, N=4, guess=(1, 2, 3))
