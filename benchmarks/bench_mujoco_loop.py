"""Time casroll's law in MuJoCo's loop per control period (issue 24): MuJoCo's steps, the
law, the estimator, and the real-time factor.

    python3 benchmarks/bench_mujoco_loop.py [--T 0.3] [--task centering] [--evaluation both]
        [--arms free|ur5|both]

The loop is :class:`casroll.mujoco.loop.MujocoLoop` as ``casroll mujoco`` runs it (free
effectors or two UR5s from the shipped URDF, 1 kHz, MuJoCo dt 0.1 ms = 10 steps per
period, the EKF on the tactile pads and the effectors' or joints' sensing). The phases
are timed inside the real loop: MuJoCo's ``mj_step`` and the law's call through thin
timing wrappers of the loop's ``mujoco`` module and its ``DirectFunction``; the estimator
as the state source's call (predict + update) plus the tactile pads' sampling after every
MuJoCo step. Wall and CPU time (``time.thread_time``), medians over the control periods.
``--evaluation``: the EKF's (:class:`RollingEKF`): ``compiled`` (generated C, the default
``auto``), ``vm`` (CasADi's virtual machine), or ``both``, interleaved per task (vm,
compiled, true state) on the same loaded machine. The real-time factor is simulated time
/ wall time of the whole loop (with the state reading and the logging of every step).
The UR5 pair's EKF runs in the VM only (its process step is 743 k SX instructions, a
long compile; ``--evaluation`` applies to the free effectors).
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict

import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

import casroll.mujoco.loop as loop_mod
from casroll.arms.scenes import ur5_pair
from casroll.codegen.loader import DirectFunction
from casroll.control.law import Tracker
from casroll.estimator.ekf import RollingEKF
from casroll.model.system import paper_system
from casroll.mujoco.loop import LoopSettings, MujocoLoop
from casroll.mujoco.sensors import EstimatorSource, SensorSettings, TactilePads
from casroll.scenario.tasks import centering_task, grasp_adaptation_task

TIMES: dict[str, list[tuple[float, float]]] = defaultdict(list)


def _timed(name, fn):
    def call(*a, **k):
        w, c = time.perf_counter(), time.thread_time()
        out = fn(*a, **k)
        TIMES[name].append((time.perf_counter() - w, time.thread_time() - c))
        return out

    return call


class _TimedMujoco:
    """The ``mujoco`` module with ``mj_step`` timed."""

    def __init__(self, mj):
        self._mj = mj
        self.mj_step = _timed("mujoco", mj.mj_step)

    def __getattr__(self, name):
        return getattr(self._mj, name)


class _TimedLaw(DirectFunction):
    """The loop's law (its ``call`` is the buffer's trigger, bound per instance)."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self.call = _timed("law", self.call)


def per_period(name: str, n_periods: int, per: int) -> tuple[float, float]:
    """Median over periods of the summed wall and CPU time of ``per`` calls per period."""
    a = np.array(TIMES[name][: n_periods * per]).reshape(n_periods, per, 2).sum(axis=1)
    return float(np.median(a[:, 0])), float(np.median(a[:, 1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--T", type=float, default=0.3, help="simulated seconds per task")
    ap.add_argument("--task", choices=["centering", "grasp_adaptation", "both"], default="both")
    ap.add_argument(
        "--evaluation",
        choices=["auto", "compiled", "vm", "both"],
        default="both",
        help="the EKF's evaluation (both: the VM and compiled, interleaved)",
    )
    ap.add_argument(
        "--arms",
        choices=["free", "ur5", "both"],
        default="both",
        help="free effectors, two UR5s (joint torques), or both (interleaved per task)",
    )
    a = ap.parse_args()
    mj = loop_mod.require_mujoco()
    timed = _TimedMujoco(mj)
    loop_mod.require_mujoco = lambda: timed
    loop_mod.DirectFunction = _TimedLaw
    systems = {}
    if a.arms in ("free", "both"):
        systems["free"] = paper_system()
    if a.arms in ("ur5", "both"):
        systems["UR5"] = ur5_pair()
    tasks = {"centering": centering_task, "grasp_adaptation": grasp_adaptation_task}
    names = list(tasks) if a.task == "both" else [a.task]
    rows = []
    for name, (arms, system) in ((n, s) for n in names for s in systems.items()):
        task = tasks[name](system)
        tracker = Tracker(system, task.output)
        evals = ["vm", "compiled"] if a.evaluation == "both" else [a.evaluation]
        evals = evals if arms == "free" else ["vm"]
        for state in [f"EKF {e}" for e in evals] + ["true state"]:
            TIMES.clear()
            source = None
            if state.startswith("EKF"):
                pads = TactilePads(system, 1e-4, SensorSettings(5e-4, 1e-3, 0))
                ekf = RollingEKF(system, 1e-3, 1e-3, evaluation=state.split()[1])
                est = EstimatorSource(ekf, pads, task.x0)
                source = _Source(_timed("ekf", est.__call__), _timed("pads", est.on_step))
            run = MujocoLoop(tracker, LoopSettings()).run(
                task.x0, task.reference, a.T, state_source=source
            )
            assert run.lost is None, run.lost
            N = run.result.t.size - 1  # periods with MuJoCo steps
            row = {"task": name, "arms": arms, "state": state}
            row["mujoco"] = per_period("mujoco", N, 10)
            row["law"] = per_period("law", N, 1)
            if state.startswith("EKF"):
                ekf = np.array(TIMES["ekf"][1 : N + 1])  # the first call starts the filter
                pads = per_period("pads", N, 10)
                row["estimator"] = (
                    float(np.median(ekf[:, 0])) + pads[0],
                    float(np.median(ekf[:, 1])) + pads[1],
                )
            else:
                row["estimator"] = None
            meta = run.result.meta
            row["period_wall"] = meta["wall_time_s"] / N
            row["period_cpu"] = meta["cpu_time_s"] / N
            row["rtf"] = meta["real_time_factor"]
            rows.append(row)
    print(f"CPU: {cpu_model()}; {os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f}")
    print(
        f"free effectors (the paper's plates) / two UR5s carrying them, {a.T:g} s per run, "
        f"1 kHz, MuJoCo dt 0.1 ms"
    )
    print("per control period, medians, wall / CPU [ms]; rtf = simulated / wall time")
    head = (
        f"{'task':<17}{'arms':<6}{'state':<14}{'MuJoCo 10 steps':>17}{'law':>15}{'estimator':>17}"
        f"{'all (mean)':>17}{'rtf':>8}"
    )
    print(head)
    print("-" * len(head))

    def fmt(v):
        return "-" if v is None else f"{1e3 * v[0]:.3f}/{1e3 * v[1]:.3f}"

    for r in rows:
        print(
            f"{r['task']:<17}{r['arms']:<6}{r['state']:<14}{fmt(r['mujoco']):>17}{fmt(r['law']):>15}"
            f"{fmt(r['estimator']):>17}{fmt((r['period_wall'], r['period_cpu'])):>17}"
            f"{r['rtf']:>8.3f}"
        )
    print(
        "all: the whole period (mean over the run) -- also the state read from MuJoCo (Newton "
        "fit of the charts) and the per-step contact log, in Python"
    )
    if "UR5" in systems:
        print("UR5: the law's joint torques on MuJoCo's motors; the EKF in CasADi's VM")


class _Source:
    """The estimator source with its call and its per-step sampling timed."""

    def __init__(self, call, on_step):
        self._call = call
        self.on_step = on_step

    def __call__(self, k, t, view):
        return self._call(k, t, view)


if __name__ == "__main__":
    main()
