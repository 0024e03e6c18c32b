"""A redundant arm: the 7-joint Panda (casroll.arms.panda) on side 1, a UR5 on side 2.

Checks: the stock URDF loads (the prismatic fingers are off the chain), the self-motion
direction spans null(J), the constraint and rolling maps stay exact with the extra
velocity, the posture output keeps the decoupling matrix full row rank, and the closed
loop's error dynamics are the designed linear ones (grasp adaptation, 1 s).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

pytest.importorskip("adam.casadi")

from casroll.arms import scenes
from casroll.arms.panda import PANDA_HOME
from casroll.arms.urdf import URDFArm, URDFError, data_file
from casroll.control.law import OUTPUT_II, Tracker
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.simulator import Simulator


def _np(v):
    return np.array(v, dtype=float)


@pytest.fixture(scope="module")
def system():
    return scenes.panda_ur5()


def test_panda_chain_and_layout(system):
    arm = system.arm1
    assert arm.n == 7 and arm.redundancy == 1
    assert arm.torque_limits == (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
    assert "finger" not in arm.reduced_urdf  # the prismatic fingers are not given to adam
    L = system.layout
    assert (L.nq, L.nnu, L.nx, L.ntau) == (19, 11, 40, 13)
    assert L.nu.names[L.nu["self1"]] == ("s1_0",)
    with pytest.raises(URDFError, match=r"joint 'panda_finger_joint1' .* is prismatic"):
        URDFArm(data_file("panda.urdf"), "panda_leftfinger", root="panda_link0")


def test_self_motion_spans_the_null_space(system):
    arm = system.arm1
    rng = np.random.default_rng(3)
    for _ in range(5):
        th = np.array(PANDA_HOME) + rng.normal(0, 0.3, 7)
        J, n = _np(arm.jacobian(th)), _np(arm._null(th)).ravel()
        assert_allclose(J @ n, 0.0, atol=1e-12)
        assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-14)
        # theta' = J^+ [v; w] + n s reproduces the twist for any s.
        tw, s = rng.normal(size=6), rng.normal()
        thd = _np(arm.coordinate_rates(ca.DM(th), tw[:3], tw[3:], ca.DM([s]))).ravel()
        assert_allclose(J @ thd, tw, atol=1e-12)
        assert float(n @ thd) == pytest.approx(s, abs=1e-12)


@pytest.fixture(scope="module")
def run(system):
    task = grasp_adaptation_task(system, T=1.0)
    tracker = Tracker(system, OUTPUT_II)
    result = Simulator(tracker, dt=1e-3).run(task.x0, task.reference, task.T, every=20)
    return task, tracker, result


def test_rolling_maps_are_exact_with_the_extra_velocity(system, run):
    L = system.layout
    x = run[2].x[-1]
    q, U = x[L.x["q"]], x[L.x["U"]]
    A, S1 = _np(system.A(q, U)), _np(system.S1(q, U))
    assert S1.shape == (19, 11)
    assert_allclose(A @ S1, 0.0, atol=1e-12)


def test_posture_output_keeps_the_decoupling_matrix_full_rank(system, run):
    _, tracker, result = run
    assert tracker.layout.ny == 11 and tracker.layout.y.names[-1].startswith("arm1.")
    assert result.meta["max_cond_decoupling"] < 1e4
    D = _np(tracker.lie(result.x[0])[1])
    assert D.shape == (11, 13) and np.linalg.matrix_rank(D) == 11
    for name, value in result.max_residuals().items():
        assert value <= 1e-9, name


def test_redundant_closed_loop_has_the_designed_error_dynamics(system, run):
    task, tracker, result = run
    P = tracker.layout.params
    p = tracker.params()
    kp, kd = p[P["Kp"]], p[P["Kd"]]
    xs = ca.SX.sym("x", system.layout.nx)
    y1 = tracker.output_fn(xs)[1]
    for k in (5, 30):
        x, t = result.x[k], result.t[k]
        yd, yd1, yd2 = task.reference.at(t)
        xdot = tracker.closed_loop(x, yd, yd1, yd2, p)
        y, yv = (_np(v).ravel() for v in tracker.output_fn(x))
        y2 = _np(ca.Function("y2", [xs], [ca.jtimes(y1, xs, ca.DM(xdot))])(x)).ravel()
        assert_allclose((yd2 - y2) + kd * (yd1 - yv) + kp * (yd - y), 0.0, atol=1e-8)
