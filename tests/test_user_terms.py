"""User-defined planning terms (ocp.terms): extra costs and constraints of the named point.

Independent references: a closed-form optimum (a static hold with the contacts pinned on
the equator reduces to one squeeze force per point: the planner's force cost plus a
user's quadratic pull has its minimum at ``fn = w F* / (2 w_force + w)``), a user cap that
binds exactly where the unconstrained optimum would cross it, the point's names against
the layout's slices, and hand-made bad terms.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

import casroll as cr
from casroll.scenario.tasks import EQUATOR_U
from ocp.problem import static_hold_problem
from ocp.solve import GraspPlanner
from ocp.terms import Constraint, CostTerm, PlanPoint


@pytest.fixture(scope="module")
def system():
    return cr.paper_system()


def _pinned(system, **kw):
    """The object held still with the contacts fixed on the equator: every point's only
    freedom is the squeeze (and the twist moment)."""
    return static_hold_problem(system, T=1.0, N=4, U_lower=EQUATOR_U, U_upper=EQUATOR_U, **kw)


def _fn(system, plan):
    return -plan.lam[:, system.layout.lam.indices(("F1z", "F2z"))]


def test_user_cost_moves_the_squeeze_to_its_closed_form_optimum(system):
    """Cost w_force ((fn1/W)^2 + (fn2/W)^2) + w ((fn1 - F*)/W)^2 with fn1 = fn2 (the ball's
    horizontal balance): fn = w F* / (2 w_force + w) = 5 W for w = 2, F* = 10 W (above the
    cone's W / (2 mu)); both terms in meta['cost_terms'] by name, equal to their closed
    forms, and summing with the others to the plan's cost."""
    W = _pinned(system).weight
    w, target = 2.0, 10.0 * W
    pull = CostTerm("pull", lambda pt: ((pt["contact1.fn"] - target) / W) ** 2, w)
    pb = _pinned(system, costs=(pull,))
    plan = GraspPlanner(pb, quiet=True, evaluation="vm", tol=1e-10).solve()
    assert plan.success
    expect = w * target / (2 * pb.weights.force + w)
    assert expect > W / (2 * pb.mu)  # the cone does not bind
    assert_allclose(_fn(system, plan), expect, rtol=1e-6)
    terms = plan.meta["cost_terms"]
    assert terms["pull"] == pytest.approx(w * ((expect - target) / W) ** 2 * pb.T, rel=1e-6)
    assert terms["force"] == pytest.approx(2 * (expect / W) ** 2 * pb.T, rel=1e-6)
    assert sum(terms.values()) == pytest.approx(plan.cost, rel=1e-9)
    # Without the term the squeeze is the least the cone allows: the term did move it.
    base = GraspPlanner(_pinned(system), quiet=True, evaluation="vm", tol=1e-10).solve()
    assert_allclose(_fn(system, base), W / (2 * pb.mu), rtol=1e-5)  # on the cone (barrier)


def test_user_constraint_caps_the_squeeze_and_is_reported_binding(system):
    """The same pull with fn1 <= 3 W: the optimum sits on the cap at every point, and the
    planner's binding report names the user's constraint."""
    W = _pinned(system).weight
    pull = CostTerm("pull", lambda pt: ((pt["contact1.fn"] - 10 * W) / W) ** 2, 2.0)
    cap = Constraint("squeeze_cap", lambda pt: pt["contact1.fn"] / W, upper=3.0)
    pb = _pinned(system, costs=(pull,), constraints=(cap,))
    pl = GraspPlanner(pb, quiet=True, evaluation="vm", tol=1e-10)
    plan = pl.solve()
    assert plan.success
    assert_allclose(_fn(system, plan), 3.0 * W, rtol=1e-5)  # on the cap (barrier)
    lbg, ubg = pl._g_bounds
    g = np.array(pl.transcription.build(plan.V, pb.T, p=pl.parameters())[0]).ravel()
    binding = dict(pl.binding(g, lbg, ubg))
    assert binding.get("constraint 'squeeze_cap'") == pb.N * pl.transcription.d


def test_user_state_constraint_binds_where_the_free_optimum_crosses_it(system):
    """Static hold (contacts free to roll): the optimum rolls the object's contact 1.1 rad
    below the equator. A cap u2 <= pi/2 + 0.1 holds at every node and binds at each node
    after the start (where the free optimum is past it)."""
    cap = math.pi / 2 + 0.1
    u2 = system.layout.x.index("u2")
    free = GraspPlanner(static_hold_problem(system, T=2.0, N=8), quiet=True, evaluation="vm")
    u_free = free.solve().X[:, u2]
    con = Constraint("u2_cap", lambda pt: pt["u2"], upper=cap)
    pl = GraspPlanner(
        static_hold_problem(system, T=2.0, N=8, constraints=(con,)), quiet=True, evaluation="vm"
    )
    u_cap = pl.solve().X[:, u2]
    past = u_free > cap
    assert past[0] is np.False_ and np.all(past[1:])
    assert np.all(u_cap <= cap + 1e-8)
    assert_allclose(u_cap[1:], cap, atol=1e-6)


def test_plan_point_names_are_the_layouts_slices(system):
    L = system.layout
    z, a = ca.SX.sym("z", L.nx), ca.SX.sym("a", L.nnu)
    lam, t, tau = ca.SX.sym("lam", 8), ca.SX.sym("t"), ca.SX.sym("tau", L.ntau)
    pt = PlanPoint(L, z, a, lam, t, lambda: tau)
    same = [
        ("object.position", z[L.x["X2"]]),
        ("X2", z[L.x["X2"]]),
        ("object.rpy_rate", z[L.x["Phi2d"]]),
        ("u2", z[L.x.index("u2")]),
        ("a.U1d", a[L.nu["U1d"]]),
        ("object.acceleration", a[L.nu["X2d"]]),
        ("lambda.Ft2", lam[L.lam["Ft2"]]),
        ("contact2.fn", -lam[L.lam.index("F2z")]),
        ("tau.arm2", tau[L.tau["arm2"]]),
        ("t", t),
    ]
    for name, ref in same:
        assert ca.is_equal(ca.simplify(pt[name] - ref), ca.SX.zeros(ref.shape), 2), name
    for name in pt.names():  # every listed name resolves
        assert pt[name].size2() == 1, name  # a column (empty for the 0-size blocks)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        (
            {"costs": (CostTerm("c", lambda pt: pt["ball"]),)},
            r"cost term 'c': the plan point has no entry 'ball': use",
        ),
        (
            {"costs": (CostTerm("c", lambda pt: pt["X2"]),)},
            r"cost term 'c' must be a scalar, got 3 entries",
        ),
        (
            {"costs": (CostTerm("force", lambda pt: pt["t"]),)},
            r"cost term 'force': the name is taken",
        ),
        (
            {"costs": (CostTerm("c", lambda pt: ca.log(pt["u1"])),)},
            r"cost term 'c' is -inf at the plan's start",
        ),
        (
            {"costs": (CostTerm("c", lambda pt: pt["t"] * ca.SX.sym("k")),)},
            r"uses symbols that are not entries of the plan point",
        ),
        (
            {"costs": (CostTerm("c", lambda pt: ca.MX.sym("m")),)},
            r"cost term 'c' returned an MX expression",
        ),
        (
            {"costs": (CostTerm("c", lambda pt: 1 / 0),)},
            r"cost term 'c' failed on the plan point: ZeroDivisionError",
        ),
        (
            {"costs": (CostTerm("c", lambda pt: "x"),)},
            r"cost term 'c' must return an SX expression",
        ),
        (
            {"constraints": (Constraint("h", lambda pt: pt["X2"], upper=(1.0, 2.0)),)},
            r"constraint 'h': upper has 2 entries, the constraint 3 rows",
        ),
        (
            {"constraints": (Constraint("h", lambda pt: pt["u1"], lower=1.0, upper=0.0),)},
            r"constraint 'h': lower 1 > upper 0 \(row 0\)",
        ),
        (
            {
                "constraints": (
                    Constraint("h", lambda pt: pt["u1"], lower=-math.inf, upper=math.inf),
                )
            },
            r"constraint 'h' has no finite bound",
        ),
        (
            {
                "constraints": (
                    Constraint("h", lambda pt: pt["u1"]),
                    Constraint("h", lambda pt: pt["v1"]),
                )
            },
            r"constraint 'h': the name is taken",
        ),
        (
            {"costs": (Constraint("h", lambda pt: pt["u1"]),)},
            r"cost terms must be ocp.terms.CostTerm, got Constraint",
        ),
    ],
)
def test_bad_user_terms_are_one_line_errors(system, kw, message):
    with pytest.raises(ValueError, match=message) as err:
        static_hold_problem(system, T=1.0, N=2, **kw)
    assert "\n" not in str(err.value)


def test_start_check_squeezes_the_object(system):
    """The finiteness check at the plan's start uses compressive normal forces (fn_min plus
    the weight, module docstring): a term finite only for fn > 0 is accepted, one finite
    only in tension is refused naming it."""
    ok = CostTerm("log_squeeze", lambda pt: ca.log(pt["contact1.fn"] * pt["contact2.fn"]))
    static_hold_problem(system, T=1.0, N=2, costs=(ok,))  # no error
    bad = Constraint("tension", lambda pt: ca.sqrt(-pt["contact2.fn"]), upper=1.0)
    with pytest.raises(ValueError, match=r"constraint 'tension' is nan at the plan's start"):
        static_hold_problem(system, T=1.0, N=2, constraints=(bad,))


def test_bad_term_arguments(system):
    with pytest.raises(ValueError, match=r"cost term 'c': weight must be a finite number >= 0"):
        CostTerm("c", lambda pt: pt["t"], -1.0)
    with pytest.raises(ValueError, match=r"constraint 'h': lower must be a number or a vector"):
        Constraint("h", lambda pt: pt["t"], lower=float("nan"))
    with pytest.raises(ValueError, match=r"CostTerm: name must be a non-empty string"):
        CostTerm("", lambda pt: pt["t"])


def test_the_reduced_window_carries_the_user_terms(system):
    """The re-planner's window without the effectors' poses (ocp.reduced) transcribes the
    planner's point function, user terms included: the same cost and capped squeeze."""
    from ocp.reduced import ReducedWindow

    W = _pinned(system).weight
    pull = CostTerm("pull", lambda pt: ((pt["contact1.fn"] - 10 * W) / W) ** 2, 2.0)
    cap = Constraint("squeeze_cap", lambda pt: pt["contact1.fn"] / W, upper=3.0)
    pl = GraspPlanner(
        _pinned(system, costs=(pull,), constraints=(cap,)), quiet=True, evaluation="vm", tol=1e-10
    )
    plan = pl.solve()
    (lbx, ubx), (lbg, ubg) = pl._x_bounds(), pl._g_bounds
    args = {"p": pl.parameters(), "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
    r = ReducedWindow(pl).solve({**args, "x0": pl.initial_guess()}, warm=False)
    assert r.stats["return_status"] == "Solve_Succeeded"
    assert float(r.sol["f"]) == pytest.approx(plan.cost, rel=1e-8)
    lam = pl.transcription.unpack(r.sol["x"])[2]
    assert_allclose(-lam[system.layout.lam.index("F1z")], 3.0 * W, rtol=1e-5)
