"""Closed-loop simulation of a :class:`~casroll.control.Tracker`: RK4 and CVODES.

Two integrators:

* ``"rk4"``: fixed-step classical Runge-Kutta of the closed-loop vector field (the law is
  re-evaluated at every stage with the reference at the stage time, so the error dynamics
  are those of the continuous loop up to O(h^4)). The steps run in chunks of a CasADi
  ``mapaccum`` rollout (no Python loop per step).
* ``"cvodes"``: CasADi's adaptive BDF integrator on the same vector field with the
  reference as an expression of time (Quintic references only).

Both keep every ``every``-th step and the last one. Around the run,
:mod:`casroll.preflight` validates the input (arguments, law parameters, the initial
state, the time step against the gains) and :mod:`casroll.checks` checks *every* state the
integrator produced --
each chunk of the rollout, whichever Function made it, and the CVODES states -- for the
contact residuals (gap, normal, psi, slip, spin against ``Simulator.tolerances``), chart,
Euler-angle and arm singularities and the squeeze; a failure raises
:class:`~casroll.checks.SimulationError` naming the time, the value and the likely cause.

The result (:class:`SimResult`) holds ``t, x, y, y_ref, tau, lambda`` and the constraint
residuals on the output grid and is saved atomically to ``.npz``.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.checks import ARM_MIN, CHART_MIN, PITCH_MIN, RunChecks, SimulationError, Tolerances
from casroll.checks import NORMAL_FLIP as NORMAL_MAX
from casroll.codegen.rollouts import rk4_step_function
from casroll.control import N_PARAMS, NY, Tracker
from casroll.defaults import DEFAULTS
from casroll.files import atomic_write, save_npz
from casroll.preflight import check_initial_error, check_params, check_run_args, rk4_gain_check
from casroll.references import Quintic, Sampled
from casroll.system import NX, TwoArmSystem

__all__ = [
    "SimResult",
    "SimulationError",
    "Simulator",
    "Tolerances",
    "atomic_write",
    "rk4_step_function",
    "save_npz",
]

log = logging.getLogger(__name__)

#: The singularity thresholds, kept here under their old names (casroll.checks has them).
_THRESHOLDS = (ARM_MIN, CHART_MIN, NORMAL_MAX, PITCH_MIN)


def _check_reference(ref) -> None:
    """A Quintic or Sampled reference of dimension 10 with finite entries."""
    if not (hasattr(ref, "sample") and hasattr(ref, "n")):
        raise ValueError(
            f"reference must be a casroll.references.Quintic or Sampled, got {type(ref).__name__}"
        )
    if ref.n != NY:
        raise ValueError(f"reference must have {NY} components, got {ref.n}")
    if isinstance(ref, Quintic):
        arrays = (ref.start, ref.goal, ref.t0, ref.t1)
    elif isinstance(ref, Sampled):
        arrays = (ref.t, ref.y, ref.yd, ref.ydd)
    else:
        arrays = ()
    if not all(np.all(np.isfinite(np.asarray(a, float))) for a in arrays):
        raise ValueError("reference has non-finite entries (NaN or inf)")


@dataclass
class SimResult:
    """A closed-loop run on the grid ``t`` (K,). Arrays are indexed ``[k, ...]``.

    Attributes
    ----------
    t : (K,) [s]
    x : (K, 38) state ``[q, U, nu]``
    y, ydot : (K, 10) output and its rate
    y_ref, ydot_ref, yddot_ref : (K, 10) reference
    tau : (K, 12) arm generalised forces
    lam : (K, 8) contact forces of the arms on the object (see ``casroll.forces``)
    cone_ok : (K,) 1 where the squeeze could satisfy both friction cones
    residuals : dict of (K, n) consistency residuals (gap, normal, psi, slip, spin)
    meta : dict of JSON-able facts (output, gains, integrator, wall time, ...)
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    ydot: np.ndarray
    y_ref: np.ndarray
    ydot_ref: np.ndarray
    yddot_ref: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    cone_ok: np.ndarray
    residuals: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``y_ref - y`` (K, 10)."""
        return self.y_ref - self.y

    def max_residuals(self) -> dict[str, float]:
        return {k: float(np.max(np.abs(v))) for k, v in self.residuals.items()}

    def save(self, path) -> Path:
        """Write ``.npz`` (arrays and ``meta`` as JSON) atomically; returns the path."""
        path = Path(path)
        arrays = {
            k: getattr(self, k)
            for k in (
                "t",
                "x",
                "y",
                "ydot",
                "y_ref",
                "ydot_ref",
                "yddot_ref",
                "tau",
                "lam",
                "cone_ok",
            )
        }
        arrays.update({f"res_{k}": v for k, v in self.residuals.items()})
        arrays["meta"] = np.array(json.dumps(self.meta))
        return save_npz(path, arrays)

    @staticmethod
    def load(path) -> SimResult:
        with np.load(path, allow_pickle=False) as d:
            res = {k[4:]: d[k] for k in d.files if k.startswith("res_")}
            kw = {k: d[k] for k in d.files if not k.startswith("res_") and k != "meta"}
            return SimResult(**kw, residuals=res, meta=json.loads(str(d["meta"])))


@dataclass(frozen=True, eq=False)
class Simulator:
    """Closed-loop simulator for one tracker.

    Parameters
    ----------
    tracker : Tracker
    dt : float
        RK4 step [s] (also the output grid of the CVODES path).
    chunk : int
        RK4 steps per rollout call; after each call every state it produced is checked
        (:class:`~casroll.checks.RunChecks`: contact residuals, singularities, squeeze).
    plant : TwoArmSystem, optional
        The system that is simulated, when it differs from the tracker's model (model
        error: e.g. the controller believes a 2.2 kg object, the plant has 2.0 kg). The
        recorded ``lam`` are then the plant's true contact forces and the residuals the
        plant's; ``cone_ok`` stays the law's own flag. Same state layout required.
    tolerances : Tolerances
        Of the run checks (default ``DEFAULTS['checks']``).
    """

    tracker: Tracker
    dt: float = DEFAULTS["simulate"]["dt"]
    chunk: int = 100
    plant: TwoArmSystem | None = None
    tolerances: Tolerances = field(default_factory=Tolerances)

    def __post_init__(self) -> None:
        ok = isinstance(self.dt, numbers.Real) and not isinstance(self.dt, bool)
        if not (ok and math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(
                f"Simulator: dt must be positive (a finite number > 0 [s]), got {self.dt!r}"
            )
        object.__setattr__(self, "dt", float(self.dt))
        if (
            isinstance(self.chunk, bool)
            or not isinstance(self.chunk, numbers.Integral)
            or self.chunk < 1
        ):
            raise ValueError(
                f"Simulator: chunk must be a positive integer (steps per rollout call), "
                f"got {self.chunk!r}"
            )
        if self.plant is not None and not isinstance(self.plant, TwoArmSystem):
            raise ValueError(
                f"Simulator: plant must be a TwoArmSystem (the simulated system), got "
                f"{type(self.plant).__name__}"
            )
        if not isinstance(self.tracker, Tracker):
            raise ValueError(
                f"Simulator: tracker must be a Tracker, got {type(self.tracker).__name__}"
            )
        if not isinstance(self.tolerances, Tolerances):
            raise ValueError(
                f"Simulator: tolerances must be a casroll.checks.Tolerances, got "
                f"{type(self.tolerances).__name__}"
            )

    @property
    def system(self) -> TwoArmSystem:
        """The simulated system: the plant, or the tracker's model."""
        return self.tracker.system if self.plant is None else self.plant

    @cached_property
    def checks(self) -> RunChecks:
        """The checks run on every state (:class:`~casroll.checks.RunChecks`)."""
        return RunChecks(self.system, self.tracker, self.tolerances, self.dt)

    @cached_property
    def field(self) -> ca.Function:
        """``(x, yd, yd_dot, yd_ddot, params) -> xdot``: the simulated closed loop."""
        if self.plant is None:
            return self.tracker.closed_loop
        x = ca.SX.sym("x", NX)
        r = [ca.SX.sym(n, NY) for n in ("yd", "yd_dot", "yd_ddot")]
        p = ca.SX.sym("params", N_PARAMS)
        tau = self.tracker.law(x, *r, p)[0]
        return ca.Function(
            f"{self.plant.name}_under_{self.tracker._name('law')}",
            [x, *r, p],
            [self.plant.xdot(x, tau)],
            ["x", "yd", "yd_dot", "yd_ddot", "params"],
            ["xdot"],
        )

    @cached_property
    def rk4_step(self) -> ca.Function:
        """``(x, r0, r1, r2, params) -> x_next``: one RK4 step of length ``dt``.

        ``r0, r1, r2`` are the stacked references ``[yd; yd'; yd'']`` (30) at ``t``,
        ``t + dt/2`` and ``t + dt``.
        """
        return rk4_step_function(self.field, self.dt, self.tracker._name("rk4_step"))

    @cached_property
    def rollout(self) -> ca.Function:
        """``(x0, R0[30 x N], R1, R2, params) -> X[38 x N]``: ``chunk`` RK4 steps."""
        step = self.rk4_step
        x = ca.MX.sym("x", NX)
        r = [ca.MX.sym(f"r{i}", 3 * NY) for i in range(3)]
        p = ca.MX.sym("params", N_PARAMS)
        body = ca.Function("body", [x, *r, p], [step(x, *r, p)])
        acc = body.mapaccum("acc", self.chunk, [0], [0])
        return acc

    # ------------------------------------------------------------------ running
    def run(
        self,
        x0,
        reference,
        T: float,
        params=None,
        method: str = DEFAULTS["simulate"]["method"],
        every: int = DEFAULTS["simulate"]["every"],
        check: bool = True,
    ) -> SimResult:
        """Simulate ``T`` seconds from ``x0`` tracking ``reference``.

        Parameters
        ----------
        x0 : (38,) consistent initial state (checked with ``TwoArmSystem.check_state``).
        reference : Quintic or Sampled, of dimension 10.
        T : float, duration [s], a whole number of steps ``dt``.
        params : (22,) law parameters (default ``Tracker.params()``), validated.
        method : ``"rk4"`` or ``"cvodes"``.
        every : keep every ``every``-th step and the last one (both methods).
        check : check every state of the run (``casroll.checks``) and raise
            :class:`~casroll.checks.SimulationError` at the first that fails. ``False``
            skips them, and a step RK4 is unstable with then only warns.

        Raises
        ------
        ValueError
            Bad input, before anything runs: arguments, parameters, an inconsistent or
            singular initial state, an angle output more than half a turn from its
            reference, a grasp the squeeze cannot hold, a step RK4 is unstable with.
        SimulationError
            A state of the run failed a check (the message names time, value and cause).
        """
        tr = self.tracker
        n_steps, every = check_run_args(self.dt, T, every, method)
        T = float(T)
        _check_reference(reference)
        try:
            x0 = np.asarray(x0, float)
        except (TypeError, ValueError):
            raise ValueError(f"x0 must be {NX} numbers (a state [q, U, nu]), got {x0!r}") from None
        self.system.check_state(x0, tol=1e-7)
        labels = tuple(tr.output.labels)
        p = check_params(tr.params() if params is None else params, labels)
        y0 = np.ravel(np.array(tr.output_fn(x0)[0]))
        check_initial_error(y0, reference.sample([0.0])[:NY, 0], labels)
        checks = self.checks
        checks.reset()
        checks.check_grasp(x0)
        checks.rk4_info = None
        if method == "rk4":
            try:
                checks.rk4_info = rk4_gain_check(p, self.dt, labels, self.tolerances.rk4_error_warn)
            except ValueError as err:
                if check:
                    raise
                log.warning("unchecked run (check=False): %s", err)
        tic = time.perf_counter()
        if method == "rk4":
            t, X = self._run_rk4(x0, reference, n_steps, every, p, check)
        else:
            t, X = self._run_cvodes(x0, reference, n_steps, every, p, check)
        wall = time.perf_counter() - tic
        res = self._result(t, X, reference, p, method, wall)
        res.meta["tolerances"] = self.tolerances.as_dict()
        if check:
            res.meta["max_residuals"] = dict(checks.max_seen)
        if checks.rk4_info is not None:
            res.meta["rk4_error_estimate"] = checks.rk4_info["error"]
        if checks.events:
            res.meta["warnings"] = list(checks.events)
        return res

    def _run_rk4(self, x0, ref, n_steps, every, p, check):
        h = self.dt
        ts, xs = [0.0], [x0]
        x = x0
        k = 0
        roll = self.rollout
        while k < n_steps:
            m = min(self.chunk, n_steps - k)
            t = (k + np.arange(self.chunk)) * h
            R0, R1, R2 = ref.sample(t), ref.sample(t + h / 2), ref.sample(t + h)
            if not all(np.all(np.isfinite(R[:, :m])) for R in (R0, R1, R2)):
                raise ValueError(
                    f"the reference is not finite between t = {t[0]:.4g} s and {t[m - 1] + h:.4g} s"
                )
            Xc = np.array(roll(x, R0, R1, R2, p))
            steps = k + 1 + np.arange(m)
            if check:
                self.checks.check(Xc[:, :m], steps * h)
            keep = (steps % every == 0) | (steps == n_steps)
            ts.extend(steps[keep] * h)
            xs.extend(Xc[:, :m][:, keep].T)
            x = Xc[:, m - 1]
            k += m
        return np.array(ts), np.array(xs)

    def _run_cvodes(self, x0, ref, n_steps, every, p, check):
        if not isinstance(ref, Quintic):
            raise ValueError("the cvodes path needs a Quintic reference; use method='rk4'")
        x = ca.SX.sym("x", NX)
        t = ca.SX.sym("t")
        yd, yd1, yd2 = ref.sym(t)
        ode = self.field(x, yd, yd1, yd2, p)
        steps = np.arange(every, n_steps + 1, every)
        if steps.size == 0 or steps[-1] != n_steps:
            steps = np.append(steps, n_steps)
        grid = np.concatenate([[0.0], steps * self.dt])  # the RK4 path's output grid
        F = ca.integrator(
            "closed_loop_cvodes",
            "cvodes",
            {"x": x, "t": t, "ode": ode},
            0.0,
            grid[1:],
            {"abstol": 1e-11, "reltol": 1e-11, "max_num_steps": 100000},
        )
        try:
            X = np.array(F(x0=x0)["xf"])
        except RuntimeError as err:
            raise SimulationError(
                f"the CVODES integrator failed: {str(err).splitlines()[-1]}; try method='rk4' "
                f"to locate the failure"
            ) from None
        if check:
            self.checks.check(X, grid[1:])
        return grid, np.vstack([x0, X.T])

    def _result(self, t, X, ref, p, method, wall) -> SimResult:
        tr = self.tracker
        K = len(t)
        R = ref.sample(t)
        law = tr.law.map(K)
        out = tr.output_fn.map(K)
        Y, Yd = (np.array(a).T for a in out(X.T))
        tau, lam, ok = (np.array(a).T for a in law(X.T, R[:NY], R[NY : 2 * NY], R[2 * NY :], p))
        plant = self.system
        if self.plant is not None:  # the true forces, not those the law predicts
            lam = np.array(plant.contact_forces.map(K)(X.T, tau.T)[0]).T
        res = plant.residuals.map(K)(X.T)
        names = plant.residuals.name_out()
        residuals = {n: np.array(r).T for n, r in zip(names, res, strict=True)}
        D = np.array(tr.lie.map(K)(X.T)[1]).reshape(NY, K, -1).transpose(1, 0, 2)
        cond = np.full(K, np.inf)  # a non-finite state (unchecked run that diverged): inf
        ok = np.all(np.isfinite(D), axis=(1, 2))
        if ok.any():
            sv = np.linalg.svd(D[ok], compute_uv=False)
            cond[ok] = sv[:, 0] / sv[:, -1]
        meta = {
            "max_cond_decoupling": float(cond.max()),
            "output": tr.output.name,
            "labels": list(tr.output.labels),
            "method": method,
            "dt": self.dt,
            "T": float(t[-1]),
            "wall_time_s": wall,
            "real_time_factor": float(t[-1]) / wall if wall > 0 else None,
            "params": p.tolist(),
            "system": tr.system.name,
        }
        if self.plant is not None:
            meta.update(
                plant=plant.name,
                plant_object_mass=plant.obj_body.mass,
                model_object_mass=tr.system.obj_body.mass,
            )
        return SimResult(
            t=t,
            x=X,
            y=Y,
            ydot=Yd,
            y_ref=R[:NY].T,
            ydot_ref=R[NY : 2 * NY].T,
            yddot_ref=R[2 * NY :].T,
            tau=tau,
            lam=lam,
            cone_ok=ok.ravel(),
            residuals=residuals,
            meta=meta,
        )
