"""Benchmark: re-planning the grasp of a UR5 pair (the MPC's window, N = 20, 1 s, Radau 2).

Prints one table: the per-interval blocks' SX instructions and how they are evaluated for
the arms' window (:mod:`ocp.arms_window`: the joint angles algebraic, tied to the contacts
by forward kinematics; compiled) and for the full window (the joint angles collocated
states; CasADi's virtual machine, too large to compile without being asked), the set-up
time, and per re-plan (warm from the previous window, stopped at the first iterate that
passes the plan check, then the check) the wall and CPU time, median and 90th percentile,
all in and the IPOPT call alone, with the iterations and the failures -- at 19 times along
the offline plan with 0.5 mm noise on the measured object position, as
``benchmarks/bench_mpc.py`` measures the free effectors' window. The full window re-plans
the same states at every ``--full-every``-th time, interleaved (it takes seconds each);
the handed-over references of the two are compared where both re-planned.

    python3 benchmarks/bench_ur5_replan.py [--full-every 6] [--no-full]

BLAS/OpenMP threads are pinned to one (``OMP_NUM_THREADS=1`` unless set). Timings on a
loaded machine are inflated, the wall time more than the CPU time: compare rows within one
run.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from casroll.arms import scenes
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.replan import Replanner
from casroll.ocp.solve import GraspPlanner

sys.path.insert(0, os.path.dirname(__file__))
from _machine import cpu_model


def _stats(values) -> str:
    a = 1e3 * np.asarray(values, float)
    if a.size == 0:
        return "-"
    return f"{np.median(a):8.1f} {np.percentile(a, 90):8.1f}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full-every", type=int, default=6, help="full window every k-th time")
    ap.add_argument("--no-full", action="store_true", help="the arms' window only")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    rows: list[tuple[str, str]] = []
    system = scenes.ur5_pair()
    problem = grasp_adaptation_problem(
        system, shift=0.2, move_time=2.0, T=3.0, N=20, edge_margin=0.0
    )
    t0, c0 = time.perf_counter(), time.process_time()
    plan = GraspPlanner(problem, quiet=True, evaluation="vm").solve()  # not measured
    rows.append(
        (
            f"offline plan N=20 ({plan.meta['status']})",
            f"{time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU",
        )
    )
    kinds = {"arms window": "auto"} if args.no_full else {"arms window": "auto", "full": "off"}
    rps = {}
    for label, reduced in kinds.items():
        rp = Replanner(problem, plan, 1e-3, period=0.1, window=1.0, N=20, reduced=reduced)
        t0, c0 = time.perf_counter(), time.process_time()
        rp.setup()
        rps[label] = rp
        nlp = rp.window_nlp
        blocks = (nlp if nlp is not None else rp.planner).transcription.blocks
        n = sum(f.n_instructions() for f in blocks.values())
        used = nlp.evaluation_used if nlp is not None else rp.planner.evaluation_used
        tr = (nlp if nlp is not None else rp.planner).transcription
        rows.append(
            (
                f"{label}: blocks' SX instructions, evaluation",
                f"{n} ({used}); {tr.n_var} variables, {tr.n_con} rows",
            )
        )
        rows.append(
            (
                f"{label}: set-up (compile or cache load, solvers)",
                f"{time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU",
            )
        )
    rec = {k: {"wall": [], "cpu": [], "its": [], "failed": 0, "refs": {}} for k in rps}
    rng = np.random.default_rng(0)
    times = np.arange(0.1, 2.0, 0.1)
    for i, t in enumerate(times):
        xm = plan.state([t])[0].copy()
        xm[system.layout.x["X2"]] += rng.normal(0, 0.5e-3, 3)
        for label, rp in rps.items():
            if label == "full" and i % args.full_every:
                continue
            r = rec[label]
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                r["refs"][round(t, 6)] = rp.replan(t, xm)
                r["its"].append(rp.last.meta["iterations"])
            except Exception as err:
                r["failed"] += 1
                print(f"{label}: re-plan at {t:.1f} s failed: {err}", file=sys.stderr)
            r["wall"].append(time.perf_counter() - w0)
            r["cpu"].append(time.process_time() - c0)
            print(f"{label} t={t:.1f}: {1e3 * r['cpu'][-1]:.0f} ms CPU", file=sys.stderr)
    for label, rp in rps.items():
        r = rec[label]
        its = r["its"]
        n_it = f"{np.median(its):.0f} ({min(its)}-{max(its)})" if its else "-"
        n = len(r["wall"])
        rows.append(
            (
                f"{label}: re-plan all in, wall | CPU ms median p90 "
                f"({n_it} iterations, {r['failed']} failed of {n})",
                f"{_stats(r['wall'])} | {_stats(r['cpu'])}",
            )
        )
        st = rp.stats
        rows.append(
            (
                f"{label}: the IPOPT call alone, wall | CPU ms median p90",
                f"{_stats(st.solve_s)} | {_stats(st.solve_cpu_s)}",
            )
        )
    if "full" in rec:
        a, b = rec["arms window"]["refs"], rec["full"]["refs"]
        common = [t for t in b if t in a]
        if common:
            diff = max(float(np.abs(np.asarray(a[t].y) - np.asarray(b[t].y)).max()) for t in common)
            rows.append(
                (
                    f"arms window vs full: handed-over references, max |diff| ({len(common)} "
                    "windows; both within the plan check's 1e-6, stopped at different iterates)",
                    f"{diff:.1e}",
                )
            )
    w = max(len(a) for a, _ in rows)
    print(f"CPU: {cpu_model()}; load average {os.getloadavg()[0]:.1f} at the end")
    print(f"{'UR5 pair, re-plan window N = 20':{w}s}  value")
    for a, b in rows:
        print(f"{a:{w}s}  {b}")


if __name__ == "__main__":
    main()
