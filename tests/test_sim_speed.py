"""The faster simulator (issue 12 remainder) computes the same numbers as before.

Each speed-up is checked against an independent formulation:

* the plant's forward dynamics in twist coordinates (``casroll.codegen.plant``) against
  ``TwoArmSystem.xdot`` (Lagrangian terms, an LU solve of ``Meff``) and against the RPY
  form it replaces (``S1^T M S1``, ``S1' nu`` by differentiating ``S1 nu``), also with a
  non-spherical object and effectors of general inertia and offset centres of mass;
* ``max_condition`` against the SVD of every matrix, and the run checks' condition
  bounds (an SVD only where they do not clear a matrix) against it too;
* the compiled per-state checks and decoupling matrix against their SX Functions;
* ``Quintic.sample`` against a scalar evaluation of the quintic per time and component;
* the vectorised sampled-data stability scan against the scalar loop it replaces.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from test_simulate_compiled import random_states

from casroll import Ellipsoid
from casroll.codegen.functions import forward_dynamics
from casroll.codegen.plant import twist_terms
from casroll.control.law import OUTPUT_I, Gains, Tracker
from casroll.control.preflight import zoh_gain_check, zoh_poles
from casroll.control.references import Quintic
from casroll.model.rigid import RigidBody
from casroll.model.symbolic import gram
from casroll.model.system import paper_system
from casroll.sim.checks import _condition_bounds, max_condition
from casroll.sim.simulator import Simulator


def _states(system, n: int, seed: int) -> np.ndarray:
    """(nx, n) consistent states near the paper's grasp with random velocities."""
    return random_states(system, n, seed, contact_spread=0.05).T


def _rpy_forward_dynamics(system) -> ca.Function:
    """The general (RPY-rate) form that forward_dynamics used for every arm."""
    s, kin, dyn = system.sym, system.kinematics, system.dynamics
    qdot, Udot, S1 = kin.qdot, kin.Udot, kin.S1
    qdd_free = ca.jtimes(qdot, s.x, ca.vertcat(qdot, Udot, ca.SX.zeros(system.layout.nnu)))
    a0, _ = Tracker(system)._inverse_dynamics(qdot, qdd_free)
    nud = ca.solve(gram(S1, dyn.M @ S1), S1.T @ (dyn.E @ s.tau - a0))
    return ca.Function("rpy_fd", [s.x, s.tau], [ca.vertcat(qdot, Udot, nud)])


def _close(a, b, rtol: float) -> None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * max(1.0, float(np.abs(b).max())))


def _general_system():
    """An ellipsoid between effectors with full inertia tensors and offset centres."""
    rng = np.random.default_rng(5)
    bodies = []
    for _ in range(2):
        A = rng.normal(size=(3, 3))
        S = A @ A.T  # unit point masses at A's columns plus a ball: a possible tensor
        inertia = 1e-3 * (np.trace(S) * np.eye(3) - S + 3 * np.eye(3))
        bodies.append(RigidBody(1.3, tuple(map(tuple, inertia)), tuple(rng.normal(0, 0.01, 3))))
    return paper_system(
        obj=Ellipsoid(0.12, 0.1, 0.09),
        obj_body=RigidBody(1.7, ((0.01, 0.0, 0.0), (0.0, 0.012, 0.0), (0.0, 0.0, 0.009))),
        effector1_body=bodies[0],
        effector2_body=bodies[1],
        name="general",
    )


@pytest.mark.parametrize("which", ["paper", "general"])
def test_twist_forward_dynamics_equal_two_other_formulations(which):
    system = paper_system() if which == "paper" else _general_system()
    assert twist_terms(system) is not None  # free effectors: the twist form is used
    fd, rpy = forward_dynamics(system), _rpy_forward_dynamics(system)
    n = 60
    X = _states(system, n, seed=11)
    T = np.random.default_rng(12).normal(0, 10, (system.layout.ntau, n))
    got = np.array(fd.map(n)(X, T))
    _close(got, np.array(system.xdot.map(n)(X, T)), 1e-11)
    _close(got, np.array(rpy.map(n)(X, T)), 1e-12)
    assert fd.n_instructions() < 0.85 * _rpy_forward_dynamics_cse(system)


def _rpy_forward_dynamics_cse(system) -> int:
    F = _rpy_forward_dynamics(system)
    ins = F.sx_in()
    return ca.Function("a", ins, ca.cse(F.call(ins))).n_instructions()


def test_max_condition_is_the_svd_maximum():
    rng = np.random.default_rng(1)

    def svd_max(D):
        if not np.all(np.isfinite(D)):
            return math.inf
        sv = np.linalg.svd(D, compute_uv=False)
        with np.errstate(divide="ignore"):
            return float(np.max(sv[:, 0] / sv[:, -1]))

    for trial in range(120):
        K, n = int(rng.integers(1, 300)), int(rng.choice([10, 12]))
        D = rng.normal(size=(K, 10, n))
        if trial % 3 == 0:  # a near tie with another matrix
            D[int(rng.integers(K))] = D[int(rng.integers(K))] * (1 + 1e-15)
        if trial % 4 == 0:  # ill-conditioned, up to 1e14
            U, s, Vt = np.linalg.svd(D[0], full_matrices=False)
            s[-1] = s[0] * 10.0 ** -rng.uniform(3, 14)
            D[0] = U @ np.diag(s) @ Vt
        if trial % 7 == 0:  # rank-deficient
            D[-1, -1, :] = 0.0
        if trial % 11 == 0:
            D[int(rng.integers(K)), 0, 0] = np.nan
        got, want = max_condition(D), svd_max(D)
        assert got == want or (math.isinf(got) and math.isinf(want)), (trial, got, want)


def test_condition_bounds_hold_and_leave_the_rest_to_the_svd():
    """Where ``_condition_bounds`` clears a matrix its bound is at least the SVD's
    condition number (and below the limit); everything near or past the limit --
    ill-conditioned, rank-deficient, non-finite -- is left (NaN) for the exact SVD."""
    rng = np.random.default_rng(5)
    clear = 1e4
    cleared = 0
    for trial in range(60):
        D = rng.normal(size=(int(rng.integers(1, 40)), 10, 12))
        for k in range(0, D.shape[0], 3):  # condition numbers from 1 to 1e12
            U, s, Vt = np.linalg.svd(D[k], full_matrices=False)
            s = s[0] * np.logspace(0, -rng.uniform(0, 12), 10)
            D[k] = U @ np.diag(s) @ Vt
        if trial % 5 == 0:
            D[-1, 3] = 0.0  # rank-deficient
        sv = np.linalg.svd(D, compute_uv=False)
        with np.errstate(divide="ignore"):
            exact = sv[:, 0] / sv[:, -1]
        got = _condition_bounds(D, clear)
        ok = ~np.isnan(got)
        cleared += int(ok.sum())
        assert np.all(got[ok] >= exact[ok]) and np.all(got[ok] < clear)
        assert np.all(np.isnan(got[exact > clear]))
        if trial % 7 == 0:
            D[0, 0, 0] = np.nan
            assert np.all(np.isnan(_condition_bounds(D, clear)))
    assert cleared > 300  # the common case is cleared without an SVD


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_compiled_state_checks_and_decoupling_equal_the_sx(mode):
    tracker = Tracker(paper_system(), OUTPUT_I, lean=True)
    kw = {"control_rate": 1000.0} if mode == "sampled" else {}
    sim = Simulator(tracker, chunk=20, compiled=True, **kw)
    vm = Simulator(tracker, chunk=20, compiled=False, **kw)
    if not sim.uses_compiled_code:
        pytest.skip("no C compiler")
    X = _states(tracker.system, 20, seed=3)
    for role in ("state_checks", "decoupling"):
        for got, want in zip(sim.mapped(role, 20)(X), vm.mapped(role, 20)(X), strict=True):
            _close(got, want, 1e-12)
    # The chunk's map is the library's loop in C; one state through the casadi map.
    _close(
        sim.mapped("state_checks", 1)(X[:, 7])[0],  # index-ok: X (nx, K), column 7
        vm.mapped("state_checks", 20)(X)[0][:, 7:8],
        1e-12,
    )


def _quintic_scalar(q: Quintic, t: float) -> np.ndarray:
    out = np.zeros(3 * q.n)
    for i in range(q.n):
        y0, y1, a, b = q.start[i], q.goal[i], q.t0[i], q.t1[i]
        if b <= a:
            out[i] = y1 if t >= a else y0
            continue
        s = min(max((t - a) / (b - a), 0.0), 1.0)
        out[i] = y0 + (y1 - y0) * (10 * s**3 - 15 * s**4 + 6 * s**5)
        if a < t < b:
            out[q.n + i] = (y1 - y0) * (30 * s**2 - 60 * s**3 + 30 * s**4) / (b - a)
            out[2 * q.n + i] = (y1 - y0) * (60 * s - 180 * s**2 + 120 * s**3) / (b - a) ** 2
    return out


def test_quintic_sample_equals_a_scalar_evaluation():
    rng = np.random.default_rng(2)
    for _ in range(20):
        n = int(rng.integers(1, 11))
        start = rng.normal(size=n)
        goal = np.where(rng.random(n) < 0.4, start, rng.normal(size=n))  # some stay put
        t0 = rng.choice([0.0, 0.5, 1.0], n)
        t1 = t0 + rng.choice([0.0, 0.7, 2.0], n)  # steps and moves
        q = Quintic.make(start, goal, t0, t1)
        ts = np.concatenate([rng.uniform(-0.5, 3.5, 40), t0, t1])
        want = np.array([_quintic_scalar(q, t) for t in ts]).T
        np.testing.assert_allclose(q.sample(ts), want, rtol=1e-12, atol=1e-12)


def test_vectorised_zoh_stability_scan_equals_the_scalar_loop():
    """The stable control period named when a period is refused, against the scalar scan."""
    p = Tracker.params(Gains(settling_time=0.01))
    kp, kd = p[:10], p[10:20]
    for period in (0.002, 0.004, 0.01):
        scale = np.linspace(1e-3, 1.0, 2000)
        stable = [np.abs(zoh_poles(kp[0], kd[0], period * sc)).max() < 1 for sc in scale]
        if all(stable):
            assert zoh_gain_check(p, period, quiet=True)["dt_stable"] == period
            continue
        want = period * float(scale[stable.index(False)])
        with pytest.raises(ValueError, match=f"above {1 / want:.3g} Hz"):
            zoh_gain_check(p, period)
