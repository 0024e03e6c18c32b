"""Reading a solved collocation NLP of :class:`~ocp.solve.GraspPlanner`: the plan, its cost
terms and accelerations, and the names of constraint rows (violated, binding).

:class:`PlanReading` is a base class of :class:`~ocp.solve.GraspPlanner` (its methods are
the planner's: ``planner.violations(...)``, ``planner.constraint_name(i)``, ...). It reads
only these attributes of the planner: ``problem``, ``collocation``, ``transcription``,
``model``, ``layout``, ``max_iter``, ``evaluation_used``, the row names ``_path_rows``
and ``_end_rows`` and ``mapped_readout`` (the model's pointwise Functions, mapped).
"""

from __future__ import annotations

import json
import logging
from functools import cached_property

import numpy as np

from casroll.codegen.loader import DirectFunction
from casroll.model.layout import LAMBDA

from .diagnostics import state_labels, tau_labels
from .plan import Plan
from .terms import cost_values, single_cost_values, single_time_rows

__all__ = ["PlanReading"]

log = logging.getLogger("ocp.solve")  # the planner's logger (messages of a solve)


class PlanReading:
    """The solution-reading methods of :class:`~ocp.solve.GraspPlanner` (module docstring)."""

    def violations(self, g, lbg, ubg, top: int = 5) -> list[tuple[str, float]]:
        """The ``top`` most violated constraints as ``(name, violation)``, worst first."""
        v = np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)
        order = np.argsort(-v)[:top]
        return [(self.constraint_name(int(i)), float(v[i])) for i in order if v[i] > 0]

    def worst_violation(
        self, g, lbg, ubg, V, lbx, ubx, tol: float, rows=None, variables=None
    ) -> tuple[str, float] | None:
        """The plan check's verdict: None if every row ``g`` holds within ``[lbg, ubg]``
        and every variable ``V`` within ``[lbx, ubx]`` to ``tol``, else the worst
        ``(name, violation)`` (a variable bound only if worse than every row). ``rows`` /
        ``variables`` give the full window's index of each entry when ``g`` / ``V`` are a
        subset of its rows / variables (:class:`ocp.reduced.ReducedWindow`), for the names."""
        vg = np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)
        vx = np.maximum(lbx - V, 0) + np.maximum(V - ubx, 0)
        i, j = int(np.argmax(vg)), int(np.argmax(vx))
        if max(vg[i], vx[j]) <= tol:
            return None
        if vx[j] > vg[i]:
            k = j if variables is None else int(variables[j])
            return (f"variable bound {k}", float(vx[j]))
        return (self.constraint_name(i if rows is None else int(rows[i])), float(vg[i]))

    def binding(self, g, lbg, ubg, tol: float = 1e-6) -> list[tuple[str, int]]:
        """Inequality constraints at (or beyond) a bound, grouped by kind: ``(name, count)``.

        Names without the interval and point, most frequent first.
        """
        ineq = lbg < ubg
        at = ineq & ((g <= lbg + tol) | (g >= ubg - tol))
        counts: dict[str, int] = {}
        for i in np.flatnonzero(at):
            name = self.constraint_name(int(i)).split(", interval")[0]
            counts[name] = counts.get(name, 0) + 1
        return sorted(counts.items(), key=lambda kv: -kv[1])

    def constraint_name(self, i: int) -> str:
        """Human name of constraint row ``i``, e.g. 'friction cone at contact 1, interval 12,
        collocation point 2' (intervals and points counted from 1)."""
        n_con = self.transcription.n_con
        if i >= n_con:  # the user's constraints at one time (ocp.terms), last
            return single_time_rows(self.problem, self.transcription)[0][i - n_con]
        loc = self.transcription.locate(i)
        k = loc["interval"] + 1
        if loc["block"] == "defect":
            return (
                f"collocation defect of {state_labels(self.layout)[loc['row']]}, interval {k}, "
                f"collocation point {loc['point'] + 1}"
            )
        if loc["block"] == "continuity":
            return (
                f"continuity of {state_labels(self.layout)[loc['row']]} at the end of interval {k}"
            )
        tr = self.transcription
        rows = self._path_rows if loc["block"] == "path" else self._end_rows
        if (
            loc["block"] == "path"
            and tr.ends_moved
            and loc["point"] == tr.d - 1
            and loc["row"] in tr.end_rows
        ):
            return f"{rows[loc['row']]}, at the end of interval {k}"
        return f"{rows[loc['row']]}, interval {k}, collocation point {loc['point'] + 1}"

    def _plan(self, sol, status, st, solve_s, setup_s, warm, kind) -> Plan:
        pb, tr = self.problem, self.transcription
        V = np.array(sol["x"]).ravel()
        X, Xc, Lam = tr.unpack(V)
        K = tr.N * tr.d
        A = self.accelerations(X, Xc)
        tau = self._readout_direct("arm_forces", K).matrices(Xc, A, Lam)[0].T
        iters = int(st.get("iter_count", -1))
        if not 0 <= iters <= self.max_iter:  # not set when IPOPT did not start
            iters = -1
        terms = {**self.cost_terms(Xc, A, Lam), **single_cost_values(self, V)}
        over = np.abs(tau) > np.asarray(pb.tau_max) * (1 + 1e-6)
        if np.any(over) and status == "Solve_Succeeded":
            k, i = np.argwhere(over)[0]
            log.warning(
                "plan exceeds the bound on %s between the points where it is enforced "
                "(|tau| = %.4g > %.4g at t = %.3f s); refine the grid (N)",
                tau_labels(self.layout)[i],
                abs(tau[k, i]),
                pb.tau_max[i],
                tr.t_colloc(pb.T)[k],
            )
        meta = {
            "scheme": self.collocation.scheme,
            "degree": tr.d,
            "N": tr.N,
            "T": pb.T,
            "status": status,
            "success": status == "Solve_Succeeded",
            "iterations": iters,
            "solve_time_s": solve_s,
            "setup_time_s": setup_s,
            "warm_start": kind,
            "warm_solver": warm,
            "evaluation": self.evaluation_used,
            "cost": float(sol["f"]),
            "cost_terms": terms,
            "torque_bounds_ok_all_points": bool(not np.any(over)),
            "n_variables": tr.n_var,
            "n_constraints": int(self._g_bounds[0].size),
            "problem": json.loads(self._described[0]),
            "layout": json.loads(self._described[1]),
        }
        return Plan(
            t=tr.t_nodes(pb.T),
            t_colloc=tr.t_colloc(pb.T),
            X=X.T,
            Xc=Xc.T,
            a=A.T,
            lam=Lam.T,
            tau=tau,
            V=V,
            lam_x=np.array(sol["lam_x"]).ravel(),
            lam_g=np.array(sol["lam_g"]).ravel(),
            meta=meta,
        )

    def _readout_direct(self, role: str, n: int) -> DirectFunction:
        """``mapped_readout(role, n)`` on preallocated buffers (built once per ``(role,
        n)``): the same compiled (or VM) Function, so the same numbers, without casadi's
        per-call conversion of the arguments (0.3 ms of a re-plan's read-out)."""
        fns = self.__dict__.setdefault("_readout_direct_fns", {})
        if (role, n) not in fns:
            fns[role, n] = DirectFunction(self.mapped_readout(role, n))
        return fns[role, n]

    @cached_property
    def _described(self) -> tuple[str, str]:
        """The problem's and the layout's JSON summaries as JSON text (both frozen:
        computed once; each plan's meta gets its own copy, read back from the text: 0.3
        ms against 1.2 ms for a deep copy of the dicts, per re-plan)."""
        return json.dumps(self.problem.describe()), json.dumps(self.layout.describe())

    def accelerations(self, X, Xc) -> np.ndarray:
        """``a = nu'`` (nnu, N d) at the collocation points from the ``nu`` polynomials."""
        tr, c = self.transcription, self.collocation
        h = self.problem.T / tr.N
        nu = self.layout.x["nu"]
        d = tr.d
        nodes = np.concatenate(  # (nnu, N, d + 1): [X_k, Xc_k1 .. Xc_kd] of every interval
            [X[nu, : tr.N, None], Xc[nu].reshape(-1, tr.N, d)], axis=2
        )
        return np.einsum("ikj,jr->ikr", nodes, c.C / h).reshape(-1, tr.N * d)

    def cost_terms(self, Xc, A, Lam) -> dict[str, float]:
        """Each cost term integrated with the collocation quadrature."""
        pb, tr = self.problem, self.transcription
        W, ell, w = pb.weight, pb.weights.length, pb.weights
        h = pb.T / tr.N
        q = np.tile(tr.collocation.B, tr.N) * h
        fn = -Lam[LAMBDA.indices(("F1z", "F2z"))]
        mz = Lam[LAMBDA.indices(("M1z", "M2z"))]
        v2, v4 = self.layout.U.indices(("v2", "v4"))
        Ud = self._readout_direct("contact_rates", Xc.shape[1]).matrices(Xc)[0]
        return {
            "force": float(w.force * q @ np.sum((fn / W) ** 2, axis=0)),
            "moment": float(w.moment * q @ np.sum((mz / (W * ell)) ** 2, axis=0)),
            "accel": float(q @ (w.accel_for(self.layout.nnu) @ A**2)),
            "turn": float(w.turn * q @ (0.5 * (Ud[v2] + Ud[v4])) ** 2),
            **cost_values(self, Xc, A, Lam, q),  # the user's cost terms (ocp.terms)
        }
