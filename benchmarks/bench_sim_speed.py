"""``Simulator.run`` in x real time, before and after, in one run: one table.

    python3 benchmarks/bench_sim_speed.py [--rounds 15]

The paper's 3 s centering at dt = 1 ms, the continuous law (RK4 on the closed loop) and
the 1 kHz sampled-data law (law once per period, torques held, RK4 plant), compiled,
warm cache. Per mode, interleaved rounds of

* ``run, before``: the previous ``Simulator.run`` rebuilt in this process -- the rollout
  with libm's sines and cosines (``simulator_library(..., trig="libm")``), the decoupling
  matrix's condition number over the stored states computed in the run, the RK4 / ZOH
  gain scan on every run;
* ``run``: ``Simulator.run`` as it is (``max_cond_decoupling`` deferred until read);
* ``run + max_cond read``: the same, reading ``meta["max_cond_decoupling"]``;
* ``rollout alone`` (before / after): the compiled chunks of the run, nothing else.

CPU time (``time.process_time``) and wall time, best and median [ms], x real time from
the CPU best; the CPU model and the load average. The states of both runs are compared
(the largest difference is printed: round-off of the sines and cosines).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from functools import cached_property

import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

from casroll.codegen.errors import CodegenError
from casroll.codegen.simulation import simulator_library
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task
from casroll.sim.simulator import Simulator


class _Before(Simulator):
    """The previous run: libm's sines and cosines in the rollout, the condition number
    computed in the run, the gain scan on every run."""

    @cached_property
    def _compiled(self):
        try:
            return simulator_library(
                self.tracker, self.plant, self.spec, checks=self.checks.function, trig="libm"
            )
        except CodegenError:
            return None

    def _gain_check(self, p, labels):
        self._gain_infos.clear()
        return super()._gain_check(p, labels)

    def run(self, *args, **kw):
        res = super().run(*args, **kw)
        _ = res.meta["max_cond_decoupling"]
        return res


def _table(system, task, rate, rounds: int) -> list[tuple[str, list[float], list[float]]]:
    tr = Tracker(system, OUTPUT_I)
    new = Simulator(tr, dt=1e-3, control_rate=rate, compiled=True)
    old = _Before(tr, dt=1e-3, control_rate=rate, compiled=True)
    p = tr.params()
    n = round(task.T / new.spec.step)
    a, b = new.run(task.x0, task.reference, task.T), old.run(task.x0, task.reference, task.T)
    diff = float(np.max(np.abs(a.x - b.x)))
    cond = abs(a.meta["max_cond_decoupling"] / b.meta["max_cond_decoupling"] - 1)

    def read_cond():
        return new.run(task.x0, task.reference, task.T).meta["max_cond_decoupling"]

    cases = {
        "run, before": lambda: old.run(task.x0, task.reference, task.T),
        "run": lambda: new.run(task.x0, task.reference, task.T),
        "run + max_cond read": read_cond,
        "rollout alone, before": lambda: old._run_rk4(task.x0, task.reference, n, 10, p, False),
        "rollout alone": lambda: new._run_rk4(task.x0, task.reference, n, 10, p, False),
    }
    wall = {k: [] for k in cases}
    cpu = {k: [] for k in cases}
    for _ in range(rounds):
        for k, f in cases.items():
            t0, c0 = time.perf_counter(), time.process_time()
            f()
            wall[k].append(1e3 * (time.perf_counter() - t0))
            cpu[k].append(1e3 * (time.process_time() - c0))
    print(
        f"  (states after vs before: largest difference {diff:.2g}; max cond(LgLfh) "
        f"relative difference {cond:.2g})"
    )
    return [(k, wall[k], cpu[k]) for k in cases]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    a = ap.parse_args()
    system = paper_system()
    task = centering_task(system)
    print(
        f"CPU: {cpu_model()}; load average {os.getloadavg()[0]:.1f} at start; 3 s centering, "
        f"dt = 1 ms; {a.rounds} interleaved rounds; ms"
    )
    for rate, label in ((None, "continuous law"), (1000.0, "1 kHz sampled-data law")):
        print(label)
        rows = _table(system, task, rate, a.rounds)
        print(
            f"  {'case':24s} {'wall best':>9s} {'wall med':>9s} {'CPU best':>9s} "
            f"{'CPU med':>9s} {'x real time (CPU best / med)':>30s}"
        )
        for k, w, c in rows:
            rt = f"{task.T / (min(c) / 1e3):.0f}x / {task.T / (statistics.median(c) / 1e3):.0f}x"
            print(
                f"  {k:24s} {min(w):9.2f} {statistics.median(w):9.2f} {min(c):9.2f} "
                f"{statistics.median(c):9.2f} {rt:>30s}"
            )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
