"""The planner's reported cost terms against its objective and against our own quadrature.

A plan reports ``meta["cost"]`` (IPOPT's objective) and ``meta["cost_terms"]`` (force,
moment, accel, turn: :meth:`ocp.solution.PlanReading.cost_terms`, read from the solution
by numpy code separate from the NLP's point function). Here, on a small grasp-adaptation
plan (Radau IIA, degree 3, six intervals; non-default weights, a different one per
acceleration):

* the terms sum to IPOPT's objective, and to the NLP objective re-evaluated at the plan;
* each term is recomputed from the plan's arrays with our own quadrature -- the Radau IIA
  nodes and weights in closed form, ``((4 -+ sqrt 6) / 10, 1)`` and ``((16 -+ sqrt 6) / 36,
  1 / 9)`` -- and our own derivatives (the interpolating cubic through each interval's
  node and collocation states, differentiated), the turn from the state polynomial's
  ``v2', v4'`` (equal to the model's ``S2 nu`` there, by collocation);
* away from the optimum (the plan perturbed in every variable) the terms still sum to the
  NLP objective evaluated there, and each equals our recomputation, the turn from the
  system's own ``S2`` (not the planner's model): every term is non-zero there, so a term
  that is ~0 at the optimum (the turn) is checked too.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from casroll import paper_system
from casroll.model.layout import LAMBDA
from casroll.ocp import GraspPlanner, Weights, grasp_adaptation_problem

W_ACCEL = tuple(np.linspace(0.05, 0.2, 10))
WEIGHTS = Weights(force=1.3, moment=2.0, accel=W_ACCEL, turn=0.3)  # length: default 0.1 m
S6 = math.sqrt(6.0)
RADAU_POINTS = np.array([(4 - S6) / 10, (4 + S6) / 10, 1.0])
RADAU_WEIGHTS = np.array([(16 - S6) / 36, (16 + S6) / 36, 1.0 / 9.0])


@pytest.fixture(scope="module")
def planned():
    system = paper_system()
    pb = grasp_adaptation_problem(system, T=1.0, N=6, move_time=0.8, weights=WEIGHTS)
    planner = GraspPlanner(pb, quiet=True)
    plan = planner.solve()
    assert plan.meta["success"]
    assert (planner.collocation.scheme, planner.transcription.d) == ("radau", 3)
    nlp = planner._nlp["nlp"]
    f = ca.Function("f", [nlp["x"], nlp["p"]], [nlp["f"]])
    return system, pb, planner, plan, lambda V: float(f(V, planner._parameters))


def _own_terms(system, pb, t_nodes, X, Xc, lam, Ud_turn=None):
    """The four terms from node states ``X`` (N+1, nx), collocation states ``Xc`` (N d,
    nx) and forces ``lam`` (N d, 8), with our quadrature and derivatives. ``Ud_turn``:
    ``(v2', v4')`` (N d, 2) at the points; default the state polynomial's derivative."""
    L = system.layout
    N, d = len(t_nodes) - 1, 3
    h = np.diff(t_nodes)
    assert np.allclose(h, h[0])
    h = h[0]
    quad = np.tile(RADAU_WEIGHTS, N) * h  # weight of each collocation point
    W = system.obj_body.mass * np.linalg.norm(system.gravity)
    w = pb.weights
    fn = -lam[:, LAMBDA.indices(("F1z", "F2z"))]
    mz = lam[:, LAMBDA.indices(("M1z", "M2z"))]
    # derivatives of each interval's interpolating cubic through [X_k, Xc_k1..Xc_k3]
    tau = np.concatenate([[0.0], RADAU_POINTS])
    deriv = np.empty_like(Xc)
    for k in range(N):
        Y = np.vstack([X[k], Xc[k * d : (k + 1) * d]])  # (4, nx)
        coef = np.polyfit(tau, Y, 3)  # (4, nx)
        dcoef = coef[:-1] * np.array([3.0, 2.0, 1.0])[:, None]
        deriv[k * d : (k + 1) * d] = np.stack([np.polyval(c, RADAU_POINTS) for c in dcoef.T], 1) / h
    a = deriv[:, L.x["nu"]]
    if Ud_turn is None:
        Ud_turn = deriv[:, L.x.indices(("v2", "v4"))]
    turn = 0.5 * Ud_turn.sum(axis=1)
    return {
        "force": w.force * quad @ np.sum((fn / W) ** 2, axis=1),
        "moment": w.moment * quad @ np.sum((mz / (W * w.length)) ** 2, axis=1),
        "accel": quad @ (a**2 @ np.array(W_ACCEL)),
        "turn": w.turn * quad @ turn**2,
    }, a


def test_terms_sum_to_ipopts_objective(planned):
    _, _, _, plan, f = planned
    terms = plan.meta["cost_terms"]
    assert set(terms) == {"force", "moment", "accel", "turn"}
    assert sum(terms.values()) == pytest.approx(plan.cost, rel=1e-12)
    assert f(plan.V) == pytest.approx(plan.cost, rel=1e-12)
    assert terms["force"] > 0 and terms["moment"] > 0 and terms["accel"] > 0


def test_each_term_recomputed_from_the_plans_arrays(planned):
    system, pb, _, plan, _ = planned
    N = plan.meta["N"]
    h = pb.T / N
    want_t = (np.arange(N)[:, None] * h + h * RADAU_POINTS[None, :]).ravel()
    assert np.abs(plan.t_colloc - want_t).max() < 1e-14
    own, a = _own_terms(system, pb, plan.t, plan.X, plan.Xc, plan.lam)
    assert np.abs(a - plan.a).max() < 1e-9 * (1 + np.abs(plan.a).max())
    terms = plan.meta["cost_terms"]
    for name in ("force", "moment", "accel"):
        assert terms[name] == pytest.approx(own[name], rel=1e-10), name
    # the turn from the state polynomial: S2 nu to IPOPT's tolerance (the term is ~0 here)
    assert abs(terms["turn"] - own["turn"]) < 1e-10 * plan.cost


def test_terms_away_from_the_optimum(planned):
    """The plan perturbed by 5 % (and 1e-3 absolute) in every variable: terms sum to the
    NLP objective there and each equals our recomputation (turn: the system's S2 nu)."""
    system, pb, planner, plan, f = planned
    rng = np.random.default_rng(11)
    V = plan.V * (1 + 0.05 * rng.normal(size=plan.V.size)) + 1e-3 * rng.normal(size=plan.V.size)
    tr = planner.transcription
    X, Xc, Lam = tr.unpack(V)
    terms = planner.cost_terms(Xc, planner.accelerations(X, Xc), Lam)
    assert sum(terms.values()) == pytest.approx(f(V), rel=1e-12)
    L = system.layout.x
    K = Xc.shape[1]
    S2 = np.array(system.S2.map(K)(Xc[L["q"]], Xc[L["U"]])).reshape(10, K, -1)
    Ud = np.einsum("ikj,jk->ki", S2, Xc[L["nu"]])
    iv = system.layout.U.indices(("v2", "v4"))
    own, _ = _own_terms(system, pb, tr.t_nodes(pb.T), X.T, Xc.T, Lam.T, Ud[:, iv])
    for name in ("force", "moment", "accel", "turn"):
        assert own[name] > 1e-6 * f(V), name  # every term present
        assert terms[name] == pytest.approx(own[name], rel=1e-9), name
