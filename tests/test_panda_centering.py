"""The Panda's centering task (casroll.arms.panda): the run that used to cross panda_joint5's
lower limit at t = 0.108 s (home elbow branch, posture = panda_joint1) now passes the
contacts' step and its overshoot peak (t = 0.34 s) within the joint limits.

With the paper's 2 kg ball the wrist joint 6 needs 21.7 N m (limit 12 N m): the squeeze
peaks at 169 N and the Panda's wrist offset (0.088 m between joint 6's axis and the flange
axis) turns the normal force alone into 14.9 N m (casroll.arms.panda). With a 1 kg ball the
whole run stays inside the torque limits.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("adam.casadi")

from casroll.arms import scenes
from casroll.control.law import Tracker
from casroll.scenario.tasks import centering_task
from casroll.show.arm_report import arm_lines, arm_summary
from casroll.sim.simulator import Simulator


@pytest.fixture(scope="module")
def run():
    system = scenes.panda_ur5(name="panda_ur5_1kg", object_mass=1.0)
    task = centering_task(system, T=1.0)
    result = Simulator(Tracker(system, task.output), dt=1e-3).run(
        task.x0, task.reference, task.T, every=10
    )
    return system, task, result


def test_panda_centering_stays_inside_joint_and_torque_limits(run):
    system, task, result = run
    assert result.t[-1] == pytest.approx(task.T)
    L, arm = system.layout, system.arm1
    th = result.x[:, L.x["arm1"]]
    margin = np.minimum(th - arm.lower, arm.upper - th).min(axis=0)
    assert margin.min() > 0.3, dict(zip(arm.joint_names, margin.round(3), strict=True))
    tau = np.abs(result.tau[:, L.tau["arm1"]]).max(axis=0)
    assert np.all(tau <= np.array(arm.torque_limits)), tau.round(2)
    rep = arm_summary(system, result)["arm1"]
    assert rep["within_limits"] and rep["nearest_limit"]["margin"] == pytest.approx(margin.min())
    for name, value in result.max_residuals().items():
        assert value <= 1e-9, name
    line = arm_lines(arm_summary(system, result))[0]  # what casroll simulate logs
    assert line.startswith("arm 1 (panda_1): nearest joint limit panda_joint")
    assert f"{margin.min():.3g} rad" in line


def test_panda_centering_contacts_reach_the_effector_centres(run):
    """The step of the contact outputs settles as designed (2 % of 4 cm by 0.49 s)."""
    system, _, result = run
    L = system.layout
    U = result.x[-1, L.x["U"]]
    for c in ("u1", "v1", "u3", "v3"):
        assert abs(U[L.U.index(c)]) < 0.02 * 0.04, c
