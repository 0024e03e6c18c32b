"""Issue 10, class 3: ``cone_ok = 1`` only where the law's forces are right.

The law's flag is checked against the forces it outputs, measured independently by
``casroll.control.forces.force_measures`` (fn = -Fz, |Ft|): over many random states, references
and parameters, ``cone_ok = 1`` implies fn >= fn_min and |Ft| <= mu fn at both contacts.
An object normal that points into the body is refused at build time (a built-in solid)
or before the run (any chart); the law evaluated there anyway says ``cone_ok = 0``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import casroll as cr
from casroll.control.forces import force_measures
from casroll.control.law import Tracker
from casroll.model.effector import RigidEffector
from casroll.model.rigid import RigidBody
from casroll.model.system import TwoArmSystem, paper_system
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.simulator import Simulator


def _flipped_ball_system():
    """The issue's case, built without paper_system (which now refuses it)."""
    plate = RigidBody.box(1.0, 0.2, 0.2, 0.01, com=(0.0, 0.0, -0.005))
    return TwoArmSystem(
        cr.Plane(),
        dataclasses.replace(cr.Sphere(0.1), flip_normal=True),
        cr.Plane(),
        RigidBody.solid_sphere(2.0, 0.1),
        RigidEffector(plate),
        RigidEffector(plate),
        name="flipped",
    )


def _law_at_start(tracker, task, params):
    r = task.reference.sample([0.0])[:, 0]
    _, lam, ok = tracker.law(task.x0, r[:10], r[10:20], r[20:], params)
    return np.ravel(np.array(lam)), float(ok)


@pytest.mark.parametrize("make", [centering_task, grasp_adaptation_task])
def test_inward_object_normal_law_does_not_say_ok(make):
    """Used to report cone_ok = 1 with normal forces of -21.8 N."""
    system = _flipped_ball_system()
    task = make(system)
    lam, ok = _law_at_start(Tracker(system, task.output), task, Tracker.params())
    fn = force_measures(lam, 0.45)["normal"]
    assert fn.min() < 1.0  # the law cannot make it right...
    assert ok == 0.0  # ...and says so


def test_inward_object_normal_is_refused_at_build_time_and_before_a_run():
    with pytest.raises(ValueError, match="its normal points into the sphere"):
        paper_system(obj=dataclasses.replace(cr.Sphere(0.1), flip_normal=True))
    system = _flipped_ball_system()
    task = centering_task(system)
    sim = Simulator(Tracker(system, task.output))
    with pytest.raises(ValueError, match=r"does not press on contact 1: .* points into the body"):
        sim.run(task.x0, task.reference, 0.1)


def test_nan_friction_is_never_ok():
    system = paper_system()
    task = grasp_adaptation_task(system)
    p = Tracker.params()
    p[21] = math.nan
    _, ok = _law_at_start(Tracker(system, task.output), task, p)
    assert ok == 0.0


@pytest.mark.parametrize("make", [centering_task, grasp_adaptation_task])
def test_cone_ok_implies_the_forces_are_right(make):
    """Random states near the task's path, random references and parameters: wherever the
    law says ok, both contacts push with at least fn_min and are inside the cone."""
    system = paper_system()
    task = make(system)
    tracker = Tracker(system, task.output)
    res = Simulator(tracker).run(task.x0, task.reference, 1.0, every=50)
    rng = np.random.default_rng(7)
    n = 400
    X = res.x[rng.integers(0, len(res.t), n)].T.copy()
    X[28:38] += 0.2 * rng.standard_normal((10, n))  # any nu is consistent
    R = task.reference.sample(rng.uniform(0, 3, n))
    R[:10] += 0.02 * rng.standard_normal((10, n))
    R[20:] += 5.0 * rng.standard_normal((10, n))
    P = np.repeat(Tracker.params()[:, None], n, axis=1)
    P[20] = rng.uniform(0.0, 40.0, n)  # fn_min [N]
    P[21] = rng.uniform(0.05, 1.0, n)  # design mu
    _, lam, ok = (np.array(a) for a in tracker.law.map(n)(X, R[:10], R[10:20], R[20:], P))
    ok = ok.ravel() == 1
    assert 0.1 < ok.mean() < 0.95  # both outcomes occur: the check is not vacuous
    for k in np.nonzero(ok)[0]:
        fm = force_measures(lam[:, k], P[21, k])
        tol = 1e-8 * (np.abs(lam[:, k]).max() + P[20, k] + 1)
        assert fm["normal"].min() >= P[20, k] - tol, k
        assert fm["cone_margin"].min() >= -tol, k
