"""The re-plan window for joint-space arms: joint angles tied to the contacts by FK.

:class:`~ocp.reduced.ReducedWindow` drops the arms' coordinates from the window's state
and lifts them in closed form (a free effector's pose, a PUMA-like arm's closed-form
inverse kinematics). A URDF arm has no closed-form inverse kinematics, and the full
window keeps its joint angles as differential states with collocation defects
``theta' = J(theta)^-1 (v, w)``: their Jacobian and Hessian through the Jacobian's
inverse make the per-interval blocks 0.76 million SX instructions for a UR5 or UR10 pair
(too large to compile without being asked: they ran in CasADi's virtual machine, 5.3 s
per re-plan of a UR10 pair), and a collocated ``theta`` drifts off the contacts by the
truncation error.

:class:`ArmsWindow` transcribes the same window with the state of a collocation point
``[object pose, U, nu]`` (26, as the reduced window) and the joint angles of both arms
*algebraic* variables of every collocation point (beside the contact forces), tied to the
effector pose the contacts imply by forward kinematics, one row block per point::

    p_k(theta_k) - p_k(z) = 0,     vee(R_k(z)^T R_k(theta_k) - R_k(theta_k)^T R_k(z)) / 2 = 0,
    trace(R_k(z)^T R_k(theta_k)) - 1 >= 0

(3 + 3 + 1 rows per arm; ``(p_k(z), R_k(z))`` the effector frame placed by the contact
geometry, as :attr:`~ocp.reduced.ReducedWindow.lift` places a free effector). The
orientation rows vanish where the two frames agree and also where they differ by a half
turn; the branch row excludes the half turn (a warm start through a joint a turn off
landed there once). The joint angles enter nothing but these rows and the arms' torques
behind the torque bounds (the object's rates, the rolling kinematics, the object's
Newton-Euler rows and the cones do not read them), so the solution is the reduced
window's: the effectors on the contacts at every collocation point, the joint angles
the numerical inverse kinematics there (on the branch the warm start holds). The torque
rows are each arm's recursive Newton-Euler along the effector motion plus its Jacobian's
transpose times its wrench (:attr:`ArmsWindow.arm_torques`, the planner's torques by
another formulation), differentiated apart from the other rows
(``Transcription(split_end_jacobian=True)``). A UR5 pair's per-interval blocks have
0.20 million SX instructions (the full window's 0.60 million), compiled once (4-10 min of
gcc on a loaded 2-core machine) and cached; measured re-plan times are in
``benchmarks/bench_ur5_replan.py``.

What it returns is the full window's layout (as the reduced window): the object pose,
contact coordinates and velocities where they are, the joint angles from the algebraic
variables at every collocation point (node 0 the window's initial state), the multipliers
of the full window's rows where they exist (the joint angles' defects: zero), and the
plan check (:meth:`ArmsWindow.check`) is on this NLP's rows, the forward-kinematics rows
named ``forward kinematics of arm k (position|orientation ...)`` and ``orientation
branch of arm k``. The measured state is projected by Newton's method on the same rows
from the previous window's joint angles (:meth:`ArmsWindow.consistent`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.contact import c2_R_c1
from casroll.model.layout import LAMBDA
from casroll.model.rigid import rot_rpy

from .compiled import evaluated_blocks
from .reduced import PIVOT_ORDERS, ReducedWindow, reducible

__all__ = [
    "CONTACT_TOL",
    "FK_ROWS",
    "INIT_TOL",
    "NEWTON_STEPS",
    "NEWTON_TOL",
    "ArmsWindow",
    "arms_window_applies",
    "effector_targets",
]

#: The forward-kinematics rows per arm and collocation point (position, orientation).
FK_ROWS = ("position x", "position y", "position z", "orientation x", "orientation y",
           "orientation z")  # fmt: skip
#: The window's initial joint angles must place the effectors on the contacts to this
#: [m, rad] (the consistent initial state's IK).
INIT_TOL = 1e-6
#: Newton's method on the FK rows (:meth:`ArmsWindow.consistent`): at most this many steps.
NEWTON_STEPS = 8
#: ... until every FK row is within this [m, rad].
NEWTON_TOL = 1e-12
#: Contact residuals (gap [m], normals, psi) of every expanded state at most this
#: (``TwoArmSystem.residuals``, another formulation than the FK rows).
CONTACT_TOL = 1e-6


def arms_window_applies(system) -> bool:
    """Whether :class:`ArmsWindow` is the window for ``system``: some arm's coordinates do
    not follow from the contacts in closed form (:func:`ocp.reduced.reducible` is False)
    and every arm is non-redundant (a redundant arm's self-motion is not fixed by its
    effector pose)."""
    return (not reducible(system)) and all(arm.redundancy == 0 for arm in system.arms)


def effector_targets(system, z_full) -> list[tuple[ca.SX, ca.SX]]:
    """The effector frames ``(p_k, R_k)`` (SX) the contact geometry places for the state
    ``z_full`` (the system's layout; only the object pose and ``U`` are read): the contact
    points coincide, the normals are opposed and ``psi`` is the angle between the contact
    frames (as :func:`casroll.model.states.consistent_state` solves numerically)."""
    Lx = system.layout.x
    x = z_full
    X2, R2 = x[Lx["X2"]], rot_rpy(x[Lx["Phi2"]])
    out = []
    blocks = (("U1", "U2", "psi1"), ("U3", "U4", "psi2"))
    for eff, (b_eff, b_obj, b_psi) in zip(
        (system.effector1, system.effector2), blocks, strict=True
    ):
        ue, uo, psi = x[Lx[b_eff]], x[Lx[b_obj]], x[Lx[b_psi]]
        so = system.obj.symbolic(uo[0], uo[1], closed_form=True)
        se = eff.symbolic(ue[0], ue[1], closed_form=True)
        Ra = R2 @ so["frame"] @ c2_R_c1(psi) @ se["frame"].T
        pa = X2 + R2 @ so["p"] - Ra @ se["p"]
        out.append((pa, Ra))
    return out


def _vee_skew(A: ca.SX) -> ca.SX:
    """``vee((A - A^T) / 2)``."""
    return 0.5 * ca.vertcat(A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1])


@dataclass(eq=False)
class ArmsWindow(ReducedWindow):
    """The window NLP of ``planner`` (a :class:`~ocp.solve.GraspPlanner` of the window
    problem of a system with joint-space arms) with the joint angles algebraic and tied
    to the contacts by forward kinematics (module docstring). Same interface as
    :class:`~ocp.reduced.ReducedWindow` (``solve``, ``check``, ``var_index``, ``setup``);
    ``row_index`` gives the full window's row of each row of this NLP, -1 for the
    forward-kinematics rows."""

    #: How the per-interval blocks are evaluated: ``"compiled"`` (default: C, cached by
    #: content; the SX VM with a warning when no compiler works) or ``"vm"``.
    evaluation: str = "compiled"

    #: The window NLP's name (``Plan.meta['window_nlp']``).
    label = "joint angles algebraic, forward kinematics (ocp.arms_window)"

    def __post_init__(self) -> None:
        if self.pivot_order not in PIVOT_ORDERS:
            raise ValueError(
                f"arms window: pivot_order must be one of {PIVOT_ORDERS}, got {self.pivot_order!r}"
            )
        if self.evaluation not in ("compiled", "vm"):
            raise ValueError(
                f"arms window: evaluation must be 'compiled' or 'vm', got {self.evaluation!r}"
            )
        pl = self.planner
        system = pl.problem.system
        if any(arm.redundancy != 0 for arm in system.arms):
            names = ", ".join(a.name for a in system.arms if a.redundancy)
            raise ValueError(
                f"arms window: redundant arms ({names}) are not supported (their self-motion "
                "is not fixed by the effector pose); use Replanner(reduced='off')"
            )
        if not pl.transcription.shared:
            raise ValueError(
                "arms window: needs a Radau window with shared nodes (the joint angles exist "
                "at the collocation points only); use mpc.replan_scheme = 'radau'"
            )
        Lx = system.layout.x
        nx = Lx.size
        self.arm_states = np.concatenate([np.arange(nx)[Lx["arm1"]], np.arange(nx)[Lx["arm2"]]])
        self.keep = np.setdiff1d(np.arange(nx), self.arm_states)
        self.n_lam = pl.transcription.nw

    def consistent(self, x_measured, reference, fallback) -> np.ndarray:
        """The consistent state nearest the measurement ``x_measured`` (the object pose,
        the contact coordinates and the velocities as measured; each arm's joint angles
        putting its effector on the contacts), by Newton's method on the FK rows from the
        joint angles of ``reference`` (the previous window's state at this time; a few
        steps, ~1 ms); ``fallback(x_measured)`` (the system's ``consistent_state``: IPOPT
        from the arms' home angles, then Newton; ~0.1 s) if Newton does not converge to
        :data:`NEWTON_TOL` on the branch. Either way the joint angles are then moved by
        whole turns to the nearest of ``reference`` (:meth:`unwrap`)."""
        x = np.array(x_measured, float)
        ref = np.asarray(reference, float)
        z, th = x[self.keep], ref[self.arm_states].copy()
        F = self._newton_fk
        for _ in range(NEWTON_STEPS):
            r, b, J = (np.array(a) for a in F(z, th))
            r = r.ravel()
            if np.abs(r).max() <= NEWTON_TOL:
                break
            th = th - np.linalg.solve(J, r)
        ok = np.all(np.isfinite(th)) and np.abs(r).max() <= NEWTON_TOL and np.all(b > 0)
        if not ok:
            return self.unwrap(fallback(x_measured), ref)
        x[self.arm_states] = th
        return self.unwrap(x, ref)

    @cached_property
    def _newton_fk(self) -> ca.Function:
        """``(z, theta) -> (r, branch, dr/dtheta)`` of :attr:`fk_residual`."""
        F = self.fk_residual
        z, th = F.sx_in(0), F.sx_in(1)
        r, b = F(z, th)
        return ca.Function("fk_newton", [z, th], [r, b, ca.jacobian(r, th)])

    def unwrap(self, x0, reference) -> np.ndarray:
        """``x0`` with each arm's revolute joint angles moved by whole turns to the nearest
        of ``reference`` (the same effector pose): the numerical IK of a measured state may
        return a joint a turn away from the previous window's, and the warm start blends
        the offset in over the recovery time (through a half turn at some point)."""
        x = np.array(x0, float)
        ref = np.asarray(reference, float)
        j = self._revolute
        x[j] += 2 * math.pi * np.round((ref[j] - x[j]) / (2 * math.pi))
        return x

    @cached_property
    def _revolute(self) -> np.ndarray:
        Lx = self.planner.problem.system.layout.x
        return np.array([int(j) for j in self.arm_states if Lx.units[j] == "rad"], dtype=int)

    # ------------------------------------------------------------------ model
    @cached_property
    def fk_residual(self) -> ca.Function:
        """``(z (26), theta (12)) -> (r (12), branch (2))``: forward kinematics of both arms
        minus the effector frames the contacts place (module docstring; per arm position
        [m], then orientation) and, per arm, ``trace(R(z)^T R(theta)) - 1`` (the cosine of
        the rotation between the two frames, times 2): the orientation rows also vanish
        where the frames differ by a half turn, which ``branch >= 0`` excludes."""
        system = self.planner.problem.system
        Lx = system.layout.x
        zr = ca.SX.sym("z", self.keep.size)
        th = ca.SX.sym("theta", self.arm_states.size)
        x = self._assemble(zr, th)
        rows, branch = [], []
        for k, (pa, Ra) in enumerate(effector_targets(system, x)):
            p, R = system.arms[k].effector_pose(x[Lx[f"arm{k + 1}"]])
            dR = Ra.T @ R
            rows += [p - pa, _vee_skew(dR)]
            branch.append(ca.trace(dR) - 1.0)
        return ca.Function(
            f"{system.name}_fk_residual",
            [zr, th],
            [ca.vertcat(*rows), ca.vertcat(*branch)],
            ["z", "theta"],
            ["r", "branch"],
        )

    def _assemble(self, zr, th) -> ca.SX:
        """The full state (SX) from the reduced one and the joint angles."""
        n = self.keep.size + self.arm_states.size
        parts: list = [None] * n
        for i, k in enumerate(self.keep):
            parts[int(k)] = zr[i]
        for i, k in enumerate(self.arm_states):
            parts[int(k)] = th[i]
        return ca.vertcat(*parts)

    @cached_property
    def point(self) -> ca.Function:
        """``(z, zp, w, t, r, p) -> (res, L, g, tau)``: the planner's point function with
        ``w = [lam (8), theta (12)]``, the defects of the object and the contact
        coordinates only, and ``g`` the planner's rows followed by the forward-kinematics
        rows."""
        P = self.planner.point
        nz, na = self.keep.size, self.arm_states.size
        zr, zpr = ca.SX.sym("z", nz), ca.SX.sym("zp", nz)
        w = ca.SX.sym("w", self.n_lam + na)
        lam, th = w[: self.n_lam], w[self.n_lam :]
        t, r, p = (P.sx_in(i) for i in (3, 4, 5))
        nx = P.size1_in(0)
        zp = ca.SX.zeros(nx, 1)
        zp[self.keep.tolist()] = zpr
        res, L, g, _ = P(self._assemble(zr, th), zp, lam, t, r, p)
        a = zpr[self._nu_in_keep]  # nu' = a, as the planner reads it
        tau = self.arm_torques(zr, th, a, lam) / ca.DM(self.planner.problem.tau_max)
        Lx = self.planner.layout.x
        qU = np.arange(Lx["q"].start, Lx["U"].stop)  # the rows of res (planner.point)
        drop = set(self.arm_states.tolist())
        rows = [i for i, k in enumerate(qU) if k not in drop]
        res_r = res[rows]
        if ca.depends_on(res_r, th):  # pragma: no cover - a model change
            raise RuntimeError("arms window: the kept defects depend on the joint angles")
        return ca.Function(
            f"{P.name()}_arms",
            [zr, zpr, w, t, r, p],
            [res_r, L, ca.vertcat(g, *self.fk_residual(zr, th)), tau],
            ["z", "zp", "w", "t", "r", "p"],
            ["res", "L", "g", "tau"],
        )

    @cached_property
    def _nu_in_keep(self) -> list[int]:
        Lx = self.planner.layout.x
        nu = set(np.arange(Lx.size)[Lx["nu"]].tolist())
        return [i for i, k in enumerate(self.keep) if int(k) in nu]

    @cached_property
    def arm_torques(self) -> ca.Function:
        """``(z (26), theta (12), a (10), lam (8)) -> tau (12)``: the arms' joint torques,
        each arm's inverse dynamics (recursive Newton-Euler) along the effector motion the
        contacts imply, plus its Jacobian's transpose times its wrench on the object::

            theta' = J^-1 V,   theta'' = J^-1 (V' - J' theta'),
            tau = RNEA(theta, theta', theta'') + J^T [F; M + (p_c - p) x F]

        with ``V = (v, w)`` the twist of the effector frame placed by the contacts
        (:func:`effector_targets`) along the window's state rates, ``F``, ``M`` the arm's
        force and normal moment on the object at its contact point ``p_c`` (world axes).
        The same torques as the planner's (:attr:`ocp.model.PlanningModel.arm_forces`, from
        the whole system's ``M q'' + V + G + A^T lambda``) with 0.6 times the SX
        instructions and 0.7 times those of the Jacobian; ``tests/test_arms_window.py``
        holds the two to 1e-12."""
        system = self.planner.problem.system
        m = self.planner.model
        Lx = system.layout.x
        zr, th = ca.SX.sym("z", self.keep.size), ca.SX.sym("theta", self.arm_states.size)
        a, lam = ca.SX.sym("a", Lx.size_of("nu")), ca.SX.sym("lam", self.n_lam)
        x = self._assemble(zr, th)
        zdot = m.rates(x, a)[self.keep.tolist()]  # object, contact and velocity rates
        if ca.depends_on(zdot, th):  # pragma: no cover - a model change
            raise RuntimeError("arms window: the object's and contacts' rates read the arms")
        R2 = rot_rpy(x[Lx["Phi2"]])
        gravity = np.asarray(system.gravity, float).ravel()
        taus = []
        for k, (pa, Ra) in enumerate(effector_targets(system, x)):
            arm = system.arms[k]
            thk = x[Lx[f"arm{k + 1}"]]
            v = ca.jtimes(pa, zr, zdot)
            w = _vee_skew(ca.jtimes(Ra, zr, zdot) @ Ra.T)  # vee(R' R^T): R' R^T is skew
            V = ca.vertcat(v, w)
            J = arm.jacobian(thk)
            thd = ca.solve(J, V)
            s = ca.SX.sym("s", arm.n)
            Jd_thd = ca.substitute(ca.jtimes(J @ s, thk, s), s, thd)
            thdd = ca.solve(J, ca.jtimes(V, zr, zdot) - Jd_thd)
            uo = x[Lx[("U2", "U4")[k]]]
            so = system.obj.symbolic(uo[0], uo[1], closed_form=True)
            C = R2 @ so["frame"]  # the object's contact frame (outward normal z)
            pc = x[Lx["X2"]] + R2 @ so["p"]
            F = C @ lam[LAMBDA.indices((f"F{k + 1}x", f"F{k + 1}y", f"F{k + 1}z"))]
            M = C[:, 2] * lam[LAMBDA.index(f"M{k + 1}z")]
            wrench = ca.vertcat(F, M + ca.cross(pc - pa, F))
            taus.append(arm.inverse_dynamics(thk, thd, thdd, gravity) + J.T @ wrench)
        return ca.Function(
            f"{system.name}_arm_torques",
            [zr, th, a, lam],
            [ca.vertcat(*taus)],
            ["z", "theta", "a", "lam"],
            ["tau"],
        )

    #: the torque rows' Jacobian differentiated apart (their reverse sweeps: module docstring)
    split_end_jacobian = True

    # ------------------------------------------------------------------ index maps
    @cached_property
    def var_index(self) -> np.ndarray:
        """``V_window = V_full[var_index]`` (the joint angles at the collocation points
        are the algebraic variables' last 12 rows)."""
        full, red = self.planner.transcription, self.transcription
        X, Xc, W = full.unpack(np.arange(full.n_var, dtype=float))
        Wr = np.vstack([W, Xc[self.arm_states]])
        return np.rint(red.pack(X[self.keep], Xc[self.keep], Wr)).astype(int)

    @cached_property
    def row_index(self) -> np.ndarray:
        """The full window's row of each row of this NLP; -1 for the FK rows."""
        full, red = self.planner.transcription, self.transcription
        nI, d, nres, ng = full.n_g_interval, full.d, full.nres, full.ng
        nfk = self.n_fk
        drop = set(self.arm_states.tolist())
        rows: list[int] = []
        for k in range(full.N):
            base = k * nI
            for r in range(d):
                rows += [base + r * nres + i for i in range(nres) if i not in drop]
            gb = base + nres * d
            for r in range(d):
                rows += [gb + r * ng + i for i in range(ng)] + [-1] * nfk
            rows += list(range(gb + ng * d, base + nI))
        out = np.asarray(rows, dtype=int)
        if out.size != red.n_con:  # pragma: no cover - the row layouts disagree
            raise RuntimeError(f"arms window: {out.size} rows mapped, the NLP has {red.n_con}")
        return out

    @property
    def n_fk(self) -> int:
        """Rows of :attr:`fk_residual` per collocation point (6 and a branch row per arm)."""
        return self.arm_states.size + len(self.planner.problem.system.arms)

    @cached_property
    def _fk_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of one point's FK rows: the pose rows equalities, the branch rows >= 0."""
        n_eq = self.arm_states.size
        lo, hi = np.zeros(self.n_fk), np.zeros(self.n_fk)
        hi[n_eq:] = np.inf
        return lo, hi

    def g_bounds(self, lbg, ubg) -> tuple[np.ndarray, np.ndarray]:
        """This NLP's row bounds from the full window's (the FK rows' pose rows equalities,
        their branch rows ``>= 0``)."""
        ig = self.row_index
        fk = ig < 0
        lo, hi = np.zeros(ig.size), np.zeros(ig.size)
        lo[~fk], hi[~fk] = np.asarray(lbg)[ig[~fk]], np.asarray(ubg)[ig[~fk]]
        n = int(fk.sum()) // self.n_fk
        flo, fhi = self._fk_bounds
        lo[fk], hi[fk] = np.tile(flo, n), np.tile(fhi, n)
        return lo, hi

    def row_name(self, i: int) -> str:
        """The name of row ``i`` of this NLP (the full window's, or an FK row's)."""
        j = int(self.row_index[i])
        if j >= 0:
            return self.planner.constraint_name(j)
        tr = self.transcription
        k, rem = divmod(int(i), tr.n_g_interval)
        rem -= tr.nres * tr.d
        r, row = divmod(rem, tr.ng)
        fk = row - (tr.ng - self.n_fk)
        where = f"interval {k + 1}, collocation point {r + 1}"
        if fk >= self.arm_states.size:
            arm = fk - self.arm_states.size
            return f"orientation branch of arm {arm + 1} (no half turn), {where}"
        arm, what = divmod(fk, len(FK_ROWS))
        return f"forward kinematics of arm {arm + 1} ({FK_ROWS[what]}), {where}"

    # ------------------------------------------------------------------ NLP
    @cached_property
    def _built(self) -> tuple[dict, str]:
        pl = self.planner
        name = re.sub(r"\W", "_", f"{pl.problem.system.name}_plan_arms")
        evaluation = "vm" if self.evaluation == "vm" or pl.evaluation == "vm" else "compiled"
        functions, mode, _ = evaluated_blocks(self.transcription.blocks, name, evaluation, pl.quiet)
        # The planner's read-out (the plan's torques, the reference, the tail's rates)
        # follows this NLP's mode: the full window's blocks need not be built for it.
        pl.__dict__.setdefault("_evaluation_used", mode)
        return self.transcription.nlp(pl.problem.T, pl.n_p, functions), mode

    def setup(self) -> float:
        """Build (or load) the compiled blocks and both solvers now [s]."""
        import time

        tic = time.perf_counter()
        self.solver, self.warm_solver, self._g, self._contact_residuals  # noqa: B018
        return time.perf_counter() - tic

    # ------------------------------------------------------------------ solve
    def solve(self, args: dict, warm: bool):
        """Solve the window from the full window's solver arguments ``args`` (bounds,
        parameters, initial point and, warm, multipliers; the FK rows' multipliers start
        at zero: the joint angles enter only the torque bounds, which rarely bind)."""
        import time

        from .reduced import ReducedSolve

        iv, ig = self.var_index, self.row_index
        red = {"p": args["p"], "lbx": args["lbx"][iv], "ubx": args["ubx"][iv]}
        red["lbg"], red["ubg"] = self.g_bounds(args["lbg"], args["ubg"])
        red["x0"] = args["x0"][iv]
        if warm:
            red["lam_x0"] = args["lam_x0"][iv]
            lg = np.zeros(ig.size)
            lg[ig >= 0] = args["lam_g0"][ig[ig >= 0]]
            red["lam_g0"] = lg
        S = (self.warm_solver if warm else self.solver)[0]
        tic = time.perf_counter()
        sol = S(**red)
        solve_s = time.perf_counter() - tic
        V = np.array(sol["x"]).ravel()
        nx = self.planner.transcription.nx
        x_init = args["lbx"][:nx]  # node 0 (fixed): V starts with X_0
        n_full = args["lbx"].size
        lam_g = np.zeros(args["lbg"].size)
        lg_red = np.array(sol["lam_g"]).ravel()
        lam_g[ig[ig >= 0]] = lg_red[ig >= 0]
        full = {
            "x": self.expand(V, x_init),
            "lam_x": self._scatter(np.array(sol["lam_x"]).ravel(), iv, n_full),
            "lam_g": lam_g,
            "f": sol["f"],
        }
        return ReducedSolve(full, S.stats(), solve_s)

    @cached_property
    def _contact_residuals(self) -> ca.Function:
        """``TwoArmSystem.residuals`` (gap, normal, psi) over the window's collocation points."""
        R = self.planner.problem.system.residuals
        x = ca.SX.sym("x", R.size1_in(0))
        gap, normal, psi = R(x)[:3]
        tr = self.transcription
        F = ca.Function("contact", [x], [ca.vertcat(gap, normal, psi)])
        return F.map(tr.N * tr.d)

    def expand(self, V, x_init) -> np.ndarray:
        """The full window's decision vector of this NLP's ``V``: the joint angles from the
        algebraic variables, node 0 the initial state ``x_init``. RuntimeError if the
        initial state's joint angles do not place the effectors on its contacts, or if an
        expanded state misses its contacts (``TwoArmSystem.residuals``) by more than
        :data:`CONTACT_TOL` (a solution off its FK rows)."""
        full = self.planner.transcription
        x_init = np.asarray(x_init, float)
        fk = self.fk_residual(x_init[self.keep], x_init[self.arm_states])
        r0, b0 = (np.array(a).ravel() for a in fk)
        if not (np.all(np.abs(r0) <= INIT_TOL) and np.all(b0 > 0)):
            raise RuntimeError(
                f"arms window: the initial state's joint angles miss the contacts by "
                f"{np.abs(r0).max():.3g} (forward kinematics): the initial state is not "
                "consistent"
            )
        out = np.zeros(full.n_var)
        out[self.var_index] = np.asarray(V, float)
        X, Xc, W = full.unpack(out)
        X[self.arm_states, 0] = x_init[self.arm_states]  # index-ok: node 0 (a time index)
        worst = float(np.abs(np.array(self._contact_residuals(Xc))).max())
        if not worst <= CONTACT_TOL:
            raise RuntimeError(
                f"arms window: a state of the window misses its contacts by {worst:.3g} "
                f"(TwoArmSystem.residuals; > {CONTACT_TOL:g}): the joint angles are off their "
                "forward-kinematics rows"
            )
        return full.pack(X, Xc, W)

    def check(self, V, lbx, ubx, p, feas_tol: float) -> tuple[str, float] | None:
        """The plan check of a solution ``V`` of this NLP (with its bounds and parameters
        ``p``): None if every row (the FK rows included) and every variable bound holds to
        ``feas_tol``, else the worst ``(name, violation)``."""
        V = np.asarray(V, float)
        if not np.all(np.isfinite(V)):
            return ("a finite solution", math.inf)
        g = np.array(self._g(V, p)).ravel()
        lbg, ubg = self.g_bounds(*self.planner._g_bounds)
        vg = np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)
        vx = np.maximum(np.asarray(lbx) - V, 0) + np.maximum(V - np.asarray(ubx), 0)
        i, j = int(np.argmax(vg)), int(np.argmax(vx))
        if max(vg[i], vx[j]) <= feas_tol:
            return None
        if vx[j] > vg[i]:
            return (f"variable bound {int(self.var_index[j])}", float(vx[j]))
        return (self.row_name(i), float(vg[i]))
