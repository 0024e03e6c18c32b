"""Receding-horizon re-planning of the grasp plan in the loop (issue 13, item 3).

:class:`Replanner` is a reference source for :class:`casroll.mpc.MpcController` (or any
controller that asks ``update(t, x_measured) -> (reference, event)``). It starts from an
offline :class:`~ocp.plan.Plan` of a :class:`~ocp.problem.GraspPlanProblem` with an object
path, and every ``period`` s (a whole number of control periods) it

1. projects the measured state onto a consistent one (object pose and contact
   coordinates as measured, effector poses from the contact geometry, velocities as
   measured: :meth:`TwoArmSystem.consistent_state`);
2. re-solves the planning problem over a *window* of ``window`` s (``N`` intervals)
   starting at the measured state: the same constraints (rolling kinematics, the object's
   Newton-Euler equations, friction and torsion cones, torque and contact bounds) and
   cost, the object path shifted to the window -- blended from the measured pose back onto
   the offline path over ``recovery_time`` s by a quintic, so that a push is undone
   smoothly -- and no rest condition at the window's end;
3. warm-starts IPOPT from the previous window's primal and dual solution moved on by the
   re-plan period (whole intervals when ``period`` is a multiple of the interval, else
   the previous solution as it is);
4. hands the new output reference to the controller, in absolute time, sampled every
   control period: the contact outputs (the grasp: where the contacts go on the object)
   from the window plan, the object pose from the task's offline path. The object keeps
   a reference that does not move with the measurement, so that the tracker's feedback
   and integral action still see (and remove) a persistent error; re-anchoring the object
   reference at the measured pose every period would erase it.

The NLP, its compiled functions and the IPOPT instance are built once
(:class:`~ocp.solve.GraspPlanner`); each re-plan changes only bounds (the first node and
the object pose along the window's path). A re-plan that fails (IPOPT not converged, an
exception) keeps the last good plan, logs it (the first failure at WARNING, later ones at
INFO) and returns ``event = -1``; the controller never stops.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from casroll.references import Sampled

from .compare import plan_reference
from .plan import Plan
from .problem import GraspPlanProblem
from .solve import GraspPlanner

__all__ = ["ACCEPTED", "ReplanStats", "Replanner", "check_period"]

#: IPOPT statuses whose point may be handed over -- after the plan check
#: (:meth:`Replanner.check`): converged, acceptable, or stopped at the iteration cap.
ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded")

log = logging.getLogger(__name__)


def check_period(period: float, control_period: float, what: str = "re-plan period") -> int:
    """The number of control periods in ``period``; ValueError unless it is a whole number."""
    if not (math.isfinite(period) and period > 0 and control_period > 0):
        raise ValueError(
            f"{what} and control period must be positive, got {period}, {control_period}"
        )
    n = round(period / control_period)
    if n < 1 or abs(n * control_period - period) > 1e-9 * period:
        raise ValueError(
            f"{what} {period:g} s is not a multiple of the control period {control_period:g} s: "
            f"use e.g. {max(1, n) * control_period:g} s"
        )
    return int(n)


def _blend(s):
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


@dataclass
class ReplanStats:
    """Counts and times of the re-plans of one episode."""

    ok: int = 0
    failed: int = 0
    suboptimal: int = 0  # handed over at the iteration cap / acceptable level, checked
    solve_s: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    messages: list = field(default_factory=list)

    def as_dict(self) -> dict:
        s = np.array(self.solve_s) if self.solve_s else np.array([np.nan])
        return {
            "replans_ok": self.ok,
            "replans_failed": self.failed,
            "replans_suboptimal": self.suboptimal,
            "replan_ms_median": float(1e3 * np.median(s)),
            "replan_ms_max": float(1e3 * np.max(s)),
            "replan_iterations_median": float(np.median(self.iterations))
            if self.iterations
            else None,
            "first_failure": self.messages[0] if self.messages else None,
        }


@dataclass(eq=False)
class Replanner:
    """The offline plan, re-planned in the loop (module docstring).

    Parameters
    ----------
    problem : GraspPlanProblem
        The offline problem (with an ``object_path``); its model, limits and weights.
    plan : Plan
        Its offline solution (the reference until the first re-plan).
    control_period : float
        The controller's period [s] (the reference is sampled on it).
    period : float
        Re-plan period [s]; a whole number of control periods.
    window : float
        Length of the re-planned horizon [s].
    N : int
        Intervals of the window.
    recovery_time : float
        Time over which the window's object path returns from the measured pose to the
        offline path [s].
    warm_mu_init : float
        IPOPT's initial barrier parameter of the warm re-solves.
    max_iter : int
        IPOPT iterations per re-plan. A re-plan that stops at the cap (or at IPOPT's
        acceptable level) is handed over only if it passes the plan check; otherwise it
        fails and the last plan is kept.
    tol : float
        IPOPT's tolerance of the re-plans.
    feas_tol : float
        The plan check: the largest violation of any row of the window NLP (collocation
        defects, continuity, friction and torsion cones, torque and contact bounds) and of
        the variable bounds a plan may have to be handed over.
    """

    problem: GraspPlanProblem
    plan: Plan
    control_period: float
    period: float = 0.1
    window: float = 1.0
    N: int = 20
    recovery_time: float = 0.5
    warm_mu_init: float = 1e-5
    max_iter: int = 30
    tol: float = 1e-6
    feas_tol: float = 1e-6
    stats: ReplanStats = field(default_factory=ReplanStats)

    def __post_init__(self) -> None:
        if self.problem.object_path is None:
            raise ValueError(
                "Replanner needs a problem with an object path (e.g. grasp adaptation)"
            )
        self.every = check_period(self.period, self.control_period)
        if not (self.window > 0 and self.recovery_time > 0):
            raise ValueError(
                f"Replanner: window and recovery time must be positive, got {self.window}, "
                f"{self.recovery_time}"
            )
        if not (isinstance(self.N, (int, np.integer)) and self.N >= 2):
            raise ValueError(f"Replanner: N must be an integer >= 2, got {self.N!r}")
        if self.period > self.window:
            raise ValueError(
                f"Replanner: the re-plan period {self.period} s is longer than the window "
                f"{self.window} s"
            )
        pb = self.problem
        self.window_problem = replace(
            pb,
            T=self.window,
            N=int(self.N),
            final_rest=False,
            goal_contacts=None,
            name=f"{pb.name}_window",
        )
        self.planner = GraspPlanner(
            self.window_problem,
            quiet=True,
            warm_mu_init=self.warm_mu_init,
            max_iter=self.max_iter,
            tol=self.tol,
        )
        self._offline = plan_reference(self.plan, pb.system, dt=self.control_period)
        h = self.window / self.N
        m = self.period / h
        self._shift = int(round(m)) if abs(m - round(m)) < 1e-9 else 0
        self.reset()

    # ------------------------------------------------------------------ set-up
    def setup(self) -> float:
        """Build the window NLP and its solvers now (else at the first re-plan) [s]."""
        tic = time.perf_counter()
        self.planner.setup()
        self.planner.warm_solver  # noqa: B018
        return time.perf_counter() - tic

    def reset(self) -> None:
        self.reference = self._offline
        self.last: Plan | None = None
        self.stats = ReplanStats()
        self._k = 0

    # ------------------------------------------------------------------ the source
    def update(self, t: float, x_measured):
        """``(reference, event)``: re-plans when ``t`` is on the re-plan grid (not at 0)."""
        k = self._k
        self._k += 1
        if k == 0 or k % self.every:
            return self.reference, 0
        try:
            self.reference = self.replan(t, x_measured)
            return self.reference, 1
        except Exception as err:
            self.stats.failed += 1
            msg = f"re-plan at t = {t:.3f} s failed ({err}); keeping the last good plan"
            self.stats.messages.append(msg)
            (log.warning if self.stats.failed == 1 else log.info)("%s", msg)
            return self.reference, -1

    def path_at(self, t_r: float, pose_measured, tau) -> np.ndarray:
        """The window's object path (6, len(tau)) at window times ``tau``: the task's path
        from ``t_r`` plus the measured offset, blended out over ``recovery_time``."""
        tau = np.asarray(tau, float)
        path = self.problem.object_path
        base = np.array([np.asarray(path(t_r + s), float).ravel() for s in tau]).T
        off = np.asarray(pose_measured, float) - np.asarray(path(t_r), float).ravel()
        return base + off[:, None] * (1.0 - _blend(tau / self.recovery_time))[None, :]

    def bounds(self, t_r: float, x0) -> tuple[np.ndarray, np.ndarray]:
        """``(lbx, ubx)`` of the window NLP: the initial state ``x0`` and the object pose
        fixed to the window's path (as the planner fixes it: every Radau point; Legendre:
        the first ``d - 1`` points and the interval ends)."""
        pl = self.planner
        tr = pl.transcription
        lo, hi = pl._x_bounds(x0)
        (LX, LXc, LW), (HX, HXc, HW) = tr.unpack(lo), tr.unpack(hi)
        K = tr.N * tr.d
        obj = self.problem.system.layout.x["object"]
        fixed = np.ones(K, dtype=bool)
        if abs(tr.collocation.points[-1] - 1.0) > 1e-14:
            fixed[tr.d - 1 :: tr.d] = False
            ends = self.path_at(t_r, x0[obj], tr.t_nodes(self.window)[1:])
            LX[obj, 1:] = HX[obj, 1:] = ends
        pose = self.path_at(t_r, x0[obj], tr.t_colloc(self.window)[fixed])
        LXc[obj, fixed] = HXc[obj, fixed] = pose
        if tr.shared:  # node k >= 1 is the last point of interval k - 1: one variable
            LX[:, 1:], HX[:, 1:] = LXc[:, tr.d - 1 :: tr.d], HXc[:, tr.d - 1 :: tr.d]
        return tr.pack(LX, LXc, LW, merge="max"), tr.pack(HX, HXc, HW, merge="min")

    def consistent(self, x_measured) -> np.ndarray:
        """The consistent state nearest the measurement (see the module docstring)."""
        x = np.asarray(x_measured, float)
        system = self.problem.system
        L = system.layout.x
        if x.shape != (L.size,) or not np.all(np.isfinite(x)):
            raise ValueError(
                f"re-plan: the measured state must be {L.size} finite numbers "
                f"(system.layout.x), got shape {x.shape}"
            )
        return system.consistent_state(
            x[L["X2"]], x[L["Phi2"]], x[L["contact1"]], x[L["contact2"]], nu=x[L["nu"]]
        )

    def _warm(self, x0: np.ndarray) -> dict | None:
        """The warm start at re-plan time ``t`` from the measured (consistent) ``x0``: the
        previous window moved on by the re-plan period (whole intervals, primal and
        dual; the intervals past its end repeat its last one), the first interval's
        points moved by the measured offset, fading out along the interval. (The largest
        defects of this guess are in the repeated tail, ~0.9; the offline plan's states
        there were no better, ~0.6, for the window's contacts differ from it.)"""
        prev = self.last
        if prev is None:
            return None
        V, lx, lg = prev.V, prev.lam_x, prev.lam_g
        m = self._shift
        tr = self.planner.transcription
        d = tr.d
        if m == 0:
            X, Xc, W = tr.unpack(V)
            lam_x0 = lx
        else:
            X, Xc, W = tr.unpack(V)
            Xc = np.hstack([Xc[:, m * d :], np.repeat(Xc[:, -d:], m, axis=1)])
            W = np.hstack([W[:, m * d :], np.repeat(W[:, -d:], m, axis=1)])
            X = np.hstack([X[:, m:], np.repeat(X[:, -1:], m, axis=1)])
            LX, LXc, LW = tr.unpack(lx)
            LXc = np.hstack([LXc[:, m * d :], np.repeat(LXc[:, -d:], m, axis=1)])
            LW = np.hstack([LW[:, m * d :], np.repeat(LW[:, -d:], m, axis=1)])
            LX = np.hstack([LX[:, m:], np.repeat(LX[:, -1:], m, axis=1)])
            lam_x0 = tr.pack(LX, LXc, LW)
            G = lg.reshape(tr.N, -1)
            lg = np.vstack([G[m:], np.repeat(G[-1:], m, axis=0)]).ravel()
        off0 = np.asarray(x0, float) - X[:, 0]
        fade = 1.0 - np.asarray(self.planner.collocation.points[:d], float)
        Xc[:, :d] += off0[:, None] * fade[None, :]
        X[:, 0] = x0
        if tr.shared:  # node k >= 1 is the last point of interval k - 1
            X[:, 1:] = Xc[:, d - 1 :: d]
        return {"x0": tr.pack(X, Xc, W), "lam_x0": lam_x0, "lam_g0": lg}

    def check(self, V, lbx, ubx) -> tuple[str, float] | None:
        """The plan check of a window solution ``V``: None if every row of the window NLP
        (collocation defects, continuity, cones, torque and contact bounds) and every
        variable bound holds to ``feas_tol``, else the worst ``(name, violation)``."""
        pl = self.planner
        if not np.all(np.isfinite(V)):
            return ("a finite solution", math.inf)
        g = np.array(pl._nlp["derivatives"]["jac_g"](V, pl.parameters())[0]).ravel()
        lbg, ubg = pl._g_bounds
        worst = pl.violations(g, lbg, ubg, top=1)
        xv = np.maximum(lbx - V, 0) + np.maximum(V - ubx, 0)
        i = int(np.argmax(xv))
        if xv[i] > self.feas_tol and (not worst or xv[i] > worst[0][1]):
            return (f"variable bound {i}", float(xv[i]))
        if worst and worst[0][1] > self.feas_tol:
            return worst[0]
        return None

    def replan(self, t: float, x_measured) -> Sampled:
        """One re-plan from the measured state at time ``t``; returns the new reference
        (absolute time) or raises (PlanError, ValueError)."""
        pl = self.planner
        x0 = self.consistent(x_measured)
        lbx, ubx = self.bounds(t, x0)
        lbg, ubg = pl._g_bounds
        args = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg, "p": pl.parameters()}
        warm = self._warm(x0)
        if warm is None:
            S, _, setup_s = pl.solver
            args["x0"] = np.clip(pl.initial_guess(), lbx, ubx)
            kind = "default guess"
        else:
            S, _, setup_s = pl.warm_solver
            args.update(warm)
            args["x0"] = np.clip(args["x0"], lbx, ubx)
            kind = "previous window (shifted)"
        tic = time.perf_counter()
        sol = S(**args)
        solve_s = time.perf_counter() - tic
        st = S.stats()
        status = st.get("return_status", "unknown")
        plan = pl._plan(sol, status, st, solve_s, setup_s, warm is not None, kind)
        self.stats.solve_s.append(solve_s)
        self.stats.iterations.append(plan.meta["iterations"])
        if status not in ACCEPTED:
            raise RuntimeError(
                f"IPOPT returned {status} after {plan.meta['iterations']} iterations"
            )
        worst = self.check(plan.V, lbx, ubx)
        if worst is not None:
            raise RuntimeError(
                f"the re-planned window fails the plan check after {plan.meta['iterations']} "
                f"iterations ({status}): {worst[0]} violated by {worst[1]:.3g} "
                f"(> feas_tol {self.feas_tol:g})"
            )
        if status != "Solve_Succeeded":
            self.stats.suboptimal += 1
        self.last = plan
        self.stats.ok += 1
        ref = plan_reference(plan, self.problem.system, dt=self.control_period)
        ta = np.asarray(ref.t) + t
        off = self._offline.sample(ta)  # the object pose from the task's path
        y, yd, ydd = (np.array(a, float) for a in (ref.y, ref.yd, ref.ydd))
        ny = y.shape[0]  # output II: the object pose first (casroll.control.OUTPUT_II)
        pose = np.arange(self.problem.system.layout.q.size_of("object"))
        y[pose], yd[pose], ydd[pose] = off[pose], off[ny + pose], off[2 * ny + pose]
        return Sampled(ta, y, yd, ydd)
