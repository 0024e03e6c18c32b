"""Receding-horizon re-planning of the grasp plan in the loop (docs/MPC.md, "Re-planning").

:class:`Replanner` is a reference source for :class:`casroll.mpc.MpcController` (or any
controller that asks ``update(t, x_measured) -> (reference, event)``). It starts from an
offline :class:`~ocp.plan.Plan` of a :class:`~ocp.problem.GraspPlanProblem` with an object
path, and every ``period`` s (a whole number of control periods) it

1. projects the measured state onto a consistent one (object pose and contact
   coordinates as measured, effector poses from the contact geometry, velocities as
   measured: :meth:`~casroll.model.system.TwoArmSystem.consistent_state`);
2. re-solves the planning problem over a *window* of ``window`` s (``N`` intervals)
   starting at the measured state: the same constraints (rolling kinematics, the object's
   Newton-Euler equations, friction and torsion cones, torque and contact bounds) and
   cost, the object path shifted to the window -- blended from the measured pose back onto
   the offline path over ``recovery_time`` s by a quintic, so that a push is undone
   smoothly -- and no rest condition at the window's end;
3. warm-starts IPOPT from the previous window's primal and dual solution moved on by the
   re-plan period (whole intervals when ``period`` is a multiple of the interval, else
   the previous solution as it is; the intervals past its end integrated forward from
   its end state), with the window settings of ``[mpc] replan_*`` (Radau 2, tol 1e-5,
   mu_init 1e-6: a stated suboptimality, the hand-over decided by the plan check); with
   ``stop_at_check`` (the default) a warm re-plan stops at the first IPOPT iterate that
   passes the plan check instead of iterating on to ``tol`` (:class:`CheckStop`: median 3
   instead of 5 iterations, the cost within the same 4e-4 of the optimum;
   ``benchmarks/bench_mpc.py``) -- with
   free effectors or JointArms the window is solved without the arms' coordinates
   (:mod:`ocp.reduced`: the
   same solution, about half the time), with URDF arms with their joint angles algebraic
   and tied to the contacts by forward kinematics (:mod:`ocp.arms_window`: compiled, where
   the full window was too large to compile), in the full window's layout everywhere else;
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

import functools
import logging
import math
import time
from dataclasses import dataclass, field, replace
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.base import interrupts
from casroll.base.defaults import DEFAULTS
from casroll.codegen.loader import DirectFunction
from casroll.control.references import Sampled

from .arms_window import ArmsWindow, arms_window_applies
from .compare import plan_reference
from .diagnostics import NlpIterationCallback
from .plan import Plan
from .problem import GraspPlanProblem, PosePath, sample_path
from .reduced import NEWTON_STATUS, REDUCED, ReducedWindow, reducible
from .scheme import Collocation
from .solve import GraspPlanner

__all__ = [
    "ACCEPTED",
    "NEWTON_MAX_ITER",
    "TAILS",
    "CheckStop",
    "ReplanStats",
    "Replanner",
    "check_period",
]

_MPC = DEFAULTS["mpc"]
#: How the warm start fills the intervals past the previous window's end
#: (``Replanner._warm``): integrated forward from its end, or its last interval repeated.
TAILS = ("integrate", "repeat")

#: IPOPT statuses whose point may be handed over -- after the plan check
#: (:meth:`Replanner.check`): converged, acceptable, or stopped at the iteration cap.
ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded")

#: Newton steps of a warm re-plan (:attr:`Replanner.newton`) before IPOPT takes over from
#: the same start (the steps cost ~40 % less than IPOPT's: a window IPOPT solves in k
#: iterations takes k or k - 1 of them, measured).
NEWTON_MAX_ITER = 10

log = logging.getLogger(__name__)
#: The IPOPT status of a solve that :class:`CheckStop` ended (accepted after the check).
CHECK_STOP_STATUS = "User_Requested_Stop"


class CheckStop(NlpIterationCallback):
    """IPOPT iteration callback that ends a warm re-plan at the first iterate (after at
    least ``min_iter`` iterations) whose every constraint row is within ``tol`` of its
    bounds (``lbg``, ``ubg``; IPOPT's iterates keep the variable bounds). What is handed
    over is still decided by :meth:`Replanner.check` on the returned point; the rows'
    tolerance here is half the check's, so that a stopped solve passes it.

    ``stopped`` says whether the last solve was ended here; :meth:`arm` resets the count
    before a solve."""

    def __init__(self, nx: int, ng: int, npar: int, lbg, ubg, tol: float, min_iter: int = 1):
        super().__init__("replan_check_stop", nx, ng, npar, lbg, ubg)
        self.tol, self.min_iter = float(tol), int(min_iter)
        self.iter, self.stopped = 0, False
        self._g = ca.nlpsol_out().index("g")
        self._construct()

    def arm(self) -> None:
        self.iter, self.stopped = 0, False

    def eval(self, arg):
        it = self.iter
        self.iter += 1
        if it < self.min_iter:
            return [0]
        g = np.asarray(arg[self._g]).ravel()
        ok = bool(np.all(g >= self.lbg - self.tol) and np.all(g <= self.ubg + self.tol))
        self.stopped = ok
        return [1 if ok else 0]


def _has_qdldl() -> bool:
    """Whether QDLDL (the optional ``replan`` extra: ``qdldl``, ``scipy``) is installed for
    the Newton steps; a WARNING (once per process) naming the fix if not."""
    try:
        import qdldl  # noqa: F401
        import scipy.sparse  # noqa: F401
    except ImportError:
        if not getattr(_has_qdldl, "warned", False):
            _has_qdldl.warned = True
            log.warning(
                "qdldl is not installed: warm re-plans are solved by IPOPT alone (pip "
                "install 'casroll[replan]' for the Newton steps, about 30 %% faster)"
            )
        return False
    return True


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


@functools.lru_cache(maxsize=16)
def _path_sampler(path):
    """``t -> (6, len(t))`` of an object path: a :class:`~ocp.problem.PosePath`'s quintic
    built once (``PosePath.sample`` rebuilds it per call; the same numbers), else
    :func:`~ocp.problem.sample_path`."""
    if isinstance(path, PosePath):
        quintic = path.quintic
        return lambda t: quintic.sample(t)[:6]
    return lambda t: sample_path(path, t)


def _blend(s):
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


@dataclass
class ReplanStats:
    """Counts and times of the re-plans of one episode."""

    ok: int = 0
    failed: int = 0
    suboptimal: int = 0  # handed over at the iteration cap / acceptable level, checked
    stopped_at_check: int = 0  # warm re-plans ended at the first iterate passing the check
    newton: int = 0  # warm re-plans solved by Newton steps (ocp.window_newton)
    newton_fallback: int = 0  # ... whose Newton steps did not pass: IPOPT solved them
    solve_s: list = field(default_factory=list)  # the IPOPT call alone [s], wall clock
    total_s: list = field(default_factory=list)  # the whole re-plan, all in [s], wall clock
    # The same spans in CPU time of the process (time.process_time: every thread, so more
    # than the wall time where MUMPS or BLAS run threads, less when the machine is shared).
    # For the reduced window the solve's span is its solve call (the lift of the
    # solution to the full layout included, well under a millisecond).
    solve_cpu_s: list = field(default_factory=list)
    total_cpu_s: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    messages: list = field(default_factory=list)

    def as_dict(self) -> dict:
        def ms(values) -> np.ndarray:
            return 1e3 * np.array(values) if values else np.array([np.nan])

        s, a = ms(self.solve_s), ms(self.total_s)
        sc, ac = ms(self.solve_cpu_s), ms(self.total_cpu_s)
        return {
            "replans_ok": self.ok,
            "replans_failed": self.failed,
            "replans_suboptimal": self.suboptimal,
            "replans_stopped_at_check": self.stopped_at_check,
            "replans_newton": self.newton,
            "replans_newton_fallback": self.newton_fallback,
            "replan_ms_median": float(np.median(s)),  # IPOPT alone, wall clock
            "replan_ms_max": float(np.max(s)),
            "replan_all_in_ms_median": float(np.median(a)),
            "replan_all_in_ms_p90": float(np.percentile(a, 90)),
            "replan_all_in_ms_max": float(np.max(a)),
            "replan_cpu_ms_median": float(np.median(sc)),  # IPOPT alone, CPU time
            "replan_cpu_ms_max": float(np.max(sc)),
            "replan_all_in_cpu_ms_median": float(np.median(ac)),
            "replan_all_in_cpu_ms_p90": float(np.percentile(ac, 90)),
            "replan_all_in_cpu_ms_max": float(np.max(ac)),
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
        IPOPT's (optimality) tolerance of the re-plans. Looser than the offline planner's
        1e-8 by default: what is handed over is decided by the plan check (``feas_tol``
        on every row and bound), not by ``tol``; the price is a small suboptimality of
        the window's cost (:meth:`optimum` measures it; ``benchmarks/bench_mpc.py``).
    feas_tol : float
        The plan check: the largest violation of any row of the window NLP (collocation
        defects, continuity, friction and torsion cones, torque and contact bounds) and of
        the variable bounds a plan may have to be handed over.
    constr_viol_tol : float
        IPOPT's ``constr_viol_tol`` (absolute, on the rows as scaled in the NLP): below
        ``feas_tol`` so that a converged window passes the check.
    collocation : Collocation, optional
        Scheme and degree of the window (default ``[mpc] replan_scheme``,
        ``replan_degree``: Radau IIA of degree 2, where the offline plan has 3: ~0.6x the
        time per re-plan, handed-over contact points within 0.06 mm of a degree-3
        window's; ``benchmarks/bench_mpc.py``).
    tail : str
        The warm start past the previous window's end: ``"integrate"`` (its end state
        integrated forward with its last acceleration held) or ``"repeat"`` (its last
        interval repeated); see ``_warm``.
    reduced : str
        ``"auto"`` (default ``[mpc] replan_reduced``): solve the window without the
        effectors' poses (:class:`~ocp.reduced.ReducedWindow`: the same solution, ~half
        the time) when both arms' coordinates follow from the contacts in closed form
        (free effectors, ``JointArm``), with the joint angles algebraic and tied to the
        contacts by forward kinematics (:class:`~ocp.arms_window.ArmsWindow`) for other
        non-redundant arms (URDF arms), else the full window; ``"on"`` insists
        (ValueError for redundant URDF arms); ``"off"`` always the full window.
    reduced_pivot_order : int
        MUMPS' ordering of the reduced window (``[mpc] replan_reduced_pivot_order``).
    stop_at_check : bool
        End a warm re-plan at the first IPOPT iterate (one at least) whose rows all pass
        the plan check (:class:`CheckStop`), instead of iterating on to ``tol``: the
        hand-over is decided by the check either way; fewer iterations, a suboptimality
        of the same size (``benchmarks/bench_mpc.py``). ``False``: IPOPT to ``tol``.
    newton : bool
        With ``stop_at_check`` and the reduced window (free effectors, JointArms): solve a
        warm window by primal-dual Newton steps on a fixed KKT pattern
        (:class:`~ocp.window_newton.WindowNewton`: IPOPT's warm iteration and stop without
        IPOPT's per-call set-up, a once-analysed LDL^T factorisation), IPOPT's warm solve
        from the same start as the fallback when the steps do not reach the stop in
        :data:`NEWTON_MAX_ITER`; the plan check decides the hand-over either way
        (``benchmarks/bench_replan_speed.py``). ``False``: IPOPT alone.
    """

    problem: GraspPlanProblem
    plan: Plan
    control_period: float
    period: float = 0.1
    window: float = 1.0
    N: int = 20
    recovery_time: float = 0.5
    warm_mu_init: float = _MPC["replan_mu_init"]
    max_iter: int = _MPC["replan_max_iter"]
    tol: float = _MPC["replan_tol"]
    feas_tol: float = _MPC["replan_feas_tol"]
    constr_viol_tol: float = _MPC["replan_constr_viol_tol"]
    collocation: Collocation | None = None
    tail: str = _MPC["replan_tail"]
    reduced: str = _MPC["replan_reduced"]
    reduced_pivot_order: int = _MPC["replan_reduced_pivot_order"]
    stop_at_check: bool = True
    newton: bool = True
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
        for name in ("tol", "feas_tol", "constr_viol_tol", "warm_mu_init"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"Replanner: {name} must be a finite number > 0, got {v!r}")
        if self.tail not in TAILS:
            raise ValueError(f"Replanner: tail must be one of {TAILS}, got {self.tail!r}")
        if self.reduced not in REDUCED:
            raise ValueError(f"Replanner: reduced must be one of {REDUCED}, got {self.reduced!r}")
        if self.collocation is None:
            self.collocation = Collocation(_MPC["replan_degree"], _MPC["replan_scheme"])
        if not isinstance(self.collocation, Collocation):
            raise ValueError(
                f"Replanner: collocation must be an ocp.Collocation, got {self.collocation!r}"
            )
        pb = self.problem
        single = [t.name for t in (*pb.costs, *pb.constraints) if t.at is not None]
        if single:
            raise ValueError(
                f"Replanner: the problem has terms at one time ({', '.join(single)}); a "
                "re-plan window cannot hold them: re-plan a problem without them"
            )
        self.window_problem = replace(
            pb,
            T=self.window,
            N=int(self.N),
            final_rest=False,
            goal_contacts=None,
            name=f"{pb.name}_window",
        )
        self.planner = self._window_planner(self.tol, self.max_iter)
        if not isinstance(self.stop_at_check, bool):
            raise ValueError(
                f"Replanner: stop_at_check must be True or False, got {self.stop_at_check!r}"
            )
        self.window_nlp = None
        if self.reduced != "off" and arms_window_applies(pb.system):
            # joint-space arms without closed-form IK: the joint angles algebraic, tied to
            # the contacts by forward kinematics (ocp.arms_window)
            self.window_nlp = ArmsWindow(self.planner, self.reduced_pivot_order)
        elif self.reduced == "on" or (self.reduced == "auto" and reducible(pb.system)):
            self.window_nlp = ReducedWindow(self.planner, self.reduced_pivot_order)
        if not isinstance(self.newton, bool):
            raise ValueError(f"Replanner: newton must be True or False, got {self.newton!r}")
        self._stop = None
        if self.stop_at_check:
            self._stop = self._check_stop()
            if self.window_nlp is not None:
                self.window_nlp.warm_callback = self._stop
            if self.newton and type(self.window_nlp) is ReducedWindow and _has_qdldl():
                self.window_nlp.use_newton(self.warm_mu_init, 0.5 * self.feas_tol, NEWTON_MAX_ITER)
        self._offline = plan_reference(self.plan, pb.system, dt=self.control_period)
        h = self.window / self.N
        m = self.period / h
        self._shift = int(round(m)) if abs(m - round(m)) < 1e-9 else 0
        self.reset()

    def _window_planner(self, tol: float, max_iter: int) -> GraspPlanner:
        return GraspPlanner(
            self.window_problem,
            self.collocation,
            quiet=True,
            warm_mu_init=self.warm_mu_init,
            max_iter=max_iter,
            tol=tol,
            ipopt_options={"constr_viol_tol": self.constr_viol_tol},
            formulation="full",  # the window's own reduced NLP: window_nlp
        )

    def _check_stop(self) -> CheckStop:
        """The :class:`CheckStop` of the NLP the window is solved as (the reduced rows when
        reduced, else the full window's)."""
        pl = self.planner
        lbg, ubg = pl._g_bounds
        if self.window_nlp is not None:
            lbg, ubg = self.window_nlp.g_bounds(lbg, ubg)
            tr = self.window_nlp.transcription
        else:
            tr = pl.transcription
        return CheckStop(tr.n_var, tr.n_con, pl.n_p, lbg, ubg, 0.5 * self.feas_tol)

    @cached_property
    def _warm_full(self) -> tuple[ca.Function, float]:
        """The full window's warm solver with the :class:`CheckStop` callback."""
        from . import checks

        tic = time.perf_counter()
        pl = self.planner
        S = checks.nlpsol(
            f"{self.window_problem.name}_warm_stop", pl._nlp["nlp"], pl._options(True, self._stop)
        )
        return S, time.perf_counter() - tic

    # ------------------------------------------------------------------ set-up
    def setup(self) -> float:
        """Build the window NLP and its solvers now (else at the first re-plan) [s]."""
        tic = time.perf_counter()
        pl = self.planner
        if isinstance(self.window_nlp, ReducedWindow):  # ArmsWindow too; the full window: its
            pl._x_bounds_base, pl._parameters, pl._default_guess  # noqa: B018 - blocks are
        else:  # not compiled (12 s of compiler CPU on a cold cache, the paper's model)
            pl.setup()
        if self.window_nlp is None:  # the full window's solvers and its check's g
            pl.warm_solver, self._g  # noqa: B018
            if self._stop is not None:
                self._warm_full  # noqa: B018
        elif self.window_nlp.newton is not None:  # also the Newton steps' KKT pattern
            x0 = self.consistent(self.plan.state([0.0])[0])
            self.window_nlp.setup(*self.bounds(0.0, x0))
        else:
            self.window_nlp.setup()
        # the reference's output II and the tail's rates (compiled read-out: ~1 s of gcc
        # on a cold cache, so not in the first re-plan)
        self._output, self._rates  # noqa: B018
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
        tic, cpu = time.perf_counter(), time.process_time()
        try:
            self.reference = self.replan(t, x_measured)
            self.stats.total_s.append(time.perf_counter() - tic)
            self.stats.total_cpu_s.append(time.process_time() - cpu)
            return self.reference, 1
        except Exception as err:
            interrupts.check()  # a Ctrl-C/SIGTERM that IPOPT turned into its own error
            self.stats.total_s.append(time.perf_counter() - tic)
            self.stats.total_cpu_s.append(time.process_time() - cpu)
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
        try:
            sampler = _path_sampler(path)
        except TypeError:  # an unhashable path object
            sampler = functools.partial(sample_path, path)
        both = sampler(np.concatenate([[t_r], t_r + tau]))  # t_r and the window: one call
        base = both[:, 1:]
        off = np.asarray(pose_measured, float) - both[:, 0]
        return base + off[:, None] * (1.0 - _blend(tau / self.recovery_time))[None, :]

    def bounds(self, t_r: float, x0) -> tuple[np.ndarray, np.ndarray]:
        """``(lbx, ubx)`` of the window NLP: the initial state ``x0`` and the object pose
        fixed to the window's path (as the planner fixes it: every Radau point; Legendre:
        the first ``d - 1`` points and the interval ends)."""
        pl = self.planner
        tr = pl.transcription
        if tr.shared and abs(tr.collocation.points[-1] - 1.0) <= 1e-14:
            # Radau with shared nodes: the initial state and the object pose at every
            # collocation point written into the base bounds at their variables (the same
            # vectors as :meth:`_bounds_packed`'s unpacking, fixing and packing:
            # tests/test_replan_newton.py)
            lo, hi = pl._x_bounds(x0)
            at, tc = self._pose_vars
            pose = self.path_at(t_r, x0[self.problem.system.layout.x["object"]], tc)
            lo[at] = hi[at] = pose
            return lo, hi
        return self._bounds_packed(t_r, x0)

    def _bounds_packed(self, t_r: float, x0) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`bounds` for any scheme: the bounds unpacked by node and point, the
        initial state and the path's poses set, packed again."""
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

    @cached_property
    def _pose_vars(self) -> tuple[np.ndarray, np.ndarray]:
        """The window NLP's variables of the object pose at the collocation points
        ``(6, N d)`` and the points' window times (Radau: every point fixed to the path)."""
        tr = self.planner.transcription
        _, Xc, _ = tr.unpack(np.arange(tr.n_var, dtype=float))
        obj = self.problem.system.layout.x["object"]
        return np.rint(Xc[obj]).astype(int), tr.t_colloc(self.window)

    def consistent(self, x_measured) -> np.ndarray:
        """The consistent state nearest the measurement (see the module docstring)."""
        x = self._check_measured(x_measured)
        if type(self.window_nlp) is ReducedWindow:  # by the window's lift, in one call
            lifted = self.window_nlp.lift_measured(x)
            if lifted is not None:
                return lifted
        system = self.problem.system
        L = system.layout.x
        return system.consistent_state(
            x[L["X2"]], x[L["Phi2"]], x[L["contact1"]], x[L["contact2"]], nu=x[L["nu"]]
        )

    def _check_measured(self, x_measured) -> np.ndarray:
        """The measured state as an array; ValueError unless it has the layout's size and
        finite entries."""
        x = np.asarray(x_measured, float)
        n = self.problem.system.layout.x.size
        if x.shape != (n,) or not np.all(np.isfinite(x)):
            raise ValueError(
                f"re-plan: the measured state must be {n} finite numbers "
                f"(system.layout.x), got shape {x.shape}"
            )
        return x

    def _warm(self, x0: np.ndarray) -> dict | None:
        """The warm start from the measured (consistent) ``x0``: the previous window moved
        on by the re-plan period (whole intervals ``m``, primal and dual), its states
        moved by the measured offset ``x0 - X_0``, blended out over ``recovery_time`` as
        the window's object path is (a jump within the first interval instead left
        defects ~offset / h there, 0.02-0.05, the largest of the guess).

        The ``m`` intervals past the previous window's end (:attr:`tail`): ``"integrate"``
        integrates the previous window's end state forward (``q' = S1 nu``, ``U' = S2
        nu``, ``nu' = a`` with its last acceleration held; RK4 between the collocation
        points) and holds its last contact forces, so that the tail nearly satisfies the
        collocation defects and continuity; ``"repeat"`` repeats its last interval (the
        states jump back: defects ~0.7-0.9 there, the largest of the guess). The tail's
        multipliers repeat the last interval's either way.
        """
        prev = self.last
        if prev is None:
            return None
        V, lx, lg = prev.V, prev.lam_x, prev.lam_g
        m = self._shift
        tr = self.planner.transcription
        d = tr.d
        X, Xc, W = tr.unpack(V)
        if m == 0:
            lam_x0 = lx
        else:
            if self.tail == "integrate":
                tX, tXc, tW = self._tail(X[:, -1], prev.a[-1], W[:, -1], m)
            else:
                tX, tXc = np.repeat(X[:, -1:], m, axis=1), np.repeat(Xc[:, -d:], m, axis=1)
                tW = np.repeat(W[:, -d:], m, axis=1)
            Xc = np.hstack([Xc[:, m * d :], tXc])
            W = np.hstack([W[:, m * d :], tW])
            X = np.hstack([X[:, m:], tX])
            LX, LXc, LW = tr.unpack(lx)
            LXc = np.hstack([LXc[:, m * d :], np.repeat(LXc[:, -d:], m, axis=1)])
            LW = np.hstack([LW[:, m * d :], np.repeat(LW[:, -d:], m, axis=1)])
            LX = np.hstack([LX[:, m:], np.repeat(LX[:, -1:], m, axis=1)])
            lam_x0 = tr.pack(LX, LXc, LW)
            G = lg.reshape(tr.N, -1)
            lg = np.vstack([G[m:], np.repeat(G[-1:], m, axis=0)]).ravel()
        # The measured offset, blended out as the window's object path blends it out
        # (over recovery_time): a smooth correction, not a jump within the first interval.
        off0 = np.asarray(x0, float) - X[:, 0]
        fade_c, fade_n = self._fades
        Xc += off0[:, None] * fade_c[None, :]
        X += off0[:, None] * fade_n[None, :]
        X[:, 0] = x0
        if tr.shared:  # node k >= 1 is the last point of interval k - 1
            X[:, 1:] = Xc[:, d - 1 :: d]
        return {"x0": tr.pack(X, Xc, W), "lam_x0": lam_x0, "lam_g0": lg}

    @cached_property
    def _fades(self) -> tuple[np.ndarray, np.ndarray]:
        """The measured offset's weights at the window's collocation points and nodes
        (``1 - blend(t / recovery_time)``: the same in every window)."""
        tr = self.planner.transcription
        fade_c = 1.0 - _blend(tr.t_colloc(self.window) / self.recovery_time)
        fade_n = 1.0 - _blend(tr.t_nodes(self.window) / self.recovery_time)
        return fade_c, fade_n

    def _tail(self, x_end, a_end, w_end, m: int):
        """``m`` intervals after a window's end state ``x_end``: ``(X (nx, m), Xc (nx, m d),
        W (nw, m d))``, integrated forward with the acceleration ``a_end`` held (RK4 from
        point to point, two steps each) and the forces ``w_end`` held."""
        h = self.window / self.N
        d = self.collocation.d
        pts = np.asarray(self.collocation.points, float)
        f = self._rates
        a = np.asarray(a_end, float)
        times = sorted({float(j + s) for j in range(m) for s in (*pts, 1.0)})
        x, tau = np.asarray(x_end, float).copy(), 0.0
        at = {}
        for tk in times:
            sub = 2
            dt = (tk - tau) * h / sub
            for _ in range(sub):
                k1 = f(x, a)
                k2 = f(x + 0.5 * dt * k1, a)
                k3 = f(x + 0.5 * dt * k2, a)
                k4 = f(x + dt * k3, a)
                x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            tau = tk
            at[round(tk, 12)] = x.copy()
        Xc = np.stack([at[round(j + s, 12)] for j in range(m) for s in pts], axis=1)
        X = np.stack([at[round(j + 1.0, 12)] for j in range(m)], axis=1)
        W = np.repeat(np.asarray(w_end, float)[:, None], m * d, axis=1)
        return X, Xc, W

    @cached_property
    def _rates(self):
        """``(x, a) -> x'`` of the planning model (compiled read-out), on numpy arrays."""
        fn = DirectFunction(self.planner.readout["rates"])
        x_in, a_in = fn.in_np
        out, call = fn.out_np[0], fn.call

        def rates(x, a, fn=fn) -> np.ndarray:  # on fn's buffers (fn kept alive with them)
            x_in[:] = x
            a_in[:] = a
            call()
            return out.copy()

        return rates

    @cached_property
    def _g(self) -> ca.Function:
        """The window NLP's constraints alone ``(V, P) -> g`` (the planner's compiled
        per-interval Functions; the Jacobian is not evaluated)."""
        nlp = self.planner._nlp["nlp"]
        return ca.Function("window_g", [nlp["x"], nlp["p"]], [nlp["g"]], ["x", "p"], ["g"])

    def check(self, V, lbx, ubx) -> tuple[str, float] | None:
        """The plan check of a window solution ``V`` (the full window's layout): None if
        every row of the NLP the window is solved as (collocation defects, continuity,
        cones, torque and contact bounds; with ``window_nlp`` (set up) the reduced NLP's rows,
        :meth:`ocp.reduced.ReducedWindow.check`: the effectors' poses are not collocated
        there) and every variable bound holds to ``feas_tol``, else the worst
        ``(name, violation)``."""
        pl = self.planner
        if not np.all(np.isfinite(V)):
            return ("a finite solution", math.inf)
        rw = self.window_nlp
        if rw is not None:
            iv = rw.var_index
            V, lbx, ubx = (np.asarray(a, float)[iv] for a in (V, lbx, ubx))
            return rw.check(V, lbx, ubx, pl.parameters(), self.feas_tol)
        g = np.array(self._g(V, pl.parameters())).ravel()
        lbg, ubg = pl._g_bounds
        return pl.worst_violation(g, lbg, ubg, np.asarray(V, float), lbx, ubx, self.feas_tol)

    def window_args(self, t: float, x_measured) -> tuple[dict, bool]:
        """The window NLP's solver arguments at re-plan time ``t`` from the measurement
        (bounds, parameters, the warm start), and whether it is warm (a previous window)."""
        pl = self.planner
        if isinstance(self.window_nlp, ArmsWindow):  # the arms' IK from the last window's
            prev = self.last
            ref = self.plan.state([t])[0] if prev is None else prev.X[min(self._shift, self.N)]
            self._check_measured(x_measured)
            x0 = self.window_nlp.consistent(x_measured, ref, self.consistent)
        else:
            x0 = self.consistent(x_measured)
        lbx, ubx = self.bounds(t, x0)
        lbg, ubg = pl._g_bounds
        args = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg, "p": pl.parameters()}
        warm = self._warm(x0)
        if warm is None:
            args["x0"] = np.clip(pl.initial_guess(), lbx, ubx)
            return args, False
        args.update(warm)
        args["x0"] = np.clip(args["x0"], lbx, ubx)
        return args, True

    def optimum(self, t: float, x_measured, tol: float = 1e-8, max_iter: int = 200) -> Plan:
        """The window at ``t`` solved to IPOPT's ``tol`` (default the offline planner's
        1e-8), warm from the last accepted window if it is this one (primal and dual),
        else from the shifted previous window: the reference the re-plans' suboptimality
        is measured against (:attr:`tol` is looser). Raises RuntimeError if IPOPT fails."""
        key = (tol, max_iter)
        if getattr(self, "_tight", (None, None))[0] != key:
            self._tight = (key, self._window_planner(tol, max_iter))
        pl = self._tight[1]
        args, warm = self.window_args(t, x_measured)
        last = self.last
        if last is not None and last.meta.get("replan_t") == t:
            args.update(x0=last.V, lam_x0=last.lam_x, lam_g0=last.lam_g)
            warm = True
        S = pl.warm_solver[0] if warm else pl.solver[0]
        sol = S(**args)
        st = S.stats()
        status = st.get("return_status", "unknown")
        if status != "Solve_Succeeded":
            raise RuntimeError(f"the tol-{tol:g} window solve returned {status}")
        return pl._plan(sol, status, st, 0.0, 0.0, warm, "optimum")

    def replan(self, t: float, x_measured) -> Sampled:
        """One re-plan from the measured state at time ``t``; returns the new reference
        (absolute time) or raises (PlanError, ValueError)."""
        pl = self.planner
        args, warm = self.window_args(t, x_measured)
        lbx, ubx = args["lbx"], args["ubx"]
        kind = "previous window (shifted)" if warm else "default guess"
        red = self.window_nlp
        if self._stop is not None:
            self._stop.arm()
        if red is None:
            S, _, setup_s = pl.warm_solver if warm else pl.solver
            if warm and self._stop is not None:
                S, setup_s = self._warm_full
            tic, cpu = time.perf_counter(), time.process_time()
            sol = S(**args)
            solve_s, solve_cpu_s = time.perf_counter() - tic, time.process_time() - cpu
            st = S.stats()
        else:
            setup_s = (red.warm_solver if warm else red.solver)[1]
            cpu = time.process_time()
            solved = red.solve(args, warm)
            solve_cpu_s = time.process_time() - cpu
            sol, st, solve_s = solved.sol, solved.stats, solved.solve_s
        status = st.get("return_status", "unknown")
        stopped = warm and self._stop is not None and self._stop.stopped
        if stopped and status == CHECK_STOP_STATUS:
            status = "Stopped_At_Check"  # ended by CheckStop: the rows pass (checked below)
        by_newton = status == NEWTON_STATUS
        if by_newton:  # WindowNewton's stop: the same rule as CheckStop's
            status, stopped = "Stopped_At_Check", True
        plan = pl._plan(sol, status, st, solve_s, setup_s, warm, kind)
        plan.meta["replan_t"] = t
        plan.meta["stopped_at_check"] = bool(stopped)
        plan.meta["window_nlp"] = "full" if red is None else red.label
        plan.meta["warm_method"] = "newton" if by_newton else "ipopt"
        if "newton_fallback" in st:
            plan.meta["newton_fallback"] = st["newton_fallback"]
            self.stats.newton_fallback += 1
        self.stats.solve_s.append(solve_s)
        self.stats.solve_cpu_s.append(solve_cpu_s)
        self.stats.iterations.append(plan.meta["iterations"])
        if status not in ACCEPTED and status != "Stopped_At_Check":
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
        if status not in ("Solve_Succeeded", "Stopped_At_Check"):
            self.stats.suboptimal += 1
        self.stats.stopped_at_check += int(stopped)
        self.stats.newton += int(by_newton)
        self.last = plan
        self.stats.ok += 1
        return self.reference_of(plan, t)

    @cached_property
    def _grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The reference's window times (every control period on ``[0, window]``), their
        intervals and the state polynomial's basis and its time derivative there: the
        same for every window, built once (``Plan.state`` rebuilds them per call)."""
        dt, T, N = self.control_period, self.window, self.N
        t = np.arange(0.0, T + 0.5 * dt, dt)
        t[-1] = min(t[-1], T)
        tn = self.planner.transcription.t_nodes(T)
        h = T / N
        k = np.clip(np.ceil((t - tn[0]) / h - 1e-9).astype(int) - 1, 0, N - 1)
        s = np.clip((t - tn[k]) / h, 0.0, 1.0)
        c = self.collocation
        return t, k, c.basis(s), c.basis(s, 1) / h

    @cached_property
    def _output(self) -> DirectFunction:
        """Output II (y, y', y'') mapped over the reference grid, on numpy buffers."""
        return DirectFunction(self.planner.mapped_readout("output_ii", self._grid[0].size))

    def reference_of(self, plan: Plan, t: float) -> Sampled:
        """The output reference handed over for the window ``plan`` solved at ``t``
        (absolute time): the contact outputs from ``plan`` (as
        :func:`ocp.compare.plan_reference` samples them, on the precomputed grid with the
        compiled output function), the object pose from the task's offline path."""
        tw, k, B0, B1 = self._grid
        nodes = plan._nodes()[k]
        Z = np.einsum("mj,mjn->mn", B0, nodes)
        nu = plan.block("nu")
        A = np.einsum("mj,mjn->mn", B1, nodes[:, :, nu])
        f = self._output
        n = tw.size
        f.in_np[0].reshape(n, -1)[:] = Z  # column-major (38, n): row-major (n, 38)
        f.in_np[1].reshape(n, -1)[:] = A
        f.call()
        y, yd, ydd = (o.reshape(n, -1).T.copy() for o in f.out_np)
        ta = tw + t
        pose, offline = self._offline_pose
        off = offline.sample(ta)  # the object pose from the task's path
        npose = pose.size
        y[pose], yd[pose], ydd[pose] = off[:npose], off[npose : 2 * npose], off[2 * npose :]
        return Sampled(ta, y, yd, ydd)

    @cached_property
    def _offline_pose(self) -> tuple[np.ndarray, Sampled]:
        """The rows of the object pose in output II (first: casroll.control.law.OUTPUT_II)
        and the offline reference of those rows alone (the same interpolation, 6 of its
        rows: the re-plan's reference takes only these from it)."""
        pose = np.arange(self.problem.system.layout.q.size_of("object"))
        off = self._offline
        return pose, Sampled(off.t, off.y[pose], off.yd[pose], off.ydd[pose])
