"""The MPC Python path checks its QP solutions (issue 13): a solver's "success" on an
invalid point -- a misleading warm start, a loose tolerance -- is caught by the same KKT
residual as the compiled step's, re-solved cold, then by the fallback solver; the command
taken equals an independent cold solve."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from test_mpc import GAINS, LIMITS, _qp_inputs, random_states

from casroll import paper_system
from casroll.control.law import Tracker
from casroll.mpc import MpcQP, affine_maps
from casroll.scenario.tasks import grasp_adaptation_task


@pytest.fixture(scope="module")
def setting():
    system = paper_system()
    task = grasp_adaptation_task(system)
    tr = Tracker(system, task.output)
    x = random_states(system, task, 1, seed=21)[0]
    qp = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, **LIMITS)
    maps, y, y1, R = _qp_inputs(system, task, tr, affine_maps(tr), x, qp, scale=30.0, seed=1)
    return maps, y, y1, R


class _TrustsWarmStart:
    """A planted solver that returns its warm start as the solution and reports success
    (the failure seen with daqp: a warm-started point violating a row, status success);
    cold it is daqp."""

    def __init__(self, real):
        self.real, self.calls, self._st = real, [], {}

    def __call__(self, **args):
        warm = "x0" in args
        self.calls.append("warm" if warm else "cold")
        if warm:
            self._st = {"success": True, "return_status": "planted"}
            return {"x": args["x0"], "lam_x": args["lam_x0"], "lam_a": args["lam_a0"]}
        out = self.real(**args)
        self._st = self.real.stats()
        return out

    def stats(self):
        return self._st


def _data(qp, setting):
    maps, y, y1, R = setting
    return qp.data(maps, y, y1, np.zeros(10), R)


def _primal(d, w):
    Aw = d["a"] @ w
    return max(np.max(Aw - d["uba"]), np.max(d["lbx"] - w), 0.0)


def test_planted_bad_warm_start_is_resolved_cold(setting):
    """A warm start that violates the constraints, returned as "success", fails the KKT
    check; the cold re-solve is taken: the command equals a cold daqp solve of a second,
    unplanted QP object (1e-12), the result says retried."""
    qp = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, **LIMITS)
    d = _data(qp, setting)
    ref, warm = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, **LIMITS).solve(d)
    assert ref.success and not ref.retried and ref.kkt < 1e-6
    bad = dict(warm)
    bad["x"] = warm["x"] + 0.5  # every correction off by 0.5, slacks too: violates rows
    bad["lam_a"] = np.zeros_like(warm["lam_a"])
    fake = _TrustsWarmStart(qp.solver_fn)
    qp.__dict__["solver_fn"] = fake  # plant (cached_property slot)
    # the planted point is invalid (what the check must see) ...
    x_shift = qp.shift(bad)["x"]
    assert (
        _primal(d, x_shift) > 1e-3
        or qp.kkt_function(
            *(d[k] for k in ("h", "g", "a", "lba", "uba", "lbx", "ubx")),
            x_shift,
            bad["lam_x"],
            np.zeros(qp.n_con),
        )[0]
        > 1e-3
    )
    res, _ = qp.solve(d, bad)
    assert fake.calls == ["warm", "cold"]
    assert res.success and res.retried and res.kkt <= qp.kkt_tol
    assert np.abs(res.v - ref.v).max() <= 1e-12 * (1 + np.abs(ref.v).max())
    assert _primal(d, res.w) < 1e-6


def test_loose_solver_falls_back_to_qpoases(setting):
    """daqp with a loose primal tolerance reports success on a point violating rows by far
    more than 1e-6 (warm and cold alike); the check rejects both and the qpOASES fallback
    is taken: its command equals a cold default daqp solve (1e-6 relative, two solvers)."""
    loose = MpcQP(
        10, 0.01, GAINS.kp, GAINS.kd, **LIMITS, solver_options={"daqp": {"primal_tol": 1e-2}}
    )
    d = _data(loose, setting)
    ref, warm = MpcQP(10, 0.01, GAINS.kp, GAINS.kd, **LIMITS, fallback=None).solve(d)
    assert ref.success
    # the loose solver alone (no fallback) claims success on an invalid point: caught
    alone, _ = MpcQP(
        10, 0.01, GAINS.kp, GAINS.kd, **LIMITS, solver_options=loose.solver_options, fallback=None
    ).solve(d)
    st = alone.status
    assert not alone.success and alone.primal > 1e-3 and "KKT check" in st
    res, _ = loose.solve(d, warm)
    assert res.success and res.retried and res.kkt <= loose.kkt_tol
    assert np.abs(res.v - ref.v).max() <= 1e-6 * (1 + np.abs(ref.v).max())


def test_kkt_tol_bad_input():
    with pytest.raises(ValueError, match="kkt_tol"):
        MpcQP(5, 0.01, 1.0, 1.0, kkt_tol=0.0)


def test_controller_python_path_flags_unchecked_failure(caplog):
    """MpcController on the Python path (fast=False) with a solver that always lies and no
    fallback: every period is flagged qp_failed, counted, logged once per episode, and the
    command is the least-violating try (finite)."""
    from casroll.mpc import MpcController, TruePlant, run_episode
    from casroll.scenario.tasks import centering_task

    system = paper_system()
    task = centering_task(system, offset1=(0.01, -0.005), offset3=(-0.005, 0.01), lift=0.02)
    tr = Tracker(system, task.output)
    p = Tracker.params()
    qp = MpcQP(
        5,
        0.01,
        GAINS.kp,
        GAINS.kd,
        mu=p[21],
        fn_min=p[20],
        solver_options={"daqp": {"primal_tol": 1e-2}},
        fallback=None,
        kkt_tol=1e-300,
    )
    mc = MpcController(tr, task.reference, qp, p, compiled=False, fast=False)
    with caplog.at_level(logging.WARNING, logger="casroll.mpc.control"):
        b = run_episode(mc, TruePlant(system, 1e-3, compiled=False), task.x0, 0.005)
    assert b.qp_failed.all() and mc.failed_steps == len(b.qp_failed) == 5
    assert np.all(np.isfinite(b.tau))
    assert sum("MPC QP failed" in r.message for r in caplog.records) == 1
