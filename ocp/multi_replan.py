"""Re-planning a K-contact motion in the loop: a reference source for the K-contact MPC.

:class:`MultiReplanner` is what :class:`casroll.mpc.multi.MultiMpcController` tracks
instead of a fixed reference. Every ``period`` s (a whole number of control periods) until
``min_remaining`` s before the motion's end it projects the measured state onto a
consistent one (:meth:`casroll.model.multi.MultiContactSystem.consistent_state` from the
measured object pose, contact coordinates and rates: the effectors follow) and re-solves
:func:`ocp.multi_plan.plan_multi` from it to the goal pose at rest at the motion's end
(the same cost, the least internal force, and constraints: every contact's circular
design cone and ``fn_min``, no normal moment). The controller is handed the re-planned
contact rows of the outputs with the task's own object rows (as the two-contact
re-planner, :mod:`ocp.replan`, hands the task's object path: a reference that moves with
the measured object would erase the error the integral action must see). A re-plan that
fails keeps the last good reference, is logged (the first at WARNING) and counted; the
controller never stops.

The plan's NLP is built for every window (:func:`ocp.multi_plan.plan_multi` has no
persistent solver): about 0.65 s of CPU of building and 0.8 s in IPOPT for N = 10 on a
loaded machine -- a demonstration of re-planning, not a real-time one.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from casroll.control.multi_law import MultiTracker
from casroll.mpc.multi import MultiMpcController
from casroll.scenario.multi_robust import MultiScenario, make_controller
from casroll.scenario.multi_tasks import MultiTask

from .multi_plan import MultiPlanError, plan_multi

__all__ = ["MultiReplanner", "replanning_mpc"]

log = logging.getLogger(__name__)


@dataclass(eq=False)
class MultiReplanner:
    """A re-planned reference for the K-contact MPC (module docstring).

    Parameters
    ----------
    tracker : MultiTracker
        The controller's model and output.
    initial : casadi.Function
        The task's reference ``t -> (yd, yd_dot, yd_ddot)`` (used until the first re-plan;
        its object rows throughout).
    X2_goal, Phi2_goal : (3,)
        The object's goal pose, reached at rest at ``motion_end``.
    motion_end : float
        When the motion ends [s] (the task's reference is at rest from then on).
    control_period : float
        The controller's period [s]; ``period`` must be a whole number of them.
    period : float
        Re-plan every ``period`` s.
    N : int
        Plan intervals per window.
    min_remaining : float
        No re-plan closer than this to ``motion_end`` [s].
    smooth, fn_min, cone_margin : float
        :func:`ocp.multi_plan.plan_multi`'s.
    object_rows : int
        The leading outputs taken from ``initial`` (the object's pose: 6 without a support).
    """

    tracker: MultiTracker
    initial: ca.Function
    X2_goal: np.ndarray
    Phi2_goal: np.ndarray
    motion_end: float
    control_period: float
    period: float = 0.1
    N: int = 10
    min_remaining: float = 0.2
    smooth: float = 1e-2
    fn_min: float = 0.5
    cone_margin: float = 0.5
    object_rows: int = 6
    stats: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.tracker, MultiTracker):
            raise TypeError(
                f"MultiReplanner: tracker must be a MultiTracker, got {type(self.tracker).__name__}"
            )
        for name in ("motion_end", "control_period", "period", "min_remaining"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"MultiReplanner: {name} must be a finite number [s], got {v!r}")
            if v <= 0 and name != "min_remaining":
                raise ValueError(f"MultiReplanner: {name} must be > 0 [s], got {v!r}")
        k = round(self.period / self.control_period)
        if k < 1 or abs(k * self.control_period - self.period) > 1e-9 * self.period:
            raise ValueError(
                f"MultiReplanner: period = {self.period} s must be a whole number of control "
                f"periods ({self.control_period} s)"
            )
        self._every = k
        ny = self.tracker.ny
        if not (0 <= self.object_rows <= ny):
            raise ValueError(f"MultiReplanner: object_rows must be in [0, {ny}]")
        self.X2_goal = np.asarray(self.X2_goal, float).reshape(3)
        self.Phi2_goal = np.asarray(self.Phi2_goal, float).reshape(3)
        self.reset()

    def reset(self) -> None:
        """Before an episode: the task's reference again, the counters cleared."""
        self._ref = self.initial
        self._n = 0
        self._warned = False
        self.stats = {"replans": 0, "failed": 0, "cpu_s": [], "iterations": []}

    def _consistent(self, x: np.ndarray) -> np.ndarray:
        """The measured state projected onto a consistent one."""
        sys_ = self.tracker.system
        L = sys_.layout.x
        Uc = [x[L[f"contact{k + 1}"]] for k in range(sys_.K)]
        X2 = None if sys_.support is not None else x[L["X2"]]
        return sys_.consistent_state(X2, x[L["Phi2"]], Uc, nu=x[L["nu"]])

    def _compose(self, plan_ref: ca.Function, t0: float) -> ca.Function:
        """``t -> (yd, yd', yd'')``: the task's object rows, the plan's other rows at ``t -
        t0`` (past the plan's end: its last node at rest)."""
        t = ca.SX.sym("t")
        base = self.initial(t)
        plan = plan_ref(t - t0)
        m = self.object_rows
        out = [ca.vertcat(b[:m], p[m:]) for b, p in zip(base, plan, strict=True)]
        return ca.Function("multi_replan_reference", [t], out, ["t"], ["yd", "yd_dot", "yd_ddot"])

    def update(self, t: float, x_measured: np.ndarray):
        """``(reference, event)``: event 1 a new plan, -1 a failed re-plan, 0 neither."""
        i = self._n
        self._n += 1
        remaining = self.motion_end - t
        if i % self._every or remaining < self.min_remaining - 1e-12:
            return self._ref, 0
        c0 = time.process_time()
        try:
            xc = self._consistent(np.asarray(x_measured, float))
            plan = plan_multi(
                self.tracker.system,
                xc,
                self.X2_goal,
                self.Phi2_goal,
                remaining,
                N=self.N,
                fn_min=self.fn_min,
                cone_margin=self.cone_margin,
                smooth=self.smooth,
            )
        except (MultiPlanError, ValueError) as err:
            self.stats["failed"] += 1
            (log.debug if self._warned else log.warning)(
                "K-contact re-plan at t = %.4g s failed (%s); the last reference is kept", t, err
            )
            self._warned = True
            return self._ref, -1
        self.stats["replans"] += 1
        self.stats["cpu_s"].append(time.process_time() - c0)
        self.stats["iterations"].append(plan.stats.get("iterations", -1))
        self._ref = self._compose(plan.reference(self.tracker), t)
        return self._ref, 1


def replanning_mpc(
    scn: MultiScenario, model: MultiTask, motion_end: float = 1.0, **kw
) -> MultiMpcController:
    """The robustness scenario's MPC (:func:`casroll.scenario.multi_robust.make_controller`
    ``"mpc"``) tracking a :class:`MultiReplanner` of ``model``'s reference (its plans with
    the MPC's design cone and ``fn_min``; ``kw`` more of its parameters)."""
    mpc = make_controller(scn, model, "mpc")
    kw = {"fn_min": scn.fn_min, "cone_margin": scn.design, **kw}
    src = MultiReplanner(
        model.tracker,
        model.reference,
        model.X2_goal,
        model.Phi2_goal,
        motion_end,
        scn.period,
        **kw,
    )
    return MultiMpcController(mpc.qp, src, integral=mpc.integral, compiled=mpc.compiled)
