"""Feedback-linearising tracker (paper Sec. VI): gains, Lie derivatives, the closed loop.

Independent checks: Lie derivatives against finite differences of the output along the
flow of the system (RK4 of ``f`` and of ``f + g tau``), the closed-loop error dynamics
against the designed linear ODE (its closed-form solution), the step response against the
textbook overshoot and settling time, the law's contact forces against the system's.
"""

from __future__ import annotations

import logging
import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from oracles import newton_euler_residuals

from casroll.control.law import N_PARAMS, OUTPUT_I, OUTPUT_II, Gains, Output, Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.show.plots import step_metrics
from casroll.sim.simulator import Simulator

HALF_PI = 0.5 * math.pi
#: Horizon of the closed-loop runs here: the steps settle (2 %) within 0.5 s.
T_RUN = 1.0


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def trackers(system):
    return {"I": Tracker(system, OUTPUT_I), "II": Tracker(system, OUTPUT_II)}


@pytest.fixture(scope="module")
def runs(system, trackers):
    """Both paper tasks, 1 s each, every RK4 step (1 kHz) recorded."""
    out = {}
    for task in (centering_task(system, T=T_RUN), grasp_adaptation_task(system, T=T_RUN)):
        tr = trackers[task.output.name]
        res = Simulator(tr, dt=1e-3).run(task.x0, task.reference, task.T, every=1)
        out[task.output.name] = (task, tr, res)
    return out


@pytest.fixture(scope="module")
def moving_state(system):
    """A consistent state away from chart poles with every velocity nonzero."""
    nu = np.array([0.05, -0.03, 0.08, 0.2, -0.15, 0.1, 0.03, -0.02, -0.04, 0.025])
    return system.consistent_state(
        [0.01, -0.02, 0.5],
        [0.1, -0.05, 0.2],
        [0.02, -0.01, 1.4, 1.7, 1.5],
        [-0.015, 0.03, 1.8, -1.4, -1.6],
        nu=nu,
    )


def _rk4_flow(F, x, h: float, n: int = 8) -> np.ndarray:
    """``n`` RK4 steps of total length ``h`` (may be negative) of ``x' = F(x)``."""
    x = np.array(x, float)
    dt = h / n
    for _ in range(n):
        k1 = F(x)
        k2 = F(x + dt / 2 * k1)
        k3 = F(x + dt / 2 * k2)
        k4 = F(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


# ---------------------------------------------------------------------- gains
def test_gains_from_damping_and_settling_time():
    g = Gains(0.65, 0.5)
    assert_allclose(g.wn, 4.0 / (0.65 * 0.5), rtol=1e-15)
    assert_allclose(g.wn, 12.31, atol=5e-3)
    assert_allclose(g.kp, np.full(10, g.wn**2), rtol=1e-15)
    assert_allclose(g.kd, np.full(10, 2 * 0.65 * g.wn), rtol=1e-15)
    # Overshoot exp(-pi zeta / sqrt(1 - zeta^2)) of the designed second-order response.
    assert_allclose(g.overshoot, math.exp(-math.pi * 0.65 / math.sqrt(1 - 0.65**2)), rtol=1e-15)
    assert_allclose(g.overshoot, 0.068, atol=5e-4)
    assert Gains(1.2, 0.5).overshoot == 0.0


def test_gains_reject_nonpositive_values():
    with pytest.raises(ValueError, match="positive"):
        Gains(0.0, 0.5)
    with pytest.raises(ValueError, match="positive"):
        Gains(0.65, -1.0)


def test_params_layout_and_validation():
    g = Gains(0.7, 0.4)
    p = Tracker.params(g, fn_min=2.0, mu=0.6, cone_margin=0.8)
    assert p.shape == (N_PARAMS,)
    assert_allclose(p[:10], g.kp, rtol=1e-15)
    assert_allclose(p[10:20], g.kd, rtol=1e-15)
    P = Tracker(paper_system()).layout.params
    assert_allclose(p[P["fn_min"]], [2.0], rtol=1e-15)
    assert_allclose(p[P["mu"]], [0.6], rtol=1e-15)
    assert_allclose(p[P["cone_margin"]], [0.8], rtol=1e-15)
    for bad in ({"fn_min": -1.0}, {"mu": 0.0}, {"cone_margin": 1.5}, {"cone_margin": 0.0}):
        with pytest.raises(ValueError, match="need fn_min"):
            Tracker.params(**bad)


def test_step_metrics_of_the_designed_response():
    # The closed-form step response of e'' + Kd e' + Kp e = 0 (zeta 0.65, wn 12.31).
    g = Gains()
    z, wn = g.zeta, g.wn
    wd = wn * math.sqrt(1 - z * z)
    t = np.linspace(0.0, 2.0, 200001)
    s = 1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))
    m = step_metrics(t, 0.3 - 0.2 * s, 0.3, 0.1)  # a downward step 0.3 -> 0.1
    assert_allclose(m["overshoot"], g.overshoot, rtol=1e-6)
    assert_allclose(m["peak_time"], math.pi / wd, atol=2e-5)
    # The exact 2 % settling time; 4 / (zeta wn) = 0.5 s is its envelope estimate.
    assert_allclose(m["settling_time"], 0.4881, atol=1e-3)
    with pytest.raises(ValueError, match="no step"):
        step_metrics(t, s, 1.0, 1.0)


# ---------------------------------------------------------------------- outputs, Lie
def test_output_validation(system):
    Lq, LU = system.layout.q, system.layout.U
    nine = slice(Lq["arm1"].start, Lq["X2"].stop)  # arm 1's pose and X2: one output short
    bad_shape = Output("bad", lambda q, U: q[nine], tuple("abcdefghi"))
    with pytest.raises(ValueError, match="10-vector"):
        _ = Tracker(system, bad_shape).lie
    uses_nu = Output(
        "nu",
        lambda q, U: ca.vertcat(
            q[Lq["object"]], U[LU["U1"]], U[LU.index("u3")], system.sym["nu"][0]
        ),
        (),
    )
    with pytest.raises(ValueError, match="q and U only"):
        _ = Tracker(system, uses_nu).lie


@pytest.mark.parametrize("name", ["I", "II"])
def test_Lgh_is_zero(system, trackers, moving_state, name):
    tr = trackers[name]
    x = system.sym["x"]
    y = tr.output_fn(x)[0]
    Lgh = ca.Function("Lgh", [x], [ca.jacobian(y, x) @ system.g(x)])
    assert_allclose(np.array(Lgh(moving_state)), 0.0, atol=1e-14)
    # h does not depend on nu at all: changing the velocities leaves y unchanged.
    x2 = moving_state.copy()
    x2[28:38] = np.linspace(-1.0, 1.0, 10)
    assert_allclose(
        np.array(tr.output_fn(x2)[0]), np.array(tr.output_fn(moving_state)[0]), rtol=0, atol=0
    )


@pytest.mark.parametrize("name", ["I", "II"])
def test_Lfh_is_the_output_rate_along_f(system, trackers, moving_state, name):
    tr = trackers[name]
    x0 = moving_state

    def h(x):
        return np.array(tr.output_fn(x)[0]).ravel()

    def f(x):
        return np.array(system.f(x)).ravel()

    eps = 1e-4
    fd = (h(_rk4_flow(f, x0, eps)) - h(_rk4_flow(f, x0, -eps))) / (2 * eps)
    Lfh = np.array(tr.lie(x0)[0]).ravel()
    assert np.max(np.abs(Lfh)) > 0.05  # a real motion, not a trivial zero
    assert_allclose(Lfh, fd, rtol=1e-6, atol=1e-9)
    # ydot of output_fn is the output rate too.
    assert_allclose(np.array(tr.output_fn(x0)[1]).ravel(), fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("name", ["I", "II"])
def test_second_derivative_along_f_plus_g_tau(system, trackers, moving_state, name):
    tr = trackers[name]
    x0 = moving_state
    tau = np.array([1.5, -2.0, 30.0, 0.3, -0.2, 0.1, -1.0, 2.5, 28.0, -0.2, 0.25, -0.15])

    def h(x):
        return np.array(tr.output_fn(x)[0]).ravel()

    def F(x):
        return np.array(system.xdot(x, tau)).ravel()

    # Five-point second difference (error O(eps^4)) of h along the flow with constant tau.
    eps = 1e-3
    hs = [h(_rk4_flow(F, x0, k * eps)) if k else h(x0) for k in (-2, -1, 0, 1, 2)]
    fd = (-hs[0] + 16 * hs[1] - 30 * hs[2] + 16 * hs[3] - hs[4]) / (12 * eps**2)
    _, D, Lf2h = (np.array(a) for a in tr.lie(x0))
    yddot = Lf2h.ravel() + D @ tau
    assert np.max(np.abs(yddot)) > 0.5
    assert_allclose(yddot, fd, rtol=1e-6, atol=1e-8)
    if name == "I":
        # The object-pose rows are q''[6:12], which the system gives independently.
        qdd = np.array(system.contact_forces(x0, tau)[1]).ravel()
        assert_allclose(yddot[:6], qdd[6:12], rtol=1e-10, atol=1e-10)


# ---------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("name", ["I", "II"])
def test_error_dynamics_hold_at_every_sample(runs, name):
    _, tr, res = runs[name]
    K = len(res.t)
    _, D, Lf2h = (np.array(a) for a in tr.lie.map(K)(res.x.T))
    D = D.reshape(10, K, 12).transpose(1, 0, 2)  # map: [D_0 D_1 ...] -> (K, 10, 12)
    yddot = Lf2h.T + np.einsum("kij,kj->ki", D, res.tau)  # system's y'' at (x, tau)
    g = Gains()
    e = res.y_ref - res.y
    e1 = res.ydot_ref - res.ydot
    e2 = res.yddot_ref - yddot
    resid = e2 + g.kd * e1 + g.kp * e
    assert np.max(np.abs(e)) > 0.02  # the steps are real
    assert_allclose(resid, 0.0, atol=1e-8)


@pytest.mark.parametrize("name", ["I", "II"])
def test_error_follows_the_designed_linear_response(runs, name):
    # e(0) = y_ref(0) - y(0) (the step), e'(0) = 0: e(t) solves e'' + Kd e' + Kp e = 0.
    res = runs[name][2]
    g = Gains()
    z, wn = g.zeta, g.wn
    wd = wn * math.sqrt(1 - z * z)
    t = res.t[:, None]
    e0 = res.error[0]
    e_exact = e0 * np.exp(-z * wn * t) * (np.cos(wd * t) + z * wn / wd * np.sin(wd * t))
    assert_allclose(res.error, e_exact, rtol=0, atol=1e-9)


def _step_components(res):
    return [i for i in range(10) if abs(res.y_ref[0, i] - res.y[0, i]) > 1e-6]


@pytest.mark.parametrize("name", ["I", "II"])
def test_step_response_overshoot_and_settling_time(runs, name):
    res = runs[name][2]
    steps = _step_components(res)
    # Centering steps U1, U3 (all four coordinates); grasp adaptation steps u2, u4.
    expected = {"I": [6, 7, 8, 9], "II": [6, 8]}[name]
    assert steps == expected
    for i in steps:
        m = step_metrics(res.t, res.y[:, i], res.y[0, i], res.y_ref[0, i])
        assert_allclose(m["overshoot"], 0.068, atol=3e-3)
        assert_allclose(m["settling_time"], 0.50, atol=0.03)


@pytest.mark.parametrize("name", ["I", "II"])
def test_law_forces_equal_system_contact_forces(system, runs, name):
    _, tr, res = runs[name]
    idx = np.arange(0, len(res.t), 25)
    K = idx.size
    p = tr.params()
    tau, lam, ok = (
        np.array(a).T
        for a in tr.law.map(K)(
            res.x[idx].T, res.y_ref[idx].T, res.ydot_ref[idx].T, res.yddot_ref[idx].T, p
        )
    )
    lam_sys = np.array(system.contact_forces.map(K)(res.x[idx].T, tau.T)[0]).T
    assert_allclose(lam, lam_sys, rtol=0, atol=1e-9)
    assert np.all(ok == 1)


@pytest.mark.parametrize("name", ["I", "II"])
def test_recorded_torques_and_forces_move_the_bodies_as_recorded(system, runs, name):
    """Newton-Euler of the ball and both effectors in world coordinates (tests/oracles.py):
    the recorded tau and lambda with the accelerations of the recorded motion (five-point
    differences of the poses at 1 kHz), gravity and the arms' generalised forces."""
    _, _, res = runs[name]
    h = res.t[1] - res.t[0]
    assert_allclose(np.diff(res.t), h, rtol=1e-9)
    for k in range(2, len(res.t) - 2, 20):
        r, scale = newton_euler_residuals(system, res.x[k - 2 : k + 3], res.tau[k], res.lam[k], h)
        for body, (force, moment) in r.items():
            assert np.abs(force).max() < 1e-8 * scale, (res.t[k], body, force)
            assert np.abs(moment).max() < 1e-9 * scale, (res.t[k], body, moment)


@pytest.mark.parametrize("name", ["I", "II"])
def test_decoupling_matrix_has_full_row_rank_along_the_task(runs, name):
    _, tr, res = runs[name]
    for x in res.x[:: len(res.t) // 10]:
        D = np.array(tr.lie(x)[1])
        assert D.shape == (10, 12)
        assert np.linalg.matrix_rank(D) == 10
        c = tr.check_decoupling(x)
        assert 1.0 <= c < 1e4


# ---------------------------------------------------------------------- singular charts
def _near_pole(system, u2):
    """Contact 1 at polar angle ``u2`` of the ball (its chart pole is u2 = 0)."""
    return system.consistent_state(
        [0.0, 0.0, 0.5],
        np.zeros(3),
        [0.0, 0.0, u2, HALF_PI, HALF_PI],
        [0.0, 0.0, HALF_PI, -HALF_PI, -HALF_PI],
    )


def test_decoupling_condition_grows_at_the_sphere_pole(system, trackers):
    c = [trackers["II"].condition_number(_near_pole(system, u)) for u in (1e-2, 1e-3, 1e-4)]
    # Output II controls v2, which stops being a coordinate at the pole: cond ~ 1/u2.
    assert_allclose(c[1] / c[0], 10.0, rtol=0.05)
    assert_allclose(c[2] / c[1], 10.0, rtol=0.05)
    # Output I does not contain U2: it stays well conditioned at the same states.
    assert trackers["I"].condition_number(_near_pole(system, 1e-4)) < 1e3


def test_check_decoupling_warns_then_raises_near_the_pole(system, trackers, caplog):
    x = _near_pole(system, 1e-6)
    with caplog.at_level(logging.WARNING, logger="casroll.control.law"):
        c = trackers["II"].check_decoupling(x, t=0.25)
    assert c > 1e6
    assert "badly conditioned at t = 0.25 s" in caplog.text
    strict = Tracker(system, OUTPUT_II, cond_max=1e8)
    with pytest.raises(ValueError, match=r"rank-deficient at t = 0\.25 s.*sphere pole"):
        strict.check_decoupling(x, t=0.25)
    # Closer still, the default limit (1e10) is passed.
    with pytest.raises(ValueError, match="output II cannot be controlled here"):
        trackers["II"].check_decoupling(_near_pole(system, 1e-8))
