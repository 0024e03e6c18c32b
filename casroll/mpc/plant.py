"""The true plant of an MPC episode: sampled-data steps, a push, measurement noise.

:class:`TruePlant` integrates the *true* system (:class:`casroll.sim.plants.ParametricPlant`:
the model's geometry and arms, the object's true mass properties, an external wrench) over
one control period with the torques held (zero-order hold), by ``substeps`` RK4 steps; its
``step`` and ``forces`` Functions are compiled (cached by content) when a C compiler works.
:class:`Push` is a constant force on the object's centre of mass over an interval;
:class:`MeasurementNoise` draws the noisy measurement of a state (contact coordinates in
metres along the surfaces, object position and angles).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.codegen.loader import DirectFunction
from casroll.model.rigid import RigidBody
from casroll.model.system import NX, TwoArmSystem
from casroll.sim.plants import N_WRENCH, ParametricPlant, theta_of

__all__ = ["MeasurementNoise", "Push", "TruePlant"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Push:
    """A force ``force`` [N] (world axes) through the object's centre of mass on
    ``[start, start + duration)`` [s]."""

    force: tuple = (0.0, 0.0, 0.0)
    start: float = 0.0
    duration: float = 0.0

    def __post_init__(self) -> None:
        f = np.broadcast_to(np.asarray(self.force, float), (3,))
        if not np.all(np.isfinite(f)):
            raise ValueError(f"Push: force must be 3 finite numbers [N], got {self.force!r}")
        if not (np.isfinite(self.start) and self.duration >= 0):
            raise ValueError(
                f"Push: need a finite start and duration >= 0, got start={self.start}, "
                f"duration={self.duration}"
            )
        object.__setattr__(self, "force", tuple(float(v) for v in f))

    def wrench(self, t: float) -> np.ndarray:
        """The wrench ``[F, T]`` (6) at time ``t``."""
        w = np.zeros(N_WRENCH)
        if self.start <= t < self.start + self.duration - 1e-12:
            w[:3] = self.force
        return w


@dataclass(frozen=True)
class MeasurementNoise:
    """Gaussian measurement noise (standard deviations).

    ``contact`` [m]: on the contact coordinates ``U1..U4`` along the surfaces (a chart
    coordinate gets ``contact / |x_u|`` or ``contact / |x_v|`` at the measured point);
    ``position`` [m] and ``angle`` [rad] on the object pose. The arms' poses, the contact
    angles and the velocities are measured exactly. ``seed`` fixes the draws.
    """

    contact: float = 0.0
    position: float = 0.0
    angle: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("contact", "position", "angle"):
            val = getattr(self, name)
            if not (np.isfinite(val) and val >= 0):
                raise ValueError(f"MeasurementNoise.{name} must be >= 0, got {val!r}")

    @property
    def active(self) -> bool:
        return bool(self.contact or self.position or self.angle)


@dataclass(frozen=True, eq=False)
class TruePlant:
    """The true system over one control period ``period`` [s] (zero-order hold).

    Parameters
    ----------
    system : TwoArmSystem
        Geometry and arms (the object's mass properties are replaced by ``body``'s).
    period : float
        Control period [s].
    substeps : int
        RK4 steps per period.
    body : RigidBody, optional
        The true object (default: the system's own).
    compiled : bool or None
        Compile ``step`` and ``forces`` (None: try, fall back to the SX VM with a log line).
    """

    system: TwoArmSystem
    period: float
    substeps: int = 1
    body: RigidBody | None = None
    compiled: bool | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"TruePlant: period must be positive, got {self.period!r}")
        if not (isinstance(self.substeps, (int, np.integer)) and self.substeps >= 1):
            raise ValueError(f"TruePlant: substeps must be >= 1, got {self.substeps!r}")

    @cached_property
    def theta(self) -> np.ndarray:
        return theta_of(self.body if self.body is not None else self.system.obj_body)

    @cached_property
    def parametric(self) -> ParametricPlant:
        return ParametricPlant(self.system)

    @cached_property
    def _sx(self) -> dict[str, ca.Function]:
        pp = self.parametric
        x = ca.SX.sym("x", NX)
        tau = ca.SX.sym("tau", 12)
        w = ca.SX.sym("wrench", N_WRENCH)
        th = ca.DM(self.theta)
        f = pp.xdot
        h = self.period / self.substeps
        xk = x
        along = []  # the contact forces at the end of every RK4 step, the torques held
        for _ in range(self.substeps):
            k1 = f(xk, tau, th, w)
            k2 = f(xk + 0.5 * h * k1, tau, th, w)
            k3 = f(xk + 0.5 * h * k2, tau, th, w)
            k4 = f(xk + h * k3, tau, th, w)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            along.append(pp.contact_forces(xk, tau, th, w))
        name = f"{self.system.name}_true_plant"
        step = ca.Function(
            f"{name}_step",
            [x, tau, w],
            [xk, ca.horzcat(*along)],
            ["x", "tau", "wrench"],
            ["x_next", "lam_steps"],
        )
        lam = pp.contact_forces(x, tau, th, w)
        forces = ca.Function(f"{name}_forces", [x, tau, w], [lam], ["x", "tau", "wrench"], ["lam"])
        return {"step": step, "forces": forces}

    @cached_property
    def functions(self) -> dict:
        """``{"step": f(x, tau, wrench) -> x_next, "forces": f(x, tau, wrench) -> lam}``
        as numpy callables (compiled when possible)."""
        return compiled_or_vm(list(self._sx.values()), "mpc_plant", self.compiled)

    def step(self, x, tau, wrench) -> np.ndarray:
        return self.functions[self._sx["step"].name()](x, tau, wrench)[0]

    def step_forces(self, x, tau, wrench) -> tuple[np.ndarray, np.ndarray]:
        """``(x_next, lam_steps)``: the state one period on and the contact forces (8,
        ``substeps``) at the end of each RK4 step of the period, the torques and the
        wrench held (the forces at its start are :meth:`forces`): what a slip between the
        control samples shows in."""
        x_next, lam = self.functions[self._sx["step"].name()](x, tau, wrench)
        return x_next, lam.reshape(8, self.substeps, order="F")

    def forces(self, x, tau, wrench) -> np.ndarray:
        return self.functions[self._sx["forces"].name()](x, tau, wrench)[0]


def compiled_or_vm(functions: list[ca.Function], name: str, compiled: bool | None) -> dict:
    """``{function name: callable(*arrays) -> list of 1-D arrays}``: compiled through
    :func:`casroll.codegen.compile_functions` (``compiled`` True or None), else the SX VM
    (``compiled`` False, or None when no compiler works -- logged)."""
    if compiled is not False:
        try:
            from casroll.codegen import compile_functions

            lib = compile_functions(functions, name)
            return {F.name(): _direct(lib.fast(F.name())) for F in functions}
        except Exception as err:
            if compiled:
                raise
            log.warning("%s: compiling failed (%s); using the SX virtual machine", name, err)
    return {F.name(): _vm(F) for F in functions}


def _direct(fn):
    def call(*args):
        for buf, a in zip(fn.in_np, args, strict=True):
            buf[:] = np.ravel(np.asarray(a, float), order="F")
        fn.call()
        return [o.copy() for o in fn.out_np]

    return call


def _vm(F: ca.Function):
    def call(*args):
        return [np.array(o).ravel(order="F") for o in F.call([np.asarray(a, float) for a in args])]

    return call


_METRICS: dict[int, tuple] = {}


def _metric(srf, uv: np.ndarray) -> np.ndarray:
    """``srf.metric(u, v)``'s ``G`` (2x2) through the same Function on preallocated
    buffers (the same numbers; a measurement per control period called it four times)."""
    fn = srf.metric
    entry = _METRICS.get(id(fn))
    if entry is None or entry[0] is not fn:
        entry = _METRICS[id(fn)] = (fn, DirectFunction(fn))
    direct = entry[1]
    return direct.matrices(uv[0], uv[1])[0]


def noisy(system: TwoArmSystem, x: np.ndarray, noise: MeasurementNoise, rng) -> np.ndarray:
    """The measurement of the true state ``x`` (``system.layout.x``) under ``noise``."""
    if not noise.active:
        return x.copy()
    xm = x.copy()
    L = system.layout.x
    xm[L["X2"]] += noise.position * rng.standard_normal(3)
    xm[L["Phi2"]] += noise.angle * rng.standard_normal(3)
    if noise.contact:
        charts = (
            (system.effector1, L["U1"]),
            (system.obj, L["U2"]),
            (system.effector2, L["U3"]),
            (system.obj, L["U4"]),
        )
        for srf, uv in charts:
            G = _metric(srf, x[uv])
            scale = 1.0 / np.sqrt(np.maximum(np.diag(G), 1e-24))
            xm[uv] += noise.contact * scale * rng.standard_normal(2)
    return xm
