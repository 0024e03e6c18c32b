"""Benchmark of the generated code (issues 5 and 12): prints one table of one run.

    python3 benchmarks/bench_codegen.py [--quick]

Side by side, the SX virtual machine and the compiled path of: the control law per call
(from Python through a casadi call and through ``Function.buffer()``; the compiled law
also in a tight C loop at the default flags and with FMA contraction), the 3 s centering
task (1 kHz) through ``Simulator.run`` with the continuous law and with sampled-data
control at 1 kHz, the rollouts alone (no checks; the sampled-data one also with the
previous plant, its twist rates by forward-mode AD), and the builds (the simulator's cold
build in an empty cache, its warm load, the controller's ``codegen.build``). Everything
is built in a temporary cache (the user's cache and the repository are not touched).
Times are the best of several repeats on a machine that may be shared: the C loop also
reports CPU time. BLAS/OpenMP threads are pinned to 1 unless set.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import casadi as ca
import numpy as np

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "c"


def best_time(fn, n: int, repeats: int = 5) -> float:
    """Best mean seconds per call of ``fn`` over ``repeats`` runs of ``n`` calls."""
    return best_times(fn, n, repeats)[0]


def best_times(fn, n: int, repeats: int = 5) -> tuple[float, float]:
    """Best mean wall and CPU seconds per call (the CPU time of a shared machine is the
    better estimate of a quiet one's wall time)."""
    fn()
    wall = cpu = float("inf")
    for _ in range(repeats):
        tic, cpu0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            fn()
        wall = min(wall, (time.perf_counter() - tic) / n)
        cpu = min(cpu, (time.process_time() - cpu0) / n)
    return wall, cpu


def c_numbers(out: str) -> dict[str, float]:
    vals = {}
    for line in out.splitlines():
        key, _, rest = line.partition(":")
        m = re.match(r"\s*([-+0-9.eE]+)", rest)
        if m:
            vals[key.strip()] = float(m.group(1))
    return vals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, no reference law")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="casroll-bench-"))
    os.environ["CASROLL_CACHE"] = str(work / "cache")  # before casroll reads it
    logging.basicConfig(level=logging.WARNING)

    from casroll import codegen
    from casroll.control.law import OUTPUT_I, Tracker, least_bad_squeeze
    from casroll.scenario.tasks import centering_task
    from casroll.sim.simulator import Simulator, reference_layout

    reps = 2 if args.quick else 5
    rows: list[tuple[str, str, str, str]] = []  # what, SX VM, compiled, note

    def us(t):
        return f"{1e6 * t:.2f} us"

    tracker = codegen.default_tracker()
    task = centering_task(tracker.system)
    p = tracker.params()
    r = task.reference.sample([0.0])[:, 0]
    iy, iyd, iydd = reference_layout(tracker.layout)
    law_args = [task.x0, r[iy], r[iyd], r[iydd], p]
    T = task.T

    # ------------------------------------------------------------ builds (cold first)
    tic = time.perf_counter()
    sim = Simulator(tracker, compiled=True)
    _ = sim._rollout_call
    cold_sim = time.perf_counter() - tic
    tic = time.perf_counter()
    warm = Simulator(codegen.default_tracker(), compiled=True)
    _ = warm._rollout_call
    warm_sim = time.perf_counter() - tic
    assert warm._compiled[0].cache_hit and not sim._compiled[0].cache_hit
    tic = time.perf_counter()
    zoh = Simulator(tracker, compiled=True, control_rate=1000.0)
    _ = zoh._rollout_call
    cold_zoh = time.perf_counter() - tic
    tic = time.perf_counter()
    cm = codegen.build(tracker, work / "paper_outI")
    cold_model = time.perf_counter() - tic
    tic = time.perf_counter()
    assert codegen.build(tracker, work / "paper_outI").cache_hit
    warm_model = time.perf_counter() - tic
    vm = Simulator(tracker, compiled=False)
    vm_zoh = Simulator(tracker, compiled=False, control_rate=1000.0)

    # ------------------------------------------------------------ the law per call
    ext = cm.external("law")
    fast, vm_fast = cm.fast("law"), codegen.DirectFunction(tracker.law)
    for f in (fast, vm_fast):
        for buf, a in zip(f.in_np, law_args, strict=True):
            buf[:] = a
    rows.append(
        (
            "law: casadi call from Python",
            us(best_time(lambda: tracker.law(*law_args), 200, reps)),
            us(best_time(lambda: ext(*law_args), 1000, reps)),
            "SX VM vs casadi.external",
        )
    )
    rows.append(
        (
            "law: Function.buffer() call",
            us(best_time(vm_fast.call, 2000, reps)),
            us(best_time(fast.call, 50000, reps)),
            "preallocated numpy buffers",
        )
    )
    if not args.quick:
        ref = Tracker(tracker.system, OUTPUT_I, lean=False)
        rows.append(
            (
                "law: reference formulation, casadi call",
                us(best_time(lambda: ref.law(*law_args), 50, reps)),
                "",
                f"{ref.law.n_instructions()} SX instructions",
            )
        )
    inp = work / "centering.txt"
    inp.write_text(codegen.example_input(task.x0, p, task.reference, codegen.DEFAULT_DT))
    c_rollout = {}
    flag_sets = [
        ("default flags", codegen.DEFAULT_FLAGS["control"]),
        ("FMA (-ffp-contract=fast)", codegen.DEFAULT_FLAGS["control"].replace("off", "fast")),
    ]
    for label, flags in flag_sets:
        build = work / ("c_" + re.sub(r"\W+", "_", label))
        subprocess.run(
            ["make", "-s", "-C", str(EXAMPLE), f"BUILD={build}", f"CFLAGS={flags}", "all"],
            check=True,
            capture_output=True,
        )
        best = None
        for _ in range(3):
            out = subprocess.run(
                [str(build / "bench_law"), str(inp), "300000"],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            v = c_numbers(out)
            best = v if best is None or v["cpu_ns_per_call"] < best["cpu_ns_per_call"] else best
        rows.append(
            (
                f"law: tight C loop, {label}",
                "",
                f"{best['cpu_ns_per_call'] / 1e3:.2f} us",
                f"CPU time (wall {best['wall_ns_per_call'] / 1e3:.2f} us)",
            )
        )
        demo = subprocess.run(
            [str(build / "controller_demo"), str(inp)], check=True, capture_output=True, text=True
        ).stdout
        c_rollout[label] = c_numbers(demo)["rollout_wall_s"]

    # ------------------------------------------------------------ the 3 s closed loop
    def run_time(s: Simulator) -> tuple[float, float]:
        return best_times(lambda: s.run(task.x0, task.reference, T, every=10), 1, reps)

    def ms_rt(t) -> str:
        if isinstance(t, tuple):  # (wall, cpu)
            return (
                f"{1e3 * t[0]:.1f} ms ({T / t[0]:.0f}x), CPU {1e3 * t[1]:.1f} ms ({T / t[1]:.0f}x)"
            )
        return f"{1e3 * t:.1f} ms ({T / t:.0f}x)"

    rows.append(
        (
            "3 s centering: Simulator.run, continuous law",
            ms_rt(run_time(vm)),
            ms_rt(run_time(sim)),
            "RK4 1 ms, every state checked, warm cache",
        )
    )
    rows.append(
        (
            "3 s centering: Simulator.run, 1 kHz sampled data",
            ms_rt(run_time(vm_zoh)),
            ms_rt(run_time(zoh)),
            "law once per period, RK4 plant",
        )
    )

    def rollout_go(s: Simulator, stages, roll=None):
        """One 3 s rollout alone: the chunk calls with the references sampled before."""
        h, n = s.spec.step, s.chunk
        calls = []
        x = task.x0
        for k in range(0, int(round(T / h)), n):
            t = (k + np.arange(n)) * h
            calls.append([task.reference.sample(t + c * h) for c in stages])
        roll = roll or s._rollout_call

        def go():
            for R in calls:
                roll(x, *R, p)

        return go

    def interleaved(gos, repeats) -> list[tuple[float, float]]:
        """Best wall and CPU time of each of ``gos``, timed in turn in every repeat (the
        variants see the same load)."""
        for go in gos:
            go()
        best = [(float("inf"), float("inf")) for _ in gos]
        for _ in range(repeats):
            for i, go in enumerate(gos):
                tic, cpu0 = time.perf_counter(), time.process_time()
                go()
                wall, cpu = time.perf_counter() - tic, time.process_time() - cpu0
                best[i] = (min(best[i][0], wall), min(best[i][1], cpu))
        return best

    # The compiled rollouts, interleaved with the same rollouts built with the previous
    # flags (-O2, the controller's) and, for sampled data, with the previous plant (the
    # effectors' twist rates by forward-mode AD, a 10 x 10 Cholesky in RPY rates).
    from casroll.codegen.functions import forward_dynamics
    from casroll.codegen.simulation import ROLLOUT_FLAGS, SIM_FLAGS, simulator_library

    old_flags = {**SIM_FLAGS, "rollout": codegen.DEFAULT_FLAGS["control"]}

    def rollout_of(spec, **kw):
        lib, names = simulator_library(tracker, None, spec, **kw)
        f = codegen.DirectFunction(lib.external(names["rollout"]))
        return lambda *a: f.matrices(*a)[0]

    c3, c1 = (0, 0.5, 1), (0,)
    many = 4 * reps
    cont = interleaved(
        [rollout_go(sim, c3), rollout_go(sim, c3, rollout_of(sim.spec, flags=old_flags))], many
    )
    samp = interleaved(
        [
            rollout_go(zoh, c1),
            rollout_go(zoh, c1, rollout_of(zoh.spec, flags=old_flags)),
            rollout_go(zoh, c1, rollout_of(zoh.spec, twist_rates="ad")),
        ],
        many,
    )
    note = "30 chunk calls, references sampled before"
    rows.append(
        (
            "3 s rollout alone, continuous law",
            ms_rt(best_times(rollout_go(vm, c3), 1, reps)),
            ms_rt(cont[0]),
            note,
        )
    )
    rows.append(
        (
            "3 s rollout alone, 1 kHz sampled data",
            ms_rt(best_times(rollout_go(vm_zoh, c1), 1, reps)),
            ms_rt(samp[0]),
            note,
        )
    )
    flags_note = (
        f"before: {codegen.DEFAULT_FLAGS['control'].split()[0]}; rows above "
        f"{ROLLOUT_FLAGS.split()[0]} {ROLLOUT_FLAGS.split()[1]}; interleaved"
    )
    rows.append(("3 s rollout alone, continuous law, -O2", "", ms_rt(cont[1]), flags_note))
    rows.append(("3 s rollout alone, 1 kHz sampled data, -O2", "", ms_rt(samp[1]), flags_note))
    n_new = forward_dynamics(tracker.system).n_instructions()
    n_old = forward_dynamics(tracker.system, "ad").n_instructions()
    rows.append(
        (
            "3 s rollout alone, 1 kHz sampled data, previous plant",
            "",
            ms_rt(samp[2]),
            f"plant {n_old} SX instructions (twist rates by AD), rows above {n_new}; interleaved",
        )
    )
    for label, s in c_rollout.items():
        rows.append((f"3 s rollout, C program, {label}", "", ms_rt(s), "examples/c main.c"))

    # ------------------------------------------------------------ builds and sizes
    L = tracker.lean_terms
    core = ca.Function("core", L.ins, ca.cse([L.tau_a, L.t_s, L.lam_a, L.s_feas]))
    rows += [
        ("build: simulator, cold (empty cache)", "", f"{cold_sim:.1f} s", "generate + compile"),
        ("build: simulator, warm (new Simulator)", "", f"{warm_sim:.2f} s", "hash + load"),
        ("build: sampled-data simulator, cold", "", f"{cold_zoh:.1f} s", ""),
        ("build: codegen.build(), cold / warm", "", f"{cold_model:.1f} / {warm_model:.2f} s", ""),
        (
            "instructions: lean law / compiled core / fallback",
            "",
            f"{tracker.law.n_instructions()} / {core.n_instructions()} / "
            f"{least_bad_squeeze().n_instructions()}",
            "fallback only if cone_ok = 0",
        ),
    ]

    w = [max(len(r[i]) for r in rows) for i in range(3)]
    print(f"{'what':{w[0]}s}  {'SX VM':>{w[1]}s}  {'compiled':>{w[2]}s}  note")
    print("-" * (sum(w) + 40))
    for a, b, c, d in rows:
        print(f"{a:{w[0]}s}  {b:>{w[1]}s}  {c:>{w[2]}s}  {d}")
    print(
        f"\n(cache {work}; casadi {ca.__version__}, {sys.platform}, {os.cpu_count()} CPUs,"
        f" load average {os.getloadavg()[0]:.1f})"
    )


if __name__ == "__main__":
    main()
