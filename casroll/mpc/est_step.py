"""Row (d)'s whole control period -- the model-error filter, the robust cone, the MPC QP and
the least squeeze -- as one casadi Function, and as one C function.

:class:`casroll.mpc.MpcController` with a
:class:`~casroll.estimator.model_error.ModelErrorEstimator` runs a period as (the Python
path, ``MpcController._python_period``):

1. the Kalman update with the measured velocities against the model's prediction from the
   last period, then the prediction
   (:meth:`~casroll.estimator.model_error.ModelErrorEstimator.observe`);
2. the force model at the measured state and the last torques: the offset ``Lam d_hat``
   and the covariance ``Sigma_lam`` of the predicted force's error
   (:meth:`~casroll.estimator.model_error.ModelErrorEstimator.force_model`), each force
   row tightened by ``k sigma_row``;
3. the QP with that offset and tightening (:meth:`casroll.mpc.qp.MpcQP.data`), solved;
4. the command realised through the affine maps with the least squeeze that keeps the
   first step's rows (:meth:`~casroll.mpc.qp.MpcQP.least_squeeze`; the QP's own squeeze
   when they cross);
5. the model's RK4 step from the measured state under those torques and its wrench
   Jacobian, for the next update
   (:meth:`~casroll.estimator.model_error.ModelErrorEstimator.after_command`).

:func:`estimated_step_function` is the same five in one MX graph::

    x, R, xi, s_ref, w_prev, lam_x_prev, lam_a_prev, warm, theta, mu,
    s, P, nu_pred, G, acc_cov, J_ls, tau_lin, floor2, f, q, x_noise, sigma, curv_cov
      -> the filter's update and prediction         ModelErrorEstimator.kalman_function
      -> the next update's pose-noise covariance    acc_cov_next (noise_cov_function)
      -> forces and Lam at (x, tau_lin)             offset, Sigma_lam, tightening
      -> QP data with the offset and tightening     casroll.mpc.step.qp_data_function
      -> the QP (conic, daqp), warm-started         kkt: the QP's KKT residual
      -> v, the least squeeze, tau                  s_used, lambda_pred, cone_ok
      -> the model's step at (x, tau)               nu_next, G_next (the next update's)

The update weighs the residual by ``acc_cov``, the pose noise's covariance in the
accelerations that the previous period computed (``acc_cov_next``: the linear term by
central differences at ``x_noise``, the previous period's measured state, and ``tau_lin``,
plus the held second-order term ``curv_cov``,
:attr:`~casroll.estimator.model_error.ModelErrorEstimator.noise_cov_function`). What is
held over ``refresh`` periods -- ``sigma``, ``curv_cov`` and the force Jacobian's
``J_ls`` (:meth:`~casroll.estimator.model_error.ModelErrorEstimator.noise_inputs`) --
stays outside: the largest part of the estimator's instructions, it is the estimator's
own compiled call when due. The filter's noise settings (``floor2``,
``f``, ``q``: :meth:`~casroll.estimator.model_error.ModelErrorEstimator.kalman_settings`)
are inputs, so one library serves every
:class:`~casroll.estimator.model_error.ModelErrorNoise`. The object's mass properties
``theta`` and the pyramid's ``mu`` are inputs as in :mod:`casroll.mpc.step` (one library for
every model mass); the mass estimate is read from the filter's state
(:meth:`~casroll.estimator.model_error.ModelErrorEstimator.mass`).

:class:`FastEstimatedStep` compiles it (:func:`casroll.codegen.cached_library`, daqp linked
statically as for the MPC step) and calls it through ``Function.buffer()``; a solution whose
KKT residual exceeds ``kkt_tol`` is redone cold, then the period falls back to the Python
path, from the same filter state (the outputs are copied into the estimator only on
success). Checked against the Python path to 1e-10 (``tests/test_est_step.py``).

The lean period (``lean=True``, the default) computes the same numbers from less work and
less code: the pose noise's secant only along the noisy coordinates the accelerations
depend on (:attr:`~casroll.estimator.model_error.ModelErrorEstimator.noise_cov_lean_function`:
20 evaluations of the right-hand side instead of 28; along the contacts' coordinates on
the effectors the central difference is an exact zero), the forces' wrench Jacobian
without the forces themselves
(:attr:`~casroll.estimator.model_error.ModelErrorEstimator.force_map_function`), the QP's
constraint matrix placed in the MX graph from the rows of one step
(``qp_data_function(a_blocks=True)``, :func:`casroll.mpc.step.assemble_a`: each entry the
SX data's one product, its constant zeros left out, 7,360 of 13,110 entries stored), and
the KKT residual's two products with it from those blocks (``_qp_products``) instead of
two transposed copies of the matrix and three products with it, and the pyramid's force
rows without their zeros, the tightening from the diagonal of ``Wl cov Wl'`` alone
(``lean_rows``). Its outputs equal the
former graph's (``lean=False``) bitwise on the recorded periods of a closed loop, but for
the KKT residual's own rounding (a check, not an output the loop uses);
``tests/test_est_step.py`` holds the two to each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.control.law import NY, Tracker
from casroll.model.system import NX
from casroll.mpc.qp import KKT_TOL, MpcQP, kkt_residual
from casroll.mpc.step import (
    _checked_mu,
    _checked_theta,
    _rows_of_mu,
    assemble_a,
    qp_data_function,
    solver_dependencies,
)
from casroll.sim.plants import N_THETA, N_WRENCH

__all__ = [
    "EST_STEP_INPUTS",
    "EST_STEP_OUTPUTS",
    "FastEstimatedStep",
    "compile_estimated_step",
    "estimated_step_function",
    "estimated_step_name",
]

#: Input names of :func:`estimated_step_function`, in order.
EST_STEP_INPUTS = (
    "x",
    "R",
    "xi",
    "s_ref",
    "w_prev",
    "lam_x_prev",
    "lam_a_prev",
    "warm",
    "theta",
    "mu",
    "s",
    "P",
    "nu_pred",
    "G",
    "acc_cov",
    "J_ls",
    "tau_lin",
    "floor2",
    "f",
    "q",
    "x_noise",
    "sigma",
    "curv_cov",
)
#: Output names of :func:`estimated_step_function`, in order.
EST_STEP_OUTPUTS = (
    "tau",
    "lambda_pred",
    "cone_ok",
    "v",
    "w",
    "lam_x",
    "lam_a",
    "kkt",
    "v_free0",
    "y",
    "s_next",
    "P_next",
    "nis",
    "d_post",
    "P_post",
    "force_offset",
    "lam_cov",
    "tightening",
    "squeeze",
    "nu_next",
    "G_next",
    "acc_cov_next",
)


def estimated_step_name(qp: MpcQP, solver: str | None = None) -> str:
    """The name of :func:`estimated_step_function`'s Function (and of its C function)."""
    return f"mpc_est_step_N{qp.N}_{solver or qp.solver}"


def _least_squeeze(qp: MpcQP, maps, v, offset, tight, Wl, ubf):
    """:meth:`casroll.mpc.qp.MpcQP.least_squeeze` in casadi operations: ``(s, ok)``."""
    lam_c, Lv, e_s, tau_c, Tv, t_s = maps
    tmax = ca.DM(np.array(qp.tau_max))
    lam0 = lam_c + Lv @ v + offset
    tau0 = tau_c + Tv @ v
    c0 = ca.vertcat(Wl @ lam0, tau0 / tmax, -tau0 / tmax)
    c = ca.vertcat(Wl @ e_s, t_s / tmax, -t_s / tmax)
    u = ca.vertcat(ca.DM(ubf) - tight, ca.DM.ones(24)) - c0
    tiny = 1e-12 * (1 + ca.mmax(ca.fabs(c)))
    neg, pos = c < -tiny, c > tiny
    lo = ca.if_else(neg, u / c, -ca.inf)
    hi = ca.if_else(pos, u / c, ca.inf)
    s_lo, s_hi = ca.mmax(lo), ca.mmin(hi)
    fixed_bad = ca.logic_and(ca.logic_not(ca.logic_or(neg, pos)), u < -1e-9)
    ok = ca.logic_and(s_lo <= s_hi, ca.logic_not(ca.mmax(fixed_bad)))
    return ca.if_else(s_lo > -ca.inf, s_lo, 0.0), ok


def _qp_products(qp: MpcQP, maps, Wl, w, lam_a):
    """``A w`` and ``A' lam_a`` of the QP's constraint matrix from the blocks it is made of
    (:func:`casroll.mpc.step.qp_data_function`: the rows of step ``i`` are ``[alpha_i0 Cv,
    ..., alpha_i(nb-1) Cv, cs at the step's squeeze, the slacks]`` with ``Cv = [Wl Lv; Di
    Tv; -Di Tv]``, ``cs = [Wl e_s; Di t_s; -Di t_s]``, ``Di = diag(1 / tau_max)``): a few
    products of the maps with 5 columns instead of two of the 230 x 57 matrix, for the KKT
    residual (:func:`casroll.mpc.qp.kkt_parts`; the same sums in another order: the
    residual to round-off)."""
    _, Lv, e_s, _, Tv, t_s = maps
    alpha = qp._sensitivity[qp.steps]
    nb, ns = qp.n_blocks, qp.n_steps
    nf = Wl.shape[0]
    Di = ca.DM(np.diag(1.0 / np.array(qp.tau_max)))
    blocks = [w[NY * b : NY * (b + 1)] for b in range(nb)]
    sq = w[NY * nb : NY * nb + ns].T
    slack_f, slack_t = w[NY * nb + ns], w[NY * nb + ns + 1]
    cols = []
    for i in range(ns):  # the commands step i sees
        terms = [ca.DM(alpha[i, b]) * blocks[b] for b in range(nb) if np.any(alpha[i, b])]
        cols.append(sum(terms[1:], terms[0]))
    U = ca.horzcat(*cols)
    F = Wl @ (Lv @ U + e_s @ sq) - slack_f
    Tq = Di @ (Tv @ U + t_s @ sq)
    Aw = ca.vec(ca.vertcat(F, Tq - slack_t, -Tq - slack_t))
    Lm = ca.reshape(lam_a, nf + 24, ns)
    Lf, Lt = Lm[:nf, :], Di @ (Lm[nf : nf + 12, :] - Lm[nf + 12 : nf + 24, :])
    Gc = Lv.T @ (Wl.T @ Lf) + Tv.T @ Lt  # Cv' lam of each step
    Atl = []
    for b in range(nb):
        terms = [ca.DM(alpha[i, b]) * Gc[:, i] for i in range(ns) if np.any(alpha[i, b])]
        Atl.append(sum(terms[1:], terms[0]) if terms else ca.MX.zeros(NY))
    Atl.append((e_s.T @ (Wl.T @ Lf) + t_s.T @ Lt).T)
    Atl += [-ca.sum1(ca.vec(Lf)), -ca.sum1(ca.vec(Lm[nf : nf + 24, :]))]
    return Aw, ca.vertcat(*Atl)


def estimated_step_function(
    qp: MpcQP,
    tracker: Tracker,
    estimator,
    confidence: float,
    solver: str | None = None,
    lean: bool = True,
    lean_rows: bool = True,
) -> ca.Function:
    """Row (d)'s whole period (module docstring) as one MX Function; ``estimator`` the
    :class:`~casroll.estimator.model_error.ModelErrorEstimator` of ``tracker``'s model,
    ``confidence`` the ``k`` of the robust cone, ``solver`` (default ``qp.solver``) the
    conic plugin inside.

    ``lean`` (default): the same numbers from less work and less code (module docstring,
    "the lean period"); ``lean=False`` the former graph, kept as the reference the lean
    one is checked against (equal bitwise in CasADi's virtual machine,
    ``tests/test_est_step.py``) and as the "before" of ``benchmarks/bench_mpc_est.py``.
    ``lean_rows`` (default, with ``lean``): the pyramid's force rows ``Wl`` without the
    entries that are zero at every ``mu`` (58 of 176 stored), for the tightening, the least
    squeeze and the KKT residual's products, and the tightening's row variances as the
    diagonal of ``Wl cov Wl'`` alone (each row's sum over the same products in the same
    order, less exact zeros: bitwise the full product's diagonal); ``False``: the dense
    ``Wl`` and the full 22 x 22 product (the first lean period, kept for the benchmark)."""
    solver = solver or qp.solver
    if not (math.isfinite(confidence) and confidence >= 0):
        raise ValueError(f"confidence must be finite and >= 0, got {confidence!r}")
    L = tracker.system.layout
    nv, nc = L.x.size_of("nu"), len(estimator._cols)
    sym = ca.MX.sym
    x, R, xi = sym("x", NX), sym("R", 3 * NY, qp.N), sym("xi", NY)
    s_ref, warm = sym("s_ref"), sym("warm")
    w_prev, lx_prev = sym("w_prev", qp.n_var), sym("lam_x_prev", qp.n_var)
    la_prev = sym("lam_a_prev", qp.n_con)
    theta, mu = sym("theta", N_THETA), sym("mu")
    ns = 2 * N_WRENCH
    s, P = sym("s", ns), sym("P", ns, ns)
    nu_pred, G, C = sym("nu_pred", nv), sym("G", nv, N_WRENCH), sym("acc_cov", nv, nv)
    Jls, tau_lin = sym("J_ls", 8, nc), sym("tau_lin", L.ntau)
    fl2, fd, qd = sym("floor2", nv), sym("f", ns), sym("q", ns)
    x_n, sd, cc = sym("x_noise", NX), sym("sigma", nc), sym("curv_cov", nv, nv)
    # the filter and the model's step as MX graphs (loops, the RK4 stage's code once): a
    # third of the library's code of their inlined SX, the period's C evicted less
    _, forces_fn, _ = estimator.sx_functions
    step_fn = estimator.step_function(ca.MX)
    # 1. the filter
    kf = estimator.kalman_function(ca.MX)
    s1, P1, nis, d_post, P_post = kf(s, P, x[L.x["nu"]], nu_pred, G, C, fl2, fd, qd)
    # the next update's pose-noise covariance, at the previous period's measured state
    noise_cov = estimator.noise_cov_lean_function if lean else estimator.noise_cov_function
    C_next = noise_cov(x_n, tau_lin, theta, sd, cc)
    T = ca.DM(np.hstack([np.eye(N_WRENCH), np.eye(N_WRENCH)]))
    d_hat, P_d = T @ s1, T @ P1 @ T.T
    # 2. the force model and the robust cone
    if lean:
        Lam = estimator.force_map_function(x, tau_lin, theta)
    else:
        _, Lam = forces_fn(x, tau_lin, theta)
    offset = Lam @ d_hat
    cov = Lam @ P_d @ Lam.T + Jls @ Jls.T
    data = qp_data_function(qp, tracker, parametric=True, estimated=True, a_blocks=lean)
    # the force rows of the pyramid of mu, as in the data; lean_rows: without the entries
    # zero at every mu, and the tightening from the diagonal of Wl cov Wl' alone (both the
    # same sums in the same order, less the exact zeros)
    lean_rows = lean and lean_rows
    Wl, _ = _rows_of_mu(qp, mu, sparse=lean_rows)
    var_rows = ca.sum2((Wl @ cov) * Wl) if lean_rows else ca.diag(Wl @ cov @ Wl.T)
    tight = confidence * ca.sqrt(ca.fmax(var_rows, 0))
    # 3. the QP
    if lean:  # the constraint matrix from its blocks, in MX (its zeros not stored)
        g, Cv, cs, lba, uba, vf0, y, _, *rest = data(x, R, xi, s_ref, theta, mu, offset, tight)
        A = assemble_a(qp, Cv, cs)
        a_sparsity = A.sparsity()
    else:
        g, A, lba, uba, vf0, y, _, *rest = data(x, R, xi, s_ref, theta, mu, offset, tight)
        a_sparsity = None
    maps = rest[:6]
    H = ca.DM(ca.Sparsity.diag(qp.n_var), np.asarray(qp._H, float))  # diagonal: no dense copy
    lbx = np.full(qp.n_var, -np.inf)
    lbx[-2:] = 0.0
    ubx = np.full(qp.n_var, np.inf)
    ix, ia = qp.shift_indices
    S = qp._conic(solver, qp.solver_options if solver == qp.solver else {}, a_sparsity)
    sol = S(
        h=H,
        g=g,
        a=A,
        lba=lba,
        uba=uba,
        lbx=ca.DM(lbx),
        ubx=ca.DM(ubx),
        x0=warm * w_prev[ix.tolist()],
        lam_x0=warm * lx_prev[ix.tolist()],
        lam_a0=warm * la_prev[ia.tolist()],
    )
    w, lam_x, lam_a = sol["x"], sol["lam_x"], sol["lam_a"]
    # lean: the KKT residual's products with A from its blocks (A itself only to the solver)
    products = _qp_products(qp, maps, Wl, w, lam_a) if lean and qp.v_max is None else lean
    kkt = kkt_residual(H, g, A, lba, uba, ca.DM(lbx), ca.DM(ubx), w, lam_x, lam_a, products)
    # 4. the command, the least squeeze, the torques
    v = vf0 + w[:NY]
    _, ubf = qp.force_rows
    s_least, ok = _least_squeeze(qp, maps, v, offset, tight, Wl, ubf)
    s_used = ca.if_else(ok, s_least, w[NY * qp.n_blocks])
    lam_c, Lv, e_s, tau_c, Tv, t_s = maps
    tau = tau_c + Tv @ v + s_used * t_s
    lam_pred = lam_c + Lv @ v + s_used * e_s + offset
    # 5. the model's step for the next update
    nu_next, G_next = step_fn(x, tau, theta)
    ins = [x, R, xi, s_ref, w_prev, lx_prev, la_prev, warm, theta, mu]
    ins += [s, P, nu_pred, G, C, Jls, tau_lin, fl2, fd, qd, x_n, sd, cc]
    outs = [tau, lam_pred, ok, v, w, lam_x, lam_a, kkt, vf0, y]
    outs += [s1, P1, nis, d_post, P_post, offset, cov, tight, s_used, nu_next, G_next, C_next]
    return ca.Function(
        estimated_step_name(qp, solver), ins, outs, list(EST_STEP_INPUTS), list(EST_STEP_OUTPUTS)
    )


def compile_estimated_step(
    qp: MpcQP,
    tracker: Tracker,
    estimator,
    confidence: float,
    solver: str | None = None,
    lean: bool = True,
    lean_rows: bool = True,
):
    """The (d) period's library (:func:`casroll.codegen.cached_library`, cached by content;
    daqp linked statically from the per-user copy of CasADi's files, as
    :func:`casroll.mpc.step.compile_step`; ``lean`` and ``lean_rows`` as
    :func:`estimated_step_function`).
    Returns the ``CompiledLibrary`` and the Function."""
    from casroll.codegen import cached_library
    from casroll.mpc.step import step_key

    solver = solver or qp.solver
    F = estimated_step_function(qp, tracker, estimator, confidence, solver, lean, lean_rows)
    deps = solver_dependencies(solver)
    lib = cached_library(
        f"mpc_est_step_{solver}",
        step_key(F, solver, deps),
        lambda: {"functions": [F]},
        flags=deps.flags,
        definition={"link": deps.link},
        cold_message=(
            f"compiling the estimated MPC period of {F.name()} (first use of this MPC "
            f"structure; minutes on a 2-core machine; cached)"
        ),
    )
    return lib, F


@dataclass(eq=False)
class FastEstimatedStep:
    """The compiled (d) period through ``Function.buffer()`` (module docstring); the QP's
    previous solution is kept in its own input buffers, the filter's state is the
    estimator's (copied in before a call, out after a call whose QP passed the check).

    ``compiled=False`` runs the same Function in CasADi's virtual machine (the tests);
    ``lean=False`` the former graph, ``lean_rows=False`` the first lean period's dense
    force rows and full ``Wl cov Wl'`` (:func:`estimated_step_function`)."""

    qp: MpcQP
    tracker: Tracker
    estimator: object
    confidence: float = 2.0
    compiled: bool = True
    kkt_tol: float = KKT_TOL
    library: object = field(default=None, repr=False)
    theta: np.ndarray | None = None
    mu: float | None = None
    lean: bool = True
    lean_rows: bool = True

    def __post_init__(self) -> None:
        th = self.estimator.theta_model if self.theta is None else self.theta
        self.theta = _checked_theta(th)
        self.mu = _checked_mu(self.qp.mu if self.mu is None else self.mu)
        self.c_calls = 0  # C calls made (a cold retry is a second)

    @cached_property
    def function(self) -> ca.Function:
        args = (self.qp, self.tracker, self.estimator, self.confidence, None, self.lean)
        args += (self.lean_rows,)
        if self.compiled:
            lib, _ = compile_estimated_step(*args)
            self.library = lib
            return lib.external(estimated_step_name(self.qp))
        return estimated_step_function(*args)

    @cached_property
    def _buf(self):
        F = self.function
        buf, trigger = F.buffer()
        ins = [np.zeros(F.nnz_in(i)) for i in range(F.n_in())]
        outs = [np.zeros(F.nnz_out(i)) for i in range(F.n_out())]
        for i, a in enumerate(ins):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(outs):
            buf.set_res(i, memoryview(a))
        names = dict(zip(EST_STEP_INPUTS, ins, strict=True))
        names.update(zip(EST_STEP_OUTPUTS, outs, strict=True))
        names["theta"][:] = self.theta
        names["mu"][:] = self.mu
        names["floor2"][:], names["f"][:], names["q"][:] = self.estimator.kalman_settings()
        return buf, trigger, names

    def reset(self) -> None:
        _, _, b = self._buf
        b["warm"][0] = 0.0
        b["s_ref"][0] = 0.0

    def __call__(self, x, R, xi, s_ref: float, tau_lin, inputs) -> dict:
        """One period from the estimator's state (its pending prediction must exist: the
        first period runs on the Python path). ``inputs``: this period's noise inputs
        (:meth:`~casroll.estimator.model_error.ModelErrorEstimator.noise_inputs` at
        ``tau_lin``). Returns the outputs (views of the buffers)
        plus ``ok`` and ``retried`` as :class:`casroll.mpc.step.FastStep`; on success the
        estimator's state is advanced as
        :meth:`~casroll.estimator.model_error.ModelErrorEstimator.observe` and
        :meth:`~casroll.estimator.model_error.ModelErrorEstimator.after_command` would
        have."""
        est = self.estimator
        nu_pred, G, C = est._pending
        x_n, _, sd, cc, Jls = inputs
        _, trigger, b = self._buf
        b["x"][:] = x
        b["R"][:] = np.ravel(R, order="F")
        b["xi"][:] = xi
        b["s_ref"][0] = s_ref
        b["s"][:] = est.s
        b["P"][:] = np.ravel(est.P, order="F")
        b["nu_pred"][:] = nu_pred
        b["G"][:] = np.ravel(G, order="F")
        b["acc_cov"][:] = np.ravel(C, order="F")
        b["J_ls"][:] = np.ravel(Jls, order="F")
        b["tau_lin"][:] = tau_lin
        b["x_noise"][:] = x_n
        b["sigma"][:] = sd
        b["curv_cov"][:] = np.ravel(cc, order="F")
        trigger()
        self.c_calls += 1
        ok = self._accept(b)
        retried = False
        if not ok and b["warm"][0] > 0:  # a warm start can mislead daqp: once more, cold
            b["warm"][0] = 0.0
            trigger()
            self.c_calls += 1
            ok, retried = self._accept(b), True
        if ok:
            b["w_prev"][:] = b["w"]
            b["lam_x_prev"][:] = b["lam_x"]
            b["lam_a_prev"][:] = b["lam_a"]
            b["warm"][0] = 1.0
            ns = 2 * N_WRENCH
            est.s = b["s_next"].copy()
            est.P = b["P_next"].reshape(ns, ns, order="F").copy()
            est.posterior = (b["d_post"].copy(), b["P_post"].reshape(6, 6, order="F").copy())
            est.nis.append(float(b["nis"][0]))
            est.updates += 1
            nv = b["nu_next"].size
            C_next = b["acc_cov_next"].reshape(nv, nv, order="F").copy()
            est._noise_terms = (C_next, Jls)
            est._pending = (
                b["nu_next"].copy(),
                b["G_next"].reshape(nv, N_WRENCH, order="F").copy(),
                C_next,
            )
        else:
            b["warm"][0] = 0.0
        return {**b, "ok": ok, "retried": retried}

    def _accept(self, b) -> bool:
        kkt = float(b["kkt"][0])
        return math.isfinite(kkt) and kkt <= self.kkt_tol and bool(np.isfinite(b["w"]).all())
