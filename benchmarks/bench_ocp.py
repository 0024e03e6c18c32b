"""Benchmark of the contact-trajectory planner (issue #6): prints one table.

    python3 benchmarks/bench_ocp.py [--N 40] [--degree 3] [--scheme radau] [--repeats 3]

The paper-sized plan: grasp adaptation of the paper set-up (2 kg ball, 1 kg plates; the
contacts roll from the equator while the ball moves 0.2 m in 2 s; T = 3 s), N = 40
intervals of degree-3 collocation. Rows: setup (model, per-interval SX derivatives,
NLP, IPOPT instance), cold solve from the default guess, warm solve from the previous
solution (primal and dual, IPOPT warm-start settings), with IPOPT iterations. Solve times
are wall clock (the median of ``--repeats`` runs) and CPU time of this process (MUMPS
and BLAS may use several cores, and the machine may be shared: compare both). Targets
from the issue: setup <= 15 s, cold solve <= 5 s, warm solve <= 1 s.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import time

import casadi as ca

from casroll.system import paper_system
from ocp import Collocation, GraspPlanner, grasp_adaptation_problem

TARGETS = {"setup": 15.0, "cold": 5.0, "warm": 1.0}


def timed(fn):
    """``(result, wall [s], cpu [s])`` of ``fn()``."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=40, help="intervals (default 40)")
    ap.add_argument("--degree", type=int, default=3, help="collocation degree (default 3)")
    ap.add_argument("--scheme", default="radau", choices=["radau", "legendre"])
    ap.add_argument("--repeats", type=int, default=3, help="solves per row (median)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    rows = []
    system = paper_system()
    problem = grasp_adaptation_problem(system, N=args.N)
    planner, setup_w, setup_c = timed(
        lambda: GraspPlanner(problem, Collocation(args.degree, args.scheme), quiet=True)
    )
    _, w, c = timed(planner.setup)
    setup_w, setup_c = setup_w + w, setup_c + c
    rows.append(("setup", setup_w, setup_c, None, None))

    cold = []
    for _ in range(args.repeats):
        plan, w, c = timed(planner.solve)
        cold.append((w, c, plan.meta["iterations"], plan.cost))
    # The warm solver is a second IPOPT instance (same NLP and derivative Functions):
    # build it outside the timed warm solves.
    _, ws_w, ws_c = timed(lambda: planner.warm_solver)
    warm = []
    for _ in range(args.repeats):
        again, w, c = timed(lambda: planner.solve(warm_start=plan))
        warm.append((w, c, again.meta["iterations"], again.cost))
    for name, runs in (("cold", cold), ("warm", warm)):
        rows.append(
            (
                f"solve {name}",
                statistics.median(r[0] for r in runs),
                statistics.median(r[1] for r in runs),
                runs[0][2],
                runs[0][3],
            )
        )
    rows.append(("warm solver instance", ws_w, ws_c, None, None))

    tr = planner.transcription
    print(
        f"grasp adaptation plan: {args.scheme} degree {args.degree}, N = {args.N}, "
        f"{tr.n_var} variables, {tr.n_con} constraints "
        f"(per interval: {planner.transcription.interval.n_instructions()} SX instructions, "
        f"Hessian {tr._flat['hess'].n_instructions()}, Jacobian "
        f"{tr._flat['jac'].n_instructions()})"
    )
    head = f"{'step':22s} {'wall [s]':>9s} {'cpu [s]':>9s} {'iter':>5s} {'cost':>12s}  target"
    print(head)
    print("-" * len(head))
    for name, w, c, it, cost in rows:
        key = name.split()[-1] if name.startswith("solve") else name
        target = TARGETS.get(key)
        verdict = "" if target is None else f"<= {target:g} s: {'met' if w <= target else 'MISSED'}"
        print(
            f"{name:22s} {w:9.3f} {c:9.3f} {'' if it is None else it:>5} "
            f"{'' if cost is None else f'{cost:.8g}':>12s}  {verdict}"
        )
    print(
        f"\n(median of {args.repeats} solves; casadi {ca.__version__} with IPOPT/MUMPS, "
        f"{sys.platform}; cpu > wall: MUMPS/BLAS ran threads on several cores -- on a "
        f"shared 2-core machine OMP_NUM_THREADS=1 was as fast)"
    )


if __name__ == "__main__":
    main()
