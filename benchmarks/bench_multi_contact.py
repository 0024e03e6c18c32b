"""The K-contact system and internal-force distribution against today's two-contact ones.

One table (interleaved rounds: every round times every row once; median per call, CPU time
beside wall time, the CPU model printed):

* ``xdot``: the state derivative on CasADi's virtual machine for the paper's pair
  (``TwoArmSystem`` and the same as a ``MultiContactSystem``), two plates and a table
  under the ball, three fingertips on it;
* ``distribution``: today's squeeze (``casroll.control.squeeze``, the SX virtual machine)
  and :class:`~casroll.control.multi_force.InternalForceQP` (numpy and qpOASES) for K = 2
  and K = 3, with the inscribed pyramid and the exact cone; the K = 3 distribution as one
  Function (:func:`~casroll.control.multi_force.distribution_function`, qrqp) on the
  virtual machine and compiled to C.

    python3 benchmarks/bench_multi_contact.py [--rounds 7] [--calls 200]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_multi_contact as k3

from casroll.codegen import compile_functions
from casroll.control.multi_force import InternalForceQP, distribution_function, wrench_forces
from casroll.control.squeeze import internal_basis, internal_force
from casroll.model.multi import ContactSpec, MultiContactSystem
from casroll.model.system import paper_system


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=200)
    args = ap.parse_args()
    ps = paper_system(name="bench_pair")
    specs = (ContactSpec(ps.effector1, ps.arm1), ContactSpec(ps.effector2, ps.arm2))
    ms = MultiContactSystem(ps.obj, ps.obj_body, specs, ps.gravity, name="bench_pair")
    x2 = ps.consistent_state(
        [0, 0, 0.5],
        [0.1, -0.2, 0.3],
        [0.03, -0.02, 1.4, 1.5, math.pi / 2],
        [0.01, 0.02, 1.7, -1.6, -math.pi / 2],
    )
    table, td, te = k3._table_system()
    fingers, fd, fe = k3._finger_system()
    xt, xf = k3._state(table, td, te), k3._state(fingers, fd, fe)
    e_s, e_t = internal_basis(ps)
    l0, fmin, mu = ca.SX.sym("l0", 8), ca.SX.sym("fn_min"), ca.SX.sym("mu")
    out = internal_force(l0, e_s, e_t, fmin, mu)
    today = ca.Function("today", [ps.sym.x, l0, fmin, mu], [out["lam_a"] + out["s_sq"] * e_s])
    w = np.r_[0.5, -0.3, 19.62, 0.01, -0.02, 0.0]
    G2, Gf = np.array(ms.grasp_map(x2)), np.array(fingers.grasp_map(xf))
    lam2, lamf = wrench_forces(G2, w), wrench_forces(Gf, w)
    qp = {(K, c): InternalForceQP(K, 8, c) for K in (2, 3) for c in ("inner", "exact")}
    Fd = distribution_function(fingers, solver="qrqp")
    Fc = compile_functions([Fd], "bench_multi_force").external(Fd.name())
    Fdq = distribution_function(fingers, solver="daqp")
    muf = np.array(fingers.mu)
    rows = {
        "xdot  TwoArmSystem (K = 2)": lambda: ps.xdot(x2, np.zeros(12)),
        "xdot  MultiContactSystem (K = 2)": lambda: ms.xdot(x2, np.zeros(12)),
        "xdot  plates + table (K = 3)": lambda: table.xdot(xt, np.zeros(12)),
        "xdot  three fingertips (K = 3)": lambda: fingers.xdot(xf, np.zeros(18)),
        "distribution  squeeze.py (K = 2, SX VM)": lambda: today(x2, lam2, 1.0, 0.4),
        "distribution  QP inner (K = 2)": lambda: qp[2, "inner"].solve(G2, lam2, 1.0, 0.4),
        "distribution  QP exact (K = 2)": lambda: qp[2, "exact"].solve(G2, lam2, 1.0, 0.4),
        "distribution  QP inner (K = 3 fingers)": lambda: qp[3, "inner"].solve(Gf, lamf, 1.0, 0.5),
        "distribution  QP exact (K = 3 fingers)": lambda: qp[3, "exact"].solve(Gf, lamf, 1.0, 0.5),
        "distribution  Function qrqp VM (K = 3)": lambda: Fd(xf, w, 1.0, muf),
        "distribution  Function qrqp C (K = 3)": lambda: Fc(xf, w, 1.0, muf),
        "distribution  Function daqp VM (K = 3)": lambda: Fdq(xf, w, 1.0, muf),
    }
    for f in rows.values():  # build and warm
        f()
    times = {k: ([], []) for k in rows}
    for _ in range(args.rounds):
        for k, f in rows.items():
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(args.calls):
                f()
            times[k][0].append((time.process_time() - c0) / args.calls)
            times[k][1].append((time.perf_counter() - w0) / args.calls)
    print(f"CPU: {cpu_model()}; {args.rounds} interleaved rounds of {args.calls} calls")
    print(f"{'':44s} {'CPU [us]':>10s} {'wall [us]':>10s}")
    for k, (c, wl) in times.items():
        print(f"{k:44s} {1e6 * statistics.median(c):10.1f} {1e6 * statistics.median(wl):10.1f}")


if __name__ == "__main__":
    main()
