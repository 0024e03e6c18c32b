"""The model-error estimator (casroll.estimator.model_error) and what the MPC does with it.

Checked against independent things: the model-error wrench against its closed form (the
mass error times ``g - a`` plus the push), the filter's wrench Jacobian against a finite
difference of the model's step under a wrench, the robust cone's least squeeze against an
LP solver, the filter's covariance against data drawn from its own model (NEES in the
chi-square band), and -- in a closed loop on the true plant -- the estimate against the
plant's real mass and push.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.stats import chi2

from casroll.estimator.model_error import ModelErrorEstimator, ModelErrorNoise
from casroll.model.system import paper_system
from casroll.sim.plants import N_WRENCH, theta_of


@pytest.fixture(scope="module")
def model():
    return paper_system(object_mass=1.6, name="model")


@pytest.fixture(scope="module")
def est(model):
    return ModelErrorEstimator(
        model, 1e-3, position=0.5e-3, angle=0.5e-3, contact=0.2e-3, compiled=False
    )


@pytest.fixture(scope="module")
def state(model):
    """A consistent grasp state with some motion, and torques near the grasp's."""
    from ocp.problem import grasp_adaptation_problem

    pr = grasp_adaptation_problem(model, N=6, T=1.0)
    x = np.array(pr.initial_state, float)
    rng = np.random.default_rng(3)
    L = model.layout.x
    x[L["nu"]] += 0.05 * rng.standard_normal(model.layout.x.size_of("nu"))
    tau = np.zeros(model.layout.ntau)
    tau[model.layout.tau.indices(("tau[y1]",))] = 20.0
    tau[model.layout.tau.indices(("tau[y3]",))] = -20.0
    return x, tau


def test_truth_is_the_mass_error_times_g_minus_a_plus_the_push(est, state, model):
    x, tau = state
    true = paper_system(object_mass=2.0, name="plant").obj_body
    push = np.array([1.5, 0.0, -4.0, 0.0, 0.0, 0.0])
    d = est.truth(x, tau, theta_of(true), push)
    xdot = np.array(est.plant.xdot(x, tau, theta_of(true), push)).ravel()
    a = xdot[model.layout.x["X2d"]]  # the object's acceleration (its rates are x2', y2', z2')
    g = np.asarray(model.gravity, float)
    expect = push[:3] + (2.0 - 1.6) * (g - a)
    assert np.allclose(d[:3], expect, rtol=0, atol=1e-9 * (1 + np.abs(expect).max()))


def test_wrench_jacobian_equals_a_finite_difference_of_the_model_step(est, state):
    x, tau = state
    step = est.sx_functions[0]
    nu0, G = (np.array(o) for o in step(x, tau, est.theta_model))
    # the model's RK4 step under a wrench, the same integrator, from casroll.mpc.TruePlant
    from casroll.mpc import TruePlant

    plant = TruePlant(est.system, 1e-3, compiled=False)
    nu = est.system.layout.x["nu"]
    for i in range(N_WRENCH):
        w = np.zeros(N_WRENCH)
        w[i] = 1.0
        xp = plant.step(x, tau, w)[nu]
        xm = plant.step(x, tau, -w)[nu]
        fd = (xp - xm) / 2
        # G is the RK4 weighting of the stages' input matrices: the step's Jacobian less
        # its O(h^2) terms (measured 1.8e-4 of |G| here)
        assert np.allclose(G[:, i], fd, atol=1e-10 + 5e-4 * np.abs(G).max())
    assert np.allclose(nu0.ravel(), plant.step(x, tau, np.zeros(N_WRENCH))[nu], atol=1e-12)


def test_second_order_noise_term_matches_monte_carlo(est, state):
    """(2a)'s second-order term against draws of the pose noise: the covariance of ``f(x +
    dx) - f(x) - J dx`` (``f`` the model's accelerations, ``J`` the noise function's exact
    Jacobian) over 1000 draws equals ``M M^T`` of the curvature function (second
    differences), and its mean ``mean``, within the draws' sampling error."""
    x, tau = state
    L = est.system.layout.x
    sx = est.sigma_x(x)
    mean, M = est.curvature(x, tau, sx)
    J, Jl = est._call(2, x, tau)
    J = J.reshape(L.size_of("nu"), -1, order="F")
    # the loop's force Jacobian alone (its own Function) is the noise function's J_l
    Jl = Jl.reshape(-1, J.shape[1], order="F")
    assert np.abs(est.force_noise(x, tau) - Jl).max() <= 1e-10 * (1 + np.abs(Jl).max())
    n = 1000
    f = est.plant.xdot
    dx = sx[:, None] * np.random.default_rng(7).standard_normal((sx.size, n))
    X = np.repeat(np.asarray(x, float)[:, None], n, axis=1)
    X[est._cols] += dx
    th = np.repeat(est.theta_model[:, None], n, axis=1)
    w0 = np.zeros((N_WRENCH, n))
    nu = np.array(f.map(n)(X, np.repeat(tau[:, None], n, axis=1), th, w0))[L["nu"]]
    nu0 = np.array(f(x, tau, est.theta_model, w0[:, 0])).ravel()[L["nu"]]
    q = (nu - nu0[:, None] - J @ dx).T
    C = M @ M.T
    # whitened by C's own scale: the sample covariance within 25 % (Frobenius), the mean
    # within 4 standard errors
    Ch = np.cov(q.T)
    se = np.sqrt(np.diag(C) / len(q))
    assert np.linalg.norm(Ch - C) <= 0.25 * np.linalg.norm(C), (np.linalg.norm(Ch - C), C)
    assert np.all(np.abs(q.mean(0) - mean) <= 4 * se + 1e-3 * np.abs(mean).max())


def test_lean_force_jacobian_equals_the_general_one(est, state, model):
    """``force_jacobian="lean"`` (forward derivatives mapped over the noisy coordinates)
    against the SX Jacobian of the forces at a few states and torques: round-off."""
    lean = ModelErrorEstimator(model, 1e-3, compiled=False, force_jacobian="lean")
    assert est.force_jacobian == "general"
    F, G = lean.force_noise_function, est.force_noise_function
    assert F.n_instructions() < G.n_instructions()
    x0, tau0 = state
    rng = np.random.default_rng(11)
    nu = model.layout.x["nu"]
    for _ in range(3):
        x = np.array(x0, float)
        x[nu] += 0.1 * rng.standard_normal(model.layout.x.size_of("nu"))
        tau = tau0 + 5.0 * rng.standard_normal(tau0.size)
        a = np.array(G(x, tau, est.theta_model))
        b = np.array(F(x, tau, est.theta_model))
        assert a.shape == b.shape == (8, len(est._cols))
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()
    with pytest.raises(ValueError, match="force_jacobian must be"):
        ModelErrorEstimator(model, 1e-3, compiled=False, force_jacobian="fast")


def test_lean_curvature_equals_the_full_one_bitwise(est, state):
    """The curvature from the distinct points (those differing only along coordinates the
    accelerations do not depend on evaluated once) and the sparse map equals the former
    graph (every point evaluated, the dense map) to the last bit, at the grasp state and
    at perturbed ones; and it evaluates fewer points."""
    x, tau = state
    lean, full = est._curvature(lean=True), est._curvature(lean=False)
    assert lean.name() == est.curvature_function.name()
    rng = np.random.default_rng(11)
    sx = est.sigma_x(x)
    for k in range(3):
        xk = np.array(x, float)
        if k:
            xk[est._cols] += 2 * sx * rng.standard_normal(sx.size)
        a, b = lean(xk, tau, est.theta_model, sx), full(xk, tau, est.theta_model, sx)
        assert np.array_equal(np.array(a[0]), np.array(b[0]))
        assert np.array_equal(np.array(a[1]), np.array(b[1]))
        assert np.abs(np.array(a[1])).max() > 0  # not a vacuous zero
    # the points evaluated: the map's length in each graph
    assert _map_length(lean) < _map_length(full)


def _map_length(F) -> int:
    """The number of points a curvature Function evaluates (its map node's length)."""
    for k in range(F.n_instructions()):
        if F.instruction_id(k) == ca.OP_CALL:
            fn = F.instruction_MX(k).which_function()
            if fn.is_a("Map", True):
                return int(fn.sparsity_out(0).size2())
    raise AssertionError("no map call in the curvature Function")


def test_least_squeeze_is_the_lp_optimum():
    from casroll.mpc.qp import MpcQP

    qp = MpcQP(4, 0.01, 1.0, 1.0, mu=0.25, fn_min=1.0, margin=0.5, mu_torsion=0.02)
    rng = np.random.default_rng(5)
    Wl, ub = qp.force_rows
    for _ in range(20):
        lam_c = rng.normal(0, 3, 8)
        lam_c[[2, 6]] = [-20, -20]  # index-ok: the two normal forces (Fz, the layout's Fn)
        e_s = np.array([0, 0.1, -1, 0, 0, -0.1, -1, 0.0]) + rng.normal(0, 0.05, 8)
        Lv = rng.normal(0, 0.1, (8, 10))
        tau_c, Tv, t_s = rng.normal(0, 2, 12), rng.normal(0, 0.1, (12, 10)), rng.normal(0, 0.2, 12)
        v = rng.normal(0, 1, 10)
        off = rng.normal(0, 1, 8)
        tight = np.abs(rng.normal(0, 0.3, ub.size))
        maps = (lam_c, Lv, e_s, tau_c, Tv, t_s)
        s, ok = qp.least_squeeze(maps, v, off, tight)
        tmax = np.array(qp.tau_max)
        lam0 = lam_c + Lv @ v + off
        tau0 = tau_c + Tv @ v
        A = np.concatenate([Wl @ e_s, t_s / tmax, -t_s / tmax])[:, None]
        b = np.concatenate([ub - tight - Wl @ lam0, 1 - tau0 / tmax, 1 + tau0 / tmax])
        lp = linprog([1.0], A_ub=A, b_ub=b, bounds=[(None, None)], method="highs")
        assert ok == (lp.status == 0)
        if ok:
            assert s == pytest.approx(lp.x[0], abs=1e-7 * (1 + abs(s)))


def test_filter_covariance_is_consistent_on_its_own_model(model):
    """Data drawn from the filter's own process and measurement model: the mean NEES of the
    wrench over 20 seeded runs lies in its 95 % chi-square band (a check of the algebra)."""
    noise = ModelErrorNoise()
    e = ModelErrorEstimator(model, 1e-3, noise)
    F, Q = e._process
    rng = np.random.default_rng(11)
    G = rng.normal(0, 5e-4, (10, N_WRENCH))
    J = rng.normal(0, 1.0, (10, 14))
    sx = np.full(14, 3e-4)
    R = (1e-3 * J * sx) @ (1e-3 * J * sx).T + np.diag(noise.floor2(10))
    Lr = np.linalg.cholesky(R)
    runs, K = 20, 300
    total = []
    for _ in range(runs):
        e.reset()
        s = np.linalg.cholesky(e.P) @ rng.standard_normal(12)
        ne = []
        for _ in range(K):
            e._pending = (np.zeros(10), G, (J * sx) @ (J * sx).T)  # its covariance
            z = G @ (s[:6] + s[6:]) + Lr @ rng.standard_normal(10)
            e.observe(z_as_state(model, z))
            s = F @ s + np.sqrt(np.diag(Q)) * rng.standard_normal(12)
            err = (s[:6] + s[6:]) - e.wrench
            ne.append(err @ np.linalg.solve(e.wrench_cov, err))
        total.append(np.mean(ne))
    # time samples of one run are correlated: the band of the run means, not of all samples
    lo_r, hi_r = chi2.ppf([0.025, 0.975], 6 * runs) / runs
    m = float(np.mean(total))
    assert lo_r <= m <= hi_r, (m, lo_r, hi_r)


def z_as_state(model, z):
    x = np.zeros(model.layout.nx)
    x[model.layout.x["nu"]] = z
    return x


def test_bad_settings_are_refused_in_one_line(model):
    with pytest.raises(ValueError, match="transient_time must be > 0"):
        ModelErrorNoise(transient_time=0.0)
    with pytest.raises(ValueError, match="curvature must be >= 0"):
        ModelErrorNoise(curvature=-1.0)
    with pytest.raises(ValueError, match="period must be positive"):
        ModelErrorEstimator(model, -1.0)
    with pytest.raises(ValueError, match="position noise must be >= 0"):
        ModelErrorEstimator(model, 1e-3, position=math.nan)


# ---------------------------------------------------------------------- closed loop
# Short episodes of the robustness scenario (a 1.2 s plan, the push at 0.5 s, the MPC
# without re-planning, as tests/test_mpc_family.py), the tuned model mass (-20 %).
SHORT = {"T": 1.2, "move_time": 1.0, "push_start": 0.5, "replan": False}
SEEDS = (1, 2)


@pytest.fixture(scope="module")
def loops():
    from ocp.robustness import ESTIMATED, Scenario, run_scenario

    out = []
    for seed in SEEDS:
        sc = Scenario(**SHORT, seed=seed)
        res = run_scenario(sc, (ESTIMATED,), record=True)
        out.append((sc, res.episodes[ESTIMATED], res.rows[0]))
    return out


def _truth(sc, ep, step=10):
    """(period indices, true wrench d, the estimate's d and covariance, the true and
    predicted forces, the predicted forces' covariance) every ``step`` periods."""
    from casroll.mpc import Push

    model = paper_system(object_mass=sc.mass * (1 + sc.mass_error), name="model")
    e = ModelErrorEstimator(model, sc.control_period, compiled=False)
    th = theta_of(paper_system(object_mass=sc.mass, name="plant").obj_body)
    push = Push(sc.push_force, sc.push_start, sc.push_duration)
    E = ep.meta["estimates"]
    ks = np.arange(0, len(E), step)
    d = np.array([e.truth(ep.x[k], ep.tau[k], th, push.wrench(ep.t[k])) for k in ks])
    return ks, d, E


def test_the_estimate_meets_its_bounds_against_the_plants_mass_and_push(loops):
    for sc, ep, row in loops:
        ks, d, E = _truth(sc, ep)
        dh = np.array([E[k]["wrench"] for k in ks])
        P = np.array([E[k]["wrench_cov"] for k in ks])
        err = d - dh
        sd = np.sqrt(np.einsum("kii->ki", P))
        # every component within 3 sigma in 98 % of the sampled periods (the push's first
        # period is not: the prediction cannot know it; 1 sample in 120)
        assert np.mean(np.abs(err) <= 3 * sd) >= 0.98
        # the stated bounds: the force 0.5 N (rms over the run); the mass within 0.05 kg
        # (2.5 %) from t = 0.3 s on (the push moves it: measured 0.043 kg at most) and
        # within 0.02 kg (1 %) at the end (measured 0.014 kg)
        assert np.sqrt(np.mean(err[:, :3] ** 2)) <= 0.5
        m = np.array([E[k]["mass"] for k in range(len(E))])
        late = np.array([E[k]["t"] for k in range(len(E))]) >= 0.3
        assert np.abs(m[late] - sc.mass).max() <= 0.05
        assert abs(m[-1] - sc.mass) <= 0.02
        assert not row["slip"] and row["min_cone_margin_N"] > 0


def test_the_prediction_is_conservative_and_the_filtered_nees_in_its_band(loops):
    """NEES against the truth (the plant's real model-error wrench), every 10th period of
    both runs, no period excluded (n = 240 samples, 6 degrees of freedom).

    The filtered estimate of the period just measured, its covariance from (2a) -- the pose
    noise's linear and second-order terms, and the floor identified on seeds 11-13, not
    these: measured mean NEES 6.08 (median 4.67) where the chi-square 95 % band of the mean
    of 240 samples is 5.57 - 6.45 (over all 2398 periods: 5.73). With the linear term and
    a diagonal floor alone it was 21.9.

    The prediction the controller's cone uses (one period on) keeps the transient's process
    noise, the allowance for a push that may start in any period: its mean NEES is below
    the band (measured 0.28), so it does not understate the error."""
    post, prior = [], []
    for sc, ep, _ in loops:
        ks, d, E = _truth(sc, ep)
        for i, k in enumerate(ks):
            if k + 1 >= len(E) or E[k + 1]["posterior"] is None:
                continue
            dp, Pp = E[k + 1]["posterior"]  # filtered d of period k
            e = d[i] - dp
            post.append(e @ np.linalg.solve(Pp, e))
            e = d[i] - E[k]["wrench"]
            prior.append(e @ np.linalg.solve(E[k]["wrench_cov"], e))
    n = len(post)
    assert n == 240  # every 10th period of two 1200-period runs: none left out
    lo, hi = chi2.ppf([0.025, 0.975], 6 * n) / n
    assert np.mean(prior) <= lo, (np.mean(prior), lo)
    assert lo <= np.mean(post) <= hi, (np.mean(post), np.median(post), lo, hi, n)


def test_the_true_forces_lie_inside_the_robust_cones_bound(loops):
    from casroll.mpc.qp import MpcQP

    for sc, ep, _ in loops:
        mu = sc.mpc_cone_margin * sc.mu_model  # the design cone of (d)'s rows
        qp = MpcQP(4, 0.01, 1.0, 1.0, mu=mu, mu_torsion=sc.mu_torsion, facets=sc.facets)
        Wl, _ = qp.force_rows
        E = ep.meta["estimates"]
        z = []
        for k in range(len(E)):
            sd = np.sqrt(np.einsum("ij,jk,ik->i", Wl, E[k]["lam_cov"], Wl))
            z.append(Wl @ (ep.lam[k] - E[k]["lam_pred"]) / sd)
        z = np.array(z)
        # the rows are kept with k = 2 sigma: the true force inside in >= Phi(2) = 97.7 %
        assert np.mean(z <= 2.0) >= 0.977
