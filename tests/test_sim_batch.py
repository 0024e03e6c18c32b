"""``Simulator.run`` checks its rollout chunks in batches: the same result as chunk by chunk.

The run's checks take up to ``_CheckBatch.BATCH_STEPS`` states at a time (ten chunks of
the default 100 steps) with the decoupling matrix checked at every chunk's last state.
The reference here is the same simulator with one chunk per batch (``BATCH_STEPS = 1``,
the former order: a chunk's states, then its last state's decoupling): the same states,
residual peaks and warnings on a run that passes; the same error, naming the same time,
on runs that fail in their states, in the decoupling check, or both (whichever comes
first in time wins).
"""

from __future__ import annotations

import numpy as np
import pytest

from casroll.control.law import Gains, Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task
from casroll.sim import simulator as sim_module
from casroll.sim.checks import SimulationError
from casroll.sim.simulator import Simulator


@pytest.fixture(scope="module")
def centering():
    system = paper_system()
    task = centering_task(system)
    return task, Simulator(Tracker(system, task.output), dt=1e-3)


def _lifted(roll, column: int, chunk_index: int):
    """The rollout ``roll`` with effector 1 lifted by 1e-5 m at one state of one chunk."""
    calls = {"n": 0}

    def rollout(x, *args):
        X = np.array(roll(x, *args))
        if calls["n"] == chunk_index:
            X[2, column] += 1e-5
        calls["n"] += 1
        return X

    return rollout


def _both_ways(monkeypatch, run):
    """``run()``'s result or error message with batches, then one chunk per batch."""
    out = []
    for steps in (sim_module._CheckBatch.BATCH_STEPS, 1):
        monkeypatch.setattr(sim_module._CheckBatch, "BATCH_STEPS", steps)
        try:
            out.append(run())
        except SimulationError as err:
            out.append(str(err))
    return out


def test_a_passing_run_is_the_same(centering, monkeypatch):
    task, sim = centering
    a, b = _both_ways(monkeypatch, lambda: sim.run(task.x0, task.reference, 2.5, every=1))
    np.testing.assert_array_equal(a.x, b.x)
    assert a.meta["max_residuals"] == b.meta["max_residuals"]
    assert a.meta.get("warnings") == b.meta.get("warnings")
    assert a.meta["max_residuals"]["gap"] > 0  # states were checked


def test_a_state_failure_is_the_same_error(centering, monkeypatch):
    task, sim = centering
    p = Tracker.params(Gains(0.65, 0.005))  # too fast for dt: fails in the first chunk
    a, b = _both_ways(monkeypatch, lambda: sim.run(task.x0, task.reference, 0.5, params=p))
    assert isinstance(a, str) and a == b and "violated at t = " in a
    fresh = Simulator(sim.tracker, dt=1e-3)
    roll = fresh._rollout_call

    def lifted():  # a failure in the fourth chunk (state 304), a batch away from its end
        monkeypatch.setitem(fresh.__dict__, "_rollout_call", _lifted(roll, 3, 3))
        return fresh.run(task.x0, task.reference, 2.0)

    a, b = _both_ways(monkeypatch, lifted)
    assert a == b and "violated at t = 0.304 s: gap" in a


def test_the_decoupling_check_keeps_its_place_in_time(centering, monkeypatch):
    """A decoupling failure at a chunk's end comes before a state failure of a later chunk
    of the same batch, and after one of its own chunk."""
    task, sim = centering
    fresh = Simulator(sim.tracker, dt=1e-3)
    roll = fresh._rollout_call
    real = Tracker.check_decoupling

    def failing_from(t_fail):
        def check(self, x, t=None, cond=None):
            if t is not None and t >= t_fail - 1e-9:
                raise ValueError(f"decoupling refused at t = {t:.4g} s")
            return real(self, x, t, cond)

        return check

    def run(t_fail, chunk):
        def go():
            monkeypatch.setattr(Tracker, "check_decoupling", failing_from(t_fail))
            monkeypatch.setitem(fresh.__dict__, "_rollout_call", _lifted(roll, 3, chunk))
            return fresh.run(task.x0, task.reference, 2.0)

        return go

    # decoupling at the end of chunk 2 (t = 0.2 s) before the lifted state 504 of chunk 5
    a, b = _both_ways(monkeypatch, run(0.2, 5))
    assert a == b == "decoupling refused at t = 0.2 s"
    # the lifted state 204 of chunk 3 before the decoupling at its end (t = 0.3 s)
    a, b = _both_ways(monkeypatch, run(0.3, 2))
    assert a == b and "violated at t = 0.204 s: gap" in a
