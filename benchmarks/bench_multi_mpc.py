"""The K-contact MPC's cost per control period (three fingertips, K = 3), one table.

Interleaved rounds (every round times every row once; median per call, CPU time beside
wall time, the CPU model printed) at measured states of the robustness scenario (the MPC's
own episode, 0.3 s, seed 1):

* the K-contact law's C call (``Function.buffer()``), as the plain law's period uses it;
* the MPC's compiled period: the C call alone (buffers filled) and all in from Python
  (:meth:`casroll.mpc.multi.MultiMpcController.period`: the reference window, the call);
* the MPC's period on the Python path (CasADi's virtual machine, daqp through ``conic``).

Also printed: the compiled period against the same MX Function on CasADi's virtual machine
(largest difference of the inputs ``tau`` over the states).

    python3 benchmarks/bench_multi_mpc.py [--rounds 5] [--calls 40]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

from casroll.mpc.multi import _window
from casroll.mpc.multi_plant import MultiTruePlant, run_multi_episode
from casroll.mpc.plant import MeasurementNoise, Push
from casroll.scenario.multi_robust import MultiScenario, make_controller


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--calls", type=int, default=40)
    args = ap.parse_args()
    scn = MultiScenario(T=0.3, push_start=0.1)
    model, true = scn.tasks()
    plant = MultiTruePlant(model.system, scn.period, scn.substeps, body=true.system.obj_body)
    mpc = make_controller(scn, model, "mpc")
    law = make_controller(scn, model, "law")
    noise = MeasurementNoise(scn.noise_contact, scn.noise_position, scn.noise_angle, seed=1)
    push = Push(tuple(scn.push), scn.push_start, scn.push_duration)
    ep = run_multi_episode(mpc, plant, true.x0, scn.T, push=push, noise=noise)
    idx = np.linspace(0, ep.t.size - 2, 12).astype(int)
    states = [(float(ep.t[i]), ep.x_measured[i]) for i in idx]
    law.reset()
    lf = law._fns[law.tracker.law.name()]
    step = mpc._step
    qp = mpc.qp
    mpc.integral.reset()  # the periods below at xi = 0 (as the rows' inputs)
    xi = mpc.integral.xi
    # C against the virtual machine
    err = 0.0
    for t, x in states:
        R = _window(mpc.reference, t, mpc._times)
        vm = np.array(qp.step(x, R, xi, mpc._w_ref)[0], float).ravel()
        c = mpc.period(t, x)["tau"]
        err = max(err, float(np.max(np.abs(vm - c))))
    inputs = []
    for t, x in states:
        R = _window(mpc.reference, t, mpc._times)
        inputs.append((t, x, R, [np.array(v).ravel() for v in model.reference(t)]))

    def law_call(k):
        _, x, _, r = inputs[k % len(inputs)]
        lf(x, r[0], r[1], r[2], model.params)

    def c_alone(k):
        _, x, R, _ = inputs[k % len(inputs)]
        for buf, a in zip(step.in_np, (x, R, xi, mpc._w_ref), strict=True):
            buf[:] = np.ravel(a, order="F")
        step.call()

    def all_in(k):
        t, x, _, _ = inputs[k % len(inputs)]
        mpc.period(t, x)

    def python(k):
        _, x, R, _ = inputs[k % len(inputs)]
        qp.solve_python(x, R, xi, mpc._w_ref)

    rows = [
        ("K-contact law, C call", law_call, args.calls),
        ("MPC period, compiled: the C call alone", c_alone, args.calls),
        ("MPC period, compiled: all in from Python", all_in, args.calls),
        ("MPC period, Python path (virtual machine)", python, max(4, args.calls // 8)),
    ]
    cpu = {r[0]: [] for r in rows}
    wall = {r[0]: [] for r in rows}
    for _ in range(args.rounds):
        for label, fn, n in rows:
            fn(0)
            c0, w0 = time.process_time(), time.perf_counter()
            for k in range(n):
                fn(k)
            cpu[label].append((time.process_time() - c0) / n)
            wall[label].append((time.perf_counter() - w0) / n)
    load = os.getloadavg()[0]
    print(
        f"CPU: {cpu_model()}; {os.cpu_count()} cores (shared), load {load:.1f}; "
        f"{args.rounds} rounds; N = {qp.N}, {qp.n_var} variables, {qp.n_con} rows"
    )
    print("| call | CPU [ms] | wall [ms] |")
    print("|---|---|---|")
    for label, _, _ in rows:
        print(
            f"| {label} | {1e3 * statistics.median(cpu[label]):.3f} | "
            f"{1e3 * statistics.median(wall[label]):.3f} |"
        )
    print(f"compiled period - virtual machine (tau, {len(states)} states): {err:.2e}")


if __name__ == "__main__":
    main()
