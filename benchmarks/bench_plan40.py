"""Plan N = 40 (Radau 3): the reduced NLP (the planner's default) against the full one.

One table and the evidence that both are the same problem's optimum. The grasp-adaptation
plan of ``bench_ocp.py`` (the per-interval Functions compiled), solved through
:meth:`~ocp.solve.GraspPlanner.solve` cold from the default guess and warm from its own
optimum (primal and dual), two ways, interleaved (each repeat runs every row in turn):

* ``full``: ``GraspPlanner(formulation="full")``: 38 states a point, the effectors' poses
  collocated (5558 variables, 4800 rows);
* ``reduced``: ``GraspPlanner()`` (``formulation="auto"``, the default): the NLP of
  :class:`ocp.reduced.ReducedWindow`, the free effectors' poses eliminated (26 states a
  point) and lifted in closed form afterwards.

Per row: CPU and wall time (median of ``--repeats``), IPOPT's iterations, the CPU time in
the compiled function evaluations (CasADi's solver stats) and the rest (IPOPT, MUMPS, the
call's set-up and the plan's read-out).

Then the optimum, each formulation solved cold at IPOPT ``tol`` 1e-8 (the default), 1e-10
and 1e-12: the cost relative to the full NLP's, the largest difference of the variables
both NLPs have (object pose, contact coordinates, velocities, forces) and of the
effectors' poses (the full NLP collocates their kinematics, the reduced one has them
exactly: that difference is the full NLP's collocation error and does not shrink with
``tol``). And the KKT residual of the reduced plan in the full NLP's rows: its effectors'
poses replaced by the solution of the full NLP's effector defect rows (Newton, everything
else fixed), its multipliers those of the reduced NLP (0 on the effector rows); primal
infeasibility (rows and bounds) and stationarity ``|grad f + J' lam_g + lam_x|`` (the free
variables; fixed ones have a free bound multiplier), beside the same two numbers of the
full NLP's own optimum.

Run: ``python3 benchmarks/bench_plan40.py [--repeats 3]``. Threads pinned to one.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import casadi as ca
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import cpu_model

from casroll import paper_system
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.solve import GraspPlanner, PlanError

TOLS = (1e-8, 1e-10, 1e-12)


def evaluations(st: dict) -> float:
    return sum(v for k, v in st.items() if k.startswith("t_proc_nlp"))


def last_stats(pl: GraspPlanner, warm: bool) -> dict:
    if pl.reduced is not None:
        return (pl.reduced.warm_solver if warm else pl.reduced.solver)[0].stats()
    return (pl.warm_solver if warm else pl.solver)[0].stats()


def kkt(pl: GraspPlanner, V, lam_x, lam_g) -> tuple[float, float]:
    """``(primal infeasibility, stationarity)`` of ``(V, lam_x, lam_g)`` in ``pl``'s full
    NLP (free variables; the fixed ones' bound multipliers are free)."""
    d = pl._nlp["derivatives"]
    P = pl.parameters()
    lbx, ubx = pl._x_bounds(None)
    lbg, ubg = pl._g_bounds
    _, grad = d["grad_f"](V, P)
    g, J = d["jac_g"](V, P)
    g = np.array(g).ravel()
    r = np.array(grad).ravel() + np.array(J.T @ ca.DM(lam_g)).ravel() + lam_x
    free = lbx < ubx
    primal = max(
        float(np.max(np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0))),
        float(np.max(np.maximum(lbx - V, 0) + np.maximum(V - ubx, 0))),
    )
    return primal, float(np.abs(r[free]).max())


def collocated_effectors(pl: GraspPlanner, V) -> np.ndarray:
    """``V`` with the effectors' free poses solved from the full NLP's effector defect rows
    (Newton; the other variables fixed)."""
    rw = GraspPlanner(pl.problem, quiet=True).reduced  # the index maps only
    d = pl._nlp["derivatives"]
    P = pl.parameters()
    lbx, ubx = pl._x_bounds(None)
    rows = np.setdiff1d(np.arange(pl._g_bounds[0].size), rw.row_index)
    cols = np.setdiff1d(np.arange(V.size), rw.var_index)
    cols = cols[lbx[cols] < ubx[cols]]  # node 0 is fixed
    if rows.size != cols.size:
        raise RuntimeError(f"{rows.size} effector rows, {cols.size} free effector variables")
    V = np.array(V, float)
    for _ in range(8):
        g, J = d["jac_g"](V, P)
        r = np.array(g).ravel()[rows]
        if np.abs(r).max() < 1e-13:
            break
        Jd = np.array(J[rows.tolist(), cols.tolist()].full())
        V[cols] -= np.linalg.solve(Jd, r)
    return V


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--N", type=int, default=40)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    load0 = os.getloadavg()[0]
    problem = grasp_adaptation_problem(paper_system(), N=args.N)
    planners = {
        "full": GraspPlanner(problem, quiet=True, formulation="full"),
        "reduced": GraspPlanner(problem, quiet=True),
    }
    for pl in planners.values():
        pl.setup()
        pl.warm_solver if pl.reduced is None else pl.reduced.warm_solver  # noqa: B018
    assert planners["reduced"].nlp_used == "reduced"
    rec: dict[str, list] = {
        k: [] for k in ("full cold", "reduced cold", "full warm", "reduced warm")
    }

    def timed(label, pl, fn, warm):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        w, c = time.perf_counter() - w, time.process_time() - c
        st = last_stats(pl, warm)
        rec[label].append((w, c, int(st["iter_count"]), evaluations(st), st["return_status"]))
        return out

    plans = {}
    for _ in range(args.repeats):
        for name in ("full", "reduced"):
            pl = planners[name]
            plans[name] = timed(f"{name} cold", pl, pl.solve, False)
        for name in ("full", "reduced"):
            pl = planners[name]
            timed(f"{name} warm", pl, lambda pl=pl, p=plans[name]: pl.solve(warm_start=p), True)
    print(
        f"plan N = {args.N}, Radau 3, {args.repeats} repeats, interleaved; {cpu_model()}, "
        f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f}"
    )
    head = (
        f"{'solve':13s} | {'CPU s':>6s} | {'wall s':>6s} | {'iter':>4s} | {'eval CPU s':>10s} "
        f"| {'rest CPU s':>10s} | status"
    )
    print(head)
    print("-" * len(head))
    for label, rows in rec.items():
        r = np.array([row[:4] for row in rows], float)
        c, w, it, ev = (float(np.median(r[:, i])) for i in (1, 0, 2, 3))
        print(
            f"{label:13s} | {c:6.3f} | {w:6.3f} | {it:4.0f} | {ev:10.3f} | {c - ev:10.3f} "
            f"| {rows[-1][4]}"
        )

    # ------------------------------------------------------------------ the optimum
    rw = planners["reduced"].reduced
    shared = np.asarray(rw.var_index)
    eff = np.setdiff1d(np.arange(plans["full"].V.size), shared)
    print(
        "\noptimum (cold solves): cost relative to the full NLP's, largest difference of "
        "the shared variables and of the effectors' poses"
    )
    print(
        f"{'tol':>6s} | {'iter full/red':>13s} | {'cost rel':>8s} | {'shared':>8s} | {'poses':>8s}"
    )
    for tol in TOLS:
        got = {}
        for name in ("full", "reduced"):
            form = "full" if name == "full" else "auto"
            try:
                got[name] = GraspPlanner(problem, quiet=True, tol=tol, formulation=form).solve()
            except PlanError as err:
                got[name] = err.plan
        f, r = got["full"], got["reduced"]
        rel = abs(f.cost - r.cost) / abs(f.cost)
        its = f"{f.meta['iterations']}/{r.meta['iterations']}"
        ok = "" if f.success and r.success else f"  ({f.meta['status']} / {r.meta['status']})"
        print(
            f"{tol:6.0e} | {its:>13s} | {rel:8.1e} | {np.abs(f.V - r.V)[shared].max():8.1e} "
            f"| {np.abs(f.V - r.V)[eff].max():8.1e}{ok}"
        )
    full = planners["full"]
    red, fp = plans["reduced"], plans["full"]
    Vh = collocated_effectors(full, red.V)
    lam_x = red.lam_x.copy()
    lam_x[eff] = 0.0
    print(
        "\nKKT residual in the full NLP's rows (tol 1e-8): primal infeasibility, "
        "stationarity (free variables)"
    )
    for label, (V, lx, lg) in {
        "reduced plan as it is (exact poses)": (red.V, lam_x, red.lam_g),
        "reduced plan, poses from the full defects": (Vh, lam_x, red.lam_g),
        "the full NLP's own optimum": (fp.V, fp.lam_x, fp.lam_g),
    }.items():
        primal, stat = kkt(full, V, lx, lg)
        print(f"  {label:42s}: {primal:8.1e} {stat:8.1e}")
    print(
        f"  poses from the full defects vs the full optimum's poses: max "
        f"{np.abs(Vh - fp.V)[eff].max():.1e}; vs the exact poses: {np.abs(Vh - red.V).max():.1e}"
    )


if __name__ == "__main__":
    main()
