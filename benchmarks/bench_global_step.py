"""The global (quaternion) law and simulator against the roll-pitch-yaw ones, side by side.

One table (one process, interleaved rounds: every round times every row once; median per
call or per step, CPU time beside wall time, the CPU model and the load printed), for the
paper's set-up with free effectors:

* **the law per call**: the RPY paper law in C (``compiled_law(tracker)``: the extension
  entry, the default, and the ``buffer()`` entry); the global law in C (the library
  :class:`~casroll.sim.global_sim.GlobalSimulator` compiles and binds: numpy in and out
  through the ``buffer()`` arrays, and the bare ``buffer()`` trigger), on the SX virtual
  machine, and the numeric Python law; a whole ``GlobalTracker`` call (the tumble
  reference evaluated in Python, then the law in C);
* **the simulator per step**: the RPY ``Simulator.run`` (compiled chunks, law in the loop)
  on the centering task at ``dt = 1 ms``; ``GlobalSimulator.run`` (compiled chunks of the
  step and the law) on the tumble (2 s at ``dt = 1 ms``: 2,000 steps; with no law 0.5 s,
  before the ball, which nothing holds, leaves the plates) with no law, with the
  compiled ``GlobalTracker`` (``squeeze="cone"``) on the tumble's reference (Python per
  sample) and on a held reference (the start's outputs: the reference costs almost
  nothing), and, for reference, the step on the virtual machine (``compiled="no"``);
* the compiled global step alone (the bare ``buffer()`` trigger: RK4, projection,
  forces, residuals, regularity, energy and momenta in one C call);
* ``xdot`` and one RK4 step of both systems on the virtual machine (the formulation's own
  cost, as before);
* the ratios of the issue's speed bound (global / RPY, at most 1.3).

    python3 benchmarks/bench_global_step.py [--rounds 5] [--calls 2000]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import statistics
import time

import casadi as ca
import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

from casroll.codegen import compiled_law
from casroll.control.global_law import GlobalTracker
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.global_system import GlobalSystem
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task
from casroll.sim.global_sim import GlobalSimulator, tumble_motion
from casroll.sim.simulator import Simulator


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
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--calls", type=int, default=2000, help="law calls per round and row")
    args = ap.parse_args()
    n = args.calls
    # ---- the RPY paper law and simulator
    rpy = paper_system(name="bench_rpy")
    tracker = Tracker(rpy, OUTPUT_I)
    task = centering_task(rpy)
    law_ext = compiled_law(tracker)
    law_buf = compiled_law(tracker, entry="buffer")
    assert law_ext.path == "compiled" and law_buf.path == "compiled"
    yd, yd1, yd2 = (np.asarray(a, float).ravel() for a in task.reference.at(0.0))
    pr = np.asarray(Tracker.params(), float)
    xr = np.asarray(task.x0, float)
    rsim = Simulator(tracker, dt=1e-3)
    rsim.run(task.x0, task.reference, task.T)  # builds / loads the compiled loop
    r_steps = round(task.T / 1e-3)
    # ---- the global law and simulator (the tumble with gravity, the "cone" squeeze)
    gsim = GlobalSimulator(paper_system(name="bench_glob"), dt=1e-3, compiled="yes")
    x0, _, ref = tumble_motion(gsim, pitch_rate=math.pi / 2)
    gtr = GlobalTracker(ref.outputs, kp=400.0, kd=40.0, squeeze="cone", fn_min=1.0, mu=0.45)
    T_g = 2.0  # the tumble's whole turn: 2,000 steps at dt = 1 ms, as many as the RPY run
    g_steps = round(T_g / gsim.dt)
    gsim.run(x0, T_g, law=gtr)  # compiles / loads the law and the steps it visits
    r0 = ref.outputs(0.0)
    hold_ref = dataclasses.replace(r0, nu=np.zeros_like(r0.nu), nud=np.zeros_like(r0.nud))
    gtr_c = GlobalTracker(lambda t: hold_ref, kp=400.0, kd=40.0, squeeze="cone", fn_min=1.0,
                          mu=0.45)  # fmt: skip
    gsim.run(x0, T_g, law=gtr_c)
    assert gtr.path == "compiled"
    gvm = GlobalSimulator(paper_system(name="bench_glob"), dt=1e-3, compiled="no")
    gvm.run(x0, 0.02)
    g = gsim.system_for()
    ev = gtr.evaluator(g)
    D = ev.direct  # the DirectFunction behind the bound evaluator
    gyd, gyd1, gyd2 = gtr.reference_inputs(0.3)
    gp = gtr.params
    for b, a in zip(D.in_np, (x0, gyd, gyd1, gyd2, gp), strict=True):
        b[:] = a
    S = gsim.fast_step((0, 0, 0, 0))  # the compiled step, bare trigger on its buffers
    S.in_np[0][:], S.in_np[1][:], S.in_np[2][0] = x0, ev(x0, gyd, gyd1, gyd2, gp)[0], gsim.dt
    gpy = GlobalTracker(ref.outputs, kp=400.0, kd=40.0, squeeze="cone", fn_min=1.0, mu=0.45,
                        evaluation="python")  # fmt: skip
    gvmlaw = gtr.law_function(g)
    # ---- the formulations on the VM
    glob = GlobalSystem.of(rpy)
    rng = np.random.default_rng(0)
    xs = rpy.consistent_state(
        [0, 0, 0.5], [0.1, -0.2, 0.3], [0.03, -0.02, 1.4, 1.5, math.pi / 2],
        [0.01, 0.02, 1.7, -1.6, -math.pi / 2], 0.3 * rng.normal(size=rpy.layout.nnu),
    )  # fmt: skip
    xg, tau0 = glob.from_rpy(rpy, xs), np.zeros(rpy.layout.ntau)
    Fr, Fg = _rk4(rpy), _rk4(glob)

    rows = {
        "law: RPY, C (extension entry)": (lambda: law_ext(xr, yd, yd1, yd2, pr), n, 1),
        "law: RPY, C (buffer entry)": (lambda: law_buf(xr, yd, yd1, yd2, pr), n, 1),
        "law: global, C (buffer, numpy)": (lambda: ev(x0, gyd, gyd1, gyd2, gp), n, 1),
        "law: global, C (bare trigger)": (D.call, n, 1),
        "law: global, SX VM": (lambda: gvmlaw(x0, gyd, gyd1, gyd2, gp), n // 20, 1),
        "law: global, Python": (lambda: gpy.python(0.3, x0, g), n // 20, 1),
        "GlobalTracker call (ref + C)": (lambda: gtr(0.3, x0, g), n // 10, 1),
        "step: global, C (bare trigger)": (S.call, n // 10, 1),
        "sim: RPY Simulator.run": (
            lambda: rsim.run(task.x0, task.reference, task.T), 1, r_steps),
        "sim: global, no law": (lambda: gsim.run(x0, 0.5), 1, 500),
        "sim: global, GlobalTracker": (lambda: gsim.run(x0, T_g, law=gtr), 1, g_steps),
        "sim: global, tracker, held ref.": (lambda: gsim.run(x0, T_g, law=gtr_c), 1, g_steps),
        "sim: global, no law, VM step": (lambda: gvm.run(x0, 0.1), 1, 100),
        "xdot, RPY (VM)": (lambda: rpy.xdot(xs, tau0), n // 20, 1),
        "xdot, global (VM)": (lambda: glob.xdot(xg, tau0), n // 20, 1),
        "RK4 step, RPY (VM)": (lambda: Fr(xs, tau0, 1e-3), n // 20, 1),
        "RK4 step, global (VM)": (lambda: Fg(xg, tau0, 1e-3), n // 20, 1),
    }  # fmt: skip
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in rows}
    load0 = os.getloadavg()[0]
    for _ in range(args.rounds):
        for name, (fn, calls, per) in rows.items():
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(calls):
                fn()
            k = calls * per
            times[name].append(((time.process_time() - c0) / k, (time.perf_counter() - w0) / k))
    med = {k: (statistics.median(a for a, _ in t), statistics.median(b for _, b in t))
           for k, t in times.items()}  # fmt: skip
    print(
        f"CPU: {cpu_model()}; load {load0:.1f} -> {os.getloadavg()[0]:.1f}; "
        f"{args.rounds} interleaved rounds; medians per call (law) or per step (sim)"
    )
    print(f"{'row':34s} {'CPU [us]':>10s} {'wall [us]':>10s}")
    for name, (c, w) in med.items():
        print(f"{name:34s} {c * 1e6:10.2f} {w * 1e6:10.2f}")
    print(f"SX instructions: global law {gvmlaw.n_instructions()}, RPY law "
          f"{tracker.law.n_instructions()}; global step "
          f"{gsim.step_function((0, 0, 0, 0)).n_instructions()} (compiled after "
          f"common-subexpression elimination)")  # fmt: skip
    print("ratios global / RPY (CPU; the bound is 1.3):")
    for label, a, b in (
        ("law in C, numpy in/out (buffer vs extension)", "law: global, C (buffer, numpy)",
         "law: RPY, C (extension entry)"),
        ("law in C, numpy in/out (buffer vs buffer)", "law: global, C (buffer, numpy)",
         "law: RPY, C (buffer entry)"),
        ("simulator per step, no law", "sim: global, no law", "sim: RPY Simulator.run"),
        ("simulator per step, with the law", "sim: global, GlobalTracker",
         "sim: RPY Simulator.run"),
        ("simulator per step, with the law, held reference", "sim: global, tracker, held ref.",
         "sim: RPY Simulator.run"),
    ):  # fmt: skip
        r = med[a][0] / med[b][0]
        print(f"  {label:48s} {r:8.2f}  {'met' if r <= 1.3 else 'NOT met'}")


if __name__ == "__main__":
    main()
