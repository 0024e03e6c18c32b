"""The estimator in the MuJoCo loop (issue 24, stage 2): an EKF on casroll's rolling model
from effector poses/twists and tactile pads (0.5 mm noise, 1 ms latency).

Independent references: central finite differences of the measurement map and of the
process step (the symbolic Jacobians and the observability rank against them), MuJoCo's
true state (the estimation error), casroll's own closed loop (tracking with the estimate).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from casroll.control.law import Tracker
from casroll.estimator.ekf import RollingEKF, observability
from casroll.model.system import paper_system
from casroll.mujoco.compare import casroll_loop, compare_loops
from casroll.mujoco.loop import MujocoLoop, _rot
from casroll.mujoco.sensors import EstimatorSource, SensorSettings, TactilePads
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.simulator import Simulator


def _fd(f, x, h=1e-6):
    return np.array([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(x.size)]).T


def _trajectory(make, T=0.02):
    system = paper_system()
    task = make(system)
    tracker = Tracker(system, task.output)
    sim = Simulator(tracker, dt=2.5e-4, control_rate=1000.0, compiled=False)
    return system, sim.run(task.x0, task.reference, T, every=1)


@pytest.mark.parametrize("make", [centering_task, grasp_adaptation_task])
def test_observability_rank_against_finite_differences(make):
    """Rank and null space of the observability matrix over a 10 ms window: the symbolic
    Jacobians (measurement map, exact RK4 step) against central differences of the maps.
    Both tasks: rank 35 of 38; the three unobservable directions turn the object about its
    centre with the contacts' coordinates on it (a ball: no measurement sees it)."""
    system, run = _trajectory(make)
    ekf = RollingEKF(system, 1e-3)
    xs, taus = run.x[5:16], run.tau[5:16]

    def fd(x, tau):
        H = _fd(lambda v: np.ravel(np.array(ekf.measure(v)[0])), x)
        F = _fd(lambda v: np.ravel(np.array(ekf.process(v, tau)[0])), x)
        return H, F

    sym = observability(ekf, xs, taus, window=10)
    num = observability(ekf, xs, taus, window=10, jacobians=fd)
    assert sym["rank"] == num["rank"] == [35]
    s, n = np.array(sym["sv"]), np.array(num["sv"])
    assert np.allclose(s[:35], n[:35], rtol=1e-5)
    # the symbolic measurement Jacobian itself, entry by entry
    x = xs[3]
    H = np.array(ekf.measure(x)[1])
    Hfd = _fd(lambda v: np.ravel(np.array(ekf.measure(v)[0])), x)
    assert np.max(np.abs(H - Hfd)) < 1e-6 * max(1.0, np.max(np.abs(H)))
    # The null space (3 directions) as a whole: a single vector inside it turns with
    # round-off. It lies in the object's attitude and the contacts' coordinates on the
    # object (a ball turned about its centre under fixed contact points changes no
    # measurement), and every turn of the object is in it.
    N = np.array(sym["null_space"])
    lay = system.layout.x
    assert N.shape == (3, len(lay.names))
    block = lambda *bs: [i for b in bs for i in range(len(lay.names))[lay[b]]]  # noqa: E731
    on_object = block("Phi2", "U2", "psi1", "U4", "psi2")
    P = N.T @ N  # the orthogonal projector onto the null space
    assert np.trace(P[np.ix_(on_object, on_object)]) == pytest.approx(3.0, abs=1e-6)
    assert np.linalg.matrix_rank(N[:, block("Phi2")], tol=1e-3) == 3
    assert min(P[i, i] for i in lay.indices(("v2", "v4"))) > 0.2  # both contacts' chart


def test_estimator_in_the_loop_meets_the_targets():
    """Centering, 0.3 s: the law reads the EKF's estimate (never MuJoCo's object state).
    Error under 0.5 mm and 5 mrad at every step, tracking within 1 mm of casroll's loop."""
    system = paper_system()
    task = centering_task(system)
    tracker = Tracker(system, task.output)
    ekf = RollingEKF(system, 1e-3, latency=1e-3)
    pads = TactilePads(system, 1e-4, SensorSettings(noise=5e-4, latency=1e-3, seed=1))
    source = EstimatorSource(ekf, pads, task.x0)
    T = 0.3
    run = MujocoLoop(tracker).run(task.x0, task.reference, T, state_source=source)
    assert run.lost is None
    L = system.layout
    x, xh = run.result.x, run.x_law
    pos = np.linalg.norm(x[:, L.x["X2"]] - xh[:, L.x["X2"]], axis=1)
    ang = [
        np.arccos(np.clip((np.trace(_rot(a).T @ _rot(b)) - 1) / 2, -1, 1))
        for a, b in zip(x[:, L.x["Phi2"]], xh[:, L.x["Phi2"]], strict=True)
    ]
    assert pos.max() < 5e-4 and max(ang) < 5e-3
    assert pos.max() < 5e-5  # measured 10 um, 0.18 mrad
    # the estimate is not the truth copied: it differs, by more than round-off
    assert pos.max() > 1e-8
    ref = casroll_loop(tracker, task.x0, task.reference, T, 1000.0, compiled=False)
    cmp = compare_loops(system, run, ref)
    assert cmp["object_position_mm"] < 1.0
    assert max(cmp["loci_mm"]) < 1.0


def test_tactile_pads_correct_a_wrong_start():
    """The filter starts with the object 1.4 mm off (inconsistent with the contacts): the
    tactile pads and the contact conditions pull it back within 0.05 mm in 5 ms; with 10x
    the tactile noise the early estimate is worse (the pads' readings are used)."""
    system = paper_system()
    task = centering_task(system)
    tracker = Tracker(system, task.output)
    L = system.layout
    X2 = L.x["X2"]
    early = []
    for noise in (5e-4, 5e-3):
        xh = task.x0.copy()
        xh[X2] += [1e-3, 0.0, 1e-3]
        P0 = np.full(L.nx, 1e-12)
        P0[X2], P0[L.x["U"]] = 1e-6, 1e-4
        pads = TactilePads(system, 1e-4, SensorSettings(noise=noise, seed=2))
        src = EstimatorSource(RollingEKF(system, 1e-3), pads, xh, P0)
        run = MujocoLoop(tracker).run(task.x0, task.reference, 0.03, state_source=src)
        err = np.linalg.norm(run.result.x[:, X2] - run.x_law[:, X2], axis=1)
        if noise == 5e-4:
            assert err[5:].max() < 5e-5  # measured 5 um
        early.append(err[:10].max())
    assert early[1] > 3 * early[0]  # measured 7.0 mm against 0.56 mm (the first update)


def test_bad_sensor_settings_refused():
    with pytest.raises(ValueError, match="noise must be >= 0"):
        SensorSettings(noise=-1.0)
    with pytest.raises(ValueError, match="latency must be >= 0"):
        SensorSettings(latency=float("nan"))


def _mujoco_nees(system, task, tracker, noise, seed, tactile=5e-4, T=0.05):
    """One MuJoCo run with the EKF: (NEES per period, estimation error per period)."""
    L = system.layout
    rng = np.random.default_rng(100 + seed)
    P0 = np.full(L.nx, 1e-12)
    xh = task.x0 + np.sqrt(P0) * rng.normal(size=L.nx)
    pads = TactilePads(system, 1e-4, SensorSettings(noise=tactile, latency=1e-3, seed=seed))
    src = EstimatorSource(RollingEKF(system, 1e-3, noise=noise), pads, xh, P0, keep_covariance=True)
    run = MujocoLoop(tracker).run(task.x0, task.reference, T, state_source=src)
    assert run.lost is None
    e = run.result.x - run.x_law
    nees = np.array([ek @ np.linalg.solve(P, ek) for ek, P in zip(e, src.covariances, strict=True)])
    return nees, e, run


def test_nees_on_mujoco_measured_model_bias():
    """What holds on MuJoCo (centering, 50 ms, 3 seeds; docs/mujoco_loop.md):

    * MuJoCo's true state violates the gap condition by up to ~1.5 um (soft contact), not
      the 0.1 um the pseudo-measurement assumes; its one-period process residuals are
      ~1e-6 (q, U) and ~1e-5 (nu), against the default 1e-7: ``MUJOCO_NOISE`` is matched;
    * the matched noises bring the mean NEES down by > 100x (measured 8.9e4 -> 120);
    * it stays above the chi-square band: the error left is a deterministic bias (MuJoCo's
      soft contact against the rigid model: the same error with the tactile noise off),
      which no white process noise describes."""
    from scipy import stats

    from casroll.estimator.ekf import MUJOCO_NOISE, EKFNoise

    system = paper_system()
    L = system.layout
    task = centering_task(system)
    tracker = Tracker(system, task.output)
    ekf = RollingEKF(system, 1e-3)
    # the measurement behind MUJOCO_NOISE: the true state's residuals and process residuals
    run = MujocoLoop(tracker).run(task.x0, task.reference, 0.05)
    x, tau = run.result.x, run.result.tau
    gap = np.array([np.ravel(np.array(system.residuals(xk)[0])) for xk in x])
    assert 1e-6 < np.abs(gap[5:]).max() < 3e-6  # measured 1.5 um
    assert np.abs(gap[5:]).max() < MUJOCO_NOISE.constraint * 2
    step = [np.ravel(np.array(ekf.process(x[k], tau[k])[0])) for k in range(5, 50)]
    d = x[6:51] - np.array(step)  # index-ok: time rows k + 1 for k = 5..49
    rms = np.sqrt(np.mean(d**2, axis=0))
    for blk, sd in (("q", MUJOCO_NOISE.process_q), ("U", MUJOCO_NOISE.process_U)):
        assert 0.3 * sd < rms[L.x[blk]].max() < 2 * sd
    nu_sd = MUJOCO_NOISE.process_nu * 1e-3
    assert 0.3 * nu_sd < rms[L.x["nu"]].max() < 2 * nu_sd
    # NEES: default against matched, 3 seeds
    hi = stats.chi2.ppf(0.975, 3 * L.nx) / 3
    mean = {}
    for name, noise in (("default", EKFNoise()), ("matched", MUJOCO_NOISE)):
        runs = [_mujoco_nees(system, task, tracker, noise, s)[0] for s in range(3)]
        mean[name] = np.mean(runs, axis=0)[5:].mean()
    assert mean["matched"] < mean["default"] / 100
    assert mean["matched"] > hi  # the gap left (docs/mujoco_loop.md)
    # the error is a bias: the same with the tactile noise off
    _, e_on, _ = _mujoco_nees(system, task, tracker, MUJOCO_NOISE, 0)
    _, e_off, _ = _mujoco_nees(system, task, tracker, MUJOCO_NOISE, 0, tactile=0.0)
    X2 = L.x["X2"]
    big = np.abs(e_on[:, X2]).max()
    assert big > 5e-6
    assert np.abs(e_on[:, X2] - e_off[:, X2]).max() < 0.1 * big


def test_observability_of_a_linear_system_is_its_definition():
    """A time-varying linear system (3 states, 2 measurements with unequal noise, random
    F_k; the third state never reaches a measurement): the singular values equal those of
    O = [H; H F_0; H F_1 F_0; H F_2 F_1 F_0] scaled by R^-1/2 built here, rank 2, and the
    null space is the third state's axis."""
    from types import SimpleNamespace

    rng = np.random.default_rng(11)
    window, n = 4, 3
    H = np.array([[1.0, 0.3, 0.0], [-0.2, 0.7, 0.0]])
    Fs = []
    for _ in range(window):
        F = np.eye(n) + 0.4 * rng.standard_normal((n, n))
        F[:2, 2] = 0.0  # the third state does not feed the first two
        Fs.append(F)
    R = np.diag([4e-6, 2.5e-5])
    stub = SimpleNamespace(R=R, process_exact=None, process=None, measure=None)
    xs = np.zeros((window + 1, n))
    xs[:, 0] = np.arange(window + 1)  # index-ok: a 3-state toy, the sample index

    def jac(x, tau):
        return H, Fs[int(x[0])]  # index-ok: the toy's sample index

    out = observability(stub, xs, np.zeros((window + 1, 1)), window=window, jacobians=jac)
    rows, Phi = [], np.eye(n)
    for F in Fs:
        rows.append(np.diag(1 / np.sqrt(np.diag(R))) @ H @ Phi)
        Phi = F @ Phi
    sv = np.linalg.svd(np.vstack(rows), compute_uv=False)
    assert out["rank"] == [2]
    assert np.allclose(out["sv"][:2], sv[:2], rtol=1e-12)
    N = np.array(out["null_space"])
    assert N.shape == (1, n) and abs(abs(N[0, 2]) - 1) < 1e-12
