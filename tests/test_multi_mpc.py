"""The K-contact MPC (casroll.mpc.multi) against independent references.

* the affine maps against the system's own contact forces at the maps' inputs and against
  finite differences of the closed loop (``y'' = v``; internal forces move nothing);
* both QPs against scipy's SLSQP on the same data (1e-8), at a state where the input
  bounds bind;
* with nothing binding the MPC's period equals the K-contact law's at the same command
  (its own distribution QP: a second formulation);
* a seeded short run of the robustness scenario where the plain law leaves a true cone
  and the MPC does not;
* bad input: clear errors, the example's exit status 2.

Everything on CasADi's virtual machine (no compiling: seconds).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize

from casroll.control.law import Gains
from casroll.mpc.multi import (
    MultiIntegralAction,
    MultiLawController,
    MultiMpcController,
    MultiMpcQP,
    multi_affine_maps,
)
from casroll.mpc.multi_plant import MultiTruePlant, run_multi_episode
from casroll.scenario.multi_robust import MultiScenario, run_multi_scenario
from casroll.scenario.multi_tasks import three_finger_task

ROOT = Path(__file__).resolve().parents[1]


def _np(v):
    return np.array(v, float).ravel()


@pytest.fixture(scope="module")
def task():
    return three_finger_task(mass=0.24)


@pytest.fixture(scope="module")
def state(task):
    """A consistent state of the fingertips with random rates (seeded)."""
    sys_ = task.system
    L = sys_.layout
    rng = np.random.default_rng(3)
    x = task.x0.copy()
    Uc = [x[L.x[f"contact{k + 1}"]] for k in range(3)]
    return sys_.consistent_state(
        x[L.x["X2"]], x[L.x["Phi2"]] + 0.05, Uc, nu=rng.normal(0, 0.05, L.nnu)
    )


@pytest.fixture(scope="module")
def maps(task):
    return multi_affine_maps(task.tracker)


def test_maps_are_the_physics(task, state, maps):
    """At ``tau = tau_c + Tv v + T w`` the system's own contact forces are ``lam_c + Lv v +
    E w`` (1e-9); by central differences of the flow ``y'' = v`` (1e-6) whatever ``w``, and
    ``d lambda / d v`` of the plant's forces is ``Lv``."""
    sys_, tr = task.system, task.tracker
    lam_c, Lv, E, tau_c, Tv, Tw = (np.array(m, float) for m in maps(state))
    rng = np.random.default_rng(4)
    out = tr.output_fn
    for _ in range(3):
        v, w = rng.normal(0, 0.5, tr.ny), rng.normal(0, 0.5, E.shape[1])
        tau = tau_c.ravel() + Tv @ v + Tw @ w
        lam = _np(sys_.contact_forces(state, tau)[0])
        scale = 1 + np.abs(lam).max()
        np.testing.assert_allclose(lam, lam_c.ravel() + Lv @ v + E @ w, atol=1e-9 * scale)
        xd = _np(sys_.xdot(state, tau))
        eps = 1e-6
        ydd = (_np(out(state + eps * xd)[1]) - _np(out(state - eps * xd)[1])) / (2 * eps)
        np.testing.assert_allclose(ydd, v, atol=1e-6 * (1 + np.abs(v).max()))
    # d lambda_plant / d v by central differences
    v0, w0 = rng.normal(0, 0.5, tr.ny), rng.normal(0, 0.5, E.shape[1])
    J = np.empty_like(Lv)
    for i in range(tr.ny):
        dv = np.zeros(tr.ny)
        dv[i] = 1e-5
        lp = _np(sys_.contact_forces(state, tau_c.ravel() + Tv @ (v0 + dv) + Tw @ w0)[0])
        lm = _np(sys_.contact_forces(state, tau_c.ravel() + Tv @ (v0 - dv) + Tw @ w0)[0])
        J[:, i] = (lp - lm) / 2e-5
    np.testing.assert_allclose(J, Lv, atol=1e-7 * (1 + np.abs(Lv).max()))


def _qp(task, **kw):
    tr = task.tracker
    kp, kd = Gains().vectors(tr.ny)
    base = dict(N=6, h=0.01, kp=kp, kd=kd, ki=kp / 0.2, mu=0.5, fn_min=0.5, margin=0.1)
    base.update(kw)
    return MultiMpcQP(tr, **base)


def _window(task, t, qp):
    F = task.reference.map(qp.N)
    return np.vstack([np.array(o) for o in F(t + qp.h * np.arange(qp.N))])


def _slsqp(H, g, A, uba, n_free):
    """``min 1/2 z'Hz + g'z  s.t.  A z <= uba`` over the first ``n_free`` variables (the
    slacks, the last ones, held at zero: the hard QP, feasible here): scipy's SLSQP finds
    an active set (its own solution is good to ~1e-7), the equality-constrained KKT system
    of that set is solved by numpy, and the set refined until the point is the optimum
    (every row kept, every multiplier >= 0: the KKT conditions of a convex QP)."""
    H, g, A = H[:n_free, :n_free], g[:n_free], A[:, :n_free]
    n = n_free
    cons = [{"type": "ineq", "fun": lambda z: uba - A @ z, "jac": lambda z: -A}]
    r = minimize(
        lambda z: 0.5 * z @ H @ z + g @ z,
        np.zeros(n),
        jac=lambda z: H @ z + g,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 2000},
    )
    # (SLSQP may stop with "positive directional derivative" at the optimum: what certifies
    # the point is the KKT check below, not its status)
    act = set(np.flatnonzero(uba - A @ r.x < 1e-6 * (1 + np.abs(uba).max())).tolist())
    tol = 1e-9 * (1 + np.abs(uba).max())
    for _ in range(100):  # refine the active set (drop the most negative multiplier, add
        idx = np.array(sorted(act), int)  # the most violated row) until KKT holds
        Aa, m = A[idx], idx.size
        K = np.block([[H, Aa.T], [Aa, np.zeros((m, m))]])
        sol = np.linalg.lstsq(K, np.r_[-g, uba[idx]], rcond=None)[0]
        z, lam = sol[:n], sol[n:]
        viol = A @ z - uba
        if m and lam.min() < -1e-10 * (1 + np.abs(lam).max()):
            act.discard(int(idx[np.argmin(lam)]))
        elif viol.max() > tol:
            act.add(int(np.argmax(viol)))
        else:
            break
    else:
        raise AssertionError("the active-set refinement did not reach the KKT conditions")
    return np.r_[z, 0.0, 0.0]


def test_qps_against_scipy(task, state):
    """Both QPs' solutions (daqp through ``conic``) against scipy's SLSQP to 1e-8, at a
    state whose reference asks for more than the input bounds allow (they bind: the
    corrections are not zero)."""
    qp = _qp(task, tau_max=[0.5, 0.5, 0.5, 0.05, 0.05, 0.05] * 3, eps_w=1e-2)
    R = _window(task, 0.4, qp)
    xi = np.zeros(qp.ny)
    w_ref = np.full(qp.nw, 0.2)
    out = qp.solve_python(state, R, xi, w_ref)
    assert out["success"] and max(out["kkt"]) < 1e-9
    assert max(out["slack"]) < 1e-9  # the hard QPs are feasible: scipy solves those
    z = out["horizon"]
    assert np.abs(z[: qp.ny * qp.n_blocks]).max() > 1e-2  # the bounds bind
    d = qp.data_function(x=state, R=R, xi=xi, w_ref=w_ref)
    H = np.diag(qp.hessian_diag)
    A, uba, g = np.array(d["a"]), _np(d["uba"]), _np(d["g"])
    zs = _slsqp(H, g, A, uba, qp.n_var - 2)
    assert np.max(A @ z - uba) < 1e-9
    np.testing.assert_allclose(z, zs, atol=1e-8 * (1 + np.abs(zs).max()))
    # the internal-force QP at the command
    maps = [d[k] for k in ("lam_c", "Lv", "E", "tau_c", "Tv", "T")]
    H2, g2, A2, uba2 = (np.array(a, float) for a in qp.force_function(*maps, out["v"]))
    z2 = _slsqp(H2, g2.ravel(), A2, uba2.ravel(), qp.nw)
    np.testing.assert_allclose(out["w"], z2[: qp.nw], atol=1e-8 * (1 + np.abs(z2).max()))


def test_mpc_equals_law_when_nothing_binds(task, state):
    """Design cone = the law's (``cone_margin mu``), no margin, generous input bounds: the
    MPC's corrections vanish and its inputs equal the K-contact law's at the same command
    ``v`` (``law(x, y, y', v)``: the law's own distribution QP) to 1e-8."""
    tr = task.tracker
    cm = 0.9
    qp = _qp(task, mu=cm * np.asarray(task.system.mu), margin=0.0, tau_max=1e3, eps_w=1e-6)
    ctrl = MultiMpcController(
        qp, task.reference, integral=MultiIntegralAction(qp.ki, 5.0), compiled=False
    )
    out = ctrl.period(0.4, state)
    assert out["path"] == "python" and max(out["slack"]) < 1e-9
    assert float(np.ravel(out["binding"])[0]) < 1e-6
    y, y1 = (_np(a) for a in tr.output_fn(state))
    p = tr.params(Gains(), fn_min=qp.fn_min, cone_margin=cm)
    tau, lam, ok = tr.law(state, y, y1, out["v"], p)
    assert float(ok) == 1.0
    scale = 1 + np.abs(_np(tau)).max()
    np.testing.assert_allclose(out["tau"], _np(tau), atol=1e-8 * scale)
    np.testing.assert_allclose(out["lambda"], _np(lam), atol=1e-8 * (1 + np.abs(_np(lam)).max()))


def test_mpc_keeps_the_cone_where_the_law_slips():
    """The robustness scenario, 0.16 s with the 2 N sideways push at 0.1 s (seed 1): the
    plain law leaves a true cone during the push, the MPC keeps every contact inside it with
    a margin; the true plant's contact residuals stay at round-off."""
    scn = MultiScenario(T=0.16, push_start=0.1, compiled=False, controllers=("law", "mpc"))
    law, mpc = run_multi_scenario(scn)
    assert law["slip"] and law["min_cone_margin_N"] < -0.1
    assert not mpc["slip"] and mpc["min_cone_margin_N"] > 0.1
    assert mpc["qp_infeasible_periods"] == 0 and mpc["qp_failed_periods"] == 0
    for row in (law, mpc):
        assert max(row["largest_residuals"].values()) < 1e-9


def test_plant_is_the_system_at_the_model_mass(task, state):
    """The true plant at the model's own mass and no push: its period equals RK4 of the
    system's ``xdot`` with the inputs held (1e-12), and its forces the system's."""
    sys_ = task.system
    plant = MultiTruePlant(sys_, 1e-3, substeps=1, compiled=False)
    tau = _np(task.tracker.law(state, *task.reference(0.3), task.params)[0])
    xn, lam_nodes, _ = plant.step(state, tau, np.zeros(6))
    lam_start, *_ = lam_nodes  # the forces at the period's start

    def f(x):
        return _np(sys_.xdot(x, tau))

    h = 1e-3
    k1 = f(state)
    k2 = f(state + h / 2 * k1)
    k3 = f(state + h / 2 * k2)
    k4 = f(state + h * k3)
    ref = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(xn, ref, atol=1e-12 * (1 + np.abs(ref).max()))
    lam_sys, _ = sys_.contact_forces(state, tau)
    np.testing.assert_allclose(lam_start, _np(lam_sys), atol=1e-10)


def test_bad_input(task):
    from casroll.control.multi_law import MultiTracker
    from casroll.model.multi import MultiContactSystem
    from casroll.model.system import paper_system

    two = MultiTracker(MultiContactSystem.from_two_arm(paper_system(), name="pair_k"))
    with pytest.raises(ValueError, match="needs K >= 3"):
        MultiMpcQP(two)
    with pytest.raises(ValueError, match="margin must be"):
        _qp(task, margin=-1.0)
    with pytest.raises(ValueError, match="tau_max must be"):
        _qp(task, tau_max=[1.0, 2.0])
    with pytest.raises(ValueError, match="blocks must be"):
        _qp(task, blocks=(2, 4))
    qp = _qp(task)
    with pytest.raises(ValueError, match="ki must equal"):
        MultiMpcController(qp, task.reference, integral=MultiIntegralAction(np.ones(qp.ny), 1.0))
    with pytest.raises(ValueError, match="no integral action"):
        MultiMpcController(qp, task.reference)
    ctrl = MultiLawController(task.tracker, task.reference, task.params, compiled=False)
    with pytest.raises(ValueError, match="must be 51 finite numbers"):
        ctrl(0.0, np.zeros(50), 1e-3)
    with pytest.raises(ValueError, match="mass_error must be"):
        MultiScenario(mass_error=1.5)
    with pytest.raises(ValueError, match="controllers must be"):
        MultiScenario(controllers=("pid",))
    plant = MultiTruePlant(task.system, 1e-3, compiled=False)
    with pytest.raises(ValueError, match="whole number of periods"):
        run_multi_episode(ctrl, plant, task.x0, 0.0015)
    spec = importlib.util.spec_from_file_location("ex13", ROOT / "examples" / "13_multi_mpc.py")
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    assert ex.main(["--family", "-2"]) == 2
    assert ex.main(["--T", "0.0005"]) == 2  # not a whole number of periods
    with pytest.raises(SystemExit) as e:  # argparse: not a number
        ex.main(["--T", "soon"])
    assert e.value.code == 2


def test_integral_action_clamps():
    ia = MultiIntegralAction(np.array([2.0, 0.0, 1.0]), np.array([1.0, 1.0, 0.5]))
    ia.update(1.0, np.array([10.0, 10.0, -10.0]))
    np.testing.assert_allclose(ia.term, [1.0, 0.0, -0.5])
    ia.update(1.0, np.array([-0.25, 0.0, 0.0]), freeze=True)
    np.testing.assert_allclose(ia.term, [1.0, 0.0, -0.5])
    with pytest.raises(ValueError, match="ki must be"):
        MultiIntegralAction(np.array([-1.0]), 1.0)
    assert ca.DM(ia.xi).numel() == 3


def test_replanner(task):
    """ocp.multi_replan: a re-plan from an exact state hands over the plan's contact rows
    (at ``t - t0``) with the task's object rows; the projection of an exact state is itself;
    a re-plan that fails keeps the last reference (event -1); off-grid periods refused."""
    from ocp.multi_plan import plan_multi
    from ocp.multi_replan import MultiReplanner

    tr, sys_ = task.tracker, task.system
    src = MultiReplanner(tr, task.reference, task.X2_goal, task.Phi2_goal, 1.0, 1e-3, N=4)
    L = sys_.layout.x
    np.testing.assert_allclose(src._consistent(task.x0), task.x0, atol=1e-9)
    ref, event = src.update(0.0, task.x0)
    assert event == 1 and src.stats["replans"] == 1
    plan = plan_multi(
        sys_, task.x0, task.X2_goal, task.Phi2_goal, 1.0, N=4, cone_margin=0.5, smooth=1e-2
    )
    pr = plan.reference(tr)
    for t in (0.0, 0.37, 0.8):
        for a, b, c in zip(ref(t), pr(t), task.reference(t), strict=True):
            np.testing.assert_allclose(_np(a)[6:], _np(b)[6:], atol=1e-9)
            np.testing.assert_allclose(_np(a)[:6], _np(c)[:6], atol=1e-12)
    # the next periods keep it; the next re-plan (t = 0.1 s) from an impossible measurement
    for i in range(1, 100):
        assert src.update(i * 1e-3, task.x0) == (ref, 0)
    bad = task.x0.copy()
    bad[L["Phi2"]] = [0.0, np.pi / 2, 0.0]  # the roll-pitch-yaw singularity
    assert src.update(0.1, bad) == (ref, -1) and src.stats["failed"] == 1
    with pytest.raises(ValueError, match="whole number of control"):
        MultiReplanner(tr, task.reference, task.X2_goal, task.Phi2_goal, 1.0, 1e-3, period=0.0105)
