"""The whole MPC period as one Function / one C function (casroll.mpc.step): against the
Python path (numpy QP data, conic, law), against an independent QP solve (scipy), the
compiled C against the virtual machine, and the MPC = tracker check through the C step."""

from __future__ import annotations

import numpy as np
import pytest
from test_mpc import GAINS, LIMITS, _maps, _qp_inputs, random_states, scipy_qp

from casroll import paper_system
from casroll.control.law import Tracker
from casroll.mpc import MpcController, MpcQP, TrackerController, TruePlant, affine_maps, run_episode
from casroll.mpc.qp import MAP_SHAPES
from casroll.mpc.step import STEP_OUTPUTS as STEP_NAMES
from casroll.mpc.step import FastStep, qp_data_function, step_function
from casroll.scenario.tasks import centering_task, grasp_adaptation_task

P = Tracker.params()


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def grasp(system):
    task = grasp_adaptation_task(system)
    return task, Tracker(system, task.output)


def _python_period(qp, tr, x, R, xi):
    """The Python path of one period: numpy data, conic, law."""
    maps = [
        m.reshape(s, order="F") for m, s in zip(_maps(affine_maps(tr), x), MAP_SHAPES, strict=True)
    ]
    y, y1 = (np.array(o).ravel() for o in tr.output_fn(x))
    d = qp.data(maps, y, y1, xi, R)
    res, _ = qp.solve(d)
    return d, res, _law(tr, x, res.v)


def _law(tr, x, v):
    """The law's torques realising the command ``v`` (``yd = y``, ``yd' = y'``)."""
    y, y1 = (np.array(o).ravel() for o in tr.output_fn(x))
    return np.array(tr.law(x, y, y1, v, P)[0]).ravel()


def _cold(F, qp, x, R, xi, theta=()):
    z = np.zeros
    out = F(x, R, xi, 0.0, z(qp.n_var), z(qp.n_var), z(qp.n_con), 0.0, P, *theta)
    return [np.array(o).ravel() for o in out]


def test_qp_data_is_the_numpy_data(system, grasp):
    """The SX QP data equal MpcQP.data (numpy) at random states, with an integral state."""
    task, tr = grasp
    qp = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, GAINS.kp / 0.5, **LIMITS, v_max=40.0)
    D = qp_data_function(qp, tr)
    rng = np.random.default_rng(4)
    for seed, x in enumerate(random_states(system, task, 3, seed=30)):
        maps, y, y1, R = _qp_inputs(system, task, tr, affine_maps(tr), x, qp, 30.0, seed)
        xi, s_ref = rng.normal(0, 1e-3, 10), rng.uniform(0, 30)
        d = qp.data(maps, y, y1, xi, R, s_ref)
        g, A, lba, uba, vf0, ys, y1s = (np.array(o) for o in D(x, R, xi, s_ref))
        assert np.array_equal(np.isfinite(lba.ravel()), np.isfinite(d["lba"]))
        fin = np.isfinite(d["lba"])
        scale = 1 + np.abs(d["uba"]).max()
        assert np.abs(g.ravel() - d["g"]).max() < 1e-12 * (1 + np.abs(d["g"]).max())
        assert np.abs(A - d["a"]).max() < 1e-12 * (1 + np.abs(d["a"]).max())
        assert np.abs(uba.ravel() - d["uba"]).max() < 1e-12 * scale
        assert np.abs(lba.ravel()[fin] - d["lba"][fin]).max() < 1e-12 * scale
        assert np.abs(vf0.ravel() - d["v_free"][0]).max() < 1e-12 * (1 + np.abs(vf0).max())
        assert np.abs(ys.ravel() - y).max() < 1e-14 and np.abs(y1s.ravel() - y1).max() < 1e-14


@pytest.mark.parametrize("seed", [0, 1])
def test_step_against_python_path_and_scipy(system, grasp, seed):
    """The step Function (virtual machine) gives the Python path's command and torques
    (1e-8 relative) with constraints binding, a small KKT residual, and the QP solution of
    scipy's trust-constr on the numpy data (an independent solver; objective 1e-6)."""
    task, tr = grasp
    qp = MpcQP(4, 0.025, GAINS.kp, GAINS.kd, 0.0, **LIMITS, eps_s=1e-3, rho=100.0)
    F = step_function(qp, tr)
    x = random_states(system, task, 1, seed=40 + seed)[0]
    _, _, _, R = _qp_inputs(system, task, tr, affine_maps(tr), x, qp, 30.0, seed)
    d, res, tau = _python_period(qp, tr, x, R, np.zeros(10))
    out = dict(zip(F.name_out(), _cold(F, qp, x, R, np.zeros(10)), strict=True))
    assert res.success and out["kkt"][0] < 1e-6
    assert np.abs(out["v"] - res.v).max() < 1e-8 * (1 + np.abs(res.v).max())
    tau = _law(tr, x, out["v"])
    assert np.abs(out["tau"] - tau).max() < 1e-10 * (1 + np.abs(tau).max())
    assert np.sum(d["a"] @ out["w"] > d["uba"] - 1e-7) > 0  # constraints bind
    f, ref = scipy_qp(d)
    assert abs(f(out["w"]) - ref.fun) <= 1e-6 * (1 + abs(ref.fun))
    assert np.abs(out["w"][:10] - ref.x[:10]).max() < 1e-4


def test_kkt_residual_flags_a_wrong_solution(system, grasp):
    """The step's KKT residual is not a constant: a QP solved with too few iterations (a
    wrong solution) is flagged, the right one is not."""
    task, tr = grasp
    qp = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, **LIMITS, solver="qrqp", fallback=None)
    x = random_states(system, task, 1, seed=21)[0]
    _, _, _, R = _qp_inputs(system, task, tr, affine_maps(tr), x, qp, 30.0, 1)
    bad = MpcQP(
        10,
        0.01,
        GAINS.kp,
        GAINS.kd,
        **LIMITS,
        solver="qrqp",
        fallback=None,
        solver_options={"max_iter": 2},
    )
    good = step_function(MpcQP(10, 0.01, GAINS.kp, GAINS.kd, **LIMITS), tr)
    k_bad = dict(
        zip(STEP_NAMES, _cold(step_function(bad, tr), qp, x, R, np.zeros(10)), strict=True)
    )["kkt"]
    k_good = dict(zip(STEP_NAMES, _cold(good, qp, x, R, np.zeros(10)), strict=True))["kkt"]
    assert k_good[0] < 1e-6 < k_bad[0]


def _centering(system):
    task = centering_task(system, offset1=(0.01, -0.005), offset3=(-0.005, 0.01), lift=0.02)
    return task, Tracker(system, task.output)


def _tracker_qp():
    return MpcQP(10, 0.01, GAINS.kp, GAINS.kd, 0.0, mu=P[21], fn_min=P[20], mu_torsion=0.05)


def test_compiled_step_is_the_function(system):
    """The C step (daqp linked in, through Function.buffer()) equals the step Function in
    the virtual machine (1e-10) and the Python path's command (1e-8) at random states where the
    constraints bind, and its warm-started re-solve gives the same answer."""
    task, tr = _centering(system)
    qp = _tracker_qp()
    fast = FastStep(qp, tr, compiled=True)
    F = step_function(qp, tr, parametric=True)  # what FastStep compiles (theta an input)
    flat = Tracker(system, task.output, twist=False)
    binding = 0
    for seed, x in enumerate(random_states(system, task, 3, seed=50)):
        _, _, _, R = _qp_inputs(system, task, tr, affine_maps(tr), x, qp, 60.0, seed)
        fast.reset()
        c = {k: np.array(v) for k, v in fast(x, R, np.zeros(10), P).items()}
        cold = _cold(F, qp, x, R, np.zeros(10), (fast.theta, fast.mu))
        vm = dict(zip(STEP_NAMES, cold, strict=True))
        _, res, tau = _python_period(qp, tr, x, R, np.zeros(10))
        assert c["ok"] and res.success
        for k in ("tau", "v", "w"):
            assert np.abs(c[k] - vm[k]).max() < 1e-10 * (1 + np.abs(vm[k]).max()), k
        assert np.abs(c["v"] - res.v).max() < 1e-8 * (1 + np.abs(res.v).max())
        # the law at the step's own command (tau amplifies v), in the step's formulation:
        # the generalised lean law (theta an input); the twist-coordinate law's least-bad
        # squeeze search lands ~2e-8 away where the cones bind
        tau = _law(flat, x, c["v"])
        assert np.abs(c["tau"] - tau).max() < 1e-10 * (1 + np.abs(tau).max())
        binding += int(np.abs(res.w[:10]).max() > 1e-6)
        again = fast(x, R, np.zeros(10), P)  # warm start from the shifted solution
        assert again["ok"] and np.abs(again["v"] - c["v"]).max() < 1e-7 * (1 + np.abs(c["v"]).max())
    assert binding >= 2


def test_mpc_through_c_step_reproduces_tracker(system):
    """No model error, no disturbance: the MPC through the C step gives the tracker's
    torques and trajectory (1e-6), as the Python path does (tests/test_mpc.py)."""
    task, tr = _centering(system)
    plant = TruePlant(system, 1e-3, compiled=False)
    a = run_episode(TrackerController(tr, task.reference, P, compiled=False), plant, task.x0, 0.3)
    mc = MpcController(tr, task.reference, _tracker_qp(), P, compiled=False, fast=True)
    b = run_episode(mc, plant, task.x0, 0.3)
    assert mc._step is not None and not b.qp_violated.any() and not b.qp_failed.any()
    assert np.abs(a.tau - b.tau).max() < 1e-6
    assert np.abs(a.x - b.x).max() < 1e-6


def test_fast_needs_a_c_solver(system, grasp):
    task, tr = grasp
    qp = MpcQP(5, 0.01, GAINS.kp, GAINS.kd, solver="qpoases")
    mc = MpcController(tr, task.reference, qp, P, fast=True)
    with pytest.raises(ValueError, match="generates C"):
        mc._step  # noqa: B018
