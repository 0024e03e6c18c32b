"""One closed-loop episode on the true plant: the controller at its rate, the plant between.

:func:`run_episode` calls a controller (:mod:`casroll.mpc.control`) every ``period`` s with
the noisy measurement of the true state, holds its torques, records the true contact forces
and integrates the :class:`~casroll.mpc.plant.TruePlant` (with the push) to the next period.
:class:`Episode` holds the arrays and :meth:`Episode.summary` the facts of the robustness
table (slip, smallest cone margin with the TRUE mu, final object error, peak normal force).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from casroll.base import interrupts
from casroll.control.forces import force_measures
from casroll.control.law import NY
from casroll.model.layout import Layout
from casroll.model.system import NX
from casroll.mpc.plant import MeasurementNoise, Push, TruePlant, noisy

__all__ = ["Episode", "run_episode"]

log = logging.getLogger(__name__)


@dataclass
class Episode:
    """Arrays of one episode; ``t`` (K + 1,) with the states, the rest per period (K,)."""

    name: str
    t: np.ndarray
    x: np.ndarray
    x_measured: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    y_ref: np.ndarray
    cone_ok: np.ndarray
    qp_violated: np.ndarray
    qp_failed: np.ndarray
    qp_binding: np.ndarray
    replanned: np.ndarray
    solve_s: np.ndarray
    wall_s: np.ndarray
    #: The names of ``x``, ``tau``, ``lam`` and ``y_ref`` (the controller's tracker's layout,
    #: its outputs named; the plant's for a controller without a tracker).
    layout: Layout
    meta: dict = field(default_factory=dict)
    #: The true contact forces (K, substeps, 8) at the end of every RK4 step of each period
    #: (the torques held; ``lam`` holds them at the periods' starts), or None.
    lam_steps: np.ndarray | None = None

    def margins(self, mu: float) -> np.ndarray:
        """``mu fn - |Ft|`` (K, 2) [N] of the true forces at the control samples."""
        return force_measures(self.lam, mu)["cone_margin"]

    def forces_along(self) -> np.ndarray:
        """The true contact forces at every node of the integrator, (K, substeps + 1, 8):
        each period's start (``lam``), then the end of each of its RK4 steps."""
        if self.lam_steps is None:
            return self.lam[:, None, :]
        return np.concatenate([self.lam[:, None, :], self.lam_steps], axis=1)

    def summary(self, mu_true: float, goal_position) -> dict:
        """The row of the robustness table (JSON-able).

        The forces are judged at every step of the integrator (:meth:`forces_along`), not
        only at the control samples: an RK4 step slips when its start or its end is
        outside the true cone, and ``slip_time_s`` adds up the steps that slip."""
        along = self.forces_along()
        K, nodes = along.shape[:2]
        fm = force_measures(along.reshape(K * nodes, -1), mu_true)
        m = fm["cone_margin"].reshape(K, nodes, -1)
        period = float(self.t[1] - self.t[0])
        cpu = self.meta.get("controller_cpu_s", np.full(1, np.nan))
        out = (m < 0).any(axis=2)  # (K, nodes)
        slipping = out[:, :-1] | out[:, 1:] if nodes > 1 else out
        err = np.asarray(self.x[-1, self.layout.x["X2"]]) - np.asarray(goal_position, float)
        return {
            "controller": self.name,
            "slip": bool(slipping.any()),
            "min_cone_margin_N": float(m.min()),
            "slip_time_s": float(slipping.sum() * period / slipping.shape[1]),
            "worst_cone_violation_N": float(max(0.0, -m.min())),
            "min_normal_force_N": float(fm["normal"].min()),
            "peak_normal_force_N": float(fm["normal"].max()),
            "final_object_error_mm": float(1e3 * np.linalg.norm(err)),
            "cone_fallback_periods": int((~self.cone_ok).sum()),
            "qp_infeasible_periods": int(self.qp_violated.sum()),
            "qp_failed_periods": int(self.qp_failed.sum()),
            "qp_binding_periods": int(self.qp_binding.sum()),
            "replans": int((self.replanned == 1).sum()),
            "replans_failed": int((self.replanned == -1).sum()),
            "controller_ms_median": float(1e3 * np.median(self.wall_s)),
            "controller_ms_p90": float(1e3 * np.percentile(self.wall_s, 90)),
            "controller_ms_max": float(1e3 * self.wall_s.max()),
            # CPU time of the controller's periods (this process), beside the wall clock
            "controller_cpu_ms_median": float(1e3 * np.median(cpu)),
            "controller_cpu_ms_p90": float(1e3 * np.percentile(cpu, 90)),
            # the controller's one-off build before the first period (not in the above)
            "controller_setup_ms": float(1e3 * self.meta.get("controller_setup_s", 0.0)),
        }


def run_episode(
    controller,
    plant: TruePlant,
    x0,
    T: float,
    *,
    push: Push | None = None,
    noise: MeasurementNoise | None = None,
    name: str = "episode",
) -> Episode:
    """Run ``controller`` on ``plant`` for ``T`` s from the true state ``x0``.

    The control period is the plant's ``period``; ``T`` must be a whole number of periods.
    Raises ValueError if the true state stops being finite (with the time).
    """
    period = plant.period
    n = int(round(T / period))
    if n < 1 or abs(n * period - T) > 1e-9 * max(1.0, T):
        raise ValueError(f"episode length T = {T} s must be a whole number of periods ({period} s)")
    push = push or Push()
    noise = noise or MeasurementNoise()
    rng = np.random.default_rng(noise.seed)
    x = np.asarray(x0, float).copy()
    plant.system.check_state(x, tol=1e-7)
    tic = time.perf_counter()
    if hasattr(controller, "reset"):
        controller.reset()  # builds what its periods need (MpcController: the QP solvers)
    setup_s = time.perf_counter() - tic
    tracker = getattr(controller, "tracker", None)  # its layout names the outputs
    X, XM = np.empty((n + 1, NX)), np.empty((n, NX))
    TAU, LAM, YR = np.empty((n, 12)), np.empty((n, 8)), np.empty((n, NY))
    LAMS = np.empty((n, plant.substeps, 8))
    ok, viol, fail = np.ones(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    bind = np.zeros(n, bool)
    rep, solve, wall = np.zeros(n, int), np.zeros(n), np.zeros(n)
    cpu = np.zeros(n)  # the controller's CPU time per period (this process)
    X[0] = x
    tic = time.perf_counter()
    ref_of = getattr(controller, "current_reference", None)
    for k in range(n):
        interrupts.check()  # a signal a library swallowed in the last period stops here
        t = k * period
        xm = noisy(plant.system, x, noise, rng)
        c0 = time.process_time()
        cmd = controller(t, xm, period)
        cpu[k] = time.process_time() - c0
        w = push.wrench(t)
        LAM[k] = plant.forces(x, cmd.tau, w)
        x, along = plant.step_forces(x, cmd.tau, w)
        LAMS[k] = along.T
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name}: the true state became non-finite by t = {t + period:.4g} s")
        X[k + 1], XM[k], TAU[k] = x, xm, cmd.tau
        ok[k], viol[k], fail[k], rep[k] = cmd.cone_ok, cmd.qp_violated, cmd.qp_failed, cmd.replanned
        bind[k] = cmd.qp_binding
        solve[k], wall[k] = cmd.solve_s, cmd.wall_s
        YR[k] = ref_of(t) if ref_of is not None else np.nan
    wall_total = time.perf_counter() - tic
    return Episode(
        name=name,
        t=np.arange(n + 1) * period,
        x=X,
        x_measured=XM,
        tau=TAU,
        lam=LAM,
        y_ref=YR,
        cone_ok=ok,
        qp_violated=viol,
        qp_failed=fail,
        qp_binding=bind,
        replanned=rep,
        solve_s=solve,
        wall_s=wall,
        layout=tracker.layout if tracker is not None else plant.system.layout,
        meta={
            "period": period,
            "T": T,
            "wall_time_s": wall_total,
            "controller_setup_s": setup_s,
            "controller_cpu_s": cpu,
        },
        lam_steps=LAMS,
    )
