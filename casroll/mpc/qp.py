"""The force-aware MPC quadratic program over a horizon of output double integrators.

Prediction (``N`` steps of ``h`` s, the command held over each step, every output a double
integrator with the integral of its error)::

    y_{k+1} = y_k + h y'_k + h^2/2 v_k,   y'_{k+1} = y'_k + h v_k,   xi_{k+1} = xi_k + h (r_k - y_k)

Commands (a "closed-loop paradigm" MPC): ``v_k = v_pd,k + delta_k`` with the tracker's outer
loop ``v_pd,k = r''_k + Kd (r'_k - y'_k) + Kp (r_k - y_k) + Ki xi_k`` along the prediction;
the QP chooses the corrections ``delta`` (blocked: constant over ``blocks`` of steps, the
first block one step long) and minimises ``sum_k |delta_k|^2``. Without active constraints
the optimum is ``delta = 0``: exactly the tracker. The horizon matters where a constraint
binds, which the QP then anticipates.

Constraints at the first step of every block (or at every step); forces and torques are
the law's affine maps :func:`casroll.mpc.maps.affine_maps`, frozen at the measured state;
``s_k`` is a squeeze the QP shows to exist -- the law then takes the least one inside the
exact cone::

    fn_j >= fn_min - sigma_f                                      normal forces (2)
    c_m Fx_j + s_m Fy_j <= mu cos(pi/M) fn_j - margin + sigma_f    friction pyramid (M each)
    +-Mz_j <= mu_t fn_j + sigma_f                                 torsion cones (2 each)
    +-tau_i <= tau_max_i (1 + sigma_t)                            torque bounds (12 each)

The pyramid is inscribed in the cone ``|Ft| <= mu fn``. ``sigma_f`` [N] and ``sigma_t``
(fraction of the bounds) are >= 0 slacks with the exact penalty ``rho (sigma_f +
sigma_t) + sigma_f^2 + sigma_t^2``: zero whenever the hard QP is feasible (``rho`` above
the multipliers), otherwise the command is the least-violating one. The squeeze variables
carry a tiny weight ``eps_s (s_k - s_ref)^2`` (``s_ref`` the previous solution) so that
the QP is strictly convex.

Decision vector ``w = [delta (10 per block), s (per constrained step), sigma_f,
sigma_t]``; the data (dense ``A``, diagonal ``H``) are assembled in numpy and passed to
CasADi's ``conic`` interface,
warm-started with the previous primal and dual solution shifted by one step.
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

from casroll.codegen.loader import DirectFunction
from casroll.control.law import NY

__all__ = [
    "KKT_TOL",
    "QP_SOLVERS",
    "MpcQP",
    "QPResult",
    "default_blocks",
    "kkt_parts",
    "kkt_residual",
]

log = logging.getLogger(__name__)

#: Largest KKT residual (:func:`kkt_residual`) a QP solution is taken with, on both the
#: compiled step (:class:`casroll.mpc.step.FastStep`) and the Python path (:meth:`MpcQP.solve`).
KKT_TOL = 1e-6

#: conic plugins the QP runs with, and their options (benchmarks/bench_mpc.py).
QP_SOLVERS: dict[str, dict] = {
    "daqp": {},
    "qpoases": {"printLevel": "none", "sparse": False},
    "osqp": {
        "osqp": {
            "verbose": False,
            "eps_abs": 1e-9,
            "eps_rel": 1e-9,
            "polish": True,
            "max_iter": 20000,
        }
    },
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "max_iter": 500},
    "proxqp": {"proxqp": {"eps_abs": 1e-10}},
    "highs": {"highs": {"output_flag": False}},
    "ipqp": {"print_iter": False, "print_header": False, "print_info": False},
}

#: Sizes of the affine maps (rows, columns) in MAP_OUTPUTS order.
MAP_SHAPES = ((8, 1), (8, NY), (8, 1), (12, 1), (12, NY), (12, 1))


def kkt_residual(H, g, A, lba, uba, lbx, ubx, w, lam_x, lam_a, lean=False):
    """The KKT residual of a QP solution (:func:`kkt_parts`: the largest of its three)."""
    stat, prim, comp = kkt_parts(H, g, A, lba, uba, lbx, ubx, w, lam_x, lam_a, lean)
    return ca.fmax(ca.fmax(stat, prim), comp)


def kkt_parts(H, g, A, lba, uba, lbx, ubx, w, lam_x, lam_a, lean=False):
    """The parts ``(stationarity, primal, complementarity)`` of the KKT residual of a QP
    solution ``(w, lam_x, lam_a)`` of
    ``min 1/2 w'Hw + g'w  s.t.  lba <= A w <= uba, lbx <= w <= ubx`` (casadi ``conic``'s
    sign convention): the largest of the relative stationarity residual
    ``|H w + g + A' lam_a + lam_x|``, the bound violations of ``A w`` and ``w`` and the
    complementarity products (each multiplier times the distance to its bound, capped at 1,
    relative). Written in casadi operations: it is evaluated in the compiled step's graph (MX)
    and, through :attr:`MpcQP.kkt_function`, on the Python path -- one definition for both.

    ``lean``: ``A' lam_a`` formed once, as ``(lam_a' A)'``, the same sums in the same order
    (equal bitwise), without the transposed copy of ``A`` an MX graph otherwise makes for
    each of its two uses; or ``lean = (Aw, Atl)``, the two products ``A w`` and ``A'
    lam_a`` computed by the caller (row (d)'s compiled period, from the blocks ``A`` is made
    of: :mod:`casroll.mpc.est_step`), ``A`` then unused."""
    given = isinstance(lean, tuple)
    if given:
        Aw, Atl = lean
    elif lean:
        Aw, Atl = A @ w, (lam_a.T @ A).T
    else:
        Aw = A @ w
    if given or lean:
        stat = H @ w + g + Atl + lam_x
        scale = 1.0 + ca.norm_inf(g) + ca.norm_inf(Atl)
    else:
        stat = H @ w + g + A.T @ lam_a + lam_x
        scale = 1.0 + ca.norm_inf(g) + ca.norm_inf(A.T @ lam_a)
    prim = ca.fmax(ca.norm_inf(ca.fmax(lba - Aw, 0)), ca.norm_inf(ca.fmax(Aw - uba, 0)))
    prim = ca.fmax(prim, ca.norm_inf(ca.fmax(lbx - w, 0)))
    prim = ca.fmax(prim, ca.norm_inf(ca.fmax(w - ubx, 0)))
    one = 1.0

    def comp(lam, lo, hi, z):
        up = ca.fmax(lam, 0) * ca.fmin(hi - z, one)
        dn = ca.fmax(-lam, 0) * ca.fmin(z - lo, one)
        return ca.fmax(ca.norm_inf(up), ca.norm_inf(dn))

    c = ca.fmax(comp(lam_a, lba, uba, Aw), comp(lam_x, lbx, ubx, w))
    return ca.norm_inf(stat) / scale, prim, c / scale


def default_blocks(N: int) -> tuple[int, ...]:
    """Block lengths 1, 1, 2, 4, ... summing to ``N`` (the last block takes the rest)."""
    out, n = [], 1
    while sum(out) < N:
        out.append(min(n, N - sum(out)))
        n = 1 if len(out) < 2 else 2 * n
    return tuple(out)


@dataclass
class QPResult:
    """One QP solve: the first command, the squeeze, the slacks, status and time."""

    v: np.ndarray
    s: float
    slack_force: float
    slack_torque: float
    success: bool
    status: str
    solve_s: float
    w: np.ndarray = field(repr=False)
    kkt: float = math.nan
    primal: float = math.nan
    retried: bool = False

    @property
    def violated(self) -> bool:
        """No command keeps every constraint: this one is the least-violating."""
        return self.slack_force > 1e-6 or self.slack_torque > 1e-6


@dataclass(frozen=True, eq=False)
class MpcQP:
    """The QP of one MPC configuration (see the module docstring).

    Parameters
    ----------
    N : int
        Horizon steps.
    h : float
        Step [s].
    kp, kd, ki : float or (10,)
        The tracker's outer-loop gains and the integral gain (0: no integral action).
    mu : float
        Friction coefficient of the constraint (the design value).
    fn_min : float
        Least normal force [N].
    margin : float
        Extra margin inside the pyramid [N].
    mu_torsion : float or None
        Torsional friction [m] (``|Mz| <= mu_t fn``); None: no torsion rows.
    tau_max : (12,)
        Torque bounds [N, N m].
    facets : int
        Sides ``M`` of the friction pyramid (>= 3).
    blocks : tuple of int, optional
        Lengths of the correction blocks (sum ``N``, first 1); default
        :func:`default_blocks`.
    every_step : bool
        Constrain the forces and torques at every step of the horizon (default: at the
        first step of each block, where the command changes).
    v_max : float or (10,), optional
        Hard bounds ``|v_k| <= v_max`` on the commanded output accelerations.
    rho : float
        Exact-penalty weight of the slacks.
    solver : str
        A ``conic`` plugin of :data:`QP_SOLVERS`.
    fallback : str or None
        A second plugin tried (cold) when ``solver`` reports a failure (daqp can fail on
        badly infeasible QPs where qpOASES does not); None: no second try.
    kkt_tol : float
        Largest KKT residual (:func:`kkt_residual`) a solution is taken with
        (:meth:`solve`).
    """

    N: int
    h: float
    kp: tuple
    kd: tuple
    ki: tuple = 0.0
    mu: float = 0.45
    fn_min: float = 1.0
    margin: float = 0.0
    mu_torsion: float | None = None
    tau_max: tuple = (100.0,) * 3 + (20.0,) * 3 + (100.0,) * 3 + (20.0,) * 3
    facets: int = 8
    blocks: tuple | None = None
    every_step: bool = False
    v_max: tuple | None = None
    rho: float = 1e5
    eps_s: float = 1e-8
    solver: str = "daqp"
    solver_options: dict = field(default_factory=dict)
    fallback: str | None = "qpoases"
    kkt_tol: float = KKT_TOL

    def __post_init__(self) -> None:
        if not (isinstance(self.N, (int, np.integer)) and self.N >= 1):
            raise ValueError(f"MPC horizon N must be a positive integer, got {self.N!r}")
        if not (math.isfinite(self.h) and self.h > 0):
            raise ValueError(f"MPC step h must be positive, got {self.h!r}")
        for name in ("kp", "kd", "ki"):
            arr = np.broadcast_to(np.asarray(getattr(self, name), float), (NY,))
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(f"MPC gains {name} must be finite and >= 0, got {arr}")
            object.__setattr__(self, name, tuple(float(a) for a in arr))
        tm = np.broadcast_to(np.asarray(self.tau_max, float), (12,))
        if not np.all(tm > 0):
            raise ValueError(f"MPC tau_max must be positive, got {tm}")
        object.__setattr__(self, "tau_max", tuple(float(a) for a in tm))
        if not (self.mu > 0 and self.fn_min >= 0 and self.margin >= 0):
            raise ValueError(
                f"MPC needs mu > 0, fn_min >= 0 and margin >= 0, got mu={self.mu}, "
                f"fn_min={self.fn_min}, margin={self.margin}"
            )
        if self.mu_torsion is not None and not self.mu_torsion > 0:
            raise ValueError(f"MPC mu_torsion must be positive or None, got {self.mu_torsion}")
        if not (isinstance(self.facets, (int, np.integer)) and self.facets >= 3):
            raise ValueError(f"MPC friction pyramid needs >= 3 facets, got {self.facets!r}")
        blocks = default_blocks(self.N) if self.blocks is None else tuple(self.blocks)
        if sum(blocks) != self.N or blocks[0] != 1 or min(blocks) < 1:
            raise ValueError(
                f"MPC blocks must be positive, start with 1 and sum to N = {self.N}, got {blocks}"
            )
        object.__setattr__(self, "blocks", tuple(int(b) for b in blocks))
        if self.v_max is not None:
            vm = np.broadcast_to(np.asarray(self.v_max, float), (NY,))
            if not np.all(vm > 0):
                raise ValueError(f"MPC v_max must be positive, got {vm}")
            object.__setattr__(self, "v_max", tuple(float(a) for a in vm))
        if not (math.isfinite(self.kkt_tol) and self.kkt_tol > 0):
            raise ValueError(f"MPC kkt_tol must be positive and finite, got {self.kkt_tol!r}")
        for name in (self.solver, self.fallback):
            if name is not None and name not in QP_SOLVERS:
                raise ValueError(f"unknown QP solver {name!r}; use one of {list(QP_SOLVERS)}")

    # ------------------------------------------------------------------ layout
    @property
    def n_blocks(self) -> int:
        return len(self.blocks)

    @cached_property
    def steps(self) -> np.ndarray:
        """The constrained steps of the horizon."""
        if self.every_step:
            return np.arange(self.N)
        return np.cumsum((0,) + self.blocks[:-1])

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    @property
    def n_var(self) -> int:
        return NY * self.n_blocks + self.n_steps + 2

    @cached_property
    def _rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Force-row weights ``Wl`` (n_f x 8) on lambda and their upper bounds."""
        cm = math.cos(math.pi / self.facets)
        rows, ub = [], []
        for j in range(2):
            o = 4 * j

            def r(o=o, **c):
                v = np.zeros(8)
                for i, val in c.items():
                    v[o + int(i[1])] = val
                return v

            rows.append(r(i2=1.0))  # Fz = -fn <= -fn_min
            ub.append(-self.fn_min)
            for m in range(self.facets):
                a = 2 * math.pi * (m + 0.5) / self.facets
                rows.append(r(i0=math.cos(a), i1=math.sin(a), i2=self.mu * cm))
                ub.append(-self.margin)
            if self.mu_torsion is not None:
                for sgn in (1.0, -1.0):
                    rows.append(r(i3=sgn / self.mu_torsion, i2=1.0))
                    ub.append(0.0)
        return np.array(rows), np.array(ub)

    @property
    def rows_per_step(self) -> int:
        return self._rows[0].shape[0] + 24 + (NY if self.v_max is not None else 0)

    @property
    def n_con(self) -> int:
        return self.n_steps * self.rows_per_step

    @cached_property
    def _sensitivity(self) -> np.ndarray:
        """``alpha[k, b]`` (N, n_blocks, 10): d v_k / d delta_b (outputs decoupled)."""
        N, h = self.N, self.h
        kp, kd, ki = (np.array(g) for g in (self.kp, self.kd, self.ki))
        alpha = np.zeros((N, self.n_blocks, NY))
        start = np.cumsum((0,) + self.blocks[:-1])
        for b, (s0, L) in enumerate(zip(start, self.blocks, strict=True)):
            y = y1 = xi = np.zeros(NY)
            for k in range(N):
                d = 1.0 if s0 <= k < s0 + L else 0.0
                v = -kd * y1 - kp * y + ki * xi + d
                alpha[k, b] = v
                xi = xi - h * y
                y, y1 = y + h * y1 + 0.5 * h * h * v, y1 + h * v
        return alpha

    def free_response(self, y, ydot, xi, R) -> np.ndarray:
        """``v_free`` (N, 10): the tracker's commands along the prediction (delta = 0)."""
        kp, kd, ki = (np.array(g) for g in (self.kp, self.kd, self.ki))
        h = self.h
        y, y1, xi = (np.array(a, float) for a in (y, ydot, xi))
        out = np.empty((self.N, NY))
        for k in range(self.N):
            r, r1, r2 = R[:NY, k], R[NY : 2 * NY, k], R[2 * NY :, k]
            v = r2 + kd * (r1 - y1) + kp * (r - y) + ki * xi
            out[k] = v
            xi = xi + h * (r - y)
            y, y1 = y + h * y1 + 0.5 * h * h * v, y1 + h * v
        return out

    # ------------------------------------------------------------------ data
    @cached_property
    def _H(self) -> np.ndarray:
        d = np.concatenate(
            [
                np.repeat(2.0 * np.array(self.blocks, float), NY),
                np.full(self.n_steps, 2.0 * self.eps_s),
                [2.0, 2.0],
            ]
        )
        return d

    @property
    def force_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Wl, ub)``: the force rows ``Wl lambda <= ub`` of one constrained step (normal
        force, pyramid facets and torsion rows of each contact, in that order)."""
        Wl, ub = self._rows
        return Wl.copy(), ub.copy()

    def data(
        self, maps, y, ydot, xi, R, s_ref: float = 0.0, force_offset=None, tightening=None
    ) -> dict:
        """The QP data ``(h, g, a, lba, uba, lbx, ubx)`` at the measured state: ``maps``
        the affine maps (MAP_OUTPUTS order), ``y, y'`` and ``xi`` (10 each), the
        reference ``R`` (30 x N: ``[r; r'; r'']`` at the step times).

        ``force_offset`` (8): a known offset of the true contact forces from the maps'
        (the model error's, :class:`casroll.estimator.model_error.ModelErrorEstimator`),
        added to ``lam_c``; ``tightening`` (one per force row, :attr:`force_rows`, >= 0
        [N]): each force row's bound lowered by it (the robust design cone)."""
        R = np.asarray(R, float)
        if R.shape != (3 * NY, self.N):
            raise ValueError(f"MPC reference must be (30, {self.N}), got {R.shape}")
        lam_c, Lv, e_s, tau_c, Tv, t_s = (np.asarray(m, float) for m in maps)
        Wl, ubf = self._rows
        if force_offset is not None:
            lam_c = lam_c.ravel() + np.asarray(force_offset, float).ravel()
        if tightening is not None:
            tightening = np.asarray(tightening, float).ravel()
            if tightening.shape != ubf.shape or not np.all(tightening >= 0):
                raise ValueError(
                    f"MPC tightening must be {ubf.size} numbers >= 0 (one per force row), "
                    f"got {tightening}"
                )
            ubf = ubf - tightening
        tmax = np.array(self.tau_max)
        Cv = np.vstack([Wl @ Lv, Tv / tmax[:, None], -Tv / tmax[:, None]])
        cs = np.concatenate([Wl @ e_s.ravel(), t_s.ravel() / tmax, -t_s.ravel() / tmax])
        c0 = np.concatenate([Wl @ lam_c.ravel(), tau_c.ravel() / tmax, -tau_c.ravel() / tmax])
        ub = np.concatenate([ubf, np.ones(24)])
        lb = np.full(ub.size, -np.inf)
        if self.v_max is not None:
            vm = np.array(self.v_max)
            Cv = np.vstack([Cv, np.eye(NY)])
            cs, c0 = np.concatenate([cs, np.zeros(NY)]), np.concatenate([c0, np.zeros(NY)])
            ub, lb = np.concatenate([ub, vm]), np.concatenate([lb, -vm])
        nf = Wl.shape[0]
        vfree = self.free_response(y, ydot, xi, R)
        ks = self.steps
        alpha = self._sensitivity[ks]
        N, nb, nr = len(ks), self.n_blocks, self.rows_per_step
        A = np.zeros((N, nr, self.n_var))
        # d rows_k / d delta_b = Cv diag(alpha[k, b])
        A[:, :, : NY * nb] = (Cv[None, :, None, :] * alpha[:, None, :, :]).reshape(N, nr, -1)
        A[np.arange(N), :, NY * nb + np.arange(N)] = cs
        A[:, :nf, -2] = -1.0
        A[:, nf : nf + 24, -1] = -1.0
        shift = vfree[ks] @ Cv.T
        uba = (ub - c0)[None, :] - shift
        lba = (lb - c0)[None, :] - shift
        g = np.zeros(self.n_var)
        g[NY * nb : NY * nb + N] = -2.0 * self.eps_s * s_ref
        g[-2:] = self.rho
        lbx = np.full(self.n_var, -np.inf)
        lbx[-2:] = 0.0
        return {
            "h": self._H,
            "g": g,
            "a": A.reshape(N * nr, -1),
            "lba": lba.ravel(),
            "uba": uba.ravel(),
            "lbx": lbx,
            "ubx": np.full(self.n_var, np.inf),
            "v_free": vfree,
        }

    def least_squeeze(self, maps, v, force_offset=None, tightening=None) -> tuple[float, bool]:
        """``(s, ok)``: the least squeeze that keeps the first step's force and torque rows
        (with ``force_offset`` and ``tightening`` as in :meth:`data`) at the command ``v``
        -- a one-variable LP, solved exactly: every row ``c0 + c s <= u`` bounds ``s`` from
        below (``c < 0``) or above (``c > 0``). ``ok`` False when the bounds cross (no
        squeeze keeps every row: the QP was infeasible), then ``s`` is the largest lower
        bound."""
        lam_c, Lv, e_s, tau_c, Tv, t_s = (np.asarray(m, float) for m in maps)
        Wl, ubf = self._rows
        lam0 = lam_c.ravel() + Lv @ np.asarray(v, float)
        if force_offset is not None:
            lam0 = lam0 + np.asarray(force_offset, float).ravel()
        if tightening is not None:
            ubf = ubf - np.asarray(tightening, float).ravel()
        tmax = np.array(self.tau_max)
        tau0 = tau_c.ravel() + Tv @ np.asarray(v, float)
        c0 = np.concatenate([Wl @ lam0, tau0 / tmax, -tau0 / tmax])
        c = np.concatenate([Wl @ e_s.ravel(), t_s.ravel() / tmax, -t_s.ravel() / tmax])
        u = np.concatenate([ubf, np.ones(24)]) - c0
        tiny = 1e-12 * (1 + np.abs(c).max())
        lo = u[c < -tiny] / c[c < -tiny]
        hi = u[c > tiny] / c[c > tiny]
        s_lo = float(lo.max()) if lo.size else -math.inf
        s_hi = float(hi.min()) if hi.size else math.inf
        fixed = np.abs(c) <= tiny
        ok = s_lo <= s_hi and bool(np.all(u[fixed] >= -1e-9))
        return (s_lo if s_lo > -math.inf else 0.0), ok

    @cached_property
    def solver_fn(self) -> ca.Function:
        """The ``casadi.conic`` solver of this QP's sparsity."""
        return self._conic(self.solver, self.solver_options)

    @cached_property
    def fallback_fn(self) -> ca.Function | None:
        return None if self.fallback is None else self._conic(self.fallback, {})

    def _conic(self, name: str, extra: dict, a_sparsity: ca.Sparsity | None = None) -> ca.Function:
        """The ``conic`` solver ``name`` of this QP's sparsity (``a_sparsity``: of ``A``,
        default dense), built quietly: qpOASES prints its licence banner on stdout whenever
        one is made, whatever its ``printLevel`` (CasADi routes it through Python's
        ``sys.stdout``); it is logged at DEBUG."""
        H = ca.Sparsity.diag(self.n_var)
        A = ca.Sparsity.dense(self.n_con, self.n_var) if a_sparsity is None else a_sparsity
        opts = {"error_on_fail": False, **QP_SOLVERS[name], **extra}
        said = io.StringIO()
        tag = "" if a_sparsity is None else "_sparse_a"
        with contextlib.redirect_stdout(said):
            S = ca.conic(f"mpc_qp_{name}{tag}", name, {"h": H, "a": A}, opts)
        if said.getvalue().strip():
            log.debug("%s printed while being built: %s", name, " ".join(said.getvalue().split()))
        return S

    def prepare(self) -> float:
        """Build everything :meth:`solve` may need -- the solver, the fallback solver and
        the KKT check -- now rather than inside a control period (the fallback was built
        at its first use: 385 ms warm, 8.2 s cold on a loaded machine, counted in that
        period's controller time). Returns the seconds it took (next to none once built)."""
        tic = time.perf_counter()
        self.solver_fn  # noqa: B018 - cached
        self.fallback_fn  # noqa: B018
        self._kkt_direct  # noqa: B018
        return time.perf_counter() - tic

    @cached_property
    def shift_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ix, ia)``: the warm start one period on is ``x[ix]``, ``lam_x[ix]`` and
        ``lam_a[ia]`` (the squeezes and the constraint rows move one step earlier, the last
        step repeated); :meth:`shift` and the compiled step (:mod:`casroll.mpc.step`)."""
        N, nr, o = self.n_steps, self.rows_per_step, NY * self.n_blocks
        ix = np.arange(self.n_var)
        ix[o : o + N] = np.concatenate([np.arange(o + 1, o + N), [o + N - 1]])
        L = np.arange(N * nr).reshape(N, nr)
        ia = np.vstack([L[1:], L[-1:]]).ravel()
        return ix, ia

    def shift(self, warm: dict) -> dict:
        """The warm start for the next period: squeezes and constraint duals one step on."""
        ix, ia = self.shift_indices
        return {"x": warm["x"][ix], "lam_x": warm["lam_x"][ix], "lam_a": warm["lam_a"][ia]}

    @cached_property
    def kkt_function(self) -> ca.Function:
        """:func:`kkt_residual` of this QP's sizes as a named Function
        ``(h, g, a, lba, uba, lbx, ubx, x, lam_x, lam_a) -> (kkt, primal)`` (``h`` the
        diagonal; ``primal`` the largest constraint violation)."""
        n, m = self.n_var, self.n_con
        sym = ca.SX.sym
        h, g, x, lx, lbx, ubx = (sym(k, n) for k in ("h", "g", "x", "lam_x", "lbx", "ubx"))
        A, lba, uba, la = sym("a", m, n), sym("lba", m), sym("uba", m), sym("lam_a", m)
        stat, prim, comp = kkt_parts(ca.diag(h), g, A, lba, uba, lbx, ubx, x, lx, la)
        k = ca.fmax(ca.fmax(stat, prim), comp)
        names = ["h", "g", "a", "lba", "uba", "lbx", "ubx", "x", "lam_x", "lam_a"]
        return ca.Function(
            "mpc_qp_kkt",
            [h, g, A, lba, uba, lbx, ubx, x, lx, la],
            [k, prim],
            names,
            ["kkt", "primal"],
        )

    @cached_property
    def _kkt_direct(self) -> DirectFunction:
        """:attr:`kkt_function` on preallocated buffers (~0.2 ms a call at N = 10 instead
        of ~3 ms through casadi's argument conversion)."""
        return DirectFunction(self.kkt_function)

    def solve(self, data: dict, warm: dict | None = None) -> tuple[QPResult, dict]:
        """Solve with ``data`` (:meth:`data`); ``warm`` is the dict returned last time.
        Returns ``(result, warm_for_next)``.

        A solution is taken only when its solver reports success, it is finite and its KKT
        residual (:func:`kkt_residual`, the compiled step's check) is at most ``kkt_tol``:
        a warm start can mislead daqp into a "successful" point that violates a constraint.
        The order of tries: ``solver`` warm-started, ``solver`` cold (when warm), then
        ``fallback`` cold. ``result.success`` is False when none passes; ``result.retried``
        says a warm solve failed the check and a cold one was made."""
        args = {k: data[k] for k in ("h", "g", "a", "lba", "uba", "lbx", "ubx")}
        tries = []
        if warm is not None:
            w = self.shift(warm)
            tries.append(
                (self.solver_fn, {"x0": w["x"], "lam_x0": w["lam_x"], "lam_a0": w["lam_a"]})
            )
        tries.append((self.solver_fn, {}))
        if self.fallback is not None:
            tries.append((None, {}))  # the fallback's Function, built only when needed
        tic = time.perf_counter()
        best = None
        for i, (S, start) in enumerate(tries):
            S = self.fallback_fn if S is None else S
            sol = S(**args, **start)
            st = S.stats()
            w = np.array(sol["x"]).ravel()
            la, lx = np.array(sol["lam_a"]).ravel(), np.array(sol["lam_x"]).ravel()
            kkt = prim = math.inf
            if np.all(np.isfinite(w)) and np.all(np.isfinite(la)) and np.all(np.isfinite(lx)):
                kkt, prim = (float(o[0]) for o in self._kkt_direct(*args.values(), w, lx, la))
            ok = bool(st.get("success", False)) and kkt <= self.kkt_tol
            cand = (ok, kkt, i, w, lx, la, str(st.get("return_status", "")), prim)
            if best is None or (prim, kkt) < (best[7], best[1]):  # the least-violating
                best = cand
            if ok:
                best = cand
                break
        dt = time.perf_counter() - tic
        ok, kkt, i, w, lx, la, status, prim = best
        if not ok:
            status = (
                f"{status}: no solution passed the KKT check in {len(tries)} tries (the "
                f"least-violating: residual {kkt:.3g}, constraint violation {prim:.3g})"
            )
        o = NY * self.n_blocks
        res = QPResult(
            v=data["v_free"][0] + w[:NY],
            s=float(w[o]),
            slack_force=float(w[-2]),
            slack_torque=float(w[-1]),
            success=ok,
            status=status,
            solve_s=dt,
            w=w,
            kkt=kkt,
            primal=prim,
            retried=warm is not None and i > 0,
        )
        return res, {"x": w, "lam_x": lx, "lam_a": la}
