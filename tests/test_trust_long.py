"""Issue 10, "done when": long runs stay clean (slow; benchmarks/bench_long_runs.py prints
the numbers for both tasks and a fresh model per run)."""

from __future__ import annotations

import gc
import os

import pytest

from casroll.base.defaults import DEFAULTS
from casroll.control.law import Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task
from casroll.sim.simulator import Simulator


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.slow
def test_sixty_seconds_at_1_khz_pass_every_residual_check():
    system = paper_system()
    task = centering_task(system, T=60.0)
    res = Simulator(Tracker(system, task.output), dt=1e-3).run(
        task.x0, task.reference, task.T, every=1000
    )
    assert res.t[-1] == pytest.approx(60.0, abs=1e-9)
    for name, value in res.meta["max_residuals"].items():  # every one of the 60 000 states
        assert value * 1e4 < DEFAULTS["checks"][name], (name, value)


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs Linux /proc")
def test_twenty_five_runs_in_one_process_do_not_grow_memory():
    system = paper_system()
    task = centering_task(system)
    sim = Simulator(Tracker(system, task.output), dt=1e-3)
    rss = []
    for _ in range(25):
        sim.run(task.x0, task.reference, 0.5)
        gc.collect()
        rss.append(_rss_mb())
    assert rss[-1] - rss[4] < 2.0, rss  # MB, from run 5 (first-run allocations settled)
