"""The global (quaternion) system's step against the roll-pitch-yaw system's, side by side.

One table (interleaved rounds: every round times every row once; median per call, CPU
time beside wall time, the CPU model printed), for the paper's set-up with free effectors:

* ``xdot``: the state derivative on CasADi's virtual machine, RPY and global;
* ``RK4 step``: one classical RK4 step as one SX Function (four ``xdot`` inlined);
* ``GlobalSimulator step``: a whole step of the global simulator (law, RK4, projection,
  chart test, residual check), from a 0.4 s run of the tumble demonstration.

    python3 benchmarks/bench_global_step.py [--rounds 7] [--calls 200]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import casadi as ca
import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

from casroll.model.global_system import GlobalSystem
from casroll.model.system import paper_system
from casroll.sim.global_sim import GlobalSimulator, tumble_motion


def _rk4(system) -> ca.Function:
    L = system.layout
    x, tau, h = ca.SX.sym("x", L.nx), ca.SX.sym("tau", L.ntau), ca.SX.sym("h")
    k1 = system.xdot(x, tau)
    k2 = system.xdot(x + h / 2 * k1, tau)
    k3 = system.xdot(x + h / 2 * k2, tau)
    k4 = system.xdot(x + h * k3, tau)
    return ca.Function("rk4", [x, tau, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=200)
    args = ap.parse_args()
    rpy = paper_system(name="bench_rpy")
    glob = GlobalSystem.of(rpy)
    rng = np.random.default_rng(0)
    x = rpy.consistent_state(
        [0, 0, 0.5], [0.1, -0.2, 0.3], [0.03, -0.02, 1.4, 1.5, math.pi / 2],
        [0.01, 0.02, 1.7, -1.6, -math.pi / 2], 0.3 * rng.normal(size=rpy.layout.nnu),
    )  # fmt: skip
    xg, tau = glob.from_rpy(rpy, x), np.zeros(rpy.layout.ntau)
    Fr, Fg = _rk4(rpy), _rk4(glob)
    sim = GlobalSimulator(paper_system(gravity=(0.0, 0.0, 0.0), name="bench_free"), dt=4e-3)
    x0, law, _ = tumble_motion(sim)
    sim.run(x0, 0.1, law=law)  # builds the chart assignments the run visits
    steps = round(0.4 / sim.dt)
    rows = {
        "xdot, RPY": (lambda: rpy.xdot(x, tau), args.calls),
        "xdot, global": (lambda: glob.xdot(xg, tau), args.calls),
        "RK4 step, RPY": (lambda: Fr(x, tau, 1e-3), args.calls),
        "RK4 step, global": (lambda: Fg(xg, tau, 1e-3), args.calls),
        "GlobalSimulator step": (lambda: sim.run(x0, 0.4, law=law), 1),
    }
    per = {"GlobalSimulator step": steps}
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in rows}
    for _ in range(args.rounds):
        for name, (fn, n) in rows.items():
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(n):
                fn()
            k = n * per.get(name, 1)
            times[name].append(((time.process_time() - c0) / k, (time.perf_counter() - w0) / k))
    print(f"CPU: {cpu_model()}; {args.rounds} interleaved rounds; medians per call")
    print(f"{'row':24s} {'CPU [us]':>10s} {'wall [us]':>10s} {'SX instr.':>10s}")
    instr = {
        "xdot, RPY": rpy.xdot.n_instructions(),
        "xdot, global": glob.xdot.n_instructions(),
        "RK4 step, RPY": Fr.n_instructions(),
        "RK4 step, global": Fg.n_instructions(),
    }
    for name, t in times.items():
        cpu = statistics.median(a for a, _ in t) * 1e6
        wall = statistics.median(b for _, b in t) * 1e6
        print(f"{name:24s} {cpu:10.1f} {wall:10.1f} {instr.get(name, ''):>10}")


if __name__ == "__main__":
    main()
