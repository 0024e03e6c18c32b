"""Warm re-plans by primal-dual Newton steps on a fixed KKT pattern (docs/MPC.md, "Re-plans
by Newton steps on a fixed KKT pattern").

:class:`WindowNewton` takes the place of IPOPT's warm re-solve of a re-plan window
(:class:`~ocp.reduced.ReducedWindow`) with the same iteration IPOPT makes from a warm start:
primal-dual interior-point Newton steps on the barrier problem at the warm barrier
parameter (``warm_mu_init``), inequality rows through slacks, variable bounds and slack
bounds through their bound multipliers, fraction-to-the-boundary steps -- and the same
stop, at the first iterate (one at least) whose every row is within half the plan check's
tolerance of its bounds (:class:`~ocp.replan.CheckStop`'s rule). What it does without:

* no IPOPT call, so nothing of IPOPT's per-call set-up (its algorithm objects, MUMPS'
  symbolic analysis, the first evaluations: ~5 ms of CPU per warm window, measured);
* the KKT matrix ``[[W + Sigma_x + delta_w I, J^T], [J, -D]]`` (the free variables, every
  row; ``D`` is the inverse slack weight of an inequality row, ``DELTA_C`` of an equality
  row) has the same sparsity pattern in every re-plan, so its pattern, its map from the
  derivatives' nonzeros and its ordering and symbolic LDL^T factorisation (no pivoting,
  the AMD ordering of PyPI's ``qdldl``) are built once; a step costs one numeric
  factorisation, its inertia (the number of negative pivots; ``delta_w`` raised until it
  is the number of rows, as IPOPT's inertia correction does) and a few solves of
  iterative refinement against the matrix without the regularisations. These run in the
  compiled kernel of :mod:`ocp.kkt_ldl` (the assembly, a supernodal factorisation with
  the inertia counted as it goes, the refined solves and the direction's vector algebra:
  0.8-0.9 ms of CPU per factorisation on the N = 20 window, against 1.7-1.9 ms for QDLDL's
  and 5-6 ms for MUMPS', its analysis included); without a C compiler (or with
  ``kernel=False``) QDLDL factorises and numpy does the rest.

Two cheap extra solves through the same factorisation: on the first step from the warm
start, when the fraction to the boundary cuts it short (friction cones near their bounds
on the central path, where the linearised complementarity overshoots), Mehrotra's
second-order correction of the complementarity targets, the longer of the two steps
taken; and, once the rows' violation is below ``CORRECT_BELOW``, one chord step on the
rows' residual before the next Newton step (which usually makes the stop: on the
benchmark's windows 2-3 Newton steps instead of IPOPT's 3).

There is no line search: a window whose iterate does not pass the stop within
``max_iter`` steps (or leaves the finite numbers) is handed back unsolved, and the caller
solves it with IPOPT from the same warm start (:meth:`ocp.reduced.ReducedWindow.solve`).
What is handed over is still decided by the plan check on the returned point.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import cached_property
from types import SimpleNamespace

import numpy as np

from casroll.codegen.loader import DirectFunction

__all__ = ["NewtonResult", "WindowNewton"]

log = logging.getLogger("ocp.window_newton")

#: Fraction to the boundary (IPOPT's ``tau_min``): a step keeps this share of every slack.
TAU = 0.99
#: The warm start's push into the bounds (IPOPT's ``warm_start_bound_push`` /
#: ``warm_start_mult_bound_push`` of the re-planner's warm solves; ``bound_frac`` 1e-3).
BOUND_PUSH, BOUND_FRAC, MULT_PUSH = 1e-9, 1e-3, 1e-9
#: Regularisation of the equality rows in the factorised matrix (removed again by the
#: iterative refinement against the unregularised system).
DELTA_C = 1e-6
#: A shift of the free variables' diagonal always in the factorised matrix (a variable
#: with neither curvature nor a bound would otherwise give a zero pivot before the rows
#: that fix it; removed again by the iterative refinement).
DELTA_W_MIN = 1e-8
#: The first Hessian shift tried when the inertia is wrong, and its growth per retry.
DELTA_W0, DELTA_W_GROWTH, DELTA_W_TRIES = 1e-4, 10.0, 6
#: Steps of iterative refinement at most, and the relative residual that ends them.
REFINE_STEPS, REFINE_TOL = 10, 1e-12
#: After a Newton step whose rows are violated by at most this, one correction step
#: through the same factorisation (the rows' residual only: a chord step) before the next
#: Newton step.
CORRECT_BELOW = 1e-3
#: IPOPT's ``kappa_sigma``: bound multipliers kept within [mu / (k s), k mu / s].
KAPPA_SIGMA = 1e10


@dataclass(frozen=True)
class NewtonResult:
    """One :meth:`WindowNewton.solve`: the point ``x``, its multipliers ``lam_x``,
    ``lam_g`` (CasADi's signs: positive at an upper bound), the cost ``f``, the number of
    Newton steps, whether the stop's rule was met (``passed``) and, if not, why."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    f: float
    iterations: int
    #: Correction steps through the last factorisation (``CORRECT_BELOW``).
    corrections: int
    passed: bool
    reason: str = ""
    #: Hessian shifts used by the inertia correction (0.0 when none was needed).
    delta_w: tuple = ()


@dataclass(eq=False)
class _Pattern:
    """The KKT pattern of one set of free variables (built once, reused every re-plan):
    the upper triangle of the symmetric matrix in CSC (``upper``, its values rewritten
    in place), the map from the sources (the derivatives' nonzeros and the diagonals) to
    its nonzeros, and QDLDL's solver (its ordering and symbolic factorisation, made at
    the first numeric values)."""

    free: np.ndarray  # the free variables' indices
    hsel: np.ndarray  # the Hessian's nonzeros with both indices free
    jsel: np.ndarray  # the Jacobian's nonzeros in free columns
    scatter: object  # scipy.sparse (nnz U x sources): U's nonzeros from the sources
    upper: object  # scipy.sparse.csc_matrix, the upper triangle
    eq_diag: np.ndarray  # positions in U's nonzeros of the rows' diagonal
    x_diag: np.ndarray  # ... and of the free variables' diagonal
    full: object  # scipy.sparse.csc_matrix, the whole symmetric matrix (the residuals)
    full_src: np.ndarray  # its nonzeros' positions in ``upper``'s
    src_u: np.ndarray  # each source's nonzero in ``upper``
    solver: object = None  # qdldl.Solver (set by WindowNewton.pattern)
    #: the compiled assembly, factorisation and refined solves (ocp.kkt_ldl.KKTKernel;
    #: None: QDLDL and numpy do them)
    kernel: object = None
    reg_key: bytes = b""  # the equality rows the kernel's regularisations were set for


class WindowNewton:
    """Warm primal-dual Newton steps on an NLP given by its derivative Functions
    (module docstring).

    Parameters
    ----------
    derivatives : dict
        ``jac_g (x, p) -> (g, J)``, ``grad_f (x, p) -> (f, grad f)``, ``hess_lag (x, p,
        lam_f, lam_g) -> triu(H)``: the Functions IPOPT is given
        (:meth:`ocp.collocation.Transcription.nlp`).
    mu : float
        The barrier parameter (the re-planner's ``warm_mu_init``).
    tol : float
        The stop: every row within ``tol`` of its bounds (half the plan check's tolerance).
    max_iter : int
        Newton steps at most.
    rows : casadi.Function, optional
        ``(x, p) -> g`` alone (the stop's checks need no Jacobian); default ``jac_g``.
    kernel : bool
        Assemble, factorise and solve the KKT systems in the compiled kernel
        (:class:`~ocp.kkt_ldl.KKTKernel`, on QDLDL's ordering); False, or no C compiler:
        QDLDL's numeric factorisation and numpy.
    """

    _warned = False  # the missing kernel logged once per process

    def __init__(
        self,
        derivatives: dict,
        mu: float,
        tol: float,
        max_iter: int = 5,
        rows=None,
        kernel: bool = True,
    ) -> None:
        for name, v in (("mu", mu), ("tol", tol)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"WindowNewton: {name} must be a finite number > 0, got {v!r}")
        if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
            raise ValueError(f"WindowNewton: max_iter must be an integer >= 1, got {max_iter!r}")
        self.mu, self.tol, self.max_iter = float(mu), float(tol), int(max_iter)
        self.kernel = bool(kernel)
        self._fns = {**derivatives, "rows": derivatives["jac_g"] if rows is None else rows}
        jac = derivatives["jac_g"]
        self.n, self.m = jac.size1_in(0), jac.size1_out(0)
        Js = jac.sparsity_out(1)
        self._jr, self._jc = (np.asarray(a, dtype=np.int64) for a in Js.get_triplet())
        Hs = derivatives["hess_lag"].sparsity_out(0)
        self._hr, self._hc = (np.asarray(a, dtype=np.int64) for a in Hs.get_triplet())
        self._patterns: dict[bytes, _Pattern] = {}

    @cached_property
    def _jac(self) -> DirectFunction:
        return DirectFunction(self._fns["jac_g"])

    @cached_property
    def _rows(self) -> DirectFunction:
        return DirectFunction(self._fns["rows"])

    @cached_property
    def _grad(self) -> DirectFunction:
        return DirectFunction(self._fns["grad_f"])

    @cached_property
    def _hess(self) -> DirectFunction:
        return DirectFunction(self._fns["hess_lag"])

    def setup(self) -> None:
        """Bind the derivative Functions' buffers now (else at the first solve)."""
        self._jac, self._grad, self._hess, self._rows  # noqa: B018

    # ------------------------------------------------------------------ the pattern
    def prepare(self, fixed: np.ndarray) -> None:
        """Build the KKT pattern for the variables ``fixed`` (a mask), its ordering and
        symbolic factorisation now, so that the first warm solve pays none of it."""
        self._pattern(~np.asarray(fixed, bool))

    def _pattern(self, free_mask: np.ndarray) -> _Pattern:
        """The KKT pattern, its scatter map and its symbolically factorised linear solver
        for the free variables ``free_mask`` (cached: the same in every re-plan)."""
        key = np.packbits(free_mask).tobytes()
        pat = self._patterns.get(key)
        if pat is None:
            import qdldl

            pat = self._patterns[key] = self._build_pattern(free_mask)
            # QDLDL's ordering and symbolic factorisation, on a stand-in matrix of the same
            # pattern (unit diagonal, minus one on the rows: quasi-definite)
            U = pat.upper
            U.data[:] = 0.0
            U.data[pat.x_diag] = 1.0
            U.data[pat.eq_diag] = -1.0
            pat.solver = qdldl.Solver(U, upper=True)
            if self.kernel:
                pat.kernel = self._kernel(pat)
        return pat

    def _kernel(self, pat: _Pattern, supernodal: bool = True):
        """The compiled kernel of ``pat`` on QDLDL's ordering (``supernodal``: its
        factorisation's form), or None (logged once) without a C compiler."""
        from casroll.codegen.errors import CompilerError

        from .kkt_ldl import KKTKernel, kernel_library

        try:
            lib = kernel_library()
        except (CompilerError, OSError) as exc:  # no compiler, an unwritable cache
            if not WindowNewton._warned:
                WindowNewton._warned = True
                log.warning("the KKT kernel is not compiled (%s): QDLDL factorises", exc)
            return None
        nh, nf, nj = pat.hsel.size, pat.free.size, pat.jsel.size
        hmap = np.full(self._hr.size, -1, dtype=np.int64)
        hmap[pat.hsel] = pat.src_u[:nh]
        jmap = np.full(self._jr.size, -1, dtype=np.int64)
        jmap[pat.jsel] = pat.src_u[nh + nf : nh + nf + nj]
        sources = (hmap, pat.src_u[nh : nh + nf], jmap, pat.src_u[nh + nf + nj :])
        perm = np.asarray(pat.solver.factors()[2])
        reg = np.zeros(nf + self.m)
        return KKTKernel(pat.full, pat.full_src, perm, sources, reg, lib, supernodal)

    def _build_pattern(self, free_mask: np.ndarray) -> _Pattern:
        import scipy.sparse as sp

        free = np.flatnonzero(free_mask)
        nf, m = free.size, self.m
        pos = np.full(self.n, -1, dtype=np.int64)
        pos[free] = np.arange(nf)
        hr, hc, jr, jc = self._hr, self._hc, self._jr, self._jc
        hsel = np.flatnonzero((pos[hr] >= 0) & (pos[hc] >= 0))
        jsel = np.flatnonzero(pos[jc] >= 0)
        a, b = pos[hr[hsel]], pos[hc[hsel]]
        nh, nj = hsel.size, jsel.size
        diag = np.arange(nf)
        cdiag = nf + np.arange(m)
        # the upper triangle: H's (min, max), the diagonals, J^T's (column, n_f + row)
        rows = np.concatenate([np.minimum(a, b), diag, pos[jc[jsel]], cdiag])
        cols = np.concatenate([np.maximum(a, b), diag, nf + jr[jsel], cdiag])
        src = np.arange(nh + nf + nj + m)
        nk = nf + m
        keys = cols * nk + rows  # column-major order: CSC's nonzero order
        uniq, inv = np.unique(keys, return_inverse=True)
        scatter = sp.csr_matrix((np.ones(src.size), (inv, src)), shape=(uniq.size, src.size))
        r_u, c_u = uniq % nk, uniq // nk
        indptr = np.searchsorted(c_u, np.arange(nk + 1))
        upper = sp.csc_matrix((np.zeros(uniq.size), r_u, indptr), shape=(nk, nk))
        eq_diag = np.searchsorted(uniq, cdiag * nk + cdiag)
        x_diag = np.searchsorted(uniq, diag * nk + diag)
        # the whole symmetric matrix: each upper nonzero, and its mirror off the diagonal
        k = np.arange(uniq.size)
        off = r_u != c_u
        fr, fc = np.concatenate([r_u, c_u[off]]), np.concatenate([c_u, r_u[off]])
        fk = np.concatenate([k, k[off]])
        order = np.lexsort((fr, fc))
        fr, fc, full_src = fr[order], fc[order], fk[order]
        full = sp.csc_matrix(
            (np.zeros(fr.size), fr, np.searchsorted(fc, np.arange(nk + 1))), shape=(nk, nk)
        )
        return _Pattern(free, hsel, jsel, scatter, upper, eq_diag, x_diag, full, full_src, inv)

    # ------------------------------------------------------------------ the iteration
    def solve(self, x0, lam_x0, lam_g0, lbx, ubx, lbg, ubg, p) -> NewtonResult:
        """Newton steps from the warm point ``(x0, lam_x0, lam_g0)`` until every row is
        within ``tol`` of ``[lbg, ubg]`` (after one step at least) or ``max_iter`` steps;
        variables fixed by ``lbx == ubx`` stay fixed."""
        mu, m = self.mu, self.m
        lbx, ubx = np.asarray(lbx, float), np.asarray(ubx, float)
        lbg, ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        fixed = lbx == ubx
        pat = self._pattern(~fixed)
        free = pat.free
        nf = free.size
        # the free variables' bounds, the inequality rows (slacks) and their bounds
        xl, xu = lbx[free], ubx[free]
        hl, hu = np.isfinite(xl), np.isfinite(xu)
        eq = lbg == ubg
        ineq = np.flatnonzero(~eq)
        sl, su = lbg[ineq], ubg[ineq]
        gl, gu = np.isfinite(sl), np.isfinite(su)
        x = np.clip(np.asarray(x0, float), lbx, ubx)
        x[fixed] = lbx[fixed]
        xf = _push(x[free], xl, xu, hl, hu)
        x[free] = xf
        lx = np.asarray(lam_x0, float)[free]
        zl = np.where(hl, np.maximum(-lx, MULT_PUSH), 0.0)
        zu = np.where(hu, np.maximum(lx, MULT_PUSH), 0.0)
        y = np.array(lam_g0, float)
        J, G, Hf, R = self._jac, self._grad, self._hess, self._rows
        R.in_np[0][:] = x
        R.in_np[1][:] = p
        R.call()
        g_fresh = True  # R's buffers hold the rows at x (the loop's first check reads them)
        s = _push(R.out_np[0][ineq].copy(), sl, su, gl, gu)
        J.in_np[1][:] = p
        Jnz = None  # the Jacobian's nonzeros at the last step's point
        yi = y[ineq]
        vl = np.where(gl, np.maximum(-yi, MULT_PUSH), 0.0)
        vu = np.where(gu, np.maximum(yi, MULT_PUSH), 0.0)
        G.in_np[1][:] = p
        Hf.in_np[1][:] = p
        Hf.in_np[2][:] = 1.0
        tol = self.tol
        k, shifts, corrections = 0, [], 0
        sig_s = None  # the slacks' weights of the last factorisation (None: none yet)
        corrected = False  # the last factorisation's correction step taken
        # the four bounds' masks stacked once: a step length is one reduction over them
        has_all = np.concatenate([hl, hu, gl, gu])

        def done(passed: bool, reason: str):  # the result at the loop's current point
            return self._result(
                x, zl, zu, y, f, gf, Jnz, free, fixed, k, corrections, passed, reason, shifts
            )

        while True:
            if not g_fresh:
                R.in_np[0][:] = x
                R.call()
            g_fresh = False
            g = R.out_np[0]
            G.in_np[0][:] = x
            G.call()
            f, gf = float(G.out_np[0][0]), G.out_np[1]
            if not (np.all(np.isfinite(g)) and math.isfinite(f)):
                return done(False, "a non-finite iterate")
            viol = float(np.max(np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)))
            if k >= 1 and viol <= tol:
                return done(True, "")
            if sig_s is not None and not corrected and viol <= CORRECT_BELOW:
                # the rows' residual through the last factorisation (a chord step: the
                # stationarity and the bound multipliers kept), then the check again
                corrected = True
                r = lbg - g
                r[ineq] = s - g[ineq]
                sol = self._refined(np.concatenate([np.zeros(nf), r]))
                if sol is not None:
                    dx, dy = sol[:nf], sol[nf:]
                    ds = dy[ineq] / sig_s
                    a = _max_step(
                        np.concatenate(
                            [_gap(xf, xl, hl), _gap(xu, xf, hu), _gap(s, sl, gl), _gap(su, s, gu)]
                        ),
                        np.concatenate([dx, -dx, ds, -ds]),
                        has_all,
                    )
                    if a == 1.0:
                        xf = xf + dx
                        x[free] = xf
                        s, y = s + ds, y + dy
                        corrections += 1
                        continue
            if k >= self.max_iter:
                return done(False, f"a row violated by {viol:.3g} after {k} steps")
            J.in_np[0][:] = x
            J.call()
            Jnz = J.out_np[1]
            Hf.in_np[0][:] = x
            Hf.in_np[3][:] = y
            Hf.call()
            # barrier terms: the variables' and the slacks' primal-dual weights
            dl, du = _gap(xf, xl, hl), _gap(xu, xf, hu)
            sdl, sdu = _gap(s, sl, gl), _gap(su, s, gu)
            sig_x = zl / dl + zu / du
            sig_s = vl / sdl + vu / sdu
            dvec = np.full(m, DELTA_C)
            dvec[ineq] = 1.0 / sig_s
            dw = self._factorise(pat, Hf.out_np[0], sig_x, Jnz, dvec, eq)
            step = None

            c = SimpleNamespace(
                gf=gf[free], g=g, lbg=lbg, s=s, ineq=ineq, sig_s=sig_s, nf=nf, m=m,
                dl=dl, du=du, sdl=sdl, sdu=sdu, zl=zl, zu=zu, vl=vl, vu=vu,
                hl=hl, hu=hu, gl=gl, gu=gu, has_all=has_all, ptrs=None,
            )  # fmt: skip
            if dw is not None:
                step = self._direction(c, mu, mu, mu, mu)
            if step is not None and step[0] < 1.0 and k == 0:
                # the first step from the warm start, cut short by the fraction to the
                # boundary (cones near their bounds on the central path, where the linearised
                # complementarity overshoots): Mehrotra's second-order correction of the
                # complementarity targets (the product of the step's own slack and
                # multiplier changes), through the same matrix; the longer step is taken
                _, _, dx, _, ds, dzl, dzu, dvl, dvu = step
                second = self._direction(
                    c, mu - dx * dzl, mu + dx * dzu, mu - ds * dvl, mu + ds * dvu
                )
                if second is not None and second[0] > step[0]:
                    step = second
            if step is None:
                return done(False, "the KKT matrix's inertia could not be corrected")
            shifts.append(dw)
            corrected = False
            ap, ad, dx, yp, ds, dzl, dzu, dvl, dvu = step
            xf = xf + ap * dx
            x[free] = xf
            s = s + ap * ds
            y = y + ap * (yp - y)
            zl, zu = zl + ad * dzl, zu + ad * dzu
            vl, vu = vl + ad * dvl, vu + ad * dvu
            # IPOPT's safeguard of the bound multipliers against the new slacks
            zl = _kappa(zl, _gap(xf, xl, hl), hl, mu)
            zu = _kappa(zu, _gap(xu, xf, hu), hu, mu)
            vl = _kappa(vl, _gap(s, sl, gl), gl, mu)
            vu = _kappa(vu, _gap(su, s, gu), gu, mu)
            k += 1

    def _direction(self, c, mxl, mxu, msl, msu):
        """The Newton step through the last factorisation for the complementarity targets
        ``(x - l) z_l = mxl``, ``(u - x) z_u = mxu`` and the slacks' ``msl``, ``msu``, with
        its largest primal and dual step lengths: ``(a_p, a_d, dx, y+, ds, dz_l, dz_u, dv_l,
        dv_u)``, or None."""
        if not isinstance(self._last, tuple):  # the compiled kernel: its vector algebra too
            return self._direction_kernel(c, self._last, mxl, mxu, msl, msu)
        return self._direction_numpy(c, mxl, mxu, msl, msu, self._refined)

    @staticmethod
    def _direction_numpy(c, mxl, mxu, msl, msu, solve):
        """:meth:`_direction` in numpy, the system solved by ``solve(rhs)``."""
        nf, ineq, sig_s = c.nf, c.ineq, c.sig_s
        hl, hu, gl, gu = c.hl, c.hu, c.gl, c.gu
        dl, du, sdl, sdu = c.dl, c.du, c.sdl, c.sdu
        bs = np.where(gl, msl / sdl, 0.0) - np.where(gu, msu / sdu, 0.0)
        rhs = np.empty(nf + c.m)
        rhs[:nf] = -(c.gf - np.where(hl, mxl / dl, 0.0) + np.where(hu, mxu / du, 0.0))
        r = c.lbg - c.g  # equality rows: lbg == ubg
        r[ineq] = c.s - c.g[ineq] + bs / sig_s
        rhs[nf:] = r
        sol = solve(rhs)
        if sol is None:
            return None
        dx, yp = sol[:nf], sol[nf:]
        ds = (yp[ineq] + bs) / sig_s
        zl, zu, vl, vu = c.zl, c.zu, c.vl, c.vu
        dzl = np.where(hl, mxl / dl - zl - zl / dl * dx, 0.0)
        dzu = np.where(hu, mxu / du - zu + zu / du * dx, 0.0)
        dvl = np.where(gl, msl / sdl - vl - vl / sdl * ds, 0.0)
        dvu = np.where(gu, msu / sdu - vu + vu / sdu * ds, 0.0)
        # the largest steps over the four bounds at once (the least of the four ratios)
        has = c.has_all
        slack_p = np.concatenate([dl, du, sdl, sdu])
        slack_d = np.concatenate([zl, zu, vl, vu])
        ap = _max_step(slack_p, np.concatenate([dx, -dx, ds, -ds]), has)
        ad = _max_step(slack_d, np.concatenate([dzl, dzu, dvl, dvu]), has)
        return ap, ad, dx, yp, ds, dzl, dzu, dvl, dvu

    def _direction_kernel(self, c, K, mxl, mxu, msl, msu):
        """:meth:`_direction` with its vector algebra in the kernel's C (``ipm_rhs``,
        ``ipm_post``: the numpy form's operations in its order, so the same numbers)."""
        nf, ni, m = c.nf, c.ineq.size, c.m
        if c.ptrs is None:  # the step's arrays' addresses, once for its directions
            arr = [c.ineq, c.hl, c.hu, c.gl, c.gu, c.gf, c.g, c.lbg, c.s, c.sig_s]
            arr += [c.dl, c.du, c.sdl, c.sdu, c.zl, c.zu, c.vl, c.vu]
            arr = [np.ascontiguousarray(a) for a in arr]
            c.keep = arr  # the arrays stay alive while their addresses are used
            c.ptrs = [a.ctypes.data for a in arr]
        P = c.ptrs
        tg = []
        for t, size in ((mxl, nf), (mxu, nf), (msl, ni), (msu, ni)):
            if np.ndim(t) == 0:
                t = None if t == self.mu else np.full(size, float(t))
            else:
                t = np.ascontiguousarray(t, float)
            tg.append(t)
        tp = [None if t is None else t.ctypes.data for t in tg]
        rhs, bs = np.empty(nf + m), np.empty(ni)
        lib = K.lib
        lib.ipm_rhs(nf, ni, m, *P[:14], *tp, self.mu, rhs.ctypes.data, bs.ctypes.data)
        sol = K.solve(rhs, REFINE_STEPS, REFINE_TOL)
        if sol is None:
            return None
        out = np.empty(2 * nf + 3 * ni + 2)
        ds, dzl, dzu = out[:ni], out[ni : ni + nf], out[ni + nf : ni + 2 * nf]
        dvl = out[ni + 2 * nf : 2 * ni + 2 * nf]
        dvu = out[2 * ni + 2 * nf : 3 * ni + 2 * nf]
        steps = out[3 * ni + 2 * nf :]
        o = out.ctypes.data
        lib.ipm_post(
            nf, ni, *P[:5], sol.ctypes.data, bs.ctypes.data, P[9], *P[10:18], *tp,
            self.mu, TAU, o, o + 8 * ni, o + 8 * (ni + nf), o + 8 * (ni + 2 * nf),
            o + 8 * (2 * ni + 2 * nf), o + 8 * (3 * ni + 2 * nf),
        )  # fmt: skip
        return float(steps[0]), float(steps[1]), sol[:nf], sol[nf:], ds, dzl, dzu, dvl, dvu

    def _factorise(self, pat: _Pattern, H, sig_x, Jnz, dvec, eq) -> float | None:
        """Factorise the KKT matrix of the Hessian's nonzeros ``H``, the barrier weights
        ``sig_x``, the Jacobian's nonzeros ``Jnz`` and the rows' ``dvec`` with its inertia
        corrected (``delta_w`` raised until there is one negative pivot per row); the
        shift used, or None. Keeps the matrix without the regularisations
        :data:`DELTA_C`, :data:`DELTA_W_MIN` for :meth:`_refined`."""
        K = pat.kernel
        if K is None:
            src = np.concatenate([H[pat.hsel], sig_x + DELTA_W_MIN, Jnz[pat.jsel], -dvec])
            return self._factorise_qdldl(pat, src, sig_x.size, eq)
        key = np.packbits(eq).tobytes()
        if key != pat.reg_key:  # the regularisations the refinement removes
            reg = np.zeros(K.n)
            reg[: sig_x.size] = DELTA_W_MIN
            reg[sig_x.size :][eq] = -DELTA_C
            K.set_reg(reg)
            pat.reg_key = key
        xd = sig_x + DELTA_W_MIN
        cd = -dvec
        dw = 0.0
        for attempt in range(DELTA_W_TRIES + 1):
            if attempt:
                step = DELTA_W0 if attempt == 1 else dw * (DELTA_W_GROWTH - 1.0)
                dw += step
                xd = xd + step
            # -1: a zero pivot; -2: more negative pivots than rows (ended early)
            if K.factorise(H, xd, Jnz, cd, self.m) == self.m:
                self._last = K
                return dw
        return None

    def _factorise_qdldl(self, pat: _Pattern, src, nf: int, eq) -> float | None:
        """:meth:`_factorise` by QDLDL on the sources ``src`` (no compiled kernel)."""
        nh = pat.hsel.size
        dw = 0.0
        U = pat.upper
        for attempt in range(DELTA_W_TRIES + 1):
            if attempt:
                step = DELTA_W0 if attempt == 1 else dw * (DELTA_W_GROWTH - 1.0)
                dw += step
                src = src.copy()
                src[nh : nh + nf] += step
            U.data[:] = pat.scatter @ src
            try:
                pat.solver.update(U, upper=True)
            except (ValueError, RuntimeError):  # a zero pivot: QDLDL's "not quasi-definite"
                continue
            if int(np.count_nonzero(pat.solver.factors()[1] < 0)) == self.m:
                break
        else:
            return None
        vals = U.data.copy()
        vals[pat.eq_diag[eq]] += DELTA_C  # the regularisations removed (not delta_w)
        vals[pat.x_diag] -= DELTA_W_MIN
        pat.full.data[:] = vals[pat.full_src]
        self._last = (pat.solver.solve, pat.full)
        return dw

    def _refined(self, rhs) -> np.ndarray | None:
        """The solution of the last factorised system (without the regularisations) by
        iterative refinement; None if not finite."""
        if not isinstance(self._last, tuple):  # the compiled kernel
            return self._last.solve(rhs, REFINE_STEPS, REFINE_TOL)
        solve, K0 = self._last
        sol = solve(rhs)
        scale = max(1.0, float(np.abs(rhs).max()))
        for _ in range(REFINE_STEPS):
            res = rhs - K0 @ sol
            if not np.abs(res).max() > REFINE_TOL * scale:
                break
            sol = sol + solve(res)
        return sol if np.all(np.isfinite(sol)) else None

    def _result(self, x, zl, zu, y, f, gf, Jnz, free, fixed, k, nc, passed, reason, shifts):
        lam_x = np.zeros(self.n)
        lam_x[free] = zu - zl
        # a fixed variable's multiplier: minus its Lagrangian gradient (IPOPT's, for
        # variables it treats as parameters), with the Jacobian of the last step's point
        # (the next window's warm start reads only the free variables')
        if Jnz is not None:
            jty = np.bincount(self._jc, weights=Jnz * y[self._jr], minlength=self.n)
            lam_x[fixed] = -(gf[fixed] + jty[fixed])
        return NewtonResult(x.copy(), lam_x, y.copy(), f, k, nc, passed, reason, tuple(shifts))


def _push(v, lo, hi, has_lo, has_hi) -> np.ndarray:
    """``v`` moved strictly inside its finite bounds (IPOPT's warm-start bound push)."""
    lo0, hi0 = np.where(has_lo, lo, 0.0), np.where(has_hi, hi, 0.0)
    width = np.where(has_lo & has_hi, hi0 - lo0, np.inf)
    pl = np.minimum(BOUND_PUSH * np.maximum(1.0, np.abs(lo0)), BOUND_FRAC * width)
    pu = np.minimum(BOUND_PUSH * np.maximum(1.0, np.abs(hi0)), BOUND_FRAC * width)
    v = np.where(has_lo, np.maximum(v, lo0 + pl), v)
    return np.where(has_hi, np.minimum(v, hi0 - pu), v)


def _gap(hi, lo, has) -> np.ndarray:
    """``hi - lo`` where ``has`` (a finite bound), else 1."""
    return np.where(has, hi - lo, 1.0)


def _max_step(slack, step, has, tau: float = TAU) -> float:
    """The largest ``a <= 1`` with ``slack + a step >= (1 - tau) slack`` where ``has``."""
    neg = has & (step < 0)
    if not np.any(neg):
        return 1.0
    return float(min(1.0, np.min(-tau * slack[neg] / step[neg])))


def _kappa(z, slack, has, mu) -> np.ndarray:
    lo, hi = mu / (KAPPA_SIGMA * slack), KAPPA_SIGMA * mu / slack
    return np.where(has, np.clip(z, lo, hi), 0.0)
