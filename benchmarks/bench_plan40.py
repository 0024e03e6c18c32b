"""Where the paper-sized plan's time goes (N = 40, Radau 3), and the plan as the reduced NLP.

One table. The grasp-adaptation plan of ``bench_ocp.py`` (5558 variables, 4800 rows, the
per-interval Functions compiled), solved cold from the default guess and warm from its own
optimum (primal and dual), two ways, interleaved (each repeat runs every row in turn):

* ``full``: :class:`~ocp.solve.GraspPlanner` as ``casroll plan`` runs it (38 states a
  point);
* ``reduced``: the same problem solved as :class:`ocp.reduced.ReducedWindow`'s NLP (the
  free effectors' poses eliminated: 26 states a point, the poses lifted in closed form
  afterwards; what the re-planner's window does), from the same start.

Per row: CPU and wall time (median of ``--repeats``), IPOPT's iterations, the CPU time in
the compiled function evaluations (CasADi's solver stats), the rest (IPOPT's linear
algebra, MUMPS, and its per-call set-up), the call's fixed cost (``max_iter = 0`` from the
same start), and the optimum: the cost relative to the full NLP's and the largest
difference of the decision vectors (the effectors' poses: the full NLP collocates them,
the reduced one lifts them exactly).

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

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import cpu_model

from casroll import paper_system
from casroll.ocp import checks
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.reduced import ReducedWindow
from casroll.ocp.solve import GraspPlanner


def evaluations(st: dict) -> float:
    return sum(v for k, v in st.items() if k.startswith("t_proc_nlp"))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--N", type=int, default=40)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    load0 = os.getloadavg()[0]
    problem = grasp_adaptation_problem(paper_system(), N=args.N)
    pl = GraspPlanner(problem, quiet=True)
    pl.setup()
    pl.warm_solver  # noqa: B018
    rw = ReducedWindow(pl)
    rw.setup()
    lbx, ubx = pl._x_bounds(None)
    lbg, ubg = pl._g_bounds
    base = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg, "p": pl.parameters()}
    x0 = np.clip(pl.initial_guess(), lbx, ubx)
    rec: dict[str, list] = {
        k: [] for k in ("full cold", "reduced cold", "full warm", "reduced warm")
    }

    def timed(label, fn, stats):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        w, c = time.perf_counter() - w, time.process_time() - c
        st = stats(out)
        rec[label].append((w, c, int(st["iter_count"]), evaluations(st), st["return_status"]))
        return out

    for _ in range(args.repeats):
        plan = timed("full cold", pl.solve, lambda out: pl.solver[0].stats())
        red = timed(
            "reduced cold", lambda: rw.solve({**base, "x0": x0}, False), lambda out: out.stats
        )
        timed(
            "full warm",
            lambda plan=plan: pl.solve(warm_start=plan),
            lambda out: pl.warm_solver[0].stats(),
        )
        warm = {**base, "x0": red.sol["x"], "lam_x0": red.sol["lam_x"], "lam_g0": red.sol["lam_g"]}
        timed("reduced warm", lambda warm=warm: rw.solve(warm, True), lambda out: out.stats)
    # the fixed cost of one call: max_iter = 0 from the cold start (a solver of its own)
    iv, ig = rw.var_index, rw.row_index
    calls = {
        "full": (pl._nlp["nlp"], pl._options(False, None), {**base, "x0": x0}),
        "reduced": (
            rw._built[0]["nlp"],
            pl._options(False, None, rw._built[0]["derivatives"]),
            {"p": base["p"], "lbx": lbx[iv], "ubx": ubx[iv], "lbg": lbg[ig], "ubg": ubg[ig]}
            | {"x0": x0[iv]},
        ),
    }
    fixed = {}
    for label, (nlp, opts, a) in calls.items():
        opts["ipopt"] = {**opts["ipopt"], "max_iter": 0}
        if label == "reduced":
            opts["ipopt"]["mumps_pivot_order"] = rw.pivot_order
        S = checks.nlpsol(f"fixed_{label}", nlp, opts)
        S(**a)
        cpu = []
        for _ in range(max(3, args.repeats)):
            c = time.process_time()
            S(**a)
            cpu.append(time.process_time() - c)
        fixed[label] = float(np.median(cpu))
    f_full = plan.cost
    V_full = plan.V
    print(
        f"plan N = {args.N}, Radau 3, {args.repeats} repeats; {cpu_model()}, load average "
        f"{load0:.1f} -> {os.getloadavg()[0]:.1f}"
    )
    head = (
        f"{'solve':13s} | {'CPU s':>6s} | {'wall s':>6s} | {'iter':>4s} | {'eval CPU s':>10s} "
        f"| {'rest CPU s':>10s} | {'per iter ms':>11s} | status"
    )
    print(head)
    print("-" * len(head))
    for label, rows in rec.items():
        r = np.array([row[:4] for row in rows], float)
        c, w, it, ev = (float(np.median(r[:, i])) for i in (1, 0, 2, 3))
        per = 1e3 * (c - ev) / max(it, 1)
        print(
            f"{label:13s} | {c:6.3f} | {w:6.3f} | {it:4.0f} | {ev:10.3f} | {c - ev:10.3f} "
            f"| {per:11.1f} | {rows[-1][4]}"
        )
    print(
        f"fixed cost of one IPOPT call (max_iter 0, cold start), CPU: full {fixed['full']:.3f} s, "
        f"reduced {fixed['reduced']:.3f} s"
    )
    f_red = float(red.sol["f"])
    print(
        f"optimum: reduced cost {f_red:.10f} vs full {f_full:.10f} (relative "
        f"{abs(f_red - f_full) / abs(f_full):.1e}); decision vectors differ by max "
        f"{np.abs(np.asarray(red.sol['x']) - V_full).max():.1e}"
    )


if __name__ == "__main__":
    main()
