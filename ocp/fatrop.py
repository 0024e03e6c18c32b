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

Derivatives. CasADi's fatrop interface has no ``jac_g``/``grad_f``/``hess_lag`` options
(as IPOPT's has), but ``nlpsol``'s ``cache`` option prepopulates the Functions it would
otherwise build by differentiating the NLP's MX graph: ``nlp_f``, ``nlp_g``,
``nlp_grad_f``, ``nlp_jac_g`` and ``nlp_hess_l`` (the gradient of the Lagrangian and its
full symmetric Hessian). With ``derivatives="planner"`` (the default) they are the
planner's derivatives, assembled from its per-interval Functions -- compiled C
(:mod:`ocp.compiled`) when a compiler works, as for IPOPT -- and permuted into the stage
order: the same Hessian IPOPT uses (the torque rows' curvature left out, see
``GraspPlanner.torque_curvature``), and CasADi's setup no longer grows with ``N``.
``derivatives="ad"`` is the former path: CasADi differentiates the MX graph itself and
evaluates in its virtual machine.

Measured (cold solve of the paper-sized re-plan window, quiet 2-vCPU Xeon): the same
optimum as IPOPT's (relative 3e-8), 30 iterations, ~3 s, of which the evaluations take
~0.15 s: the rest is fatrop's Riccati recursion, ~95 ms per iteration with ``nu = 138``
controls per stage, because the bundled ``libblasfeo`` is BLASFEO's GENERIC target (4x4
C kernels, no AVX). Radau only (with Legendre the object path at the interval end
couples a stage's rows to the next node).
"""

from __future__ import annotations

import time
from functools import cached_property

import casadi as ca
import numpy as np

from .collocation import Collocation
from .plan import Plan
from .problem import GraspPlanProblem

__all__ = ["DERIVATIVES", "FatropPlanner"]

#: How fatrop gets the NLP's derivatives (:class:`FatropPlanner`).
DERIVATIVES = ("planner", "ad")


class FatropPlanner:
    """``problem`` on the stage layout, solved by fatrop.

    Parameters
    ----------
    problem, collocation : as :class:`~ocp.solve.GraspPlanner` (Radau only).
    tol, max_iter : fatrop's tolerance and iteration limit.
    derivatives : str
        ``"planner"`` (default): the planner's derivative Functions (``jac_g``,
        ``grad_f``, ``hess_lag``, assembled from its per-interval Functions) handed to
        fatrop through ``nlpsol``'s ``cache`` (module docstring); ``"ad"``: CasADi
        differentiates the NLP's MX graph itself (in the VM; setup grows with ``N``).
    evaluation : str
        The planner's per-interval Functions: ``"compiled"`` (default; the SX virtual
        machine if no C compiler works) or ``"vm"`` (see ``GraspPlanner.evaluation``).
    """

    def __init__(
        self,
        problem: GraspPlanProblem,
        collocation: Collocation | None = None,
        tol: float = 1e-8,
        max_iter: int = 500,
        derivatives: str = "planner",
        evaluation: str = "compiled",
    ) -> None:
        from .solve import GraspPlanner  # (ocp.solve does not import this module)

        collocation = collocation or Collocation()
        if collocation.scheme != "radau":
            raise ValueError("FatropPlanner: Radau collocation only (see the module docstring)")
        if derivatives not in DERIVATIVES:
            raise ValueError(
                f"FatropPlanner: derivatives must be one of {DERIVATIVES}, got {derivatives!r}"
            )
        if derivatives == "ad":
            evaluation = "vm"  # CasADi's own derivatives of the SX graph
        single = [t.name for t in (*problem.costs, *problem.constraints) if t.at is not None]
        if single:
            raise ValueError(
                f"FatropPlanner: the problem has terms at one time ({', '.join(single)}), "
                "which fatrop's stage structure does not hold: solve it with GraspPlanner"
            )
        self.planner = GraspPlanner(
            problem, collocation, quiet=True, evaluation=evaluation, share_nodes=False
        )
        self.derivatives = derivatives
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
        if self.derivatives == "planner":
            opts["cache"] = self._cache(Vf, P)
        return ca.nlpsol(f"{pb.name}_fatrop", "fatrop", nlp, opts)

    def _cache(self, Vf: ca.MX, P: ca.MX) -> dict[str, ca.Function]:
        """The Functions fatrop's ``nlpsol`` would derive, from the planner's compiled
        derivatives in the stage order (``Vf``: the permuted decision vector)."""
        pl = self.planner
        tr = pl.transcription
        perm, cperm = self._order
        d = pl._nlp["derivatives"]
        V = Vf[np.argsort(perm).tolist()]
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", tr.n_con)  # in fatrop's row order
        g, J = d["jac_g"](V, P)
        g, J = g[cperm.tolist()], J[cperm.tolist(), :][:, perm.tolist()]
        f, grad = d["grad_f"](V, P)
        grad = grad[perm.tolist()]
        lam_nlp = lam_g[np.argsort(cperm).tolist()]
        Hu = d["hess_lag"](V, P, lam_f, lam_nlp)  # upper triangle, NLP order
        H = Hu + Hu.T - ca.diag(ca.diag(Hu))
        H = H[perm.tolist(), :][:, perm.tolist()]
        xp = ["x", "p"]
        return {
            "nlp_f": ca.Function("nlp_f", [Vf, P], [f], xp, ["f"]),
            "nlp_g": ca.Function("nlp_g", [Vf, P], [g], xp, ["g"]),
            "nlp_grad_f": ca.Function("nlp_grad_f", [Vf, P], [grad], xp, ["grad_f_x"]),
            "nlp_jac_g": ca.Function("nlp_jac_g", [Vf, P], [g, J], xp, ["g", "jac_g_x"]),
            "nlp_hess_l": ca.Function(
                "nlp_hess_l",
                [Vf, P, lam_f, lam_g],
                [lam_f * grad + ca.mtimes(J.T, lam_g), H],
                [*xp, "lam_f", "lam_g"],
                ["grad_gamma_x", "hess_gamma_x_x"],
            ),
        }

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
        plan.meta["fatrop_derivatives"] = self.derivatives
        plan.meta["evaluation"] = self.planner.evaluation_used
        return plan
