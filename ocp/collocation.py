"""Direct collocation, generic: collocation points and matrices, and a transcription.

Nothing here knows about arms or contacts. A problem is given by one *point function*,
explicit or implicit::

    point(x[nx], w[nw], t[1], r[nr], p[np])         -> (xdot[nx], L[1], g[ng], g_end[ne])
    point(x[nx], xp[nx], w[nw], t[1], r[nr], p[np]) -> (res[nres], L[1], g[ng], g_end[ne])

``x`` the differential states, ``xp`` the time derivative of the state polynomial at the
point, ``w`` the algebraic variables (controls, forces, ... -- one value per collocation
point), ``t`` the time [s], ``r`` data attached to each collocation point (e.g. a
reference sample), ``p`` global parameters; ``xdot`` the ODE right-hand side (the explicit
form is the implicit one with ``res = xp - xdot``), ``res`` residuals that must vanish
(fewer than ``nx`` when some states are integrated controls: a double integrator
``p'' = u`` can be ``res = p' - v`` with ``u = v'`` read off the polynomial),
``L`` the running cost (integrated by the collocation quadrature) and ``g`` the path
constraints enforced at every collocation point, ``g_end`` path constraints enforced once
per interval, at its last collocation point (cheaper, for constraints that are rarely
active).

The collocation scheme of one interval (points, the matrices ``C``, ``D``, ``B``):
:mod:`ocp.scheme` (:class:`Collocation`, re-exported here).

Decision-vector layout of :class:`Transcription` (opty-style, column-major)
---------------------------------------------------------------------------
With ``N`` intervals and ``d`` points per interval::

    V = [ vec(X)  : nx * (N + 1)  node states, X[:, k] = x(t_k),       k = 0..N
          vec(Xc) : nx * N d      collocation states, Xc[:, k d + r - 1] = x(t_k + s_r h)
          vec(W)  : nw * N d      algebraic variables at the same points ]

so ``X[i, k]`` is ``V[i + nx k]``, ``Xc[i, m]`` is ``V[nx (N + 1) + i + nx m]`` and
``W[i, m]`` is ``V[nx (N + 1 + N d) + i + nw m]``. For Radau (``s_d = 1``) the node
states after the first are by default *shared* with the last collocation state of the
interval before (``X[:, k] = Xc[:, k d - 1]``): ``vec(X)`` then holds ``X[:, 0]`` only
(replace ``N + 1`` by 1 above) and the continuity rows below are absent.

Constraint layout: one block of ``n_g_interval = nres d + nx + ng d + ne`` rows per
interval, interval ``k`` at rows ``k n_g_interval ...``::

    [ defect at point r (nres rows), r = 1..d :  res(x(s_r), sum_j C[j, r] X_j / h) = 0
      continuity (nx rows)                      :  X[:, k + 1] - sum_j D[j] X_j     = 0
      path g at point r (ng rows) for r = 1..d
      g_end at the last point s_d (ne rows) ]

with ``X_0 = X[:, k]`` and ``X_j = Xc[:, k d + j - 1]`` for ``j >= 1`` (with ``end_rows``
on a Legendre grid, those rows of ``g`` at ``r = d`` are evaluated at the interval end
instead: see :class:`Transcription`).

The whole problem is one per-interval ``casadi.Function`` mapped over the ``N`` intervals
(``Function.map``), and so are its derivatives: :meth:`Transcription.derivatives`
differentiates the interval once in SX and assembles the sparse NLP Jacobian and Hessian
from the mapped per-interval nonzeros with constant 0/1 matrices. Their size, and the
setup time, do not grow with ``N``. The four per-interval Functions
(:attr:`Transcription.blocks`: ``interval``, ``jac``, ``grad``, ``hess``) are all the NLP
evaluates; :meth:`Transcription.derivatives` takes replacements of the same signature
(e.g. their compiled C, :mod:`ocp.compiled`) so that nothing runs in the SX virtual machine.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .scheme import SCHEMES, Collocation

__all__ = ["SCHEMES", "Collocation", "Transcription"]


def _nonzeros(m: ca.SX) -> ca.SX:
    """The structural nonzeros of ``m`` as a column (column-major order)."""
    return m.nz[:] if m.nnz() > 0 else ca.SX(0, 1)


@dataclass(frozen=True, eq=False)
class Transcription:
    """Direct collocation of a point function over ``N`` uniform intervals.

    Parameters
    ----------
    point : casadi.Function
        Explicit ``(x, w, t, r, p) -> (xdot, L, g[, g_end])`` or implicit
        ``(x, xp, w, t, r, p) -> (res, L, g[, g_end])`` (see the module docstring);
        ``nr``, ``np``, ``ng`` or ``ne`` may be 0 and ``g_end`` may be left out.
    N : int
        Number of intervals.
    collocation : Collocation
    parallelization : str
        ``Function.map`` parallelization (``"serial"``, ``"thread"`` or ``"openmp"``).
    no_curvature_end : bool
        Leave the curvature of the ``g_end`` rows out of the Hessian of the Lagrangian (a
        Gauss-Newton-type approximation for those rows; their first derivatives stay
        exact, so a converged point is an exact KKT point).
    share_nodes : bool
        For Radau (last collocation point = interval end) identify the node state
        ``X[:, k + 1]`` with the last collocation state of interval ``k`` instead of
        keeping it as a variable with a continuity constraint (see :attr:`shared`).
    end_rows : tuple of int
        Rows of ``g`` that constrain the state alone (a state path: they may depend on
        ``x``, ``t``, ``r``, ``p`` but not on ``xp`` or ``w``). When the last collocation
        point is not the interval end (Legendre) they are enforced at the end state
        ``X[:, k + 1]`` and time ``t_k + h`` instead of at ``s_d``. Imposing a state path
        at all ``d`` Gauss points leaves the end value an extrapolation whose weight on
        ``X[:, k]`` is ``l_0(1) = (-1)^d``: the path errors then ring from interval to
        interval without decay. The data ``r`` of the last point is then sampled at the
        interval end (:meth:`t_data`).
    split_end_jacobian : bool
        Differentiate the ``g_end`` rows apart from the other rows of the interval (the
        same Jacobian and sparsity; see the attribute's comment).
    """

    point: ca.Function
    N: int
    collocation: Collocation = Collocation()  # noqa: RUF009 (frozen: immutable)
    parallelization: str = "serial"
    no_curvature_end: bool = False
    share_nodes: bool = True
    end_rows: tuple[int, ...] = ()
    # The g_end rows differentiated apart (the same Jacobian, nonzero for nonzero): when a
    # few end rows read every variable of the interval (an arm's inverse dynamics), one
    # Jacobian of all rows needs a sweep per variable for them; apart, a reverse sweep per
    # end row (a UR5 pair's re-plan window: 0.23M instead of 0.37M SX instructions).
    split_end_jacobian: bool = False

    def __post_init__(self) -> None:
        if self.point.n_in() not in (5, 6) or self.point.n_out() not in (3, 4):
            raise ValueError(
                "point function must be (x, w, t, r, p) -> (xdot, L, g[, g_end]) or "
                "(x, xp, w, t, r, p) -> (res, L, g[, g_end]); got "
                f"{self.point.n_in()} inputs and {self.point.n_out()} outputs"
            )
        if not (isinstance(self.N, (int, np.integer)) and self.N >= 1):
            raise ValueError(f"number of intervals N must be a positive integer, got {self.N!r}")
        if self.point.numel_out(1) != 1:
            raise ValueError("point function: the running cost L must be a scalar")
        if self.point.n_in() == 5 and self.point.size1_out(0) != self.nx:
            raise ValueError("explicit point function: xdot must have as many rows as x")
        if self.end_rows:
            P = self.implicit
            ins = [P.sx_in(i) for i in range(6)]
            g = P(*ins)[2]
            for row in self.end_rows:
                if not 0 <= row < g.numel():
                    raise ValueError(f"end_rows: row {row} is not a row of g ({g.numel()} rows)")
                if ca.depends_on(g[row], ca.vertcat(ins[1], ins[2])):
                    raise ValueError(
                        f"end_rows: row {row} of g depends on xp or w; only state paths "
                        "(functions of x, t, r, p) can be enforced at the interval end"
                    )

    @cached_property
    def implicit(self) -> ca.Function:
        """The point function in implicit form ``(x, xp, w, t, r, p) -> (res, L, g, g_end)``."""
        P = self.point
        if P.n_in() == 6:
            ins = [P.sx_in(i) for i in range(6)]
            out = P(*ins)
            res = out[0]
        else:
            x, w, t, r, p = (P.sx_in(i) for i in range(5))
            xp = ca.SX.sym("xp", x.numel())
            ins = [x, xp, w, t, r, p]
            out = P(x, w, t, r, p)
            res = xp - out[0]
        g_end = out[3] if P.n_out() == 4 else ca.SX(0, 1)
        return ca.Function(
            f"{P.name()}_implicit",
            ins,
            [res, out[1], out[2], g_end],
            ["x", "xp", "w", "t", "r", "p"],
            ["res", "L", "g", "g_end"],
        )

    # ------------------------------------------------------------------ sizes
    @property
    def d(self) -> int:
        return self.collocation.d

    @property
    def nx(self) -> int:
        return self.point.size1_in(0)

    @property
    def nw(self) -> int:
        return self.implicit.size1_in(2)

    @property
    def nr(self) -> int:
        return self.implicit.size1_in(4)

    @property
    def np_(self) -> int:
        return self.implicit.size1_in(5)

    @property
    def nres(self) -> int:
        return self.implicit.size1_out(0)

    @property
    def ng(self) -> int:
        return self.implicit.size1_out(2)

    @property
    def ne(self) -> int:
        return self.implicit.size1_out(3)

    @property
    def shared(self) -> bool:
        """Node states shared with the last collocation point (Radau, ``share_nodes``).

        Then the decision vector holds only ``X[:, 0]`` of the node states
        (``X[:, k] = Xc[:, k d - 1]`` for ``k >= 1``) and there are no continuity rows.
        """
        return self.share_nodes and abs(self.collocation.points[-1] - 1.0) < 1e-14

    @property
    def n_nodes(self) -> int:
        """Node states held in the decision vector (1 if :attr:`shared`, else N + 1)."""
        return 1 if self.shared else self.N + 1

    @property
    def n_g_interval(self) -> int:
        cont = 0 if self.shared else self.nx
        return self.nres * self.d + cont + self.ng * self.d + self.ne

    @property
    def n_var(self) -> int:
        N, d = self.N, self.d
        return self.nx * self.n_nodes + self.nx * N * d + self.nw * N * d

    @property
    def n_con(self) -> int:
        return self.N * self.n_g_interval

    @property
    def offsets(self) -> dict[str, slice]:
        """Slices of ``X``, ``Xc`` and ``W`` in the decision vector."""
        N, d, nx, nw = self.N, self.d, self.nx, self.nw
        a = nx * self.n_nodes
        b = a + nx * N * d
        return {"X": slice(0, a), "Xc": slice(a, b), "W": slice(b, b + nw * N * d)}

    # ------------------------------------------------------------------ time grid
    def t_nodes(self, T: float, t0: float = 0.0) -> np.ndarray:
        """Node times ``t_k`` (N + 1,) [s]."""
        return t0 + np.linspace(0.0, T, self.N + 1)

    def t_colloc(self, T: float, t0: float = 0.0) -> np.ndarray:
        """Collocation times (N d,) in the order of the columns of ``Xc`` and ``W`` [s]."""
        h = T / self.N
        tk = self.t_nodes(T, t0)[:-1]
        return (tk[:, None] + h * self.collocation.points[None, :]).ravel()

    @property
    def ends_moved(self) -> bool:
        """Whether :attr:`end_rows` are enforced at the interval end (not at ``s_d``)."""
        return bool(self.end_rows) and abs(self.collocation.points[-1] - 1.0) > 1e-14

    def t_data(self, T: float, t0: float = 0.0) -> np.ndarray:
        """Times (N d,) at which the columns of the point data ``R`` are read [s]: the
        collocation times, except the last point of each interval at the interval end
        when :attr:`ends_moved`."""
        t = self.t_colloc(T, t0)
        if self.ends_moved:
            t[self.d - 1 :: self.d] = self.t_nodes(T, t0)[1:]
        return t

    # ------------------------------------------------------------------ packing
    def unpack(self, V):
        """``V -> (X (nx, N+1), Xc (nx, N d), W (nw, N d))`` (numpy or casadi)."""
        o = self.offsets
        N, d, nx = self.N, self.d, self.nx
        sym = isinstance(V, (ca.MX, ca.SX, ca.DM))
        if not sym:
            V = np.asarray(V, dtype=float).ravel()
        if sym:
            X = ca.reshape(V[o["X"]], nx, self.n_nodes)
            Xc = ca.reshape(V[o["Xc"]], nx, N * d)
            W = ca.reshape(V[o["W"]], self.nw, N * d)
            if self.shared:
                X = ca.horzcat(X, Xc[:, d - 1 :: d])
            return X, Xc, W
        X = V[o["X"]].reshape(self.n_nodes, nx).T
        Xc = V[o["Xc"]].reshape(N * d, nx).T
        W = V[o["W"]].reshape(N * d, self.nw).T
        if self.shared:
            X = np.hstack([X, Xc[:, d - 1 :: d]])
        return X, Xc, W

    def pack(self, X, Xc, W, merge: str = "colloc") -> np.ndarray:
        """Inverse of :meth:`unpack` (numpy arrays of the shapes above).

        When :attr:`shared`, node ``k >= 1`` and the last collocation point of interval
        ``k - 1`` are one variable; ``merge`` says how to combine the two given values:
        ``"colloc"`` keeps the collocation value (guesses), ``"max"`` / ``"min"`` the
        larger / smaller (lower / upper bounds).
        """
        X, Xc, W = (np.array(a, dtype=float) for a in (X, Xc, W))
        if self.shared:
            d = self.d
            if merge == "max":
                Xc[:, d - 1 :: d] = np.maximum(Xc[:, d - 1 :: d], X[:, 1:])
            elif merge == "min":
                Xc[:, d - 1 :: d] = np.minimum(Xc[:, d - 1 :: d], X[:, 1:])
            elif merge != "colloc":
                raise ValueError(f"merge must be 'colloc', 'max' or 'min', got {merge!r}")
            X = X[:, :1]
        return np.concatenate([a.T.ravel() for a in (X, Xc, W)])

    # ------------------------------------------------------------------ functions
    @cached_property
    def interval(self) -> ca.Function:
        """``(x0, x1, Xc[nx x d], Wc[nw x d], t0, h, Rc[nr x d], p) -> (g, J)`` of one interval.

        ``g`` (n_g_interval,) is laid out as in the module docstring; ``J`` the interval's
        cost ``h sum_r B_r L(s_r)``. Built in SX (the point function is inlined ``d`` times).
        """
        c = self.collocation
        d, nx, nw, nr, np_ = self.d, self.nx, self.nw, self.nr, self.np_
        x0, x1 = ca.SX.sym("x0", nx), ca.SX.sym("x1", nx)
        Xc, Wc = ca.SX.sym("Xc", nx, d), ca.SX.sym("Wc", nw, d)
        t0, h = ca.SX.sym("t0"), ca.SX.sym("h")
        Rc, p = ca.SX.sym("Rc", nr, d), ca.SX.sym("p", np_)
        Xall = [x0] + [Xc[:, r] for r in range(d)]
        defects, paths = [], []
        J = 0
        P = self.implicit
        for r in range(d):
            xp = sum(float(c.C[j, r]) * Xall[j] for j in range(d + 1)) / h
            res, L, g, g_end = P(Xc[:, r], xp, Wc[:, r], t0 + float(c.points[r]) * h, Rc[:, r], p)
            if r == d - 1 and self.ends_moved:
                # State-path rows at the interval end (x1 = x(t0 + h) by continuity).
                g_at_end = P(x1, ca.DM.zeros(nx), ca.DM.zeros(nw), t0 + h, Rc[:, r], p)[2]
                rows = list(self.end_rows)
                g = ca.vertcat(*[g_at_end[i] if i in rows else g[i] for i in range(g.numel())])
            defects.append(res)
            paths.append(g)
            J = J + float(c.B[r]) * L * h
        x_end = sum(float(c.D[j]) * Xall[j] for j in range(d + 1))
        cont = [] if self.shared else [x1 - x_end]  # shared: x1 is Xc[:, d - 1] itself
        g = ca.vertcat(*defects, *cont, *paths, g_end)  # g_end of the last point
        return ca.Function(
            f"{self.point.name()}_interval",
            [x0, x1, Xc, Wc, t0, h, Rc, p],
            [g, J],
            ["x0", "x1", "Xc", "Wc", "t0", "h", "Rc", "p"],
            ["g", "J"],
        )

    @cached_property
    def mapped(self) -> ca.Function:
        """:attr:`interval` mapped over the ``N`` intervals (``h`` and ``p`` broadcast)."""
        return self.interval.map(self.N, self.parallelization)

    # ------------------------------------------------------------------ derivatives
    @cached_property
    def _flat(self) -> dict:
        """The interval function on the stacked interval variables and its derivatives.

        ``zi = [x0; x1; vec(Xc); vec(Wc)]`` (n_zi = 2 nx + nx d + nw d; without ``x1``
        when :attr:`shared`, where ``x1`` does not enter ``g``). SX Functions of
        ``(zi, t0, h, Rc, p)``: ``jac`` -> nonzeros of dg/dzi, ``grad`` -> (J, dJ/dzi),
        ``hess`` (extra inputs ``lam_f``, ``lam_g``) -> nonzeros of the upper triangle of
        the Hessian of ``lam_f J + lam_g' g``.
        """
        F = self.interval
        ins = [F.sx_in(i) for i in range(F.n_in())]
        x0, x1, Xc, Wc, t0, h, Rc, p = ins
        zi = ca.vertcat(x0, *([] if self.shared else [x1]), ca.vec(Xc), ca.vec(Wc))
        g, J = F(*ins)
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
        mask = np.ones(g.numel())
        if self.no_curvature_end and self.ne:
            mask[-self.ne :] = 0.0
        if self.split_end_jacobian and self.ne:
            jac = ca.vertcat(ca.jacobian(g[: -self.ne], zi), ca.jacobian(g[-self.ne :], zi))
        else:
            jac = ca.jacobian(g, zi)
        grad = ca.gradient(J, zi)
        lag = lam_f * J + ca.dot(ca.DM(mask) * lam_g, g)
        hess = ca.triu(ca.hessian(lag, zi)[0])
        args = [zi, t0, h, Rc, p]
        names = ["zi", "t0", "h", "Rc", "p"]
        name = self.point.name()
        return {
            "jac_sp": jac.sparsity(),
            "hess_sp": hess.sparsity(),
            "jac": ca.Function(f"{name}_interval_jac", args, [_nonzeros(jac)], names, ["jac"]),
            "grad": ca.Function(f"{name}_interval_grad", args, [J, grad], names, ["J", "grad"]),
            "hess": ca.Function(
                f"{name}_interval_hess",
                [*args, lam_f, lam_g],
                [_nonzeros(hess)],
                [*names, "lam_f", "lam_g"],
                ["hess"],
            ),
        }

    @cached_property
    def blocks(self) -> dict[str, ca.Function]:
        """The per-interval SX Functions that the NLP evaluates, by role.

        ``interval``: ``(x0, x1, Xc, Wc, t0, h, Rc, p) -> (g, J)`` (:attr:`interval`);
        ``jac``: ``(zi, t0, h, Rc, p) -> nonzeros of dg/dzi``; ``grad``: ``-> (J, dJ/dzi)``;
        ``hess``: ``(zi, t0, h, Rc, p, lam_f, lam_g) -> nonzeros of the upper triangle of the
        Hessian of lam_f J + lam_g' g`` (see ``_flat`` for ``zi``). Their names are
        ``<point>_interval[_jac|_grad|_hess]``.
        """
        fl = self._flat
        return {"interval": self.interval, "jac": fl["jac"], "grad": fl["grad"], "hess": fl["hess"]}

    def _check_blocks(self, functions) -> dict[str, ca.Function]:
        """:attr:`blocks` with the given replacements, checked to have the same signature."""
        out = dict(self.blocks)
        for role, F in (functions or {}).items():
            if role not in out:
                raise ValueError(f"unknown per-interval function {role!r}: use one of {list(out)}")
            ref = out[role]
            same = F.n_in() == ref.n_in() and F.n_out() == ref.n_out()
            same = same and all(F.sparsity_in(i) == ref.sparsity_in(i) for i in range(F.n_in()))
            same = same and all(F.sparsity_out(i) == ref.sparsity_out(i) for i in range(F.n_out()))
            if not same:
                raise ValueError(
                    f"replacement of the per-interval function {role!r} ({F.name()}) does not "
                    f"have the inputs and outputs of {ref.name()}: rebuild it from this "
                    "transcription's blocks"
                )
            out[role] = F
        return out

    @cached_property
    def interval_index(self) -> np.ndarray:
        """(n_zi, N) int: position in ``V`` of every entry of ``zi`` of every interval."""
        N, d, nx, nw = self.N, self.d, self.nx, self.nw
        o = self.offsets
        k = np.arange(N)[None, :]
        xc = o["Xc"].start + np.arange(nx * d)[:, None] + nx * d * k
        wc = o["W"].start + np.arange(nw * d)[:, None] + nw * d * k
        if self.shared:
            # x0 of interval k is the last collocation state of interval k - 1.
            x0 = o["Xc"].start + np.arange(nx)[:, None] + nx * (d * k - 1)
            x0[:, 0] = np.arange(nx)
            return np.vstack([x0, xc, wc]).astype(np.int64)
        x0 = np.arange(nx)[:, None] + nx * k
        x1 = np.arange(nx)[:, None] + nx * (k + 1)
        return np.vstack([x0, x1, xc, wc]).astype(np.int64)

    @staticmethod
    def _assembly(n_rows: int, n_cols: int, rows, cols) -> tuple[ca.Sparsity, ca.DM]:
        """Global sparsity and a 0/1 matrix that sums local nonzeros into global ones.

        ``rows[i], cols[i]``: global position of local nonzero ``i`` (duplicates add up).
        """
        rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
        key = cols * n_rows + rows  # column-major order of the global nonzeros
        uniq, inv = np.unique(key, return_inverse=True)
        sp = ca.Sparsity.triplet(
            n_rows, n_cols, (uniq % n_rows).tolist(), (uniq // n_rows).tolist()
        )
        A = ca.DM(
            ca.Sparsity.triplet(len(uniq), rows.size, inv.ravel().tolist(), list(range(rows.size))),
            1.0,
        )
        return sp, A

    def derivatives(self, V, T, R=None, p=None, t0: float = 0.0, functions=None) -> dict:
        """NLP pieces with derivatives assembled from the per-interval SX derivatives.

        Parameters as :meth:`build`; ``functions`` optionally replaces some of the
        per-interval Functions (:attr:`blocks`, by role) by Functions of the same
        signature, e.g. their compiled C (``casadi.external``). Returns MX ``g``
        (n_con,), ``J``, ``grad`` (n_var,), ``jac`` (n_con x n_var, sparse) and a callable
        ``hess(lam_f, lam_g)`` giving the upper triangle of the Hessian of the Lagrangian
        (n_var x n_var, sparse). Each is one mapped per-interval Function plus a constant
        sparse assembly product, so nothing grows with ``N`` but index vectors. (Letting
        CasADi differentiate the mapped MX graph instead costs one forward sweep per
        Jacobian colour, hundreds.)
        """
        N, d = self.N, self.d
        fl = self._flat
        F = self._check_blocks(functions)
        idx = self.interval_index
        n_zi = idx.shape[0]
        Z = ca.reshape(V[idx.T.ravel().tolist()], n_zi, N)
        h = T / N
        tk = ca.DM(self.t_nodes(1.0)[:-1]).T * T + t0
        R = ca.DM.zeros(self.nr, N * d) if R is None else R
        p = ca.DM.zeros(self.np_, 1) if p is None else p
        X, Xc, W = self.unpack(V)
        par = self.parallelization
        G, J = F["interval"].map(N, par)(X[:, :N], X[:, 1:], Xc, W, tk, h, R, p)
        # Gradient of the cost.
        _, grads = F["grad"].map(N, par)(Z, tk, h, R, p)
        cols = idx.T.ravel()
        sp_g, A_g = self._assembly(self.n_var, 1, cols, np.zeros_like(cols))
        grad = ca.densify(ca.MX(sp_g, ca.mtimes(A_g, ca.vec(grads))))
        # Jacobian of the constraints.
        jr, jc = (np.array(v) for v in fl["jac_sp"].get_triplet())
        k = np.repeat(np.arange(N), jr.size)
        rows = np.tile(jr, N) + k * self.n_g_interval
        sp_j, A_j = self._assembly(self.n_con, self.n_var, rows, idx[np.tile(jc, N), k])
        jnz = F["jac"].map(N, par)(Z, tk, h, R, p)
        jac = ca.MX(sp_j, ca.mtimes(A_j, ca.vec(jnz)))
        # Hessian of the Lagrangian (upper triangle).
        hr, hc = (np.array(v) for v in fl["hess_sp"].get_triplet())
        k = np.repeat(np.arange(N), hr.size)
        gr, gc = idx[np.tile(hr, N), k], idx[np.tile(hc, N), k]
        sp_h, A_h = self._assembly(self.n_var, self.n_var, np.minimum(gr, gc), np.maximum(gr, gc))
        hmap = F["hess"].map(N, par)

        def hess(lam_f, lam_g):
            Lg = ca.reshape(lam_g, self.n_g_interval, N)
            hnz = hmap(Z, tk, h, R, p, lam_f, Lg)
            return ca.MX(sp_h, ca.mtimes(A_h, ca.vec(hnz)))

        return {"g": ca.vec(G), "J": ca.sum2(J), "grad": grad, "jac": jac, "hess": hess}

    def nlp(self, T, n_p: int, functions=None) -> dict:
        """``{"nlp": {x, p, f, g}, "derivatives": {grad_f, jac_g, hess_lag}}`` of the whole
        problem over ``V`` (MX, :attr:`n_var`) and the parameters ``P`` (``n_p``): what
        ``casadi.nlpsol`` takes as the problem and as its derivative options, assembled
        from the per-interval ``functions`` (:meth:`derivatives`)."""
        V = ca.MX.sym("V", self.n_var)
        P = ca.MX.sym("P", n_p)
        d = self.derivatives(V, T, None, P, functions=functions)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.n_con)
        fns = {
            "grad_f": ca.Function(
                "nlp_grad_f", [V, P], [d["J"], d["grad"]], ["x", "p"], ["f", "grad_f_x"]
            ),
            "jac_g": ca.Function(
                "nlp_jac_g", [V, P], [d["g"], d["jac"]], ["x", "p"], ["g", "jac_g_x"]
            ),
            "hess_lag": ca.Function(
                "nlp_hess_l",
                [V, P, lam_f, lam_g],
                [d["hess"](lam_f, lam_g)],
                ["x", "p", "lam_f", "lam_g"],
                ["triu_hess_gamma_x_x"],
            ),
        }
        return {"nlp": {"x": V, "p": P, "f": d["J"], "g": d["g"]}, "derivatives": fns}

    def build(self, V, T, R=None, p=None, t0: float = 0.0):
        """Symbolic constraints and cost: ``(g (N n_g_interval,), J)``.

        Parameters
        ----------
        V : casadi.MX (n_var,) decision vector.
        T : float or MX, horizon [s].
        R : MX or array (nr, N d), point data (default: empty).
        p : MX or array (np,), parameters (default: empty).
        """
        N, d = self.N, self.d
        X, Xc, W = self.unpack(V)
        h = T / N
        tk = ca.DM(self.t_nodes(1.0)[:-1]).T * T + t0
        R = ca.DM.zeros(self.nr, N * d) if R is None else R
        p = ca.DM.zeros(self.np_, 1) if p is None else p
        G, J = self.mapped(X[:, :N], X[:, 1:], Xc, W, tk, h, R, p)
        return ca.vec(G), ca.sum2(J)

    # ------------------------------------------------------------------ naming
    def locate(self, i: int) -> dict:
        """Decode constraint row ``i``: interval, block, row within the block, point.

        Blocks: ``"defect"`` (row of ``res``; the state index for an explicit point
        function), ``"continuity"`` (state index),
        ``"path"`` (row of ``g``), ``"end"`` (row of ``g_end``, at the last point).
        Intervals and points are counted from 0.
        """
        if not 0 <= i < self.n_con:
            raise IndexError(f"constraint index {i} out of range 0..{self.n_con - 1}")
        k, j = divmod(int(i), self.n_g_interval)
        nx, d, nres = self.nx, self.d, self.nres
        if j < nres * d:
            r, row = divmod(j, nres)
            return {"interval": k, "block": "defect", "row": row, "point": r}
        j -= nres * d
        if not self.shared:
            if j < nx:
                return {"interval": k, "block": "continuity", "row": j, "point": None}
            j -= nx
        if j < self.ng * d:
            r, row = divmod(j, self.ng)
            return {"interval": k, "block": "path", "row": row, "point": r}
        return {"interval": k, "block": "end", "row": j - self.ng * d, "point": d - 1}
