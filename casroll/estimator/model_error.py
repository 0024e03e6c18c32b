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
prediction's error from the noisy pose ``dx`` (deviations ``Sigma_x``,
:meth:`ModelErrorEstimator.sigma_x`), to second order ``-h J dx + h/2 dx' (d2f) dx`` (``f
= nu'``, ``J = d f / d x`` over the noisy coordinates), and a floor::

    R = h^2 (J Sigma_x J^T + c^2 M M^T) + diag(floor^2)                                  (2a)

``M M^T = 1/2 sum_ab E_ab E_ab^T`` the covariance of the second-order term for Gaussian
``dx`` (``E_ab = sigma_a sigma_b d2f / dx_a dx_b``, from second differences of ``f``:
:attr:`ModelErrorEstimator.curvature_function`), ``c = 1`` (``ModelErrorNoise.curvature``).
The second-order term is small beside the linear one in every component of ``v`` (5 - 15 %
of its deviation) but not along ``G``: the linear term's weak directions are where the
residual measures ``d`` (without it the filtered estimate's NEES was 22 against a band of
5.6 - 6.4). ``J`` and ``M`` are taken at the previous period's measured state, whose noise
is independent of the residual's (:meth:`ModelErrorEstimator.noise_terms`). A linear
Kalman filter on ``(b, e)``, because the problem is linear in them (no linearisation error
to hide), the noise's covariance is known, and the covariance it carries is what the
robust cone below needs.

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

__all__ = [
    "IDENTIFIED_CURVATURE",
    "IDENTIFIED_FLOOR",
    "ModelErrorEstimator",
    "ModelErrorNoise",
    "noisy_coordinates",
]

log = logging.getLogger("casroll.estimator")

#: Flags of the estimator's library, per file: ``-O2`` for the per-period step and forces
#: (42 k and 13 k SX instructions), ``-O1`` for the noise Jacobians (253 k, refreshed every
#: few periods; ``-O2`` had not finished a 375 k step after 3 min of compiler CPU).
MODEL_ERROR_FLAGS = {
    "step": "-O2 -fno-semantic-interposition -ffp-contract=off",
    "forces": "-O2 -fno-semantic-interposition -ffp-contract=off",
    "noise": "-O1 -fno-semantic-interposition -ffp-contract=off",
    "curvature": "-O2 -fno-semantic-interposition -ffp-contract=off",
}
#: Flags of the force Jacobian's library (:attr:`ModelErrorEstimator.force_noise_function`,
#: 130 k SX instructions, refreshed every few periods).
FORCE_NOISE_FLAGS = "-O1 -fno-semantic-interposition -ffp-contract=off"
#: Blocks of the state measured with noise (``casroll.mpc.plant.noisy``).
_NOISY = ("X2", "Phi2", "U1", "U2", "U3", "U4")


def noisy_coordinates(system: TwoArmSystem) -> np.ndarray:
    """Indices in ``x`` of the coordinates measured with noise (object pose, contacts)."""
    L = system.layout.x
    return np.concatenate([np.arange(L[b].start, L[b].stop) for b in _NOISY])


#: The identified floor of the velocity residual per component of ``nu`` [m/s, rad/s]
#: (:class:`ModelErrorNoise`): seeds 11-13 of the short robustness scenario, 1650 periods
#: (every second one) outside the push's window (0.5 - 0.6 s), the maximum-likelihood fit
#: of (2a) with ``c = 1``, rounded up to two digits (the six components fitted to zero
#: are held at 1e-8).
IDENTIFIED_FLOOR = (1e-8, 5.1e-7, 1e-8, 1.1e-7, 4.2e-5, 8.6e-6, 1e-8, 1e-8, 1e-8, 1e-8)
#: The scale of the second-order pose-noise term's deviation (:class:`ModelErrorNoise`'s
#: ``curvature``): 1, its Gaussian covariance as derived (a fit of the scale with the floors
#: on seeds 11-13 gave 0.8 - 1.0 at nearly the same likelihood).
IDENTIFIED_CURVATURE = 1.0


@dataclass(frozen=True)
class ModelErrorNoise:
    """The filter's prior and process model of the model error ``d = b + e`` (world axes).

    ``bias_force``, ``bias_torque``: the prior deviation of the persistent bias [N, N m]
    (30 % of a 2 kg object's weight is 5.9 N). ``bias_force_rate``, ``bias_torque_rate``:
    its random walk [N/sqrt(s), N m/sqrt(s)]. ``transient``, ``transient_torque``: the
    stationary deviation of the transient wrench [N, N m]; ``transient_time``: its
    correlation time [s]. ``floor``: the deviation of the velocity residual beyond what
    the pose noise explains (2a), per component of ``nu`` (10 numbers; one number: the
    same for all), what the model's one RK4 step and the true motion over the period
    differ by beyond ``d``. ``curvature``: the scale ``c`` of the pose noise's
    second-order term in (2a) (0: the linear term only).

    The defaults of ``floor`` and ``curvature`` are identified (:data:`IDENTIFIED_FLOOR`,
    :data:`IDENTIFIED_CURVATURE`): a maximum-likelihood fit of (2a) to the true residuals
    ``z - G d`` (``d`` the plant's real model-error wrench) of seeded closed loops of the
    robustness scenario (seeds 11-13; the checks use others), with ``J`` and ``M`` taken
    as the filter takes them, gave floors from 0 to 4.2e-5 m/s or rad/s per component
    (the largest in the object's pitch and yaw rates) with ``c = 1``. Without the
    second-order term (a diagonal floor alone, fitted the same way) the filtered
    estimate's NEES was 22 on the held-out seeds; with it, in its band.
    """

    bias_force: float = 6.0
    bias_torque: float = 0.05
    bias_force_rate: float = 0.3
    bias_torque_rate: float = 0.01
    transient: float = 4.0
    transient_torque: float = 0.05
    transient_time: float = 0.02
    floor: float | tuple = field(default_factory=lambda: IDENTIFIED_FLOOR)
    curvature: float = IDENTIFIED_CURVATURE

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            vals = v if k == "floor" and isinstance(v, (tuple, list, np.ndarray)) else (v,)
            ok = len(vals) in (1, 10) if k == "floor" else True
            low = 0.0 if k == "curvature" else math.ulp(0.0)  # curvature 0: the linear term only
            for e in vals:
                ok = ok and isinstance(e, (int, float)) and math.isfinite(e) and e >= low
            if not ok:
                what = "one number or 10 numbers, each" if k == "floor" else ""
                if k == "curvature":
                    raise ValueError(
                        f"ModelErrorNoise: curvature must be >= 0 and finite, got {v!r}"
                    )
                raise ValueError(
                    f"ModelErrorNoise: {k} must be {what} > 0 and finite, got {v!r}".replace(
                        "be  >", "be >"
                    )
                )
        if isinstance(self.floor, (list, np.ndarray)):
            object.__setattr__(self, "floor", tuple(float(e) for e in self.floor))

    def floor2(self, n: int) -> np.ndarray:
        """The squared floor per velocity component (``n`` of them)."""
        f = np.asarray(self.floor, float).ravel()
        if f.size == 1:
            f = np.full(n, f[0])
        if f.size != n:
            raise ValueError(f"ModelErrorNoise: floor has {f.size} numbers, the model's nu {n}")
        return f**2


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
    refresh : int
        The force Jacobian ``J_l``, the second-order term and the deviations ``Sigma_x`` are
        evaluated every ``refresh`` periods (at the first :meth:`force_model` and then
        every ``refresh`` calls) and held in between: they only scale the noise, and they
        change with the configuration, slowly; the step, the forces and the noise's linear
        term are evaluated every period.
    force_jacobian : {"general", "lean"}
        How :attr:`force_noise_function` forms ``J_l``: ``"general"`` (the default) the SX
        Jacobian of the contact forces, 130 k instructions of straight-line code;
        ``"lean"`` one forward derivative of the forces along a seed (29 k instructions)
        mapped serially over the 14 noisy coordinates in an MX graph: the same numbers to
        round-off, about a fifth of the code, more operations per call.
    """

    system: TwoArmSystem
    period: float
    noise: ModelErrorNoise = field(default_factory=ModelErrorNoise)
    position: float = 0.0
    angle: float = 0.0
    contact: float = 0.0
    compiled: bool | None = None
    refresh: int = 10
    force_jacobian: str = "general"

    def __post_init__(self) -> None:
        if self.force_jacobian not in ("general", "lean"):
            raise ValueError(
                f"ModelErrorEstimator: force_jacobian must be 'general' or 'lean', "
                f"got {self.force_jacobian!r}"
            )
        if not (isinstance(self.refresh, (int, np.integer)) and self.refresh >= 1):
            raise ValueError(
                f"ModelErrorEstimator: refresh must be a whole number of periods >= 1, "
                f"got {self.refresh!r}"
            )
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
        """``<name>_model_error_step (x, tau, theta) -> (nu_next, G)``,
        ``<name>_model_error_forces (x, tau, theta) -> (lam, Lam)`` and
        ``<name>_model_error_noise (x, tau, theta) -> (J, J_l)`` (module docstring): one RK4
        step without the wrench and its wrench Jacobian ``G``; the forces and ``d lambda /
        d wrench``; the noisy coordinates' Jacobians of ``nu'`` and of ``lambda``. The mass
        properties are an input: one library for every model mass.

        ``G`` is the RK4 weighting of the stages' input matrices, ``h/6 (B_1 + 2 B_2 + 2
        B_3 + B_4)`` with ``B_i = d nu' / d wrench`` at the stage states: the exact
        Jacobian of the step less its ``O(h^2)`` terms (the stages' dependence on the wrench
        through the state), 1.8e-4 of ``|G|`` at h = 1 ms on a moving grasp (checked
        against a central difference of the model's RK4 step), for 42 k instead of 260 k
        SX instructions. ``J`` and ``J_l`` only scale the noise (2), (3); they are
        refreshed every ``refresh`` periods."""
        pp, L = self.plant, self.system.layout
        x = ca.SX.sym("x", L.nx)
        tau = ca.SX.sym("tau", L.ntau)
        th = ca.SX.sym("theta", N_THETA)
        w = ca.SX.sym("wrench", N_WRENCH)
        nu = L.x["nu"]
        zero = ca.DM.zeros(N_WRENCH)
        fx = pp.xdot(x, tau, th, w)
        step = self.step_function()
        cols = self._cols.tolist()
        J = ca.substitute(ca.jacobian(fx[nu], x)[:, cols], w, zero)
        lam = pp.contact_forces(x, tau, th, w)
        Lam = ca.substitute(ca.jacobian(lam, w), w, zero)
        Jl = ca.substitute(ca.jacobian(lam, x)[:, cols], w, zero)
        name = self.system.name
        forces = ca.Function(
            f"{name}_model_error_forces",
            [x, tau, th],
            [ca.substitute(lam, w, zero), Lam],
            ["x", "tau", "theta"],
            ["lam", "Lam"],
        )
        noise = ca.Function(
            f"{name}_model_error_noise",
            [x, tau, th],
            [J, Jl],
            ["x", "tau", "theta"],
            ["J", "J_l"],
        )
        return [step, forces, noise]

    def step_function(self, sym=ca.SX) -> ca.Function:
        """``<name>_model_error_step (x, tau, theta) -> (nu_next, G)`` of
        :attr:`sx_functions`. ``sym=ca.MX``: the same step as an MX graph calling the
        stage's SX functions (the right-hand side without the wrench and its input matrix)
        four times each, for :mod:`casroll.mpc.est_step`: its generated C holds each
        stage's code once instead of four inlined copies (equal to round-off)."""
        pp, L = self.plant, self.system.layout
        xs, taus = ca.SX.sym("x", L.nx), ca.SX.sym("tau", L.ntau)
        ths, w = ca.SX.sym("theta", N_THETA), ca.SX.sym("wrench", N_WRENCH)
        nu = L.x["nu"]
        zero = ca.DM.zeros(N_WRENCH)
        fx = pp.xdot(xs, taus, ths, w)
        name = self.system.name
        ins = [xs, taus, ths]
        f0 = self._rhs_function
        B = ca.Function(
            f"{name}_model_error_input", ins, [ca.substitute(ca.jacobian(fx[nu], w), w, zero)]
        )
        if sym is ca.SX:
            x, tau, th = xs, taus, ths
        else:
            x, tau, th = sym.sym("x", L.nx), sym.sym("tau", L.ntau), sym.sym("theta", N_THETA)
        h = self.period
        k1 = f0(x, tau, th)
        x2 = x + 0.5 * h * k1
        k2 = f0(x2, tau, th)
        x3 = x + 0.5 * h * k2
        k3 = f0(x3, tau, th)
        x4 = x + h * k3
        k4 = f0(x4, tau, th)
        nun = (x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))[nu]
        G = h / 6 * (B(x, tau, th) + 2 * B(x2, tau, th) + 2 * B(x3, tau, th) + B(x4, tau, th))
        return ca.Function(
            f"{name}_model_error_step",
            [x, tau, th],
            [nun, G],
            ["x", "tau", "theta"],
            ["nu_next", "G"],
        )

    @cached_property
    def _rhs_function(self) -> ca.Function:
        """The model's right-hand side ``x'`` without the wrench (SX), one object: the MX
        step and :attr:`noise_cov_function` call the same, so a library holding both holds
        its code once."""
        pp, L = self.plant, self.system.layout
        xs, taus = ca.SX.sym("x", L.nx), ca.SX.sym("tau", L.ntau)
        ths, w = ca.SX.sym("theta", N_THETA), ca.SX.sym("wrench", N_WRENCH)
        fx = pp.xdot(xs, taus, ths, w)
        return ca.Function(
            f"{self.system.name}_model_error_rhs",
            [xs, taus, ths],
            [ca.substitute(fx, w, ca.DM.zeros(N_WRENCH))],
        )

    @cached_property
    def _acc_function(self) -> ca.Function:
        """The model's accelerations ``f = nu'`` without the wrench (SX)."""
        pp, L = self.plant, self.system.layout
        xs, taus = ca.SX.sym("x", L.nx), ca.SX.sym("tau", L.ntau)
        ths = ca.SX.sym("theta", N_THETA)
        return ca.Function(
            f"{self.system.name}_model_error_acc",
            [xs, taus, ths],
            [pp.xdot(xs, taus, ths, ca.DM.zeros(N_WRENCH))[L.x["nu"]]],
        )

    @cached_property
    def secant_function(self) -> ca.Function:
        """``<name>_model_error_secant (x, tau, theta, sigma) -> J_sigma``: the linear term
        of (2a), ``J Sigma_x^(1/2)``, as central differences of the accelerations at steps
        of one deviation along each noisy coordinate, ``(f(x + s_a) - f(x - s_a)) / 2``
        (equal to ``J sigma_a`` to third order; 28 evaluations of ``f``, a tenth of the
        noise function's cost, so it is taken every period: :meth:`noise_terms`, and
        inside row (d)'s compiled period through :attr:`noise_cov_function`)."""
        L = self.system.layout
        nc = len(self._cols)
        x, tau = ca.MX.sym("x", L.nx), ca.MX.sym("tau", L.ntau)
        th, sd = ca.MX.sym("theta", N_THETA), ca.MX.sym("sigma", nc)
        return ca.Function(
            f"{self.system.name}_model_error_secant",
            [x, tau, th, sd],
            [self._secant(self._acc_function, x, tau, th, sd)],
            ["x", "tau", "theta", "sigma"],
            ["J_sigma"],
        )

    def _secant(self, f, x, tau, th, sd, rows=None, coords=None):
        """:attr:`secant_function`'s central differences of ``f`` (its rows ``rows``) at
        the MX symbols ``x``, ``tau``, ``th``, ``sd``; ``coords`` (indices into the noisy
        coordinates): evaluated along those alone, the other columns structural zeros."""
        L = self.system.layout
        nc = len(self._cols)
        use = np.arange(nc) if coords is None else np.asarray(coords, int)
        nd = len(use)
        sel = np.zeros((L.nx, nd))
        sel[self._cols[use], np.arange(nd)] = 1.0
        pat = np.hstack([np.eye(nd), -np.eye(nd)])
        sdu = sd if coords is None else sd[use.tolist()]
        pts = ca.repmat(x, 1, 2 * nd) + ca.DM(sel) @ (ca.diag(sdu) @ ca.DM(pat))
        Y = f.map(2 * nd)(pts, ca.repmat(tau, 1, 2 * nd), ca.repmat(th, 1, 2 * nd))
        if rows is not None:
            Y = Y[rows, :]
        J = (Y[:, :nd] - Y[:, nd:]) / 2
        if coords is None:
            return J
        cols = {int(a): J[:, k] for k, a in enumerate(use)}
        zero = type(J)(J.shape[0], 1)
        return ca.horzcat(*[cols.get(a, zero) for a in range(nc)])

    @cached_property
    def _acc_dependent(self) -> np.ndarray:
        """Indices into the noisy coordinates (:func:`noisy_coordinates`) on which the
        model's accelerations depend at all (the structure of the right-hand side's
        Jacobian; the contacts' coordinates on the effectors do not enter them): along the
        others the secant's central difference is an exact zero (both evaluations the same
        operations on the same numbers)."""
        L = self.system.layout
        sp = self._rhs_function.sparsity_jac(0, 0)
        D = np.array(ca.DM(sp, 1))[L.x["nu"], :]
        return np.array([a for a, c in enumerate(self._cols) if D[:, c].any()], int)

    @cached_property
    def force_noise_function(self) -> ca.Function:
        """``<name>_model_error_force_noise (x, tau, theta) -> J_l``: the force Jacobian of
        the noise function (:attr:`sx_functions`) alone, what the loop's refresh needs
        (:meth:`noise_inputs`): 130 k SX instructions instead of 253 k with ``J``, which the
        loop does not use (its linear term is :attr:`secant_function`'s).

        With ``force_jacobian="lean"`` the same ``J_l`` as an MX graph: the SX function
        ``<name>_model_error_force_column (x, tau, theta, seed) -> d lambda / d x seed``
        (one forward derivative) mapped serially over the unit seeds of the noisy
        coordinates, its code generated once."""
        if self.force_jacobian == "lean":
            return self._force_noise_lean()
        pp, L = self.plant, self.system.layout
        x = ca.SX.sym("x", L.nx)
        tau = ca.SX.sym("tau", L.ntau)
        th = ca.SX.sym("theta", N_THETA)
        w = ca.SX.sym("wrench", N_WRENCH)
        lam = pp.contact_forces(x, tau, th, w)
        Jl = ca.substitute(ca.jacobian(lam, x)[:, self._cols.tolist()], w, ca.DM.zeros(N_WRENCH))
        return ca.Function(
            f"{self.system.name}_model_error_force_noise",
            [x, tau, th],
            [Jl],
            ["x", "tau", "theta"],
            ["J_l"],
        )

    def _force_noise_lean(self) -> ca.Function:
        """:attr:`force_noise_function` by forward derivatives, one column's SX function
        mapped over the noisy coordinates (``force_jacobian="lean"``)."""
        pp, L = self.plant, self.system.layout
        name = self.system.name
        x = ca.SX.sym("x", L.nx)
        tau = ca.SX.sym("tau", L.ntau)
        th = ca.SX.sym("theta", N_THETA)
        seed = ca.SX.sym("seed", L.nx)
        lam = pp.contact_forces(x, tau, th, ca.DM.zeros(N_WRENCH))
        column = ca.Function(
            f"{name}_model_error_force_column",
            [x, tau, th, seed],
            [ca.jtimes(lam, x, seed)],
            ["x", "tau", "theta", "seed"],
            ["dlam"],
        )
        n = len(self._cols)
        seeds = np.zeros((L.nx, n))
        seeds[self._cols, np.arange(n)] = 1.0
        xm, taum = ca.MX.sym("x", L.nx), ca.MX.sym("tau", L.ntau)
        thm = ca.MX.sym("theta", N_THETA)
        Jl = column.map(n, "serial")(xm, taum, thm, ca.DM(seeds))
        return ca.Function(
            f"{name}_model_error_force_noise_lean",
            [xm, taum, thm],
            [ca.reshape(Jl, lam.numel(), n)],
            ["x", "tau", "theta"],
            ["J_l"],
        )

    @cached_property
    def force_noise(self):
        """:attr:`force_noise_function` as a numpy callable ``(x, tau) -> J_l`` (8 x 14),
        compiled in a library of its own when possible (else CasADi's VM)."""
        F = self.force_noise_function
        call = _vm(F)
        if self.compiled is not False:
            try:
                from casroll.codegen import compile_functions

                lib = compile_functions(
                    {"force_noise": [F]},
                    "model_error_jl" if self.force_jacobian == "general" else "model_error_jl_lean",
                    flags={"force_noise": FORCE_NOISE_FLAGS},
                )
                call = _direct(lib.fast(F.name()), F)
            except Exception as err:
                if self.compiled:
                    raise
                log.warning("model error estimator: compiling failed (%s); using the VM", err)
        th = self.theta_model
        return lambda x, tau: call(x, tau, th)[0].reshape(-1, len(self._cols), order="F")

    @cached_property
    def noise_cov_function(self) -> ca.Function:
        """``<name>_model_error_noise_cov (x, tau, theta, sigma, curv_cov) -> acc_cov``: the
        pose noise's covariance in the accelerations, (2a) without ``h^2`` and the floor,
        ``J Sigma_x J^T + c^2 M M^T`` = ``J_sigma J_sigma^T + curv_cov``, with ``J_sigma``
        of :attr:`secant_function` at ``x``, ``tau`` and the held second-order term
        ``curv_cov = c^2 M M^T`` (:meth:`noise_inputs`). An MX graph: the per-period part of
        :meth:`noise_terms`, composed into row (d)'s compiled period
        (:mod:`casroll.mpc.est_step`). Its secant maps the model's right-hand side (the
        function the MX step calls, :meth:`step_function`) and keeps the velocities' rows,
        so that the period's library holds that code once (the same differences as
        :attr:`secant_function`'s, to round-off)."""
        return self._noise_cov(lean=False)

    @cached_property
    def noise_cov_lean_function(self) -> ca.Function:
        """:attr:`noise_cov_function` with the secant's evaluations only along the noisy
        coordinates the accelerations depend on (10 of 14 in the paper's system: 20
        evaluations of the right-hand side instead of 28); the other columns of
        ``J_sigma`` are zeros, which their central differences are exactly, so the
        covariance is the same bitwise. Row (d)'s compiled period uses it."""
        return self._noise_cov(lean=True)

    def _noise_cov(self, lean: bool) -> ca.Function:
        L = self.system.layout
        nc, nv = len(self._cols), L.x.size_of("nu")
        x, tau = ca.MX.sym("x", L.nx), ca.MX.sym("tau", L.ntau)
        th, sd = ca.MX.sym("theta", N_THETA), ca.MX.sym("sigma", nc)
        cc = ca.MX.sym("curv_cov", nv, nv)
        coords = self._acc_dependent if lean else None
        Js = self._secant(self._rhs_function, x, tau, th, sd, rows=L.x["nu"], coords=coords)
        if lean:
            Js = ca.densify(Js)
        return ca.Function(
            f"{self.system.name}_model_error_noise_cov{'_lean' if lean else ''}",
            [x, tau, th, sd, cc],
            [Js @ Js.T + cc],
            ["x", "tau", "theta", "sigma", "curv_cov"],
            ["acc_cov"],
        )

    @cached_property
    def force_map_function(self) -> ca.Function:
        """``<name>_model_error_force_map (x, tau, theta) -> Lam``: the forces' wrench
        Jacobian of :attr:`sx_functions`' forces alone (the same expression; the forces
        themselves, which row (d)'s compiled period does not use, left out of its code)."""
        _, forces, _ = self.sx_functions
        x = ca.SX.sym("x", forces.sparsity_in(0))
        tau = ca.SX.sym("tau", forces.sparsity_in(1))
        th = ca.SX.sym("theta", forces.sparsity_in(2))
        _, Lam = forces(x, tau, th)
        return ca.Function(
            f"{self.system.name}_model_error_force_map",
            [x, tau, th],
            [Lam],
            ["x", "tau", "theta"],
            ["Lam"],
        )

    @cached_property
    def curvature_function(self) -> ca.Function:
        """``<name>_model_error_curvature (x, tau, theta, sigma) -> (mean, M)``: the pose
        noise's second-order effect on the accelerations ``f = nu'`` (module docstring,
        (2a)), from second differences of ``f`` at steps of one deviation ``sigma_a`` along
        each noisy coordinate (``sigma``, :meth:`sigma_x`): ``E_ab = f(x + s_a + s_b) -
        f(x + s_a) - f(x + s_b) + f(x)`` (``s_a = sigma_a e_a``), ``E_aa = f(x + s_a) + f(x
        - s_a) - 2 f(x)``, i.e. ``sigma_a sigma_b d2f / dx_a dx_b``. ``mean = 1/2 sum_a
        E_aa`` is the expected value of the quadratic term ``1/2 dx' (d2f) dx`` under the
        noise, ``M = [E_aa / sqrt(2) | E_ab, a < b]`` (10 x 105) its covariance's factor,
        ``M M^T = 1/2 sum_ab E_ab E_ab^T`` (Gaussian ``dx``). An MX graph calling the
        model's right-hand side on the points (one copy of its code in C): 66 of the 120 in the
        paper's system, the points that differ only along coordinates the accelerations do
        not depend on (the structure of their Jacobian) evaluated once (the same operations on the
        same numbers: the same values), and the second differences as a sparse map of the
        120 values (its exact zeros left out: the same sums in the same order), so bitwise
        the former graph's (``_curvature(lean=False)``, 120 evaluations and the dense map)
        for finite values."""
        return self._curvature(lean=True)

    def _curvature(self, lean: bool) -> ca.Function:
        L = self.system.layout
        acc = self._acc_function
        nc = len(self._cols)
        pairs = [(a, b) for a in range(nc) for b in range(a)]
        # the points' offsets in units of sigma: 0, +e_a, -e_a, e_a + e_b (a > b)
        pat = np.zeros((nc, 1 + 2 * nc + len(pairs)))
        for a in range(nc):
            pat[a, 1 + a], pat[a, 1 + nc + a] = 1.0, -1.0
        for j, (a, b) in enumerate(pairs):
            pat[a, 1 + 2 * nc + j] = pat[b, 1 + 2 * nc + j] = 1.0
        sel = np.zeros((L.nx, nc))
        sel[self._cols, np.arange(nc)] = 1.0
        # the second differences as one linear map of the 120 values
        npt = pat.shape[1]
        dmat = np.zeros((npt, nc + len(pairs)))
        for a in range(nc):
            dmat[[0, 1 + a, 1 + nc + a], a] = np.array([-2.0, 1.0, 1.0]) / math.sqrt(2.0)
        for j, (a, b) in enumerate(pairs):
            dmat[[0, 1 + 2 * nc + j, 1 + a, 1 + b], nc + j] = [1.0, 1.0, -1.0, -1.0]
        x, tau = ca.MX.sym("x", L.nx), ca.MX.sym("tau", L.ntau)
        th, sd = ca.MX.sym("theta", N_THETA), ca.MX.sym("sigma", nc)
        if lean:
            # each point's offsets along the coordinates f depends on; the first point of
            # each (whose own offsets are only along those) evaluated, the others copied
            dep = np.array(ca.DM(acc.sparsity_jac(0, 0), 1))[:, self._cols].any(axis=0)
            first: dict[bytes, int] = {}
            rep = [first.setdefault(np.where(dep, pat[:, p], 0.0).tobytes(), p) for p in range(npt)]
            evaluated = sorted(first.values())
            where = {p: k for k, p in enumerate(evaluated)}
            idx = [where[r] for r in rep]
            pat_e = pat[:, evaluated]
            n_e = len(evaluated)
            pts = ca.repmat(x, 1, n_e) + ca.DM(sel) @ (ca.diag(sd) @ ca.DM(pat_e))
            Y_e = acc.map(n_e)(pts, ca.repmat(tau, 1, n_e), ca.repmat(th, 1, n_e))
            M = Y_e[:, idx] @ ca.sparsify(ca.DM(dmat))
        else:
            pts = ca.repmat(x, 1, npt) + ca.DM(sel) @ (ca.diag(sd) @ ca.DM(pat))
            Y = acc.map(npt)(pts, ca.repmat(tau, 1, npt), ca.repmat(th, 1, npt))
            M = Y @ ca.DM(dmat)
        mean = M[:, :nc] @ ca.DM.ones(nc) / math.sqrt(2.0)
        return ca.Function(
            f"{self.system.name}_model_error_curvature{'' if lean else '_full'}",
            [x, tau, th, sd],
            [mean, M],
            ["x", "tau", "theta", "sigma"],
            ["mean", "M"],
        )

    @cached_property
    def functions(self) -> dict:
        """The Functions as numpy callables (compiled when possible): the three of
        :attr:`sx_functions`, :attr:`curvature_function` and :attr:`secant_function`."""
        fs = [*self.sx_functions, self.curvature_function, self.secant_function]
        if self.compiled is not False:
            try:
                from casroll.codegen import compile_functions

                groups = {"step": [fs[0]], "forces": [fs[1]], "noise": [fs[2]]}  # in parallel
                groups["curvature"] = [fs[3], fs[4]]
                lib = compile_functions(groups, "model_error", flags=MODEL_ERROR_FLAGS)
                self.force_noise  # noqa: B018 - the loop's force Jacobian, its own library
                return {F.name(): _direct(lib.fast(F.name()), F) for F in fs}
            except Exception as err:
                if self.compiled:
                    raise
                log.warning("model error estimator: compiling failed (%s); using the VM", err)
        self.force_noise  # noqa: B018
        return {F.name(): _vm(F) for F in fs}

    def secant(self, x, tau, sigma) -> np.ndarray:
        """``J Sigma_x^(1/2)`` (10 x 14) of :attr:`secant_function` at ``x``, ``tau``."""
        (J,) = self.functions[self.secant_function.name()](x, tau, self.theta_model, sigma)
        return J.reshape(-1, len(self._cols), order="F")

    def curvature(self, x, tau, sigma) -> tuple[np.ndarray, np.ndarray]:
        """``(mean, M)`` of :attr:`curvature_function` at ``x``, ``tau`` (``M`` 10 x 105)."""
        mean, M = self.functions[self.curvature_function.name()](x, tau, self.theta_model, sigma)
        return mean, M.reshape(mean.size, -1, order="F")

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
        self._noise_terms = None
        self._held = None
        self._x_last = None
        self._periods = 0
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

    def noise_inputs(self, x, tau) -> tuple:
        """``(x_r, tau, sigma, curv_cov, J_ls)``: what this period's noise terms are taken
        from, at the torques ``tau`` and the measured state of the previous call ``x_r``
        (the first call: ``x``), whose noise is independent of the residual's that they
        weigh (at ``x`` itself the filtered NEES was 8.9 instead of in its band). The
        deviations of the noisy coordinates ``sigma`` (:meth:`sigma_x`), the second-order
        term ``curv_cov = c^2 M M^T`` (:meth:`curvature`; ``c`` the noise's ``curvature``)
        and the force Jacobian's ``J_ls = J_l Sigma_x^(1/2)`` (8 x 14) are evaluated every
        ``refresh`` calls (counted here) and held in between; the linear term, which is
        not held (held, the NEES was 5.9 in the first period, 7.5 in the tenth), is
        :attr:`noise_cov_function`'s, evaluated by :meth:`noise_terms` (the Python path)
        or inside row (d)'s compiled period. Advances the call count and the state."""
        x_now = np.array(x, float)
        # at the previous call's state: its noise is not this period's (J at the state
        # whose noise enters the residual weighs the residual by its own noise)
        xr = self._x_last if self._x_last is not None else x_now
        tau = np.array(tau, float)
        if self._held is None or self._periods % self.refresh == 0:
            sx = self.sigma_x(xr)
            Jl = self.force_noise(xr, tau)
            _, M = self.curvature(xr, tau, sx)
            self._held = (
                self.noise.curvature**2 * (M @ M.T),
                Jl * sx,
                sx,
            )
        self._x_last = x_now
        self._periods += 1
        curv_cov, Jls, sx = self._held
        return xr, tau, sx, curv_cov, Jls

    def noise_cov(self, inputs) -> np.ndarray:
        """:attr:`noise_cov_function` (numpy, the secant compiled) from :meth:`noise_inputs`'
        ``inputs``: ``acc_cov`` (10 x 10)."""
        xr, tau, sx, curv_cov, _ = inputs
        Js = self.secant(xr, tau, sx)
        return Js @ Js.T + curv_cov

    def noise_terms(self, x, tau) -> tuple[np.ndarray, np.ndarray]:
        """``(acc_cov, J_l Sigma_x^(1/2))`` (10 x 10, 8 x 14) of :meth:`noise_inputs` at
        ``x``, ``tau``: ``acc_cov = J Sigma_x J^T + c^2 M M^T`` the pose noise's covariance
        in the accelerations (:meth:`noise_cov`; module docstring, (2a)), so that ``R = h^2
        acc_cov + diag(floor^2)``."""
        inputs = self.noise_inputs(x, tau)
        self._noise_terms = (self.noise_cov(inputs), inputs[4])
        return self._noise_terms

    def after_command(self, x, tau) -> None:
        """Record the period's measured state and held torques: the next :meth:`observe`
        compares the measured velocities with the model's prediction from them (the pose
        noise's covariance from the last :meth:`noise_terms`)."""
        nu_next, G = self._call(0, np.asarray(x, float), np.asarray(tau, float))
        nv = G.size // N_WRENCH
        C = self._noise_terms[0] if self._noise_terms is not None else None
        if C is None:
            C = self.noise_terms(x, tau)[0]
        self._pending = (nu_next, G.reshape(nv, N_WRENCH, order="F"), C)

    def observe(self, x) -> None:
        """The Kalman update with the measured state ``x`` one period after
        :meth:`after_command` (nothing before the first command), then the prediction."""
        if self._pending is None:
            return
        nu_pred, G, C = self._pending
        self._pending = None
        nu = np.asarray(x, float)[self.system.layout.x["nu"]]
        z = nu - nu_pred
        h = self.period
        R = h**2 * C + np.diag(self.noise.floor2(len(z)))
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

    def kalman_function(self, sym=ca.SX) -> ca.Function:
        """``<name>_model_error_kf (s, P, nu, nu_pred, G, acc_cov, floor2, f, q) -> (s_next,
        P_next, nis, d_post, P_post)``: :meth:`observe` as a casadi Function (the Kalman
        update with the measured velocities ``nu`` against the prediction ``nu_pred``,
        ``G`` and the pose noise's covariance ``acc_cov`` of :meth:`after_command`, then the
        prediction), for the compiled period (:mod:`casroll.mpc.est_step`). The noise
        settings are inputs (:meth:`kalman_settings`: the squared floor, the diagonal of the
        transition ``F`` and of ``Q``), so one library serves every :class:`ModelErrorNoise`;
        ``d_post``, ``P_post`` the filtered wrench and its covariance (``posterior``),
        ``nis`` the innovation's NIS. ``sym=ca.MX``: the same filter as an MX graph (its
        generated C: loops over the dense matrices and one QR solve, a few kB of code
        instead of 35 k inlined SX instructions; equal to round-off)."""
        n, ns = N_WRENCH, 2 * N_WRENCH
        nv = self.system.layout.x.size_of("nu")
        s, P = sym.sym("s", ns), sym.sym("P", ns, ns)
        nu, nu_pred = sym.sym("nu", nv), sym.sym("nu_pred", nv)
        G, C = sym.sym("G", nv, n), sym.sym("acc_cov", nv, nv)
        fl2, fd, qd = sym.sym("floor2", nv), sym.sym("f", ns), sym.sym("q", ns)
        h = self.period
        R = h**2 * C + ca.diag(fl2)
        H = ca.horzcat(G, G)
        HP = H @ P
        S = HP @ H.T + R
        innov = nu - nu_pred - H @ s
        Si = ca.solve(S, ca.horzcat(HP, innov))  # one factorisation of S for K and the NIS
        K = Si[:, :ns].T
        s1 = s + K @ innov
        IKH = ca.DM.eye(ns) - K @ H
        P1 = IKH @ P @ IKH.T + K @ R @ K.T
        nis = innov.T @ Si[:, ns]
        T = ca.DM(np.hstack([np.eye(n), np.eye(n)]))
        F = ca.diag(fd)
        return ca.Function(
            f"{self.system.name}_model_error_kf",
            [s, P, nu, nu_pred, G, C, fl2, fd, qd],
            [F @ s1, F @ P1 @ F.T + ca.diag(qd), nis, T @ s1, T @ P1 @ T.T],
            ["s", "P", "nu", "nu_pred", "G", "acc_cov", "floor2", "f", "q"],
            ["s_next", "P_next", "nis", "d_post", "P_post"],
        )

    def kalman_settings(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(floor2, f, q)``: the inputs of :meth:`kalman_function` for ``noise``."""
        F, Q = self._process
        nv = self.system.layout.x.size_of("nu")
        return self.noise.floor2(nv), np.diag(F).copy(), np.diag(Q).copy()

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

    def force_model(self, x, tau, terms=None) -> tuple[np.ndarray, np.ndarray]:
        """``(Lam d_hat, Sigma_lam)`` at the measured state ``x`` and torques ``tau``: the
        offset of the true contact forces from the model's and the covariance (3) of the
        force the corrected model predicts. ``terms``: this period's :meth:`noise_terms`
        when already taken (else they are taken here)."""
        _, Jls = self.noise_terms(x, tau) if terms is None else terms
        _, Lam = self._call(1, np.asarray(x, float), np.asarray(tau, float))
        Lam = Lam.reshape(-1, N_WRENCH, order="F")
        return Lam @ self.wrench, Lam @ self.wrench_cov @ Lam.T + Jls @ Jls.T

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
