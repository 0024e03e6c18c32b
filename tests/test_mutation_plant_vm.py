"""A model-error run on the SX virtual machine (``compiled=False``) and on CVODES moves
the plant, not the model.

The compiled rollout and the SX closed loop around a plant are built separately
(``casroll/codegen/simulation.py``: ``simulator_library`` for the compiled one,
``plant_field`` for the VM and CVODES), so each needs its own physics check. Independent
reference: five-point differences of the recorded states against the plant's own
``xdot`` under the recorded torques (and, once the ball accelerates, far from the
model's ``xdot``). Planted as ``plant-field-uses-model-vm`` in benchmarks/mutation.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.control.law import Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.simulator import Simulator


@pytest.mark.parametrize("method", ["rk4", "cvodes"])
def test_uncompiled_plant_run_follows_the_plant_not_the_model(method):
    plant = paper_system()  # the true 2.0 kg ball
    model = paper_system(object_mass=2.5, name="model")  # what the law believes
    task = grasp_adaptation_task(model, T=0.5)
    sim = Simulator(Tracker(model, task.output), dt=1e-3, plant=plant, compiled=False)
    res = sim.run(task.x0, task.reference, task.T, every=1, method=method)
    assert not res.meta["compiled"]
    h = sim.dt
    stencil = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / (12 * h)
    for k in range(2, len(res.t) - 2, 25):
        fd = stencil @ res.x[k - 2 : k + 3]
        xd = np.array(plant.xdot(res.x[k], res.tau[k])).ravel()
        assert_allclose(fd, xd, rtol=0, atol=1e-7 * max(1.0, np.abs(xd).max()))
        if k > 50:
            wrong = np.array(model.xdot(res.x[k], res.tau[k])).ravel()
            assert np.abs(fd - wrong).max() > 1e-2
