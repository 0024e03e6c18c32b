"""Probe of a real-time-iteration re-plan (issue 13, item 3): Newton steps on the window NLP.

Not a solver: a measurement of why the obvious RTI does not yet meet "one re-plan at N = 20
<= 50 ms". For re-plans along the offline grasp-adaptation plan (as in
``bench_mpc.py``: window 1 s, N = 20, Radau 3, 0.5 mm noise on the object position), it
starts from :meth:`Replanner._warm` (the previous IPOPT window shifted by the re-plan
period, primal and dual) and takes Newton steps on the KKT system of the window NLP with
the compiled derivative Functions (``GraspPlanner._nlp["derivatives"]``: jac_g, grad_f,
hess_lag) and SciPy's SuperLU:

* the working set: equality rows and fixed variables, plus the inequality rows and bounds
  whose warm multiplier exceeds their slack (``|lam| > s``, the complementarity ratio of
  IPOPT's point);
* ``fixed``: the working set kept for every step (an equality-constrained Newton method);
* ``pdas``: after each step rows with a wrong-signed multiplier leave it and violated
  rows enter (a primal-dual active-set update without a QP solver).

Each step's wall time is split into evaluation (jac_g, grad_f, hess_lag), assembly of
the sparse KKT matrix and its LU factorization and solve; after each step the window gets
:meth:`Replanner.check` (every NLP row and bound to 1e-6), the same check IPOPT's window
must pass. IPOPT's warm re-solve of the same window is the reference row.

Second table (``--ipopt``, the default window of today's re-planner: Radau 2, the
effectors' poses eliminated, ``ocp.reduced``): real-time iterations as IPOPT's own Newton
steps. From the same warm start as the re-planner (its previous accepted window, shifted),
IPOPT is stopped after 1, 2 and 3 iterations and the point gets the plan check; the
re-planner's default (IPOPT ended at the first iterate passing the check,
``Replanner.stop_at_check``) and the solve on to IPOPT's tolerance are the reference rows.
All rows of one window start from the same point; CPU and wall time per window.

Run: ``python3 benchmarks/probe_rti.py [--ipopt]``. Threads pinned to one. Prints one table.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import logging
import time

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from casroll import paper_system
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.replan import Replanner
from casroll.ocp.solve import GraspPlanner

STEPS = 4


def to_csc(M) -> sp.csc_matrix:
    M = ca.DM(M)
    colind, row = M.sparsity().get_ccs()
    return sp.csc_matrix((np.array(M.nonzeros()), np.array(row), np.array(colind)), M.shape)


def working_set(v, lam, lo, hi):
    """(equality, at upper, at lower) masks of the warm point by the ratio |lam| > slack."""
    eq = lo == hi
    up = eq | ((lam > 0) & (lam > hi - v)) | (v > hi)
    dn = ~up & (((lam < 0) & (-lam > v - lo)) | (v < lo))
    return eq, up, dn


def newton(rp: Replanner, V, lg, lx, lbx, ubx, update: bool):
    """Newton steps from the warm point; yields (eval s, assembly s, LU s, check) per step."""
    pl = rp.planner
    D, P = pl._nlp["derivatives"], pl.parameters()
    lbg, ubg = pl._g_bounds
    n, m = V.size, lbg.size
    V = V.copy()
    g = np.array(D["jac_g"](V, P)[0]).ravel()
    eqg, upg, dng = working_set(g, lg, lbg, ubg)
    eqx, upx, dnx = working_set(V, lx, lbx, ubx)
    for _ in range(STEPS):
        t0 = time.perf_counter()
        g, J = D["jac_g"](V, P)
        g, J = np.array(g).ravel(), to_csc(J)
        gf = np.array(D["grad_f"](V, P)[1]).ravel()
        Hu = to_csc(D["hess_lag"](V, P, 1.0, lg))
        t1 = time.perf_counter()
        Wg, Wx = np.flatnonzero(upg | dng), np.flatnonzero(upx | dnx)
        tg, tx = np.where(upg, ubg, lbg), np.where(upx, ubx, lbx)
        E = sp.csr_matrix((np.ones(Wx.size), (np.arange(Wx.size), Wx)), shape=(Wx.size, n))
        A = sp.vstack([J[Wg], E]).tocsc()
        K = sp.bmat([[Hu + sp.triu(Hu, 1).T, A.T], [A, None]], format="csc")
        rhs = np.concatenate([-gf, tg[Wg] - g[Wg], tx[Wx] - V[Wx]])
        t2 = time.perf_counter()
        try:
            sol = sla.splu(K, permc_spec="COLAMD").solve(rhs)
        except RuntimeError as err:  # a singular working set
            yield t1 - t0, t2 - t1, time.perf_counter() - t2, (f"LU failed: {err}", np.inf)
            return
        t3 = time.perf_counter()
        V = V + sol[:n]
        lg, lx = np.zeros(m), np.zeros(n)
        lg[Wg], lx[Wx] = sol[n : n + Wg.size], sol[n + Wg.size :]
        yield t1 - t0, t2 - t1, t3 - t2, rp.check(V, lbx, ubx)
        if update:
            g = np.array(D["jac_g"](V, P)[0]).ravel()
            wg = ~eqg & ((upg & (lg < 0)) | (dng & (lg > 0)))
            wx = ~eqx & ((upx & (lx < 0)) | (dnx & (lx > 0)))
            upg = eqg | (upg & ~wg) | (g > ubg)
            dng = ~upg & ((dng & ~wg) | (g < lbg))
            upx = eqx | (upx & ~wx) | (V - ubx > 1e-12)
            dnx = ~upx & ((dnx & ~wx) | (lbx - V > 1e-12))
            lg[wg], lx[wx] = 0.0, 0.0


def ipopt_rows(problem, plan, times) -> dict:
    """The second table's rows (module docstring): name -> [(cpu ms, wall ms, passed)]."""
    from casroll.ocp import checks

    system = problem.system
    rp = Replanner(problem, plan, 1e-3, period=0.1, window=1.0, N=20)
    rp.setup()
    red = rp.window_nlp
    nlp = red._built[0]
    solvers = {}
    for k in (1, 2, 3, None):
        opts = rp.planner._options(True, None, nlp["derivatives"])
        opts["ipopt"]["mumps_pivot_order"] = red.pivot_order
        if k is not None:
            opts["ipopt"].update(max_iter=k, acceptable_iter=k + 1)
        name = f"probe_k{k or 0}"
        solvers[k] = checks.nlpsol(name, nlp["nlp"], opts)
    iv, ig = red.var_index, red.row_index
    rows: dict = {}
    rng = np.random.default_rng(0)
    for t in times:
        xm = plan.state([t])[0].copy()
        xm[system.layout.x["X2"]] += rng.normal(0, 0.5e-3, 3)  # the object's position
        args, warm = rp.window_args(t, xm)
        if warm:
            r = {"p": args["p"], "lbx": args["lbx"][iv], "ubx": args["ubx"][iv]}
            r.update(lbg=args["lbg"][ig], ubg=args["ubg"][ig], x0=args["x0"][iv])
            r.update(lam_x0=args["lam_x0"][iv], lam_g0=args["lam_g0"][ig])
            for k, S in solvers.items():
                t0, c0 = time.perf_counter(), time.process_time()
                sol = S(**r)
                V = red.expand(np.array(sol["x"]).ravel(), args["lbx"][: red.lift.size1_out(0)])
                ok = rp.check(V, args["lbx"], args["ubx"]) is None
                label = (
                    f"IPOPT stopped after {k} iteration{'s' if k > 1 else ''}, then the check"
                    if k is not None
                    else "IPOPT on to tol (stop_at_check=False), then the check"
                )
                rows.setdefault(label, []).append(
                    (1e3 * (time.process_time() - c0), 1e3 * (time.perf_counter() - t0), ok)
                )
        t0, c0 = time.perf_counter(), time.process_time()
        rp.replan(t, xm)
        if warm:
            its = rp.last.meta["iterations"]
            rows.setdefault("re-planner default (stop at the check), all in", []).append(
                (1e3 * (time.process_time() - c0), 1e3 * (time.perf_counter() - t0), True, its)
            )
    return rows


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ipopt", action="store_true", help="the second table only")
    if ap.parse_args().ipopt:
        logging.basicConfig(level=logging.WARNING)
        system = paper_system()
        problem = grasp_adaptation_problem(system, N=40)
        plan = GraspPlanner(problem, quiet=True).solve()
        rows = ipopt_rows(problem, plan, np.arange(0.1, 2.0, 0.1))
        w = max(map(len, rows))
        print(f"{'path':{w}s} | CPU ms: median p90 | wall ms: median p90 | windows passing")
        print("-" * (w + 62))
        for name, vals in rows.items():
            a = np.array([v[:3] for v in vals], float)
            its = [v[3] for v in vals if len(v) > 3]
            extra = (
                f" (iterations median {np.median(its):.0f}, {min(its)}-{max(its)})" if its else ""
            )
            print(
                f"{name:{w}s} | {np.median(a[:, 0]):7.1f} {np.percentile(a[:, 0], 90):6.1f} | "
                f"{np.median(a[:, 1]):7.1f} {np.percentile(a[:, 1], 90):6.1f} | "
                f"{int(a[:, 2].sum()):2d} of {len(a):2d}{extra}"
            )
        return
    logging.basicConfig(level=logging.WARNING)
    system = paper_system()
    problem = grasp_adaptation_problem(system, N=40)
    plan = GraspPlanner(problem, quiet=True).solve()
    rp = Replanner(problem, plan, 1e-3, period=0.1, window=1.0, N=20)
    rp.setup()
    rng = np.random.default_rng(0)
    rows = {}  # name -> list of (ms, passed, worst)
    for t in np.arange(0.1, 1.0, 0.1):
        xm = plan.state([t])[0].copy()
        xm[system.layout.x["X2"]] += rng.normal(0, 0.5e-3, 3)  # the object's position
        x0 = rp.consistent(xm)
        lbx, ubx = rp.bounds(t, x0)
        warm = rp._warm(x0)
        if warm is not None:
            V0 = np.clip(warm["x0"], lbx, ubx)
            lg0, lx0 = (np.array(warm[k], float).ravel() for k in ("lam_g0", "lam_x0"))
            for how in ("fixed", "pdas"):
                total = 0.0
                for k, (te, ta, tl, worst) in enumerate(
                    newton(rp, V0, lg0, lx0, lbx, ubx, how == "pdas")
                ):
                    total += te + ta + tl
                    row = rows.setdefault(f"Newton {how}, after step {k + 1}", [])
                    row.append((1e3 * total, worst is None, 0.0 if worst is None else worst[1]))
                    parts = rows.setdefault(f"  one step ({how}): eval / KKT assembly / LU", [])
                    parts.append((1e3 * te, 1e3 * ta, 1e3 * tl))
        tic = time.perf_counter()
        try:
            rp.replan(t, xm)
            ok = True
        except RuntimeError:
            ok = False
        if warm is not None:
            rows.setdefault("IPOPT warm re-plan (reference), all in", []).append(
                (1e3 * (time.perf_counter() - tic), ok, 0.0)
            )
    w = max(map(len, rows))
    print(f"{'path':{w}s} | median wall ms | windows passing the check | worst violation")
    print("-" * (w + 66))
    for name, vals in rows.items():
        a = np.array(vals)
        if "one step" in name:
            ms = " / ".join(f"{np.median(a[:, i]):.1f}" for i in range(3))
            print(f"{name:{w}s} | {ms}")
        else:
            print(
                f"{name:{w}s} | {np.median(a[:, 0]):14.1f} | {int(a[:, 1].sum()):2d} of {len(a):2d}"
                f"{'':14s}| {a[:, 2].max():.2g}"
            )


if __name__ == "__main__":
    main()
