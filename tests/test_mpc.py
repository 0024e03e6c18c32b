"""Force-aware MPC (issue 13): affine maps vs the law, the QP vs an independent solve,
MPC = tracker when no constraint binds, integral action vs the closed form, bad inputs."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from casroll import paper_system
from casroll.control.law import Gains, Tracker
from casroll.control.references import Quintic, Sampled
from casroll.mpc import (
    IntegralAction,
    MeasurementNoise,
    MpcController,
    MpcQP,
    Push,
    TrackerController,
    TruePlant,
    affine_maps,
    check_horizon,
    check_measurement,
    run_episode,
)
from casroll.mpc.qp import MAP_SHAPES, default_blocks
from casroll.scenario.tasks import centering_task, grasp_adaptation_task

GAINS = Gains()


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def grasp(system):
    task = grasp_adaptation_task(system)
    return task, Tracker(system, task.output)


@pytest.fixture(scope="module")
def maps_fn(grasp):
    return affine_maps(grasp[1])


def random_states(system, task, n, seed=0):
    rng = np.random.default_rng(seed)
    X, Uv = system.layout.x, system.layout.U
    c1, c2 = X["contact1"], X["contact2"]
    U0 = X["U"].start
    xs = []
    for _ in range(n):
        U = np.array(task.x0[X["U"]])
        U[Uv.indices(("u2", "u4"))] += rng.uniform(0.0, 0.5, 2)  # rolled below the equator
        U[Uv.indices(("u1", "v1", "u3", "v3"))] += rng.uniform(-0.03, 0.03, 4)
        x = system.consistent_state(
            task.x0[X["X2"]],
            rng.uniform(-0.2, 0.2, 3),
            U[c1.start - U0 : c1.stop - U0],
            U[c2.start - U0 : c2.stop - U0],
        )
        x[X["nu"]] = rng.normal(0, 0.1, X.size_of("nu"))
        xs.append(x)
    return xs


def scipy_qp(d: dict):
    """``(f, result)``: the horizon QP of the data ``d`` (``MpcQP.data``: diagonal
    Hessian ``h``, gradient ``g``, rows ``a w <= uba``, bounds ``w >= lbx``) solved by
    scipy's trust-constr, an independent solver; ``f`` is its objective."""
    H, g, A, ub, lb = np.diag(d["h"]), d["g"], d["a"], d["uba"], d["lbx"]

    def f(w):
        return 0.5 * w @ H @ w + g @ w

    ref = scipy.optimize.minimize(
        f,
        np.zeros(lb.size),
        jac=lambda w: H @ w + g,
        hess=lambda w: H,
        constraints=[scipy.optimize.LinearConstraint(A, -np.inf, ub)],
        bounds=scipy.optimize.Bounds(lb, np.full(lb.size, np.inf)),
        method="trust-constr",
        options={"gtol": 1e-11, "xtol": 1e-13, "maxiter": 3000},
    )
    assert ref.status in (1, 2), ref.message
    return f, ref


def _maps(F, x):
    return [np.array(m) for m in F(x)]


def test_affine_maps_are_the_law(system, grasp, maps_fn):
    """law(x, y, y', v) = (tau_c + Tv v + s t_s, lam_c + Lv v + s e_s) at the law's squeeze s,
    for random states and commands (exact affine maps, 1e-9)."""
    task, tr = grasp
    rng = np.random.default_rng(3)
    p = Tracker.params()
    for x in random_states(system, task, 5):
        lam_c, Lv, e_s, tau_c, Tv, t_s = _maps(maps_fn, x)
        y, y1 = (np.array(o).ravel() for o in tr.output_fn(x))
        for _ in range(2):
            v = rng.normal(0, 2.0, 10)
            tau, lam, _ = (np.array(o).ravel() for o in tr.law(x, y, y1, v, p))
            la, ta = lam_c.ravel() + Lv @ v, tau_c.ravel() + Tv @ v
            s = float(np.dot(lam - la, e_s.ravel()) / np.dot(e_s.ravel(), e_s.ravel()))
            assert np.abs(la + s * e_s.ravel() - lam).max() < 1e-9 * (1 + np.abs(lam).max())
            assert np.abs(ta + s * t_s.ravel() - tau).max() < 1e-9 * (1 + np.abs(tau).max())
        # the commanded output acceleration is realised: y'' = Jh nu' + ... = v
        xdot = np.array(tr.closed_loop(x, y, y1, v, p)).ravel()
        ydd = np.array(_ydd(tr)(x, xdot)).ravel()
        assert np.abs(ydd - v).max() < 1e-8


def _ydd(tr):
    import casadi as ca

    x = tr.system.sym["x"]
    xd = ca.SX.sym("xd", 38)
    y1 = tr.output_fn(x)[1]
    return ca.Function("ydd", [x, xd], [ca.jtimes(y1, x, xd)])


def _qp_inputs(system, task, tr, maps_fn, x, qp, scale=1.0, seed=0):
    rng = np.random.default_rng(seed)
    y, y1 = (np.array(o).ravel() for o in tr.output_fn(x))
    R = task.reference.sample(0.05 + qp.h * np.arange(qp.N))
    R[20:30] += scale * rng.normal(0, 1, (10, 1))  # a demanding reference acceleration
    maps = [m.reshape(s, order="F") for m, s in zip(_maps(maps_fn, x), MAP_SHAPES, strict=True)]
    return maps, y, y1, R


LIMITS = {
    "mu": 0.35,
    "fn_min": 5.0,
    "margin": 0.5,
    "mu_torsion": 0.02,
    "tau_max": (40.0,) * 3 + (8.0,) * 3 + (40.0,) * 3 + (8.0,) * 3,
}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_qp_second_solver(system, grasp, maps_fn, seed):
    """daqp (the default) and qpOASES agree on the default-scaled QP at random states."""
    task, tr = grasp
    x = random_states(system, task, 1, seed=20 + seed)[0]
    a = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, **LIMITS)
    b = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, **LIMITS, solver="qpoases")
    maps, y, y1, R = _qp_inputs(system, task, tr, maps_fn, x, a, scale=30.0, seed=seed)
    d = a.data(maps, y, y1, np.zeros(10), R)
    ra, _ = a.solve(d)
    rb, _ = b.solve(d)
    assert ra.success and rb.success
    assert np.sum(d["a"] @ ra.w > d["uba"] - 1e-7) > 0  # constraints bind
    assert np.abs(ra.v - rb.v).max() < 1e-6 * (1 + np.abs(ra.v).max())


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0])
def test_qp_against_scipy(system, grasp, maps_fn, seed):
    """The conic solution equals scipy's trust-constr on the same data at random states, with
    constraints binding, and its forces (through the maps) satisfy the constraints.
    (A better-scaled instance -- eps_s 1e-3, rho 100 -- for scipy's interior point.)"""
    task, tr = grasp
    x = random_states(system, task, 1, seed=10 + seed)[0]
    qp = MpcQP(4, 0.025, GAINS.kp, GAINS.kd, 0.0, **LIMITS, eps_s=1e-3, rho=100.0)
    maps, y, y1, R = _qp_inputs(system, task, tr, maps_fn, x, qp, scale=30.0, seed=seed)
    d = qp.data(maps, y, y1, np.zeros(10), R)
    res, _ = qp.solve(d)
    assert res.success
    f, ref = scipy_qp(d)
    A, ub = d["a"], d["uba"]
    active = np.sum(A @ res.w > ub - 1e-7)
    assert active > 0  # the test is about a constrained QP
    assert abs(f(res.w) - ref.fun) <= 1e-6 * (1 + abs(ref.fun))
    assert np.abs(res.w[:10] - ref.x[:10]).max() < 1e-4
    # the first command's forces, recomputed from the maps, keep the hard constraints
    lam_c, Lv, e_s, *_ = maps
    lam = lam_c.ravel() + Lv @ res.v + res.s * e_s.ravel()
    for j in range(2):
        F = lam[4 * j : 4 * j + 4]
        fn = -F[2]
        assert fn >= 5.0 - 1e-7 - res.slack_force
        assert np.hypot(F[0], F[1]) <= 0.35 * fn + 1e-7 + res.slack_force


def test_infeasible_qp_is_least_violating(system, grasp, maps_fn):
    """No command keeps the constraints (bounded accelerations, 60 N of squeeze with 30 N
    of force): the slacks are the least possible violation (an LP solved by scipy, HiGHS)
    to 2 %, and the result says so. daqp fails on this QP; qpOASES takes over."""
    task, tr = grasp
    x = random_states(system, task, 1, seed=5)[0]
    qp = MpcQP(5, 0.01, GAINS.kp, GAINS.kd, 0.0, mu=0.45, fn_min=60.0, tau_max=30.0, v_max=5.0)
    maps, y, y1, R = _qp_inputs(system, task, tr, maps_fn, x, qp, scale=0.0)
    d = qp.data(maps, y, y1, np.zeros(10), R)
    res, _ = qp.solve(d)
    assert res.success and res.violated and res.slack_force + res.slack_torque > 1e-3
    c = np.zeros(qp.n_var)
    c[-2:] = 1.0
    fin = np.isfinite(d["lba"])  # the two-sided acceleration rows
    lp = scipy.optimize.linprog(
        c,
        A_ub=np.vstack([d["a"], -d["a"][fin]]),
        b_ub=np.concatenate([d["uba"], -d["lba"][fin]]),
        bounds=[(lo if np.isfinite(lo) else None, None) for lo in d["lbx"]],
    )
    assert lp.status == 0 and lp.fun > 1e-3  # truly infeasible
    # exact penalty: the least violation up to the trade-off with the cost, O(1 / rho)
    assert lp.fun <= res.slack_force + res.slack_torque <= lp.fun * 1.02


def test_default_blocks():
    assert default_blocks(10) == (1, 1, 2, 4, 2)
    assert sum(default_blocks(20)) == 20 and default_blocks(1) == (1,)
    with pytest.raises(ValueError, match="blocks"):
        MpcQP(10, 0.01, 1.0, 1.0, blocks=(2, 8))


def _static_task(system, T=2.0):
    task = centering_task(system, offset1=(0.0, 0.0), offset3=(0.0, 0.0), lift=0.0)
    y0 = np.array(task.reference.start)
    return task.x0, Quintic.make(y0, y0, 0.0, 0.0)


def test_mpc_reproduces_tracker(system):
    """No model error, no disturbance, no binding constraint: the MPC's torques and the
    whole trajectory equal the sampled tracker's (1e-6)."""
    task = centering_task(system, offset1=(0.01, -0.005), offset3=(-0.005, 0.01), lift=0.02)
    tr = Tracker(system, task.output)
    p = Tracker.params()
    plant = TruePlant(system, 1e-3, compiled=False)
    a = run_episode(TrackerController(tr, task.reference, p, compiled=False), plant, task.x0, 0.3)
    qp = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, 0.0, mu=p[21], fn_min=p[20], mu_torsion=0.05)
    mc = MpcController(tr, task.reference, qp, p, compiled=False)
    b = run_episode(mc, plant, task.x0, 0.3)
    assert not b.qp_violated.any() and not b.qp_failed.any()
    assert np.abs(a.tau - b.tau).max() < 1e-6
    assert np.abs(a.x - b.x).max() < 1e-6


def _closed_form(kp, kd, ki, d, t):
    """e(t) of e'' = -Kd e' - Kp e - Ki int e + d from rest (state [int e, e, e'])."""
    A = np.array([[0, 1, 0], [0, 0, 1], [-ki, -kp, -kd]], float)
    b = np.array([0, 0, d], float)
    out = []
    for tk in t:
        # z(t) = int_0^t expm(A s) ds b = A^-1 (expm(A t) - I) b
        z = np.linalg.solve(A, (scipy.linalg.expm(A * tk) - np.eye(3)) @ b)
        out.append(z[1])
    return np.array(out)


@pytest.mark.slow
def test_integral_action_removes_offset_closed_form(system):
    """A -20 % model mass held still: the PD loop keeps a steady height offset e_ss; with
    integral action the height error follows the closed form of the linear error dynamics
    with the constant disturbance d = Kp e_ss (within 5 % of its peak) and ends near 0."""
    model = paper_system(object_mass=1.6, name="model")
    x0, ref = _static_task(model)
    tr = Tracker(model, centering_task(model).output)
    p = Tracker.params()
    plant = TruePlant(model, 1e-3, body=system.obj_body, compiled=False)
    T = 2.5
    pd = run_episode(TrackerController(tr, ref, p, compiled=False), plant, x0, T)
    z2 = model.layout.x.index("z2")
    e_pd = pd.x[:, z2] - x0[z2]
    e_ss = e_pd[-1]
    assert e_ss < -1e-4  # the object sags
    assert abs(e_pd[-1] - e_pd[-200]) < 1e-3 * abs(e_ss)  # settled
    ia = IntegralAction.from_time(GAINS.kp, 0.5, 50.0)
    pid = run_episode(TrackerController(tr, ref, p, ia, compiled=False), plant, x0, T)
    e = pid.x[:, z2] - x0[z2]
    y = tr.layout.y.index("z2")  # the height's output
    kp, kd, ki = GAINS.kp[y], GAINS.kd[y], ia.ki[y]
    cf = _closed_form(kp, kd, ki, kp * e_ss, pid.t)
    assert np.abs(e - cf).max() < 0.05 * np.abs(cf).max()
    assert abs(e[-1]) < 0.05 * abs(e_ss)


def test_integral_anti_windup():
    ia = IntegralAction(np.full(10, 2.0), np.full(10, 1.0))
    for _ in range(100):
        ia.update(0.1, np.ones(10))
    assert np.allclose(ia.term, 1.0)  # clamped at the limit
    ia.update(0.1, -np.ones(10), freeze=True)
    assert np.allclose(ia.term, 1.0)  # frozen
    with pytest.raises(ValueError, match="limit"):
        IntegralAction(np.ones(10), np.zeros(10))


def test_bad_inputs(system, grasp):
    task, tr = grasp
    x = task.x0.copy()
    u2 = system.layout.x.index("u2")
    x[u2] = np.nan
    with pytest.raises(ValueError, match=rf"non-finite entries at indices \[{u2}\]"):
        check_measurement(0.1, x)
    qp = MpcQP(20, 0.01, GAINS.kp, GAINS.kd)
    short = Sampled(np.array([0.0, 0.1]), np.zeros((10, 2)), np.zeros((10, 2)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match=r"horizon .* longer than the plan"):
        check_horizon(qp, short)
    with pytest.raises(ValueError, match=r"horizon .* longer than the plan"):
        MpcController(tr, short, qp, Tracker.params(), compiled=False)
    with pytest.raises(ValueError, match="ki > 0 but no IntegralAction"):
        MpcController(tr, task.reference, MpcQP(5, 0.01, 1.0, 1.0, 1.0), Tracker.params())
    for kw, msg in (
        ({"N": 0}, "positive integer"),
        ({"h": -1.0}, "positive"),
        ({"solver": "nope"}, "unknown QP solver"),
        ({"facets": 2}, "facets"),
        ({"mu": 0.0}, "mu > 0"),
    ):
        args = {"N": 5, "h": 0.01, "kp": 1.0, "kd": 1.0, **kw}
        with pytest.raises(ValueError, match=msg):
            MpcQP(**args)
    with pytest.raises(ValueError, match="Push"):
        Push((np.nan, 0, 0))
    with pytest.raises(ValueError, match="MeasurementNoise"):
        MeasurementNoise(contact=-1.0)


def test_nan_measurement_stops_with_message(system, grasp, caplog):
    """A controller fed a NaN measurement raises a clear error (never a silent NaN torque)."""
    task, tr = grasp
    ctrl = TrackerController(tr, task.reference, Tracker.params(), compiled=False)
    x = task.x0.copy()
    x[system.layout.x.index("z2'")] = np.inf
    with pytest.raises(ValueError, match=r"measured state at t = 0\.5 s"):
        ctrl(0.5, x, 1e-3)


def test_infeasible_logged_once_per_episode(system, caplog):
    """Every infeasible period is flagged, the warning appears once per episode."""
    task = centering_task(system, offset1=(0.0, 0.0), offset3=(0.0, 0.0), lift=0.01)
    tr = Tracker(system, task.output)
    p = Tracker.params()
    qp = MpcQP(5, 0.01, GAINS.kp, GAINS.kd, 0.0, mu=p[21], fn_min=60.0, tau_max=30.0)
    mc = MpcController(tr, task.reference, qp, p, compiled=False)
    plant = TruePlant(system, 1e-3, compiled=False)
    with caplog.at_level(logging.WARNING, logger="casroll.mpc.control"):
        ep = run_episode(mc, plant, task.x0, 0.02)
        ep2 = run_episode(mc, plant, task.x0, 0.02)
    assert ep.qp_violated.all() and ep2.qp_violated.all()
    msgs = [r for r in caplog.records if "infeasible" in r.getMessage()]
    assert len(msgs) == 2  # once per episode
    assert np.all(np.isfinite(ep.tau))
