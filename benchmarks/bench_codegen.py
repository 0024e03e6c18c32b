"""Benchmark of the generated controller (issue #5): prints one table.

    python3 benchmarks/bench_codegen.py [--quick]

Rows: the control law per call on every path (SX virtual machine called from Python, an
MX wrapper, ``casadi.external``, the ``buffer()`` call, a tight C loop), the law's
instruction counts, the 3 s closed-loop simulation of the centering task (RK4 at 1 kHz) on
each path with its real-time factor, and cold/warm build times. Everything is built in a
temporary directory (the repository is not written). Wall times are the best of several
repeats; the C loop also reports CPU time (the machine may be shared).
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

import casadi as ca
import numpy as np

from casroll import codegen
from casroll.control import OUTPUT_I, Tracker, least_bad_squeeze
from casroll.simulate import Simulator, reference_layout
from casroll.tasks import centering_task

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "c"


def best_time(fn, n: int, repeats: int = 5) -> float:
    """Best mean seconds per call of ``fn`` over ``repeats`` runs of ``n`` calls."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        tic = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - tic) / n)
    return best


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
    ap.add_argument("--quick", action="store_true", help="skip the slow reference simulation")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    work = Path(tempfile.mkdtemp(prefix="casroll-bench-"))
    rows: list[tuple[str, str, str]] = []

    # ---------------------------------------------------------------- builds
    tic = time.perf_counter()
    cm = codegen.build(codegen.default_tracker(), work / "paper_outI")
    cold = time.perf_counter() - tic
    tic = time.perf_counter()
    warm_cm = codegen.build(codegen.default_tracker(), work / "paper_outI")
    warm = time.perf_counter() - tic
    assert warm_cm.cache_hit and not cm.cache_hit

    tracker = codegen.default_tracker()
    ref = Tracker(tracker.system, OUTPUT_I, lean=False)
    task = centering_task(tracker.system)
    p = tracker.params()
    r = task.reference.sample([0.0])[:, 0]
    iy, iyd, iydd = reference_layout(tracker.layout)
    law_args = [task.x0, r[iy], r[iyd], r[iydd], p]

    # ---------------------------------------------------------------- the law per call
    mx_in = [ca.MX.sym(n, a.size) for n, a in zip("abcde", law_args, strict=True)]
    mx_law = ca.Function("mx_law", mx_in, tracker.law(*mx_in))
    ext = cm.external("law")
    direct = cm.fast("law")
    for buf, a in zip(direct.in_np, law_args, strict=True):
        buf[:] = a
    law_us = {
        "SX VM, reference formulation": best_time(lambda: ref.law(*law_args), 50),
        "SX VM, lean formulation": best_time(lambda: tracker.law(*law_args), 200),
        "MX wrapper of the lean SX law": best_time(lambda: mx_law(*law_args), 200),
        "casadi.external (generated C)": best_time(lambda: ext(*law_args), 1000),
        "buffer(), numpy in/out (fn(*args))": best_time(lambda: direct(*law_args), 20000),
        "buffer(), call() on the buffers": best_time(direct.call, 50000),
    }
    for name, t in law_us.items():
        rows.append(("law: " + name, f"{1e6 * t:.2f} us/call", ""))

    inp = work / "centering.txt"
    inp.write_text(codegen.example_input(task.x0, p, task.reference, codegen.DEFAULT_DT))
    c_results = {}
    for label, flags in (
        ("default flags", codegen.DEFAULT_FLAGS["control"]),
        (
            "-march=native with FMA",
            codegen.DEFAULT_FLAGS["control"].replace("-ffp-contract=off", ""),
        ),
    ):
        build = work / ("c_" + re.sub(r"\W+", "_", label))
        subprocess.run(
            ["make", "-s", "-C", str(EXAMPLE), f"BUILD={build}", f"CFLAGS={flags}", "all"],
            check=True,
            capture_output=True,
        )
        out = subprocess.run(
            [str(build / "bench_law"), str(inp), "300000"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        v = c_numbers(out)
        rows.append(
            (
                f"law: tight C loop, {label}",
                f"{v['wall_ns_per_call'] / 1e3:.2f} us/call",
                f"cpu {v['cpu_ns_per_call']:.0f} ns",
            )
        )
        demo = subprocess.run(
            [str(build / "controller_demo"), str(inp)], check=True, capture_output=True, text=True
        ).stdout
        c_results[label] = c_numbers(demo)["rollout_wall_s"]

    L = tracker.lean_terms
    core = ca.Function("core", L.ins, ca.cse([L.tau_a, L.t_s, L.lam_a, L.s_feas]))
    rows += [
        ("instructions: reference law (SX)", f"{ref.law.n_instructions()}", ""),
        ("instructions: lean law (SX)", f"{tracker.law.n_instructions()}", "incl. fallback"),
        ("instructions: compiled law core (cse)", f"{core.n_instructions()}", "always run"),
        (
            "instructions: least-bad squeeze",
            f"{least_bad_squeeze().n_instructions()}",
            "if cone_ok=0",
        ),
    ]

    # ---------------------------------------------------------------- 3 s closed loop
    T, dt = task.T, codegen.DEFAULT_DT
    N = int(round(T / dt))

    def sim_row(name: str, seconds: float, note: str = "") -> None:
        rows.append(
            (
                f"3 s closed loop: {name}",
                f"{seconds * 1e3:.1f} ms",
                f"{T / seconds:.0f}x real time {note}".strip(),
            )
        )

    sims = [("Python Simulator, SX VM, lean law", tracker)]
    if not args.quick:
        sims.insert(0, ("Python Simulator, SX VM, reference law", ref))
    for name, tr in sims:
        sim = Simulator(tr, dt=dt)
        _ = sim.rollout
        tic = time.perf_counter()
        sim.run(task.x0, task.reference, T, every=10)
        sim_row(name, time.perf_counter() - tic)
    t = np.arange(N) * dt
    R = [task.reference.sample(t), task.reference.sample(t + dt / 2), task.reference.sample(t + dt)]
    roll = cm.fast("rollout")
    roll(task.x0, *R, p)
    cpu = time.process_time()
    wall_best = best_time(roll.call, 1, 5)
    rows_cpu = (time.process_time() - cpu) / 6
    sim_row("compiled rollout, buffer()", wall_best, f"(cpu {rows_cpu * 1e3:.1f} ms)")
    ext_roll = cm.external("rollout")
    sim_row("compiled rollout, casadi.external", best_time(lambda: ext_roll(task.x0, *R, p), 1, 3))
    for label, s in c_results.items():
        sim_row(f"compiled rollout, C program, {label}", s)

    rows += [
        ("build: cold (generate + compile)", f"{cold:.1f} s", f"{os.cpu_count()} cores"),
        ("build: warm (cache hit)", f"{warm:.2f} s", "regenerate in memory + compare"),
        (
            "load an existing build (codegen.load)",
            f"{1e3 * best_time(lambda: codegen.load(cm.out_dir), 10):.1f} ms",
            "",
        ),
    ]

    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    print(f"{'what':{w0}s}  {'value':>{w1}s}  note")
    print("-" * (w0 + w1 + 30))
    for a, b, c in rows:
        print(f"{a:{w0}s}  {b:>{w1}s}  {c}")
    print(f"\n(built in {work}; casadi {ca.__version__}, {sys.platform})")


if __name__ == "__main__":
    main()
