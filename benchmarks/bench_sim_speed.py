"""``Simulator.run`` in x real time, before and after, in one run: one table.

    python3 benchmarks/bench_sim_speed.py [--rounds 15]

The paper's 3 s centering at dt = 1 ms, the continuous law (RK4 on the closed loop) and
the 1 kHz sampled-data law (law once per period, torques held, RK4 plant), compiled,
warm cache. Per mode, interleaved rounds of

* ``run, before``: the previous ``Simulator.run`` rebuilt in this process -- the per-state
  checks with libm's sines and cosines (``simulator_library(..., trig="rollout")``), the
  decoupling matrix's condition number at every chunk's end by an SVD, the stored
  states' residuals and the arms' least singularity measures computed in the run;
* ``run``: ``Simulator.run`` as it is (the per-state checks take their sines and
  cosines from one vectorised loop; a condition number far below ``cond_warn`` cleared
  by a Gram-matrix bound, the SVD only where it does not clear; the read-outs above
  computed when first read);
* ``run + read-outs read``: the same, reading ``residuals``, ``meta["min_arm_measures"]``
  and ``meta["max_cond_decoupling"]``;
* ``checks alone`` (before / after): the checks of the run's 3000 states, batched as in a
  run;
* ``rollout alone``: the compiled chunks of the run, nothing else (the same code in
  both libraries).

CPU time (``time.process_time``) and wall time, best and median [ms], x real time from
the CPU best and median; the CPU model and the load average. The states of both runs are
compared (the same rollout: 0) and so are the maxima of the residuals the checks saw
(absolute; round-off of the checks' sines and cosines).
"""

from __future__ import annotations

import argparse
import math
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
from casroll.sim import simulator as sim_module
from casroll.sim.checks import RunChecks
from casroll.sim.simulator import Simulator


class _SvdChecks(RunChecks):
    """The previous decoupling check: the SVD of every chunk end's matrix."""

    def _conditions(self, X):
        m = X.shape[1]
        ny = self.tracker.layout.ny
        D = self.evaluate("decoupling", m)(X)[0].reshape(ny, m, -1).transpose(1, 0, 2)
        sv = np.linalg.svd(D, compute_uv=False)
        big, small = sv[:, 0].tolist(), sv[:, -1].tolist()
        return [a / b if b > 0 else math.inf for a, b in zip(big, small, strict=True)]


class _Before(Simulator):
    """The previous run: libm's sines and cosines in the per-state checks, an SVD per
    chunk end, the stored states' residuals and arm measures computed in the run."""

    @cached_property
    def _compiled(self):
        try:
            return simulator_library(
                self.tracker,
                self.plant,
                self.spec,
                checks=self.checks.function,
                trig="rollout",
            )
        except CodegenError:
            return None

    @cached_property
    def checks(self) -> RunChecks:
        return _SvdChecks(
            self.system, self.tracker, self.tolerances, self.spec.step, evaluate=self.mapped
        )

    def run(self, *args, **kw):
        res = super().run(*args, **kw)
        _ = res.residuals["gap"], res.meta["min_arm_measures"]
        return res


def _read_all(res):
    return res.residuals["gap"], res.meta["min_arm_measures"], res.meta["max_cond_decoupling"]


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


def _table(system, task, rate, rounds: int) -> list[tuple[str, list[float], list[float]]]:
    tr = Tracker(system, OUTPUT_I)
    new = Simulator(tr, dt=1e-3, control_rate=rate, compiled=True)
    old = _Before(tr, dt=1e-3, control_rate=rate, compiled=True)
    p = tr.params()
    x0, ref, T = task.x0, task.reference, task.T
    n = round(T / new.spec.step)
    a, b = new.run(x0, ref, T), old.run(x0, ref, T)
    diff = float(np.max(np.abs(a.x - b.x)))
    seen = max(abs(v - b.meta["max_residuals"][k]) for k, v in a.meta["max_residuals"].items())
    t_all, X_all = new._run_rk4(x0, ref, n, 1, p, False)
    cases = {
        "run, before": lambda: old.run(x0, ref, T),
        "run": lambda: new.run(x0, ref, T),
        "run + read-outs read": lambda: _read_all(new.run(x0, ref, T)),
        "checks alone, before": lambda: _checks(old, t_all, X_all, x0),
        "checks alone": lambda: _checks(new, t_all, X_all, x0),
        "rollout alone": lambda: new._run_rk4(x0, ref, n, 10, p, False),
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
        f"  (states after vs before: largest difference {diff:.2g}; the residual maxima the "
        f"checks saw (1e-16 to 4e-11): largest difference {seen:.2g})"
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
            if k.startswith("checks"):
                rt = ""
            else:
                best, med = min(c) / 1e3, statistics.median(c) / 1e3
                rt = f"{task.T / best:.0f}x / {task.T / med:.0f}x"
            print(
                f"  {k:24s} {min(w):9.2f} {statistics.median(w):9.2f} {min(c):9.2f} "
                f"{statistics.median(c):9.2f} {rt:>30s}"
            )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
