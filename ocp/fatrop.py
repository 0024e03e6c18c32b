"""The planner's NLP solved with fatrop (bundled with CasADi 3.8), for comparison.

fatrop is an interior-point method that factorizes the KKT system stage by stage (a
Riccati recursion with dense BLASFEO blocks) instead of IPOPT's general sparse LDL^T. It
needs the NLP in its stage layout: variables ``[x_0, u_0, x_1, u_1, .., x_N]`` and, per
stage, the gap-closing rows ``x_{k+1} - F(x_k, u_k) = 0`` first, then the stage's other
constraints. Here ``x_k`` is the node state ``X[:, k]`` (38) and ``u_k`` the interval's
collocation states and contact forces (``nx d + nw d``); the transcription keeps the node
states as variables (``share_nodes=False``, continuity ``x_{k+1} - sum_j D_j X_j = 0`` as
the gap-closing rows), which has the same optimum as the planner's default layout.
:class:`FatropPlanner` permutes the variables and constraints of that NLP into fatrop's
order and reuses the planner's bounds, guess and post-processing.

CasADi's fatrop interface takes no user-supplied derivative Functions (unlike IPOPT's
``grad_f``/``jac_g``/``hess_lag``): it differentiates the NLP's MX graph itself, so the
evaluations run in the virtual machine through CasADi's MX algorithmic differentiation,
and its setup grows with ``N``. That is the comparison ``benchmarks/bench_ocp.py`` makes
(fatrop's own linear-algebra time is reported apart). Radau only (with Legendre the object
path at the interval end couples a stage's rows to the next node).
"""

from __future__ import annotations

import time
from functools import cached_property

import casadi as ca
import numpy as np

from .collocation import Collocation
from .plan import Plan
from .problem import GraspPlanProblem

__all__ = ["FatropPlanner"]


class FatropPlanner:
    """``problem`` on the stage layout, solved by fatrop.

    Parameters
    ----------
    problem, collocation : as :class:`~ocp.solve.GraspPlanner` (Radau only).
    tol, max_iter : fatrop's tolerance and iteration limit.
    """

    def __init__(
        self,
        problem: GraspPlanProblem,
        collocation: Collocation | None = None,
        tol: float = 1e-8,
        max_iter: int = 500,
    ) -> None:
        from .solve import GraspPlanner  # (ocp.solve does not import this module)

        collocation = collocation or Collocation()
        if collocation.scheme != "radau":
            raise ValueError("FatropPlanner: Radau collocation only (see the module docstring)")
        self.planner = GraspPlanner(
            problem, collocation, quiet=True, evaluation="vm", share_nodes=False
        )
        self.tol, self.max_iter = tol, max_iter
        self.stats: dict = {}

    @cached_property
    def _order(self) -> tuple[np.ndarray, np.ndarray]:
        """Variable and constraint permutations: fatrop's entry i is the NLP's perm[i]."""
        tr = self.planner.transcription
        N, d, nx = tr.N, tr.d, tr.nx
        X, Xc, W = (a.astype(int) for a in tr.unpack(np.arange(tr.n_var, dtype=float)))
        perm = []
        for k in range(N):
            cols = slice(k * d, (k + 1) * d)
            perm += [*X[:, k], *Xc[:, cols].T.ravel(), *W[:, cols].T.ravel()]
        perm += list(X[:, N])
        ng, nres = tr.n_g_interval, tr.nres * d
        cperm = []
        for k in range(N):
            o = k * ng
            cont = range(o + nres, o + nres + nx)
            cperm += [*cont, *range(o, o + nres), *range(o + nres + nx, o + ng)]
        return np.array(perm), np.array(cperm)

    @cached_property
    def solver(self) -> ca.Function:
        pl = self.planner
        tr, pb = pl.transcription, pl.problem
        perm, cperm = self._order
        Vf = ca.MX.sym("V", tr.n_var)
        V = Vf[np.argsort(perm).tolist()]
        P = ca.MX.sym("P", pl._parameters.size)
        g, J = tr.build(V, pb.T, None, P)
        nx, nu = tr.nx, (tr.nx + tr.nw) * tr.d
        opts = {
            "structure_detection": "manual",
            "N": tr.N,
            "nx": [nx] * (tr.N + 1),
            "nu": [nu] * tr.N + [0],
            "ng": [tr.n_g_interval - nx] * tr.N + [0],
            "fatrop": {"print_level": 0, "tol": self.tol, "max_iter": self.max_iter},
            "print_time": False,
        }
        nlp = {"x": Vf, "p": P, "f": J, "g": g[cperm.tolist()]}
        return ca.nlpsol(f"{pb.name}_fatrop", "fatrop", nlp, opts)

    def setup(self) -> float:
        tic = time.perf_counter()
        self.solver  # noqa: B018
        self.planner._x_bounds_base  # noqa: B018
        self.planner._default_guess  # noqa: B018
        return time.perf_counter() - tic

    def solve(self) -> Plan:
        """Cold solve from the planner's default guess; a :class:`Plan` (``meta['solver']``)."""
        pl = self.planner
        perm, cperm = self._order
        lbx, ubx = pl._x_bounds()
        lbg, ubg = pl._g_bounds
        x0 = np.clip(pl.initial_guess(), lbx, ubx)
        tic = time.perf_counter()
        sol = self.solver(
            x0=x0[perm],
            lbx=lbx[perm],
            ubx=ubx[perm],
            lbg=lbg[cperm],
            ubg=ubg[cperm],
            p=pl._parameters,
        )
        solve_s = time.perf_counter() - tic
        st = self.solver.stats()
        self.stats = dict(st.get("fatrop", {}))
        inv, cinv = np.argsort(perm), np.argsort(cperm)
        back = {
            "x": np.array(sol["x"]).ravel()[inv],
            "f": sol["f"],
            "lam_x": np.array(sol["lam_x"]).ravel()[inv],
            "lam_g": np.array(sol["lam_g"]).ravel()[cinv],
        }
        status = "Solve_Succeeded" if st.get("success") else f"fatrop {st.get('return_status')}"
        plan = pl._plan(back, status, st, solve_s, 0.0, False, "default guess")
        plan.meta["solver"] = "fatrop"
        return plan
