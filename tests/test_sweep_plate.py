"""A sweep run off its plate is flagged as a single run stops it.

A single run (``Simulator.run``) stops when a contact passes its plane effector's plate by
more than ``Tolerances.plate_overhang``; the sweep's compiled loop judges every state with
its validity Function, which must flag the same states (before: plates were skipped, so a
sweep called "ok" a run that the single run stops).
"""

from __future__ import annotations

import numpy as np

import casroll as cr
from casroll.control.law import OUTPUT_I, Tracker
from casroll.scenario.tasks import centering_task
from casroll.sim.checks import RunChecks
from casroll.sweep.loop import ClosedLoop


def test_the_sweep_flags_a_contact_off_its_plate_like_a_single_run():
    system = cr.paper_system()
    task = centering_task(system)
    tr = Tracker(system, OUTPUT_I)
    validity = ClosedLoop(tr, 1e-3, 1)._validity
    rc = RunChecks(system, tr)
    L = system.layout
    edge = float(system.effector2.domain[1][1])  # the plate's half width in v
    over = rc.tolerances.plate_overhang
    v3 = L.x.index("v3")
    for delta, off in ((-1e-3, False), (0.5 * over, False), (2 * over, True), (5e-3, True)):
        x = np.array(task.x0, float)
        x[v3] = edge + delta
        assert bool(validity(x)[2]) is off, (delta, off)
        assert bool(rc._off_plate(x[:, None])[2, 0]) is off  # contact 3 on effector 2
    assert bool(validity(np.array(task.x0, float))[2]) is False
