"""Benchmark of the online loop (issue 13): MPC step, QP solvers, re-planning.

Prints one table: per-call wall and CPU times (median and 90th percentile) of

* the affine force/torque maps and the law (compiled, ``Function.buffer()``);
* the horizon QP (N = 10 and 20 steps of 10 ms) with each ``conic`` plugin, warm-started,
  on states and references along a tracked grasp adaptation with constraints binding in
  part of the calls;
* one whole MPC control period from Python (output, maps, QP data, QP, law): on the
  Python path (numpy data, ``conic`` called with numpy arrays) and through the compiled
  step (:mod:`casroll.mpc.step`: the whole period in C, daqp linked in, called through
  ``Function.buffer()``), and the compiled step's C call alone;
* one re-plan of the grasp at N = 20 (window 1 s, warm-started from the previous window,
  then the plan check), 19 along the plan with 0.5 mm noise on the measured object position:
  the whole re-plan, IPOPT's share and the Python outside it, for the default window (Radau
  2, the effectors' poses eliminated: ``ocp.reduced``, a warm solve ended at the first
  iterate that passes the plan check: ``Replanner.stop_at_check``), the same window solved
  on to IPOPT's tolerance, the same window with all 38 states, the reduced window with
  MUMPS' METIS ordering, Radau 3 (the offline plan's degree), the settings before issue 13's
  speed work and Radau 1 (with how far the handed-over contact points are from degree 3's);
  the cost against the same windows solved to tol 1e-8, all interleaved.
  ``--replan-only``: only these rows.

Run: ``python3 benchmarks/bench_mpc.py [--quick]``. BLAS/OpenMP threads are pinned to one
(``OMP_NUM_THREADS=1`` unless set: on 2 shared cores MUMPS' threads otherwise spin, wall
time 3-4x the CPU time). Timings on a loaded machine are inflated; compare rows within
one run.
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

from casroll import paper_system
from casroll.control.law import Gains, Tracker
from casroll.mpc import MpcController, MpcQP, TrackerController, TruePlant, run_episode
from casroll.mpc.qp import MAP_SHAPES
from casroll.ocp.compare import plan_reference
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.replan import Replanner
from casroll.ocp.scheme import Collocation
from casroll.ocp.solve import GraspPlanner


def stats(wall, cpu):
    w, c = np.array(wall) * 1e3, np.array(cpu) * 1e3
    cols = (np.median(w), np.percentile(w, 90), np.median(c), np.percentile(c, 90))
    return "{:8.3f} {:8.3f} | {:8.3f} {:8.3f}".format(*cols)


def timed(fn, n):
    wall, cpu = [], []
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


@contextlib.contextmanager
def quiet_stdout():
    """C libraries' banners (qpOASES prints one) away from the table: fd 1 to /dev/null."""
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--replan-only", action="store_true", help="only the re-plan rows")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    with quiet_stdout():
        rows = measure(args)
    w = max(len(r[0]) for r in rows)
    print(f"{'path':{w}s} | wall ms: median p90 | CPU ms: median p90")
    print("-" * (w + 45))
    for name, s in rows:
        print(f"{name:{w}s} | {s}")


class _Rows(list):
    """The table's rows; each one also goes to stderr as it is measured (progress)."""

    def append(self, row) -> None:
        print(f"{time.strftime('%H:%M:%S')} {row[0]}: {row[1]}", file=sys.stderr, flush=True)
        super().append(row)


def measure(args) -> list:
    rows = _Rows()
    system = paper_system()
    problem = grasp_adaptation_problem(system, N=40)
    plan = GraspPlanner(problem, quiet=True).solve()
    if args.replan_only:
        return replan_rows(problem, plan, args.quick)
    ref = plan_reference(plan, system, dt=1e-3)
    tr = Tracker(system, problem_output())
    g = Gains()
    p = Tracker.params(g, 1.0, 0.5, 0.5)
    # states along a tracked run (the tracker on the plan, 1 kHz)
    plant = TruePlant(system, 1e-3)
    ep = run_episode(TrackerController(tr, ref, p), plant, plan.X[0], 1.0 if args.quick else 2.0)
    idx = np.linspace(0, len(ep.t) - 2, 40 if args.quick else 120).astype(int)
    mc = MpcController(tr, ref, MpcQP(10, 0.01, g.kp, g.kd, mu=p[21], fn_min=1.0), p)
    f = mc._f
    x = ep.x[idx[5]]
    n = 200 if args.quick else 1000
    rows.append(("affine maps (compiled, buffer)", stats(*timed(lambda: f.maps(x), n))))
    y, y1 = f.output(x)
    rows.append(("law (compiled, buffer)", stats(*timed(lambda: f.law(x, y, y1, y, p), n))))
    limits = {"mu": p[21], "fn_min": 5.0, "margin": 0.5, "mu_torsion": 0.02}
    for N in (10, 20):
        inputs = []
        for k in idx:
            xk = ep.x[k]
            yk, y1k = f.output(xk)
            maps = [m.reshape(s, order="F") for m, s in zip(f.maps(xk), MAP_SHAPES, strict=True)]
            R = ref.sample(ep.t[k] + 0.01 * np.arange(N))
            inputs.append((maps, yk, y1k, R))
        # HiGHS left out: on this casadi (3.8.2) its QP ran for minutes on one of these
        # QPs without returning (spinning on one core); it was 3.7 ms per QP on 3.7.
        for solver in ("daqp", "qpoases", "osqp"):
            qp = MpcQP(N, 0.01, g.kp, g.kd, solver=solver, **limits)
            use = inputs if solver != "osqp" else inputs[:10]  # OSQP: ~0.5 s per call
            data = [qp.data(m, a, b, np.zeros(10), R, s_ref=30.0) for m, a, b, R in use]
            warm, wall, cpu, active = None, [], [], 0
            for d in data:
                t0, c0 = time.perf_counter(), time.process_time()
                res, warm = qp.solve(d, warm)
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                active += int(np.abs(res.w[: 10 * qp.n_blocks]).max() > 1e-9)  # delta != 0
            rows.append(
                (
                    f"QP N={N} ({qp.n_var} var, {qp.n_con} rows) {solver}, "
                    f"{active}/{len(data)} changed the command",
                    stats(wall, cpu),
                )
            )
        qp = MpcQP(N, 0.01, g.kp, g.kd, **limits)
        m0, a0, b0, R0 = inputs[0]

        def assemble(qp=qp, m0=m0, a0=a0, b0=b0, R0=R0):
            return qp.data(m0, a0, b0, np.zeros(10), R0)

        rows.append((f"QP data assembly N={N} (numpy)", stats(*timed(assemble, n // 4))))
    # one whole control period: the Python path and the compiled step
    for N in (10, 20):
        for fast in (False, True):
            mc = MpcController(tr, ref, MpcQP(N, 0.01, g.kp, g.kd, **limits), p, fast=fast)
            mc.reset()
            if fast:
                mc._step  # noqa: B018 - compile or load before timing
            wall, cpu, binding = [], [], 0
            for _ in range(1 if not fast else 5):  # the C path: more samples, same states
                mc.reset()
                for k in idx:
                    t0, c0 = time.perf_counter(), time.process_time()
                    cmd = mc(ep.t[k], ep.x[k], 1e-3)
                    wall.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                    binding += int(cmd.qp_binding)
            how = "compiled step (C, buffer)" if fast else "Python path"
            extra = f", {mc.retried_steps} cold retries" if fast else ""
            rows.append(
                (
                    f"MPC period N={N} daqp, {how}, all in ({binding}/{len(wall)} "
                    f"QP changed the command{extra})",
                    stats(wall, cpu),
                )
            )
            if fast:
                trig = mc._step._buf[1]
                rows.append((f"  compiled step N={N}: the C call alone", stats(*timed(trig, n))))
    # re-planning at N = 20
    rows.extend(replan_rows(problem, plan, args.quick))
    return rows


#: The re-plan rows: label, Replanner keywords. "old" is the setting before issue 13's
#: speed work (tol 1e-6, mu_init 1e-5, the last interval repeated past the window's end).
REPLAN_CONFIGS = (
    ("Radau 2 (defaults: reduced window)", {}),
    ("Radau 2, reduced, IPOPT on to tol (stop_at_check=False)", dict(stop_at_check=False)),
    ("Radau 2, full window (reduced='off')", dict(reduced="off")),
    ("Radau 2, reduced, METIS ordering", dict(reduced_pivot_order=5)),
    ("Radau 3 (reduced)", dict(collocation=Collocation(3))),
    (
        "Radau 3, full, settings before issue 13's speed work",
        dict(collocation=Collocation(3), tol=1e-6, warm_mu_init=1e-5, tail="repeat", reduced="off"),
    ),
    ("Radau 1 (reduced)", dict(collocation=Collocation(1))),
)
#: Configurations whose cost is compared with the tol-1e-8 optimum of the same windows.
SUBOPTIMALITY = (
    "Radau 2 (defaults: reduced window)",
    "Radau 2, reduced, IPOPT on to tol (stop_at_check=False)",
    "Radau 3 (reduced)",
)
#: The reference the other degrees' handed-over contact points are compared with.
BASE = "Radau 3 (reduced)"
#: Pairs whose handed-over references are compared (the same NLP, two formulations).
SAME = (("Radau 2 (defaults: reduced window)", "Radau 2, full window (reduced='off')"),)


def replan_rows(problem, plan, quick: bool) -> list:
    """One re-plan of the grasp at N = 20 (window 1 s, period 0.1 s, warm from the
    previous window, then the plan check) at 19 times along the plan with 0.5 mm noise
    on the measured object position, per :data:`REPLAN_CONFIGS`, the configurations
    interleaved (each time step re-planned by all of them in turn, so that a change of
    the host's load hits all rows alike): the whole re-plan, the IPOPT call alone, and
    the Python outside it. For :data:`SUBOPTIMALITY` also the window's cost against the
    same window solved to tol 1e-8 (the full window); for degrees 2 and 1 the distance on
    the object between their handed-over contact points and degree 3's (over the re-plan
    period that is used, and over the whole window); for :data:`SAME` the largest
    difference of the handed-over references."""
    from casroll.ocp.compare import _locus_points

    rows = _Rows()
    times = np.arange(0.1, 1.0 if quick else 2.0, 0.1)
    system = problem.system
    labels = [label for label, _ in REPLAN_CONFIGS]
    rps = {}
    for label, kw in REPLAN_CONFIGS:
        rps[label] = Replanner(problem, plan, 1e-3, period=0.1, window=1.0, N=20, **kw)
        rps[label].setup()
    rec = {
        label: {"wall": [], "cpu": [], "its": [], "failed": 0, "out": [], "sub": []}
        for label in labels
    }
    refs = {label: {} for label in labels}
    rng = np.random.default_rng(0)
    for t in times:
        xm = plan.state([t])[0].copy()
        xm[system.layout.x["X2"]] += rng.normal(0, 0.5e-3, 3)  # the object's position
        for label in labels:
            rp, r = rps[label], rec[label]
            n_solve = len(rp.stats.solve_s)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                refs[label][round(t, 6)] = rp.replan(t, xm)
                r["its"].append(rp.last.meta["iterations"])
            except Exception as err:
                r["failed"] += 1
                print(f"{label}: re-plan at {t:.1f} s failed: {err}", file=sys.stderr)
            r["wall"].append(time.perf_counter() - t0)
            r["cpu"].append(time.process_time() - c0)
            r["out"].append(r["wall"][-1] - sum(rp.stats.solve_s[n_solve:]))
            if label in SUBOPTIMALITY and rp.last is not None and rp.last.meta.get("replan_t") == t:
                best = rp.optimum(t, xm)
                r["sub"].append((rp.last.cost - best.cost) / abs(best.cost))
    for label in labels:
        rp, r = rps[label], rec[label]
        its = r["its"]
        n_it = f"{np.median(its):.0f} ({min(its)}-{max(its)})" if its else "-"
        rows.append(
            (
                f"re-plan N=20 {label}: all in ({n_it} iterations, {r['failed']} failed "
                f"of {len(times)})",
                stats(r["wall"], r["cpu"]),
            )
        )
        ipopt = np.array(rp.stats.solve_s)
        rows.append((f"  {label}: the IPOPT call alone (wall, both columns)", stats(ipopt, ipopt)))
        rows.append(
            (f"  {label}: Python outside IPOPT (wall, both columns)", stats(r["out"], r["out"]))
        )
        if r["sub"]:
            rows.append(
                (
                    f"  {label}: cost above the tol-1e-8 optimum, relative: median "
                    f"{np.median(r['sub']):.1e}, max {np.max(r['sub']):.1e}",
                    "",
                )
            )
    for a, b in SAME:
        diff = max(
            float(np.abs(np.asarray(refs[a][t].y) - np.asarray(refs[b][t].y)).max())
            for t in refs[a]
            if t in refs[b]
        )
        rows.append((f"  {a} vs {b}: handed-over references differ by max {diff:.1e}", ""))
    base = refs[BASE]
    for label in ("Radau 2 (defaults: reduced window)", "Radau 1 (reduced)"):
        used, whole = 0.0, 0.0
        for t, ref in refs[label].items():
            if t not in base:
                continue
            y, y3 = np.asarray(ref.y), np.asarray(base[t].y)
            for rows_uv in ((6, 7), (8, 9)):  # (u2, v2), (u4, v4): on the object
                p = _locus_points(system.obj, y[list(rows_uv)].T)
                p3 = _locus_points(system.obj, y3[list(rows_uv)].T)
                dist = np.linalg.norm(p - p3, axis=1) * 1e3
                used = max(used, dist[:101].max())
                whole = max(whole, dist.max())
        rows.append(
            (
                f"  {label} vs {BASE}: handed-over contact points on the object differ "
                f"by max {used:.3f} mm (first 0.1 s), {whole:.3f} mm (whole window)",
                "",
            )
        )
    return rows


def problem_output():
    from casroll.control.law import OUTPUT_II

    return OUTPUT_II


if __name__ == "__main__":
    main()
