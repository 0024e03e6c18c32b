"""The true plant of a K-contact episode, measurement noise, and one episode on them.

:class:`MultiTruePlant` integrates the *true* K-contact system over one control period
with the inputs held (zero-order hold), by ``substeps`` RK4 steps: the model's geometry
and effectors with the object's true mass properties and an external push
(:class:`casroll.sim.plants.ParametricPlant` on the
:class:`~casroll.model.multi.MultiContactSystem`: at the model's mass and no push it
equals ``system.xdot`` and ``system.contact_forces``).
The true friction coefficients only judge the forces (:meth:`MultiEpisode.summary`): the
plant's contacts roll without slipping, so a force outside the true cone is a slip.

:func:`multi_noisy` draws the measurement (:class:`casroll.mpc.plant.MeasurementNoise`:
every contact's two chart points in metres along their surfaces, the object's position and
angles); :func:`run_multi_episode` runs a controller of :mod:`casroll.mpc.multi` on the
plant, checks every true state's consistency residuals against
:class:`casroll.sim.checks.Tolerances`, and records the true contact forces at every RK4
node.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.base import interrupts
from casroll.model.multi import MultiContactSystem, lambda_vector
from casroll.model.rigid import RigidBody, rot_rpy
from casroll.mpc.plant import MeasurementNoise, Push, _metric, compiled_or_vm
from casroll.sim.checks import SimulationError, Tolerances
from casroll.sim.plants import N_WRENCH, ParametricPlant, theta_of

__all__ = ["MultiEpisode", "MultiTruePlant", "multi_noisy", "run_multi_episode"]

log = logging.getLogger(__name__)

#: The residuals checked at every period, in the order of ``MultiContactSystem.residuals``.
RESIDUALS = ("gap", "normal", "psi", "slip", "spin")
_ROWS = {"gap": 3, "normal": 3, "psi": 2, "slip": 3, "spin": 1}


@dataclass(frozen=True, eq=False)
class MultiTruePlant:
    """The true K-contact system over one control period ``period`` [s] (module docstring).

    Parameters
    ----------
    system : MultiContactSystem
        Geometry and effectors (the object's mass properties are replaced by ``body``'s).
    period : float
        Control period [s].
    substeps : int
        RK4 steps per period.
    body : RigidBody, optional
        The true object (default: the system's own).
    compiled : bool or None
        Compile the step (None: try, fall back to the SX virtual machine with a log line).
    """

    system: MultiContactSystem
    period: float
    substeps: int = 2
    body: RigidBody | None = None
    compiled: bool | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.system, MultiContactSystem):
            raise TypeError(
                f"MultiTruePlant: system must be a MultiContactSystem, got "
                f"{type(self.system).__name__}"
            )
        p = self.period
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not (np.isfinite(p) and p > 0):
            raise ValueError(f"MultiTruePlant: period must be a positive number [s], got {p!r}")
        s = self.substeps
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
            raise ValueError(f"MultiTruePlant: substeps must be an integer >= 1, got {s!r}")
        if self.body is not None and not isinstance(self.body, RigidBody):
            raise TypeError(f"MultiTruePlant: body must be a RigidBody, got {self.body!r}")

    @property
    def K(self) -> int:
        return self.system.K

    @cached_property
    def theta(self) -> np.ndarray:
        """The true object's ``[m, Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``."""
        return theta_of(self.body if self.body is not None else self.system.obj_body)

    @cached_property
    def _sx(self) -> list[ca.Function]:
        pp = ParametricPlant(self.system)
        L = self.system.layout
        x = ca.SX.sym("x", L.nx)
        tau = ca.SX.sym("tau", L.ntau)
        w = ca.SX.sym("wrench", N_WRENCH)
        th = ca.SX.sym("theta", self.theta.size)  # an input: one library for every mass
        f = pp.dynamics
        h = self.period / self.substeps
        xk = x
        lam0 = f(x, tau, th, w)[1]
        along = []
        for _ in range(self.substeps):
            k1 = f(xk, tau, th, w)[0]
            k2 = f(xk + 0.5 * h * k1, tau, th, w)[0]
            k3 = f(xk + 0.5 * h * k2, tau, th, w)[0]
            k4 = f(xk + h * k3, tau, th, w)[0]
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            along.append(f(xk, tau, th, w)[1])
        res = self.system.residuals(x)
        K = self.K
        norms = []
        for name, r in zip(RESIDUALS, res, strict=True):
            n = _ROWS[name]
            norms += [ca.norm_2(r[k * n : (k + 1) * n]) for k in range(K)]
        name = f"{self.system.name}_multi_true_plant"
        step = ca.Function(
            f"{name}_step",
            [x, tau, w, th],
            [xk, ca.horzcat(lam0, *along), ca.vertcat(*norms)],
            ["x", "tau", "wrench", "theta"],
            ["x_next", "lam_nodes", "residuals"],
        )
        return [step]

    @cached_property
    def functions(self) -> dict:
        """``{name: callable}`` of the step (compiled when possible; the true object's
        ``theta`` is an input, so plants of one system share the library)."""
        return compiled_or_vm(self._sx, "mpc_multi_plant", self.compiled)

    def step(self, x, tau, wrench) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_next, lam_nodes, residuals)``: the true state one period on, the true
        contact forces (``substeps + 1``, 4K) at the period's start and at the end of each
        RK4 step (inputs and push held), and the per-contact norms of the consistency
        residuals at ``x`` (5K: gap, normal, psi, slip, spin, each per contact)."""
        xn, lam, res = self.functions[self._sx[0].name()](x, tau, wrench, self.theta)
        return xn, lam.reshape(4 * self.K, self.substeps + 1, order="F").T, res


def multi_noisy(system: MultiContactSystem, x: np.ndarray, noise: MeasurementNoise, rng):
    """The measurement of the true state ``x`` under ``noise``: the object's position and
    angles, and at every contact both chart points (``contact / sqrt(G_ii)`` on each chart
    coordinate, ``G`` the surface's metric at the true point); the effectors' poses, the
    contact angles and the velocities exact."""
    if not noise.active:
        return x.copy()
    xm = x.copy()
    L = system.layout.x
    xm[L["X2"]] += noise.position * rng.standard_normal(3)
    xm[L["Phi2"]] += noise.angle * rng.standard_normal(3)
    if noise.contact:
        for k, spec in enumerate(system.contacts):
            for srf, blk in ((spec.effector, "U_eff"), (system.obj, "U_obj")):
                uv = L[f"contact{k + 1}.{blk}"]
                G = _metric(srf, x[uv])
                scale = 1.0 / np.sqrt(np.maximum(np.diag(G), 1e-24))
                xm[uv] += noise.contact * scale * rng.standard_normal(2)
    return xm


def cone_margins(lam: np.ndarray, mu) -> np.ndarray:
    """``mu_k fn_k - |Ft_k|`` [N] (..., K) of forces ``lam`` (..., 4K)."""
    lam = np.asarray(lam, float)
    K = lam.shape[-1] // 4
    lv = lambda_vector(K)
    mu = np.broadcast_to(np.asarray(mu, float), (K,))
    out = np.empty(lam.shape[:-1] + (K,))
    for k in range(K):
        ft = np.linalg.norm(lam[..., lv[f"Ft{k + 1}"]], axis=-1)
        out[..., k] = mu[k] * -lam[..., lv.index(f"F{k + 1}z")] - ft
    return out


@dataclass
class MultiEpisode:
    """Arrays of one episode: ``t`` (n + 1) with the true states ``x``; per period (n)
    the measurement, the inputs, the true forces at every RK4 node ``lam_nodes`` (n,
    substeps + 1, 4K), the reference, the controller's flags and times."""

    name: str
    t: np.ndarray
    x: np.ndarray
    x_measured: np.ndarray
    tau: np.ndarray
    lam_nodes: np.ndarray
    y_ref: np.ndarray
    cone_ok: np.ndarray
    qp_violated: np.ndarray
    qp_failed: np.ndarray
    qp_binding: np.ndarray
    wall_s: np.ndarray
    cpu_s: np.ndarray
    residual_max: dict
    meta: dict = field(default_factory=dict)
    #: per period: 1 a new plan taken, -1 a re-plan failed (the last plan kept), 0 neither
    replanned: np.ndarray | None = None

    def margins(self, mu) -> np.ndarray:
        """``mu_k fn_k - |Ft_k|`` (n, substeps + 1, K) [N] of the true forces."""
        return cone_margins(self.lam_nodes, mu)

    def summary(self, mu_true, system: MultiContactSystem, goal_position, goal_angles=None):
        """The row of the K-contact robustness table (JSON-able): slip (a contact outside
        its TRUE cone at an RK4 node; an RK4 step slips when its start or its end does),
        the least cone margin, the final object error, the controller's counts and times."""
        m = self.margins(mu_true)  # (n, nodes, K)
        out = (m < 0).any(axis=2)
        flat = out.reshape(-1)
        slipping = flat[:-1] | flat[1:]
        period = float(self.t[1] - self.t[0])
        nodes = m.shape[1]
        L = system.layout.x
        xf = self.x[-1]
        err = xf[L["X2"]] - np.asarray(goal_position, float)
        ang = np.nan
        if goal_angles is not None:
            R = np.array(rot_rpy(ca.DM(xf[L["Phi2"]])), float)
            Rg = np.array(rot_rpy(ca.DM(np.asarray(goal_angles, float))), float)
            c = (np.trace(Rg.T @ R) - 1) / 2
            ang = float(np.arccos(np.clip(c, -1.0, 1.0)))
        fn = -self.lam_nodes[
            ..., [lambda_vector(system.K).index(f"F{k + 1}z") for k in range(system.K)]
        ]
        return {
            "controller": self.name,
            "slip": bool(out.any()),
            "slip_time_s": float(slipping.sum() * period / max(nodes - 1, 1)),
            "min_cone_margin_N": float(m.min()),
            "min_normal_force_N": float(fn.min()),
            "peak_normal_force_N": float(fn.max()),
            "final_object_error_mm": float(1e3 * np.linalg.norm(err)),
            "final_angle_error_mrad": float(1e3 * ang),
            "cone_fallback_periods": int((~self.cone_ok).sum()),
            "qp_infeasible_periods": int(self.qp_violated.sum()),
            "qp_failed_periods": int(self.qp_failed.sum()),
            "qp_binding_periods": int(self.qp_binding.sum()),
            "replans": int((self.replanned == 1).sum()) if self.replanned is not None else 0,
            "replans_failed": (
                int((self.replanned == -1).sum()) if self.replanned is not None else 0
            ),
            "controller_cpu_ms_median": float(1e3 * np.median(self.cpu_s)),
            "controller_cpu_ms_p90": float(1e3 * np.percentile(self.cpu_s, 90)),
            "controller_wall_ms_median": float(1e3 * np.median(self.wall_s)),
            "largest_residuals": {k: float(v) for k, v in self.residual_max.items()},
        }


def run_multi_episode(
    controller,
    plant: MultiTruePlant,
    x0,
    T: float,
    *,
    push: Push | None = None,
    noise: MeasurementNoise | None = None,
    name: str = "episode",
    tolerances: Tolerances | None = None,
) -> MultiEpisode:
    """Run ``controller`` (called ``controller(t, x_measured, period) -> Command``) on
    ``plant`` for ``T`` s from the true state ``x0`` (checked consistent).

    Raises ValueError for a length that is not a whole number of periods or an
    inconsistent start; :class:`~casroll.sim.checks.SimulationError` when a true state is
    not finite or beyond a residual tolerance (the time, the residual, the contact)."""
    period = plant.period
    if isinstance(T, bool) or not isinstance(T, (int, float)) or not np.isfinite(T) or T <= 0:
        raise ValueError(f"run_multi_episode: T must be a positive number [s], got {T!r}")
    n = int(round(T / period))
    if n < 1 or abs(n * period - T) > 1e-9 * max(1.0, T):
        raise ValueError(
            f"run_multi_episode: T = {T} s must be a whole number of periods ({period} s)"
        )
    push = push or Push()
    noise = noise or MeasurementNoise()
    tol = tolerances or Tolerances()
    sys_ = plant.system
    K = sys_.K
    tolv = np.repeat([getattr(tol, r) for r in RESIDUALS], K)
    rng = np.random.default_rng(noise.seed)
    x = np.asarray(x0, float).ravel().copy()
    sys_.check_state(x, tol=1e-7)
    tic = time.perf_counter()
    if hasattr(controller, "reset"):
        controller.reset()
    setup_s = time.perf_counter() - tic
    L = sys_.layout
    nodes = plant.substeps + 1
    X, XM = np.empty((n + 1, L.nx)), np.empty((n, L.nx))
    TAU, LAM = np.empty((n, L.ntau)), np.empty((n, nodes, 4 * K))
    YR = np.full((n, controller.tracker.ny), np.nan)
    ok, viol, fail, bind = (np.zeros(n, bool) for _ in range(4))
    wall, cpu, rep = np.zeros(n), np.zeros(n), np.zeros(n, int)
    res_max = np.zeros(5 * K)
    X[0] = x
    for k in range(n):
        interrupts.check()
        t = k * period
        xm = multi_noisy(sys_, x, noise, rng)
        c0 = time.process_time()
        cmd = controller(t, xm, period)
        cpu[k] = time.process_time() - c0
        x_next, lam, res = plant.step(x, cmd.tau, push.wrench(t))
        over = res / tolv
        j = int(np.argmax(over))
        if over[j] > 1:
            raise SimulationError(
                f"{name}: t = {t:.4g} s: {RESIDUALS[j // K]} residual at contact {j % K + 1} "
                f"is {res[j]:.3g} > {tolv[j]:g} (the plant's step is too long)"
            )
        res_max = np.maximum(res_max, res)
        if not np.all(np.isfinite(x_next)):
            raise SimulationError(
                f"{name}: the true state became non-finite by t = {t + period:.4g} s"
            )
        x = x_next
        X[k + 1], XM[k], TAU[k], LAM[k] = x, xm, cmd.tau, lam
        ok[k], viol[k], fail[k], bind[k] = (
            cmd.cone_ok,
            cmd.qp_violated,
            cmd.qp_failed,
            cmd.qp_binding,
        )
        wall[k], rep[k] = cmd.wall_s, cmd.replanned
        YR[k] = controller.current_reference(t)
    return MultiEpisode(
        name=name,
        t=np.arange(n + 1) * period,
        x=X,
        x_measured=XM,
        tau=TAU,
        lam_nodes=LAM,
        y_ref=YR,
        cone_ok=ok,
        qp_violated=viol,
        qp_failed=fail,
        qp_binding=bind,
        wall_s=wall,
        cpu_s=cpu,
        residual_max={
            r: float(res_max[i * K : (i + 1) * K].max()) for i, r in enumerate(RESIDUALS)
        },
        meta={"period": period, "T": T, "controller_setup_s": setup_s},
        replanned=rep,
    )
