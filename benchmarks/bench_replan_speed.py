"""Variants of one re-plan at N = 20, measured interleaved (docs/MPC.md, "Re-plans by Newton").

The re-plans of ``bench_mpc.py --replan-only`` (the grasp window, 1 s, N = 20, period
0.1 s, warm from the previous window, then the 1e-6 plan check; 19 re-plans along the
offline plan with 0.5 mm noise on the measured object position), for each variant in
:data:`VARIANTS` (a :class:`~ocp.replan.Replanner` with keywords and IPOPT options set
on its window planner), each time step re-planned by every variant in turn so that the
host's load hits all rows alike. Per variant: the iterations (IPOPT's, or the Newton
steps of :mod:`ocp.window_newton`), the windows refused, the warm windows solved by the
Newton steps (the rest fell back to IPOPT), the re-plan all in and the window solve alone
(Newton steps and any IPOPT fallback, or the IPOPT call), in CPU time and wall time (median
and 90th percentile over the warm re-plans: the first, cold window is left out), the CPU
time of the re-plan outside its window solve (the all in less the solve, per re-plan: the
projection of the measurement, the bounds, the warm start, the plan's read-out, the check
and the reference), and the largest difference of its handed-over output reference from
the default's (the same windows).

Without options the default (Newton steps) and IPOPT's warm solve (``newton=False``, the
default before) are run; ``--all`` adds the IPOPT variants measured before the Newton
steps; ``--only LABEL,...`` runs some variants (the default is always run: it is the
reference).
Run: ``python3 benchmarks/bench_replan_speed.py``. BLAS/OpenMP threads pinned to one.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import cpu_model

from casroll import paper_system
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.replan import Replanner
from casroll.ocp.solve import GraspPlanner

#: No Newton steps: IPOPT alone (the IPOPT variants below are of its warm solve).
IP = {"newton": False}
#: label, Replanner keywords, IPOPT options added to the window planner's. The first two
#: are run by default; ``--all`` adds the IPOPT variants measured before the Newton steps.
VARIANTS = (
    ("default (Newton steps on the fixed KKT pattern, IPOPT fallback)", {}, {}),
    ("IPOPT, stop at the check (newton=False: the default before)", IP, {}),
    ("IPOPT on to tol (stop_at_check=False)", {"stop_at_check": False}, {}),
    ("nlp_scaling_method none", IP, {"nlp_scaling_method": "none"}),
    ("mumps_scaling 0 (none)", IP, {"mumps_scaling": 0}),
    ("mumps_pivtol 1e-6", IP, {"mumps_pivtol": 1e-6}),
    ("mumps_permuting_scaling 7 (auto)", IP, {"mumps_permuting_scaling": 7}),
    ("METIS ordering", {**IP, "reduced_pivot_order": 5}, {}),
    ("AMD ordering", {**IP, "reduced_pivot_order": 0}, {}),
    ("spral", IP, {"linear_solver": "spral"}),
    (
        "IPOPT's acceptable-level stop at the check's rows (no Python callback)",
        {"stop_at_check": False},
        {
            "acceptable_iter": 1,
            "acceptable_tol": 1e20,
            "acceptable_dual_inf_tol": 1e20,
            "acceptable_compl_inf_tol": 1e20,
            "acceptable_obj_change_tol": 1e20,
            "acceptable_constr_viol_tol": 5e-7,
        },
    ),
    ("mu_strategy adaptive", IP, {"mu_strategy": "adaptive"}),
    ("warm mu_init 1e-8", {**IP, "warm_mu_init": 1e-8}, {}),
    ("bound_relax_factor 0", IP, {"bound_relax_factor": 0.0}),
    ("max_soc 0 (no second-order corrections)", IP, {"max_soc": 0}),
    ("IPOPT max_iter 0 (the call's fixed cost)", IP, {"max_iter": 0}),
)
#: Variants run without ``--only`` / ``--all``.
DEFAULT_RUN = 2


def q(values) -> str:
    v = 1e3 * np.asarray(values, float)
    if v.size == 0:
        return f"{'-':>6s} {'-':>6s}"
    return f"{np.median(v):6.1f} {np.percentile(v, 90):6.1f}"


@contextlib.contextmanager
def quiet_stdout():
    """IPOPT's banner and MUMPS' messages go to fd 1: keep the table readable."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def measure(variants, times) -> list[tuple]:
    system = paper_system()
    problem = grasp_adaptation_problem(system, N=40)
    plan = GraspPlanner(problem, quiet=True).solve()
    rps = {}
    for label, kw, ip in variants:
        rp = Replanner(problem, plan, 1e-3, period=0.1, window=1.0, N=20, **kw)
        rp.planner.ipopt_options.update(ip)
        rp.setup()
        rps[label] = rp
    rec = {
        v[0]: {"wall": [], "cpu": [], "out": [], "its": [], "failed": 0, "refs": {}, "newton": 0}
        for v in variants
    }
    rng = np.random.default_rng(0)
    for i, t in enumerate(times):
        xm = plan.state([t])[0].copy()
        xm[system.layout.x["X2"]] += rng.normal(0, 0.5e-3, 3)  # the object's position
        for label, _, _ in variants:
            rp, r = rps[label], rec[label]
            n_solves = len(rp.stats.solve_cpu_s)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                ref = rp.replan(t, xm)
                ok = True
            except Exception:
                r["failed"] += 1
                ok = False  # the next window starts from the last accepted one
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            if i == 0:
                continue  # the cold first window
            r["wall"].append(wall)
            r["cpu"].append(cpu)
            if len(rp.stats.solve_cpu_s) > n_solves:  # the window was solved
                r["out"].append(cpu - rp.stats.solve_cpu_s[-1])
            if ok:
                r["its"].append(rp.last.meta["iterations"])
                r["refs"][i] = np.asarray(ref.y)
                r["newton"] += rp.last.meta.get("warm_method") == "newton"
    out = []
    base = rec[variants[0][0]]["refs"]
    for label, _, _ in variants:
        rp, r = rps[label], rec[label]
        its = r["its"]
        n_it = f"{np.median(its):.0f} ({min(its)}-{max(its)})" if its else "-"
        diffs = [np.abs(y - base[i]).max() for i, y in r["refs"].items() if i in base]
        diff = f"{max(diffs):.1e}" if diffs else "-"
        warm = slice(1, None)
        out.append(
            (
                label,
                n_it,
                f"{r['failed']}/{len(times)}",
                f"{r['newton']}/{len(times) - 1}",
                q(r["cpu"]),
                q(r["wall"]),
                q(rp.stats.solve_cpu_s[warm]),
                q(rp.stats.solve_s[warm]),
                q(r["out"]),
                diff,
            )
        )
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma-separated variant labels (prefixes)")
    ap.add_argument("--quick", action="store_true", help="9 re-plans instead of 19")
    ap.add_argument("--all", action="store_true", help="every variant in VARIANTS")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    variants = list(VARIANTS if args.all else VARIANTS[:DEFAULT_RUN])
    if args.only:
        want = [w.strip() for w in args.only.split(",") if w.strip()]
        variants = [VARIANTS[0]] + [
            v for v in VARIANTS[1:] if any(v[0].startswith(w) for w in want)
        ]
    times = np.arange(0.1, 1.0 if args.quick else 2.0, 0.1)
    load0 = os.getloadavg()[0]
    with quiet_stdout():
        rows = measure(variants, times)
    w = max(len(r[0]) for r in rows)
    print(
        f"re-plan N = 20, {len(times) - 1} warm windows; {cpu_model()}, "
        f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f}; ms median p90"
    )
    head = (
        f"{'variant':{w}s} | {'iterations':>11s} | failed | Newton | all in CPU    | all in wall   "
        f"| solve CPU     | solve wall    | outside CPU   | ref. vs default"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r[0]:{w}s} | {r[1]:>11s} | {r[2]:>6s} | {r[3]:>6s} | " + " | ".join(r[4:]))


if __name__ == "__main__":
    main()
