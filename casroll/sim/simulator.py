"""Closed-loop simulation of a :class:`~casroll.control.law.Tracker`: RK4 and CVODES.

Two integrators:

* ``"rk4"``: fixed-step classical Runge-Kutta of the closed-loop vector field (the law is
  re-evaluated at every stage with the reference at the stage time, so the error dynamics
  are those of the continuous loop up to O(h^4)). The steps run in chunks of a CasADi
  ``mapaccum`` rollout (no Python loop per step).
* ``"cvodes"``: CasADi's adaptive BDF integrator on the same vector field with the
  reference as an expression of time (Quintic references only).

Both keep every ``every``-th step and the last one. Around the run,
:mod:`casroll.control.preflight` validates the input (arguments, law parameters, the initial
state, the time step against the gains) and :mod:`casroll.sim.checks` checks *every* state the
integrator produced --
each chunk of the rollout, whichever Function made it, and the CVODES states -- for the
contact residuals (gap, normal, psi, slip, spin against ``Simulator.tolerances``), chart,
Euler-angle and arm singularities, the squeeze and the surfaces' domains (a contact off
its plane effector's plate by more than ``Tolerances.plate_overhang``); a failure raises
:class:`~casroll.sim.checks.SimulationError` naming the time, the value and the likely cause.

The result (:class:`SimResult`) holds ``t, x, y, y_ref, tau, lambda`` and the constraint
residuals on the output grid and is saved atomically to ``.npz``.
"""

from __future__ import annotations

import logging
import math
import numbers
import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.base.files import atomic_write, save_npz
from casroll.codegen.errors import CodegenError
from casroll.codegen.functions import forward_dynamics
from casroll.codegen.loader import DirectFunction
from casroll.codegen.rollouts import rk4_step_function, rollout_function, zoh_step_function
from casroll.codegen.simulation import (
    AUTO_COMPILE_MAX_INSTRUCTIONS,
    SimulatorSpec,
    decoupling_function,
    field_size,
    plant_field,
    simulator_library,
)
from casroll.control.law import Tracker
from casroll.control.preflight import (
    check_initial_error,
    check_params,
    check_run_args,
    rk4_gain_check,
    zoh_gain_check,
)
from casroll.control.references import Quintic, Sampled
from casroll.model.layout import Layout
from casroll.model.system import TwoArmSystem
from casroll.sim.checks import (
    ARM_MIN,
    CHART_MIN,
    CHUNK,
    PITCH_MIN,
    RunChecks,
    SimulationError,
    Tolerances,
    max_condition,
    plate_edges,
)
from casroll.sim.checks import NORMAL_FLIP as NORMAL_MAX
from casroll.sim.result import LazyMeta, SimResult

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

#: The singularity thresholds, importable here under their old names (casroll.sim.checks
#: has them; the sweep's compiled loop uses them).
_THRESHOLDS = (ARM_MIN, CHART_MIN, NORMAL_MAX, PITCH_MIN)


def reference_layout(layout: Layout):
    """Slices of ``yd``, ``yd'``, ``yd''`` in a stacked reference ``[yd; yd'; yd'']``."""
    ny = layout.ny
    return slice(0, ny), slice(ny, 2 * ny), slice(2 * ny, 3 * ny)


def _check_reference(ref, layout: Layout) -> None:
    """A Quintic or Sampled reference of dimension ny with finite entries."""
    if not (hasattr(ref, "sample") and hasattr(ref, "n")):
        raise ValueError(
            f"reference must be a casroll.control.references.Quintic or Sampled, "
            f"got {type(ref).__name__}"
        )
    if ref.n != layout.ny:
        raise ValueError(
            f"reference must have {layout.ny} components ({', '.join(layout.y.names)}), got {ref.n}"
        )
    if isinstance(ref, Quintic):
        arrays = (ref.start, ref.goal, ref.t0, ref.t1)
    elif isinstance(ref, Sampled):
        arrays = (ref.t, ref.y, ref.yd, ref.ydd)
    else:
        arrays = ()
    if not all(np.all(np.isfinite(np.asarray(a, float))) for a in arrays):
        raise ValueError("reference has non-finite entries (NaN or inf)")


class _ChunkReferences:
    """The references of a run's rollout chunks, sampled in blocks of many chunks (one
    vectorised ``sample`` call per block rather than one per chunk)."""

    BLOCK_STEPS = 10_000

    def __init__(self, ref, h: float, n: int, stages, n_steps: int) -> None:
        self.ref, self.h, self.n, self.stages = ref, h, n, stages
        self.per_block = max(1, self.BLOCK_STEPS // n) * n
        self.n_steps = n_steps
        self.start, self.R = -1, None

    def chunk(self, k: int) -> list[np.ndarray]:
        """``[R0, R1, R2]`` (or ``[R0]``) of the chunk starting at step ``k``."""
        if self.R is None or not (self.start <= k < self.start + self.per_block):
            self.start = k
            nb = min(self.per_block, -(-(self.n_steps - k) // self.n) * self.n)
            t = (k + np.arange(nb)) * self.h
            self.R = self.ref.sample(np.concatenate([t + c * self.h for c in self.stages]))
            self.nb = nb
            # Steps (of this block) with a non-finite reference at one of their stages.
            bad = ~np.isfinite(self.R).all(axis=0).reshape(len(self.stages), nb).all(axis=0)
            self.bad = np.nonzero(bad)[0]
        i = k - self.start
        return [
            self.R[:, s * self.nb + i : s * self.nb + i + self.n] for s in range(len(self.stages))
        ]

    def finite(self, k: int, m: int) -> bool:
        """Whether the ``m`` steps from step ``k`` (sampled by :meth:`chunk`) have a finite
        reference at every stage."""
        if not self.bad.size:
            return True
        i = k - self.start
        return not np.any((self.bad >= i) & (self.bad < i + m))


class _CheckBatch:
    """Rollout chunks checked together, :data:`BATCH_STEPS` states at a time: each
    chunk's states and its last state's decoupling, in order, as if checked one chunk at
    a time (:meth:`RunChecks.check` with ``ends``), for a tenth of the calls. A failure
    is found after the rollout has gone at most a batch past it; the error is the same."""

    BATCH_STEPS = 1000

    def __init__(self, checks: RunChecks, h: float, x0: np.ndarray) -> None:
        self.checks, self.h, self.prev = checks, h, x0
        self.blocks: list[np.ndarray] = []
        self.steps: list[np.ndarray] = []
        self.size = 0

    def add(self, X: np.ndarray, steps: np.ndarray) -> None:
        self.blocks.append(X)
        self.steps.append(steps)
        self.size += X.shape[1]
        if self.size >= self.BATCH_STEPS:
            self.flush()

    def flush(self) -> None:
        if not self.blocks:
            return
        if len(self.blocks) == 1:
            X = self.blocks[0]
        else:  # Fortran order: the compiled checks read the states column by column
            X = np.empty((self.blocks[0].shape[0], self.size), order="F")
            j = 0
            for b in self.blocks:
                X[:, j : j + b.shape[1]] = b
                j += b.shape[1]
        steps = np.concatenate(self.steps)
        ends = np.cumsum([b.shape[1] for b in self.blocks]) - 1
        self.blocks, self.steps, self.size = [], [], 0
        self.checks.check(X, steps * self.h, self.prev, ends)
        self.prev = X[:, -1]


@dataclass(frozen=True, eq=False)
class Simulator:
    """Closed-loop simulator for one tracker.

    Parameters
    ----------
    tracker : Tracker
    dt : float
        RK4 step [s] (also the output grid of the CVODES path).
    chunk : int
        Steps per rollout call; after each call every state it produced is checked
        (:class:`~casroll.sim.checks.RunChecks`: contact residuals, singularities, squeeze).
    plant : TwoArmSystem, optional
        The system that is simulated, when it differs from the tracker's model (model
        error: e.g. the controller believes a 2.2 kg object, the plant has 2.0 kg). The
        recorded ``lam`` are then the plant's true contact forces and the residuals the
        plant's; ``cone_ok`` stays the law's own flag. Same state layout required.
    compiled : bool or None
        Evaluate the rollout and the checks in generated C (:mod:`casroll.codegen.simulation`:
        generated, compiled and cached by the model's hash in the per-user cache on the
        first run, a log message says so; loaded at once afterwards). ``None`` (default):
        compiled when a C compiler works and the model is of a size that compiles in
        seconds (``AUTO_COMPILE_MAX_INSTRUCTIONS``; the paper's model is), else the SX
        virtual machine with a logged message; ``True``: compiled or an error; ``False``:
        the SX virtual machine. Both evaluate the same Functions (equal to round-off).
    control_rate : float or None
        ``None`` (default): the continuous law, re-evaluated at every RK4 stage.
        A rate [Hz]: sampled-data control as on a real robot -- the law runs once per
        control period ``1 / control_rate`` on the state sampled then, its torques are
        held (zero-order hold) and the plant is integrated over the period by RK4
        substeps of ``dt`` (the period must be a whole number of ``dt``). Steps, chunks,
        ``every`` and the output grid are then control periods.
    tolerances : Tolerances
        Of the run checks (default ``DEFAULTS['checks']``).
    """

    tracker: Tracker
    dt: float = DEFAULTS["simulate"]["dt"]
    chunk: int = CHUNK
    plant: TwoArmSystem | None = None
    compiled: bool | None = None
    control_rate: float | None = None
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
                f"Simulator: tolerances must be a casroll.sim.checks.Tolerances, got "
                f"{type(self.tolerances).__name__}"
            )
        if self.compiled not in (None, True, False):
            raise ValueError(
                f"Simulator: compiled must be None, True or False, got {self.compiled!r}"
            )
        if self.control_rate is not None:
            rate = self.control_rate
            if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
                raise ValueError(
                    f"Simulator: control_rate must be a positive rate [Hz], got {rate!r}"
                )
            n = (1.0 / rate) / self.dt
            if round(n) < 1 or abs(n - round(n)) > 1e-9 * max(1.0, n):
                fit = 1 / rate / max(1, round(n))
                raise ValueError(
                    f"Simulator: the control period 1/{rate:g} Hz = {1 / rate:.6g} s must be a "
                    f"whole number of steps dt = {self.dt:g} s (e.g. dt = {fit:.6g})"
                )

    @property
    def system(self) -> TwoArmSystem:
        """The simulated system: the plant, or the tracker's model."""
        return self.tracker.system if self.plant is None else self.plant

    @cached_property
    def _plates(self) -> dict[str, list[list[float]]]:
        """The effectors' plates (:func:`~casroll.sim.checks.plate_edges`), found once: the
        search compares the surfaces' charts symbolically (about 10 ms, formerly per run)."""
        return plate_edges(self.system)

    @cached_property
    def _arm_measure_names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The simulated system's ``arm_measure_names``, found once (the property builds
        the arms' symbolic singularity measures on every call)."""
        return self.system.arm_measure_names

    @cached_property
    def checks(self) -> RunChecks:
        """The checks run on every state (:class:`~casroll.sim.checks.RunChecks`), evaluating
        the simulator's own (compiled or SX) residuals and singularity measures."""
        return RunChecks(
            self.system, self.tracker, self.tolerances, self.spec.step, evaluate=self.mapped
        )

    @property
    def layout(self) -> Layout:
        """The tracker's layout (the plant must share it)."""
        return self.tracker.layout

    @property
    def spec(self) -> SimulatorSpec:
        """Step, chunk and control period of the rollout."""
        period = None if self.control_rate is None else 1.0 / self.control_rate
        return SimulatorSpec(float(self.dt), int(self.chunk), period)

    @cached_property
    def field(self) -> ca.Function:
        """``(x, yd, yd_dot, yd_ddot, params) -> xdot``: the simulated closed loop."""
        if self.plant is None:
            return self.tracker.closed_loop
        return plant_field(self.tracker, self.plant)

    @cached_property
    def rk4_step(self) -> ca.Function:
        """``(x, r0, r1, r2, params) -> x_next``: one RK4 step of length ``dt``.

        ``r0, r1, r2`` are the stacked references ``[yd; yd'; yd'']`` (3 ny) at ``t``,
        ``t + dt/2`` and ``t + dt``.
        """
        return rk4_step_function(self.field, self.dt, self.tracker._name("rk4_step"))

    @cached_property
    def zoh_step(self) -> ca.Function:
        """``(x, r, params) -> x_next``: one control period of sampled-data control."""
        spec = self.spec
        if spec.control_period is None:
            raise ValueError("zoh_step needs a control_rate (sampled-data control)")
        return zoh_step_function(
            self.tracker.law,
            forward_dynamics(self.system),
            spec.control_period,
            spec.substeps,
            self.tracker._name("zoh_step"),
        )

    @cached_property
    def vm_rollout(self) -> ca.Function:
        """The rollout in the SX virtual machine: ``(x0, R0, R1, R2, params) -> X`` for
        ``chunk`` RK4 steps (``(x0, R0, params)`` and control periods when sampled)."""
        step = self.rk4_step if self.control_rate is None else self.zoh_step
        return rollout_function(step, self.chunk, "acc")

    @cached_property
    def _compiled(self):
        """``(CompiledLibrary, names)`` of the compiled Functions, or None (the SX VM)."""
        if self.compiled is False:
            return None
        if self.compiled is None:
            size = field_size(self.tracker, self.plant, self.spec)
            if size > AUTO_COMPILE_MAX_INSTRUCTIONS:
                log.info(
                    "simulating in the SX virtual machine: the model's closed loop has %d "
                    "instructions (> %d), too large to compile without being asked; pass "
                    "compiled=True (simulate.compiled = 'yes') to compile it once",
                    size,
                    AUTO_COMPILE_MAX_INSTRUCTIONS,
                )
                return None
        try:
            return simulator_library(
                self.tracker, self.plant, self.spec, checks=self.checks.function
            )
        except CodegenError as err:
            if self.compiled:
                raise
            log.warning(
                "simulating in the SX virtual machine (about 50x slower): the compiled "
                "simulator is not available (%s)",
                err,
            )
            return None

    @cached_property
    def functions(self) -> dict[str, ca.Function]:
        """The Functions a run evaluates, compiled or SX: ``rollout``, ``law``,
        ``output``, ``lie``, ``residuals``, ``singularity_measures``, ``state_checks``
        (and the plant's ``contact_forces``). Same inputs and outputs either way."""
        fns = {
            "law": self.tracker.law,
            "output": self.tracker.output_fn,
            "lie": self.tracker.lie,
            "decoupling": decoupling_function(self.tracker),
            "residuals": self.system.residuals,
            "singularity_measures": self.system.singularity_measures,
            "contact_forces": self.system.contact_forces,
            "state_checks": self.checks.function,
        }
        if self._compiled is None:
            return {"rollout": self.vm_rollout, **fns}
        lib, names = self._compiled
        compiled = {role: lib.external(n) for role, n in names.items() if "@" not in role}
        return {**fns, **compiled}

    @cached_property
    def _maps(self) -> dict:
        return {}

    def mapped(self, role: str, n: int):
        """``functions[role].map(n)`` as a callable returning numpy arrays (2-D, as
        ``np.array(DM)``), made once per ``(role, n)`` and evaluated through
        ``Function.buffer()`` (a casadi call from Python costs ~1 ms in conversions)."""
        key = (role, int(n))
        if key not in self._maps:
            names = {} if self._compiled is None else self._compiled[1]
            if f"{role}@{n}" in names:  # mapped in the generated code (a loop in C)
                fn = self._compiled[0].external(names[f"{role}@{n}"])
            else:
                fn = self.functions[role].map(int(n))
            self._maps[key] = DirectFunction(fn).matrices
        return self._maps[key]

    @property
    def uses_compiled_code(self) -> bool:
        """Whether runs evaluate generated C (False: the SX virtual machine)."""
        return self._compiled is not None

    @cached_property
    def rollout(self) -> ca.Function:
        """``(x0, R0[3 ny x N], R1, R2, params) -> X[nx x N]``: ``chunk`` steps (compiled
        or SX, see ``compiled``; ``(x0, R0, params)`` for sampled-data control)."""
        return self.functions["rollout"]

    @cached_property
    def _rollout_call(self):
        """The rollout as a callable returning ``X`` (buffer()-based when compiled)."""
        if self._compiled is None:
            roll = self.rollout
            return lambda *args: np.array(roll(*args))
        fast = DirectFunction(self.rollout)
        nx, n = fast.sparsity_out[0][:2]
        buf = fast.out_np[0].reshape(n, nx)

        # each input's buffer as its (ncol, nrow) transpose: a (nrow, ncol) block of any
        # layout is copied in with one assignment
        ins = [b.reshape(s[1], s[0]) for b, s in zip(fast.in_np, fast.sparsity_in, strict=True)]
        shapes = [(s[0], s[1]) for s in fast.sparsity_in]
        sizes = [b.size for b in ins]

        def call(*args) -> np.ndarray:  # X (nx, n), Fortran order: a copy of the buffer
            if len(args) == len(ins) and all(
                type(a) is np.ndarray and (a.shape == s or (a.ndim == 1 and a.size == m))
                for a, s, m in zip(args, shapes, sizes, strict=True)
            ):  # the run's vectors and (nrow, ncol) blocks: one copy each, in place
                for a, b, flat in zip(args, ins, fast.in_np, strict=True):
                    if a.ndim == 1:  # the nonzeros in casadi's (column-major) order
                        flat[:] = a
                    else:
                        b[...] = a.T
                fast.call()
                if fast.ret():
                    raise CodegenError(f"{fast.name} returned an error status")
            else:  # anything else: converted and checked (ValueError naming the input)
                fast.matrices(*args)
            return buf.copy().T

        return call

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
        x0 : (nx,) consistent initial state (checked with ``TwoArmSystem.check_state``).
        reference : Quintic or Sampled, of dimension ny (``tracker.layout.y``).
        T : float, duration [s], a whole number of steps (``dt``, or control periods).
        params : (nparams,) law parameters (default ``tracker.params()``), validated.
        method : ``"rk4"`` or ``"cvodes"``.
        every : keep every ``every``-th step and the last one (both methods).
        check : check every state of the run (``casroll.sim.checks``) and raise
            :class:`~casroll.sim.checks.SimulationError` at the first that fails. ``False``
            skips them, and a step the error dynamics are unstable with then only warns.

        Raises
        ------
        ValueError
            Bad input, before anything runs: arguments, parameters, an inconsistent or
            singular initial state, an angle output a whole turn from its reference, a
            grasp the squeeze cannot hold, a step (or control period) the designed error
            dynamics are unstable with.
        SimulationError
            A state of the run failed a check (the message names time, value and cause).
        """
        tr = self.tracker
        if method == "cvodes" and self.control_rate is not None:
            raise ValueError("sampled-data control (control_rate) needs method='rk4'")
        h = self.spec.step if method == "rk4" else self.dt  # dt, or the control period
        n_steps, every = check_run_args(h, T, every, method)
        T = float(T)
        _check_reference(reference, tr.layout)
        try:
            x0 = np.asarray(x0, float)
        except (TypeError, ValueError):
            raise ValueError(
                f"x0 must be {tr.layout.nx} numbers (a state [q, U, nu]), got {x0!r}"
            ) from None
        self.system.check_state(x0, tol=1e-7)
        labels = tuple(tr.layout.y.labels)
        p = check_params(tr.params() if params is None else params, labels, tr.layout)
        y0 = np.ravel(np.array(tr.output_fn(x0)[0]))
        check_initial_error(y0, reference.sample([0.0])[: tr.layout.ny, 0], labels)
        checks = self.checks
        checks.reset()
        checks.check_grasp(x0)
        checks.rk4_info = None
        if method == "rk4":
            try:
                checks.rk4_info = self._gain_check(p, labels)
            except ValueError as err:
                if check:
                    raise
                log.warning("unchecked run (check=False): %s", err)
            _ = self._rollout_call  # compile or load first: not part of the run's time
        _ = self.functions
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
        plates = self._plates
        if plates:  # the effectors' plates the contacts were checked against [m]
            res.meta["plates"] = {k: [list(b) for b in v] for k, v in plates.items()}
        return res

    @cached_property
    def _gain_infos(self) -> dict:
        return {}

    def _gain_check(self, p: np.ndarray, labels: tuple[str, ...]) -> dict:
        """:func:`rk4_gain_check` (or :func:`zoh_gain_check`) of the parameters ``p``,
        remembered per parameter vector when it neither raises nor warns (an eigenvalue
        scan of the error dynamics, about 0.4-0.7 ms: it depends on ``p`` and the step
        only); a step that warns is checked, and warns, on every run."""
        key = p.tobytes()
        info = self._gain_infos.get(key)
        if info is not None:
            return dict(info)
        tol = self.tolerances
        if self.control_rate is None:
            info, limit = rk4_gain_check(p, self.dt, labels, tol.rk4_error_warn), tol.rk4_error_warn
        else:
            period = self.spec.control_period
            info, limit = zoh_gain_check(p, period, labels, tol.zoh_error_warn), tol.zoh_error_warn
        if not info["error"] > limit and len(self._gain_infos) < 64:
            self._gain_infos[key] = dict(info)
        return info

    def _run_rk4(self, x0, ref, n_steps, every, p, check):
        h = self.spec.step  # dt, or the control period
        ts, xs = [np.zeros(1)], [x0[None, :]]
        x = x0
        roll = self._rollout_call
        stages = (0.0, 0.5, 1.0) if self.control_rate is None else (0.0,)
        n = self.chunk
        refs = _ChunkReferences(ref, h, n, stages, n_steps)
        batch = _CheckBatch(self.checks, h, x0) if check else None
        for k in range(0, n_steps, n):
            m = min(n, n_steps - k)
            Rs = refs.chunk(k)
            if not refs.finite(k, m):
                if batch is not None:
                    batch.flush()  # the states before it first
                t = (k + np.arange(n)) * h
                raise ValueError(
                    f"the reference is not finite between t = {t[0]:.4g} s and {t[m - 1] + h:.4g} s"
                )
            Xc = roll(x, *Rs, p)[:, :m]
            steps = np.arange(k + 1, k + 1 + m)
            if batch is not None:
                batch.add(Xc, steps)
            # the steps kept: every every-th, and the last one
            keep = slice((-(k + 1)) % every, m, every)
            ts.append(steps[keep] * h)
            xs.append(Xc[:, keep].T)
            if k + m == n_steps and n_steps % every:
                ts.append(steps[m - 1 :] * h)
                xs.append(Xc[:, m - 1 :].T)
            x = Xc[:, m - 1]
        if batch is not None:
            batch.flush()
        return np.concatenate(ts), np.concatenate(xs)

    def _run_cvodes(self, x0, ref, n_steps, every, p, check):
        if not isinstance(ref, Quintic):
            raise ValueError("the cvodes path needs a Quintic reference; use method='rk4'")
        x = ca.SX.sym("x", self.layout.nx)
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
            self.checks.check(X, grid[1:], x0)
        return grid, np.vstack([x0, X.T])

    def _result(self, t, X, ref, p, method, wall) -> SimResult:
        tr, L = self.tracker, self.layout
        K = len(t)
        R = ref.sample(t)
        iy, iyd, iydd = reference_layout(L)
        fns = self.functions
        law = self.mapped("law", K)
        out = self.mapped("output", K)
        Y, Yd = (np.array(a).T for a in out(X.T))
        tau, lam, ok = (np.array(a).T for a in law(X.T, R[iy], R[iyd], R[iydd], p))
        plant = self.system
        if self.plant is not None:  # the true forces, not those the law predicts
            lam = np.array(self.mapped("contact_forces", K)(X.T, tau.T)[0]).T
        X_kept = X.copy()  # the states as recorded, whatever is later done to res.x
        residuals = _lazy_residuals(
            self.mapped("residuals", K), fns["residuals"].name_out(), X_kept
        )

        def cond() -> float:  # inf at a non-finite state (an unchecked run that diverged)
            D = self.mapped("decoupling", K)(X_kept.T)[0]
            return max_condition(D.reshape(L.ny, K, -1).transpose(1, 0, 2))

        def arms() -> dict:  # the least of each arm's singularity measures on the grid
            sm = self.mapped("singularity_measures", K)(X_kept.T)
            out = {}
            for k, names in enumerate(self._arm_measure_names):
                vals = np.array(sm[3 + k])
                out[f"arm{k + 1}"] = {n: float(vals[i].min()) for i, n in enumerate(names)}
            return out

        meta = {
            "output": tr.output.name,
            "labels": list(L.y.labels),
            "layout": L.describe(),
            "method": method,
            "dt": self.dt,
            "compiled": self.uses_compiled_code if method == "rk4" else False,
            "control_rate": self.control_rate,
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
            y_ref=R[iy].T,
            ydot_ref=R[iyd].T,
            yddot_ref=R[iydd].T,
            tau=tau,
            lam=lam,
            cone_ok=ok.ravel(),
            residuals=residuals,
            # computed when first read (the decoupling matrix at every stored state, a
            # batched eigenvalue bound and an SVD: about 2 ms of a 3 s run; the arms'
            # singularity measures on the stored states)
            meta=LazyMeta(meta, lazy={"min_arm_measures": arms, "max_cond_decoupling": cond}),
        )


def _lazy_residuals(evaluate, names, X: np.ndarray) -> LazyMeta:
    """The consistency residuals (``names``: gap, normal, ...) of the stored states ``X``
    (K, nx) as a dict computed on first use (one mapped evaluation for all of them): the
    run's checks have already held every state to its tolerances; these are the
    read-out, which few callers use (saved files, plots)."""
    done: dict[str, np.ndarray] = {}

    def one(name: str) -> np.ndarray:
        if not done:
            vals = evaluate(X.T)
            done.update({n: np.array(r).T for n, r in zip(names, vals, strict=True)})
        return done[name]

    return LazyMeta({}, lazy={n: (lambda n=n: one(n)) for n in names})
