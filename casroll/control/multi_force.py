"""The internal-force distribution for K contacts: the least internal force that keeps every
contact inside its design cone and above ``fn_min``, as a small QP.

Given contact forces ``lam0`` (4K, lambda coordinates of
:class:`~casroll.model.multi.MultiContactSystem`: ``[Fx, Fy, Fz, Mz]`` per contact, the
effector's force on the object in the object's contact frame, ``fn = -Fz``) that give the
object the wrench it needs (``G lam0 = w``, ``G`` the grasp map, 6 x 4K), every other
choice is ``lam0 + N z`` with ``N`` a basis of the internal forces (the null space of
``G``: ``4K - 6`` directions for K >= 3 contacts in general position, 2 for K = 2). Two
steps, as :mod:`casroll.control.squeeze` does for two contacts:

1. **Torsion** (closed form): the internal force that cancels the normal moments ``Mz``
   in the least-squares sense, with the least norm (``z1 = -pinv(N_M) Mz(lam0)``, ``N_M``
   the ``Mz`` rows of an orthonormal ``N``). With K >= 3 the moments of the internal forces
   span all K moments, so they cancel exactly; with K = 2 this is the squeeze module's
   twist step.
2. **Squeeze** (QP): over the internal forces that carry no normal moment (the point-contact
   internal forces, ``3K - 6`` directions; the squeeze alone for K = 2), the least contact
   forces ``|lam|^2`` (``objective="norm"``, the default: the least internal force in the
   2-norm, one optimum, continuous in the data) or the least total normal force
   ``sum_k fn_k`` (``objective="normal"``, an LP made strictly convex by a tiny
   ``eps/2 |y|^2``; for K >= 3 its optimum need not be unique: a friction cone is flat
   along its generators) subject to, at every contact, ``fn_k >= fn_min`` and the design
   cone ``|Ft_k| <= mu_k fn_k``: a linearised pyramid of ``facets`` faces inscribed in
   the cone (``cone="inner"``: every force it allows is inside the true cone),
   circumscribed (``cone="outer"``: a relaxation, for bounds), or the circular cone
   itself (``cone="exact"``) by cutting planes: the circumscribed pyramid, then, at every
   contact outside its cone, the cone's tangent plane along its tangential force, until
   every contact is inside to ``cut_tol`` relative. For K = 2 the exact cone gives the
   least squeeze that :func:`~casroll.control.squeeze.internal_force` takes: with
   ``"normal"`` always, with ``"norm"`` whenever that squeeze is positive (the least-norm
   forces pull at a contact: always for a ball between two contacts); the inner and outer
   pyramids bracket it.

When no internal force satisfies every constraint, the result says so (``feasible`` is
False) and carries the least-bad forces: the smallest uniform violation ``t >= 0`` [N] of
every cone face and normal-force bound (``a_j . Ft - mu fn <= t``, ``fn_min - fn <= t``),
the analogue of :func:`~casroll.control.squeeze.least_bad_squeeze`. The QP is solved by
CasADi's ``conic`` (qpOASES by default; any plugin the installed CasADi has), and every
answer is checked against the constraints it claims to meet.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.multi import lambda_vector

__all__ = [
    "ForceDistribution",
    "InternalForceQP",
    "distribution_function",
    "internal_basis_k",
    "wrench_forces",
]

#: Relative rank tolerance of the grasp map's and the moment map's SVDs.
RANK_TOL = 1e-10

_OK = "every contact inside its design cone with fn >= fn_min"

_SOLVER_OPTIONS: dict[str, dict] = {
    "qpoases": {"printLevel": "none", "sparse": False},
    "osqp": {
        "osqp": {
            "verbose": False,
            "eps_abs": 1e-12,
            "eps_rel": 1e-12,
            "polish": True,
            "max_iter": 100000,
        }
    },
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "daqp": {},
    "highs": {"highs": {"output_flag": False}},
}


def _rows(K: int) -> tuple[list[int], list[int], list[slice]]:
    """Where ``Fz``, ``Mz`` and ``[Fx, Fy]`` of each contact are in lambda
    (:func:`~casroll.model.multi.lambda_vector`)."""
    lam = lambda_vector(K)
    ks = range(1, K + 1)
    return (
        [lam.index(f"F{k}z") for k in ks],
        [lam.index(f"M{k}z") for k in ks],
        [lam[f"Ft{k}"] for k in ks],
    )


def _null(Mat: np.ndarray) -> np.ndarray:
    """Orthonormal basis (columns) of the null space of ``Mat`` (relative rank tolerance)."""
    _, sv, Vt = np.linalg.svd(Mat)
    tol = RANK_TOL * (sv[0] if sv.size else 1.0)
    rank = int(np.sum(sv > tol))
    return Vt[rank:].T


def internal_basis_k(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, N2)``: orthonormal bases of the internal forces (null space of the grasp map
    ``G``, 6 x 4K) and of those among them with no normal moment at any contact."""
    G = np.asarray(G, float)
    K = G.shape[1] // 4
    if G.shape != (6, 4 * K) or K < 2:
        raise ValueError(f"grasp map must be 6 x 4K with K >= 2 contacts, got {G.shape}")
    _, mz, _ = _rows(K)
    S = np.zeros((K, 4 * K))
    S[np.arange(K), mz] = 1.0
    return _null(G), _null(np.vstack([G, S]))


def wrench_forces(G: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The least-norm contact forces ``lam0`` with ``G lam0 = w`` (the object's wrench: net
    force and moment about its centre of mass, world); ``ValueError`` if ``w`` is out of
    the grasp map's range (the contacts cannot give the object that wrench)."""
    G, w = np.asarray(G, float), np.asarray(w, float).reshape(6)
    lam0, *_ = np.linalg.lstsq(G, w, rcond=None)
    res = float(np.linalg.norm(G @ lam0 - w))
    if res > 1e-9 * (np.linalg.norm(w) + 1.0):
        raise ValueError(
            f"the wrench {w.tolist()} is not in the range of the grasp map (residual "
            f"{res:.3g}): these contacts cannot give the object that wrench"
        )
    return lam0


@dataclass(frozen=True)
class ForceDistribution:
    """The result of :meth:`InternalForceQP.solve`.

    Attributes
    ----------
    lam : (4K) the contact forces chosen (``lam0`` plus an internal force).
    feasible : bool
        True when every contact has ``fn >= fn_min`` and lies inside its design pyramid
        (to 1e-9 relative); False: ``lam`` is the least-bad choice.
    violation : float
        The largest violation [N] of a pyramid face or of ``fn >= fn_min`` by ``lam``
        (<= round-off when feasible; the least-bad ``t`` otherwise).
    lam_a : (4K) ``lam0`` after the torsion step.
    fn : (K) normal forces [N]; cone_use : (K) ``|Ft| / (mu fn)`` (the true cone's use,
        <= 1 inside it).
    status : str
        ``"optimal"``, ``"least_bad"``.
    message : str
        One line saying what was found.
    cuts : int
        Rounds of cutting planes (``cone="exact"``; 0 otherwise).
    """

    lam: np.ndarray
    feasible: bool
    violation: float
    lam_a: np.ndarray
    fn: np.ndarray
    cone_use: np.ndarray
    status: str
    message: str = field(default="")
    cuts: int = 0


@dataclass(frozen=True, eq=False)
class InternalForceQP:
    """The K-contact internal-force distribution (module docstring) as a reusable QP.

    Parameters
    ----------
    K : int
        Number of contacts (>= 2).
    facets : int
        Faces of the linearised friction pyramid (>= 3).
    cone : str
        ``"inner"`` (inscribed pyramid, ``mu cos(pi/facets)`` on each face: conservative),
        ``"outer"`` (circumscribed: ``mu`` on each face, a relaxation) or ``"exact"`` (the
        circular cone, by cutting planes: the circumscribed pyramid, then at every contact
        outside the cone its tangent face along the tangential force, until every
        contact is inside to 1e-9 relative; at most ``max_cuts`` rounds).
    solver : str
        A CasADi ``conic`` plugin (``qpoases``, ``osqp``, ``qrqp``, ``daqp``, ``highs``).
    objective : str
        ``"norm"``: the least contact forces ``|lam|^2`` (the least internal force in the
        2-norm; strictly convex, one optimum, continuous in the data) or ``"normal"``: the
        least total normal force ``sum fn`` (an LP plus ``eps/2 |y|^2``; for K = 2 the
        least squeeze of :mod:`casroll.control.squeeze`; for K >= 3 its optimum need not
        be unique).
    eps : float
        Weight of the strictly convex term ``eps/2 |y|^2`` [1/N] of ``"normal"`` and of
        the least-bad problem.
    max_cuts : int
        Rounds of cutting planes allowed for ``cone="exact"``.
    cut_tol : float
        ``cone="exact"`` stops when every contact is inside its cone to ``cut_tol`` times
        ``|lam0| + fn_min + 1`` [N].
    """

    K: int
    facets: int = 8
    cone: str = "inner"
    solver: str = "qpoases"
    objective: str = "norm"
    eps: float = 1e-6
    max_cuts: int = 200
    cut_tol: float = 1e-11

    def __post_init__(self) -> None:
        if isinstance(self.K, bool) or not isinstance(self.K, int) or self.K < 2:
            raise ValueError(f"InternalForceQP: K must be an integer >= 2, got {self.K!r}")
        if isinstance(self.facets, bool) or not isinstance(self.facets, int) or self.facets < 3:
            raise ValueError(
                f"InternalForceQP: facets must be an integer >= 3, got {self.facets!r}"
            )
        if self.objective not in ("norm", "normal"):
            raise ValueError(
                f"InternalForceQP: objective must be 'norm' or 'normal', got {self.objective!r}"
            )
        if self.cone not in ("inner", "outer", "exact"):
            raise ValueError(
                f"InternalForceQP: cone must be 'inner', 'outer' or 'exact', got {self.cone!r}"
            )
        if self.solver not in _SOLVER_OPTIONS or not ca.has_conic(self.solver):
            have = [s for s in _SOLVER_OPTIONS if ca.has_conic(s)]
            raise ValueError(
                f"InternalForceQP: solver {self.solver!r} is not available; use one of {have}"
            )
        if (
            isinstance(self.max_cuts, bool)
            or not isinstance(self.max_cuts, int)
            or self.max_cuts < 0
        ):
            raise ValueError(
                f"InternalForceQP: max_cuts must be an integer >= 0, got {self.max_cuts!r}"
            )
        if not (isinstance(self.eps, (int, float)) and math.isfinite(self.eps) and self.eps > 0):
            raise ValueError(f"InternalForceQP: eps must be a finite number > 0, got {self.eps!r}")

    @property
    def face_normals(self) -> np.ndarray:
        """``(facets, 2)`` unit normals ``a_j`` of the pyramid's faces in the tangent plane."""
        th = 2 * np.pi * np.arange(self.facets) / self.facets
        return np.stack([np.cos(th), np.sin(th)], axis=1)

    @property
    def face_mu(self) -> float:
        """Factor on ``mu`` of every face: ``cos(pi / facets)`` inner, 1 outer."""
        return math.cos(math.pi / self.facets) if self.cone == "inner" else 1.0

    def _conic(self, n_var: int, n_con: int) -> ca.Function:
        opts = {"error_on_fail": False, **_SOLVER_OPTIONS[self.solver]}
        said = io.StringIO()  # qpOASES prints its banner on stdout when built
        with contextlib.redirect_stdout(said):
            return ca.conic(
                f"internal_force_{self.solver}",
                self.solver,
                {"h": ca.Sparsity.dense(n_var, n_var), "a": ca.Sparsity.dense(n_con, n_var)},
                opts,
            )

    @cached_property
    def _solvers(self) -> dict:
        return {}

    def _solver(self, n_var: int, n_con: int) -> ca.Function:
        key = (n_var, n_con)
        if key not in self._solvers:
            self._solvers[key] = self._conic(n_var, n_con)
        return self._solvers[key]

    # ------------------------------------------------------------------ the problem
    def initial_faces(self, mu) -> list[np.ndarray]:
        """Per contact the pyramid's faces as rows ``(a_x, a_y, m)``: ``a . Ft <= m fn``
        (``m = face_mu mu_k``; for ``cone="exact"`` the circumscribed pyramid, refined by
        cuts)."""
        mu = self._mu(mu)
        kf = 1.0 if self.cone == "exact" else self.face_mu
        a = self.face_normals
        return [np.hstack([a, np.full((self.facets, 1), kf * mu[k])]) for k in range(self.K)]

    def constraints(
        self, lam_a: np.ndarray, N2: np.ndarray, fn_min: float, mu, faces=None
    ) -> tuple:
        """``(Ay, b, c, owner)``: the rows ``Ay y <= b`` (per contact: the pyramid's
        faces, then ``fn >= fn_min``), the objective's gradient ``c`` (``sum fn = const +
        c . y``) of the squeeze step, for ``lam = lam_a + N2 y``, and the contact (0-based)
        of each row. ``faces``: :meth:`initial_faces` unless given."""
        K = self.K
        fz, _, ft = _rows(K)
        faces = self.initial_faces(mu) if faces is None else faces
        rows, rhs, owner = [], [], []
        c = np.zeros(N2.shape[1])
        for k in range(K):
            fa, fb = -lam_a[fz[k]], -N2[fz[k], :]
            ta, tb = lam_a[ft[k]], N2[ft[k], :]
            a, m = faces[k][:, :2], faces[k][:, 2]
            rows.append(a @ tb - m[:, None] * fb[None, :])  # a_j . Ft - m fn <= 0
            rhs.append(m * fa - a @ ta)
            rows.append(-fb[None, :])  # fn_min - fn <= 0
            rhs.append(np.array([fa - fn_min]))
            owner += [k] * (len(m) + 1)
            c += fb
        return np.vstack(rows), np.concatenate(rhs), c, np.array(owner)

    def _mu(self, mu) -> np.ndarray:
        m = np.broadcast_to(np.asarray(mu, float), (self.K,)).copy()
        if not np.all(np.isfinite(m)) or np.any(m <= 0):
            raise ValueError(f"InternalForceQP: mu must be > 0 at every contact, got {m.tolist()}")
        return m

    # ------------------------------------------------------------------ solving
    def torsion(self, G: np.ndarray, lam0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(lam_a, N2)``: step 1 (least-squares cancellation of the normal moments by the
        least internal force) and the basis of the moment-free internal forces."""
        _, mz, _ = _rows(self.K)
        N, N2 = internal_basis_k(G)
        NM = N[mz, :]
        z1 = -np.linalg.pinv(NM, rcond=RANK_TOL) @ lam0[mz]
        return lam0 + N @ z1, N2

    def cone_violation(self, lam: np.ndarray, fn_min: float, mu) -> np.ndarray:
        """Per contact ``max(|Ft| - mu fn, fn_min - fn)`` [N] of the true (circular) cone."""
        fz, _, ft = _rows(self.K)
        mu = self._mu(mu)
        fn = -lam[fz]
        tang = np.array([np.linalg.norm(lam[i]) for i in ft])
        return np.maximum(tang - mu * fn, fn_min - fn)

    def solve(self, G, lam0, fn_min: float, mu) -> ForceDistribution:
        """The distribution for the grasp map ``G`` (6 x 4K), forces ``lam0`` (4K) with the
        wrench the object needs, ``fn_min`` [N] and the design friction ``mu`` (a number or
        one per contact; the design cone's, e.g. ``cone_margin`` times the real one's)."""
        G = np.asarray(G, float)
        lam0 = np.asarray(lam0, float).reshape(-1)
        if G.shape != (6, 4 * self.K) or lam0.shape != (4 * self.K,):
            raise ValueError(
                f"InternalForceQP(K={self.K}): G must be 6 x {4 * self.K} and lam0 "
                f"{4 * self.K} long, got {G.shape} and {lam0.shape}"
            )
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(lam0))):
            raise ValueError("InternalForceQP: G and lam0 must be finite")
        fn_min = float(fn_min)
        if not (math.isfinite(fn_min) and fn_min >= 0):
            raise ValueError(f"InternalForceQP: fn_min must be finite and >= 0, got {fn_min!r}")
        mu = self._mu(mu)
        lam_a, N2 = self.torsion(G, lam0)
        scale = float(np.linalg.norm(lam0)) + fn_min + 1.0
        tol = 1e-9 * scale
        m = N2.shape[1]
        faces = self.initial_faces(mu)
        cuts, last = 0, math.inf
        while True:
            Ay, b, c, owner = self.constraints(lam_a, N2, fn_min, mu, faces)
            if m > 0:
                if self.objective == "norm":  # 1/2 |lam_a + N2 y|^2, N2 orthonormal
                    y = self._qp(np.eye(m), N2.T @ lam_a, Ay, b)
                else:
                    y = self._qp(np.eye(m) * self.eps, c, Ay, b)
                viol = float(np.max(Ay @ y - b)) if y is not None else math.inf
            else:
                y, viol = np.zeros(0), float(np.max(-b))
            if y is None or viol > tol:
                break  # infeasible (for "exact": already its relaxation is)
            lam = lam_a + N2 @ y
            if self.cone != "exact":
                return self._result(lam, lam_a, True, viol, mu, "optimal", _OK, cuts)
            over = self.cone_violation(lam, fn_min, mu)
            worst = float(np.max(over))
            # converged; or at round-off (inside to 1e-9 and a cut no longer halves it)
            if worst <= self.cut_tol * scale or (worst <= tol and worst > 0.5 * last):
                return self._result(lam, lam_a, True, float(np.max(over)), mu, "optimal", _OK, cuts)
            if cuts >= self.max_cuts:
                raise RuntimeError(
                    f"InternalForceQP: the exact cone's cutting planes did not converge in "
                    f"{self.max_cuts} rounds (violation {np.max(over):.3g} N); raise max_cuts "
                    "or use cone='inner'"
                )
            faces = self._cut(faces, lam, over, self.cut_tol * scale)
            cuts, last = cuts + 1, worst
        return self._least_bad(Ay, b, owner, lam_a, N2, fn_min, mu, cuts)

    def _cut(self, faces, lam, over, tol) -> list[np.ndarray]:
        """Add, at every contact outside its cone, the cone's tangent face along its
        tangential force (a supporting plane of the cone: the relaxation stays one)."""
        _, _, ft = _rows(self.K)
        out = list(faces)
        for k in np.nonzero(over > tol)[0]:
            t = lam[ft[k]]
            nt = np.linalg.norm(t)
            if nt > 0:
                out[k] = np.vstack([faces[k], [t[0] / nt, t[1] / nt, faces[k][0, 2]]])
        return out

    def _least_bad(self, Ay, b, owner, lam_a, N2, fn_min, mu, cuts) -> ForceDistribution:
        """Least-bad: ``min t + eps/2 |(y, t)|^2`` with ``Ay y - t <= b``, ``t >= 0``."""
        m = N2.shape[1]
        H = np.eye(m + 1) * self.eps
        g = np.zeros(m + 1)
        g[m] = 1.0
        A_t = np.hstack([Ay, -np.ones((Ay.shape[0], 1))])
        yt = self._qp(H, g, A_t, b, lbx=np.r_[np.full(m, -np.inf), 0.0])
        if yt is None:
            raise RuntimeError(
                f"InternalForceQP: the least-bad problem failed with {self.solver} "
                "(it is always feasible): the QP solver did not converge"
            )
        y = yt[:m]
        lam = lam_a + N2 @ y
        r = Ay @ y - b
        viol = float(np.max(r))
        if self.cone == "exact":
            viol = float(np.max(self.cone_violation(lam, fn_min, mu)))
        worst = int(owner[int(np.argmax(r))]) + 1
        msg = (
            f"no internal force keeps every contact inside its design cone with fn >= "
            f"fn_min; the least-bad one exceeds them by {viol:.4g} N (worst: contact {worst})"
        )
        return self._result(lam, lam_a, False, viol, mu, "least_bad", msg, cuts)

    def _qp(self, H, g, A, b, lbx=None) -> np.ndarray | None:
        n, nc = A.shape[1], A.shape[0]
        S = self._solver(n, nc)
        lbx = np.full(n, -np.inf) if lbx is None else lbx
        sol = S(h=H, g=g, a=A, lba=-np.inf, uba=b, lbx=lbx, ubx=np.inf)
        w = np.array(sol["x"], float).reshape(-1)
        return w if np.all(np.isfinite(w)) else None

    def _result(self, lam, lam_a, feasible, viol, mu, status, message, cuts) -> ForceDistribution:
        fz, _, ft = _rows(self.K)
        fn = -lam[fz]
        tang = np.array([np.linalg.norm(lam[i]) for i in ft])
        with np.errstate(divide="ignore", invalid="ignore"):
            use = np.where(fn > 0, tang / (mu * fn), np.inf)
        return ForceDistribution(lam, feasible, viol, lam_a, fn, use, status, message, cuts)


#: conic plugins that CasADi generates C for (as :mod:`casroll.mpc.step` uses them).
C_SOLVERS = ("qrqp", "daqp")


def distribution_function(system, facets: int = 8, solver: str = "qrqp") -> ca.Function:
    """The K-contact distribution (K >= 3) as one ``casadi.Function`` that generates C.

    ``(x, w, fn_min, mu[K]) -> (lam[4K], violation, feasible)``: the least contact forces
    ``|lam|^2`` (:class:`InternalForceQP`'s ``objective="norm"``, ``cone="inner"``) with the
    object's wrench ``G(x) lam = w``, no normal moment at any contact (for K >= 3 the
    torsion step cancels them exactly, so this is the same problem written over ``lam``
    instead of the internal forces: no null space is needed), every inscribed-pyramid
    face and ``fn >= fn_min``; the grasp map is ``system.grasp_map``'s SX and the QP is
    CasADi's ``conic`` (``qrqp`` or ``daqp``, which CasADi generates C for).
    ``violation`` [N] is the largest residual of the equalities and of every inequality
    at the returned ``lam``; ``feasible`` is 1 when it is below ``1e-9 (|lam| + fn_min +
    1)``. No least-bad fallback here: an infeasible problem gives ``feasible = 0`` (and
    forces that violate), for :meth:`InternalForceQP.solve` to handle.

    Raises
    ------
    ValueError
        K = 2 (its torsion cannot cancel both moments: the closed form is
        :func:`casroll.control.squeeze.internal_force`), or an unknown solver.
    """
    K = system.K
    if K < 3:
        raise ValueError(
            "distribution_function: K = 2 cannot cancel both normal moments; use the closed "
            "form casroll.control.squeeze.internal_force"
        )
    if solver not in C_SOLVERS:
        raise ValueError(
            f"distribution_function: solver must be one of {C_SOLVERS}, got {solver!r}"
        )
    qp = InternalForceQP(K, facets, "inner")
    n = 4 * K
    fz, mz, ft = _rows(K)
    xs = system.sym.x
    w, fn_min, mu = ca.SX.sym("w", 6), ca.SX.sym("fn_min"), ca.SX.sym("mu", K)
    G = system.grasp_map(xs)
    S = np.zeros((K, n))
    S[np.arange(K), mz] = 1.0
    rows, ub = [ca.vertcat(G, ca.DM(S))], []
    a, kf = qp.face_normals, qp.face_mu
    for k in range(K):
        for j in range(facets):  # a . Ft - kf mu fn <= 0, fn = -Fz
            r = ca.SX.zeros(1, n)
            r[ft[k].start], r[ft[k].start + 1] = a[j, 0], a[j, 1]
            r[fz[k]] = kf * mu[k]
            rows.append(r)
            ub.append(0)
        r = ca.SX.zeros(1, n)
        r[fz[k]] = 1.0  # Fz <= -fn_min
        rows.append(r)
        ub.append(-fn_min)
    A = ca.vertcat(*rows)
    b_eq = ca.vertcat(w, ca.DM.zeros(K))
    lba = ca.vertcat(b_eq, -ca.inf * ca.DM.ones(len(ub)))
    uba = ca.vertcat(b_eq, *ub)
    data = ca.Function("internal_force_data", [xs, w, fn_min, mu], [A, lba, uba])
    opts = {"error_on_fail": False}
    if solver == "qrqp":
        opts.update(print_iter=False, print_header=False, print_info=False, max_iter=200)
    S_qp = ca.conic(
        "internal_force_qp",
        solver,
        {"h": ca.Sparsity.diag(n), "a": A.sparsity()},
        opts,
    )
    xm, wm = ca.MX.sym("x", xs.numel()), ca.MX.sym("w", 6)
    fm, mum = ca.MX.sym("fn_min"), ca.MX.sym("mu", K)
    Am, lbam, ubam = data(xm, wm, fm, mum)
    sol = S_qp(h=ca.MX.eye(n), g=ca.MX.zeros(n), a=Am, lba=lbam, uba=ubam)
    lam = sol["x"]
    r = Am @ lam
    neq = 6 + K
    viol = ca.fmax(ca.mmax(ca.fabs(r[:neq] - lbam[:neq])), ca.mmax(r[neq:] - ubam[neq:]))
    ok = viol <= 1e-9 * (ca.norm_2(lam) + fm + 1)
    return ca.Function(
        f"{system.name}_internal_force",
        [xm, wm, fm, mum],
        [lam, viol, ok],
        ["x", "w", "fn_min", "mu"],
        ["lambda", "violation", "feasible"],
    )
