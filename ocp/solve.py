"""Transcribe a :class:`~ocp.problem.GraspPlanProblem` by direct collocation; solve with IPOPT.

Point function (one collocation point, implicit form of :mod:`ocp.collocation`; ``z`` the
38 states, ``zp`` the derivative of their collocation polynomial, ``lam`` the 8 contact
forces, the only algebraic variables)::

    point(z, zp, lam, t, r (0), p) -> (res (28), L, g, g_end (12))

    a     = zp[nu]                                    nu' = a, read off the nu polynomial
    res   = zp[q, U] - [S1 nu; S2 nu]                 rolling kinematics (ocp.model)
    g     = [ (M q'' + V + G + A^T lam)[obj] / W      6   object Newton-Euler      = 0
              (mu^2 fn_k^2 - |Ft_k|^2) / W^2           2   friction cones          >= 0
              (mu_t^2 fn_k^2 - Mz_k^2) / (W l)^2 ]     2   torsion cones (if any)  >= 0
    g_end = tau / tau_max (inverse dynamics)           12  in [-1, 1]

with ``W = m |g|`` and ``q'' = S1 a + S1' nu``; ``g_end`` is enforced at the last
collocation point of each interval.

Decision vector and constraint layout: :mod:`ocp.collocation` (``nx = 38``, ``nw = 8``;
Radau shares the node states with the last collocation points). Making ``a`` the
derivative of the ``nu`` polynomial instead of a variable with a defect ``nu' - a = 0``
removes 10 variables and 10 constraints per collocation point; the solution is the same.

Derivatives: the Jacobian, gradient and Hessian of the Lagrangian are assembled from the
per-interval SX derivatives (``Transcription.derivatives``) and passed to IPOPT as
``jac_g``, ``grad_f``, ``hess_lag``; by default the torque rows' curvature is left out of
the Hessian (see ``GraspPlanner.torque_curvature``).

Simple bounds carry the linear conditions: the initial state
(``X[:, 0] = x0``), ``fn_k >= fn_min`` (``lambda``: ``F1z, F2z <= -fn_min``), the bounds on
``U`` at every node and collocation point, the goal at ``T`` (``nu = 0``, object pose,
object contact points) and the object path: the object pose ``[X2, Phi2]`` is fixed to
the path at every collocation point (Radau; the node states are the last points). On a
Legendre grid it is fixed at the first ``d - 1`` points and at the interval ends instead
of the last point (a state path at all ``d`` Gauss points leaves the end an extrapolation
whose errors ring from interval to interval). Fixed variables leave IPOPT's KKT system:
as equality rows (as it was imposed before) the path made every MUMPS factorization ~1.8x dearer
for the same optimum.

NLP parameters ``P = p (4 + nnu + 7) = [mu, w_force, w_moment, w_turn, w_accel (nnu),
theta (7)]`` and the bounds change without a rebuild; ``theta`` are the object's mass and
inertia (:class:`~ocp.model.PlanningModel`), so a model that differs only in them shares the
compiled per-interval Functions (and ``W = theta_0 |g|`` scales the rows as before).

IPOPT settings: ``constr_mult_init_max = 0`` (the default least-squares
multiplier initialisation stalls this problem), MUMPS with ``mumps_pivot_order = 5``
(METIS) and ``mumps_permuting_scaling = 0`` (>10x faster per iteration), and only
``Solve_Succeeded`` counts: "solved to acceptable level" stopped early at a worse cost, so
``acceptable_iter`` is set beyond ``max_iter``.

Evaluation and fixed cost per solve (measured with IPOPT's timing statistics
on the paper-sized plan, N = 40, CPU times on a loaded machine): the four per-interval
Functions run as compiled C (:mod:`ocp.compiled`; ``evaluation="vm"`` keeps CasADi's SX
virtual machine, the automatic fallback without a compiler): 0.07-0.09 s of function
evaluations in a cold solve instead of 1.0-1.1 s. The rest of a one-iteration warm
re-solve's 0.4-0.5 s was fixed cost:

* MUMPS: with the default pivot tolerance 1e-6 the barely regular KKT matrix of a
  converged point failed the inertia test, so IPOPT raised the tolerance and refactorized
  (4 factorizations per warm re-solve, 25 for 17 cold iterations); ``mumps_pivtol =
  1e-4`` factorizes once per iteration (same iterates and optimum). The object path as
  equality rows made each factorization ~1.8x dearer (the interval's KKT block fills in);
  as bounds (above) a factorization takes ~30 ms. The symbolic analysis (METIS) takes
  ~60 ms per solve because CasADi starts IPOPT anew (``OptimizeTNLP``) on every call: it
  cannot be kept between solves (AMD analyses in 5 ms but its factorization is dearer by
  as much);
* CasADi's ``nlp_grad`` after every solve (f, g and the multipliers recomputed by
  automatic differentiation of the NLP's MX graph, in the VM): off, IPOPT's own values
  are returned (``no_nlp_grad``);
* Python: the default guess, bounds and parameters are built once (:meth:`GraspPlanner.setup`).

Now a cold solve of this (full) NLP takes ~0.7 s of CPU and a warm re-solve ~0.12 s; the
reduced NLP the planner solves by default (``formulation``, :class:`ocp.reduced.ReducedWindow`:
the free effectors' poses eliminated, 26 states a point instead of 38) 0.26 s and 0.03 s,
to the same optimum (``benchmarks/bench_plan40.py``, README).

The solver objects are built once per planner (one IPOPT instance for cold starts, one
with the warm-start options) and reused; :meth:`GraspPlanner.replan` re-solves from a new
initial state with them (only the bounds of the first node change).
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.codegen import CodegenError
from casroll.model.layout import LAMBDA
from casroll.sim.plants import N_THETA
from casroll.sim.simulator import SimResult

from . import checks, guess
from .bounds import NlpBounds
from .collocation import Collocation, Transcription
from .compiled import compile_blocks, evaluated_blocks
from .diagnostics import (
    IterationLog,
    PlanError,
    tau_labels,
    violation_unit,
)
from .model import PlanningModel
from .plan import Plan
from .problem import GraspPlanProblem
from .solution import PlanReading
from .terms import single_time_nlp, term_rows, terms_function

__all__ = [
    "FORMULATIONS",
    "NW",
    "REDUCED_PLAN_FLAGS",
    "GraspPlanner",
    "PlanError",
    "ipopt_options",
    "solve",
]

log = logging.getLogger("ocp.solve")  # the same logger under either import name

#: Algebraic variables per collocation point: the contact forces lambda (8).
NW = LAMBDA.size
#: The fixed head of the parameter part p of the NLP parameters (then w_accel, nnu).
P_HEAD = ("mu", "w_force", "w_moment", "w_turn")
#: How the per-interval Functions are evaluated (``GraspPlanner.evaluation``).
EVALUATIONS = ("auto", "compiled", "vm")
#: Compiler flags of the reduced NLP's library when the planner solves it: ``-Og`` for
#: every block. Measured on the paper's blocks (Radau 3; AMD EPYC, gcc 12, CPU): the
#: Hessian block compiles in 2.1 s at ``-Og`` and 26.2 s at ``-O1`` (the per-role default,
#: :data:`ocp.compiled.ROLE_FLAGS`), the library in 6.1 s against 30.6 s, while a cold
#: plan at N = 40 spent 0.048 s in its evaluations against 0.047 s (0.255 / 0.262 s in
#: all, interleaved; warm 0.006 s either way) and the plan is the same to the last bit.
REDUCED_PLAN_FLAGS = "-Og -march=native -ffp-contract=off"
#: Which NLP :meth:`GraspPlanner.solve` solves (``GraspPlanner.formulation``): the reduced
#: one when the problem allows it, else the full one with a logged reason; the reduced one
#: (an error if the problem does not allow it); the full one.
FORMULATIONS = ("auto", "reduced", "full")


@dataclass(frozen=True, eq=False)
class GraspPlanner(NlpBounds, PlanReading):
    """Builds the NLP of one problem once and solves it (cold, or warm-started).

    Parameters
    ----------
    problem : GraspPlanProblem
    collocation : Collocation
        Scheme and degree (default Radau IIA, degree 3).
    max_iter : int
    tol : float
        IPOPT's ``tol``.
    quiet : bool
        No progress logging (IPOPT never prints to stdout).
    log_every : int
        Log every ``log_every``-th iteration (at INFO; DEBUG for the rest).
    parallelization : str
        ``Function.map`` parallelization of the intervals.
    ipopt_options : dict
        Extra IPOPT options (``{"max_cpu_time": 60}``, ...), overriding the defaults.
    torque_curvature : bool
        Include the second derivatives of the inverse-dynamics torque rows in the Hessian
        of the Lagrangian. Off by default: they are ~80 % of its cost and vanish whenever
        no torque bound is active (their multipliers are 0); the gradients stay exact, so
        a converged plan is an exact KKT point either way.
    warm_mu_init : float
        IPOPT's initial barrier parameter for warm starts from a plan of the same NLP
        (about where a converged cold solve ends: one or two iterations when the problem
        is unchanged; raise it, e.g. to 1e-4, after larger changes of the parameters).
    evaluation : str
        ``"compiled"``: the per-interval Functions run as C compiled once and cached by
        content hash (:mod:`ocp.compiled`); without a working C compiler the planner logs
        a warning and falls back to ``"vm"``: the same Functions in CasADi's SX virtual
        machine (same results to round-off, ~10x slower evaluations). ``"auto"``
        (default): compiled when they are small enough to compile in seconds to a couple
        of minutes (:data:`ocp.compiled.AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS`; the paper's
        model is), else the VM with a logged message.
    share_nodes : bool
        Radau: identify each node state with the interval's last collocation state
        (default; fewer variables). ``False`` keeps the node states as variables with
        continuity constraints (the same optimum; the stage layout of :mod:`ocp.fatrop`).
    formulation : str
        The NLP :meth:`solve` solves (:data:`FORMULATIONS`). ``"auto"`` (default): the
        reduced NLP of :class:`ocp.reduced.ReducedWindow` (the effectors' poses eliminated,
        lifted in closed form afterwards: 26 states a point instead of 38) when the arms
        allow it (:func:`ocp.reduced.reducible`) and the problem has no terms at one time
        (``at=``), else the full NLP with a logged reason; ``"reduced"`` insists (a
        ValueError naming what prevents it); ``"full"`` keeps the effectors' poses as
        collocated states. The plan comes back in the full NLP's layout either way
        (``plan.meta["nlp"]`` says which was solved). Both have the same optimum
        (``benchmarks/bench_plan40.py``): the cost agrees to round-off and the variables
        they share to IPOPT's tolerance; the effectors' poses differ by the full NLP's
        collocation error of their kinematics (~1e-6 on the paper's plan; they enter the
        problem only through the torque rows). Where a torque bound binds, the reduced NLP
        bounds the torques at the exact poses and the full one at its collocated ones.
        The solvers' attributes (:attr:`solver`, :attr:`warm_solver`, ``_nlp``) are the
        full NLP's; the reduced one is :attr:`reduced`.

    Notes
    -----
    The torque bounds are enforced once per interval, at its last collocation point (for
    Radau the interval's end): at every point their 12 dense rows per point nearly double
    the time per IPOPT iteration (measured on the paper-sized plan). The plan's ``tau``
    is evaluated at every collocation point and a warning is logged if a bound is
    exceeded at a point that was not constrained.
    """

    problem: GraspPlanProblem
    collocation: Collocation = field(default_factory=Collocation)
    max_iter: int = 500
    tol: float = 1e-8
    quiet: bool = False
    log_every: int = 5
    parallelization: str = "serial"
    ipopt_options: dict = field(default_factory=dict)
    torque_curvature: bool = False
    warm_mu_init: float = 1e-9
    evaluation: str = "auto"
    share_nodes: bool = True
    formulation: str = "auto"

    def __post_init__(self) -> None:
        checks.check_planner(self)  # bad settings fail here, before IPOPT is called
        if self.evaluation not in EVALUATIONS:
            raise ValueError(
                f"GraspPlanner: evaluation must be one of {EVALUATIONS}, got {self.evaluation!r}"
            )
        if self.formulation not in FORMULATIONS:
            raise ValueError(
                f"GraspPlanner: formulation must be one of {FORMULATIONS}, got {self.formulation!r}"
            )
        if not isinstance(self.share_nodes, bool):
            raise ValueError(
                f"GraspPlanner: share_nodes must be True or False, got {self.share_nodes!r}"
            )

    # ------------------------------------------------------------------ model
    @cached_property
    def model(self) -> PlanningModel:
        return PlanningModel(self.problem.system)

    @property
    def layout(self):
        """The planned system's layout (:class:`casroll.model.layout.Layout`)."""
        return self.problem.system.layout

    @property
    def n_p(self) -> int:
        """Length of the parameter part ``p = [mu, w_force, w_moment, w_turn, w_accel,
        theta]`` (``theta``: the object's mass properties, :class:`~ocp.model.PlanningModel`)."""
        return len(P_HEAD) + self.layout.nnu + N_THETA

    @cached_property
    def _path_rows(self) -> list[str]:
        """Names of the rows of the point function's ``g`` (every collocation point)."""
        pb = self.problem
        rows = [
            f"object Newton-Euler ({c})"
            for c in ("force x", "force y", "force z", "moment roll", "moment pitch", "moment yaw")
        ]
        rows += ["friction cone at contact 1", "friction cone at contact 2"]
        if pb.mu_torsion is not None:
            rows += ["torsion cone at contact 1", "torsion cone at contact 2"]
        return rows + term_rows(pb)  # the user's constraints (ocp.terms), last

    @property
    def _end_rows(self) -> list[str]:
        """Names of the rows of ``g_end`` (last collocation point of each interval)."""
        return [f"torque bound on {lab}" for lab in tau_labels(self.layout)]

    @cached_property
    def point(self) -> ca.Function:
        """The point function (see the module docstring)."""
        pb, m = self.problem, self.model
        s = m.sym
        z, lam = s["x"], s["lam"]
        lay = self.layout
        zp = ca.SX.sym("zp", lay.nx)  # derivative of the state polynomial
        a = zp[lay.x["nu"]]  # nu' = a: the accelerations are read off the nu polynomial
        t = ca.SX.sym("t")
        r = ca.SX.sym("r", 0)  # no point data: the object path is a bound (module docstring)
        p = ca.SX.sym("p", self.n_p)
        mu, w_force, w_moment, w_turn = (p[i] for i in range(len(P_HEAD)))
        w_accel = p[len(P_HEAD) : len(P_HEAD) + lay.nnu]
        theta = p[len(P_HEAD) + lay.nnu :]  # the object's mass properties: an input
        W = m.weight_of(theta)
        ell = pb.weights.length
        fn = -lam[LAMBDA.indices(("F1z", "F2z"))]
        ft2 = ca.vertcat(ca.sumsqr(lam[LAMBDA["Ft1"]]), ca.sumsqr(lam[LAMBDA["Ft2"]]))
        mz = lam[LAMBDA.indices(("M1z", "M2z"))]
        Ud = m.contact_rates(z)
        turn = 0.5 * (Ud[lay.U.index("v2")] + Ud[lay.U.index("v4")])
        L = (
            w_force * ca.sumsqr(fn / W)
            + w_moment * ca.sumsqr(mz / (W * ell))
            + ca.dot(w_accel, a**2)
            + w_turn * turn**2
        )
        g = [m.newton_euler(z, a, lam, theta) / W, (mu**2 * fn**2 - ft2) / W**2]
        if pb.mu_torsion is not None:
            g.append((pb.mu_torsion**2 * fn**2 - mz**2) / (W * ell) ** 2)
        if pb.costs or pb.constraints:  # the user's terms of the named point (ocp.terms)
            L_user, g_user, _ = terms_function(pb)(z, a, lam, t)
            L, g = L + L_user, [*g, g_user]
        qU = slice(lay.x["q"].start, lay.x["U"].stop)
        res = zp[qU] - m.rates(z, a)[qU]  # q' = S1 nu, U' = S2 nu
        return ca.Function(
            f"{pb.system.name}_plan_point",
            [z, zp, lam, t, r, p],
            [res, L, ca.vertcat(*g), m.arm_forces(z, a, lam) / ca.DM(pb.tau_max)],
            ["z", "zp", "lam", "t", "r", "p"],
            ["res", "L", "g", "tau"],
        )

    @cached_property
    def transcription(self) -> Transcription:
        return Transcription(
            self.point,
            self.problem.N,
            self.collocation,
            self.parallelization,
            no_curvature_end=not self.torque_curvature,
            share_nodes=self.share_nodes,
        )

    # ------------------------------------------------------------------ NLP
    @cached_property
    def blocks(self) -> dict[str, ca.Function]:
        """The per-interval Functions the NLP evaluates, by role (compiled or SX).

        ``transcription.blocks`` compiled to C (:func:`ocp.compiled.compile_blocks`) when
        :attr:`evaluation` asks for it and a compiler works, else the SX Functions
        themselves; :attr:`evaluation_used` says which.
        """
        name = re.sub(r"\W", "_", f"{self.problem.system.name}_plan")
        functions, mode, built = evaluated_blocks(
            self.transcription.blocks, name, self.evaluation, self.quiet
        )
        return self._set_used(mode, functions, built)

    @cached_property
    def readout(self) -> dict[str, ca.Function]:
        """The pointwise model Functions that read a solution (``arm_forces``,
        ``contact_rates``, ``output_ii``, ``rates`` of :class:`~ocp.model.PlanningModel`), compiled
        like :attr:`blocks` (one small library, ~1 s of gcc once, then cached) when the
        evaluation is compiled, else the SX Functions: the plan's torques and cost terms
        and the re-plan's reference are evaluated with them (2-3x faster than the VM)."""
        m = self.model
        fns = {
            "arm_forces": m.arm_forces,
            "contact_rates": m.contact_rates,
            "output_ii": m.output_ii,
            "rates": m.rates,
        }
        if self.evaluation_used != "compiled":
            return fns
        name = re.sub(r"\W", "_", f"{self.problem.system.name}_plan_readout")
        try:
            return compile_blocks(fns, name, quiet=self.quiet).functions
        except CodegenError as err:
            log.warning("planner: cannot compile the read-out functions (%s); using the VM", err)
            return fns

    def mapped_readout(self, role: str, n: int) -> ca.Function:
        """:attr:`readout` ``[role]`` mapped over ``n`` points (built once per ``n``)."""
        maps = self.__dict__.setdefault("_readout_maps", {})
        if (role, n) not in maps:
            maps[role, n] = self.readout[role].map(n)
        return maps[role, n]

    def _set_used(self, mode: str, functions: dict, built=None) -> dict:
        object.__setattr__(self, "_evaluation_used", mode)
        object.__setattr__(self, "_compiled", built)
        return functions

    @property
    def evaluation_used(self) -> str:
        """``"compiled"``, ``"vm"`` or ``"vm (no compiled code)"`` (after the build; or, for
        a planner whose NLP is solved as another transcription's, the mode of that one's
        blocks, set there: :class:`ocp.reduced.ReducedWindow`)."""
        if "_evaluation_used" not in self.__dict__:
            self.blocks  # noqa: B018
        return self._evaluation_used

    @cached_property
    def _nlp(self) -> dict:
        """The NLP and its derivative Functions (assembled from the per-interval ones)."""
        base = self.transcription.nlp(self.problem.T, self.n_p, self.blocks)
        return single_time_nlp(self, base)  # the user's terms at one time (ocp.terms)

    def _options(self, warm: bool, callback, derivatives: dict | None = None) -> dict:
        """nlpsol options of a cold or warm solve; ``derivatives`` replaces the NLP's
        derivative Functions (those of another transcription of the same problem:
        :class:`ocp.reduced.ReducedWindow`)."""
        ip = ipopt_options(self.max_iter, self.tol)
        if warm:
            ip.update(
                {
                    "warm_start_init_point": "yes",
                    "mu_init": self.warm_mu_init,
                    "warm_start_bound_push": 1e-9,
                    "warm_start_slack_bound_push": 1e-9,
                    "warm_start_mult_bound_push": 1e-9,
                }
            )
        ip.update(self.ipopt_options)
        # f, g and the multipliers as IPOPT returns them: CasADi would otherwise evaluate
        # "nlp_grad" after every solve, by automatic differentiation of the NLP's MX graph
        # (in the virtual machine, and impossible through the compiled interval Function).
        no_grad = {"no_nlp_grad": True, "calc_f": False, "calc_g": False}
        no_grad.update(calc_lam_x=False, calc_lam_p=False)
        fns = self._nlp["derivatives"] if derivatives is None else derivatives
        opts = {"ipopt": ip, "print_time": False, **no_grad, **fns}
        if callback is not None:
            opts["iteration_callback"] = callback
        return opts

    def _make_solver(self, warm: bool) -> tuple[ca.Function, IterationLog | None, float]:
        tic = time.perf_counter()
        nlp = self._nlp
        cb = None
        if not self.quiet:
            lbg, ubg = self._g_bounds
            cb = IterationLog(
                self.transcription.n_var,
                len(lbg),
                nlp["nlp"]["p"].numel(),
                lbg,
                ubg,
                self.log_every,
                logging.INFO,
            )
        S = checks.nlpsol(
            f"{self.problem.name}_{'warm' if warm else 'cold'}",
            nlp["nlp"],
            self._options(warm, cb),
        )
        return S, cb, time.perf_counter() - tic

    @cached_property
    def solver(self) -> tuple[ca.Function, IterationLog | None, float]:
        """``(nlpsol, callback, setup time [s])`` for cold starts."""
        return self._make_solver(False)

    @cached_property
    def warm_solver(self) -> tuple[ca.Function, IterationLog | None, float]:
        """Same NLP with IPOPT's warm-start settings (primal and dual initial point)."""
        return self._make_solver(True)

    def reduced_unavailable(self) -> str | None:
        """Why :meth:`solve` cannot solve the reduced NLP (None: it can)."""
        from .reduced import reducible
        from .terms import single_time_terms

        if not reducible(self.problem.system):
            kinds = ", ".join(type(a).__name__ for a in self.problem.system.arms)
            return f"the arms ({kinds}) have no closed-form inverse kinematics"
        if self.collocation.scheme != "radau" or not self.share_nodes:
            return (
                f"{self.collocation.scheme} collocation with share_nodes={self.share_nodes} "
                "(the reduced NLP is transcribed for Radau with shared nodes)"
            )
        single = single_time_terms(self.problem)
        if single:
            names = ", ".join(term.name for term in single)
            return f"the problem has terms at one time ({names})"
        return None

    @cached_property
    def reduced(self):
        """The :class:`ocp.reduced.ReducedWindow` :meth:`solve` solves, or None when it
        solves the full NLP (:attr:`formulation`; the reason is logged once)."""
        if self.formulation == "full":
            return None
        why = self.reduced_unavailable()
        if why is not None:
            if self.formulation == "reduced":
                raise ValueError(
                    f"GraspPlanner: formulation='reduced' is not possible: {why}; use "
                    "formulation='auto' or 'full'"
                )
            log.info("planner %s: the full NLP (%s)", self.problem.name, why)
            return None
        from .reduced import ReducedWindow

        rw = ReducedWindow(self, compile_flags=REDUCED_PLAN_FLAGS)
        if not self.quiet:  # the progress log of cold solves, on the reduced NLP's rows
            lbg, ubg = rw.g_bounds(*self._g_bounds)
            tr = rw.transcription
            rw.cold_callback = IterationLog(
                tr.n_var, tr.n_con, self.n_p, lbg, ubg, self.log_every, logging.INFO
            )
        return rw

    @property
    def nlp_used(self) -> str:
        """``"reduced"`` or ``"full"``: the NLP :meth:`solve` solves."""
        return "full" if self.reduced is None else "reduced"

    def setup(self) -> float:
        """Build the model, the NLP :meth:`solve` solves, its compiled functions (or load
        them from the cache), its solvers, the bounds and the default guess now; returns
        the time [s]."""
        tic = time.perf_counter()
        if self.reduced is not None:
            self.reduced.setup()
        else:
            self.solver  # noqa: B018
        self._x_bounds_base  # noqa: B018
        self._parameters  # noqa: B018
        self._default_guess  # noqa: B018
        return time.perf_counter() - tic

    # ------------------------------------------------------------------ bounds
    # ------------------------------------------------------------------ solve
    def solve(
        self,
        warm_start: Plan | SimResult | np.ndarray | None = None,
        initial_state=None,
    ) -> Plan:
        """Solve; returns a :class:`Plan` or raises :class:`PlanError` (last iterate kept).

        Parameters
        ----------
        warm_start : Plan, SimResult or (n_var,) array, optional
            A plan of this very NLP (same problem grid, scheme and degree) is used with its
            multipliers and IPOPT's warm-start settings; any other plan or a simulation is
            interpolated onto the grid as a primal guess.
        initial_state : (38,) array, optional
            Plan from this consistent state instead of the problem's (its object pose must
            be the object path's start). Only the bounds of the first node change: the
            NLP, the compiled functions and the IPOPT instances are reused (see
            :meth:`replan`).
        """
        tr = self.transcription
        if initial_state is not None:
            initial_state = self._checked_initial_state(initial_state)
        lbx, ubx = self._x_bounds(initial_state)
        lbg, ubg = self._g_bounds
        P = self._parameters
        args = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg, "p": P}
        warm = False
        if warm_start is None:
            args["x0"] = self.initial_guess()
            kind = "default guess"
        elif isinstance(warm_start, Plan):
            same = (
                warm_start.V.size == tr.n_var
                and warm_start.lam_g.size == self._g_bounds[0].size
                and warm_start.meta.get("scheme") == self.collocation.scheme
                and int(warm_start.meta.get("degree", -1)) == tr.d
                and warm_start.N == tr.N
                and abs(warm_start.T - self.problem.T) < 1e-12
            )
            if same:
                args.update(x0=warm_start.V, lam_x0=warm_start.lam_x, lam_g0=warm_start.lam_g)
                warm, kind = True, "plan (primal and dual)"
            else:
                args["x0"] = guess.from_plan(self.problem, tr, warm_start)
                kind = "plan (interpolated)"
        elif isinstance(warm_start, SimResult):
            args["x0"] = guess.from_simulation(self.problem, tr, warm_start)
            kind = "simulation (interpolated)"
        else:
            args["x0"] = np.asarray(warm_start, float).ravel()
            kind = "vector"
        args["x0"] = np.clip(args["x0"], lbx, ubx)
        red = self.reduced
        if red is None:
            S, cb, setup_s = self.warm_solver if warm else self.solver
            if cb is not None:
                cb.iter = 0
            nlp_tr = tr
        else:
            setup_s = (red.warm_solver if warm else red.solver)[1]
            nlp_tr = red.transcription
            if red.cold_callback is not None:
                red.cold_callback.iter = 0
        if not self.quiet:
            log.info(
                "planning %s: %d variables, %d constraints (%s NLP), %s N=%d d=%d; start: %s",
                self.problem.name,
                nlp_tr.n_var,
                nlp_tr.n_con,
                self.nlp_used,
                self.collocation.scheme,
                tr.N,
                tr.d,
                kind,
            )
        tic = time.perf_counter()
        with checks.interrupt_guard() as ctrl_c:
            if red is None:
                sol = S(**args)
            else:
                solved = red.solve(args, warm)
        if ctrl_c.interrupted:  # CasADi turned the KeyboardInterrupt into a failed solve
            raise KeyboardInterrupt(f"planning {self.problem.name!r} interrupted")
        solve_s = time.perf_counter() - tic
        if red is None:
            st = S.stats()
        else:
            sol, st = solved.sol, solved.stats
        status = st.get("return_status", "unknown")
        plan = self._plan(sol, status, st, solve_s, setup_s, warm, kind)
        plan.meta["initial_state"] = "problem" if initial_state is None else "given"
        plan.meta["nlp"] = self.nlp_used
        if status != "Solve_Succeeded":
            g_val = self._g_of(sol, args["p"])
            viol = self.violations(g_val, lbg, ubg)
            worst = viol[0] if viol else ("none", 0.0)
            msg = (
                f"planning {self.problem.name!r} failed: IPOPT returned {status} after "
                f"{plan.meta['iterations']} iterations. Most violated constraint: "
                f"{worst[0]} (violation {worst[1]:.3g} {violation_unit(worst[0])})."
            )
            binding = self.binding(g_val, lbg, ubg)
            if binding:
                msg += (
                    " Binding at the last iterate: "
                    + "; ".join(f"{name} ({n} points)" for name, n in binding)
                    + "."
                )
            if status == "Solved_To_Acceptable_Level":
                msg += " (An acceptable point is not the optimum: raise max_iter or tol.)"
            raise PlanError(msg, plan, status, viol, binding)
        if not self.quiet:
            log.info(
                "planned %s in %.2f s (%d iterations), cost %.6g",
                self.problem.name,
                solve_s,
                plan.meta["iterations"],
                plan.cost,
            )
        return plan

    def _g_of(self, sol: dict, P) -> np.ndarray:
        """The full NLP's rows of a solution (failure messages): IPOPT's own ``g``, or for
        the reduced NLP its rows where the full NLP has them and 0 in the effectors'
        defect rows (the reduced NLP has none: its effector poses are exact)."""
        if self.reduced is None:
            return np.array(sol["g"]).ravel()
        red = self.reduced
        V = np.asarray(sol["x"], float).ravel()[red.var_index]
        g = np.zeros(self._g_bounds[0].size)
        g[red.row_index] = np.array(red._g(V, P)).ravel()
        return g

    def replan(self, initial_state, previous: Plan) -> Plan:
        """Re-solve from a new ``initial_state`` (38,), warm-started from ``previous``.

        The receding-horizon use: one planner, its NLP, compiled functions and IPOPT
        instance built once; each call changes only the first node's bounds and starts
        from ``previous`` (a plan of this planner: primal and dual warm start). Raise
        :attr:`warm_mu_init` (e.g. 1e-4) when the state moves far from ``previous``.
        """
        return self.solve(warm_start=previous, initial_state=initial_state)

    def _checked_initial_state(self, x0) -> np.ndarray:
        pb = self.problem
        x0 = np.asarray(x0, dtype=float)
        L = self.layout
        if x0.shape != (L.nx,) or not np.all(np.isfinite(x0)):
            raise ValueError(
                f"initial_state must be {L.nx} finite numbers [q({L.nq}), U({L.nU}), "
                f"nu({L.nnu})], got shape {x0.shape}"
            )
        pb.system.check_state(x0)
        if pb.object_path is not None:
            pose0 = np.asarray(pb.object_path(0.0), float).ravel()
            gap = np.max(np.abs(x0[L.x["object"]] - pose0))
            if gap > 1e-9:
                raise ValueError(
                    f"initial_state: the object pose is {gap:.3g} away from the object "
                    "path's start: give a state on the path (or a problem with another path)"
                )
        return x0


def ipopt_options(max_iter: int, tol: float) -> dict:
    """The planners' IPOPT options of a cold solve: no initial constraint multipliers,
    MUMPS with AMF ordering, no permuting scaling and pivtol 1e-4, no acceptable-level stop
    before ``max_iter``, silent."""
    return {
        "max_iter": max_iter,
        "tol": tol,
        "constr_mult_init_max": 0.0,
        "mumps_pivot_order": 5,
        "mumps_permuting_scaling": 0,
        "mumps_pivtol": 1e-4,
        "acceptable_iter": max_iter + 1,
        "print_level": 0,
        "sb": "yes",
    }


def solve(
    problem: GraspPlanProblem,
    collocation: Collocation | None = None,
    warm_start: Plan | SimResult | None = None,
    **kw,
) -> Plan:
    """Plan ``problem`` (see :class:`GraspPlanner` for the keywords)."""
    planner = GraspPlanner(problem, collocation or Collocation(), **kw)
    return planner.solve(warm_start)
