"""The re-plan window's KKT matrix assembled, factorised and solved in one compiled kernel.

:class:`~ocp.window_newton.WindowNewton` factorises a KKT matrix of the same sparsity
pattern in every step of every re-plan. :class:`KKTKernel` makes everything that does not
depend on the numbers once -- the fill-reducing ordering (AMD, read from QDLDL's symbolic
factorisation of the same pattern), the elimination tree, the pattern of every row of the
factor ``L`` and where each of its entries is stored -- and leaves to a small C library
(compiled once per machine, cached with the other compiled code) what does:

* the assembly: the Hessian's and the Jacobian's nonzeros, the variables' diagonal and the
  rows' diagonal written straight into the permuted matrix's nonzeros (each source added
  in the order of the numpy scatter it replaces: the same values, bitwise);
* the numeric LDL^T factorisation (no pivoting), row by row along the precomputed row
  patterns (QDLDL's algorithm without its per-call elimination-tree traversal), with the
  count of negative pivots (the inertia) made as it goes; a zero or non-finite pivot ends
  it;
* solves with iterative refinement against the matrix without the regularisations that
  make the pivots safe, in the permuted space.

It replaces QDLDL's numeric factorisation, its ``factors()`` read-out of the inertia (a
scipy matrix built per call), the numpy scatter and the Python refinement loop. Without a
C compiler :class:`~ocp.window_newton.WindowNewton` keeps QDLDL for all of it.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import logging
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from casroll.codegen.compiler import compiler_request, host_id, locked, resolve_compiler
from casroll.codegen.errors import CompilerError
from casroll.codegen.paths import cache_root

__all__ = ["KERNEL_FLAGS", "KKTKernel", "kernel_library"]

log = logging.getLogger("ocp.kkt_ldl")

#: Compile flags of the kernel (IEEE arithmetic: no ``-ffast-math``, no FMA contraction).
KERNEL_FLAGS = "-O3 -march=native -ffp-contract=off -fPIC -shared"

_C = r"""
#include <math.h>
#include <string.h>

/* The permuted upper triangle's values from the sources: Ax = 0, then each source added
   at its position (-1: not in the matrix), in the order H, x-diagonal, J, row diagonal. */
static void assemble(int nnz, double *Ax, int nh, const double *H, const int *hmap,
                     int nf, const double *xd, const int *xmap, int nj, const double *J,
                     const int *jmap, int m, const double *cd, const int *cmap) {
    int k;
    memset(Ax, 0, sizeof(double) * (size_t)nnz);
    for (k = 0; k < nh; k++) if (hmap[k] >= 0) Ax[hmap[k]] += H[k];
    for (k = 0; k < nf; k++) Ax[xmap[k]] += xd[k];
    for (k = 0; k < nj; k++) if (jmap[k] >= 0) Ax[jmap[k]] += J[k];
    for (k = 0; k < m; k++) Ax[cmap[k]] += cd[k];
}

/* Up-looking LDL^T of the permuted upper CSC matrix (Ap, Ai, Ax) along the row patterns
   (Rp, Rj: the columns of row k of L, increasing; Rpos: where L(k, j) is stored in L's
   columns Lp, Li, Lx). Returns the number of negative pivots; -1 for a zero or
   non-finite pivot; -2 as soon as there are more than max_neg negative pivots (the
   inertia is wrong whatever follows). y: n doubles of work, zero on entry and on exit. */
static int factor(int n, const int *Ap, const int *Ai, const double *Ax, const int *Lp,
                  const int *Li, double *Lx, const int *Rp, const int *Rj, const int *Rpos,
                  double *D, double *Dinv, double *y, int max_neg) {
    int k, p, t, neg = 0;
    for (k = 0; k < n; k++) {
        for (p = Ap[k]; p < Ap[k + 1]; p++) y[Ai[p]] += Ax[p];
        double d = y[k];
        y[k] = 0.0;
        for (t = Rp[k]; t < Rp[k + 1]; t++) {
            int j = Rj[t], end = Rpos[t];
            double yj = y[j];
            y[j] = 0.0;
            for (p = Lp[j]; p < end; p++) y[Li[p]] -= Lx[p] * yj;
            double l = yj * Dinv[j];
            Lx[end] = l;
            d -= l * yj;
        }
        /* y is zero again here: every entry of row k's pattern was read and cleared */
        if (!(d != 0.0) || !isfinite(d)) return -1;
        D[k] = d;
        Dinv[k] = 1.0 / d;
        neg += d < 0.0;
        if (neg > max_neg) return -2;
    }
    return neg;
}

/* The supernodal form (sn != NULL): the columns of L in supernodes (consecutive columns
   with one row structure), each a dense column-major panel of X (its rows: the block's
   own columns, then the rows below); left-looking, the updates from earlier supernodes
   as dense column operations scattered through precomputed local row indices. sn packs
   the symbolic data: a header of offsets into sn itself (KKTKernel._supernodes). */
typedef struct {
    int ns;
    const int *c0, *sz, *nr, *off, *sptr, *pT, *pa, *prel, *rel, *pmap, *srow, *sroff, *pb;
} sn_t;

static sn_t sn_unpack(const int *h) {
    sn_t S;
    S.ns = h[0];
    S.c0 = h + h[2]; S.sz = h + h[3]; S.nr = h + h[4]; S.off = h + h[5];
    S.sptr = h + h[6]; S.pT = h + h[7]; S.pa = h + h[8]; S.pb = h + h[9];
    S.prel = h + h[10]; S.rel = h + h[11]; S.pmap = h + h[12]; S.srow = h + h[13];
    S.sroff = h + h[14];
    return S;
}

static int sn_numeric(const sn_t *S, int nA, const double *Ax, double *X, int nX, double *D,
                      double *Dinv, double *tmp, int max_neg) {
    int p, s, q, i, j, t, neg = 0;
    memset(X, 0, sizeof(double) * (size_t)nX);
    for (p = 0; p < nA; p++) X[S->pmap[p]] += Ax[p];
    for (s = 0; s < S->ns; s++) {
        int c0 = S->c0[s], w = S->sz[s], nr = S->nr[s];
        double *F = X + S->off[s];
        for (q = S->sptr[s]; q < S->sptr[s + 1]; q++) {
            int T = S->pT[q], a = S->pa[q], m2 = S->pb[q] - a;
            const double *LT = X + S->off[T];
            int wT = S->sz[T], nrT = S->nr[T], cT = S->c0[T], m1 = nrT - a;
            const int *rl = S->rel + S->prel[q];
            for (j = 0; j < m2; j++) {
                for (i = j; i < m1; i++) tmp[i] = 0.0;
                for (t = 0; t < wT; t++) {
                    const double *Lt = LT + (size_t)t * nrT + a;
                    double f = Lt[j] * D[cT + t];
                    for (i = j; i < m1; i++) tmp[i] += Lt[i] * f;
                }
                double *Fc = F + (size_t)rl[j] * nr;
                for (i = j; i < m1; i++) Fc[rl[i]] -= tmp[i];
            }
        }
        for (j = 0; j < w; j++) {
            double *Fj = F + (size_t)j * nr;
            for (t = 0; t < j; t++) {
                const double *Ft = F + (size_t)t * nr;
                double f = Ft[j] * D[c0 + t];
                for (i = j; i < nr; i++) Fj[i] -= Ft[i] * f;
            }
            double d = Fj[j];
            if (!(d != 0.0) || !isfinite(d)) return -1;
            D[c0 + j] = d;
            Dinv[c0 + j] = 1.0 / d;
            neg += d < 0.0;
            if (neg > max_neg) return -2;
            for (i = j + 1; i < nr; i++) Fj[i] *= Dinv[c0 + j];
        }
    }
    return neg;
}

static void sn_solve(const sn_t *S, const double *X, const double *Dinv, int n, double *z) {
    int s, i, j;
    for (s = 0; s < S->ns; s++) {
        int c0 = S->c0[s], w = S->sz[s], nr = S->nr[s];
        const double *L = X + S->off[s];
        const int *rows = S->srow + S->sroff[s];
        for (j = 0; j < w; j++) {
            const double *Lj = L + (size_t)j * nr;
            double zj = z[c0 + j];
            for (i = j + 1; i < w; i++) z[c0 + i] -= Lj[i] * zj; /* the block's own rows */
            for (i = w; i < nr; i++) z[rows[i]] -= Lj[i] * zj;
        }
    }
    for (i = 0; i < n; i++) z[i] *= Dinv[i];
    for (s = S->ns - 1; s >= 0; s--) {
        int c0 = S->c0[s], w = S->sz[s], nr = S->nr[s];
        const double *L = X + S->off[s];
        const int *rows = S->srow + S->sroff[s];
        for (j = w - 1; j >= 0; j--) {
            const double *Lj = L + (size_t)j * nr;
            double acc = z[c0 + j];
            for (i = j + 1; i < w; i++) acc -= Lj[i] * z[c0 + i];
            for (i = w; i < nr; i++) acc -= Lj[i] * z[rows[i]];
            z[c0 + j] = acc;
        }
    }
}

int kkt_factor(int n, int nnz, const int *Ap, const int *Ai, double *Ax, const int *Lp,
               const int *Li, double *Lx, const int *Rp, const int *Rj, const int *Rpos,
               double *D, double *Dinv, double *y, int nh, const double *H,
               const int *hmap, int nf, const double *xd, const int *xmap, int nj,
               const double *J, const int *jmap, int m, const double *cd, const int *cmap,
               int max_neg, const int *sn, double *X, int nX) {
    assemble(nnz, Ax, nh, H, hmap, nf, xd, xmap, nj, J, jmap, m, cd, cmap);
    if (sn) {
        sn_t S = sn_unpack(sn);
        return sn_numeric(&S, nnz, Ax, X, nX, D, Dinv, y, max_neg);
    }
    return factor(n, Ap, Ai, Ax, Lp, Li, Lx, Rp, Rj, Rpos, D, Dinv, y, max_neg);
}

/* z = (L D L^T)^-1 z in place. */
static void ldl_solve(int n, const int *Lp, const int *Li, const double *Lx,
                      const double *Dinv, double *z) {
    int j, p;
    for (j = 0; j < n; j++) {
        double zj = z[j];
        for (p = Lp[j]; p < Lp[j + 1]; p++) z[Li[p]] -= Lx[p] * zj;
    }
    for (j = 0; j < n; j++) z[j] *= Dinv[j];
    for (j = n - 1; j >= 0; j--) {
        double zj = z[j];
        for (p = Lp[j]; p < Lp[j + 1]; p++) zj -= Lx[p] * z[Li[p]];
        z[j] = zj;
    }
}

/* The solution of (K - diag(reg)) x = b, K the factorised permuted matrix (upper CSC
   Ap, Ai, Ax, symmetric), by iterative refinement from the factorisation: at most
   `steps` corrections, until max|residual| <= tol * max(1, max|b|). b and x in the
   original order (perm: permuted index -> original). Work: w (3 n). Returns the number
   of corrections made, or -1 if x is not finite. */
int kkt_solve(int n, const int *Ap, const int *Ai, const double *Ax, const double *reg,
              const int *Lp, const int *Li, const double *Lx, const double *Dinv,
              const int *perm, const double *b, double *x, double *w, int steps,
              double tol, const int *sn, const double *X) {
    double *bp = w, *xp = w + n, *r = w + 2 * n;
    sn_t S;
    if (sn) S = sn_unpack(sn);
    double scale = 1.0;
    int i, j, p, s;
    for (i = 0; i < n; i++) {
        bp[i] = b[perm[i]];
        xp[i] = bp[i];
        if (fabs(bp[i]) > scale) scale = fabs(bp[i]);
    }
    if (sn) sn_solve(&S, X, Dinv, n, xp);
    else ldl_solve(n, Lp, Li, Lx, Dinv, xp);
    for (s = 0; s < steps; s++) {
        /* r = bp - (K - diag(reg)) xp */
        for (i = 0; i < n; i++) r[i] = bp[i] + reg[i] * xp[i];
        for (j = 0; j < n; j++) {
            double xj = xp[j], acc = 0.0;
            for (p = Ap[j]; p < Ap[j + 1]; p++) {
                int row = Ai[p];
                double a = Ax[p];
                r[row] -= a * xj;
                if (row != j) acc += a * xp[row];
            }
            r[j] -= acc;
        }
        double big = 0.0;
        for (i = 0; i < n; i++) if (!(fabs(r[i]) <= big)) big = fabs(r[i]);
        if (!(big > tol * scale)) break;
        if (sn) sn_solve(&S, X, Dinv, n, r);
        else ldl_solve(n, Lp, Li, Lx, Dinv, r);
        for (i = 0; i < n; i++) xp[i] += r[i];
    }
    int bad = 0;
    for (i = 0; i < n; i++) {
        x[perm[i]] = xp[i];
        bad |= !isfinite(xp[i]);
    }
    return bad ? -1 : s;
}

/* The interior-point direction's vector algebra around the solve (ocp.window_newton's
   _direction, the same operations in the same order as its numpy form): the right-hand
   side for the complementarity targets (mxl, mxu, msl, msu; NULL: the scalar mu), then,
   from the solution, the slacks' and bound multipliers' steps and the largest primal
   and dual step lengths within the fraction to the boundary tau. */
#define TGT(a, i) ((a) ? (a)[i] : mu)

void ipm_rhs(int nf, int ni, int m, const long long *ineq, const unsigned char *hl,
             const unsigned char *hu, const unsigned char *gl, const unsigned char *gu,
             const double *gf, const double *g, const double *lbg, const double *s,
             const double *sig_s, const double *dl, const double *du, const double *sdl,
             const double *sdu, const double *mxl, const double *mxu, const double *msl,
             const double *msu, double mu, double *rhs, double *bs) {
    int i;
    for (i = 0; i < ni; i++) {
        double a = gl[i] ? TGT(msl, i) / sdl[i] : 0.0;
        double b = gu[i] ? TGT(msu, i) / sdu[i] : 0.0;
        bs[i] = a - b;
    }
    for (i = 0; i < nf; i++) {
        double a = hl[i] ? TGT(mxl, i) / dl[i] : 0.0;
        double b = hu[i] ? TGT(mxu, i) / du[i] : 0.0;
        rhs[i] = -((gf[i] - a) + b);
    }
    double *r = rhs + nf;
    for (i = 0; i < m; i++) r[i] = lbg[i] - g[i];
    for (i = 0; i < ni; i++) {
        long long k = ineq[i];
        r[k] = (s[i] - g[k]) + bs[i] / sig_s[i];
    }
}

static void least_ratio(double *a, int n, const unsigned char *has, const double *slack,
                        const double *step, int neg_step, double tau) {
    int i;
    for (i = 0; i < n; i++) {
        double st = neg_step ? -step[i] : step[i];
        if (has[i] && st < 0.0) {
            double q = (-tau * slack[i]) / st;
            if (q < *a) *a = q;
        }
    }
}

void ipm_post(int nf, int ni, const long long *ineq, const unsigned char *hl,
              const unsigned char *hu, const unsigned char *gl, const unsigned char *gu,
              const double *sol, const double *bs, const double *sig_s, const double *dl,
              const double *du, const double *sdl, const double *sdu, const double *zl,
              const double *zu, const double *vl, const double *vu, const double *mxl,
              const double *mxu, const double *msl, const double *msu, double mu,
              double tau, double *ds, double *dzl, double *dzu, double *dvl, double *dvu,
              double *steps) {
    int i;
    const double *dx = sol, *yp = sol + nf;
    for (i = 0; i < ni; i++) ds[i] = (yp[ineq[i]] + bs[i]) / sig_s[i];
    for (i = 0; i < nf; i++) {
        dzl[i] = hl[i] ? (TGT(mxl, i) / dl[i] - zl[i]) - zl[i] / dl[i] * dx[i] : 0.0;
        dzu[i] = hu[i] ? (TGT(mxu, i) / du[i] - zu[i]) + zu[i] / du[i] * dx[i] : 0.0;
    }
    for (i = 0; i < ni; i++) {
        dvl[i] = gl[i] ? (TGT(msl, i) / sdl[i] - vl[i]) - vl[i] / sdl[i] * ds[i] : 0.0;
        dvu[i] = gu[i] ? (TGT(msu, i) / sdu[i] - vu[i]) + vu[i] / sdu[i] * ds[i] : 0.0;
    }
    double ap = 1.0, ad = 1.0;
    least_ratio(&ap, nf, hl, dl, dx, 0, tau);
    least_ratio(&ap, nf, hu, du, dx, 1, tau);
    least_ratio(&ap, ni, gl, sdl, ds, 0, tau);
    least_ratio(&ap, ni, gu, sdu, ds, 1, tau);
    least_ratio(&ad, nf, hl, zl, dzl, 0, tau);
    least_ratio(&ad, nf, hu, zu, dzu, 0, tau);
    least_ratio(&ad, ni, gl, vl, dvl, 0, tau);
    least_ratio(&ad, ni, gu, vu, dvu, 0, tau);
    steps[0] = ap;
    steps[1] = ad;
}
"""

_loaded: dict[str, ctypes.CDLL] = {}


def kernel_library(cc: str | None = None) -> ctypes.CDLL:
    """The compiled kernel (built once per machine and compiler, cached under the
    casroll cache's ``kkt`` folder; about a second of compiler). ``CompilerError`` when
    there is no working C compiler."""
    key = {
        "source": hashlib.sha256(_C.encode()).hexdigest(),
        "flags": KERNEL_FLAGS,
        "cc": compiler_request(cc),
        "host": host_id({"kernel": KERNEL_FLAGS}),
    }
    tag = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    folder = cache_root() / "kkt"
    path = folder / f"kkt_ldl_{tag}.so"
    if str(path) in _loaded:
        return _loaded[str(path)]
    folder.mkdir(parents=True, exist_ok=True)
    with locked(folder):
        if not path.is_file():
            _build(path, cc)
        lib = ctypes.CDLL(str(path))
    _declare(lib)
    _loaded[str(path)] = lib
    return lib


def _build(path: Path, cc: str | None) -> None:
    cmd, _, _ = resolve_compiler(cc)
    tic = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=".kkt-") as tmp:
        src, out = Path(tmp, "kkt_ldl.c"), Path(tmp, path.name)
        src.write_text(_C)
        args = [*cmd, *KERNEL_FLAGS.split(), str(src), "-o", str(out), "-lm"]
        run = subprocess.run(args, capture_output=True, text=True, check=False, timeout=300)
        if run.returncode != 0:
            tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
            raise CompilerError(f"building the KKT kernel failed: {' '.join(tail)}")
        os.replace(out, path)
    log.info("KKT kernel built in %.1f s, cached in %s", time.perf_counter() - tic, path.parent)


_I = ctypes.c_int
_P = ctypes.c_void_p


def _declare(lib: ctypes.CDLL) -> None:
    lib.kkt_factor.restype = _I
    lib.kkt_factor.argtypes = [_I, _I] + [_P] * 12 + [_I, _P, _P, _I, _P, _P, _I, _P, _P]
    lib.kkt_factor.argtypes += [_I, _P, _P, _I, _P, _P, _I]
    lib.ipm_rhs.restype = None
    lib.ipm_rhs.argtypes = [_I, _I, _I] + [_P] * 18 + [ctypes.c_double, _P, _P]
    lib.ipm_post.restype = None
    lib.ipm_post.argtypes = [_I, _I] + [_P] * 20 + [ctypes.c_double] * 2 + [_P] * 6
    lib.kkt_solve.restype = _I
    lib.kkt_solve.argtypes = [_I] + [_P] * 12 + [_I, ctypes.c_double, _P, _P]


def _i32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.intc)


class KKTKernel:
    """The factorisation and the solves of one KKT pattern (module docstring).

    Parameters
    ----------
    full : scipy.sparse.csc_matrix
        The whole symmetric pattern (both triangles), its nonzeros numbered by
        ``full_src`` (the index of each in the upper triangle's nonzeros).
    full_src : numpy.ndarray
        As above.
    perm : numpy.ndarray
        The fill-reducing ordering (position in the factorised matrix -> original index).
    sources : tuple of numpy.ndarray
        The upper triangle's nonzero fed by each source, in the order ``(Hessian
        nonzeros, free variables' diagonal, Jacobian nonzeros, rows' diagonal)``, ``-1``
        for a Hessian or Jacobian nonzero not in the matrix.
    reg : numpy.ndarray
        Per original index, the regularisation the refinement removes from the diagonal.
    lib : ctypes.CDLL
        :func:`kernel_library`.
    supernodal : bool
        The supernodal factorisation and solves (dense panels of consecutive columns
        with one row structure); False: row by row (the scalar up-looking form).
    """

    def __init__(self, full, full_src, perm, sources, reg, lib, supernodal: bool = True) -> None:
        import scipy.sparse as sp

        n = full.shape[0]
        perm = np.asarray(perm, dtype=np.int64)
        nu = int(np.max(full_src)) + 1
        # the permuted upper triangle, its nonzeros numbered by the original upper's
        F = sp.csc_matrix((full_src + 1.0, full.indices, full.indptr), shape=full.shape)
        T = sp.triu(F[perm][:, perm]).tocsc()
        T.sort_indices()
        if T.nnz != nu:
            raise RuntimeError(f"KKT kernel: {T.nnz} permuted nonzeros, {nu} expected")
        u_to_ax = np.empty(nu, dtype=np.int64)
        u_to_ax[np.rint(T.data).astype(np.int64) - 1] = np.arange(nu)
        self.n, self.nnz = n, nu
        self.Ap, self.Ai = _i32(T.indptr), _i32(T.indices)
        self.Ax = np.zeros(nu)
        self.maps = [
            _i32(np.where(np.asarray(s) >= 0, u_to_ax[np.maximum(s, 0)], -1)) for s in sources
        ]
        self.nh, self.nf, self.nj, self.m = (np.asarray(s).size for s in sources)
        self.perm = _i32(perm)
        self.reg = np.ascontiguousarray(np.asarray(reg, float)[perm])
        self._symbolic()
        self.supernodal = bool(supernodal)
        self._sn, self.X = self._supernodes() if self.supernodal else (None, np.zeros(1))
        self.D, self.Dinv = np.zeros(n), np.zeros(n)
        self.y, self.w = np.zeros(n), np.zeros(3 * n)
        if self.supernodal:
            self.y = np.zeros(max(n, self._sn_max_rows))
        self.lib = lib
        self._xd, self._cd = np.zeros(self.nf), np.zeros(self.m)
        # the fixed buffers' addresses, once (``ndarray.ctypes`` costs microseconds a call)
        d = _ptr
        hm, xm, jm, cm = self.maps
        self._f_head = (
            n, nu, d(self.Ap), d(self.Ai), d(self.Ax), d(self.Lp), d(self.Li), d(self.Lx),
            d(self.Rp), d(self.Rj), d(self.Rpos), d(self.D), d(self.Dinv), d(self.y), self.nh,
        )  # fmt: skip
        self._f_mid = (d(hm), self.nf, d(self._xd), d(xm), self.nj)
        sn = d(self._sn) if self._sn is not None else None
        self._f_tail = (d(jm), self.m, d(self._cd), d(cm))
        self._f_sn = (sn, d(self.X), int(self.X.size))
        self._s_head = (
            n, d(self.Ap), d(self.Ai), d(self.Ax), d(self.reg), d(self.Lp), d(self.Li),
            d(self.Lx), d(self.Dinv), d(self.perm),
        )  # fmt: skip
        self._w = d(self.w)
        #: the refinement's corrections in the last :meth:`solve`
        self.corrections = 0
        self._s_sn = (sn, d(self.X))

    def _symbolic(self) -> None:
        """The elimination tree, the row patterns of ``L`` and its column storage."""
        n, Ap, Ai = self.n, self.Ap.tolist(), self.Ai.tolist()
        parent, ancestor = [-1] * n, [-1] * n
        for k in range(n):
            for p in range(Ap[k], Ap[k + 1]):
                i = Ai[p]
                while i != -1 and i < k:
                    nxt = ancestor[i]
                    ancestor[i] = k
                    if nxt == -1:
                        parent[i] = k
                    i = nxt
        mark = [-1] * n
        rows: list[list[int]] = []
        for k in range(n):
            mark[k] = k
            pat = []
            for p in range(Ap[k], Ap[k + 1]):
                i = Ai[p]
                while i != -1 and i < k and mark[i] != k:
                    pat.append(i)
                    mark[i] = k
                    i = parent[i]
            pat.sort()
            rows.append(pat)
        counts = np.zeros(n, dtype=np.int64)
        Rj = np.fromiter((j for pat in rows for j in pat), dtype=np.int64)
        np.add.at(counts, Rj, 1)
        Lp = np.concatenate([[0], np.cumsum(counts)])
        Rp = np.concatenate([[0], np.cumsum([len(pat) for pat in rows])])
        # entry t of row k goes to the next free place of its column (rows in order)
        Rpos = np.empty(Rj.size, dtype=np.int64)
        Li = np.empty(int(Lp[-1]), dtype=np.int64)
        Rk = np.repeat(np.arange(n), np.diff(Rp))
        order = np.argsort(Rj, kind="stable")  # by column, rows increasing within one
        Rpos[order] = np.arange(Rj.size)
        Li[np.arange(Rj.size)] = Rk[order]
        self.Lp, self.Li, self.Lx = _i32(Lp), _i32(Li), np.zeros(int(Lp[-1]))
        self.Rp, self.Rj, self.Rpos = _i32(Rp), _i32(Rj), _i32(Rpos)
        self.L_nnz = int(Lp[-1])

    def _supernodes(self) -> tuple[np.ndarray, np.ndarray]:
        """The supernodes of ``L`` (fundamental: column ``j`` joins ``j + 1`` when its
        first row below the diagonal is ``j + 1`` and it has one entry more), their
        panels' places, the map of the matrix's nonzeros into them and, per supernode,
        the earlier ones that update it with the local rows they reach: packed in one int
        array for the C (``sn_unpack``), and the panels' storage."""
        n, Lp, Li = self.n, self.Lp.astype(np.int64), self.Li.astype(np.int64)
        cnt = np.diff(Lp)
        nxt = np.where(cnt > 0, Li[np.minimum(Lp[:-1], max(Li.size - 1, 0))], -1)
        join = np.zeros(n, bool)
        join[:-1] = (cnt[:-1] > 0) & (nxt[:-1] == np.arange(1, n)) & (cnt[:-1] == cnt[1:] + 1)
        c0 = np.flatnonzero(np.r_[True, ~join[:-1]])
        c1 = np.r_[c0[1:], n]
        sz = c1 - c0
        ns = c0.size
        rows = [np.r_[np.arange(a, b), Li[Lp[b - 1] : Lp[b]]] for a, b in zip(c0, c1, strict=True)]
        nr = np.array([r.size for r in rows], dtype=np.int64)
        off = np.r_[0, np.cumsum(nr * sz)]
        sn_of = np.repeat(np.arange(ns), sz)
        # the permuted upper triangle's entry (i, k), i <= k, is L's (k, i): column i
        Ap, Ai = self.Ap.astype(np.int64), self.Ai.astype(np.int64)
        kcol = np.repeat(np.arange(n), np.diff(Ap))
        pmap = np.empty(Ai.size, dtype=np.int64)
        for p, (i, k) in enumerate(zip(Ai.tolist(), kcol.tolist(), strict=True)):
            S = sn_of[i]
            loc = int(np.searchsorted(rows[S], k))
            pmap[p] = off[S] + (i - c0[S]) * nr[S] + loc
        # the updates: supernode T's rows below its block, grouped by the supernode whose
        # columns they are; each group updates that supernode's panel
        by_target: list[list[tuple]] = [[] for _ in range(ns)]
        for T in range(ns):
            r = rows[T]
            a = int(sz[T])
            while a < r.size:
                S = int(sn_of[r[a]])
                b = a + int(np.searchsorted(r[a:], c1[S]))
                rel = np.searchsorted(rows[S], r[a:])
                if not np.array_equal(rows[S][np.minimum(rel, nr[S] - 1)], r[a:]):
                    raise RuntimeError("KKT kernel: a supernode's rows outside its target's")
                by_target[S].append((T, a, b, rel))
                a = b
        pairs = [u for lst in by_target for u in lst]
        sptr = np.r_[0, np.cumsum([len(lst) for lst in by_target])]
        cols = zip(*pairs, strict=True) if pairs else ((),) * 4
        p_t, p_a, p_b, p_rel = (list(col) for col in cols)
        rel_all = np.concatenate(p_rel) if pairs else np.zeros(0, np.int64)
        prel = np.r_[0, np.cumsum([u.size for u in p_rel])][: len(pairs)]
        srow = np.concatenate(rows)
        sroff = np.r_[0, np.cumsum(nr)][:ns]
        # the C's order (sn_unpack): c0, sz, nr, off, sptr, pT, pa, pb, prel, rel, pmap,
        # srow, sroff
        parts = [
            c0, sz, nr, off[:ns], sptr,
            np.array(p_t, dtype=np.int64),
            np.array(p_a, dtype=np.int64),
            np.array(p_b, dtype=np.int64),
            prel, rel_all, pmap, srow, sroff,
        ]  # fmt: skip
        offsets = np.r_[0, np.cumsum([a.size for a in parts])][: len(parts)] + 15
        if offsets[-1] + parts[-1].size >= 2**31 or off[-1] >= 2**31:
            raise RuntimeError("KKT kernel: the supernodal data exceed 32-bit indices")
        header = np.r_[ns, len(pairs), offsets].astype(np.int64)
        self._sn_max_rows = int(nr.max()) if ns else 0
        self.n_supernodes = ns
        return _i32(np.concatenate([header, *parts])), np.zeros(int(off[-1]))

    def set_reg(self, reg) -> None:
        """The regularisation (per original index) that :meth:`solve` removes."""
        self.reg[:] = np.asarray(reg, float)[self.perm]

    def factorise(self, H, xdiag, J, cdiag, max_neg: int | None = None) -> int:
        """Assemble from the Hessian's nonzeros ``H``, the free variables' diagonal
        ``xdiag``, the Jacobian's nonzeros ``J`` and the rows' diagonal ``cdiag`` and
        factorise: the number of negative pivots; -1 for a zero or non-finite pivot; -2
        once there are more than ``max_neg`` negative pivots (default: no limit)."""
        np.copyto(self._xd, xdiag)
        np.copyto(self._cd, cdiag)
        H, J = np.ascontiguousarray(H, float), np.ascontiguousarray(J, float)
        lim = self.n if max_neg is None else int(max_neg)
        return self.lib.kkt_factor(
            *self._f_head, H.ctypes.data, *self._f_mid, J.ctypes.data, *self._f_tail, lim,
            *self._f_sn,
        )  # fmt: skip

    def solve(self, rhs, steps: int, tol: float) -> np.ndarray | None:
        """The refined solution of the last factorised matrix without ``reg`` (a new
        array), or None if it is not finite."""
        rhs = np.ascontiguousarray(rhs, float)
        x = np.empty(self.n)
        bad = self.lib.kkt_solve(
            *self._s_head, rhs.ctypes.data, x.ctypes.data, self._w, steps, tol, *self._s_sn
        )
        self.corrections = bad
        return None if bad < 0 else x


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data
