"""The law's choice of the internal (grasp) forces, against an independent oracle.

The lean and the reference formulation of the law share the twist and squeeze steps
(``casroll.control.law``), so their agreement cannot show a bug there. The oracle here uses
none of the law's code: the internal forces are the null space of the grasp map, built in
numpy from the object's chart and the state (``tests/oracles.py``), and the law's
``lambda`` is judged by what the module docstring promises:

* the twist cancels the normal moments as far as the internal forces can (least squares);
* the squeeze is the smallest that keeps both contacts at ``fn >= fn_min`` and inside the
  design cone ``|Ft| <= mu_design fn`` (``mu_design = cone_margin * mu`` of the named law
  parameters, the real ``mu`` times the margin): any less violates one of them (found by a
  dense scan and a root bracket);
* ``cone_ok = 0`` exactly when no squeeze fits both cones; then the squeeze minimises the
  worst cone violation over the squeezes with ``fn >= fn_min`` (compared with a dense scan).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from oracles import contact_violations, grasp_map, internal_forces, squeeze_direction
from scipy.optimize import brentq

from casroll.control.law import OUTPUT_I, OUTPUT_II, Tracker
from casroll.model.system import paper_system

N_STATES = 40


@pytest.fixture(scope="module")
def system():
    return paper_system()


def _random_states(system, n, seed):
    """Consistent states with random object poses, contacts around the ball's +-y sides
    (up to 0.5 rad off the equator) and random velocities."""
    rng = np.random.default_rng(seed)
    h = 0.5 * math.pi
    xs = []
    for _ in range(n):
        u = rng.uniform(-0.5, 0.5, 6)
        Uc1 = [*rng.uniform(-0.08, 0.08, 2), h + u[0], h + u[1], h + u[2]]
        Uc2 = [*rng.uniform(-0.08, 0.08, 2), h + u[3], -h + u[4], -h + u[5]]
        X2, Phi2 = rng.normal(0.0, 0.2, 3), rng.uniform(-0.6, 0.6, 3)
        xs.append(system.consistent_state(X2, Phi2, Uc1, Uc2, rng.normal(0.0, 0.3, 10)))
    return np.array(xs)


#: Named law parameters (``casroll.model.layout``: ``[Kp, Kd, fn_min, mu, cone_margin]``).
_P = Tracker(paper_system()).layout.params
I_FN_MIN, I_MU, I_MARGIN = _P.indices(("fn_min", "mu", "cone_margin"))


def _law_outputs(tracker, X, mu_design, seed):
    """The law at states X (n, 38) with references near the output; (tau, lam, ok, P)."""
    rng = np.random.default_rng(seed)
    n = X.shape[0]
    Y, Yd = (np.array(a) for a in tracker.output_fn.map(n)(X.T))
    P = np.tile(tracker.params()[:, None], (1, n))
    names = tracker.layout.params
    P[names.index("mu")] = mu_design  # with cone_margin 1: the law's design cone is mu_design
    P[names.index("cone_margin")] = 1.0
    P[names.index("fn_min")] = rng.uniform(0.5, 5.0, n)  # fn_min [N]
    args = [X.T, Y + rng.normal(0, 0.02, Y.shape), Yd + rng.normal(0, 0.2, Yd.shape)]
    args += [rng.normal(0, 2.0, Y.shape), P]
    tau, lam, ok = (np.array(a).T for a in tracker.law.map(n)(*args))
    return tau, lam, ok.ravel(), P.T


def _worst(lam, e, s, mu, fn_min):
    """Largest constraint violation of ``lam + s e`` (fn >= fn_min and the cone)."""
    return contact_violations(lam + np.multiply.outer(s, e), mu, fn_min).max(axis=-1)


def _cone_violation(lam, e, s, mu):
    return contact_violations(lam + np.multiply.outer(s, e), mu, 0.0)[..., 2:].max(axis=-1)


TRACKERS = {
    "lean_I": (OUTPUT_I, True),
    "reference_I": (OUTPUT_I, False),
    "lean_II": (OUTPUT_II, True),
}


@pytest.fixture(scope="module", params=sorted(TRACKERS))
def tracker(request, system):
    output, lean = TRACKERS[request.param]
    return Tracker(system, output, lean=lean)


@pytest.fixture(scope="module")
def feasible(system, tracker):
    """States where the design cone mu = 0.45 can be met (the paper's friction)."""
    X = _random_states(system, N_STATES, seed=1)
    return X, *_law_outputs(tracker, X, 0.45, seed=2)


@pytest.fixture(scope="module")
def infeasible(system, tracker):
    """Little friction (mu = 0.08): with the contacts off the equator and accelerating,
    no internal force keeps both contacts in their cones at many states."""
    X = _random_states(system, N_STATES, seed=3)
    return X, *_law_outputs(tracker, X, 0.08, seed=4)


def test_the_internal_forces_do_not_change_the_motion(system, feasible):
    """The oracle's premise: lambda + (internal force) is realised by some tau with the same
    accelerations. Checked with the system's own dynamics at a few states."""
    X, tau, lam, _, _ = feasible
    for k in range(3):
        x = X[k]
        N = internal_forces(system, x)
        assert_allclose(grasp_map(system, x) @ N, 0.0, atol=1e-12)
        lam_sys, qdd = (np.array(a).ravel() for a in system.contact_forces(x, tau[k]))
        assert_allclose(lam_sys, lam[k], rtol=0, atol=1e-8 * np.abs(lam[k]).max())
        # tau of the arms that adds N c to the forces: the arms' equations in lambda.
        _, _, _, E = (np.array(a) for a in system.dynamics_terms(x))
        Lx = system.layout.x
        A = np.array(system.A(x[Lx["q"]], x[Lx["U"]]))
        for c in np.eye(2):
            dtau = np.linalg.lstsq(E, A.T @ (N @ c), rcond=None)[0]
            lam2, qdd2 = (np.array(a).ravel() for a in system.contact_forces(x, tau[k] + dtau))
            assert_allclose(qdd2, qdd, rtol=0, atol=1e-9)
            assert_allclose(lam2 - lam[k], N @ c, rtol=0, atol=1e-9)


def _check_twist(system, X, lam):
    """The normal moments lam[3], lam[7] are least-squares minimal over lam + N c."""
    worst = 0.0
    for x, lk in zip(X, lam, strict=True):
        N = internal_forces(system, x)
        Nm = N[[3, 7], :]
        m = lk[[3, 7]]
        # |m + Nm c|^2 is least at c = 0: its gradient 2 Nm^T m vanishes there. (Nm has
        # rank 1: the squeeze direction has no moments.)
        worst = max(worst, np.abs(Nm.T @ m).max() / max(np.abs(lk).max(), 1.0))
    return worst


def test_twist_cancels_the_normal_moments_as_far_as_it_can(system, feasible, infeasible):
    for X, _, lam, _, _ in (feasible, infeasible):
        assert _check_twist(system, X, lam) < 1e-9
    # Not vacuous: the moments the twist removes are not small at these states.
    X, _, lam, _, _ = feasible
    before = []
    for x, lk in zip(X, lam, strict=True):
        N = internal_forces(system, x)
        t = N @ np.linalg.svd(N[[3, 7], :])[2][0]  # the internal force with most moment
        before.append(np.abs((lk + 0.5 * np.abs(lk).max() * t)[[3, 7]]).max())
    assert np.median(before) > 0.1


def _smallest_feasible(lam, e, mu, fn_min, span):
    """Smallest s with lam + s e feasible, by a dense scan and a root bracket; None if no
    grid point is feasible."""
    s = np.linspace(-span, span, 20001)
    w = _worst(lam, e, s, mu, fn_min)
    ok = np.nonzero(w <= 0)[0]
    if ok.size == 0:
        return None
    i = ok[0]
    if i == 0:
        return -math.inf
    return brentq(lambda z: float(_worst(lam, e, np.array(z), mu, fn_min)), s[i - 1], s[i])


def test_squeeze_is_the_smallest_that_keeps_both_contacts_in_their_cones(system, feasible):
    X, _, lam, ok, P = feasible
    assert np.sum(ok == 1) >= 0.8 * N_STATES
    active = set()
    for x, lk, flag, p in zip(X, lam, ok, P, strict=True):
        if flag != 1:  # no squeeze fits (see test_cone_ok_is_zero_exactly_when_no_squeeze_fits)
            continue
        fn_min, mu = p[I_FN_MIN], p[I_MU] * p[I_MARGIN]
        e = squeeze_direction(system, x)
        scale = np.abs(lk).max() + fn_min
        v = contact_violations(lk, mu, fn_min)
        assert v.max() <= 1e-9 * scale  # feasible
        s_min = _smallest_feasible(lk, e, mu, fn_min, span=4 * scale)
        assert s_min is not None
        assert abs(s_min) <= 1e-7 * scale, (s_min, v)
        active.add("fn_min" if np.argmax(v) < 2 else "cone")
    assert active == {"fn_min", "cone"}  # both kinds of bound were the binding one


def test_cone_ok_is_zero_exactly_when_no_squeeze_fits(system, feasible, infeasible):
    n_bad = 0
    for X, _, lam, ok, P in (feasible, infeasible):
        for x, lk, flag, p in zip(X, lam, ok, P, strict=True):
            fn_min, mu = p[I_FN_MIN], p[I_MU] * p[I_MARGIN]
            e = squeeze_direction(system, x)
            scale = np.abs(lk).max() + fn_min
            s = np.linspace(-20 * scale, 20 * scale, 40001)
            best = _worst(lk, e, s, mu, fn_min).min()
            if flag == 1:
                assert best <= 0
            else:
                n_bad += 1
                assert best > 0
    assert n_bad >= 5  # the fallback is exercised


def test_fallback_squeeze_minimises_the_worst_cone_violation(system, infeasible):
    X, _, lam, ok, P = infeasible
    assert np.sum(ok == 0) >= 5
    for x, lk, flag, p in zip(X, lam, ok, P, strict=True):
        if flag == 1:
            continue
        fn_min, mu = p[I_FN_MIN], p[I_MU] * p[I_MARGIN]
        e = squeeze_direction(system, x)
        scale = np.abs(lk).max() + fn_min
        fn = -lk[[2, 6]]
        de = -e[[2, 6]]
        assert np.all(de > 0)
        assert fn.min() >= fn_min - 1e-9 * scale  # the normal-force bounds hold
        s_lo = np.max((fn_min - fn) / de)  # the least squeeze (<= 0) with fn >= fn_min
        s = np.linspace(s_lo, s_lo + 20 * scale, 200001)
        scan = _cone_violation(lk, e, s, mu)
        got = float(_cone_violation(lk, e, np.array(0.0), mu))
        assert got <= scan.min() + 1e-6 * scale, (got, scan.min(), s[np.argmin(scan)])
