"""The law's numeric call paths side by side (issue 27): what a user's call costs.

``tracker.law(...)`` (the SX Function: CasADi's virtual machine through
``Function.__call__``), the VM through ``buffer()`` (``compiled_law(tracker, "vm")``) and
the compiled law (``compiled_law(tracker)``, the default), interleaved in one process
(rounds of each, best and median per call), CPU time and wall time. Prints the CPU
model. ``python3 benchmarks/bench_law_paths.py [--rounds 15]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

import casroll as cr
from casroll.codegen import compiled_law
from casroll.control.law import OUTPUT_I, Tracker
from casroll.scenario.tasks import centering_task


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    a = ap.parse_args()
    system = cr.paper_system()
    task = centering_task(system)
    tracker = Tracker(system, OUTPUT_I)
    args = (task.x0, *task.reference.at(0.0), Tracker.params())
    fast, vm = compiled_law(tracker), compiled_law(tracker, "vm")
    paths = {
        "tracker.law(...)  (SX VM, Function call)": (lambda: tracker.law(*args), 200),
        "compiled_law(tracker, 'vm')  (SX VM, buffer)": (lambda: vm(*args), 1000),
        f"compiled_law(tracker)  ({fast.path})": (lambda: fast(*args), 20000),
    }
    wall: dict[str, list[float]] = {k: [] for k in paths}
    cpu: dict[str, list[float]] = {k: [] for k in paths}
    for _ in range(a.rounds):  # interleaved: each round times every path once
        for k, (f, n) in paths.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(n):
                f()
            wall[k].append((time.perf_counter() - t0) / n * 1e6)
            cpu[k].append((time.process_time() - c0) / n * 1e6)
    np.testing.assert_allclose(fast(*args)[0], np.array(tracker.law(*args)[0]).ravel(), 1e-12)
    print(f"CPU: {cpu_model()}; {a.rounds} interleaved rounds; us per call")
    print(f"{'path':48s} {'wall best':>10s} {'wall med':>10s} {'CPU best':>10s} {'CPU med':>10s}")
    for k in paths:
        w, c = wall[k], cpu[k]
        print(
            f"{k:48s} {min(w):10.2f} {statistics.median(w):10.2f} "
            f"{min(c):10.2f} {statistics.median(c):10.2f}"
        )


if __name__ == "__main__":
    main()
