"""The sweep's compiled loop makes the single run's state checks too (issue 15): a contact
outside its surface's domain, the squeeze's compression, the arms' path thresholds. A run
of the loop (virtual machine) from a state the Simulator refuses is classified the way the
Simulator fails; at a valid state the loop's validity rows pass as the Simulator's do."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casroll import paper_system
from casroll.control.law import Tracker
from casroll.scenario.tasks import centering_task
from casroll.sim.checks import SQUEEZE_MIN, RunChecks, SimulationError
from casroll.sim.plants import ParametricPlant
from casroll.sim.simulator import Simulator
from casroll.sweep.loop import METRICS, VALIDITY, ClosedLoop
from casroll.sweep.report import classify

P = Tracker.params()
SUCCESS = {
    "min_cone_margin": 0.0,
    "min_normal_force": 0.0,
    "max_final_position_error": np.inf,
    "max_final_angle_error": np.inf,
    "max_final_contact_error": np.inf,
}


@pytest.fixture(scope="module")
def setting():
    system = paper_system()
    task = centering_task(system)
    tr = Tracker(system, task.output)
    return system, task, tr, ClosedLoop(tr, 1e-3, 2)


def _state(system, task, u_obj1):
    x0 = np.array(task.x0)
    X, Uv = system.layout.x, system.layout.U
    U = x0[X["U"]].copy()
    U[Uv.index("u2")] = u_obj1  # contact 1's polar angle on the ball (its domain: (0, pi))
    return system.consistent_state(x0[X["X2"]], x0[X["Phi2"]], U[Uv["contact1"]], U[Uv["contact2"]])


def _loop_row(system, task, cl, x):
    """One run of the loop from ``x`` (2 steps, virtual machine) as a classified row."""
    N = cl.n_steps
    R = task.reference.sample(np.arange(N) * cl.dt)
    Rh = task.reference.sample(np.arange(N) * cl.dt + cl.dt / 2)
    R1 = task.reference.sample(np.arange(1, N + 1) * cl.dt)
    th = ParametricPlant(system).theta_model
    out = cl.run(x, R, Rh, R1, np.zeros((x.size, N)), P, th, np.zeros(8), 0.8, 1.0)
    row = dict(zip(METRICS, np.ravel(np.array(out[1])).tolist(), strict=True))
    row.update(final_position_error=0.0, final_angle_error=0.0, final_contact_error=0.0)
    row["final_state_finite"] = bool(np.all(np.isfinite(np.array(out[0]))))
    return row


def test_contact_off_its_domain_fails_as_the_simulator(setting):
    """Contact 1 at u = 3.2 on the ball (past the pole, chart still regular: sin u = 0.06):
    the Simulator refuses it (domain) and its per-state check raises; the loop's run is
    classified ``domain``, and its squeeze row equals the run checks' (lost as well)."""
    system, task, tr, cl = setting
    x = _state(system, task, 3.2)
    with pytest.raises(ValueError, match="outside the domain"):
        Simulator(tr, dt=1e-3, compiled=False).run(x, task.reference, 0.002)
    rc = RunChecks(system, tr)
    rc.reset()
    with pytest.raises(SimulationError, match="outside the domain"):
        rc.check(x[:, None], [0.0])
    row = _loop_row(system, task, cl, x)
    status, msg = classify(row, SUCCESS)
    assert status == "domain" and "t = 0 s" in msg, msg
    c = np.ravel(np.array(rc.function(x)))
    assert row["min_squeeze_compression"] <= min(c[15], c[16]) + 1e-12
    assert min(c[15], c[16]) <= SQUEEZE_MIN and row["t_first_squeeze_lost"] == 0.0


def test_valid_state_passes_both(setting):
    """Contact 1 at u = 2.6 (inside the domain): the Simulator's checks pass, and so do the
    loop's validity rows: compression as the run checks' rows, no domain or arm flag (a
    free effector's |cos pitch| = 1 over its 1e-3 threshold: margin 1000)."""
    system, task, tr, cl = setting
    x = _state(system, task, 2.6)
    rc = RunChecks(system, tr)
    rc.reset()
    rc.check(x[:, None], [0.0])
    v = dict(zip(VALIDITY, np.ravel(np.array(cl._validity(x))).tolist(), strict=True))
    c = np.ravel(np.array(rc.function(x)))
    assert v["min_squeeze_compression"] == pytest.approx(min(c[15], c[16]), abs=1e-14)
    assert v["min_squeeze_compression"] > SQUEEZE_MIN
    assert v["t_first_squeeze_lost"] == 0.0 and v["t_first_off_domain"] == 0.0
    pitch = x[system.layout.x.indices(["pitch1", "pitch3"])]  # the effectors' pitch angles
    cos_pitch = list(np.abs(np.cos(pitch)))
    assert v["min_arm_margin"] == pytest.approx(min(cos_pitch) / 1e-3, rel=1e-12)


def test_joint_arms_use_their_own_path_threshold():
    """Two PUMA-like joint arms: the loop's arm margin is the least of the arms' own
    measures (|sin theta3|, |sin theta5| from the joint angles, the shoulder distance) over
    the joint arm's path threshold 2e-2 -- not the pitch threshold 1e-3 -- and it says
    "fails" exactly where ``JointArm.check_path`` raises, at states with the elbow angle
    pushed towards its singularity (the measures computed from the joint angles)."""
    from test_joint_space import _puma_pair

    from casroll.arms.joint import PATH_MIN
    from casroll.model.effector import ArmLimitError

    system = _puma_pair()
    task = centering_task(system)
    tr = Tracker(system, task.output)
    cl = ClosedLoop(tr, 1e-3, 1)
    L = system.layout.x
    x = np.array(task.x0, float)
    for arm in system.arms:
        assert arm.path_min == PATH_MIN == 2e-2
    for s3 in (None, 0.05, 0.015):  # the state's own, then |sin theta3| of arm 1 set
        xs = x.copy()
        if s3 is not None:
            th = xs[L["arm1"]]
            th[2] = np.arcsin(s3) if np.sin(th[2]) > 0 else -np.arcsin(s3)
            xs[L["arm1"]] = th
        margin = float(np.ravel(np.array(cl._validity(xs)))[3])
        own = []
        for k, arm in enumerate(system.arms):
            th = xs[L[f"arm{k + 1}"]]
            m = np.ravel(np.array(ca.evalf(arm.singularity_measures(ca.DM(th))[0]), float))
            assert m[0] == pytest.approx(abs(np.sin(th[2])), rel=1e-12)
            assert m[1] == pytest.approx(abs(np.sin(th[4])), rel=1e-12)
            own.append(m)
        assert margin == pytest.approx(min(np.concatenate(own)) / 2e-2, rel=1e-12)
        raised = False
        try:
            th = xs[L["arm1"]]
            system.arms[0].check_path(th[None, :], own[0][None, :], [0.0])
            system.arms[1].check_path(xs[L["arm2"]][None, :], own[1][None, :], [0.0])
        except ArmLimitError:
            raised = True
        assert raised == (margin < 1), (s3, margin)
        if s3 == 0.015:
            assert raised and s3 > 1e-3  # the pitch threshold would have let it through
