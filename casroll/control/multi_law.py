"""Input-output linearising control of a K-contact system, with the internal-force QP.

The two-contact law (:mod:`casroll.control.law`) carried over to a
:class:`~casroll.model.multi.MultiContactSystem` with ``K >= 2`` contacts. Outputs ``y =
h(q, U)``, as many as independent velocities ``nu`` (:class:`~casroll.control.law.Output`,
chosen per task; :func:`contact_output` builds the usual ones: the object's pose and,
per contact, its point on the effector or on the object), the outer loop ``v = yd'' + Kd
(yd' - y') + Kp (yd - y)`` and, as the two-contact lean law does:

1. **Motion**: ``nu'_0 = Jh^-1 (v - Jh' nu)`` by symbolic Lie derivatives (``Jh = dh/d(q,
   U) [S1; S2]``), and the generalised force ``a = M q''_0 + V + G`` of that motion at
   ``q''_0 = S1 nu'_0 + S1' nu``, body by body (each arm's inverse dynamics, the object's
   Newton-Euler). Every ``(tau, lambda)`` with ``E tau = a + A^T lambda`` realises it: the
   object's rows ``A_obj^T lambda = -a_obj`` (its Newton-Euler with the K contact forces)
   and each arm's ``tau_k = E_k^-1 (a + A^T lambda)_k``.
2. **Internal forces**, the remaining ``4K - 6`` inputs: for ``K >= 3`` the least contact
   forces ``|lambda|^2`` with no normal moment at any contact, ``fn_k >= fn_min`` and
   every contact inside its design cone (``|Ft_k| <= cone_margin mu_k fn_k``, the
   inscribed pyramid of ``facets`` faces) -- the problem of
   :class:`~casroll.control.multi_force.InternalForceQP` (``objective="norm"``,
   ``cone="inner"``). It is written over the moment-free particular solution ``lambda_p``
   (least norm, one 6 x 6 Cholesky) and the pairwise squeezes ``e_ij`` (contact ``i``
   pushed towards contact ``j``, ``j`` towards ``i``, 1 N each): for ``K`` contacts not
   on a line they span the ``3K - 6`` moment-free internal forces (the self-stresses of
   the complete graph on the contact points), so the QP has ``K (K - 1) / 2`` variables
   (3 for K = 3) and ``K (facets + 1)`` inequalities, and is solved by CasADi's ``conic``
   (daqp or qrqp, both generate C). When it has no solution, the least-bad forces: the
   smallest uniform violation ``t`` [N] of every face and normal-force bound (``min t +
   eps/2 |(w, t)|^2``, as :class:`~casroll.control.multi_force.InternalForceQP`), in a
   ``Function.conditional`` evaluated only then, and ``cone_ok = 0``. ``cone_ok = 1`` is
   also checked on the forces themselves (every ``fn >= fn_min`` and every contact in
   the pyramid to 1e-9 relative).

   For ``K = 2`` the normal moments cannot both be cancelled (one twist direction), and
   the distribution is the two-contact law's: the minimum-norm ``tau_0``, then
   :func:`casroll.control.squeeze.internal_force` (least torsion, the least squeeze in the
   exact circular cone in closed form, the golden-section least-bad squeeze); with the
   same numbers as :class:`~casroll.control.law.Tracker`'s law (``mu`` is then the
   smaller of the two contacts').

The law is one ``casadi.Function`` (MX: SX expressions around the QP's ``conic``), which
CasADi generates C for (daqp links CasADi's static library, as
:func:`casroll.mpc.step.solver_dependencies` provides it).

Parameters ``params = [Kp (ny), Kd (ny), fn_min, mu (K), cone_margin]``
(:attr:`MultiTracker.params_vector`).
"""

from __future__ import annotations

import contextlib
import io
import itertools
import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.control.law import Gains, Output
from casroll.control.squeeze import internal_basis, internal_force
from casroll.model.layout import Vector, vector
from casroll.model.multi import MultiContactSystem, lambda_vector
from casroll.model.symbolic import gram, spd_solve

__all__ = ["MultiLawTerms", "MultiTracker", "contact_output"]

#: conic plugins the law generates C for.
LAW_SOLVERS = ("daqp", "qrqp")

_QP_OPTIONS = {
    "daqp": {},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "max_iter": 200},
}


def contact_output(system: MultiContactSystem, where: str = "eff") -> Output:
    """The output ``[X2, Phi2, U_c of every contact]`` of a K-contact system: ``where =
    "eff"`` the contact's point on the effector (``U_eff``, output I of the paper), ``"obj"``
    its point on the object (``U_obj``, output II).

    With a fixed support the object's pose follows its contacts: the output is then the
    support contact's ``U_eff`` (where the object touches the support) and ``U_c`` of the
    other contacts, in the order of ``nu``; ``where = "obj"`` uses the object's point at
    the moving contacts only.
    """
    if where not in ("eff", "obj"):
        raise ValueError(f"contact_output: where must be 'eff' or 'obj', got {where!r}")
    K, j = system.K, system.support
    order = ([j] if j is not None else []) + [k for k in range(K) if k != j]
    blocks, labels = [], []
    if j is None:
        blocks.append("q:object")
        labels += ["x2 [m]", "y2 [m]", "z2 [m]", "roll2 [rad]", "pitch2 [rad]", "yaw2 [rad]"]
    L = system.layout
    for k in order:
        b = "U_eff" if (where == "eff" or k == j) else "U_obj"
        blk = f"contact{k + 1}.{b}"
        blocks.append(f"U:{blk}")
        names, units = L.U.names[L.U[blk]], L.U.units[L.U[blk]]
        labels += [f"{nm} [{u}]" for nm, u in zip(names, units, strict=True)]

    def h(q, U, layout):
        parts = []
        for spec in blocks:
            vec, name = spec.split(":")
            parts.append(q[layout.q[name]] if vec == "q" else U[layout.U[name]])
        return ca.vertcat(*parts)

    return Output(f"K{K}{where}", h, tuple(labels))


@dataclass(frozen=True, eq=False)
class MultiLawTerms:
    """The law's SX before the distribution (:meth:`MultiTracker.terms`): ``v`` the outer
    loop, ``nud0`` the accelerations it asks for, ``a`` the generalised force of that motion,
    ``A`` the constraint matrix, ``lam_p`` the moment-free particular forces (K >= 3; the
    least-squares ones for K = 2), ``E`` the pairwise squeezes (4K x K(K-1)/2; K >= 3)."""

    ins: tuple
    v: ca.SX
    nud0: ca.SX
    a: ca.SX
    A: ca.SX
    lam_p: ca.SX
    E: ca.SX
    fn_min: ca.SX
    mu_d: ca.SX


@dataclass(frozen=True, eq=False)
class MultiTracker:
    """Feedback-linearising tracker of an :class:`~casroll.control.law.Output` for a
    :class:`~casroll.model.multi.MultiContactSystem` (module docstring).

    Parameters
    ----------
    system : MultiContactSystem
    output : Output
        ``h(q, U, layout)`` with as many components as ``nu`` (default
        :func:`contact_output` with the effector points).
    facets : int
        Faces of the inscribed friction pyramid (K >= 3).
    solver : str
        ``"daqp"`` or ``"qrqp"`` (K >= 3).
    eps : float
        Weight of the least-bad problem's strictly convex term [1/N].

    Named Functions:

    * ``output``: ``x -> (y, ydot)``;
    * ``law``: ``(x, yd, yd_dot, yd_ddot, params) -> (tau, lambda[4K], cone_ok)``;
    * ``closed_loop``: the same inputs ``-> xdot`` (the system's ``xdot`` at the law's
      torques).
    """

    system: MultiContactSystem
    output: Output | None = None
    facets: int = 8
    solver: str = "daqp"
    eps: float = 1e-6

    def __post_init__(self) -> None:
        if not isinstance(self.system, MultiContactSystem):
            raise TypeError(
                f"MultiTracker: system must be a MultiContactSystem, got "
                f"{type(self.system).__name__}"
            )
        if self.solver not in LAW_SOLVERS:
            raise ValueError(
                f"MultiTracker: solver must be one of {LAW_SOLVERS} (they generate C), got "
                f"{self.solver!r}"
            )
        if isinstance(self.facets, bool) or not isinstance(self.facets, int) or self.facets < 3:
            raise ValueError(f"MultiTracker: facets must be an integer >= 3, got {self.facets!r}")
        for k, spec in enumerate(self.system.contacts):
            if not spec.fixed and spec.body.redundancy:
                raise ValueError(
                    f"MultiTracker: the arm of contact {k + 1} is redundant; the K-contact "
                    "law has no posture outputs yet (use non-redundant arms)"
                )
        if self.output is None:
            object.__setattr__(self, "output", contact_output(self.system))

    # ------------------------------------------------------------------ layout
    @property
    def K(self) -> int:
        return self.system.K

    @cached_property
    def ny(self) -> int:
        return self.system.layout.nnu

    @cached_property
    def params_vector(self) -> Vector:
        """``[Kp (ny), Kd (ny), fn_min, mu (K), cone_margin]``, named."""
        ny = self.ny
        names = [str(lab).split()[0] for lab in self.output.labels]
        return vector(
            "params",
            [
                ("Kp", tuple(f"Kp[{n}]" for n in names), ("1/s^2",) * ny),
                ("Kd", tuple(f"Kd[{n}]" for n in names), ("1/s",) * ny),
                ("fn_min", ("fn_min",), ("N",)),
                ("mu", tuple(f"mu{k + 1}" for k in range(self.K)), ("",) * self.K),
                ("cone_margin", ("cone_margin",), ("",)),
            ],
        )

    def params(
        self,
        gains: Gains | None = None,
        fn_min: float = DEFAULTS["control"]["fn_min"],
        mu=None,
        cone_margin: float = DEFAULTS["control"]["cone_margin"],
    ) -> np.ndarray:
        """The parameter vector; ``mu`` a number or one per contact (default: the
        system's contacts' friction coefficients). ``ValueError`` unless ``fn_min >= 0``,
        every ``mu > 0`` and ``0 < cone_margin <= 1`` (all finite)."""
        gains = Gains() if gains is None else gains
        if not isinstance(gains, Gains):
            raise ValueError(f"gains must be a Gains, got {type(gains).__name__}")
        mu = np.broadcast_to(
            np.asarray(self.system.mu if mu is None else mu, float), (self.K,)
        ).copy()
        ok = (
            math.isfinite(fn_min)
            and fn_min >= 0
            and np.all(np.isfinite(mu))
            and np.all(mu > 0)
            and math.isfinite(cone_margin)
            and 0 < cone_margin <= 1
        )
        if not ok:
            raise ValueError(
                f"MultiTracker.params: need fn_min >= 0 [N], every mu > 0 and 0 < "
                f"cone_margin <= 1, all finite; got fn_min={fn_min!r}, mu={mu.tolist()}, "
                f"cone_margin={cone_margin!r}"
            )
        kp, kd = gains.vectors(self.ny)
        return np.concatenate([kp, kd, [fn_min], mu, [cone_margin]])

    # ------------------------------------------------------------------ symbolic
    def _h(self) -> ca.SX:
        s, L = self.system.sym, self.system.layout
        h = self.output.evaluate(s.q, s.U, L)
        if h.shape != (self.ny, 1):
            raise ValueError(
                f"output {self.output.name!r}: h(q, U) must have as many components as nu "
                f"({self.ny}), got {h.shape}"
            )
        if ca.depends_on(h, s.nu):
            raise ValueError(f"output {self.output.name!r}: h may depend on q and U only")
        return h

    @cached_property
    def _sym_in(self):
        ny, P = self.ny, self.params_vector
        yd, yd1, yd2 = (ca.SX.sym(n, ny) for n in ("yd", "yd_dot", "yd_ddot"))
        p = ca.SX.sym("params", P.size)
        return yd, yd1, yd2, p

    def _arm_rows(self):
        L = self.system.layout
        return [(k, L.q[f"arm{k + 1}"]) for k, c in enumerate(self.system.contacts) if not c.fixed]

    @cached_property
    def terms(self) -> MultiLawTerms:
        """Step 1 and the distribution's data (:class:`MultiLawTerms`)."""
        sys_ = self.system
        s, L = sys_.sym, sys_.layout
        x, q, U, nu = s.x, s.q, s.U, s.nu
        kin = sys_.kinematics
        qdot, Udot, A = kin.qdot, kin.Udot, kin.A
        yd, yd1, yd2, p = self._sym_in
        P = self.params_vector
        kp, kd = p[P["Kp"]], p[P["Kd"]]
        fn_min = p[P.index("fn_min")]
        mu_d = p[P.index("cone_margin")] * p[P["mu"]]
        h = self._h()
        qU, qUd = ca.vertcat(q, U), ca.vertcat(qdot, Udot)
        y1 = ca.jtimes(h, qU, qUd)
        v = yd2 + kd * (yd1 - y1) + kp * (yd - h)
        nud0 = ca.solve(ca.jacobian(y1, nu), v - ca.jtimes(y1, qU, qUd))
        qdd0 = ca.jtimes(qdot, x, ca.vertcat(qdot, Udot, nud0))
        # generalised force of the motion, body by body (q's order)
        a = ca.SX(L.nq, 1)
        for k, c in enumerate(sys_.contacts):
            if c.fixed:
                continue
            r = L.q[f"arm{k + 1}"]
            a[r] = c.body.inverse_dynamics(q[r], qdot[r], qdd0[r], sys_.gravity)
        X2dd, P2dd = sys_.object_pose(qdd0)
        _, P2 = sys_.object_pose(q)
        _, P2d = sys_.object_pose(qdot)
        a[L.q["object"]] = sys_.obj_body.newton_euler(P2, P2d, X2dd, P2dd, sys_.gravity)
        obj = L.q["object"]
        A_obj = A[:, obj]  # 4K x 6: A_obj^T lam = -a_obj
        K = self.K
        lam_v = lambda_vector(K)
        if K == 2:
            lam_p = -A_obj @ spd_solve(gram(A_obj), a[obj])
            E = ca.SX(4 * K, 0)
        else:
            pts = [
                i
                for k in range(K)
                for i in range(lam_v[f"contact{k + 1}"].start, lam_v.index(f"M{k + 1}z"))
            ]
            B = A_obj[pts, :]  # 3K x 6
            fp = -B @ spd_solve(gram(B), a[obj])
            lam_p = ca.SX(4 * K, 1)
            lam_p[pts] = fp
            geo = kin.contacts
            cols = []
            for i, j in itertools.combinations(range(K), 2):
                d = geo[j].p_obj - geo[i].p_obj
                u = d / ca.norm_2(d)
                e = ca.SX(4 * K, 1)
                e[lam_v[f"Ft{i + 1}"].start : lam_v.index(f"M{i + 1}z")] = geo[i].C_obj.T @ u
                e[lam_v[f"Ft{j + 1}"].start : lam_v.index(f"M{j + 1}z")] = -geo[j].C_obj.T @ u
                cols.append(e)
            E = ca.horzcat(*cols)
        return MultiLawTerms((x, yd, yd1, yd2, p), v, nud0, a, A, lam_p, E, fn_min, mu_d)

    def _arm_tau(self, f: ca.SX) -> ca.SX:
        """``E_arm^-1 f_arm``: the inputs of the arm rows of generalised forces ``f``."""
        sys_ = self.system
        parts = []
        for k, r in self._arm_rows():
            Ei = sys_.contacts[k].body.input_map(sys_.sym.q[r])
            parts.append(f[r, :] if Ei is None else ca.solve(Ei, f[r, :]))
        return ca.vertcat(*parts)

    # ------------------------------------------------------------------ the QP (K >= 3)
    @cached_property
    def pairs(self) -> tuple[tuple[int, int], ...]:
        """The contact pairs ``(i, j)`` (0-based) of the squeeze columns ``E``."""
        return tuple(itertools.combinations(range(self.K), 2))

    def _qp_data(self) -> ca.Function:
        """``(x, yd, yd_dot, yd_ddot, params) -> (H, g, A, ub, scale, lam_p, E, tau_p, T)``:
        the squeeze QP in the pair weights ``w`` (``min 1/2 |lam_p + E w|^2`` with ``A w <=
        ub``) and the affine maps ``lam = lam_p + E w``, ``tau = tau_p + T w`` (one SX
        Function: the law's terms computed once)."""
        T = self.terms
        K, nf = self.K, self.facets
        lam_v = lambda_vector(K)
        ang = 2 * np.pi * np.arange(nf) / nf
        kf = math.cos(math.pi / nf)
        E, lp = T.E, T.lam_p
        rows, ub = [], []
        for k in range(K):
            ft, iz = lam_v[f"Ft{k + 1}"], lam_v.index(f"F{k + 1}z")
            for th in ang:  # a . Ft - kf mu fn <= 0, fn = -Fz
                a = ca.DM([[math.cos(th), math.sin(th)]])
                rows.append(a @ E[ft, :] + kf * T.mu_d[k] * E[iz, :])
                ub.append(-(a @ lp[ft] + kf * T.mu_d[k] * lp[iz]))
            rows.append(E[iz, :])  # Fz <= -fn_min
            ub.append(-T.fn_min - lp[iz])
        H = gram(E)
        if len(self.pairs) > 3 * K - 6:  # redundant squeezes (K >= 5): least-norm weights
            H = H + 1e-12 * ca.SX.eye(len(self.pairs))
        g = E.T @ lp
        scale = ca.norm_2(lp) + T.fn_min + 1.0
        tau_p = self._arm_tau(T.a + T.A.T @ lp)
        Tw = self._arm_tau(T.A.T @ E)
        return ca.Function(
            f"{self.system.name}_law_data",
            [*T.ins],
            [H, g, ca.vertcat(*rows), ca.vertcat(*ub), scale, lp, E, tau_p, Tw],
            ["x", "yd", "yd_dot", "yd_ddot", "params"],
            ["H", "g", "A", "ub", "scale", "lam_p", "E", "tau_p", "T"],
        )

    def _conic(self, name: str, n: int, m: int) -> ca.Function:
        opts = {"error_on_fail": False, **_QP_OPTIONS[self.solver]}
        with contextlib.redirect_stdout(io.StringIO()):
            return ca.conic(
                name,
                self.solver,
                {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)},
                opts,
            )

    @cached_property
    def law(self) -> ca.Function:
        """``(x, yd, yd_dot, yd_ddot, params) -> (tau, lambda, cone_ok)``."""
        return self._law_functions()[0]

    @cached_property
    def closed_loop(self) -> ca.Function:
        """``(x, yd, yd_dot, yd_ddot, params) -> xdot``: the system's ``xdot`` at the law's
        torques (the plant's own multipliers, not the law's)."""
        return self._law_functions()[1]

    @cached_property
    def output_fn(self) -> ca.Function:
        """``x -> (y, ydot)``."""
        s = self.system.sym
        kin = self.system.kinematics
        h = self._h()
        y1 = ca.jtimes(h, ca.vertcat(s.q, s.U), ca.vertcat(kin.qdot, kin.Udot))
        return ca.Function(self._name("output"), [s.x], [h, y1], ["x"], ["y", "ydot"])

    def _name(self, label: str) -> str:
        return f"{self.system.name}_out{self.output.name}_{label}"

    def _law_functions(self) -> tuple[ca.Function, ca.Function]:
        T = self.terms
        sys_ = self.system
        K = self.K
        names_in = ["x", "yd", "yd_dot", "yd_ddot", "params"]
        A, a = T.A, T.a
        if K == 2:
            x = T.ins[0]
            e_s, e_t = internal_basis(sys_)
            Nb = ca.horzcat(e_s, e_t)
            Tm = self._arm_tau(A.T @ Nb)
            tau_p = self._arm_tau(a + A.T @ T.lam_p)
            lam0 = T.lam_p - Nb @ ca.solve(Tm.T @ Tm, Tm.T @ tau_p)  # minimum-norm tau0
            force = internal_force(lam0, e_s, e_t, T.fn_min, ca.fmin(T.mu_d[0], T.mu_d[1]))
            lam = force["lam_a"] + force["s_sq"] * e_s
            tau = self._arm_tau(a + A.T @ lam)
            law = ca.Function(
                self._name("law"),
                list(T.ins),
                [tau, lam, force["cone_ok"]],
                names_in,
                ["tau", "lambda", "cone_ok"],
            )
            cl = ca.Function(
                self._name("closed_loop"), list(T.ins), [sys_.xdot(x, tau)], names_in, ["xdot"]
            )
            return law, cl
        data = self._qp_data()
        n, m = len(self.pairs), K * (self.facets + 1)
        qp = self._conic(f"{sys_.name}_squeeze_qp", n, m)
        lb_qp = self._conic(f"{sys_.name}_least_bad_qp", n + 1, m)
        # the least-bad problem, as its own Function so that C evaluates it only when needed
        Hm, gm, Am, ubm = (
            ca.MX.sym("H", n, n),
            ca.MX.sym("g", n),
            ca.MX.sym("A", m, n),
            ca.MX.sym("ub", m),
        )
        Ht = self.eps * ca.MX.eye(n + 1)
        gt = ca.vertcat(ca.MX.zeros(n), 1)
        At = ca.horzcat(Am, -ca.MX.ones(m, 1))
        lbx = ca.vertcat(-ca.inf * ca.DM.ones(n), 0)
        sol = lb_qp(h=Ht, g=gt, a=At, lba=-ca.inf, uba=ubm, lbx=lbx, ubx=ca.inf)
        least_bad = ca.Function(
            f"{sys_.name}_least_bad",
            [Hm, gm, Am, ubm],
            [sol["x"][:n]],
            ["H", "g", "A", "ub"],
            ["w"],
        )
        ins = [ca.MX.sym(nm, T.ins[i].numel()) for i, nm in enumerate(names_in)]
        H, g, Aq, ub, scale, lam_p, E, tau_p, Tw = data(*ins)
        w = qp(h=H, g=g, a=Aq, lba=-ca.inf, uba=ub)["x"]
        ok = ca.mmax(Aq @ w - ub) <= 1e-9 * scale
        w_ok = ca.MX.sym("w_ok", n)
        f_ok = ca.Function(f"{sys_.name}_w_ok", [Hm, gm, Am, ubm, w_ok], [w_ok])
        f_bad = ca.Function(
            f"{sys_.name}_w_bad", [Hm, gm, Am, ubm, w_ok], [least_bad(Hm, gm, Am, ubm)]
        )
        choose = ca.Function.conditional(f"{sys_.name}_choose_w", [f_ok], f_bad)
        w_use = choose(1 - ok, H, g, Aq, ub, w)
        P = self.params_vector
        p = ins[4]
        mu_d = p[P.index("cone_margin")] * p[P["mu"]]
        tau, lam, cone_ok = self._post_function()(
            lam_p, E, tau_p, Tw, w_use, ok, p[P.index("fn_min")], mu_d
        )
        xdot = sys_.xdot(ins[0], tau)
        law = ca.Function(
            self._name("law"), ins, [tau, lam, cone_ok], names_in, ["tau", "lambda", "cone_ok"]
        )
        cl = ca.Function(self._name("closed_loop"), ins, [xdot], names_in, ["xdot"])
        return law, cl

    def _post_function(self) -> ca.Function:
        """SX ``(lam_p, E, tau_p, T, w, qp_ok, fn_min, mu_d) -> (tau, lambda, cone_ok)``:
        the forces and torques of the weights ``w``, and ``cone_ok`` checked on the forces."""
        K, n = self.K, len(self.pairs)
        ntau = self.system.layout.ntau
        lam_p, E = ca.SX.sym("lam_p", 4 * K), ca.SX.sym("E", 4 * K, n)
        tau_p, Tw = ca.SX.sym("tau_p", ntau), ca.SX.sym("T", ntau, n)
        w, qp_ok = ca.SX.sym("w", n), ca.SX.sym("qp_ok")
        fn_min, mu_d = ca.SX.sym("fn_min"), ca.SX.sym("mu_d", K)
        lam = lam_p + E @ w
        tau = tau_p + Tw @ w
        lam_v = lambda_vector(K)
        kf = math.cos(math.pi / self.facets)
        ang = 2 * np.pi * np.arange(self.facets) / self.facets
        tol = 1e-9 * (ca.norm_2(lam) + fn_min + 1.0)
        ok = qp_ok
        for k in range(K):
            ft, fz = lam[lam_v[f"Ft{k + 1}"]], lam[lam_v.index(f"F{k + 1}z")]
            fn = -fz
            ok = ca.logic_and(ok, fn >= fn_min - tol)
            for th in ang:
                face = math.cos(th) * ft[0] + math.sin(th) * ft[1]
                ok = ca.logic_and(ok, face <= kf * mu_d[k] * fn + tol)
        return ca.Function(
            f"{self.system.name}_law_post",
            [lam_p, E, tau_p, Tw, w, qp_ok, fn_min, mu_d],
            [tau, lam, ok],
        )
