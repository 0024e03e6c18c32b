"""The compiled closed loop of a sweep: one C function runs one whole simulation.

``run(x0, R0, R1, R2, noise, params, theta, push, mu_true, hold) -> (x_end, metrics, y_end,
decoupling)``

* ``x0`` (nx = ``system.layout.nx``: 38 for two 6-joint arms): initial state; ``R0, R1,
  R2`` (30 x N): the stacked reference ``[yd; yd'; yd'']`` at ``t_k``, ``t_k + dt/2``,
  ``t_k + dt`` (as in
  :func:`casroll.sim.simulator.rk4_step_function`); ``noise`` (nx x N): added to the state the
  law sees at step ``k`` (measurement noise; the plant integrates the true state);
  ``params`` (22): the law's parameters; ``theta`` (7): the true object's mass properties
  (:mod:`casroll.sim.plants`); ``push`` (8) = ``[F (3), T (3), t_on, t_off]``: a wrench on
  the object, applied on the steps whose start lies in ``[t_on, t_off)`` (to the step
  grid); ``mu_true``: the real friction coefficient; ``hold``: the control period in steps
  (sampled-data variant only).
* Two variants: ``"continuous"`` re-evaluates the law at every RK4 stage (the loop of
  :class:`~casroll.sim.simulator.Simulator`); ``"sampled"`` evaluates it every ``hold`` steps at
  the sample and holds ``tau`` (zero-order hold; the law is skipped in between by a
  ``Function.conditional``).
* ``metrics`` (:data:`METRICS`) are running minima / maxima over the steps ``0..N-1`` at the
  step start, on the *true* plant: contact forces of the plant with the applied ``tau``,
  the friction-cone margin ``mu_true fn - |Ft|`` per contact, the first time it went
  negative, the plant's constraint residuals (the largest per-contact norm of each, as
  the run checks of :mod:`casroll.sim.checks` compute them; these also over the final state
  ``x_N``), the chart / pitch regularity and whether the state stayed finite. ``y_end``
  is the output at ``t_N``. ``decoupling`` (ny x ntau K, dense) holds the decoupling
  matrices ``Lg Lf h`` of the nominal model at ``x0`` and at the states a
  :class:`~casroll.sim.simulator.Simulator` checks them at -- the last state of every chunk of
  :data:`casroll.sim.checks.CHUNK` steps, ``x_N`` included -- side by side, for the worker's
  condition-number check (an SVD: :func:`casroll.sim.checks.max_condition`).

The law is the compiled lean law of :mod:`casroll.codegen` (its fallback squeeze only
evaluated when needed); the plant is :class:`~casroll.sim.plants.ParametricPlant`, whose
object mass, inertia and push are inputs: one compilation serves every run of a sweep.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.arms.joint import JointArm
from casroll.arms.urdf import URDFArm
from casroll.codegen.simulation import decoupling_function
from casroll.control.law import N_PARAMS, NY, Tracker
from casroll.sim.checks import _ARMS, _SQUEEZE, CHUNK, RESIDUALS, SQUEEZE_MIN, RunChecks
from casroll.sim.plants import N_THETA, N_WRENCH, ParametricPlant
from casroll.sim.simulator import CHART_MIN, NORMAL_MAX, PITCH_MIN

__all__ = ["METRICS", "N_PUSH", "VARIANTS", "ClosedLoop", "compile_function"]

log = logging.getLogger("casroll.sweep")

#: Length of the loop's ``push`` input: ``[F (3), T (3), t_on, t_off]``.
N_PUSH = N_WRENCH + 2
#: The loop's variants: the law at every RK4 stage, or held over a control period.
VARIANTS = ("continuous", "sampled")

#: Running metrics: name -> (initial value, "min" | "max" | "first" | "sum").
METRICS: dict[str, tuple[float, str]] = {
    "min_cone_margin_1": (np.inf, "min"),
    "min_cone_margin_2": (np.inf, "min"),
    "min_normal_force": (np.inf, "min"),
    "max_normal_force": (-np.inf, "max"),
    "max_tangential_force": (-np.inf, "max"),
    "peak_arm_force": (-np.inf, "max"),
    "peak_arm_torque": (-np.inf, "max"),
    "t_first_slip": (-1.0, "first"),
    "t_first_singular": (-1.0, "first"),
    "t_first_nonfinite": (-1.0, "first"),
    "min_chart_regularity": (np.inf, "min"),
    "min_pitch_measure": (np.inf, "min"),
    "max_res_gap": (-np.inf, "max"),
    "max_res_normal": (-np.inf, "max"),
    "max_res_psi": (-np.inf, "max"),
    "max_res_slip": (-np.inf, "max"),
    "max_res_spin": (-np.inf, "max"),
    "n_cone_fallback": (0.0, "sum"),
    "min_squeeze_compression": (np.inf, "min"),
    "t_first_squeeze_lost": (-1.0, "first"),
    "t_first_off_domain": (-1.0, "first"),
    "min_arm_margin": (np.inf, "min"),
    "min_joint_limit_margin": (np.inf, "min"),
}
_NM = len(METRICS)
#: Row of ``max_res_gap`` in the metrics; the five residual maxima follow it in
#: :data:`casroll.sim.checks.RESIDUALS` order.
_RES0 = list(METRICS).index("max_res_gap")
assert [m[8:] for m in list(METRICS)[_RES0 : _RES0 + 5]] == list(RESIDUALS)
#: The state-validity metrics (:attr:`ClosedLoop._validity`'s outputs, in order): the run
#: checks' squeeze, domain and arm path checks (checked at the final state too).
VALIDITY = (
    "min_squeeze_compression",
    "t_first_squeeze_lost",
    "t_first_off_domain",
    "min_arm_margin",
    "min_joint_limit_margin",
)
_VAL0 = list(METRICS).index(VALIDITY[0])
assert tuple(METRICS)[_VAL0:] == VALIDITY


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The closed loop ``tracker`` (nominal model) on the parametric true plant.

    Parameters
    ----------
    tracker : Tracker
        The law (its lean formulation is compiled) and the nominal model.
    dt : float
        RK4 step [s].
    n_steps : int
        Steps per run.
    variant : ``"continuous"`` or ``"sampled"`` (module docstring).
    check_every : int
        Steps between the states whose decoupling matrix is returned (the Simulator's
        chunk, :data:`casroll.sim.checks.CHUNK`).
    """

    tracker: Tracker
    dt: float
    n_steps: int
    variant: str = "continuous"
    check_every: int = CHUNK

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown loop variant {self.variant!r}; use one of {VARIANTS}")
        if not (self.dt > 0 and self.n_steps >= 1):
            raise ValueError(f"need dt > 0 and n_steps >= 1, got {self.dt}, {self.n_steps}")
        if not (isinstance(self.check_every, int) and self.check_every >= 1):
            raise ValueError(f"check_every must be an integer >= 1, got {self.check_every!r}")

    @property
    def check_steps(self) -> list[int]:
        """The steps ``k`` whose state ``x_k`` has its decoupling matrix returned: 0, the
        end of every chunk of ``check_every`` steps, and ``N``."""
        N, c = int(self.n_steps), int(self.check_every)
        return [0, *range(c, N, c), N]

    @property
    def nx(self) -> int:
        """The state's length (``system.layout.nx``: 38 for two 6-DOF arms)."""
        return self.tracker.system.layout.nx

    @property
    def ntau(self) -> int:
        """The input's length (``system.layout.ntau``: 12 for two 6-DOF arms)."""
        return self.tracker.system.layout.ntau

    @property
    def name(self) -> str:
        return f"{self.tracker.system.name}_out{self.tracker.output.name}_sweep_{self.variant}"

    @cached_property
    def plant(self) -> ParametricPlant:
        return ParametricPlant(self.tracker.system)

    @cached_property
    def law(self) -> ca.Function:
        """The compiled form of the lean law (``casroll.codegen``), fallback conditional."""
        from casroll.codegen import controller_functions

        return controller_functions(self.tracker, self.dt, 1)["control"][0]

    @cached_property
    def _measures(self) -> ca.Function:
        """``(x, tau, theta, wrench, mu_true, cone_ok) -> (m (NM,))`` per-step values."""
        s = self.tracker.system
        x = ca.SX.sym("x", self.nx)
        tau = ca.SX.sym("tau", self.ntau)
        th = ca.SX.sym("theta", N_THETA)
        wr = ca.SX.sym("wrench", N_WRENCH)
        mu = ca.SX.sym("mu_true")
        lam = self.plant.contact_forces(x, tau, th, wr)
        Lam, Tau = s.layout.lam, s.layout.tau
        fn = ca.vertcat(-lam[Lam["Fn1"]], -lam[Lam["Fn2"]])
        ft = ca.vertcat(ca.norm_2(lam[Lam["Ft1"]]), ca.norm_2(lam[Lam["Ft2"]]))
        margin = mu * fn - ft
        res = self._residual_norms(x)  # gap, normal, psi, slip, spin: as the run checks
        chart, pitch, _, arm1, arm2 = s.singularity_measures(x)
        # The object's |cos pitch| and the arms' measures (for free effectors their own
        # |cos pitch|: the three bodies' roll-pitch-yaw singularity, as before).
        chart_min, pitch_min = ca.mmin(chart), ca.mmin(ca.vertcat(pitch, arm1, arm2))
        nrm_max = res[1]
        valid = self._validity(x)
        singular = ca.logic_or(
            ca.logic_or(chart_min < CHART_MIN, pitch_min < PITCH_MIN), nrm_max > NORMAL_MAX
        )
        singular = ca.logic_or(singular, valid[3] < 1)  # an arm's own path check
        singular = ca.logic_or(singular, valid[4] < 0)  # a joint past its limit
        # A state is finite when the sum of its magnitudes is (NaN compares false).
        finite = ca.sum1(ca.fabs(x)) + ca.sum1(ca.fabs(tau)) < 1e300
        vals = [
            margin[0],
            margin[1],
            ca.mmin(fn),
            ca.mmax(fn),
            ca.mmax(ft),
            *_peak_arm_inputs(Tau, tau, lam, Lam),
            ca.mmin(margin) < 0,  # "first" entries: the event flag
            singular,
            ca.logic_not(finite),
            chart_min,
            pitch_min,
            *(res[i] for i in range(len(RESIDUALS))),
            ca.SX(0),  # n_cone_fallback: filled from the law's cone_ok
            *(valid[i] for i in range(len(VALIDITY))),
        ]
        return ca.Function(
            f"{self.name}_measures",
            [x, tau, th, wr, mu],
            [ca.vertcat(*vals)],
            ["x", "tau", "theta", "wrench", "mu_true"],
            ["m"],
        )

    @cached_property
    def _residual_norms(self) -> ca.Function:
        """``x -> r`` (5): the largest per-contact Euclidean norm of each residual (gap,
        normal, psi, slip, spin) -- the rows of the run checks' own state Function
        (:attr:`casroll.sim.checks.RunChecks.function`), the quantities
        :class:`~casroll.sim.checks.Tolerances` bound."""
        rows = self._checks.function
        x = ca.SX.sym("x", self.nx)
        c = rows(x)
        r = [ca.fmax(c[2 * i], c[2 * i + 1]) for i in range(len(RESIDUALS))]
        return ca.Function(f"{self.name}_residual_norms", [x], [ca.vertcat(*r)], ["x"], ["r"])

    @cached_property
    def _checks(self) -> RunChecks:
        """The single-run checks of the nominal system (their rows and bounds are read)."""
        return RunChecks(self.tracker.system, self.tracker)

    @cached_property
    def _validity(self) -> ca.Function:
        """``x -> v`` (:data:`VALIDITY`): the least squeeze compression of the two contacts
        and whether it is at most ``SQUEEZE_MIN`` (the squeeze no longer presses on a
        contact), whether a contact lies outside its surface's domain (on a plane, off
        its plate by more than ``Tolerances.plate_overhang``, as a single run stops
        there), and the least of the arms' singularity measures over their path
        thresholds (``arm.path_min``: 2e-2 for a joint arm's elbow and wrist, 1e-3 for a
        free effector's ``|cos pitch|`` and a URDF arm's manipulability; below 1 fails)
        -- from the rows of :attr:`casroll.sim.checks.RunChecks.function` and the bounds
        of :class:`~casroll.sim.checks.RunChecks`, as a single run checks them."""
        rc = self._checks
        x = ca.SX.sym("x", self.nx)
        c = rc.function(x)
        squeeze = ca.fmin(c[_SQUEEZE], c[_SQUEEZE + 1])
        lo, hi = rc._bounds
        plo, phi = rc._plate_limits  # a plane's plate: off by more than plate_overhang
        uv = x[rc._uv_rows.tolist()]
        off = ca.SX(0)
        for i in range(4):
            a, b = (plo, phi) if rc._soft[i] else (lo, hi)
            for j in range(2):
                z = uv[2 * i + j]
                if np.isfinite(a[i, j, 0]):
                    off = ca.logic_or(off, z < float(a[i, j, 0]))
                if np.isfinite(b[i, j, 0]):
                    off = ca.logic_or(off, z > float(b[i, j, 0]))
        margins, limits, row = [], [], _ARMS
        Lx = self.tracker.system.layout.x
        for k, arm in enumerate(self.tracker.system.arms):
            n = len(arm.singularity_measures(ca.SX.sym("th", arm.n))[1])
            thr = float(getattr(arm, "path_min", PITCH_MIN))
            theta = x[Lx[f"arm{k + 1}"]]
            branch = _branch_kept(arm, theta)  # 0 where a joint arm left its IK branch
            margins += [c[row + i] / thr * branch[i] for i in range(n)]
            limits += _joint_limit_margins(arm, theta)
            row += n
        arm_margin = ca.mmin(ca.vertcat(*margins)) if margins else ca.SX(np.inf)
        limit_margin = ca.mmin(ca.vertcat(*limits)) if limits else ca.SX(np.inf)
        out = ca.vertcat(squeeze, squeeze <= SQUEEZE_MIN, off, arm_margin, limit_margin)
        return ca.Function(f"{self.name}_validity", [x], [out], ["x"], ["v"])

    def _accumulate(self, m_old, m_new, t, cone_ok):
        out = []
        for i, (_name, (_init, rule)) in enumerate(METRICS.items()):
            a, b = m_old[i], m_new[i]
            if rule == "min":
                out.append(ca.fmin(a, b))
            elif rule == "max":
                out.append(ca.fmax(a, b))
            elif rule == "first":
                out.append(ca.if_else(ca.logic_and(a < 0, b > 0), t, a))
            else:
                out.append(a + (1 - cone_ok))
        return ca.vertcat(*out)

    @cached_property
    def step(self) -> ca.Function:
        """One step: ``(acc, r0, r1, r2, noise, params, theta, push, mu_true, hold) -> acc``.

        ``acc = [x (nx); k; tau_held (ntau); metrics]``.
        """
        NX, NT = self.nx, self.ntau
        na = NX + 1 + NT + _NM
        acc = ca.MX.sym("acc", na)
        r = [ca.MX.sym(f"r{i}", 3 * NY) for i in range(3)]
        n = ca.MX.sym("noise", NX)
        p = ca.MX.sym("params", N_PARAMS)
        th = ca.MX.sym("theta", N_THETA)
        push = ca.MX.sym("push", N_PUSH)
        mu = ca.MX.sym("mu_true")
        hold = ca.MX.sym("hold")
        x, k = acc[0:NX], acc[NX]
        tau_held, m = acc[NX + 1 : NX + 1 + NT], acc[NX + 1 + NT :]
        h = float(self.dt)
        t = k * h
        on = (t >= push[6] - h / 2) * (t < push[7] - h / 2)
        w = push[0:6] * on
        law, xdot = self.law, self.plant.xdot

        def u(xx, rr):
            return law(xx + n, rr[0:NY], rr[NY : 2 * NY], rr[2 * NY :], p)

        if self.variant == "continuous":
            tau1, _, ok = u(x, r[0])
            k1 = xdot(x, tau1, th, w)
            k2 = xdot(x + h / 2 * k1, u(x + h / 2 * k1, r[1])[0], th, w)
            k3 = xdot(x + h / 2 * k2, u(x + h / 2 * k2, r[1])[0], th, w)
            k4 = xdot(x + h * k3, u(x + h * k3, r[2])[0], th, w)
            tau_applied = tau1
        else:
            xs, rs, ps, ts = (
                ca.SX.sym(nm, d)
                for nm, d in (("x", NX), ("r", 3 * NY), ("p", N_PARAMS), ("tau", NT))
            )
            keep = ca.Function("hold_tau", [xs, rs, ps, ts], [ts, ca.SX(1)])
            lo = law(xs, rs[0:NY], rs[NY : 2 * NY], rs[2 * NY :], ps)
            new = ca.Function("sample_law", [xs, rs, ps, ts], [lo[0], lo[2]])
            pick = ca.Function.conditional(f"{self.name}_law_or_hold", [keep], new)
            update = ca.fmod(k, hold) < 0.5
            tau_applied, ok = pick(update, x + n, r[0], p, tau_held)
            k1 = xdot(x, tau_applied, th, w)
            k2 = xdot(x + h / 2 * k1, tau_applied, th, w)
            k3 = xdot(x + h / 2 * k2, tau_applied, th, w)
            k4 = xdot(x + h * k3, tau_applied, th, w)
        xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        mk = self._measures(x, tau_applied, th, w, mu)
        crossed = self._det_flip(x, xn)  # a URDF arm's det J changed sign over the step
        i_sing, i_arm = list(METRICS).index("t_first_singular"), _VAL0 + 3
        mk = ca.vertcat(
            mk[:i_sing],
            ca.logic_or(mk[i_sing], crossed),
            mk[i_sing + 1 : i_arm],
            ca.if_else(crossed, 0, mk[i_arm]),
            mk[i_arm + 1 :],
        )
        m_next = self._accumulate(m, mk, t, ok)
        return ca.Function(
            f"{self.name}_step",
            [acc, *r, n, p, th, push, mu, hold],
            [ca.vertcat(xn, k + 1, tau_applied, m_next)],
            ["acc", "r0", "r1", "r2", "noise", "params", "theta", "push", "mu_true", "hold"],
            ["acc_next"],
        )

    @cached_property
    def run(self) -> ca.Function:
        """The whole run (module docstring), a ``mapaccum`` of :attr:`step`."""
        N = int(self.n_steps)
        NX, NT = self.nx, self.ntau
        x0 = ca.MX.sym("x0", NX)
        R = [ca.MX.sym(f"R{i}", 3 * NY, N) for i in range(3)]
        noise = ca.MX.sym("noise", NX, N)
        p = ca.MX.sym("params", N_PARAMS)
        th = ca.MX.sym("theta", N_THETA)
        push = ca.MX.sym("push", N_PUSH)
        mu = ca.MX.sym("mu_true")
        hold = ca.MX.sym("hold")
        init = ca.DM([v for v, _ in METRICS.values()])
        acc0 = ca.vertcat(x0, 0, ca.DM.zeros(NT), init)
        acc = self.step.mapaccum(f"{self.name}_steps", N, [0], [0])
        rep = [ca.repmat(v, 1, N) for v in (p, th, push, mu, hold)]
        A = acc(acc0, *R, noise, *rep)
        acc_end = A[:, -1]
        x_end = acc_end[0:NX]
        cols = [k - 1 for k in self.check_steps[1:]]  # column j of A: the state x_{j+1}
        X_check = ca.horzcat(x0, A[0:NX, cols])
        dec = decoupling_function(self.tracker)
        D = ca.densify(dec.map(X_check.shape[1])(X_check))
        # The residuals of the final state too (the run checks see every state 0..N).
        m_end = acc_end[NX + 1 + NT :]
        v_end, t_end = self._validity(x_end), N * float(self.dt)
        val = []
        for i, name in enumerate(VALIDITY):
            a, b = m_end[_VAL0 + i], v_end[i]
            rule = METRICS[name][1]
            val.append(ca.fmin(a, b) if rule == "min" else ca.if_else((a < 0) * (b > 0), t_end, a))
        m_end = ca.vertcat(
            m_end[:_RES0],
            ca.fmax(m_end[_RES0 : _RES0 + 5], self._residual_norms(x_end)),
            m_end[_RES0 + 5 : _VAL0],
            *val,
        )
        xs = ca.SX.sym("x", NX)
        y = ca.Function("y_of_x", [xs], [self.tracker.output_fn(xs)[0]])
        return ca.Function(
            f"{self.name}_run",
            [x0, *R, noise, p, th, push, mu, hold],
            [x_end, m_end, y(x_end), D],
            ["x0", "R0", "R1", "R2", "noise", "params", "theta", "push", "mu_true", "hold"],
            ["x_end", "metrics", "y_end", "decoupling"],
        )

    @cached_property
    def trace_function(self) -> ca.Function:
        """As :attr:`run`, returning every step's accumulator ``[x; k; tau; metrics]``."""
        N = int(self.n_steps)
        ins = self.run.mx_in()
        init = ca.DM([v for v, _ in METRICS.values()])
        acc0 = ca.vertcat(ins[0], 0, ca.DM.zeros(self.ntau), init)
        acc = self.step.mapaccum(f"{self.name}_trace_steps", N, [0], [0])
        rep = [ca.repmat(v, 1, N) for v in ins[5:]]
        return ca.Function(f"{self.name}_trace", ins, [acc(acc0, *ins[1:5], *rep)])

    def trace(self, ctx, ri) -> dict[str, np.ndarray]:
        """One run's trajectory in the CasADi virtual machine (seconds; for inspection):
        ``t`` (N+1), ``x`` (N+1, nx) and the applied ``tau`` (N, ntau) at the step starts."""
        from casroll.sweep.sampling import measurement_noise

        args = [
            ri.x0,
            *ctx.R,
            measurement_noise(ri.noise_std, ri.noise_seed, ctx.n_steps),
            ctx.params,
            ri.theta,
            ri.push,
            ri.mu_true,
            float(ri.hold),
        ]
        A = np.array(self.trace_function(*args))
        NX, NT = self.nx, self.ntau
        X = np.vstack([ri.x0, A[0:NX].T])
        return {
            "t": np.arange(self.n_steps + 1) * self.dt,
            "x": X,
            "tau": A[NX + 1 : NX + 1 + NT].T,
        }

    @cached_property
    def _det_flip(self) -> ca.Function:
        """``(x, x_next) -> crossed``: 1 where a 6-joint URDF arm's ``det J`` has another sign
        at ``x_next`` than at ``x`` (a step across a singularity, as
        :meth:`casroll.arms.urdf.URDFArm.check_path` checks consecutive states); 0 for the
        other arms, whose branch is a function of the state (:func:`_branch_kept`)."""
        x, xn = ca.SX.sym("x", self.nx), ca.SX.sym("x_next", self.nx)
        Lx = self.tracker.system.layout.x
        out = ca.SX(0)
        for k, arm in enumerate(self.tracker.system.arms):
            if isinstance(arm, URDFArm) and arm.n == 6:
                b = Lx[f"arm{k + 1}"]
                d0, d1 = ca.det(arm.jacobian(x[b])), ca.det(arm.jacobian(xn[b]))
                out = ca.logic_or(out, ca.sign(d0) != ca.sign(d1))
        return ca.Function(f"{self.name}_det_flip", [x, xn], [out], ["x", "x_next"], ["crossed"])

    # ------------------------------------------------------------------ compiling
    def compile(self, cc: str | None = None) -> Path:
        """Generate C for :attr:`run`, compile it (cached by content); the library path."""
        return compile_function(self.run, cc)


def _peak_arm_inputs(Tau, tau, lam, Lam) -> list:
    """``(peak_arm_force, peak_arm_torque)`` of one step: for free effectors the norms of
    each effector's applied force [N] and torque [N m] (the larger of the two arms); for
    joint-space arms, which apply joint torques only, the larger contact force norm
    ``|(Fn, Ft)|`` of the two effectors on the object [N] and the largest ``|tau_i|`` of any
    joint [N m] (``casroll.show.arm_report.arm_summary``'s ``peak_abs_tau``)."""
    force, torque = [], []
    for k in (1, 2):
        if f"arm{k}_force" in Tau:
            force.append(ca.norm_2(tau[Tau[f"arm{k}_force"]]))
            torque.append(ca.norm_2(tau[Tau[f"arm{k}_torque"]]))
        else:
            f = ca.vertcat(lam[Lam[f"Fn{k}"]], lam[Lam[f"Ft{k}"]])
            force.append(ca.norm_2(f))
            torque.append(ca.mmax(ca.fabs(tau[Tau[f"arm{k}"]])))
    return [ca.fmax(force[0], force[1]), ca.fmax(torque[0], torque[1])]


def _branch_kept(arm, theta) -> list:
    """Per singularity measure of ``arm``: 1 where the state is on the arm's IK branch, 0
    where it left it (a :class:`~casroll.arms.joint.JointArm`'s ``sin theta3`` or ``sin
    theta5`` of the other sign: the step jumped across the elbow or wrist singularity, as
    :meth:`JointArm.check_path <casroll.arms.joint.JointArm.check_path>` sets the measure
    to 0 there); all 1 for other arms."""
    n = len(arm.singularity_measures(ca.SX.sym("th", arm.n))[1])
    if not isinstance(arm, JointArm):
        return [ca.SX(1)] * n
    s3, s5 = ca.sin(theta[2]), ca.sin(theta[4])
    elbow_off = s3 < 0 if arm.elbow_up else s3 > 0
    wrist_off = s5 > 0 if arm.wrist_flip else s5 < 0
    return [1 - elbow_off, 1 - wrist_off, ca.SX(1)]


def _joint_limit_margins(arm, theta) -> list:
    """The distance [rad] of each limited joint of ``arm`` to its nearer limit (negative
    past it: :meth:`URDFArm.check_path <casroll.arms.urdf.URDFArm.check_path>`'s joint-limit
    failure); none for arms without joint limits (free effectors, the PUMA)."""
    lo, hi = getattr(arm, "lower", None), getattr(arm, "upper", None)
    if lo is None or hi is None:
        return []
    out = []
    for j, (a, b) in enumerate(zip(np.asarray(lo, float), np.asarray(hi, float), strict=True)):
        if np.isfinite(a):
            out.append(theta[j] - float(a))
        if np.isfinite(b):
            out.append(float(b) - theta[j])
    return out


def compile_function(fn: ca.Function, cc: str | None = None) -> Path:
    """The shared library holding ``fn``: :func:`casroll.codegen.compile_functions` (the
    per-user cache, keyed by the serialized Function, versions, compiler and flags)."""
    from casroll.codegen import compile_functions

    lib = compile_functions([fn], fn.name(), cc=cc)
    if lib.cache_hit:
        log.info("compiled loop: cache hit %s", lib.library)
    else:
        log.info(
            "compiled the sweep's closed loop %s in %.1f s", fn.name(), sum(lib.timings.values())
        )
    return Path(lib.library)
