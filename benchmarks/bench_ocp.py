"""Benchmark of the contact-trajectory planner (issues #6, #12): prints one table.

    python3 benchmarks/bench_ocp.py [--N 40] [--degree 3] [--scheme radau] [--repeats 3]
                                    [--cold-cache] [--no-vm] [--fatrop-N 40]
                                    [--fatrop-ad-N 0]

The paper-sized plan: grasp adaptation of the paper set-up (2 kg ball, 1 kg plates; the
contacts roll from the equator while the ball moves 0.2 m in 2 s; T = 3 s), N = 40
intervals of degree-3 Radau collocation. All rows come from this one run:

* IPOPT, compiled: the per-interval Functions as C from the per-user cache (the
  default). ``setup`` builds the model, the SX derivatives, the NLP, loads (or compiles)
  the library, creates the IPOPT instance and the default guess; ``cold`` solves from the
  default guess; ``warm`` re-solves from the previous plan (primal and dual, IPOPT's warm
  start settings); ``replan`` re-solves from a moved initial state (both contacts
  0.02 rad lower on the ball), warm-started from the plan: the receding-horizon use, also
  at N = 20 (the horizon of issue 13's MPC).
* IPOPT, VM: the same Functions in CasADi's SX virtual machine (``evaluation="vm"``).
* fatrop (bundled with CasADi 3.8), on the same NLP with separate node states (its
  stage structure), cold from the default guess, at ``--fatrop-N`` (default 40) with the
  planner's compiled derivatives handed over through nlpsol's ``cache``
  (:mod:`ocp.fatrop`): time, iterations, evaluation time and its optimum against IPOPT's
  on the same problem. ``--fatrop-ad-N 10`` adds the former row, CasADi differentiating
  the NLP's MX graph itself (in the VM; its setup and evaluations grow with N). Its own
  time in the Riccati-based linear algebra is printed apart (per iteration).

Times are wall clock (median of ``--repeats`` solves) and CPU time of this process;
``eval`` is the CPU time in the NLP's function evaluations (CasADi's solver stats). A
second table splits a compiled cold and warm solve with IPOPT's timing statistics. A cold
cache (first run, or ``--cold-cache`` for a fresh temporary cache) adds a row for the
one-time code generation and compile. Targets (issue #12): setup <= 2 s on a warm cache,
cold solve <= 1.0 s, warm re-solve <= 0.2 s.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.model.system import paper_system
from casroll.ocp import Collocation, GraspPlanner, grasp_adaptation_problem

TARGETS = {"setup": 2.0, "cold": 1.0, "warm": 0.2}


def timed(fn):
    """``(result, wall [s], cpu [s])`` of ``fn()``."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def eval_cpu(S: ca.Function) -> float:
    """CPU time [s] of the last solve's NLP function evaluations (CasADi's stats)."""
    st = S.stats()
    return sum(v for k, v in st.items() if k.startswith("t_proc_nlp"))


def solve_rows(label, planner, repeats, rows, replan_x0=None, extra=()):
    """Rows ``cold``, ``warm`` (and ``replan``) of ``planner``; returns the cold plan."""
    runs = []
    for _ in range(repeats):
        plan, w, c = timed(planner.solve)
        runs.append((w, c, eval_cpu(planner.solver[0]), plan))
    rows.append(_row(f"{label}: cold solve", runs, "cold"))
    planner.warm_solver  # noqa: B018  (a second IPOPT instance: built outside the timing)
    runs = []
    for _ in range(repeats):
        again, w, c = timed(lambda: planner.solve(warm_start=plan))
        runs.append((w, c, eval_cpu(planner.warm_solver[0]), again))
    rows.append(_row(f"{label}: warm re-solve", runs, "warm"))
    if replan_x0 is not None:
        runs = []
        for _ in range(repeats):
            moved, w, c = timed(lambda: planner.replan(replan_x0, plan))
            runs.append((w, c, eval_cpu(planner.warm_solver[0]), moved))
        rows.append(_row(f"{label}: replan, new x0", runs, None))
    for name, pl, x0 in extra:
        p0 = pl.solve()
        runs = []
        for _ in range(repeats):
            moved, w, c = timed(lambda pl=pl, x0=x0, p0=p0: pl.replan(x0, p0))
            runs.append((w, c, eval_cpu(pl.warm_solver[0]), moved))
        rows.append(_row(f"{label}: {name}", runs, None))
    return plan


def _row(name, runs, key):
    med = statistics.median
    last = runs[0][3]
    return {
        "name": name,
        "wall": med(r[0] for r in runs),
        "cpu": med(r[1] for r in runs),
        "eval": med(r[2] for r in runs),
        "iter": last.meta["iterations"],
        "cost": last.cost,
        "key": key,
    }


def setup_row(name, make, rows, key="setup"):
    planner, w, c = timed(make)
    _, w2, c2 = timed(planner.setup)
    rows.append(
        {"name": name, "wall": w + w2, "cpu": c + c2, "eval": None, "iter": None, "cost": None}
        | {"key": key}
    )
    return planner


@contextlib.contextmanager
def env(**values):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update({k: v for k, v in values.items() if v is not None})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def moved_start(problem):
    """The problem's initial state with both contacts 0.02 rad lower on the ball."""
    U0 = np.array(problem.U0)
    U0[problem.system.layout.U.indices(("u2", "u4"))] += 0.02  # the polar angles on the ball
    return replace(problem, U0=tuple(U0)).initial_state


# ---------------------------------------------------------------------- IPOPT breakdown
_TIMING = {
    "OverallAlgorithm": "IPOPT total",
    "ComputeSearchDirection": "  linear solves (MUMPS)",
    "LinearSystemSymbolicFactorization": "    of which MUMPS analysis",
    "Function Evaluations": "  function evaluations",
}


def _ipopt_timing(path: Path) -> dict:
    text = path.read_text()
    text = text[text.rfind("This is Ipopt") :]
    out = {}
    for key in _TIMING:
        m = re.search(
            re.escape(key) + r"\.*:\s+([0-9.]+) \(sys:\s+[0-9.]+ wall:\s+([0-9.]+)\)", text
        )
        out[key] = (float(m.group(1)), float(m.group(2))) if m else (float("nan"),) * 2
    out["factorizations"] = text.count("Calling MUMPS-2")
    return out


def breakdown(problem, collocation) -> list[str]:
    """IPOPT's timing statistics of one compiled cold solve and one warm re-solve."""
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        log_file = Path(tmp) / "ipopt.out"
        opts = {"output_file": str(log_file), "file_print_level": 7}
        opts["print_timing_statistics"] = "yes"
        pl = GraspPlanner(problem, collocation, quiet=True, ipopt_options=opts)
        pl.setup()
        plan, w_cold, _ = timed(pl.solve)
        cold = _ipopt_timing(log_file)
        pl.warm_solver  # noqa: B018
        _, w_warm, _ = timed(lambda: pl.solve(warm_start=plan))
        warm = _ipopt_timing(log_file)
    head = f"{'IPOPT timing statistics (compiled)':38s} {'cold cpu/wall [s]':>18s}"
    head += f" {'warm cpu/wall [s]':>18s}"
    lines += [head, "-" * len(head)]
    for key, label in _TIMING.items():
        a, b = cold[key], warm[key]
        lines.append(f"{label:38s} {a[0]:8.3f} / {a[1]:6.3f}   {b[0]:8.3f} / {b[1]:6.3f}")
    lines.append(
        f"{'  MUMPS numerical factorizations':38s} {cold['factorizations']:>17d}  "
        f"{warm['factorizations']:>17d}"
    )
    out_c = w_cold - cold["OverallAlgorithm"][1]
    out_w = w_warm - warm["OverallAlgorithm"][1]
    lines.append(f"{'outside IPOPT (CasADi, Python) wall':38s} {out_c:17.3f}  {out_w:17.3f}")
    return lines


# ---------------------------------------------------------------------- fatrop
def fatrop_rows(problem, collocation, rows, notes, derivatives, ipopt_cost) -> None:
    """fatrop on the same NLP (stage layout); see the docstring. ``derivatives``:
    ``"planner"`` (the planner's compiled ones, through nlpsol's cache) or ``"ad"``."""
    from casroll.ocp.fatrop import FatropPlanner

    label = f"fatrop N={problem.N} ({derivatives} derivatives)"
    fp = setup_row(
        f"{label}: setup",
        lambda: FatropPlanner(problem, collocation, derivatives=derivatives),
        rows,
        key=None,
    )
    plan, w, c = timed(fp.solve)
    st = fp.stats
    evals = sum(v for k, v in st.items() if k.startswith("eval_") and k.endswith("_time"))
    rows.append(
        {
            "name": f"{label}: cold solve",
            "wall": w,
            "cpu": c,
            "eval": evals,
            "iter": plan.meta["iterations"],
            "cost": plan.cost,
            "key": None,
        }
    )
    its = max(plan.meta["iterations"], 1)
    sd = st.get("compute_sd_time", float("nan"))
    notes.append(
        f"{label}: {sd:.2f} s in its own linear algebra (compute_sd_time, "
        f"{1e3 * sd / its:.0f} ms per iteration), {evals:.2f} s in evaluations; status "
        f"{plan.meta['status']}; cost {plan.cost:.8g}, relative to IPOPT's "
        f"{(plan.cost - ipopt_cost) / abs(ipopt_cost):+.1e}"
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=40, help="intervals (default 40)")
    ap.add_argument("--degree", type=int, default=3, help="collocation degree (default 3)")
    ap.add_argument("--scheme", default="radau", choices=["radau", "legendre"])
    ap.add_argument("--repeats", type=int, default=3, help="solves per row (median)")
    ap.add_argument("--cold-cache", action="store_true", help="also time a cold build")
    ap.add_argument("--no-vm", action="store_true", help="skip the SX VM rows")
    ap.add_argument(
        "--fatrop-N", type=int, default=40, help="fatrop's N, compiled derivatives (0: no row)"
    )
    ap.add_argument(
        "--fatrop-ad-N",
        type=int,
        default=0,
        help="fatrop's N with CasADi's own derivatives (the former row; 0: none, e.g. 10)",
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    load0 = os.getloadavg()[0]

    rows, notes = [], []
    colloc = Collocation(args.degree, args.scheme)
    system = paper_system()
    problem = grasp_adaptation_problem(system, N=args.N)
    x0 = moved_start(problem)

    if args.cold_cache:
        with tempfile.TemporaryDirectory() as tmp, env(CASROLL_CACHE=tmp):
            pl = setup_row(
                "IPOPT compiled: setup, cold cache",
                lambda: GraspPlanner(problem, colloc, quiet=True),
                rows,
                key=None,
            )
            notes.append(f"cold cache: {pl._compiled.timings}")
    planner = setup_row(
        "IPOPT compiled: setup", lambda: GraspPlanner(problem, colloc, quiet=True), rows
    )
    if not planner._compiled.cache_hit:
        rows[-1]["name"] = "IPOPT compiled: setup, cache miss"
        rows[-1]["key"] = None
        planner = setup_row(
            "IPOPT compiled: setup", lambda: GraspPlanner(problem, colloc, quiet=True), rows
        )
    p20 = grasp_adaptation_problem(system, N=20)
    pl20 = GraspPlanner(p20, colloc, quiet=True)
    pl20.setup()
    compiled = solve_rows(
        "IPOPT compiled",
        planner,
        args.repeats,
        rows,
        replan_x0=x0,
        extra=[("replan, new x0, N=20", pl20, moved_start(p20))],
    )
    ev = planner.evaluation_used
    vm = None
    if not args.no_vm:
        vm_pl = setup_row(
            "IPOPT VM: setup",
            lambda: GraspPlanner(problem, colloc, quiet=True, evaluation="vm"),
            rows,
            key=None,
        )
        vm = solve_rows("IPOPT VM", vm_pl, args.repeats, rows)
    for fN, how in ((args.fatrop_N, "planner"), (args.fatrop_ad_N, "ad")):
        if fN <= 0:
            continue
        fp_problem = grasp_adaptation_problem(system, N=fN)
        ip = GraspPlanner(fp_problem, colloc, quiet=True).solve()
        notes.append(
            f"IPOPT at N={fN} for fatrop's row: cost {ip.cost:.8g}, "
            f"{ip.meta['iterations']} iterations"
        )
        try:
            fatrop_rows(fp_problem, colloc, rows, notes, how, ip.cost)
        except (RuntimeError, ImportError) as err:
            notes.append(f"fatrop ({how}): failed ({str(err).splitlines()[0]})")

    tr = planner.transcription
    print(
        f"grasp adaptation plan: {args.scheme} degree {args.degree}, N = {args.N}, "
        f"{tr.n_var} variables, {tr.n_con} constraints; per interval "
        f"{tr.interval.n_instructions()} SX instructions (Jacobian "
        f"{tr.blocks['jac'].n_instructions()}, Hessian {tr.blocks['hess'].n_instructions()}); "
        f"evaluation: {ev}"
    )
    w = max(36, *(len(r["name"]) for r in rows))
    head = (
        f"{'step':{w}s} {'wall [s]':>9s} {'cpu [s]':>9s} {'eval [s]':>9s} {'iter':>5s} "
        f"{'cost':>12s}  target"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        target = TARGETS.get(r["key"]) if r["key"] else None
        verdict = ""
        if target is not None:
            verdict = f"<= {target:g} s: {'met' if r['wall'] <= target else 'MISSED'}"
            if r["wall"] > target >= r["cpu"]:
                verdict += " (cpu: met)"
        e = "" if r["eval"] is None else f"{r['eval']:9.3f}"
        it = "" if r["iter"] is None else r["iter"]
        cost = "" if r["cost"] is None else f"{r['cost']:.8g}"
        times = f"{r['wall']:9.3f} {r['cpu']:9.3f} {e:>9s}"
        print(f"{r['name']:{w}s} {times} {it:>5} {cost:>12s}  {verdict}")
    if vm is not None:
        rel = abs(compiled.cost - vm.cost) / abs(vm.cost)
        print(f"\ncompiled vs VM optimum: relative cost difference {rel:.1e} (<= 1e-6 required)")
    print()
    for line in breakdown(problem, colloc):
        print(line)
    for n in notes:
        print(n)
    print(
        f"\n(median of {args.repeats} solves; casadi {ca.__version__}, IPOPT with MUMPS, "
        f"{sys.platform}, {os.cpu_count()} CPUs, load average {load0:.1f} at the start and "
        f"{os.getloadavg()[0]:.1f} at the end: wall > cpu means other processes had the "
        "CPUs; cpu > wall: MUMPS/BLAS threads, set OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 "
        "on a shared machine)"
    )


if __name__ == "__main__":
    main()
