"""Sampled-data controllers of the outputs: the paper's tracker (optionally with integral
action) and the force-aware MPC, both realised by the law.

Every controller is called once per control period with the time and the *measured* state
and returns the torques to hold over the period (:class:`Command`).

* :class:`TrackerController`: ``tau = law(x, r, r', r'' + Ki xi)`` -- the paper's PD outer
  loop; with :class:`IntegralAction` the integral term enters as an extra ``yd''``, the
  law untouched.
* :class:`MpcController`: each period one QP (:class:`~casroll.mpc.qp.MpcQP`) on the
  affine force and torque maps re-linearised at the measured state; the first command
  ``v_0`` is realised by the law (``law(x, y, y', v_0)``: with ``yd = y``, ``yd' = y'`` the
  outer loop's feedback terms vanish and ``y'' = v_0``). A reference source may be
  re-planned in the loop (:class:`ReferenceSource`, e.g. :class:`ocp.replan.Replanner`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np

from casroll.control.law import N_PARAMS, NY, Tracker
from casroll.model.system import NX
from casroll.mpc.maps import parametric_affine_maps
from casroll.mpc.plant import compiled_or_vm
from casroll.mpc.qp import MAP_SHAPES, MpcQP
from casroll.mpc.step import C_SOLVERS, FastStep, parametric_law
from casroll.sim.plants import theta_of

__all__ = [
    "Command",
    "IntegralAction",
    "MpcController",
    "ReferenceSource",
    "TrackerController",
    "check_horizon",
    "check_measurement",
]

log = logging.getLogger(__name__)

#: Control periods whose reference windows :class:`MpcController` samples in one call.
WINDOW_BLOCK = 64


def check_measurement(t: float, x) -> np.ndarray:
    """The measured state as a (38,) float array; ValueError if it is not finite."""
    x = np.asarray(x, float)
    if x.shape != (NX,):
        raise ValueError(f"measured state must have shape ({NX},), got {x.shape} at t = {t:.4g} s")
    bad = ~np.isfinite(x)
    if bad.any():
        raise ValueError(
            f"measured state at t = {t:.4g} s has non-finite entries at indices "
            f"{np.flatnonzero(bad).tolist()} (x = [q(18), U(10), nu(10)]): check the sensors"
        )
    return x


@dataclass
class Command:
    """One control period's output: the torques and what the controller knows about them."""

    tau: np.ndarray
    cone_ok: bool
    v: np.ndarray
    qp_violated: bool = False
    qp_failed: bool = False
    qp_binding: bool = False  # the QP changed the tracker's command (a constraint binds)
    replanned: int = 0  # 1 a new plan taken, -1 a re-plan failed (last good plan kept)
    solve_s: float = 0.0
    wall_s: float = 0.0


@dataclass
class IntegralAction:
    """Integral of the output error with anti-windup.

    ``xi' = r - y``; its term ``Ki xi`` is added to the commanded acceleration. Anti-windup:
    ``|Ki xi|`` is clamped to ``limit`` per output, and the integral is frozen in periods
    where the command could not be realised (the law's cone fallback, a violated QP).

    Parameters
    ----------
    ki : (10,) integral gains [1/s^3]
    limit : (10,) largest integral term per output (output acceleration units)
    """

    ki: np.ndarray
    limit: np.ndarray
    xi: np.ndarray = field(default_factory=lambda: np.zeros(NY))

    def __post_init__(self) -> None:
        self.ki = np.broadcast_to(np.asarray(self.ki, float), (NY,)).copy()
        self.limit = np.broadcast_to(np.asarray(self.limit, float), (NY,)).copy()
        if np.any(~np.isfinite(self.ki)) or np.any(self.ki < 0):
            raise ValueError(f"IntegralAction: ki must be finite and >= 0, got {self.ki}")
        if np.any(~(self.limit > 0)):
            raise ValueError(f"IntegralAction: limit must be positive, got {self.limit}")
        self.xi = np.zeros(NY)

    @staticmethod
    def from_time(kp, integral_time: float, limit) -> IntegralAction:
        """``Ki = Kp / Ti`` (stable with the tracker's PD when ``Ki < Kp Kd``)."""
        if not (math.isfinite(integral_time) and integral_time > 0):
            raise ValueError(f"integral time must be positive, got {integral_time!r}")
        return IntegralAction(np.asarray(kp, float) / integral_time, limit)

    def reset(self) -> None:
        self.xi = np.zeros(NY)

    @property
    def term(self) -> np.ndarray:
        return self.ki * self.xi

    def update(self, dt: float, error: np.ndarray, freeze: bool = False) -> None:
        if freeze:
            return
        xi = self.xi + dt * error
        cap = np.where(self.ki > 0, self.limit / np.where(self.ki > 0, self.ki, 1.0), 0.0)
        self.xi = np.minimum(np.maximum(xi, -cap), cap)  # np.clip's values, fewer calls


class ReferenceSource(Protocol):
    """What the MPC tracks: the current reference, possibly re-planned in the loop."""

    def update(self, t: float, x_measured: np.ndarray):
        """Return ``(reference, event)``: a reference with ``sample(times)`` and ``at(t)``
        and ``event`` 0 (unchanged), 1 (re-planned) or -1 (re-plan failed)."""
        ...


@dataclass
class _Static:
    reference: object

    def update(self, t, x):
        return self.reference, 0


def _duration(reference) -> float:
    t = getattr(reference, "t", None)
    if t is not None:
        return float(np.asarray(t)[-1] - np.asarray(t)[0])
    return math.inf


@dataclass(eq=False)
class _LawFunctions:
    """The law, the output and (``with_maps``) the affine maps of ``tracker``'s model, with
    the object's mass properties an input (:func:`casroll.mpc.step.parametric_law`,
    :func:`casroll.mpc.maps.parametric_affine_maps`), called with the model's: one library
    for every model mass (a family of model masses compiled a library per mass before, ~25
    s each on a loaded machine)."""

    tracker: Tracker
    compiled: bool | None = None
    with_maps: bool = False

    @cached_property
    def theta(self) -> np.ndarray:
        return theta_of(self.tracker.system.obj_body)

    @cached_property
    def fns(self) -> dict:
        law = parametric_law(self.tracker)
        out = self.tracker.output_fn
        fs = [law, out] + ([parametric_affine_maps(self.tracker)] if self.with_maps else [])
        tag = "mpc_law_maps" if self.with_maps else "mpc_law"
        f = compiled_or_vm(fs, tag, self.compiled)
        self._names = [F.name() for F in fs]
        return f

    def law(self, x, yd, yd1, yd2, p):
        return self.fns[self._names[0]](x, yd, yd1, yd2, p, self.theta)

    def output(self, x):
        return self.fns[self._names[1]](x)

    def maps(self, x):
        return self.fns[self._names[2]](x, self.theta)


@dataclass(eq=False)
class TrackerController:
    """The paper's tracker, sampled: ``tau = law(x, r, r', r'' + Ki xi, params)``."""

    tracker: Tracker
    reference: object
    params: np.ndarray
    integral: IntegralAction | None = None
    compiled: bool | None = None

    def __post_init__(self) -> None:
        self.params = np.asarray(self.params, float)
        if self.params.shape != (N_PARAMS,):
            raise ValueError(f"params must have shape ({N_PARAMS},), got {self.params.shape}")
        self._f = _LawFunctions(self.tracker, self.compiled)

    def reset(self) -> None:
        """Before an episode: the integral cleared and the law's functions built (compiled
        or loaded), so that the first period does not hold that one-off build."""
        if self.integral is not None:
            self.integral.reset()
        self._f.fns  # noqa: B018 - cached

    def current_reference(self, t: float) -> np.ndarray:
        return self.reference.at(t)[0]

    def __call__(self, t: float, x, dt: float) -> Command:
        tic = time.perf_counter()
        x = check_measurement(t, x)
        r, r1, r2 = self.reference.at(t)
        extra = self.integral.term if self.integral is not None else 0.0
        tau, _, ok = self._f.law(x, r, r1, r2 + extra, self.params)
        ok = bool(ok[0] > 0.5)
        if self.integral is not None:
            y = self._f.output(x)[0]
            self.integral.update(dt, r - y, freeze=not ok)
        return Command(tau, ok, v=np.full(NY, np.nan), wall_s=time.perf_counter() - tic)


@dataclass(eq=False)
class MpcController:
    """Force-aware MPC realised by the law (module docstring).

    Parameters
    ----------
    tracker : Tracker
        The controller's model and output (its lean law realises the MPC's command).
    reference : reference or ReferenceSource
        A fixed reference (``sample``/``at``) or a source re-planned in the loop.
    qp : MpcQP
        The QP (its ``kp, kd`` are the outer loop's; its ``ki`` the integral gain).
    params : (22,)
        The law's parameters (its ``fn_min`` and ``mu`` decide the squeeze that realises
        the command; use the QP's ``mu`` and ``fn_min`` so that a feasible QP certifies it).
    integral : IntegralAction, optional
        Must have the QP's ``ki``.
    compiled : bool, optional
        The law and maps as compiled C (None: when a compiler works).
    fast : bool, optional
        The whole period as one compiled C function (:mod:`casroll.mpc.step`: output,
        maps, QP data, the QP with daqp or qrqp, the law; called through
        ``Function.buffer()``); a period whose QP does not pass the step's KKT check is
        redone on the Python path (with its fallback solver). None (default): when
        ``compiled`` is not False, the QP's solver generates C and compiling works.
    estimator : ModelErrorEstimator, optional
        Online estimation of the model's error
        (:class:`casroll.estimator.model_error.ModelErrorEstimator`). With it a period runs
        as one compiled C function (:mod:`casroll.mpc.est_step`; the first period and a
        period whose QP fails the check on the Python path): the estimated force offset
        ``Lam d_hat`` is added to the
        force maps, each force row is tightened by ``confidence`` standard deviations of
        the predicted force's error (the robust design cone), and the command is realised
        through the maps with the least squeeze that keeps the first step's rows
        (:meth:`MpcQP.least_squeeze`) instead of the law's own squeeze (which knows only
        the model).
    confidence : float
        ``k`` of the robust cone: a row ``a^T lambda <= u`` is kept as ``a^T lambda_pred
        <= u - k sqrt(a^T Sigma_lam a)`` (one-sided probability ``Phi(k)``).
    record : bool
        Keep the estimator's per-period read-outs in the list ``estimates`` (for checks).
    """

    tracker: Tracker
    reference: object
    qp: MpcQP
    params: np.ndarray
    integral: IntegralAction | None = None
    compiled: bool | None = None
    fast: bool | None = None
    estimator: object | None = None
    confidence: float = 2.0
    record: bool = False
    infeasible_steps: int = 0
    failed_steps: int = 0

    def __post_init__(self) -> None:
        self.params = np.asarray(self.params, float)
        if self.params.shape != (N_PARAMS,):
            raise ValueError(f"params must have shape ({N_PARAMS},), got {self.params.shape}")
        if self.integral is not None and not np.allclose(self.integral.ki, self.qp.ki):
            raise ValueError("MpcController: the integral action's ki must equal the QP's ki")
        if self.integral is None and any(self.qp.ki):
            raise ValueError("MpcController: the QP has ki > 0 but no IntegralAction was given")
        self.source = (
            self.reference if hasattr(self.reference, "update") else _Static(self.reference)
        )
        ref0, _ = self.source.update(0.0, None) if isinstance(self.source, _Static) else (None, 0)
        if ref0 is not None:
            check_horizon(self.qp, ref0)
        self._f = _LawFunctions(self.tracker, self.compiled, with_maps=True)
        self._warm = None
        self._logged = False
        self._ref = None
        self._horizon = self.qp.h * np.arange(self.qp.N)
        self._xi0 = np.zeros(NY)
        self._s_ref = 0.0  # the last accepted squeeze (the QP's regularising term)
        self.retried_steps = 0
        if self.estimator is not None and not (
            math.isfinite(self.confidence) and self.confidence >= 0
        ):
            raise ValueError(f"confidence must be finite and >= 0, got {self.confidence!r}")
        self._tau_prev = None
        self.estimates: list[dict] = []
        self._windows = None

    def _window(self, ref, t: float, dt: float, event: int = 0) -> np.ndarray:
        """The reference over the horizon from ``t``: ``R = ref.sample(t + h k)`` (3 NY x
        N), column-major. While the periods follow their grid ``t_i = t_0 + i dt`` (to
        1e-9 dt) and the reference is the same, the windows of ``WINDOW_BLOCK`` periods
        are sampled in one vectorised call and read per period (the sampling was about a
        third of a compiled period's Python time); the same numbers up to the rounding of
        the times ``t_0 + i dt``. A new reference (``event`` != 0 or another object) or a
        period off the grid samples afresh."""
        c = self._windows
        if c is not None and c[0] is ref and event == 0 and c[2] == dt:
            _, t0, _, block = c
            i = round((t - t0) / dt)
            on_grid = abs(t - (t0 + i * dt)) <= 1e-9 * dt
            if on_grid and 0 <= i < len(block):
                return block[i]
            if not (on_grid and i == len(block)):  # off the block's grid: this period alone
                return ref.sample(t + self._horizon)
        times = (t + dt * np.arange(WINDOW_BLOCK))[:, None] + self._horizon[None, :]
        S = ref.sample(times.ravel())  # (3 NY, block N), period-major columns
        n = S.shape[0]
        block = S.reshape(n, WINDOW_BLOCK, -1).transpose(1, 2, 0).copy().transpose(0, 2, 1)
        self._windows = (ref, t, dt, block)
        return block[0]

    @cached_property
    def _step(self):
        """The compiled whole period (:class:`~casroll.mpc.step.FastStep`; with an estimator
        :class:`~casroll.mpc.est_step.FastEstimatedStep`), or None (the Python path)."""
        want = self.fast
        if want is None:
            want = self.compiled is not False and self.qp.solver in C_SOLVERS
        if not want:
            return None
        if self.qp.solver not in C_SOLVERS:
            raise ValueError(
                f"MpcController(fast=True) needs a QP solver that generates C "
                f"({', '.join(C_SOLVERS)}), got {self.qp.solver!r}"
            )
        if self.estimator is not None:
            from casroll.mpc.est_step import FastEstimatedStep

            step = FastEstimatedStep(self.qp, self.tracker, self.estimator, self.confidence)
        else:
            step = FastStep(self.qp, self.tracker)
        try:
            step.function  # noqa: B018 - compile (or load) now
        except Exception as err:
            if self.fast:
                raise
            log.warning("MPC step: compiling failed (%s); using the Python path", err)
            return None
        return step

    def reset(self) -> None:
        """Before an episode: the state cleared, and everything a period may need built
        (the compiled step; the Python path's law, output and maps and its solver,
        fallback solver and KKT check, :meth:`MpcQP.prepare`), so that no period's time
        holds a one-off build (in a cold cache the Python path's functions took 17 s to
        compile in the first period that needed them)."""
        self._warm = None
        self._logged = False
        self._ref = None
        self._s_ref = 0.0
        self.retried_steps = 0
        self._tau_prev = None
        self.estimates = []
        self._windows = None
        if self.estimator is not None:
            self.estimator.reset()
            self.estimator.functions  # noqa: B018 - compiled (or loaded) now
        if self._step is not None:
            self._step.reset()
        self._f.fns  # noqa: B018 - the Python path serves every period the step refuses
        self.qp.prepare()
        self.infeasible_steps = self.failed_steps = 0
        if self.integral is not None:
            self.integral.reset()
        if hasattr(self.source, "reset"):
            self.source.reset()

    def current_reference(self, t: float) -> np.ndarray:
        return self._ref.at(t)[0]

    def __call__(self, t: float, x, dt: float) -> Command:
        tic = time.perf_counter()
        x = check_measurement(t, x)
        ref, event = self.source.update(t, x)
        self._ref = ref
        step = self._step
        if self.estimator is not None:
            return self._estimated_period(tic, t, x, dt, ref, event, step)
        if step is not None:
            R = self._window(ref, t, dt, event)
            xi = self.integral.xi if self.integral is not None else self._xi0
            t0 = time.perf_counter()
            out = step(x, R, xi, self.params, self._s_ref)
            solve_s = time.perf_counter() - t0
            self.retried_steps += int(out["retried"])
            if out["ok"]:
                self._s_ref = float(out["w"][NY * self.qp.n_blocks])
                return self._finish(tic, t, dt, out, R, event, solve_s)
            self._warm = None  # the Python path below, cold
        return self._python_period(tic, t, x, dt, ref, event)

    def _estimated_period(self, tic, t, x, dt, ref, event, step) -> Command:
        """A period of (d): the compiled (d) step when it exists and the filter has a
        pending prediction (from the second period on), else the Python path; a C period
        whose QP fails the KKT check is redone there, with the same noise terms."""
        est = self.estimator
        if step is None or est._pending is None or self._tau_prev is None:
            return self._python_period(tic, t, x, dt, ref, event)
        qp = self.qp
        R = self._window(ref, t, dt, event)
        xi = self.integral.xi if self.integral is not None else self._xi0
        inputs = est.noise_inputs(x, self._tau_prev)
        t0 = time.perf_counter()
        out = step(x, R, xi, self._s_ref, self._tau_prev, inputs)
        solve_s = time.perf_counter() - t0
        self.retried_steps += int(out["retried"])
        if not out["ok"]:
            self._warm = None  # the Python path below, cold, with the same noise inputs
            est._noise_terms = terms = (est.noise_cov(inputs), inputs[4])
            return self._python_period(tic, t, x, dt, ref, event, terms)
        w = out["w"]
        nb = NY * qp.n_blocks
        self._s_ref = float(w[nb])
        slack_f, slack_t = float(w[-2]), float(w[-1])
        violated = slack_f > 1e-6 or slack_t > 1e-6
        if violated:
            self.infeasible_steps += 1
            self._log_infeasible(t, slack_f, slack_t)
        ok = bool(out["cone_ok"][0] > 0.5)
        tau, v = out["tau"].copy(), out["v"].copy()
        self._tau_prev = tau
        if self.record:
            self._record_estimate(
                t,
                est,
                out["lambda_pred"].copy(),
                out["lam_cov"].reshape(8, 8, order="F").copy(),
                out["tightening"].copy(),
                float(out["squeeze"][0]),
            )
        if self.integral is not None:
            self.integral.update(dt, R[:NY, 0] - out["y"], freeze=(not ok) or violated)
        return Command(
            tau,
            ok,
            v=v,
            qp_violated=violated,
            qp_binding=bool(np.abs(w[:nb]).max() > 1e-9 * (1 + np.abs(v).max())),
            replanned=event,
            solve_s=solve_s,
            wall_s=time.perf_counter() - tic,
        )

    def _record_estimate(self, t, est, lam_pred, lam_cov, tightening, squeeze) -> None:
        """One period's estimator read-out in ``self.estimates`` (either path of row (d))."""
        m_hat, m_sd = est.mass()
        self.estimates.append(
            {
                "t": t,
                "wrench": est.wrench,
                "wrench_cov": est.wrench_cov,
                # the filtered d of the previous period (None in the first)
                "posterior": est.posterior,
                "nis": est.nis[-1] if est.nis else None,
                "mass": m_hat,
                "mass_sd": m_sd,
                "lam_pred": lam_pred,
                "lam_cov": lam_cov,
                "tightening": tightening,
                "squeeze": squeeze,
            }
        )

    def _finish(self, tic, t, dt, out, R, event, solve_s) -> Command:
        """A period of the compiled step (its QP passed the KKT check)."""
        w = out["w"]
        qp = self.qp
        slack_f, slack_t = float(w[-2]), float(w[-1])
        violated = slack_f > 1e-6 or slack_t > 1e-6
        v = out["v"].copy()
        if violated:
            self.infeasible_steps += 1
            self._log_infeasible(t, slack_f, slack_t)
        ok = bool(out["cone_ok"][0] > 0.5)
        if self.integral is not None:
            self.integral.update(dt, R[:NY, 0] - out["y"], freeze=(not ok) or violated)
        nb = NY * qp.n_blocks
        return Command(
            out["tau"].copy(),
            ok,
            v=v,
            qp_violated=violated,
            qp_binding=bool(np.abs(w[:nb]).max() > 1e-9 * (1 + np.abs(v).max())),
            replanned=event,
            solve_s=solve_s,
            wall_s=time.perf_counter() - tic,
        )

    def _log_infeasible(self, t, slack_f, slack_t) -> None:
        if not self._logged:
            log.warning(
                "MPC QP infeasible at t = %.4g s: no command keeps every contact in its "
                "cone and the torques in bounds; using the least-violating one (force "
                "slack %.3g N, torque slack %.3g of the bound). Logged once per episode; "
                "every such period is flagged in the result.",
                t,
                slack_f,
                slack_t,
            )
            self._logged = True

    def _python_period(self, tic, t, x, dt, ref, event, terms=None) -> Command:
        """A period on the Python path: numpy QP data, ``conic`` (with its fallback);
        ``terms``: the estimator's noise terms when a compiled period already took them."""
        y, y1 = self._f.output(x)
        maps = self._f.maps(x)
        maps = [m.reshape(sh, order="F") for m, sh in zip(maps, MAP_SHAPES, strict=True)]
        qp = self.qp
        R = self._window(ref, t, dt, event)
        xi = self.integral.xi if self.integral is not None else np.zeros(NY)
        est = self.estimator
        offset = tight = None
        if est is not None:
            est.observe(x)
            tau_lin = self._tau_prev
            if tau_lin is None:  # the first period: the tracker's torques at this state
                r0, r1, r2 = R[:NY, 0], R[NY : 2 * NY, 0], R[2 * NY :, 0]
                tau_lin = self._f.law(x, r0, r1, r2, self.params)[0]
            offset, cov = est.force_model(x, tau_lin, terms)
            Wl, _ = qp.force_rows
            tight = self.confidence * np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", Wl, cov, Wl), 0))
        res, warm = qp.solve(
            qp.data(maps, y, y1, xi, R, self._s_ref, force_offset=offset, tightening=tight),
            self._warm,
        )
        r0 = R[:NY, 0]
        self.retried_steps += int(res.retried)
        failed = not res.success
        usable = bool(np.all(np.isfinite(res.w)))
        if failed:  # keep the loop alive, flagged: the least-violating try, else the tracker
            self.failed_steps += 1
            if usable:
                v = res.v
            else:
                v = R[2 * NY :, 0] + np.array(qp.kd) * (R[NY : 2 * NY, 0] - y1)
                v = v + np.array(qp.kp) * (r0 - y) + np.array(qp.ki) * xi
            self._warm = None
            if not self._logged:
                log.warning(
                    "MPC QP failed at t = %.4g s (%s): %s is used for this period (logged "
                    "once per episode; counted in the result)",
                    t,
                    res.status,
                    "the least-violating solution" if usable else "the tracker's command",
                )
                self._logged = True
        else:
            v = res.v
            self._warm = warm
            self._s_ref = res.s
        if res.violated and not failed:
            self.infeasible_steps += 1
            self._log_infeasible(t, res.slack_force, res.slack_torque)
        if est is None:
            tau, _, ok = self._f.law(x, y, y1, v, self.params)
            ok = bool(ok[0] > 0.5)
        else:  # realised through the maps: the least squeeze keeping the corrected rows
            s_least, ok = qp.least_squeeze(maps, v, offset, tight)
            s_used = s_least if ok else res.s
            lam_c, Lv, e_s, tau_c, Tv, t_s = maps
            tau = tau_c.ravel() + Tv @ v + s_used * t_s.ravel()
            est.after_command(x, tau)
            self._tau_prev = tau
            if self.record:
                lam_pred = lam_c.ravel() + Lv @ v + s_used * e_s.ravel() + offset
                self._record_estimate(t, est, lam_pred, cov, tight, s_used)
        if self.integral is not None:
            self.integral.update(dt, r0 - y, freeze=(not ok) or res.violated or failed)
        return Command(
            tau,
            ok,
            v=np.asarray(v, float).copy(),
            qp_violated=bool(res.violated and not failed),
            qp_failed=failed,
            qp_binding=bool(
                not failed
                and np.abs(res.w[: NY * qp.n_blocks]).max() > 1e-9 * (1 + np.abs(v).max())
            ),
            replanned=event,
            solve_s=res.solve_s,
            wall_s=time.perf_counter() - tic,
        )


def check_horizon(qp: MpcQP, reference) -> None:
    """ValueError if the MPC horizon ``N h`` is longer than the reference."""
    dur = _duration(reference)
    if qp.N * qp.h > dur + 1e-9:
        raise ValueError(
            f"MPC horizon N h = {qp.N} x {qp.h:g} s = {qp.N * qp.h:g} s is longer than the "
            f"plan ({dur:g} s): shorten the horizon (mpc.N, mpc.step) or plan further"
        )
