"""Probe (issue 13, item 3): what fatrop's stage-wise linear algebra would cost per
iteration if the collocation states were condensed per interval. Prints one table.

fatrop's Riccati recursion works on dense stage blocks, so its cost per iteration
depends on the stage dimensions (states nx, controls nu, stage rows ng, N), not on the
values. The window NLP (Radau 3, N = 20) has nx = 38 node states and nu = 138 "controls"
per stage (3 collocation states of 38 and 3 x 8 forces) with 126 stage rows (84
collocation defects, 30 path rows, 12 torque rows) besides the 38 gap-closing rows.
Condensing the collocation states per interval (solving the 84 defects for them inside
the stage function, as a multiple-shooting integrator would) leaves nu = 54 (3 x 10
accelerations, 3 x 8 forces) and 42 stage rows. This probe solves random convex
stage-structured QPs of both shapes with fatrop (``structure_detection = manual``;
x_{k+1} = A_k x_k + B_k u_k, box-bounded rows G_k [x_k; u_k], a quadratic cost), and
reports fatrop's own linear-algebra time (``compute_sd_time``) per iteration (the first
of seeds 0-4 that fatrop solves: some random instances stall). The
uncondensed shape calibrates it against the real window (~88 ms per iteration at N = 20,
176 ms at N = 40, ``benchmarks/bench_ocp.py``); the condensed one is an estimate of the
floor of a condensed formulation's iteration, not a solve of the window NLP itself (the
condensing -- a Newton solve of the defects per interval and its sensitivities -- is not
built). Run: ``python3 benchmarks/probe_condensed.py [--N 20]``.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import casadi as ca
import numpy as np

SHAPES = (
    ("as transcribed (x 38, u 138, 84 equality + 42 box rows)", 38, 138, 84, 42),
    ("condensed (x 38, u 54, 42 box rows)", 38, 54, 0, 42),
)


def solve_shape(N: int, nx: int, nu: int, n_eq: int, n_box: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    xs = [ca.MX.sym(f"x{k}", nx) for k in range(N + 1)]
    us = [ca.MX.sym(f"u{k}", nu) for k in range(N)]
    V, g, lbg, ubg = [], [], [], []
    J = 0
    for k in range(N):
        A = 0.9 * np.eye(nx) + 0.02 * rng.normal(size=(nx, nx))  # stable
        B = 0.1 * rng.normal(size=(nx, nu)) / np.sqrt(nu)
        V += [xs[k], us[k]]
        g.append(xs[k + 1] - (ca.mtimes(A, xs[k]) + ca.mtimes(B, us[k])))  # gap closing
        lbg.append(np.zeros(nx))
        ubg.append(np.zeros(nx))
        z = ca.vertcat(xs[k], us[k])
        if n_eq:
            E = rng.normal(size=(n_eq, nx + nu)) / np.sqrt(nx + nu)
            g.append(ca.mtimes(E, z))
            e = 0.1 * rng.normal(size=n_eq)
            lbg.append(e)
            ubg.append(e)
        G = rng.normal(size=(n_box, nx + nu)) / np.sqrt(nx + nu)
        g.append(ca.mtimes(G, z))
        lbg.append(-np.ones(n_box))
        ubg.append(np.ones(n_box))
        q = rng.normal(size=nx + nu)
        J = J + ca.sumsqr(z) + ca.dot(ca.DM(q), z)  # some box rows active
    V.append(xs[N])
    J = J + ca.sumsqr(xs[N])
    x0 = rng.normal(size=nx) * 0.1
    g.insert(0, xs[0] - x0)  # fix the initial state (as the window's first node)
    lbg.insert(0, np.zeros(nx))
    ubg.insert(0, np.zeros(nx))
    # fatrop's manual layout: the initial-state rows belong to stage 0's constraints
    ng = [n_eq + n_box + nx] + [n_eq + n_box] * (N - 1) + [0]
    # move the x0 rows after stage 0's gap-closing rows (fatrop's order per stage)
    g = [g[1], g[0], *g[2:]]
    lbg = [lbg[1], lbg[0], *lbg[2:]]
    ubg = [ubg[1], ubg[0], *ubg[2:]]
    nlp = {"x": ca.vertcat(*V), "f": J, "g": ca.vertcat(*g)}
    opts = {
        "structure_detection": "manual",
        "N": N,
        "nx": [nx] * (N + 1),
        "nu": [nu] * N + [0],
        "ng": ng,
        "fatrop": {"print_level": 0, "tol": 1e-8, "max_iter": 200},
        "print_time": False,
    }
    S = ca.nlpsol("probe", "fatrop", nlp, opts)
    S(x0=0, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    st = S.stats()
    fs = st.get("fatrop", {})
    its = int(st.get("iter_count", 0)) or 1
    return {
        "success": bool(st.get("success")),
        "status": st.get("return_status"),
        "iterations": its,
        "sd_ms": 1e3 * fs.get("compute_sd_time", float("nan")) / its,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=20)
    args = ap.parse_args(argv)
    rows = []
    for label, *dims in SHAPES:
        for seed in range(5):  # the first random instance that fatrop solves
            r = solve_shape(args.N, *dims, seed=seed)
            if r["success"]:
                break
        rows.append((f"{label}, seed {seed}", r))
    w = max(len(r[0]) for r in rows)
    print(
        f"{'stage shape, N = ' + str(args.N):{w}s} | iterations | "
        "fatrop linear algebra ms/iteration"
    )
    print("-" * (w + 50))
    for label, r in rows:
        ok = "" if r["success"] else f" (not converged: status {r['status']})"
        print(f"{label:{w}s} | {r['iterations']:10d} | {r['sd_ms']:8.1f}{ok}")


if __name__ == "__main__":
    main()
