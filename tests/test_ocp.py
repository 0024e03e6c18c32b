"""Optimal contact planning (issue #6): transcription, static optimum, warm starts, errors,
plan -> track -> compare.

Analytic cases
--------------
* Double integrator ``p'' = u`` from (0, 0) to (1, 0) in T = 1 minimising ``int u^2``:
  ``u = 6 - 12 t``, cost 12. For degree >= 2 (both schemes) the collocation space contains
  the optimum and the quadrature is exact for ``u^2``, so the discrete optimum *is* the
  continuous one. For degree 1 it is not; the discrete optimum is known in closed form
  (derived in the docstring of :func:`test_double_integrator_degree_1`).
* A ball (mass m, radius rho, weight W = m g) held at rest between two soft-finger
  contacts with friction mu, minimising ``fn1^2 + fn2^2`` -- see :func:`_ball_optimum`.
"""

from __future__ import annotations

import json
import logging
import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import minimize, minimize_scalar

from casroll.base.defaults import DEFAULTS
from casroll.model.system import paper_system
from ocp import (
    Collocation,
    GraspPlanner,
    Plan,
    PlanError,
    Transcription,
    grasp_adaptation_problem,
    static_hold_problem,
)

MU = 0.5
HALF_PI = 0.5 * math.pi


@pytest.fixture(scope="module")
def system():
    return paper_system()


# ---------------------------------------------------------------------- collocation
@pytest.mark.parametrize("scheme", ["legendre", "radau"])
@pytest.mark.parametrize("d", [1, 2, 3, 4, 5])
def test_collocation_matrices(scheme, d):
    """C differentiates, D extrapolates and B integrates polynomials of degree <= d exactly
    (B: up to 2d - 1 for Legendre, 2d - 2 for Radau)."""
    c = Collocation(d, scheme)
    tr = c.tau_root
    for k in range(d + 1):
        vals = tr**k
        assert_allclose(vals @ c.C, k * c.points ** max(k - 1, 0) * (k > 0), atol=1e-10)
        assert_allclose(vals @ c.D, 1.0, atol=1e-10)
    exact = 2 * d - 1 if scheme == "legendre" else 2 * d - 2
    for k in range(exact + 1):
        assert_allclose(c.B @ c.points**k, 1.0 / (k + 1), atol=1e-12)
    if scheme == "radau":
        assert_allclose(c.points[-1], 1.0, atol=1e-15)


def test_collocation_rejects_bad_input():
    with pytest.raises(ValueError, match="scheme"):
        Collocation(3, "lobatto")
    with pytest.raises(ValueError, match="degree"):
        Collocation(0, "radau")


def _double_integrator(scheme: str, d: int, N: int = 10):
    """Solve the min-energy transfer with the generic transcription; (cost, u, t_colloc, h)."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    t, r, p = ca.SX.sym("t"), ca.SX.sym("r", 0), ca.SX.sym("p", 0)
    v = x[1]  # index-ok: the double integrator's own state
    point = ca.Function("di", [x, u, t, r, p], [ca.vertcat(v, u), u**2, ca.SX(0, 1)])
    tr = Transcription(point, N, Collocation(d, scheme))
    V = ca.MX.sym("V", tr.n_var)
    P = ca.MX.sym("P", 0)
    D = tr.derivatives(V, 1.0)
    lf, lg = ca.MX.sym("lf"), ca.MX.sym("lg", tr.n_con)
    opts = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.tol": 1e-12,
        "grad_f": ca.Function("gf", [V, P], [D["J"], D["grad"]]),
        "jac_g": ca.Function("jg", [V, P], [D["g"], D["jac"]]),
        "hess_lag": ca.Function("hl", [V, P, lf, lg], [D["hess"](lf, lg)]),
    }
    S = ca.nlpsol("di", "ipopt", {"x": V, "p": P, "f": D["J"], "g": D["g"]}, opts)
    LX = np.full((2, N + 1), -np.inf)
    LX[:, 0], LX[:, N] = 0.0, [1.0, 0.0]
    HX = -LX
    HX[:, 0], HX[:, N] = 0.0, [1.0, 0.0]
    free = np.full((2, N * d), np.inf)
    freeW = np.full((1, N * d), np.inf)
    lbx = tr.pack(LX, -free, -freeW, merge="max")
    ubx = tr.pack(HX, free, freeW, merge="min")
    sol = S(x0=0, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
    assert S.stats()["return_status"] == "Solve_Succeeded"
    _, _, W = tr.unpack(np.array(sol["x"]))
    return float(sol["f"]), W[0], tr.t_colloc(1.0), 1.0 / N


@pytest.mark.parametrize("scheme", ["legendre", "radau"])
@pytest.mark.parametrize("d", [2, 3, 4])
def test_double_integrator_exact(scheme, d):
    """Degree >= 2: cost 12 and u = 6 - 12 t at the collocation points, to 1e-6."""
    cost, u, tc, _ = _double_integrator(scheme, d)
    assert_allclose(cost, 12.0, rtol=0, atol=1e-6)
    assert_allclose(u, 6 - 12 * tc, rtol=0, atol=1e-6)


@pytest.mark.parametrize("scheme", ["legendre", "radau"])
def test_double_integrator_degree_1(scheme):
    """Degree 1 (midpoint rule / implicit Euler): the discrete optimum in closed form.

    Both schemes reduce to ``min sum h u_i^2`` s.t. ``sum h u_i = 0`` (v(1) = 0) and
    ``sum h u_i t_i = -1`` (p(1) = 1), ``t_i`` the interval midpoints (Legendre) or left
    ends (Radau: ``p_{k+1} = p_k + h v_{k+1}``). Stationarity gives ``u_i = alpha + beta
    t_i``; with ``sum h t_i^2 = 1/3 - h^2/12`` (midpoints) or ``(1 - h)(2 - h)/6`` (left
    ends) both give ``beta = -12 / (1 - h^2)`` and cost ``-beta = 12 / (1 - h^2)``:
    ``u = (6 - 12 t) / (1 - h^2)`` at the Legendre points (t = midpoints) and
    ``u = (6 + 6 h - 12 t) / (1 - h^2)`` at the Radau points (t = right ends).
    """
    cost, u, tc, h = _double_integrator(scheme, 1)
    assert_allclose(cost, 12.0 / (1 - h**2), rtol=0, atol=1e-6)
    expected = (6 - 12 * tc) if scheme == "legendre" else (6 + 6 * h - 12 * tc)
    assert_allclose(u, expected / (1 - h**2), rtol=0, atol=1e-6)


def test_transcription_does_not_grow_with_N(system):
    """One per-interval Function mapped over N: the same derivative Functions for any N."""
    sizes = {}
    for N in (4, 40):
        pl = GraspPlanner(grasp_adaptation_problem(system, N=N), quiet=True)
        fl = pl.transcription._flat
        sizes[N] = (
            pl.transcription.interval.n_instructions(),
            fl["jac"].n_instructions(),
            fl["hess"].n_instructions(),
            pl._nlp["derivatives"]["hess_lag"].n_nodes(),
            pl._nlp["derivatives"]["jac_g"].n_nodes(),
        )
    assert sizes[4] == sizes[40]


# ---------------------------------------------------------------------- static optimum
def _ball_forces(alpha1: float, alpha2: float, W: float, mu: float, fn_min: float):
    """Least ``fn1^2 + fn2^2`` holding a ball against its weight W with the contacts on the
    +y / -y sides at polar angles alpha1, alpha2 below the equator (scipy, 8 forces).

    Independent of casroll: contact points ``p_k = (0, +-cos a_k, -sin a_k)`` (unit ball;
    the radius cancels), outward normals ``n_k = p_k``, forces ``-fn_k n_k + Ft_k`` (Ft in
    the tangent plane) and normal moments ``m_k n_k``; equilibrium ``sum f_k = (0, 0, W)``,
    ``sum p_k x f_k + m_k n_k = 0``; cones ``mu^2 fn^2 >= |Ft|^2``, ``fn >= fn_min``.
    """
    pts, frames = [], []
    for a, side in ((alpha1, 1.0), (alpha2, -1.0)):
        n = np.array([0.0, side * math.cos(a), -math.sin(a)])
        e1 = np.array([1.0, 0.0, 0.0])
        frames.append((n, e1, np.cross(n, e1)))
        pts.append(n)

    def wrench(v):
        F, M = np.zeros(3), np.zeros(3)
        for k in range(2):
            fn, ta, tb, mz = v[4 * k : 4 * k + 4]
            n, e1, e2 = frames[k]
            f = -fn * n + ta * e1 + tb * e2
            F += f
            M += np.cross(pts[k], f) + mz * n
        return np.concatenate([F - [0, 0, W], M])

    cons = [{"type": "eq", "fun": wrench}]
    for k in range(2):
        cons.append(
            {
                "type": "ineq",
                "fun": lambda v, k=k: mu**2 * v[4 * k] ** 2 - v[4 * k + 1] ** 2 - v[4 * k + 2] ** 2,
            }
        )
        cons.append({"type": "ineq", "fun": lambda v, k=k: v[4 * k] - fn_min})
    v0 = np.array([W / mu, 0, W / 2, 0] * 2)
    res = minimize(
        lambda v: v[0] ** 2 + v[4] ** 2,
        v0,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-13, "maxiter": 500},
    )
    # SLSQP may stop with "positive directional derivative" at the optimum to round-off:
    # check the point itself (equilibrium and cones) instead of its success flag.
    assert np.max(np.abs(wrench(res.x))) < 1e-8, res.message
    assert min(c["fun"](res.x) for c in cons[1:]) > -1e-8, res.message
    return res.x


def _ball_optimum(W: float, mu: float):
    """Closed forms (derivation).

    Symmetric contacts at polar angle ``a`` below the equator; per contact the normal force
    ``fn`` (inward) and the friction ``ft`` along the meridian (upwards) carry ``W / 2``:
    ``fn sin a + ft cos a = W / 2``; the horizontal parts cancel between the contacts and
    so do the friction moments. Minimising ``fn`` puts ``ft`` on the cone, ``ft = mu fn``:

        fn(a) = W / (2 (sin a + mu cos a))          (a = 0, the equator: W / (2 mu))

    ``sin a + mu cos a = sqrt(1 + mu^2) sin(a + atan mu)`` is largest at
    ``a* = pi/2 - atan mu = atan(1/mu)``, where each contact force is vertical (W / 2) and
    on the cone's edge: ``fn* = W / (2 sqrt(1 + mu^2))``. No placement does better: a
    force ``F`` inside a cone of half-angle ``atan mu`` needs ``fn >= |F| / sqrt(1 + mu^2)``
    and ``|F1|^2 + |F2|^2 >= W^2 / 2``. (By convexity and the mirror symmetry the least
    ``fn1^2 + fn2^2`` for a fixed symmetric placement is attained by symmetric forces.)
    """
    a_star = math.atan(1.0 / mu)
    return (
        a_star,
        W / (2 * math.sqrt(1 + mu**2)),
        lambda a: W / (2 * (math.sin(a) + mu * math.cos(a))),
    )


def test_ball_optimum_independent_scipy():
    """The closed forms against scipy on the 8 contact-force variables (+ placement)."""
    W, mu, fn_min = 2.0 * 9.81, MU, 1.0
    a_star, fn_star, fn_of = _ball_optimum(W, mu)
    for a in (0.0, 0.3, 0.7, a_star, 1.3):
        v = _ball_forces(a, a, W, mu, fn_min)
        assert_allclose(v[[0, 4]], fn_of(a), rtol=1e-6)

    # Where should the contacts sit? Optimise the two polar angles (no symmetry imposed).
    def cost(al):
        v = _ball_forces(al[0], al[1], W, mu, fn_min)
        return v[0] ** 2 + v[4] ** 2

    res = minimize(cost, [0.9, 1.3], method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-9})
    assert_allclose(res.x, [a_star, a_star], atol=1e-4)
    assert_allclose(math.sqrt(res.fun / 2), fn_star, rtol=1e-7)
    # And the one-parameter family agrees with its closed-form minimiser.
    one = minimize_scalar(lambda a: fn_of(a), bounds=(0, HALF_PI), method="bounded")
    assert_allclose(one.x, a_star, atol=1e-5)


def _static_plan(system, **kw) -> Plan:
    pb = static_hold_problem(system, T=4.0, N=20, mu=MU, fn_min=1.0, **kw)
    return GraspPlanner(pb, Collocation(3, "radau"), quiet=True).solve()


@pytest.fixture(scope="module")
def static_plan(system) -> Plan:
    return _static_plan(system)


def test_planner_finds_static_optimum(system, static_plan):
    """Object held still for 4 s, contacts free to roll on the ball from the equator: the
    plan settles at a* = atan(1/mu) below the equator with fn* = W / (2 sqrt(1 + mu^2))."""
    plan = static_plan
    W = plan.meta["problem"]["object_mass"] * 9.81
    a_star, fn_star, _ = _ball_optimum(W, MU)
    u24 = system.layout.x.indices(["u2", "u4"])
    alpha_end = plan.X[-1, u24] - HALF_PI  # u2, u4 below the equator
    assert_allclose(alpha_end, a_star, rtol=1e-2)
    assert_allclose(plan.fn[-1], fn_star, rtol=1e-2)
    # It is much tighter than 1 %: the last interval is static and exact.
    assert_allclose(plan.fn[-1], fn_star, rtol=1e-5)
    assert_allclose(alpha_end, a_star, rtol=1e-3)
    # On the cone's edge, and the object is held (Newton-Euler with zero acceleration).
    assert_allclose(plan.cone_margin()[-1], 0.0, atol=1e-5)


def test_planner_fixed_polar_angle(system):
    """Contacts allowed only down to a = 0.5 rad: they go there, fn = W / (2 (sin a + mu
    cos a)) -- the fixed-angle answer, on the friction limit."""
    a = 0.5
    plan = _static_plan(system, alpha_max=a)
    W = plan.meta["problem"]["object_mass"] * 9.81
    _, _, fn_of = _ball_optimum(W, MU)
    u24 = system.layout.x.indices(["u2", "u4"])
    assert_allclose(plan.X[-1, u24] - HALF_PI, a, atol=1e-6)
    assert_allclose(plan.fn[-1], fn_of(a), rtol=1e-5)
    assert plan.fn.min() >= 1.0 - 1e-6
    assert plan.cone_margin().min() >= -1e-6


# ---------------------------------------------------------------------- io, warm, errors
def test_plan_save_load_round_trip(system, tmp_path):
    pb = static_hold_problem(system, T=1.0, N=4)
    plan = GraspPlanner(pb, quiet=True).solve()
    path = plan.save(tmp_path / "plans" / "p.npz")
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]  # no temp left
    back = Plan.load(path)
    for k in ("t", "t_colloc", "X", "Xc", "a", "lam", "tau", "V", "lam_x", "lam_g"):
        assert_allclose(getattr(back, k), getattr(plan, k), rtol=0, atol=0)
    assert back.meta == json.loads(json.dumps(plan.meta))
    t = np.linspace(0, 1, 7)
    assert_allclose(back.state(t), plan.state(t), rtol=0, atol=0)
    with pytest.raises(ValueError, match="not a plan"):
        np.savez(tmp_path / "bad.npz", x=np.zeros(2))
        Plan.load(tmp_path / "bad.npz")


def test_plan_polynomials_match_the_collocation_values(static_plan):
    """The stored points lie on the interval polynomials; a is the nu polynomial's rate."""
    plan = static_plan
    assert_allclose(plan.state(plan.t_colloc), plan.Xc, atol=1e-12)
    assert_allclose(plan.state(plan.t), plan.X, atol=1e-9)
    assert_allclose(plan.accel(plan.t_colloc), plan.a, atol=1e-9)
    assert_allclose(plan.forces(plan.t_colloc), plan.lam, atol=1e-9)


def test_warm_start_from_plan_and_from_simulation(system):
    pb = static_hold_problem(system, T=2.0, N=10)
    pl = GraspPlanner(pb, quiet=True)
    cold = pl.solve()
    warm = pl.solve(warm_start=cold)
    assert warm.meta["warm_solver"] and warm.meta["iterations"] <= 3
    assert_allclose(warm.cost, cold.cost, rtol=1e-6)
    # A plan on another grid (degree 2, N = 6) is interpolated as a primal guess.
    other = GraspPlanner(
        static_hold_problem(system, T=2.0, N=6), Collocation(2, "legendre"), quiet=True
    ).solve()
    from_other = pl.solve(warm_start=other)
    assert from_other.meta["warm_start"] == "plan (interpolated)"
    assert_allclose(from_other.cost, cold.cost, rtol=1e-6)
    # From a simulated trajectory (SimResult): the planned states and forces, resampled.
    from casroll.sim.simulator import SimResult

    t = np.linspace(0, 2.0, 41)
    sim = SimResult(
        t=t,
        x=cold.state(t),
        y=np.zeros((41, 10)),
        ydot=np.zeros((41, 10)),
        y_ref=np.zeros((41, 10)),
        ydot_ref=np.zeros((41, 10)),
        yddot_ref=np.zeros((41, 10)),
        tau=np.zeros((41, 12)),
        lam=cold.forces(t),
        cone_ok=np.ones(41),
    )
    from_sim = pl.solve(warm_start=sim)
    assert from_sim.meta["warm_start"] == "simulation (interpolated)"
    assert from_sim.meta["iterations"] < cold.meta["iterations"]
    assert_allclose(from_sim.cost, cold.cost, rtol=1e-6)


def test_infeasible_problem_raises_plan_error_naming_the_constraint(system, tmp_path):
    """mu = 0.01 with both contacts pinned to the equator: holding the 2 kg ball needs
    fn >= W / (2 mu) = 981 N, beyond the 100 N arm force bound. IPOPT reports local
    infeasibility; the error names the most violated constraint (the object cannot keep
    its path: the path fixes its pose, so its vertical rate defect is what breaks -- it
    would slip down) and the binding ones (friction cones, arm force bounds)."""
    lo, hi = np.full(10, -np.inf), np.full(10, np.inf)
    lo[[2, 3, 7, 8]] = hi[[2, 3, 7, 8]] = [HALF_PI, HALF_PI, HALF_PI, -HALF_PI]
    pb = static_hold_problem(
        system, T=1.0, N=5, mu=0.01, U_lower=tuple(lo), U_upper=tuple(hi), name="pinned"
    )
    with pytest.raises(PlanError) as info:
        GraspPlanner(pb, quiet=True, max_iter=300).solve()
    err = info.value
    msg = str(err)
    assert err.status == "Infeasible_Problem_Detected"
    assert "Most violated constraint: collocation defect of z of the object, interval" in msg
    assert "friction cone at contact 1" in msg and "torque bound on arm" in msg
    assert err.violations[0][0].startswith("collocation defect of z of the object")
    assert not err.plan.success and err.plan.X.shape == (pb.N + 1, 38)  # last iterate kept
    back = Plan.load(err.plan.save(tmp_path / "failed.npz"))  # and it can be saved
    assert back.meta["status"] == "Infeasible_Problem_Detected"


def test_constraint_names(system):
    pl = GraspPlanner(grasp_adaptation_problem(system, N=4), quiet=True)
    tr = pl.transcription
    per = tr.n_g_interval
    # Radau: 28 defect rows x 3 points, then the path rows (8) x 3, then tau (the object
    # path is a bound on the object pose, not a row).
    assert (
        pl.constraint_name(0) == "collocation defect of x of effector 1, interval 1, "
        "collocation point 1"
    )
    i_cone = 2 * per + 28 * 3 + 1 * 8 + 7  # interval 3, point 2, "friction cone at contact 2"
    assert (
        pl.constraint_name(i_cone) == "friction cone at contact 2, interval 3, collocation point 2"
    )
    assert pl.constraint_name(per - 12).startswith("torque bound on arm 1 force x, interval 1")


def test_progress_is_logged_not_printed(system, caplog, capfd):
    pb = static_hold_problem(system, T=1.0, N=4)
    with caplog.at_level(logging.INFO, logger="ocp.solve"):
        GraspPlanner(pb, log_every=1).solve()
    assert any("IPOPT iter" in r.message for r in caplog.records)
    assert any("planned static_hold" in r.message for r in caplog.records)
    out = capfd.readouterr().out
    assert "iter" not in out and "Ipopt" not in out.replace("Ipopt is released", "")


# ---------------------------------------------------------------------- plan -> track
@pytest.mark.slow
def test_plan_track_compare_with_model_error(tmp_path):
    """Grasp adaptation planned on a model with the object mass 10 % high (2.2 kg), tracked
    by the output-II law built on that model, simulated on the true 2.0 kg system from a
    perturbed initial state (2 mm, 0.01 rad, 0.02 rad on the object contacts).

    The bounds are derived, not taken from a run (tests/oracles.py): on the ball (the
    controlled output II) from the linear error dynamics e'' + Kd e' + Kp e = -d driven by
    the model-mismatch acceleration d (plant and model Lie derivatives along the run), on
    the effectors (uncontrolled) from the rolling kinematics, which feed their drift only
    by the errors on the ball. Measured: 2.8 mm on the ball (bound 3.2-3.3 mm), 2.3 / 5.0 mm
    on the effectors (bounds 4.8 / 5.7 mm; 2.3 / 5.1 and 5.0 / 5.9 with the plan that went
    to the plates' edges, before plan.edge_margin). The true contact forces keep fn >= fn_min and
    stay inside the friction cone (mu = 0.5) all along.
    """
    from oracles import locus_error_bounds

    from casroll.control.law import OUTPUT_II, Gains, Tracker
    from casroll.sim.simulator import Simulator
    from ocp.compare import compare, perturbed_state, plan_reference

    model = paper_system(object_mass=2.2, name="model")
    true = paper_system(object_mass=2.0, name="true")
    pb = grasp_adaptation_problem(model, N=40, mu=MU, fn_min=1.0)
    planner = GraspPlanner(pb, quiet=True)
    plan = planner.solve()
    # The plan: contacts roll below the equator until the planner's bound, edge_margin
    # inside the 0.1 m plates, stops them (0.9 rad below; 1.0 rad at the edge itself).
    bound = 0.1 - DEFAULTS["plan"]["edge_margin"]
    Lx = model.layout.x
    assert plan.X[-1, Lx.index("u2")] - HALF_PI > 0.85
    on_plates = np.abs(plan.X[:, Lx.indices(["u1", "v1", "u3", "v3"])]).max()
    assert bound - 1e-6 < on_plates <= bound + 1e-8  # the bound, active (IPOPT's 1e-8)
    tracker = Tracker(model, OUTPUT_II)
    ref = plan_reference(plan, model, dt=1e-3)
    # The reference reproduces the plan's output at the collocation points.
    y_plan = np.hstack([plan.Xc[:, Lx[b]] for b in ("object", "U2", "U4")])
    assert_allclose(ref.sample(plan.t_colloc)[:10].T, y_plan, atol=1e-6)
    sim = Simulator(tracker, dt=1e-3, plant=true).run(
        perturbed_state(true, plan), ref, plan.T, tracker.params(fn_min=1.0, mu=MU)
    )
    cmp = compare(plan, sim, true, mu=MU, fn_min=1.0)
    s = cmp.summary
    g = Gains()
    bounds, d, e_bound = locus_error_bounds(plan, sim, tracker, true, g.kp[0], g.kd[0])
    # The tracking error obeys the linear error dynamics all along ...
    assert np.all(np.abs(sim.error) <= e_bound + 1e-7)
    # ... so the loci stay within the derived bounds (none vacuous: all below 1 cm).
    for label, mm in bounds.items():
        assert s["loci"][label]["max_mm"] <= mm < 10.0, (label, s["loci"][label], mm)
    assert s["max_locus_error_mm"] <= max(bounds.values())
    assert s["sim"]["fn_ok"] and s["sim"]["min_fn_N"] >= 1.0
    assert s["sim"]["cone_ok"] and s["sim"]["min_cone_margin_N"] > 0.0
    assert s["plan"]["fn_ok"] and s["plan"]["cone_ok"]
    assert max(s["sim"]["max_residuals"].values()) < 1e-8
    # What is left at the end is the steady offset of a PD outer loop under a 10 % model
    # error (no integral action): at rest e'' = e' = 0, so e = -d / Kp. The law
    # compensates 2.2 kg of weight on a 2.0 kg ball, so the ball rides higher (z error
    # -4.3 mm) and the object contacts sit ~0.03 rad (3 mm) off the plan; both settle
    # within the 0.5 s design settling time.
    e_end = sim.error[-1]
    z2, u2, u4 = tracker.layout.y.indices(["z2", "u2", "u4"])
    assert e_end[z2] < -1e-3  # higher, not lower
    assert_allclose(e_end[[z2, u2, u4]], -d[-1, [z2, u2, u4]] / g.kp[0], rtol=1e-4)
    i1 = np.searchsorted(sim.t, 1.5)
    assert_allclose(sim.error[i1:, u2], e_end[u2], atol=2e-3)
    # The tracked run (a real SimResult of the true plant) warm-starts the planner.
    again = planner.solve(warm_start=sim)
    assert again.meta["warm_start"] == "simulation (interpolated)"
    assert_allclose(again.cost, plan.cost, rtol=1e-6)


def test_schemes_and_hessian_options_agree(system):
    """Radau and Legendre (degree 3, and degree 2) plan the same grasp adaptation; the exact
    Hessian (with the torque rows' curvature) gives the same plan as the default."""
    pb = grasp_adaptation_problem(system, N=20)
    radau = GraspPlanner(pb, Collocation(3, "radau"), quiet=True).solve()
    # The variants in CasADi's VM (compiled = VM: tests/test_ocp_compiled.py): their own
    # compiled blocks cost ~45 s of a cold CI run.
    legendre = GraspPlanner(pb, Collocation(3, "legendre"), quiet=True, evaluation="vm").solve()
    assert_allclose(legendre.cost, radau.cost, rtol=2e-4)
    Lx = system.layout.x
    assert_allclose(legendre.X[-1, Lx["U"]], radau.X[-1, Lx["U"]], atol=2e-3)
    # Legendre: the object path holds at the interval ends (end_rows), not only inside.
    pose = np.stack([pb.object_path(t) for t in legendre.t])
    assert_allclose(legendre.X[:, Lx["object"]], pose, atol=1e-9)
    small = static_hold_problem(system, T=1.0, N=5)
    a = GraspPlanner(small, quiet=True).solve()
    b = GraspPlanner(small, quiet=True, torque_curvature=True, evaluation="vm").solve()
    assert_allclose(b.cost, a.cost, rtol=1e-8)
    assert_allclose(b.V, a.V, atol=1e-6)


@pytest.mark.slow
def test_example_04_runs(tmp_path):
    """The tutorial runs end to end (coarser grid) and writes figures and a summary."""
    import importlib.util
    import tempfile
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "04_plan_track_compare.py"
    spec = importlib.util.spec_from_file_location("example04", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert str(mod.DEFAULT_OUT).startswith(tempfile.gettempdir())
    summary = mod.main(["--out", str(tmp_path), "--N", "20"])
    for name in ("plan.npz", "tracked.npz", "summary.json", "loci.png", "forces.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert json.loads((tmp_path / "summary.json").read_text()) == json.loads(json.dumps(summary))
    assert summary["comparison"]["sim"]["cone_ok"] and summary["comparison"]["sim"]["fn_ok"]


def test_formulation_reduced_by_default_full_with_a_reason_or_an_error(system, caplog):
    """The planner solves the reduced NLP by default; a term at one time (``at=``) keeps
    the full NLP with a logged reason, ``formulation="reduced"`` then refuses, and an
    unknown formulation is refused at once (nothing is built or solved here)."""
    from dataclasses import replace

    from ocp.terms import CostTerm

    pb = static_hold_problem(system, T=1.0, N=4)
    assert GraspPlanner(pb, quiet=True).nlp_used == "reduced"
    assert GraspPlanner(pb, quiet=True, formulation="full").nlp_used == "full"
    pull = CostTerm("pull", lambda pt: pt["contact1.fn"] ** 2, 0.1, at=0.5)
    at = replace(pb, costs=(pull,))
    with caplog.at_level(logging.INFO, logger="ocp.solve"):
        assert GraspPlanner(at, quiet=True).nlp_used == "full"
    assert any("full NLP" in r.message and "pull" in r.message for r in caplog.records)
    with pytest.raises(ValueError, match=r"formulation='reduced' is not possible.*pull"):
        GraspPlanner(at, quiet=True, formulation="reduced").reduced  # noqa: B018
    with pytest.raises(ValueError, match="formulation must be one of"):
        GraspPlanner(pb, formulation="condensed")
