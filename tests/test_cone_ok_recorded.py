"""The recorded ``cone_ok`` flag is the law's verdict, checked against statics.

With both contacts rolled ``a`` rad *above* the ball's equator, the contact normals tilt
so that the two flat effectors form a wedge opening downwards. At rest, the weight can
only be carried if the friction cone admits a tangential/normal ratio of ``tan(a)``,
whatever the squeeze (the squeeze adds along the two normals only). With
``tan(a) > mu_design`` no internal force fits both cones, so the law must report
``cone_ok = 0`` there; on the equator any squeeze above ``m g / (2 mu_design)`` fits, so
it must report ``cone_ok = 1``. A SimResult that recorded anything else (e.g. a mask of
finite states under that name) fails.
"""

from __future__ import annotations

import numpy as np

import casroll as cr
from casroll.control.law import Tracker
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.simulator import Simulator

HALF_PI = np.pi / 2


def test_recorded_cone_ok_follows_statics_of_the_wedge():
    system = cr.paper_system()
    lift = 0.5  # rad above the equator at the end of the run
    task = grasp_adaptation_task(system, lower=-lift, shift=0.0, T=2.5, move_time=1.0)
    tracker = Tracker(system, task.output)
    mu = 0.5
    p = Tracker.params(mu=mu)
    P = tracker.layout.params
    mu_design = p[P.index("cone_margin")] * p[P.index("mu")]
    assert np.tan(lift) > 1.1 * mu_design  # the statics argument below needs a clear gap
    res = Simulator(tracker, dt=1e-3).run(task.x0, task.reference, task.T, params=p, every=10)
    ok = np.asarray(res.cone_ok).ravel()
    assert ok.shape == res.t.shape
    assert set(np.unique(ok)) <= {0.0, 1.0}
    X = tracker.layout.x
    above = HALF_PI - res.x[:, X.indices(["u2", "u4"])]  # angle of each object contact
    assert ok[0] == 1.0 and np.all(np.abs(above[0]) < 1e-12)  # on the equator
    settled = res.t > 2.0  # the contact step has settled: quasi-static
    assert np.all(np.arctan(mu_design) < above[settled].min(axis=1) - 0.02)
    assert np.all(ok[settled] == 0.0)
