"""The force-aware MPC for K >= 3 contacts (a :class:`~casroll.model.multi.MultiContactSystem`
under its law, :class:`~casroll.control.multi_law.MultiTracker`).

The two-contact MPC (:mod:`casroll.mpc.qp`, :mod:`casroll.mpc.step`) carried over. Under the
K-contact law the outputs obey ``y'' = v``; at a state ``x`` the law's contact forces and
inputs are affine in the commanded ``v`` and in the weights ``w`` of the moment-free
internal forces (the pairwise squeezes ``E``, ``3K - 6`` directions for contacts not on a
line; :class:`~casroll.control.multi_law.MultiTracker`'s step 2)::

    lambda(v, w) = lam_c + Lv v + E w        tau(v, w) = tau_c + Tv v + T w

:func:`multi_affine_maps` is the named Function ``x -> (lam_c, Lv, E, tau_c, Tv, T)``,
the Jacobians of the law's own SX in ``yd''`` at ``Kp = Kd = 0`` (exact: affine).

Each period two small QPs (:class:`MultiMpcQP`):

1. **The horizon QP** over ``N`` steps of ``h`` of output double integrators with the
   integral of the tracking error (as :class:`casroll.mpc.qp.MpcQP`): commands ``v_k =
   v_pd,k + delta_k`` (the law's outer loop along the prediction plus blocked corrections
   ``delta``), internal-force weights ``w_k`` per constrained step (the first step of each
   block), every contact's normal force ``fn_j >= fn_min`` and its inscribed friction
   pyramid with a margin ``c_m Fx_j + s_m Fy_j <= mu_j cos(pi/M) fn_j - margin``, the input
   bounds ``|tau_i| <= tau_max_i``; force and input rows softened by two slacks with the
   exact penalty ``rho (sigma_f + sigma_t) + sigma_f^2 + sigma_t^2``. Cost: ``sum_b L_b
   |delta_b|^2 + eps_w sum_k |w_k - w_ref|^2`` (``w_ref`` the last period's weights):
   without a binding constraint beyond the internal forces' own the optimum is ``delta =
   0``, the law's command.
2. **The internal forces** at the first command ``v_0``: the least contact forces
   ``|lambda|^2`` over ``w`` with the same rows at step 0 (the K-contact law's squeeze QP
   with the margin in newtons and the input bounds), softened the same way -- when the
   horizon QP is feasible this one is too (its step-0 rows are the same), and the forces
   are the least internal force inside every design cone with the margin.

The period's inputs are ``tau = tau_c + Tv v_0 + T w_0`` (the law's own maps). Both QPs go
through CasADi's ``conic`` with daqp (or qrqp), which generate C: :meth:`MultiMpcQP.step`
is the whole period as one MX Function (maps, output, data, both solves and their KKT
residuals, :func:`casroll.mpc.qp.kkt_residual`), compiled with daqp's static library
(:func:`casroll.mpc.step.solver_dependencies`) by :class:`MultiMpcController`.

The controllers (:class:`MultiLawController`: the plain K-contact law, sampled, with an
optional :class:`MultiIntegralAction`; :class:`MultiMpcController`) are called once per
control period with the time and the measured state, as the two-contact ones are, and
return a :class:`casroll.mpc.control.Command`.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.control.multi_law import MultiTracker
from casroll.model.multi import lambda_vector
from casroll.mpc.control import Command
from casroll.mpc.plant import compiled_or_vm
from casroll.mpc.qp import KKT_TOL, QP_SOLVERS, default_blocks, kkt_residual

__all__ = [
    "MULTI_MAP_OUTPUTS",
    "MultiIntegralAction",
    "MultiLawController",
    "MultiMpcController",
    "MultiMpcQP",
    "multi_affine_maps",
]

log = logging.getLogger(__name__)

#: Output names of :func:`multi_affine_maps` (in order).
MULTI_MAP_OUTPUTS = ("lam_c", "Lv", "E", "tau_c", "Tv", "T")

#: conic plugins whose solve CasADi generates C for (the compiled period).
C_SOLVERS = ("daqp", "qrqp")

#: Options beyond :data:`casroll.mpc.qp.QP_SOLVERS`: daqp's default primal tolerance left
#: rows of the horizon QP violated by up to 7e-4 (its KKT check then sent a quarter of the
#: periods of the robustness scenario to qpOASES); at 1e-10 none were.
_EXTRA = {"daqp": {"daqp": {"primal_tol": 1e-10}}}


def _check_tracker(tracker, who: str) -> None:
    if not isinstance(tracker, MultiTracker):
        raise TypeError(f"{who}: tracker must be a MultiTracker, got {type(tracker).__name__}")
    if tracker.K < 3:
        raise ValueError(
            f"{who}: the K-contact MPC needs K >= 3 contacts, got K = {tracker.K} (two "
            "contacts: casroll.mpc.MpcController on the two-contact system)"
        )


def multi_affine_maps(tracker: MultiTracker) -> ca.Function:
    """``x -> (lam_c[4K], Lv[4K x ny], E[4K x nw], tau_c[ntau], Tv[ntau x ny], T[ntau x
    nw])`` (module docstring; ``nw = K (K - 1) / 2`` pairwise squeezes), named
    ``<system>_out<output>_multi_maps``. ``K >= 3``."""
    _check_tracker(tracker, "multi_affine_maps")
    T = tracker.terms
    x, yd, yd1, yd2, p = T.ins
    P = tracker.params_vector
    p0 = ca.SX.zeros(P.size)  # Kp = Kd = 0: v = yd''; fn_min and mu do not enter the maps
    tau_p = tracker._arm_tau(T.a + T.A.T @ T.lam_p)
    Tw = tracker._arm_tau(T.A.T @ T.E)
    lam_a = ca.substitute(T.lam_p, p, p0)
    tau_a = ca.substitute(tau_p, p, p0)
    E = ca.substitute(T.E, p, p0)
    Tw = ca.substitute(Tw, p, p0)
    for name, e in (("lambda", lam_a), ("tau", tau_a), ("E", E), ("T", Tw)):
        if ca.depends_on(e, ca.vertcat(yd, yd1)):  # pragma: no cover - a law change
            raise RuntimeError(f"multi_affine_maps: {name} depends on yd, yd' at Kp = Kd = 0")
    for name, e in (("E", E), ("T", Tw)):
        if ca.depends_on(e, yd2):  # pragma: no cover - a law change
            raise RuntimeError(f"multi_affine_maps: {name} depends on the command")
    Lv, Tv = ca.jacobian(lam_a, yd2), ca.jacobian(tau_a, yd2)
    zero = ca.DM.zeros(tracker.ny)
    lam_c = ca.substitute(lam_a, yd2, zero)
    tau_c = ca.substitute(tau_a, yd2, zero)
    outs = ca.cse([lam_c, Lv, E, tau_c, Tv, Tw])
    return ca.Function(tracker._name("multi_maps"), [x], outs, ["x"], list(MULTI_MAP_OUTPUTS))


def _vec(value, n: int, name: str, positive: bool = False) -> np.ndarray:
    try:
        a = np.broadcast_to(np.asarray(value, float), (n,)).copy()
    except (TypeError, ValueError):
        raise ValueError(
            f"MultiMpcQP: {name} must be a number or {n} numbers, got {value!r}"
        ) from None
    if not np.all(np.isfinite(a)) or np.any(a < 0) or (positive and np.any(a <= 0)):
        sign = "> 0" if positive else ">= 0"
        raise ValueError(f"MultiMpcQP: {name} must be finite and {sign}, got {a.tolist()}")
    return a


@dataclass(frozen=True, eq=False)
class MultiMpcQP:
    """The two QPs of one K-contact MPC configuration (module docstring).

    Parameters
    ----------
    tracker : MultiTracker
        The model and its output (``K >= 3``); its maps are the prediction's forces.
    N, h : int, float
        Horizon steps and step [s].
    kp, kd, ki : float or (ny,)
        The law's outer-loop gains and the integral gain (0: no integral action).
    mu : float or (K,)
        The design friction coefficient of each contact's pyramid.
    fn_min : float
        Least normal force [N].
    margin : float
        Margin inside each pyramid face [N].
    tau_max : float or (ntau,)
        Input bounds (forces [N], torques [N m] of free effectors; joint torques of arms).
    facets : int
        Faces ``M`` of the inscribed pyramid (>= 3).
    blocks : tuple of int, optional
        Lengths of the correction blocks (sum ``N``, the first 1; default
        :func:`casroll.mpc.qp.default_blocks`).
    rho : float
        Exact-penalty weight of the slacks.
    eps_w : float
        Weight of ``|w_k - w_ref|^2`` in the horizon QP [1/N^2] (strict convexity).
    solver : str
        ``"daqp"`` or ``"qrqp"`` (they generate C), or another plugin of
        :data:`casroll.mpc.qp.QP_SOLVERS` for the Python path alone.
    """

    tracker: MultiTracker
    N: int = 10
    h: float = 0.01
    kp: object = 100.0
    kd: object = 20.0
    ki: object = 0.0
    mu: object = 0.5
    fn_min: float = 0.5
    margin: float = 0.1
    tau_max: object = 50.0
    facets: int = 8
    blocks: tuple | None = None
    rho: float = 1e5
    eps_w: float = 1e-6
    solver: str = "daqp"

    def __post_init__(self) -> None:
        _check_tracker(self.tracker, "MultiMpcQP")
        for name in ("N", "facets"):
            v = getattr(self, name)
            lo = 3 if name == "facets" else 1
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"MultiMpcQP: {name} must be an integer >= {lo}, got {v!r}")
        for name in ("h", "rho", "eps_w"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"MultiMpcQP: {name} must be a finite number > 0, got {v!r}")
        for name in ("fn_min", "margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"MultiMpcQP: {name} must be a finite number >= 0 [N], got {v!r}")
        ny, K, ntau = self.ny, self.K, self.ntau
        object.__setattr__(self, "kp", _vec(self.kp, ny, "kp"))
        object.__setattr__(self, "kd", _vec(self.kd, ny, "kd"))
        object.__setattr__(self, "ki", _vec(self.ki, ny, "ki"))
        object.__setattr__(self, "mu", _vec(self.mu, K, "mu", positive=True))
        object.__setattr__(self, "tau_max", _vec(self.tau_max, ntau, "tau_max", positive=True))
        blocks = default_blocks(self.N) if self.blocks is None else tuple(self.blocks)
        if (
            not blocks
            or sum(blocks) != self.N
            or blocks[0] != 1
            or any((not isinstance(b, (int, np.integer))) or b < 1 for b in blocks)
        ):
            raise ValueError(
                f"MultiMpcQP: blocks must be positive integers summing to N = {self.N} with "
                f"the first 1, got {blocks}"
            )
        object.__setattr__(self, "blocks", blocks)
        if self.solver not in QP_SOLVERS:
            raise ValueError(
                f"MultiMpcQP: solver must be one of {tuple(QP_SOLVERS)}, got {self.solver!r}"
            )

    # ------------------------------------------------------------------ sizes
    @property
    def K(self) -> int:
        return self.tracker.K

    @property
    def ny(self) -> int:
        return self.tracker.ny

    @property
    def ntau(self) -> int:
        return self.tracker.system.layout.ntau

    @property
    def nw(self) -> int:
        """Internal-force weights per step (the pairwise squeezes)."""
        return len(self.tracker.pairs)

    @property
    def n_blocks(self) -> int:
        return len(self.blocks)

    @cached_property
    def steps(self) -> np.ndarray:
        """The constrained steps: the first of each block."""
        return np.cumsum((0,) + self.blocks[:-1])

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    @property
    def n_var(self) -> int:
        return self.ny * self.n_blocks + self.nw * self.n_steps + 2

    @cached_property
    def force_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Wl, ub)``: the rows ``Wl lambda <= ub`` of one step -- per contact its pyramid
        faces (with the margin), then ``Fz <= -fn_min``."""
        K, nf = self.K, self.facets
        lam_v = lambda_vector(K)
        kf = math.cos(math.pi / nf)
        rows, ub = [], []
        for k in range(K):
            ft = lam_v[f"Ft{k + 1}"]
            iz = lam_v.index(f"F{k + 1}z")
            for m in range(nf):
                th = 2 * math.pi * m / nf  # the law's faces (MultiTracker._qp_data)
                r = np.zeros(4 * K)
                r[ft.start] = math.cos(th)
                r[ft.start + 1] = math.sin(th)
                r[iz] = kf * self.mu[k]
                rows.append(r)
                ub.append(-self.margin)
            r = np.zeros(4 * K)
            r[iz] = 1.0
            rows.append(r)
            ub.append(-self.fn_min)
        return np.array(rows), np.array(ub)

    @property
    def n_force_rows(self) -> int:
        return self.force_rows[0].shape[0]

    @property
    def rows_per_step(self) -> int:
        return self.n_force_rows + 2 * self.ntau

    @property
    def n_con(self) -> int:
        return self.n_steps * self.rows_per_step

    @cached_property
    def sensitivity(self) -> np.ndarray:
        """``alpha[k, b]`` (N, n_blocks, ny): ``d v_k / d delta_b`` along the prediction
        (the outputs decoupled; as in :class:`casroll.mpc.qp.MpcQP`)."""
        N, h, ny = self.N, self.h, self.ny
        alpha = np.zeros((N, self.n_blocks, ny))
        for b, (s0, L) in enumerate(zip(self.steps, self.blocks, strict=True)):
            y = y1 = xi = np.zeros(ny)
            for k in range(N):
                d = 1.0 if s0 <= k < s0 + L else 0.0
                v = -self.kd * y1 - self.kp * y + self.ki * xi + d
                alpha[k, b] = v
                xi = xi - h * y
                y, y1 = y + h * y1 + 0.5 * h * h * v, y1 + h * v
        return alpha

    @cached_property
    def hessian_diag(self) -> np.ndarray:
        """The horizon QP's (diagonal) Hessian."""
        return np.concatenate(
            [
                np.repeat(2.0 * np.array(self.blocks, float), self.ny),
                np.full(self.nw * self.n_steps, 2.0 * self.eps_w),
                [2.0, 2.0],
            ]
        )

    # ------------------------------------------------------------------ symbolic data
    def _free_response(self, y, y1, xi, R):
        """``v_free`` (ny x N, SX): the law's commands along the prediction at delta = 0."""
        ny, h = self.ny, self.h
        kp, kd, ki = (ca.DM(g) for g in (self.kp, self.kd, self.ki))
        cols = []
        for k in range(self.N):
            r, r1, r2 = R[:ny, k], R[ny : 2 * ny, k], R[2 * ny :, k]
            v = r2 + kd * (r1 - y1) + kp * (r - y) + ki * xi
            cols.append(v)
            xi = xi + h * (r - y)
            y, y1 = y + h * y1 + 0.5 * h * h * v, y1 + h * v
        return ca.horzcat(*cols)

    def _rows(self, lam_c, Lv, E, tau_c, Tv, Tw):
        """``(Cv, Cw, c0, ub)`` of one step: rows ``Cv v + Cw w + c0 <= ub + slack``."""
        Wl, ubf = (ca.DM(a) for a in self.force_rows)
        tmax = ca.DM(self.tau_max)
        Cv = ca.vertcat(Wl @ Lv, Tv / tmax, -Tv / tmax)
        Cw = ca.vertcat(Wl @ E, Tw / tmax, -Tw / tmax)
        c0 = ca.vertcat(Wl @ lam_c, tau_c / tmax, -tau_c / tmax)
        ub = ca.vertcat(ubf, ca.DM.ones(2 * self.ntau))
        return Cv, Cw, c0, ub

    @cached_property
    def data_function(self) -> ca.Function:
        """``(x, R, xi, w_ref) -> (g, A, uba, v_free0, y, ydot, lam_c, Lv, E, tau_c, Tv, T)``
        (SX): the horizon QP's data at the measured state ``x``, the reference ``R``
        (``3 ny x N``: ``[r; r'; r'']`` at the step times), the integral ``xi`` and the last
        weights ``w_ref``; the maps and the output with them."""
        tr = self.tracker
        nx, ny, nw = tr.system.layout.nx, self.ny, self.nw
        x = ca.SX.sym("x", nx)
        R = ca.SX.sym("R", 3 * ny, self.N)
        xi = ca.SX.sym("xi", ny)
        w_ref = ca.SX.sym("w_ref", nw)
        maps = multi_affine_maps(tr)(x)
        y, y1 = tr.output_fn(x)
        Cv, Cw, c0, ub = self._rows(*maps)
        vfree = self._free_response(y, y1, xi, R)
        nb, ns, nr = self.n_blocks, self.n_steps, self.rows_per_step
        nf = self.n_force_rows
        alpha = self.sensitivity
        rows, uba = [], []
        for i, k in enumerate(self.steps):
            blk = [Cv @ ca.diag(ca.DM(alpha[k, b])) for b in range(nb)]
            wcols = [Cw if j == i else ca.SX(nr, nw) for j in range(ns)]
            sl = ca.vertcat(
                ca.horzcat(-ca.DM.ones(nf, 1), ca.DM.zeros(nf, 1)),
                ca.horzcat(ca.DM.zeros(nr - nf, 1), -ca.DM.ones(nr - nf, 1)),
            )
            rows.append(ca.horzcat(*blk, *wcols, sl))
            uba.append(ub - c0 - Cv @ vfree[:, k])
        g = ca.vertcat(
            ca.DM.zeros(ny * nb),
            ca.repmat(-2.0 * self.eps_w * w_ref, ns, 1),
            ca.DM([self.rho, self.rho]),
        )
        outs = [g, ca.vertcat(*rows), ca.vertcat(*uba), vfree[:, 0], y, y1, *maps]
        return ca.Function(
            tr._name("multi_mpc_data"),
            [x, R, xi, w_ref],
            outs,
            ["x", "R", "xi", "w_ref"],
            ["g", "a", "uba", "v_free0", "y", "ydot", *MULTI_MAP_OUTPUTS],
        )

    @cached_property
    def force_function(self) -> ca.Function:
        """``(lam_c, Lv, E, tau_c, Tv, T, v) -> (H, g, A, uba)`` (SX): the internal-force QP
        at the command ``v`` over ``[w (nw), sigma_f, sigma_t]``: least ``|lambda|^2`` with
        the step's rows."""
        ny, nw, K, ntau = self.ny, self.nw, self.K, self.ntau
        sym = ca.SX.sym
        lam_c, Lv, E = sym("lam_c", 4 * K), sym("Lv", 4 * K, ny), sym("E", 4 * K, nw)
        tau_c, Tv, Tw = sym("tau_c", ntau), sym("Tv", ntau, ny), sym("T", ntau, nw)
        v = sym("v", ny)
        Cv, Cw, c0, ub = self._rows(lam_c, Lv, E, tau_c, Tv, Tw)
        nf, nr = self.n_force_rows, self.rows_per_step
        lam0 = lam_c + Lv @ v
        H = ca.diagcat(2.0 * (E.T @ E) + 2e-9 * ca.SX.eye(nw), 2.0 * ca.SX.eye(2))
        g = ca.vertcat(2.0 * E.T @ lam0, ca.DM([self.rho, self.rho]))
        sl = ca.vertcat(
            ca.horzcat(-ca.DM.ones(nf, 1), ca.DM.zeros(nf, 1)),
            ca.horzcat(ca.DM.zeros(nr - nf, 1), -ca.DM.ones(nr - nf, 1)),
        )
        A = ca.horzcat(Cw, sl)
        uba = ub - c0 - Cv @ v
        return ca.Function(
            self.tracker._name("multi_mpc_forces"),
            [lam_c, Lv, E, tau_c, Tv, Tw, v],
            [H, g, A, uba],
            [*MULTI_MAP_OUTPUTS, "v"],
            ["H", "g", "a", "uba"],
        )

    # ------------------------------------------------------------------ solvers
    def conic(self, which: str, solver: str | None = None) -> ca.Function:
        """The ``conic`` solver of the horizon QP (``which = "horizon"``) or the
        internal-force QP (``"forces"``), built quietly (qpOASES prints a banner)."""
        solver = self.solver if solver is None else solver
        if which == "horizon":
            sp = {"h": ca.Sparsity.diag(self.n_var), "a": ca.Sparsity.dense(self.n_con, self.n_var)}
        else:
            n = self.nw + 2
            sp = {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(self.rows_per_step, n)}
        opts = {"error_on_fail": False, **QP_SOLVERS[solver], **_EXTRA.get(solver, {})}
        with contextlib.redirect_stdout(io.StringIO()):
            return ca.conic(f"multi_mpc_{which}_{solver}", solver, sp, opts)

    @cached_property
    def step(self) -> ca.Function:
        """The whole period as one MX Function ``(x, R, xi, w_ref) -> (tau, lambda, v, w,
        slack, kkt, y, binding)``: the horizon QP's data and solve, the command ``v =
        v_free0 + delta_0``, the internal-force QP at it, ``tau = tau_c + Tv v + T w``,
        ``lambda`` the maps' forces, ``slack`` the four slacks (horizon force and input,
        internal-force QP force and input), ``kkt`` both QPs' KKT residuals
        (:func:`casroll.mpc.qp.kkt_residual`; a ``conic`` inside a graph reports no
        status), ``binding`` ``|delta_0|`` (the QP changed the law's command)."""
        tr = self.tracker
        nx, ny, nw = tr.system.layout.nx, self.ny, self.nw
        x = ca.MX.sym("x", nx)
        R = ca.MX.sym("R", 3 * ny, self.N)
        xi = ca.MX.sym("xi", ny)
        w_ref = ca.MX.sym("w_ref", nw)
        g, A, uba, vfree0, y, _, *maps = self.data_function(x, R, xi, w_ref)
        n = self.n_var
        lbx = ca.DM([-ca.inf] * (n - 2) + [0.0, 0.0])
        ubx = ca.DM.inf(n)
        lba = -ca.DM.inf(self.n_con)
        Hd = ca.DM(self.hessian_diag)
        sol = self.conic("horizon")(h=ca.diag(Hd), g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        z = sol["x"]
        kkt1 = kkt_residual(ca.diag(Hd), g, A, lba, uba, lbx, ubx, z, sol["lam_x"], sol["lam_a"])
        delta0 = z[:ny]
        v = vfree0 + delta0
        H2, g2, A2, uba2 = self.force_function(*maps, v)
        lbx2 = ca.DM([-ca.inf] * nw + [0.0, 0.0])
        lba2 = -ca.DM.inf(self.rows_per_step)
        ubx2 = ca.DM.inf(nw + 2)
        s2 = self.conic("forces")(h=H2, g=g2, a=A2, lba=lba2, uba=uba2, lbx=lbx2, ubx=ubx2)
        z2 = s2["x"]
        kkt2 = kkt_residual(H2, g2, A2, lba2, uba2, lbx2, ubx2, z2, s2["lam_x"], s2["lam_a"])
        w = z2[:nw]
        lam_c, Lv, E, tau_c, Tv, Tw = maps
        tau = tau_c + Tv @ v + Tw @ w
        lam = lam_c + Lv @ v + E @ w
        slack = ca.vertcat(z[n - 2], z[n - 1], z2[nw], z2[nw + 1])
        return ca.Function(
            tr._name("multi_mpc_step"),
            [x, R, xi, w_ref],
            [tau, lam, v, w, slack, ca.vertcat(kkt1, kkt2), y, ca.norm_inf(delta0)],
            ["x", "R", "xi", "w_ref"],
            ["tau", "lambda", "v", "w", "slack", "kkt", "y", "binding"],
        )

    def solve_python(self, x, R, xi, w_ref, solver: str | None = None) -> dict:
        """The period on the Python path: the SX data evaluated, both QPs solved by
        ``solver`` (default this QP's) through ``conic`` -- the reference the compiled step
        is checked against, and its fallback (qpOASES) when a compiled solve fails its KKT
        check. Returns the :attr:`step`'s outputs by name, plus ``horizon`` (the horizon
        QP's solution vector) and ``success`` (both solvers' reports)."""
        d = self.data_function(x=x, R=R, xi=xi, w_ref=w_ref)
        n = self.n_var
        lbx = np.r_[np.full(n - 2, -np.inf), 0.0, 0.0]
        Hd = np.diag(self.hessian_diag)
        S1 = self._solver("horizon", solver)
        lba = np.full(self.n_con, -np.inf)
        args1 = dict(h=Hd, g=d["g"], a=d["a"], lba=lba, uba=d["uba"], lbx=lbx, ubx=np.inf)
        s1 = S1(**args1)
        ok1 = bool(S1.stats().get("success", False))
        z = np.array(s1["x"]).ravel()
        kkt1 = _kkt(Hd, d["g"], d["a"], lba, d["uba"], lbx, np.full(n, np.inf), s1)
        ny, nw = self.ny, self.nw
        v = np.array(d["v_free0"]).ravel() + z[:ny]
        maps = [d[k] for k in MULTI_MAP_OUTPUTS]
        f = self.force_function(*maps, v)
        H2, g2, A2, uba2 = (np.array(a) for a in f)
        lbx2 = np.r_[np.full(nw, -np.inf), 0.0, 0.0]
        S2 = self._solver("forces", solver)
        lba2 = np.full(self.rows_per_step, -np.inf)
        s2 = S2(h=H2, g=g2, a=A2, lba=lba2, uba=uba2, lbx=lbx2, ubx=np.inf)
        ok2 = bool(S2.stats().get("success", False))
        z2 = np.array(s2["x"]).ravel()
        kkt2 = _kkt(H2, g2, A2, lba2, uba2, lbx2, np.full(nw + 2, np.inf), s2)
        lam_c, Lv, E, tau_c, Tv, Tw = (np.array(m) for m in maps)
        w = z2[:nw]
        return {
            "tau": (tau_c.ravel() + Tv @ v + Tw @ w),
            "lambda": (lam_c.ravel() + Lv @ v + E @ w),
            "v": v,
            "w": w,
            "slack": np.array([z[-2], z[-1], z2[nw], z2[nw + 1]]),
            "kkt": np.array([kkt1, kkt2]),
            "y": np.array(d["y"]).ravel(),
            "binding": float(np.abs(z[:ny]).max()),
            "horizon": z,
            "success": ok1 and ok2,
        }

    def _solver(self, which: str, solver: str | None) -> ca.Function:
        key = (which, self.solver if solver is None else solver)
        cache = self.__dict__.setdefault("_solvers", {})
        if key not in cache:
            cache[key] = self.conic(which, key[1])
        return cache[key]


def _kkt(H, g, A, lba, uba, lbx, ubx, sol) -> float:
    """:func:`casroll.mpc.qp.kkt_residual` of a ``conic`` solution on numbers."""
    dm = [ca.DM(np.asarray(a, float)) for a in (H, g, A, lba, uba, lbx, ubx)]
    args = [*dm, ca.DM(sol["x"]), ca.DM(sol["lam_x"]), ca.DM(sol["lam_a"])]
    return float(kkt_residual(*args))


# ====================================================================== integral action
@dataclass
class MultiIntegralAction:
    """Integral of the output error with anti-windup, for ``ny`` outputs (as
    :class:`casroll.mpc.control.IntegralAction`): ``xi' = r - y``, the term ``Ki xi`` added
    to the commanded acceleration, ``|Ki xi|`` clamped to ``limit`` per output, the
    integration frozen in periods whose command could not be realised."""

    ki: np.ndarray
    limit: np.ndarray
    xi: np.ndarray = field(default=None)

    def __post_init__(self) -> None:
        self.ki = np.atleast_1d(np.asarray(self.ki, float)).copy()
        self.limit = np.broadcast_to(np.asarray(self.limit, float), self.ki.shape).copy()
        if self.ki.ndim != 1 or np.any(~np.isfinite(self.ki)) or np.any(self.ki < 0):
            raise ValueError(f"MultiIntegralAction: ki must be finite and >= 0, got {self.ki}")
        if np.any(~(self.limit > 0)) or np.any(~np.isfinite(self.limit)):
            raise ValueError(f"MultiIntegralAction: limit must be positive, got {self.limit}")
        self.xi = np.zeros(self.ki.size)

    @staticmethod
    def from_time(kp, integral_time: float, limit) -> MultiIntegralAction:
        """``Ki = Kp / Ti``."""
        if not (isinstance(integral_time, (int, float)) and math.isfinite(integral_time)):
            raise ValueError(f"integral time must be a positive number, got {integral_time!r}")
        if integral_time <= 0:
            raise ValueError(f"integral time must be positive, got {integral_time!r}")
        return MultiIntegralAction(np.asarray(kp, float) / integral_time, limit)

    def reset(self) -> None:
        self.xi = np.zeros(self.ki.size)

    @property
    def term(self) -> np.ndarray:
        return self.ki * self.xi

    def update(self, dt: float, error: np.ndarray, freeze: bool = False) -> None:
        if freeze:
            return
        cap = np.where(self.ki > 0, self.limit / np.where(self.ki > 0, self.ki, 1.0), 0.0)
        self.xi = np.clip(self.xi + dt * np.asarray(error, float), -cap, cap)


_MAPPED: dict = {}


def _window(reference: ca.Function, t: float, times: np.ndarray) -> np.ndarray:
    """``[r; r'; r'']`` (3 ny x N) of a reference Function at ``t + times``."""
    key = (id(reference), times.size)
    entry = _MAPPED.get(key)
    if entry is None or entry[0] is not reference:
        entry = _MAPPED[key] = (reference, reference.map(times.size))
    return np.vstack([np.array(o) for o in entry[1](t + times)])


def _check_x(t: float, x, nx: int) -> np.ndarray:
    x = np.asarray(x, float).ravel()
    if x.shape != (nx,) or not np.all(np.isfinite(x)):
        raise ValueError(
            f"measured state at t = {t:.4g} s must be {nx} finite numbers (the system's x), "
            f"got shape {x.shape}" + ("" if x.shape != (nx,) else " with non-finite entries")
        )
    return x


# ====================================================================== controllers
@dataclass(eq=False)
class MultiLawController:
    """The K-contact law, sampled: ``tau = law(x, r, r', r'' + Ki xi, params)``."""

    tracker: MultiTracker
    reference: ca.Function
    params: np.ndarray
    integral: MultiIntegralAction | None = None
    compiled: bool | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.tracker, MultiTracker):
            raise TypeError(
                f"MultiLawController: tracker must be a MultiTracker, got "
                f"{type(self.tracker).__name__}"
            )
        self.params = np.asarray(self.params, float).ravel()
        n = self.tracker.params_vector.size
        if self.params.shape != (n,):
            raise ValueError(
                f"MultiLawController: params must have {n} entries (MultiTracker.params), "
                f"got {self.params.shape}"
            )
        if self.integral is not None and self.integral.ki.size != self.tracker.ny:
            raise ValueError(
                f"MultiLawController: the integral action needs {self.tracker.ny} gains, got "
                f"{self.integral.ki.size}"
            )

    @cached_property
    def _fns(self) -> dict:
        fs = [self.tracker.law, self.tracker.output_fn]
        return _compiled_law(fs, self.tracker, self.compiled, "multi_law_ctrl")

    def reset(self) -> None:
        if self.integral is not None:
            self.integral.reset()
        self._fns  # noqa: B018 - built (or loaded) now

    def current_reference(self, t: float) -> np.ndarray:
        return np.array(self.reference(t)[0]).ravel()

    def __call__(self, t: float, x, dt: float) -> Command:
        tic = time.perf_counter()
        x = _check_x(t, x, self.tracker.system.layout.nx)
        r, r1, r2 = (np.array(v).ravel() for v in self.reference(t))
        extra = self.integral.term if self.integral is not None else 0.0
        f = self._fns
        tau, _, ok = f[self.tracker.law.name()](x, r, r1, r2 + extra, self.params)
        ok = bool(ok[0] > 0.5)
        if self.integral is not None:
            y = f[self.tracker.output_fn.name()](x)[0]
            self.integral.update(dt, r - y, freeze=not ok)
        ny = self.tracker.ny
        return Command(tau, ok, v=np.full(ny, np.nan), wall_s=time.perf_counter() - tic)


def _passed(out: dict, compiled: bool = False) -> bool:
    """A period's solution is taken: finite, both KKT residuals within
    :data:`casroll.mpc.qp.KKT_TOL` (and the solvers' reports, on the Python path)."""
    ok = bool(np.all(np.isfinite(out["tau"])) and np.max(out["kkt"]) <= KKT_TOL)
    return ok if compiled else ok and bool(out["success"])


def _compiled_law(fs, tracker, compiled, tag) -> dict:
    """``compiled_or_vm`` with daqp's static library linked when a Function holds a conic."""
    if compiled is False:
        return compiled_or_vm(fs, tag, False)
    try:
        from casroll.codegen import cached_library
        from casroll.codegen.manifest import function_hashes
        from casroll.mpc.plant import _direct
        from casroll.mpc.step import solver_dependencies

        deps = solver_dependencies(tracker.solver)
        lib = cached_library(
            tag,
            {"functions": function_hashes(fs), "dependencies": deps.digest},
            lambda: {"functions": fs},
            flags=deps.flags,
            definition={"link": deps.link},
        )
        return {F.name(): _direct(lib.fast(F.name())) for F in fs}
    except Exception as err:
        if compiled:
            raise
        log.warning("%s: compiling failed (%s); using the SX virtual machine", tag, err)
        return compiled_or_vm(fs, tag, False)


@dataclass(eq=False)
class MultiMpcController:
    """The K-contact force-aware MPC (module docstring).

    Parameters
    ----------
    qp : MultiMpcQP
        The QPs (their tracker is the model; ``kp, kd`` the outer loop's, ``ki`` the
        integral gain).
    reference : casadi.Function or reference source
        ``t -> (yd, yd_dot, yd_ddot)`` of the tracker's outputs, or a source re-planned in
        the loop (``update(t, x_measured) -> (reference, event)``, ``initial``, ``reset``:
        :class:`ocp.multi_replan.MultiReplanner`).
    integral : MultiIntegralAction, optional
        Must have the QP's ``ki``.
    compiled : bool, optional
        The period as compiled C (None: when a compiler works and the solver generates C;
        False: the Python path, CasADi's virtual machine).

    A period whose compiled QP fails its KKT check (:data:`casroll.mpc.qp.KKT_TOL`) is
    redone on the Python path with qpOASES (counted in ``retried_steps``); a period where
    no command keeps every row takes the least-violating one (flagged ``qp_violated``,
    logged once per episode).
    """

    qp: MultiMpcQP
    reference: ca.Function
    integral: MultiIntegralAction | None = None
    compiled: bool | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.qp, MultiMpcQP):
            raise TypeError(f"MultiMpcController: qp must be a MultiMpcQP, got {self.qp!r}")
        ny = self.qp.ny
        if self.integral is not None and (
            self.integral.ki.shape != (ny,) or not np.allclose(self.integral.ki, self.qp.ki)
        ):
            raise ValueError("MultiMpcController: the integral action's ki must equal the QP's ki")
        if self.integral is None and np.any(self.qp.ki):
            raise ValueError("MultiMpcController: the QP has ki > 0 but no integral action")
        # a reference source re-planned in the loop (ocp.multi_replan.MultiReplanner):
        # update(t, x) -> (reference Function, event); its first reference is `initial`
        self.source = self.reference if hasattr(self.reference, "update") else None
        ref = self.source.initial if self.source is not None else self.reference
        if not isinstance(ref, ca.Function) or ref.n_out() != 3 or ref.size_out(0) != (ny, 1):
            raise ValueError(
                f"MultiMpcController: reference must be a casadi.Function t -> (yd, yd_dot, "
                f"yd_ddot) of {ny} outputs, or a source with update(t, x) and initial"
            )
        self._ref = ref
        self._times = self.qp.h * np.arange(self.qp.N)
        self.reset_counters()

    @property
    def tracker(self) -> MultiTracker:
        return self.qp.tracker

    def reset_counters(self) -> None:
        self.retried_steps = self.infeasible_steps = self.failed_steps = 0
        self._w_ref = np.zeros(self.qp.nw)
        self._logged = False

    @cached_property
    def _step(self):
        if self.compiled is False or self.qp.solver not in C_SOLVERS:
            if self.compiled:
                raise ValueError(
                    f"MultiMpcController(compiled=True) needs a solver that generates C "
                    f"({', '.join(C_SOLVERS)}), got {self.qp.solver!r}"
                )
            return None
        F = self.qp.step
        try:
            from casroll.codegen import cached_library
            from casroll.codegen.manifest import function_hashes
            from casroll.mpc.step import solver_dependencies

            deps = solver_dependencies(self.qp.solver)
            lib = cached_library(
                "multi_mpc_step",
                {"functions": function_hashes([F]), "dependencies": deps.digest},
                lambda: {"functions": [F]},
                flags=deps.flags,
                definition={"link": deps.link},
            )
            return lib.fast(F.name())
        except Exception as err:
            if self.compiled:
                raise
            log.warning("K-contact MPC step: compiling failed (%s); using the Python path", err)
            return None

    def reset(self) -> None:
        """Before an episode: counters and integral cleared, the compiled step built."""
        self.reset_counters()
        if self.integral is not None:
            self.integral.reset()
        if self.source is not None:
            self.source.reset()
            self._ref = self.source.initial
        self._step  # noqa: B018

    def current_reference(self, t: float) -> np.ndarray:
        return np.array(self._ref(t)[0]).ravel()

    def period(self, t: float, x) -> dict:
        """One period's outputs (the :attr:`MultiMpcQP.step` names) without side effects
        on the integral: the compiled step, or the Python path."""
        x = _check_x(t, x, self.tracker.system.layout.nx)
        R = _window(self._ref, t, self._times)
        xi = self.integral.xi if self.integral is not None else np.zeros(self.qp.ny)
        fn = self._step
        if fn is not None:
            for buf, a in zip(fn.in_np, (x, R, xi, self._w_ref), strict=True):
                buf[:] = np.ravel(np.asarray(a, float), order="F")
            fn.call()
            names = ("tau", "lambda", "v", "w", "slack", "kkt", "y", "binding")
            out = {k: o.copy() for k, o in zip(names, fn.out_np, strict=True)}
            if _passed(out, True):
                out["path"] = "C"
                return out
            self.retried_steps += 1
        else:
            out = self.qp.solve_python(x, R, xi, self._w_ref)
            out["path"] = "python"
            if _passed(out):
                return out
        out = self.qp.solve_python(x, R, xi, self._w_ref, solver="qpoases")
        out["path"] = "qpoases"
        if not _passed(out):
            self.failed_steps += 1
            out["failed"] = True
        return out

    def __call__(self, t: float, x, dt: float) -> Command:
        tic = time.perf_counter()
        event = 0
        if self.source is not None:
            self._ref, event = self.source.update(t, _check_x(t, x, self.tracker.system.layout.nx))
        t0 = time.perf_counter()
        out = self.period(t, x)
        solve_s = time.perf_counter() - t0
        slack = out["slack"]
        violated = bool(np.max(slack) > 1e-6)
        if violated:
            self.infeasible_steps += 1
            if not self._logged:
                log.warning(
                    "K-contact MPC at t = %.4g s: no command keeps every contact in its "
                    "design cone and the inputs in bounds; using the least-violating one "
                    "(slacks %s). Logged once per episode; every such period is flagged.",
                    t,
                    np.array2string(slack, precision=3),
                )
                self._logged = True
        else:
            self._w_ref = out["w"].copy()
        if self.integral is not None:
            r = np.array(self._ref(t)[0]).ravel()
            self.integral.update(dt, r - out["y"], freeze=violated)
        v = out["v"]
        return Command(
            out["tau"].copy(),
            not violated,
            v=v.copy(),
            qp_violated=violated,
            qp_failed=bool(out.get("failed", False)),
            qp_binding=bool(float(np.ravel(out["binding"])[0]) > 1e-6 * (1 + np.abs(v).max())),
            replanned=event,
            solve_s=solve_s,
            wall_s=time.perf_counter() - tic,
        )
