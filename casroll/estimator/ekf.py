"""An extended Kalman filter on casroll's rolling model, from the sensing a robot has.

State: casroll's full state ``x = [q, U, nu]`` (the estimate of the object's pose and
twist, the contact coordinates on the object and psi are what the law needs and no robot
measures).

Process (every control period ``h``, the law's held wrench ``tau``): the rolling dynamics
``x' = f(x) + g(x) tau`` (:attr:`TwoArmSystem.xdot`), the mean by one RK4 step, the
covariance by ``F = I + h A + h^2 A^2 / 2`` with ``A = d xdot / dx`` (symbolic), plus the
process noise ``Q`` (diagonal: per block, see :class:`EKFNoise`).

Measurements (:meth:`RollingEKF.measure`, symbolic ``h(x)`` and ``H = dh/dx``):

* the effectors' poses (12) and the rates of their coordinates (12): a free effector's
  pose and twist, ``q_arm`` and ``(S1 nu)_arm``;
* the tactile pads: each contact's coordinates on its effector, ``U1``, ``U3`` (4), read
  ``latency`` seconds late, modelled to first order as ``U1 - latency * U1'`` (``U1'`` is
  an entry of ``nu``);
* the contact conditions as perfect pseudo-measurements (variance ``constraint``): the
  ``gap``, ``normal`` and ``psi`` residuals of :attr:`TwoArmSystem.residuals` are zero.
  They keep the estimate on the manifold of touching states.

What is observable (see :func:`observability` for the numbers): the effector poses and
the contacts on them put the contact points and normals in the world, which fix the
object's position and all of its orientation but the turn about the line through the two
contacts (for a ball, that turn changes no measured quantity and no force: the filter
carries it by the rolling kinematics, dead reckoning).

Evaluation (``evaluation``): the filter's numeric calls of :attr:`~RollingEKF.process` and
:attr:`~RollingEKF.measure` run as generated C (``casroll.codegen.compile_functions``,
cached by content in the per-user cache, built once: measured 37 s of compiler CPU for the
paper's model at ``-O1``) through ``Function.buffer()``. ``"auto"`` falls back to CasADi's
virtual machine, with a warning, when no C compiler works; ``"compiled"`` raises instead;
``"vm"`` (the default, since the compiled step is no faster inside the MuJoCo loop as
measured below, and its first build costs 45-90 s) uses the virtual machine. The compiled
and VM paths give the same numbers (measured bitwise; ``tests/test_estimator_compiled.py``
asserts 1e-12). The process step: 0.19-0.22 ms compiled against 1.25 ms in the VM (CPU, the
paper's model, called back to back); inside the MuJoCo loop its 3.7 MB of code is evicted
between periods and it measures 1.0-1.9 ms against the VM's 1.37 ms
(``docs/mujoco_loop.md``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.codegen.errors import CompilerError
from casroll.codegen.library import compile_functions
from casroll.codegen.loader import DirectFunction
from casroll.model.system import TwoArmSystem

__all__ = [
    "EKF_FLAGS",
    "EVALUATIONS",
    "MUJOCO_NOISE",
    "EKFNoise",
    "RollingEKF",
    "measurement_layout",
    "observability",
]

log = logging.getLogger("casroll.estimator")

#: The choices of :class:`RollingEKF`'s ``evaluation``.
EVALUATIONS = ("auto", "compiled", "vm")
#: Flags of the filter's library: ``-O1`` (the process step is 327 k SX instructions:
#: 37 s of compiler CPU at -O1, 0.22 ms per call); no contraction, as the VM rounds.
EKF_FLAGS = "-O1 -fno-semantic-interposition -ffp-contract=off"


@dataclass(frozen=True)
class EKFNoise:
    """Standard deviations of the filter's noises.

    tactile : of each tactile coordinate [m on a plane pad] (0.5 mm default);
    pose, angle : of the effectors' measured positions [m] and angles [rad];
    rate, angular_rate : of their measured rates [m/s, rad/s];
    constraint : of the contact-condition pseudo-measurements [m, -];
    process_q, process_U, process_nu : process noise per control period, of ``q`` [m or
    rad], ``U`` [chart units] and ``nu`` [per second units].
    """

    tactile: float = 5e-4
    pose: float = 1e-6
    angle: float = 1e-6
    rate: float = 1e-5
    angular_rate: float = 1e-5
    constraint: float = 1e-7
    process_q: float = 1e-7
    process_U: float = 1e-7
    process_nu: float = 1e-4

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"EKFNoise: {k} must be a standard deviation > 0, got {v!r}")


#: The noises matched to MuJoCo's plant (``docs/mujoco_loop.md``, measured along the
#: centering task with MuJoCo's true state, 1 kHz): its gap residual reaches 1.5 um (soft
#: contact penetration; the default assumes 0.1 um), its one-period process residuals
#: reach 1.4 um / 1.4 urad (``q``), 1.7e-6 (``U``) and 1.7e-5 per period (``nu``).
#: ``constraint`` applies to all 16 contact conditions (normal and psi: 0 in MuJoCo's
#: true state; the larger variance costs little). Not the default: with these the error
#: left is MuJoCo's deterministic soft-contact bias, and the estimate's error grows
#: (the pads' 0.5 mm readings weigh more).
MUJOCO_NOISE = EKFNoise(process_q=1.5e-6, process_U=2e-6, process_nu=2e-2, constraint=1.5e-6)


def measurement_layout(system: TwoArmSystem) -> dict[str, slice]:
    """Blocks of the measurement vector ``z``: ``pose`` (arm 1's then arm 2's coordinates),
    ``rate`` (their rates), ``tactile`` (U1, U3), ``constraint`` (gap, normal, psi)."""
    L = system.layout
    n = L.q.size_of("arm1") + L.q.size_of("arm2")
    return {
        "pose": slice(0, n),
        "rate": slice(n, 2 * n),
        "tactile": slice(2 * n, 2 * n + 4),
        "constraint": slice(2 * n + 4, 2 * n + 4 + 16),
    }


@dataclass(eq=False)
class RollingEKF:
    """The filter (module docstring). ``period`` [s] of the control loop, ``latency`` [s]
    of the tactile pads; ``evaluation`` of the numeric calls, one of :data:`EVALUATIONS`
    (module docstring; the library is built or loaded at the first :meth:`start`)."""

    system: TwoArmSystem
    period: float
    latency: float = 1e-3
    noise: EKFNoise = field(default_factory=EKFNoise)
    evaluation: str = "vm"

    def __post_init__(self) -> None:
        if self.evaluation not in EVALUATIONS:
            raise ValueError(
                f"RollingEKF: evaluation must be one of {', '.join(EVALUATIONS)}, got "
                f"{self.evaluation!r}"
            )
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"RollingEKF: period must be > 0 [s], got {self.period!r}")
        if not (math.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"RollingEKF: latency must be >= 0 [s], got {self.latency!r}")
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None

    # ------------------------------------------------------------------ Functions
    @cached_property
    def process(self) -> ca.Function:
        """``(x, tau) -> (x_next, F)``: one RK4 step of the rolling dynamics and the
        covariance transition ``I + h A + h^2 A^2 / 2``."""
        s = self.system
        x, tau = s.sym.x, s.sym.tau
        h = self.period
        f = s.xdot
        k1 = f(x, tau)
        k2 = f(x + 0.5 * h * k1, tau)
        k3 = f(x + 0.5 * h * k2, tau)
        k4 = f(x + h * k3, tau)
        xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        A = ca.jacobian(f(x, tau), x)
        n = x.numel()
        F = ca.SX.eye(n) + h * A + 0.5 * h * h * (A @ A)
        return ca.Function(
            f"{s.name}_ekf_process", [x, tau], [xn, F], ["x", "tau"], ["x_next", "F"]
        )

    @cached_property
    def process_exact(self) -> ca.Function:
        """``(x, tau) -> (x_next, F)`` with ``F`` the exact Jacobian of the RK4 step
        (2.3 M SX instructions for the paper's model, ~25 ms in the VM: used for the
        observability analysis, not in the loop)."""
        s = self.system
        x, tau = s.sym.x, s.sym.tau
        xn = self.process(x, tau)[0]
        return ca.Function(
            f"{s.name}_ekf_process_exact",
            [x, tau],
            [xn, ca.jacobian(xn, x)],
            ["x", "tau"],
            ["x_next", "F"],
        )

    @cached_property
    def measure(self) -> ca.Function:
        """``x -> (z, H)``: the measurement map (module docstring) and its Jacobian."""
        s = self.system
        L = s.layout
        x = s.sym.x
        q, U, nu = s.sym.q, s.sym.U, s.sym.nu
        qd = s.kinematics.qdot  # S1 nu
        arms = np.r_[np.arange(L.nq)[L.q["arm1"]], np.arange(L.nq)[L.q["arm2"]]].tolist()
        nuX = L.nu
        tact = ca.vertcat(
            U[L.U["U1"]] - self.latency * nu[nuX["U1d"]],
            U[L.U["U3"]] - self.latency * nu[nuX["U3d"]],
        )
        res = s.residuals(x)
        cons = ca.vertcat(res[0], res[1], res[2])
        z = ca.vertcat(q[arms], qd[arms], tact, cons)
        return ca.Function(f"{s.name}_ekf_measure", [x], [z, ca.jacobian(z, x)], ["x"], ["z", "H"])

    @cached_property
    def numeric(self) -> tuple[DirectFunction, DirectFunction, str, str]:
        """``(process, measure, path, source)``: the two Functions for numeric calls
        (buffer()-based), ``path`` ``"compiled"`` or ``"vm"`` and where they come from."""
        vm = (DirectFunction(self.process), DirectFunction(self.measure))
        if self.evaluation == "vm":
            return (*vm, "vm", "requested (evaluation='vm')")
        try:
            lib = compile_functions(
                {"process": [self.process], "measure": [self.measure]},
                f"ekf_{self.system.name}",
                flags=EKF_FLAGS,
                jobs=1,
            )
        except CompilerError as err:
            if self.evaluation == "compiled":
                raise
            log.warning("%s: the EKF runs on CasADi's virtual machine (slow)", err)
            return (*vm, "vm", f"no compiled filter: {err}")
        return (
            lib.fast(self.process.name()),
            lib.fast(self.measure.name()),
            "compiled",
            str(lib.library),
        )

    @property
    def path(self) -> str:
        """``"compiled"`` or ``"vm"``: how the filter's numeric calls are evaluated."""
        return self.numeric[2]

    @cached_property
    def R(self) -> np.ndarray:
        """Measurement covariance (diagonal)."""
        L = self.system.layout
        n = self.noise
        sig = []
        for blk in ("arm1", "arm2"):
            units = L.q.labels_of(blk)
            sig += [n.angle if "rad" in u else n.pose for u in units]
        rates = []
        for blk in ("arm1", "arm2"):
            units = L.q.labels_of(blk)
            rates += [n.angular_rate if "rad" in u else n.rate for u in units]
        sig += rates + [n.tactile] * 4 + [n.constraint] * 16
        return np.diag(np.square(sig))

    @cached_property
    def Q(self) -> np.ndarray:
        L = self.system.layout
        n = self.noise
        sig = [n.process_q] * L.nq + [n.process_U] * L.nU + [n.process_nu * self.period] * L.nnu
        return np.diag(np.square(sig))

    # ------------------------------------------------------------------ filtering
    def start(self, x0, P0) -> None:
        """Start from the estimate ``x0`` with covariance ``P0`` (nx x nx, or its diagonal)."""
        n = self.system.layout.x.size
        x0 = np.asarray(x0, float).ravel()
        P0 = np.asarray(P0, float)
        if x0.size != n or not np.all(np.isfinite(x0)):
            raise ValueError(
                f"RollingEKF.start: x0 must be {n} finite numbers (the system's state), got "
                f"{x0.size} with {int(np.sum(~np.isfinite(x0)))} non-finite"
            )
        P = np.diag(P0) if P0.ndim == 1 else P0.copy()
        if P.shape != (n, n) or not np.all(np.isfinite(P)):
            raise ValueError(
                f"RollingEKF.start: P0 must be {n} finite variances or a finite {n} x {n} "
                f"covariance, got shape {P0.shape}"
            )
        if np.any(np.linalg.eigvalsh(0.5 * (P + P.T)) < -1e-12 * max(1.0, np.abs(P).max())):
            raise ValueError(
                "RollingEKF.start: P0 must be a covariance (symmetric, no negative variance)"
            )
        _ = self.numeric  # build or load the compiled filter now, not in the first period
        self.x, self.P = x0.copy(), P

    def _started(self, what: str) -> None:
        if self.x is None:
            raise RuntimeError(f"RollingEKF.{what} before start(x0, P0): start the filter first")

    def predict(self, tau) -> None:
        self._started("predict")
        tau = np.asarray(tau, float).ravel()
        nu = self.system.layout.tau.size
        if tau.size != nu or not np.all(np.isfinite(tau)):
            raise ValueError(
                f"RollingEKF.predict: tau must be {nu} finite numbers (the held input), got "
                f"{tau.size} with {int(np.sum(~np.isfinite(tau)))} non-finite"
            )
        proc = self.numeric[0]
        proc.in_np[0][:] = self.x
        proc.in_np[1][:] = tau
        proc.call()
        F = _dense(proc, 1)
        self.x = proc.out_np[0].copy()
        self.P = F @ self.P @ F.T + self.Q

    def update(self, z) -> np.ndarray:
        """Correct by the measurement ``z``; returns the normalised innovation squared."""
        self._started("update")
        meas = self.numeric[1]
        meas.in_np[0][:] = self.x
        meas.call()
        zh = meas.out_np[0].copy()
        H = _dense(meas, 1)
        z = np.asarray(z, float).ravel()
        if z.size != H.shape[0] or not np.all(np.isfinite(z)):
            raise ValueError(
                f"RollingEKF.update: z must be {H.shape[0]} finite numbers "
                f"(measurement_layout), got {z.size} with {int(np.sum(~np.isfinite(z)))} "
                f"non-finite"
            )
        r = z - zh
        S = H @ self.P @ H.T + self.R
        K = np.linalg.solve(S, H @ self.P).T
        self.x = self.x + K @ r
        IKH = np.eye(self.x.size) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ self.R @ K.T  # Joseph form
        self.P = 0.5 * (self.P + self.P.T)
        return float(r @ np.linalg.solve(S, r))


def _dense(fn: DirectFunction, j: int) -> np.ndarray:
    """Output ``j`` of ``fn`` (after its call) as a dense matrix (a new array)."""
    nrow, ncol, colind, row = fn.sparsity_out[j]
    out = np.zeros((nrow, ncol))
    if colind is None:
        out[:] = fn.out_np[j].reshape(ncol, nrow).T
        return out
    flat = getattr(fn, "_casroll_flat", {}).get(j)
    if flat is None:  # row-major positions of the nonzeros (column-major order), once
        cols = np.repeat(np.arange(ncol), np.diff(colind))
        flat = row * ncol + cols
        fn.__dict__.setdefault("_casroll_flat", {})[j] = flat
    out.flat[flat] = fn.out_np[j]
    return out


def observability(
    ekf: RollingEKF,
    xs: np.ndarray,
    taus: np.ndarray,
    window: int = 10,
    exact: bool = True,
    jacobians=None,
) -> dict:
    """Rank and conditioning of the observability matrix of the linearised filter along a
    trajectory: at each sample ``k`` (every ``window``-th), ``O = [H_k; H_{k+1} F_k;
    ...]`` over ``window`` periods, scaled by the measurement noise (``R^-1/2``) so that
    singular values compare information. Returns ``{t_index, rank, cond, sigma_min,
    sigma_max, null, null_space, sv}`` (lists; ``null`` the right singular vector of the
    smallest value at the first sample, ``null_space`` the right singular vectors of every
    value below the rank's cut there (rows; the null space as a whole, which is what a
    test may compare: within it the smallest vector turns with round-off), ``sv`` all
    singular values at the first sample).

    ``exact``: the exact Jacobian of the step (:attr:`RollingEKF.process_exact`; False:
    the filter's second-order ``F``). ``jacobians(x, tau) -> (H, F)`` replaces both (e.g.
    finite differences, to check the symbolic ones). The rank counts singular values
    above ``1e-9`` of the largest (finite differences resolve no smaller)."""
    Rs = 1.0 / np.sqrt(np.diag(ekf.R))
    proc = ekf.process_exact if exact else ekf.process

    def symbolic(x, tau):
        return np.array(ekf.measure(x)[1]), np.array(proc(x, tau)[1])

    jac = jacobians or symbolic
    first_sv = None
    ranks, conds, smin, smax, idx = [], [], [], [], []
    null = null_space = None
    for k0 in range(0, xs.shape[0] - window, window):
        rows, Phi = [], np.eye(xs.shape[1])
        for j in range(window):
            k = k0 + j
            H, F = jac(xs[k], taus[k])
            rows.append(Rs[:, None] * (H @ Phi))
            Phi = F @ Phi
        O = np.vstack(rows)
        sv = np.linalg.svd(O, compute_uv=False)
        ranks.append(int(np.sum(sv > 1e-9 * sv[0])))
        conds.append(float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf)
        smin.append(float(sv[-1]))
        smax.append(float(sv[0]))
        idx.append(k0)
        if null is None:
            Vt = np.linalg.svd(O)[2]
            null, null_space, first_sv = Vt[-1], Vt[ranks[-1] :], sv
    return {
        "t_index": idx,
        "rank": ranks,
        "cond": conds,
        "sigma_min": smin,
        "sigma_max": smax,
        "null": None if null is None else null.tolist(),
        "null_space": None if null_space is None else null_space.tolist(),
        "sv": None if first_sv is None else first_sv.tolist(),
    }
