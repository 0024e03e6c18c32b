"""Online estimation of what the controller's model gets wrong about the object.

The controller's model has the object's mass properties ``theta_m`` (``casroll.sim.plants``:
mass and inertia); the true object has others and may be pushed. Whatever the true mass
properties and the push, the true motion is the model's motion under one extra wrench
``d`` on the object (force through the centre of mass and torque about it, world axes):
the mass properties enter the dynamics only through the object's six Newton-Euler rows,
and a wrench spans exactly those rows. With the centre of mass where the model has it,

    d_F = F_push + (m_true - m_model) (g - a),     d_T = T_push - dI alpha - w x dI w     (1)

(``a``, ``alpha``, ``w`` the object's acceleration, angular acceleration and rate, ``dI``
the inertia error in world axes). :meth:`ModelErrorEstimator.truth` computes ``d`` from
the true state the other way, by solving the model's equations for it (a second
formulation; the tests hold the two to each other).

What is estimated. ``d = b + e``: ``b`` (6) a persistent bias (the mass and inertia error;
a random walk with a small rate) and ``e`` (6) a transient wrench (a push; first order,
correlation time ``transient_time``, stationary deviation ``transient``). A persistent
error migrates from ``e`` to ``b`` within a few ``transient_time``; the mass follows from
``b`` by (1): ``m_hat = m_model + b_F . (g - a) / |g - a|^2``.

Measurement (every control period ``h``, linear in ``d``): the robot measures the
velocities ``nu`` exactly and the object's pose and the contact coordinates with noise
(``casroll.mpc.MeasurementNoise``). With the torques ``tau`` held over the period, one
RK4 step of the model from the measured state gives ``nu_pred(x, tau, d)``, affine in
``d`` to second order in ``h``::

    z = nu_meas(k+1) - nu_pred(x_meas(k), tau(k), 0) = G d + v,    G = d nu_pred / d d   (2)

the residual of the object's Newton-Euler equations seen through the whole coupled
system (the velocity change the commanded forces do not explain). Its noise ``v`` is the
prediction's error from the noisy pose: ``R = h^2 J Sigma_x J^T + r_floor I`` with ``J =
d nu' / d x`` over the noisy coordinates and ``Sigma_x`` the measurement noise
(:meth:`ModelErrorEstimator.sigma_x`). A linear Kalman filter on ``(b, e)``, because the
problem is linear in them (no linearisation error to hide), the noise is Gaussian and
known, and the covariance it carries is what the robust cone below needs.

The forces. Under the held torques the contact forces are affine in the wrench too: the
true forces are the model's plus ``Lam d`` (``Lam = d lambda / d wrench`` of the model at
the measured state), and the measured state's noise adds ``-J_l dx``. So the force the
controller's model predicts is off by ``Lam (d - d_hat) - J_l dx``, a zero-mean Gaussian
with covariance (:meth:`ModelErrorEstimator.force_model`)::

    Sigma_lam = Lam P_d Lam^T + J_l Sigma_x J_l^T                                         (3)

and a row ``a^T lambda <= u`` of the friction pyramid holds for the true force with
probability ``Phi(k)`` (one-sided) when the predicted force keeps
``a^T lambda_pred <= u - k sqrt(a^T Sigma_lam a)``: the robust design cone of
:class:`casroll.mpc.MpcController` (``casroll.mpc.qp.MpcQP.data``'s ``tightening``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.system import TwoArmSystem
from casroll.sim.plants import N_THETA, N_WRENCH, ParametricPlant, theta_of

__all__ = ["ModelErrorEstimator", "ModelErrorNoise", "noisy_coordinates"]

log = logging.getLogger("casroll.estimator")

#: Flags of the estimator's library: ``-O1`` (the step is 375 k SX instructions; ``-O2``
#: had not finished after 3 min of compiler CPU on a loaded machine).
MODEL_ERROR_FLAGS = "-O1 -fno-semantic-interposition -ffp-contract=off"
#: Blocks of the state measured with noise (``casroll.mpc.plant.noisy``).
_NOISY = ("X2", "Phi2", "U1", "U2", "U3", "U4")


def noisy_coordinates(system: TwoArmSystem) -> np.ndarray:
    """Indices in ``x`` of the coordinates measured with noise (object pose, contacts)."""
    L = system.layout.x
    return np.concatenate([np.arange(L[b].start, L[b].stop) for b in _NOISY])


@dataclass(frozen=True)
class ModelErrorNoise:
    """The filter's prior and process model of the model error ``d = b + e`` (world axes).

    ``bias_force``, ``bias_torque``: the prior deviation of the persistent bias [N, N m]
    (30 % of a 2 kg object's weight is 5.9 N). ``bias_force_rate``, ``bias_torque_rate``:
    its random walk [N/sqrt(s), N m/sqrt(s)]. ``transient``, ``transient_torque``: the
    stationary deviation of the transient wrench [N, N m]; ``transient_time``: its
    correlation time [s]. ``floor``: a deviation added to every velocity residual (what
    the model's RK4 step and the true one differ by beyond ``d``).
    """

    bias_force: float = 6.0
    bias_torque: float = 0.05
    bias_force_rate: float = 0.3
    bias_torque_rate: float = 0.01
    transient: float = 4.0
    transient_torque: float = 0.05
    transient_time: float = 0.02
    floor: float = 1e-6

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"ModelErrorNoise: {k} must be > 0 and finite, got {v!r}")


@dataclass(eq=False)
class ModelErrorEstimator:
    """The Kalman filter of the model error (module docstring).

    Parameters
    ----------
    system : TwoArmSystem
        The controller's model (its object's mass properties are ``theta_model``).
    period : float
        The control period [s] (one RK4 step of the model per period).
    noise : ModelErrorNoise
        Prior and process model of ``d``.
    position, angle, contact : float
        The measurement noise of the object's position [m], angles [rad] and the contact
        coordinates [m along the surfaces] (``casroll.mpc.MeasurementNoise``'s).
    compiled : bool or None
        The model's functions as generated C (None: try, else CasADi's VM with a log line).
    """

    system: TwoArmSystem
    period: float
    noise: ModelErrorNoise = field(default_factory=ModelErrorNoise)
    position: float = 0.0
    angle: float = 0.0
    contact: float = 0.0
    compiled: bool | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"ModelErrorEstimator: period must be positive, got {self.period!r}")
        for name in ("position", "angle", "contact"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ModelErrorEstimator: {name} noise must be >= 0, got {v!r}")
        self.theta_model = theta_of(self.system.obj_body)
        self._cols = noisy_coordinates(self.system)
        self.reset()

    # ------------------------------------------------------------------ functions
    @cached_property
    def plant(self) -> ParametricPlant:
        return ParametricPlant(self.system)

    @cached_property
    def sx_functions(self) -> list[ca.Function]:
        """``<name>_model_error_step (x, tau, theta) -> (nu_next, G, J)`` and
        ``<name>_model_error_forces (x, tau, theta) -> (lam, Lam, J_l)`` (module
        docstring: one RK4 step without the wrench, its wrench Jacobian ``G``, the noisy
        coordinates' Jacobian of ``nu'``; the forces, ``d lambda / d wrench``, ``d lambda /
        d x`` over the noisy coordinates). The mass properties are an input: one library
        for every model mass."""
        pp, L = self.plant, self.system.layout
        x = ca.SX.sym("x", L.nx)
        tau = ca.SX.sym("tau", L.ntau)
        th = ca.SX.sym("theta", N_THETA)
        w = ca.SX.sym("wrench", N_WRENCH)
        h = self.period
        f = pp.xdot
        k1 = f(x, tau, th, w)
        k2 = f(x + 0.5 * h * k1, tau, th, w)
        k3 = f(x + 0.5 * h * k2, tau, th, w)
        k4 = f(x + h * k3, tau, th, w)
        xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        nu = L.x["nu"]
        nun = xn[nu]
        zero = ca.DM.zeros(N_WRENCH)
        G = ca.substitute(ca.jacobian(nun, w), w, zero)
        nud = ca.substitute(k1[nu], w, zero)
        J = ca.jacobian(nud, x)[:, self._cols.tolist()]
        lam = pp.contact_forces(x, tau, th, w)
        Lam = ca.substitute(ca.jacobian(lam, w), w, zero)
        Jl = ca.substitute(ca.jacobian(lam, x)[:, self._cols.tolist()], w, zero)
        name = self.system.name
        step = ca.Function(
            f"{name}_model_error_step",
            [x, tau, th],
            [ca.substitute(nun, w, zero), G, J],
            ["x", "tau", "theta"],
            ["nu_next", "G", "J"],
        )
        forces = ca.Function(
            f"{name}_model_error_forces",
            [x, tau, th],
            [ca.substitute(lam, w, zero), Lam, Jl],
            ["x", "tau", "theta"],
            ["lam", "Lam", "J_l"],
        )
        return [step, forces]

    @cached_property
    def functions(self) -> dict:
        """The two Functions as numpy callables (compiled when possible)."""
        fs = self.sx_functions
        if self.compiled is not False:
            try:
                from casroll.codegen import compile_functions

                groups = {"step": [fs[0]], "forces": [fs[1]]}  # two files, in parallel
                lib = compile_functions(groups, "model_error", flags=MODEL_ERROR_FLAGS)
                return {F.name(): _direct(lib.fast(F.name()), F) for F in fs}
            except Exception as err:
                if self.compiled:
                    raise
                log.warning("model error estimator: compiling failed (%s); using the VM", err)
        return {F.name(): _vm(F) for F in fs}

    def _call(self, which: int, x, tau):
        return self.functions[self.sx_functions[which].name()](x, tau, self.theta_model)

    # ------------------------------------------------------------------ filter
    def reset(self) -> None:
        """Back to the prior: ``b = e = 0`` with the prior covariances."""
        n = self.noise
        sd = np.r_[[n.bias_force] * 3, [n.bias_torque] * 3, [n.transient] * 3]
        sd = np.r_[sd, [n.transient_torque] * 3]
        self.s = np.zeros(2 * N_WRENCH)
        self.P = np.diag(sd**2)
        self._pending = None
        self._sx_at = None
        #: ``(d, cov)`` of the period the last :meth:`observe` measured (the filtered
        #: estimate; :attr:`wrench` is the prediction for the next period).
        self.posterior: tuple[np.ndarray, np.ndarray] | None = None
        self.nis: list[float] = []
        self.updates = 0

    @cached_property
    def _process(self) -> tuple[np.ndarray, np.ndarray]:
        n, h = self.noise, self.period
        phi = math.exp(-h / n.transient_time)
        F = np.diag(np.r_[np.ones(N_WRENCH), np.full(N_WRENCH, phi)])
        rate = np.r_[[n.bias_force_rate] * 3, [n.bias_torque_rate] * 3]
        tr = np.r_[[n.transient] * 3, [n.transient_torque] * 3]
        Q = np.diag(np.r_[rate**2 * h, tr**2 * (1 - phi**2)])
        return F, Q

    def sigma_x(self, x) -> np.ndarray:
        """Deviations of the noisy coordinates at the measured state ``x``: the object's
        position and angles, the contact coordinates (a chart coordinate gets ``contact /
        |x_u|``, ``casroll.mpc.plant.noisy``)."""
        s = self.system
        L = s.layout.x
        out = [np.full(3, self.position), np.full(3, self.angle)]
        for srf, b in ((s.effector1, "U1"), (s.obj, "U2"), (s.effector2, "U3"), (s.obj, "U4")):
            G = np.array(srf.metric(*x[L[b]])[0])
            out.append(self.contact / np.sqrt(np.maximum(np.diag(G), 1e-24)))
        return np.concatenate(out)

    def after_command(self, x, tau) -> None:
        """Record the period's measured state and held torques: the next :meth:`observe`
        compares the measured velocities with the model's prediction from them."""
        nu_next, G, J = self._call(0, np.asarray(x, float), np.asarray(tau, float))
        nv = G.size // N_WRENCH
        self._pending = (nu_next, G.reshape(nv, N_WRENCH, order="F"), J.reshape(nv, -1, order="F"))
        x = np.asarray(x, float)
        last = self._sx_at
        self._sx = last[1] if last is not None and np.array_equal(last[0], x) else self.sigma_x(x)

    def observe(self, x) -> None:
        """The Kalman update with the measured state ``x`` one period after
        :meth:`after_command` (nothing before the first command), then the prediction."""
        if self._pending is None:
            return
        nu_pred, G, J = self._pending
        self._pending = None
        nu = np.asarray(x, float)[self.system.layout.x["nu"]]
        z = nu - nu_pred
        h = self.period
        R = (h * J * self._sx) @ (h * J * self._sx).T + self.noise.floor**2 * np.eye(len(z))
        H = np.hstack([G, G])
        S = H @ self.P @ H.T + R
        innov = z - H @ self.s
        K = np.linalg.solve(S, H @ self.P).T
        self.s = self.s + K @ innov
        IKH = np.eye(len(self.s)) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T
        self.nis.append(float(innov @ np.linalg.solve(S, innov)))
        self.updates += 1
        T = np.hstack([np.eye(N_WRENCH), np.eye(N_WRENCH)])
        self.posterior = (T @ self.s, T @ self.P @ T.T)  # d over the period just measured
        F, Q = self._process
        self.s = F @ self.s
        self.P = F @ self.P @ F.T + Q

    # ------------------------------------------------------------------ read-outs
    @property
    def wrench(self) -> np.ndarray:
        """``d_hat = b + e`` (6): the estimated model-error wrench [N, N m], world axes."""
        return self.s[:N_WRENCH] + self.s[N_WRENCH:]

    @property
    def wrench_cov(self) -> np.ndarray:
        """Covariance of :attr:`wrench` (6 x 6)."""
        T = np.hstack([np.eye(N_WRENCH), np.eye(N_WRENCH)])
        return T @ self.P @ T.T

    @property
    def bias(self) -> np.ndarray:
        """The persistent part ``b`` (6)."""
        return self.s[:N_WRENCH].copy()

    def mass(self, accel=None) -> tuple[float, float]:
        """``(m_hat, sigma)``: the object's mass by (1) from the persistent force bias,
        ``accel`` the object's acceleration (default 0: slow motion)."""
        ge = np.asarray(self.system.gravity, float).ravel() - (
            np.zeros(3) if accel is None else np.asarray(accel, float)
        )
        u = ge / float(ge @ ge)
        dm = float(u @ self.s[:3])
        var = float(u @ self.P[:3, :3] @ u)
        return float(self.theta_model[0]) + dm, math.sqrt(var)

    def force_model(self, x, tau) -> tuple[np.ndarray, np.ndarray]:
        """``(Lam d_hat, Sigma_lam)`` at the measured state ``x`` and torques ``tau``: the
        offset of the true contact forces from the model's and the covariance (3) of the
        force the corrected model predicts."""
        _, Lam, Jl = self._call(1, np.asarray(x, float), np.asarray(tau, float))
        Lam = Lam.reshape(-1, N_WRENCH, order="F")
        x = np.asarray(x, float)
        sx = self.sigma_x(x)
        self._sx_at = (x.copy(), sx)  # the same period's after_command reuses it
        Jl = Jl.reshape(Lam.shape[0], -1, order="F") * sx
        return Lam @ self.wrench, Lam @ self.wrench_cov @ Lam.T + Jl @ Jl.T

    # ------------------------------------------------------------------ truth
    def truth(self, x, tau, theta_true, wrench) -> np.ndarray:
        """The model-error wrench ``d`` at the TRUE state ``x``: the wrench that makes the
        model's accelerations those of the true object ``theta_true`` pushed by ``wrench``
        (solved from the model's equations; ValueError if the residual is not ~0)."""
        pp = self.plant
        x, tau = np.asarray(x, float), np.asarray(tau, float)
        nu = self.system.layout.x["nu"]
        true = np.array(pp.xdot(x, tau, theta_true, wrench)).ravel()[nu]
        f0 = np.array(pp.xdot(x, tau, self.theta_model, np.zeros(N_WRENCH))).ravel()[nu]
        B = np.column_stack(
            [
                np.array(pp.xdot(x, tau, self.theta_model, np.eye(N_WRENCH)[i])).ravel()[nu] - f0
                for i in range(N_WRENCH)
            ]
        )
        d, *_ = np.linalg.lstsq(B, true - f0, rcond=None)
        res = np.abs(B @ d - (true - f0)).max()
        if res > 1e-8 * (1 + np.abs(true).max()):
            raise ValueError(f"model error truth: residual {res:.3g} (the wrench does not span it)")
        return d


def _direct(fn, F: ca.Function):
    """A compiled Function on its buffers; its outputs dense (column-major), as the VM's:
    the buffers hold only the nonzeros of a sparse output (a Jacobian)."""
    where = []
    for i in range(F.n_out()):
        sp = F.sparsity_out(i)
        r, c = sp.get_triplet()
        where.append((sp.size1() * sp.size2(), np.asarray(r) + sp.size1() * np.asarray(c, int)))

    def call(*args):
        for buf, a in zip(fn.in_np, args, strict=True):
            buf[:] = np.ravel(np.asarray(a, float), order="F")
        fn.call()
        out = []
        for o, (n, idx) in zip(fn.out_np, where, strict=True):
            d = np.zeros(n)
            d[idx] = o
            out.append(d)
        return out

    return call


def _vm(F: ca.Function):
    def call(*args):
        return [np.array(o).ravel(order="F") for o in F.call([np.asarray(a, float) for a in args])]

    return call
