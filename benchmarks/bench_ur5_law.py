"""The two-UR5 law from Python: adam's rigid-body terms against casroll's chain recursions.

One process, interleaved rounds (every round times both rows), CPU time beside wall time,
the CPU model and load printed. Both rows are ``compiled_law(tracker)`` (the extension
entry) of ``Tracker(scenes.ur5_pair(), OUTPUT_I)`` at the centering task's first state:

* ``adam (before)``: FK and Jacobian from adam, ``J' theta'`` by differentiating the
  Jacobian, the inverse dynamics as adam's ``M theta'' + h`` -- the arm as it was;
* ``chain recursions`` (the default): :mod:`casroll.arms.rnea` -- FK, Jacobian and
  ``J' theta'`` by one outward recursion, the inverse dynamics by recursive Newton-Euler.

Also the SX instructions of each law and the largest difference of their torques.

    python3 benchmarks/bench_ur5_law.py [--rounds 11]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from functools import cached_property

import casadi as ca
import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

from casroll import scenes
from casroll.arms import urdf as urdf_module
from casroll.codegen import compiled_law
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.layout import TWIST
from casroll.scenario.tasks import centering_task

Arm = urdf_module.URDFArm


def _adam_inverse_dynamics(self, theta, thetad, thetadd, gravity):
    return self.mass_matrix(theta) @ thetadd + self.bias_function(gravity)(theta, thetad)[0]


def _adam_fns(self) -> dict:
    """The arm's FK, Jacobian and M as adam gives them (the former ``URDFArm._fns``)."""
    m = self._model((0.0, 0.0, 0.0))
    th, H = ca.SX.sym("theta", self.n), ca.SX.eye(4)
    frame = self._chain["frame"]
    T = m.forward_kinematics_fun(frame)(H, th)
    J = m.jacobian_fun(frame)(H, th)[:, 6:]
    M = m.mass_matrix_fun()(H, th)[6:, 6:]
    RB, pB = ca.DM(self._kindyn[1]), ca.DM(self.base_position)
    Jw = ca.vertcat(RB @ J[TWIST["v"], :], RB @ J[TWIST["w"], :])
    return {
        "fk": ca.Function(f"{self.name}_fk", [th], [pB + RB @ T[0:3, 3], RB @ T[0:3, 0:3]]),
        "jacobian": ca.Function(f"{self.name}_jacobian", [th], [Jw]),
        "M": ca.Function(f"{self.name}_mass_matrix", [th], [M]),
        "total_mass": m.get_total_mass(),
    }


def _law(adam: bool):
    saved = {k: Arm.__dict__[k] for k in ("inverse_dynamics", "twist_rate", "_fns")}
    try:
        if adam:
            Arm.inverse_dynamics = _adam_inverse_dynamics
            del Arm.twist_rate  # the law then differentiates the Jacobian
            fns = cached_property(_adam_fns)
            fns.__set_name__(Arm, "_fns")
            Arm._fns = fns
        system = scenes.ur5_pair()
        tracker = Tracker(system, OUTPUT_I)
        law = compiled_law(tracker, "compiled")
        n_instr = tracker.law.n_instructions()
    finally:
        for k, v in saved.items():
            setattr(Arm, k, v)
    task = centering_task(system)
    return law, (task.x0, *task.reference.at(0.0), tracker.params()), n_instr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=11)
    ap.add_argument("--calls", type=int, default=5000)
    a = ap.parse_args()
    rows = {"adam (before)": _law(True), "chain recursions": _law(False)}
    (la, aa, _), (lb, _, _) = rows.values()
    ta, tb = la(*aa)[0], lb(*aa)[0]
    wall = {k: [] for k in rows}
    cpu = {k: [] for k in rows}
    for _ in range(a.rounds):
        for k, (law, _, _) in rows.items():
            args = aa
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(a.calls):
                law(*args)
            wall[k].append((time.perf_counter() - t0) / a.calls * 1e6)
            cpu[k].append((time.process_time() - c0) / a.calls * 1e6)
    load = os.getloadavg()[0]
    print(f"CPU: {cpu_model()}; load {load:.1f}; {a.rounds} interleaved rounds; us per call")
    cols = ("SX instr", "wall best", "wall med", "CPU best", "CPU med")
    print(f"{'law':18s} " + " ".join(f"{c:>9s}" for c in cols))
    for k, (_, _, n) in rows.items():
        w, c = wall[k], cpu[k]
        print(
            f"{k:18s} {n:9d} {min(w):9.3f} {statistics.median(w):9.3f} "
            f"{min(c):9.3f} {statistics.median(c):9.3f}"
        )
    rel = np.max(np.abs(ta - tb)) / np.max(np.abs(ta))
    print(f"torques: largest difference {rel:.1e} of the largest torque (the same state)")


if __name__ == "__main__":
    main()
