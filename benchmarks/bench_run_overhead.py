"""``Simulator.run``'s cost beyond its rollout (issue 27), sampled data and continuous law.

Per round, interleaved in one process: the 3 s centering through ``Simulator.run`` (the
compiled path, warm cache), the same with its checks made chunk by chunk as before (one
batch per chunk of 100 steps instead of ten), the same with the plates searched on every
run as before, and the rollout alone (the compiled chunks, no checks, no results); then
the run's parts on their own: the checks of its 3000 states (batched as in a run) and the
assembly of its result (the law and outputs on the 301 stored states; their residuals,
singularity measures and the decoupling's condition number are computed when first read,
which this does not).
CPU and wall time, best and median; prints the CPU model.
``python3 benchmarks/bench_run_overhead.py [--rounds 15] [--continuous]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

import casroll as cr
from casroll.control.law import OUTPUT_I, Tracker
from casroll.scenario.tasks import centering_task
from casroll.sim import simulator as sim_module
from casroll.sim.checks import plate_edges
from casroll.sim.simulator import Simulator


class _OldPlates(Simulator):
    """The former run: the plates searched on every run."""

    @property
    def _plates(self):
        return plate_edges(self.system)


def _per_chunk(run):
    """``run()`` with the checks made one chunk at a time (the former order and calls)."""
    keep = sim_module._CheckBatch.BATCH_STEPS
    sim_module._CheckBatch.BATCH_STEPS = 1
    try:
        return run()
    finally:
        sim_module._CheckBatch.BATCH_STEPS = keep


def _checks(sim, t, X, x0) -> None:
    """The checks ``Simulator.run`` makes on the states ``X`` (K, nx) of a run, batched."""
    batch = sim_module._CheckBatch(sim.checks, sim.spec.step, x0)
    sim.checks.reset()
    k = 1
    while k < len(t):
        m = min(sim.chunk, len(t) - k)
        batch.add(X[k : k + m].T, np.arange(k, k + m))
        k += m
    batch.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--continuous", action="store_true", help="the continuous law")
    a = ap.parse_args()
    system = cr.paper_system()
    task = centering_task(system)
    tr = Tracker(system, OUTPUT_I)
    rate = None if a.continuous else 1000.0
    new = Simulator(tr, dt=1e-3, control_rate=rate)
    old = _OldPlates(tr, dt=1e-3, control_rate=rate)
    p = tr.params()
    n = round(task.T / new.spec.step)
    ra, rb = new.run(task.x0, task.reference, task.T), old.run(task.x0, task.reference, task.T)
    assert np.array_equal(ra.x, rb.x) and ra.meta["plates"] == rb.meta["plates"]
    t_all, X_all = new._run_rk4(task.x0, task.reference, n, 1, p, False)
    t_kept, X_kept = ra.t, ra.x
    cases = {
        "Simulator.run": lambda: new.run(task.x0, task.reference, task.T),
        "Simulator.run, checks per chunk (before)": lambda: _per_chunk(
            lambda: new.run(task.x0, task.reference, task.T)
        ),
        "Simulator.run, plates per run (before)": lambda: old.run(task.x0, task.reference, task.T),
        "rollout alone": lambda: new._run_rk4(task.x0, task.reference, n, 1, p, False),
        "  its states' checks alone (batched)": lambda: _checks(new, t_all, X_all, task.x0),
        "  its result alone (every 10th state)": lambda: new._result(
            t_kept, X_kept, task.reference, p, "rk4", 1.0
        ),
    }
    wall = {k: [] for k in cases}
    cpu = {k: [] for k in cases}
    for _ in range(a.rounds):
        for k, f in cases.items():
            t0, c0 = time.perf_counter(), time.process_time()
            f()
            wall[k].append(1e3 * (time.perf_counter() - t0))
            cpu[k].append(1e3 * (time.process_time() - c0))
    mode = "continuous law" if rate is None else "1 kHz sampled-data law"
    print(f"CPU: {cpu_model()}; 3 s centering, {mode}; {a.rounds} interleaved rounds; ms")
    print(f"{'case':42s} {'wall best':>9s} {'wall med':>9s} {'CPU best':>9s} {'CPU med':>9s}")
    for k in cases:
        w, c = wall[k], cpu[k]
        rt = "" if k.startswith(" ") else f"  ({task.T / (min(c) / 1e3):.0f}x real time, CPU)"
        print(
            f"{k:42s} {min(w):9.2f} {statistics.median(w):9.2f} {min(c):9.2f} "
            f"{statistics.median(c):9.2f}{rt}"
        )


if __name__ == "__main__":
    main()
